//! `[backend]`: the pendulum simulated, or its Maxon RE 40 on a Maxon EPOS2
//! 50/5 over CANopen (the paper's drive: it ran the current and position
//! loops and limited the current to 2.63 A); a session chooses per trainer
//! with `[trainer.backend]`, whose keys override the profile's one by one.
//!
//! The EPOS2 runs in its position mode: each period the driver sends the
//! motor-side target of the SEE (pendulum angle plus τ_d / k) as counts of
//! the SEE's motor-side encoder, the drive's position sensor; the
//! pendulum-side encoder is the drive's second encoder input, read from
//! `aux_encoder_index` (EPOS2: 0x2020, its incremental encoder 2 counter).
//! Both count 20000 per turn (5000 pulses, quadrature) and are referenced
//! to the pendulum hanging straight down (the drive homed there).

use crate::profile::PendulumProfile;
use serde::Deserialize;
use tonus_can::BusSpec;
use tonus_canopen::cia301::{self, valid_node};
use tonus_canopen::master::{DriveConfig, Mode};
use tonus_config::{ConfigError, Key, Positive, Source};
use tonus_device::{Backend, BusFrame};

/// The longest a drive may take to come up.
const MAX_ANSWER_TIMEOUT_S: f64 = 60.0;

/// `[backend]` of the profile, or `[trainer.backend]` of a session.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackendSection {
    /// `"simulated"` (the default) or `"canopen"`.
    pub kind: Option<String>,
    /// `can0`, `vcan0` or `sim:NAME`.
    pub bus: Option<String>,
    /// The bus's bit rate, bit/s (the EPOS2's default 1 Mbit/s).
    pub bitrate_bit_s: Option<Positive>,
    /// The drive's node id, 1 to 127.
    pub node: Option<u8>,
    /// The drive, for messages.
    pub model: Option<String>,
    /// `"epos2-position"` (the default), `"epos2-current"` or `"cst"`.
    pub mode: Option<String>,
    /// The object of the pendulum-side encoder's counter.
    pub aux_encoder_index: Option<u16>,
    /// Periods without the drive's TPDOs (as a time) that latch a fault.
    pub feedback_timeout_s: Option<Positive>,
    /// How long opening the device waits for the drive to come up.
    pub answer_timeout_s: Option<Positive>,
    /// The drive's heartbeat producer time (written to 0x1017).
    pub heartbeat_ms: Option<u16>,
    /// How long without its heartbeat latches a fault.
    pub heartbeat_timeout_s: Option<Positive>,
    /// Session only: the supervisor starts `tonus can sim-drive --kind
    /// epos2` on the (virtual) bus for this trainer.
    pub simulated_drive: Option<bool>,
}

/// A validated CANopen backend, SI.
#[derive(Debug, Clone, PartialEq)]
pub struct CanopenBackend {
    /// The bus.
    pub bus: BusSpec,
    /// Its bit rate, bit/s.
    pub bitrate_bit_s: f64,
    /// The drive.
    pub drive: DriveConfig,
    /// Feedback timeout, s.
    pub feedback_timeout_s: f64,
    /// Wait for the drive to come up, s.
    pub answer_timeout_s: f64,
    /// Start the simulated drive beside the session.
    pub simulated_drive: bool,
}

impl CanopenBackend {
    /// The frames each period puts on the bus: the RPDO, SYNC, the TPDOs.
    pub fn frames(&self) -> Vec<BusFrame> {
        let node = self.drive.node;
        let rpdo = self.drive.rpdo();
        let mut f = vec![
            BusFrame {
                id: rpdo.id(node),
                bytes: rpdo.bytes() as u8,
                what: format!("RPDO1 of node {node}"),
                shared: false,
            },
            BusFrame {
                id: cia301::SYNC_ID,
                bytes: 0,
                what: "SYNC".into(),
                shared: true,
            },
        ];
        for t in self.drive.tpdos() {
            f.push(BusFrame {
                id: t.id(node),
                bytes: t.bytes() as u8,
                what: format!("TPDO{} of node {node}", t.number),
                shared: false,
            });
        }
        f
    }
}

