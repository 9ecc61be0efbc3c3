//! The command lines of the helpers a session starts beside its roles: a
//! simulated drive that stands for a trainer's hardware (`tonus can
//! sim-drive`) and the instructor's station (`tonus serve`). Written here,
//! beside [`crate::RoleCommand`], so that the supervisor names no
//! subcommand of the binary; the binary's own test parses what these write.

use std::ffi::OsString;
use std::path::PathBuf;
use tonus_config::RealtimeMode;

/// `tonus can sim-drive` for one trainer of a session: it prints a line
/// starting with `ready` once it is on its bus.
#[derive(Debug, Clone, PartialEq)]
pub struct SimDriveCommand {
    /// The drive it plays (`c620`, `epos2`).
    pub kind: String,
    /// The iceoryx2 namespace base.
    pub namespace: String,
    /// The session file.
    pub session: PathBuf,
    /// The trainer whose drive it simulates.
    pub trainer: String,
    /// Step with the session's lockstep clock, not in real time.
    pub lockstep: bool,
    /// Whether its loop asks for real-time scheduling.
    pub realtime: RealtimeMode,
}

impl SimDriveCommand {
    /// The arguments after the executable.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut a: Vec<OsString> = vec![
            "--namespace".into(),
            self.namespace.clone().into(),
            "can".into(),
            "sim-drive".into(),
            "--kind".into(),
            self.kind.clone().into(),
            "--session".into(),
            self.session.clone().into(),
            "--trainer".into(),
            self.trainer.clone().into(),
        ];
        if self.lockstep {
            a.push("--lockstep".into());
        }
        a.push("--realtime".into());
        a.push(self.realtime.name().into());
        a
    }
}

/// `tonus serve` for a session's `[session] serve`: its first line on
/// stdout comes once it listens (its Zenoh session open).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StationCommand {
    /// The iceoryx2 namespace base.
    pub namespace: String,
    /// `ADDR:PORT` to listen on.
    pub listen: String,
    /// The file that holds the page's token.
    pub token_file: Option<PathBuf>,
    /// Zenoh endpoints to listen on.
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoints to connect to.
    pub zenoh_connect: Vec<String>,
    /// A Zenoh configuration file (TLS, authentication).
    pub zenoh_config: Option<PathBuf>,
    /// This host's name in the room.
    pub host: Option<String>,
    /// How often each trainer's state goes out over Zenoh, Hz.
    pub zenoh_rate_hz: Option<f64>,
}

impl StationCommand {
    /// The arguments after the executable.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut a: Vec<OsString> = vec![
            "--namespace".into(),
            self.namespace.clone().into(),
            "serve".into(),
            "--listen".into(),
            self.listen.clone().into(),
        ];
        let mut pair = |k: &str, v: OsString| {
            a.push(k.into());
            a.push(v);
        };
        if let Some(f) = &self.token_file {
            pair("--token-file", f.clone().into());
        }
        for e in &self.zenoh_listen {
            pair("--zenoh-listen", e.into());
        }
        for e in &self.zenoh_connect {
            pair("--zenoh-connect", e.into());
        }
        if let Some(f) = &self.zenoh_config {
            pair("--zenoh-config", f.clone().into());
        }
        if let Some(h) = &self.host {
            pair("--host", h.into());
        }
        if let Some(r) = self.zenoh_rate_hz {
            pair("--zenoh-rate-hz", r.to_string().into());
        }
        a
    }
}
