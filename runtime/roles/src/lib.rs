//! The contract between the supervisor and the roles it spawns.
//!
//! - [`Role`]: which process (its name is its command line's, its node's
//!   and its report's).
//! - [`RoleCommand`]: a role's command line, built by the supervisor and
//!   parsed by the role's process, in one place: `tonus __role ROLE ...`.
//! - The options every role runs with that are not the session's
//!   ([`STARTUP_TIMEOUT`] and the rest).
//! - [`reports`]: what each role prints at exit, and the exit codes the
//!   supervisor reads ([`reports::EXIT_DEVICE_FAULT`], [`reports::blamed`]).
//! - [`swap`]: the swap service's wire form.
//! - [`helpers`]: the command lines of what a session starts beside its
//!   roles (a simulated drive, the station), so that the supervisor names
//!   no subcommand of the binary.
//!
//! The supervisor depends on this crate, not on the roles; the roles depend
//! on it for what they report. The payloads and their topics are
//! `tonus-messages` and `tonus_ipc::topics`.

#![warn(missing_docs)]

pub mod helpers;
pub mod reports;
pub mod swap;

pub use reports::*;
pub use tonus_messages::Role;

use std::ffi::OsString;
use std::path::PathBuf;
use std::time::Duration;
use tonus_config::{Clock, RealtimeMode};

/// The real-time priorities (SCHED_FIFO) of the loop threads, written once.
/// The driver preempts the controller, the controller the behaviour host's
/// loop; the host's stuck-step watch runs above its own loop, so a plugin
/// that spins is still caught. All stay below 50, where a PREEMPT_RT
/// kernel runs its interrupt threads (a CAN controller's among them), and
/// far below 99 ([`tonus_realtime::MAX_PRIORITY`]).
pub mod priority {
    /// A simulated drive that stands for hardware: a drive's own
    /// microcontroller is never preempted by the host.
    pub const SIMULATED_DRIVE: u32 = 50;
    /// The driver's loop.
    pub const DRIVER: u32 = 49;
    /// The controller's loop.
    pub const CONTROLLER: u32 = 48;
    /// The behaviour host's stuck-step watch.
    pub const HOST_WATCH: u32 = 47;
    /// The behaviour host's loop.
    pub const HOST_LOOP: u32 = 46;
}

/// The hidden subcommand a role's process is started with.
pub const ROLE_COMMAND: &str = "__role";

/// How long the driver waits for its controller and behaviour host to be
/// ready before it gives up.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(10);
/// Lockstep: how long the driver waits for a command before it gives up.
pub const LOCKSTEP_TIMEOUT: Duration = Duration::from_secs(2);
/// Lockstep: how long the controller waits for the reference of a state.
pub const LOCKSTEP_REFERENCE_WAIT: Duration = Duration::from_secs(1);
/// Steps a new behaviour runs in shadow before its cross-fade.
pub const SHADOW_STEPS: u32 = 5;

/// A trainer's behaviour to start with instead of the session's (a
/// restarted behaviour host re-applying the last one).
#[derive(Debug, Clone, PartialEq)]
pub struct BehaviourOverride {
    /// The trainer.
    pub trainer: String,
    /// The behaviour: a name or a library path.
    pub behaviour: String,
    /// Its parameters, `KEY=VALUE`.
    pub sets: Vec<String>,
}

/// One role process's command line.
#[derive(Debug, Clone, PartialEq)]
pub struct RoleCommand {
    /// Which role.
    pub role: Role,
    /// The session file.
    pub session: PathBuf,
    /// The iceoryx2 namespace base.
    pub namespace: String,
    /// The trainers it serves (its execution group), in order; a recorder
    /// is given its trainer's group, and records the one `recorded` names.
    pub trainers: Vec<String>,
    /// Real time or lockstep.
    pub clock: Clock,
    /// Session length, s.
    pub duration_s: f64,
    /// Controller: write each trainer's per-cycle trace to `DIR/<trainer>.csv`.
    pub trace_dir: Option<PathBuf>,
    /// Behaviour host: start these trainers with these behaviours.
    pub behaviours: Vec<BehaviourOverride>,
    /// Recorder: the MCAP file to write.
    pub out: Option<PathBuf>,
    /// Driver: the trainers that are recorded (lockstep keeps the recorder
    /// up). Recorder: the one trainer of its group it records.
    pub recorded: Vec<String>,
    /// Behaviour host, lockstep: device time stops at this cycle until the
    /// first swap request arrives (a protocol's first moment, as
    /// `SwapRequest::hold_at_cycle` names the next); 0: no hold.
    pub hold_at_cycle: u64,
    /// Whether the loop asks for real-time scheduling.
    pub realtime: RealtimeMode,
    /// Recorder: `out` may replace an earlier recording.
    pub overwrite: bool,
}