impl BackendSection {
    /// The backend a simulated drive plays (`tonus can sim-drive`): the
    /// profile's `[backend]`, the keys at `at` of `src` over it (a
    /// session's `[trainer.backend]`), then the command line's `bus` and
    /// `node` over those.
    pub fn for_simulated_drive(
        profile: &PendulumProfile,
        src: &Source,
        at: &[Key],
        bus: Option<&str>,
        node: Option<u8>,
    ) -> Result<CanopenBackend, ConfigError> {
        let mut over: BackendSection = src.deserialize_at(at)?.unwrap_or_default();
        over.kind = Some("canopen".into());
        over.simulated_drive = None;
        if let Some(b) = bus {
            over.bus = Some(b.into());
        }
        if node.is_some() {
            over.node = node;
        }
        let base = profile.backend.clone().unwrap_or_default();
        let place = |key: &str, _, m| {
            let mut p = at.to_vec();
            p.push(Key::from(key));
            src.error_at(&p, m)
        };
        base.resolve(&over, profile, place)?
            .ok_or_else(|| src.error_at(at, "no bus: give --bus sim:NAME"))
    }

    /// This section with `over`'s keys over it, validated; None when
    /// simulated. `err(key, from_over, message)` places an error.
    pub fn resolve(
        &self,
        over: &BackendSection,
        profile: &PendulumProfile,
        err: impl Fn(&str, bool, String) -> ConfigError,
    ) -> Result<Option<CanopenBackend>, ConfigError> {
        macro_rules! pick {
            ($f:ident) => {
                (over.$f.clone().or(self.$f.clone()), over.$f.is_some())
            };
        }
        let (kind, kind_here) = pick!(kind);
        let canopen = match kind.as_deref().unwrap_or("simulated") {
            "simulated" => false,
            "canopen" => true,
            other => {
                return Err(err(
                    "kind",
                    kind_here,
                    format!("unknown backend {other:?}: \"simulated\" or \"canopen\""),
                ));
            }
        };
        let (bus, bus_here) = pick!(bus);
        let bus = match bus {
            Some(b) => Some(BusSpec::parse(&b).map_err(|m| err("bus", bus_here, m))?),
            None => None,
        };
        let (node, node_here) = pick!(node);
        let node = node.unwrap_or(1);
        if !valid_node(node) {
            return Err(err(
                "node",
                node_here,
                format!("a CANopen node id is 1 to 127 (got {node})"),
            ));
        }
        let (mode, mode_here) = pick!(mode);
        let mode = match mode.as_deref() {
            None => Mode::Epos2Position,
            Some(m) => Mode::parse(m).ok_or_else(|| {
                err(
                    "mode",
                    mode_here,
                    format!("unknown mode {m:?}: \"epos2-position\", \"epos2-current\" or \"cst\""),
                )
            })?,
        };
        if mode != Mode::Epos2Position {
            return Err(err(
                "mode",
                mode_here,
                format!(
                    "the elbow pendulum's controller commands the motor's position: mode \
                     \"epos2-position\" (got {:?})",
                    mode.name()
                ),
            ));
        }
        let period = profile.device.period_s();
        let (feedback, fb_here) = pick!(feedback_timeout_s);
        let feedback_timeout_s = feedback.map_or(0.005, Positive::get);
        if !(period..=0.1).contains(&feedback_timeout_s) {
            return Err(err(
                "feedback_timeout_s",
                fb_here,
                format!(
                    "{} s: at least one period ({} s), at most 0.1 s (a drive silent longer \
                     is not controlled)",
                    tonus_config::sig6(feedback_timeout_s),
                    tonus_config::sig6(period)
                ),
            ));
        }
        let (answer, answer_here) = pick!(answer_timeout_s);
        let answer_timeout_s = answer.map_or(1.0, Positive::get);
        if answer_timeout_s > MAX_ANSWER_TIMEOUT_S {
            return Err(err(
                "answer_timeout_s",
                answer_here,
                format!(
                    "{} s: a drive comes up within a minute or not at all",
                    tonus_config::sig6(answer_timeout_s)
                ),
            ));
        }
        let (hb, hb_here) = pick!(heartbeat_ms);
        let heartbeat_ms = hb.unwrap_or(100);
        if heartbeat_ms == 0 {
            return Err(err(
                "heartbeat_ms",
                hb_here,
                "0 turns the drive's heartbeat off, and nothing would see a lost drive: \
                 at least 1 ms"
                    .into(),
            ));
        }
        let (hb_timeout, hbt_here) = pick!(heartbeat_timeout_s);
        let heartbeat_timeout_s =
            hb_timeout.map_or(3.0 * f64::from(heartbeat_ms) * 1e-3, Positive::get);
        if heartbeat_timeout_s <= f64::from(heartbeat_ms) * 1e-3 {
            return Err(err(
                "heartbeat_timeout_s",
                hbt_here,
                format!(
                    "{} s is not longer than the heartbeat's own {heartbeat_ms} ms: every \
                     heartbeat would be late",
                    tonus_config::sig6(heartbeat_timeout_s)
                ),
            ));
        }
        let (bitrate, _) = pick!(bitrate_bit_s);
        let bitrate_bit_s = bitrate.map_or(1_000_000.0, Positive::get);
        let (simulated_drive, sd_here) = pick!(simulated_drive);
        let simulated_drive = simulated_drive.unwrap_or(false);
        if simulated_drive && !(canopen && matches!(bus, Some(BusSpec::Virtual(_)))) {
            return Err(err(
                "simulated_drive",
                sd_here,
                "the simulated drive needs kind = \"canopen\" on a virtual bus (bus = \"sim:NAME\")"
                    .into(),
            ));
        }
        if !canopen {
            return Ok(None);
        }
        let Some(bus) = bus else {
            return Err(err(
                "kind",
                kind_here,
                "kind = \"canopen\" needs bus = \"can0\" (an adapter) or \"sim:NAME\" (a virtual bus)"
                    .into(),
            ));
        };
        let cpr = f64::from(profile.sensors.counts_per_rev);
        let aux = pick!(aux_encoder_index).0.unwrap_or(0x2020);
        Ok(Some(CanopenBackend {
            bus,
            bitrate_bit_s,
            drive: DriveConfig {
                model: pick!(model).0.unwrap_or_else(|| "EPOS2".into()),
                node,
                mode,
                counts_per_rev: cpr,
                aux_encoder: Some((aux, 0, cpr)),
                current_limit_a: profile.motor.current_limit_a.get(),
                rated_torque_nm: profile.motor.torque_limit_nm.get(),
                heartbeat_ms,
                heartbeat_timeout_periods: (heartbeat_timeout_s / period).round() as u64,
            },
            feedback_timeout_s,
            answer_timeout_s,
            simulated_drive,
        }))
    }
}

impl PendulumProfile {
    /// The backend of the profile with a session's `[trainer.backend]` at
    /// `at` over it: None when simulated.
    pub fn canopen_backend(
        &self,
        session: &Source,
        at: &[Key],
    ) -> Result<Option<CanopenBackend>, ConfigError> {
        let over: BackendSection = session.deserialize_at(at)?.unwrap_or_default();
        let base = self.backend.clone().unwrap_or_default();
        base.resolve(&over, self, |key, here, message| {
            let mut p = at.to_vec();
            if here {
                p.push(Key::from(key));
            }
            session.error_at(&p, message)
        })
    }

    /// The backend as the runtime lists it.
    pub fn backend_of(&self, session: &Source, at: &[Key]) -> Result<Backend, ConfigError> {
        Ok(match self.canopen_backend(session, at)? {
            None => Backend::simulated(),
            Some(b) => Backend {
                kind: "canopen".into(),
                bus: Some(b.bus.to_string()),
                bitrate_bit_s: b.bitrate_bit_s,
                drive: format!("{} node {}", b.drive.model, b.drive.node),
                simulated_drive: b.simulated_drive.then(|| "epos2".to_string()),
                frames: b.frames(),
            },
        })
    }
}