impl RoleCommand {
    /// The arguments after the executable: `__role ROLE --session ...`.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut a: Vec<OsString> = vec![ROLE_COMMAND.into(), self.role.name().into()];
        let mut pair = |k: &str, v: OsString| {
            a.push(k.into());
            a.push(v);
        };
        pair("--session", self.session.clone().into());
        pair("--namespace", self.namespace.clone().into());
        pair(
            "--clock",
            match self.clock {
                Clock::Realtime => "realtime",
                Clock::Lockstep => "lockstep",
            }
            .into(),
        );
        pair("--duration", format!("{}", self.duration_s).into());
        pair("--realtime", self.realtime.name().into());
        for t in &self.trainers {
            pair("--trainer", t.into());
        }
        if let Some(dir) = &self.trace_dir {
            pair("--trace", dir.clone().into());
        }
        if let Some(out) = &self.out {
            pair("--out", out.clone().into());
        }
        for t in &self.recorded {
            pair("--recorded", t.into());
        }
        if self.overwrite {
            pair("--overwrite", "yes".into());
        }
        if self.hold_at_cycle != 0 {
            pair("--hold-at-cycle", self.hold_at_cycle.to_string().into());
        }
        for b in &self.behaviours {
            pair(
                "--behaviour",
                format!("{}={}", b.trainer, b.behaviour).into(),
            );
            for s in &b.sets {
                pair("--set", format!("{}={s}", b.trainer).into());
            }
        }
        a
    }

    /// Reads what [`RoleCommand::to_args`] wrote (without the executable).
    pub fn parse(args: impl IntoIterator<Item = OsString>) -> Result<Self, String> {
        let mut args = args.into_iter();
        match args.next() {
            Some(first) if first == ROLE_COMMAND => {}
            _ => return Err(format!("a role's command line starts with {ROLE_COMMAND}")),
        }
        let role = args
            .next()
            .and_then(|r| r.into_string().ok())
            .ok_or("the role's name is missing")?;
        let role = match Role::from_name(&role) {
            Some(r) if r != Role::Supervisor => r,
            _ => return Err(format!("no role {role:?}")),
        };
        let (mut session, mut namespace, mut clock, mut duration_s) = (None, None, None, None);
        let mut c = RoleCommand {
            role,
            session: PathBuf::new(),
            namespace: String::new(),
            trainers: Vec::new(),
            clock: Clock::Realtime,
            duration_s: 0.0,
            trace_dir: None,
            behaviours: Vec::new(),
            out: None,
            recorded: Vec::new(),
            hold_at_cycle: 0,
            realtime: RealtimeMode::Auto,
            overwrite: false,
        };
        while let Some(key) = args.next() {
            let key = key
                .into_string()
                .map_err(|k| format!("an option that is not text: {k:?}"))?;
            let value = args.next().ok_or(format!("{key} needs a value"))?;
            let text = || {
                value
                    .clone()
                    .into_string()
                    .map_err(|v| format!("{key} {v:?} is not text"))
            };
            match key.as_str() {
                "--session" => session = Some(PathBuf::from(value)),
                "--namespace" => namespace = Some(text()?),
                "--clock" => {
                    clock = Some(match text()?.as_str() {
                        "realtime" => Clock::Realtime,
                        "lockstep" => Clock::Lockstep,
                        other => return Err(format!("--clock {other:?}: realtime or lockstep")),
                    })
                }
                "--duration" => {
                    let v = text()?;
                    duration_s = Some(
                        v.parse::<f64>()
                            .ok()
                            .filter(|d| d.is_finite() && *d >= 0.0)
                            .ok_or(format!("--duration {v:?}: seconds, at least 0"))?,
                    );
                }
                "--realtime" => {
                    let v = text()?;
                    c.realtime = RealtimeMode::from_name(&v)
                        .ok_or(format!("--realtime {v:?}: auto, on or off"))?;
                }
                "--overwrite" => {
                    c.overwrite = match text()?.as_str() {
                        "yes" => true,
                        other => return Err(format!("--overwrite {other:?}: yes")),
                    }
                }
                "--trainer" => c.trainers.push(text()?),
                "--trace" => c.trace_dir = Some(PathBuf::from(value)),
                "--out" => c.out = Some(PathBuf::from(value)),
                "--recorded" => c.recorded.push(text()?),
                "--hold-at-cycle" => {
                    let v = text()?;
                    c.hold_at_cycle = v
                        .parse()
                        .map_err(|_| format!("--hold-at-cycle {v:?}: a cycle number"))?;
                }
                "--behaviour" => {
                    let v = text()?;
                    let (trainer, behaviour) = v
                        .split_once('=')
                        .ok_or(format!("--behaviour {v:?}: write ID=BEHAVIOUR"))?;
                    c.behaviours.push(BehaviourOverride {
                        trainer: trainer.into(),
                        behaviour: behaviour.into(),
                        sets: Vec::new(),
                    });
                }
                "--set" => {
                    let v = text()?;
                    let (trainer, set) = v
                        .split_once('=')
                        .ok_or(format!("--set {v:?}: write ID=KEY=VALUE"))?;
                    let b = c
                        .behaviours
                        .iter_mut()
                        .rev()
                        .find(|b| b.trainer == trainer)
                        .ok_or(format!("--set {v:?} before --behaviour {trainer}=..."))?;
                    b.sets.push(set.into());
                }
                other => return Err(format!("unknown option {other}")),
            }
        }
        c.session = session.ok_or("--session is missing")?;
        c.namespace = namespace.ok_or("--namespace is missing")?;
        c.clock = clock.ok_or("--clock is missing")?;
        c.duration_s = duration_s.ok_or("--duration is missing")?;
        if c.trainers.is_empty() {
            return Err("no --trainer".into());
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command() -> RoleCommand {
        RoleCommand {
            role: Role::BehaviourHost,
            session: "/lab/room 1.toml".into(),
            namespace: "tonus".into(),
            trainers: vec!["a".into(), "b".into()],
            clock: Clock::Lockstep,
            duration_s: 2.5,
            trace_dir: Some("/tmp/traces".into()),
            behaviours: vec![
                BehaviourOverride {
                    trainer: "b".into(),
                    behaviour: "lead-pipe".into(),
                    sets: vec!["updrs=3".into(), "muscle=biceps".into()],
                },
                BehaviourOverride {
                    trainer: "a".into(),
                    behaviour: "/lib/x.so".into(),
                    sets: vec![],
                },
            ],
            out: Some("/tmp/a.mcap".into()),
            recorded: vec!["a".into()],
            hold_at_cycle: 20_000,
            realtime: RealtimeMode::On,
            overwrite: true,
        }
    }

    #[test]
    fn what_is_built_reads_back_the_same() {
        let c = command();
        assert_eq!(RoleCommand::parse(c.to_args()), Ok(c));
        for role in [Role::Driver, Role::Controller, Role::Recorder] {
            let c = RoleCommand { role, ..command() };
            assert_eq!(RoleCommand::parse(c.to_args()), Ok(c));
        }
    }

    #[test]
    fn the_command_line_is_the_one_the_roles_read() {
        let args: Vec<String> = command()
            .to_args()
            .into_iter()
            .map(|a| a.into_string().unwrap())
            .collect();
        assert_eq!(
            args.join(" "),
            "__role behaviour-host --session /lab/room 1.toml --namespace tonus --clock lockstep \
             --duration 2.5 --realtime on --trainer a --trainer b --trace /tmp/traces --out /tmp/a.mcap \
             --recorded a --overwrite yes --hold-at-cycle 20000 --behaviour b=lead-pipe --set b=updrs=3 --set b=muscle=biceps \
             --behaviour a=/lib/x.so"
        );
    }

    #[test]
    fn a_broken_command_line_says_what_is_wrong() {
        let parse = |s: &str| RoleCommand::parse(s.split(' ').map(OsString::from));
        let base =
            "__role driver --session s --namespace n --clock realtime --duration 1 --trainer a";
        assert!(parse(base).is_ok());
        for (line, says) in [
            ("role driver", "starts with __role"),
            ("__role supervisor --session s", "no role"),
            ("__role pilot", "no role"),
            (
                "__role driver --session s --namespace n --clock fast --duration 1 --trainer a",
                "realtime or lockstep",
            ),
            (
                "__role driver --session s --namespace n --clock realtime --duration -1 --trainer a",
                "at least 0",
            ),
            (
                "__role behaviour-host --session s --namespace n --clock lockstep --duration 1 --trainer a --hold-at-cycle soon",
                "a cycle number",
            ),
            (
                "__role driver --session s --namespace n --clock realtime --duration 1",
                "no --trainer",
            ),
            (
                "__role driver --namespace n --clock realtime --duration 1 --trainer a",
                "--session is missing",
            ),
            ("__role driver --session", "needs a value"),
            (&format!("{base} --realtime always"), "auto, on or off"),
            (&format!("{base} --colour red"), "unknown option --colour"),
            (&format!("{base} --set a=x=1"), "before --behaviour"),
            (&format!("{base} --behaviour lead-pipe"), "ID=BEHAVIOUR"),
        ] {
            let err = parse(line).unwrap_err();
            assert!(err.contains(says), "{line}: {err}");
        }
    }
}
