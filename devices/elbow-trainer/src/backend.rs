//! `[backend]`: the trainer simulated, or its M3508 on a C620 drive over
//! CAN; a session chooses per trainer with `[trainer.backend]`, whose keys
//! override the profile's one by one.

use crate::profile::ElbowProfile;
use serde::Deserialize;
use tonus_can::BusSpec;
use tonus_can::c620;
use tonus_config::{ConfigError, Finite, Key, Positive, Source};
use tonus_device::{Backend, BusFrame};

/// The C620 sends its feedback every millisecond.
const C620_FEEDBACK_PERIOD_S: f64 = 0.001;
/// The longest a drive may take to answer at start.
const MAX_ANSWER_TIMEOUT_S: f64 = 60.0;
/// The hottest a small motor's windings are rated for (insulation class F).
const MAX_WINDING_C: f64 = 155.0;

/// `[backend]` of the profile, or `[trainer.backend]` of a session.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackendSection {
    /// `"simulated"` (the default) or `"c620"`.
    pub kind: Option<String>,
    /// `can0`, `vcan0` or `sim:NAME`.
    pub bus: Option<String>,
    /// The drive's id, 1 to 8, as set on the C620.
    pub drive_id: Option<u8>,
    /// Cycles without the drive's feedback (as a time) that latch a fault.
    pub feedback_timeout_s: Option<Positive>,
    /// How long opening the device waits for the drive's first feedback.
    pub answer_timeout_s: Option<Positive>,
    /// The motor temperature the drive reports above which the output ramps
    /// down and faults.
    pub temperature_limit_c: Option<Positive>,
    /// The frame that carries the elbow's absolute encoder.
    pub joint_encoder_id: Option<u32>,
    /// Its first byte.
    pub joint_encoder_byte: Option<u8>,
    /// How many bytes, big-endian, unsigned: 2, 3 or 4.
    pub joint_encoder_bytes: Option<u8>,
    /// Counts per turn of the elbow.
    pub joint_encoder_counts_per_rev: Option<u32>,
    /// The elbow angle at count 0.
    pub joint_encoder_zero_deg: Option<Finite>,
    /// Session only: the supervisor starts `tonus can sim-motor` on the
    /// (virtual) bus for this trainer.
    pub simulated_drive: Option<bool>,
}

/// A validated C620 backend, SI.
#[derive(Debug, Clone, PartialEq)]
pub struct CanBackend {
    /// The bus.
    pub bus: BusSpec,
    /// Drive id, 1-8.
    pub drive_id: u8,
    /// Feedback timeout, s.
    pub feedback_timeout_s: f64,
    /// Wait for the first feedback, s.
    pub answer_timeout_s: f64,
    /// Temperature limit, °C.
    pub temperature_limit_c: f64,
    /// The joint encoder's frame.
    pub encoder: JointEncoder,
    /// Start the simulated drive beside the session.
    pub simulated_drive: bool,
}

/// Where the elbow's absolute encoder sits in its frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointEncoder {
    /// The frame's identifier (11 bits).
    pub id: u32,
    /// First byte.
    pub byte: usize,
    /// Bytes, big-endian.
    pub bytes: usize,
    /// Counts per turn.
    pub counts_per_rev: u32,
    /// Elbow angle at count 0, rad.
    pub zero_rad: f64,
}

impl JointEncoder {
    /// The elbow angle, rad, in the turn centred on the zero, from a frame
    /// with this encoder's id (None: too short).
    pub fn angle(&self, data: &[u8]) -> Option<f64> {
        let raw = data.get(self.byte..self.byte + self.bytes)?;
        let counts = raw.iter().fold(0u64, |a, &b| (a << 8) | u64::from(b));
        let turn = f64::from(self.counts_per_rev);
        let mut a =
            (counts % u64::from(self.counts_per_rev)) as f64 * core::f64::consts::TAU / turn;
        if a > core::f64::consts::PI {
            a -= core::f64::consts::TAU;
        }
        Some(self.zero_rad + a)
    }

    /// The frame's data for an elbow at `angle_rad` (the simulated drive's).
    pub fn encode(&self, angle_rad: f64) -> [u8; 8] {
        let turn = f64::from(self.counts_per_rev);
        let counts = ((angle_rad - self.zero_rad) / core::f64::consts::TAU * turn).round();
        let counts = counts.rem_euclid(turn) as u64;
        let mut d = [0u8; 8];
        for i in 0..self.bytes {
            d[self.byte + i] = (counts >> (8 * (self.bytes - 1 - i))) as u8;
        }
        d
    }
}

impl BackendSection {
    /// The backend a simulated drive plays (`tonus can sim-drive`): the
    /// profile's `[backend]`, the keys at `at` of `src` over it (a
    /// session's `[trainer.backend]`), then the command line's `bus` and
    /// `drive_id` over those.
    pub fn for_simulated_drive(
        profile: &ElbowProfile,
        src: &Source,
        at: &[Key],
        bus: Option<&str>,
        drive_id: Option<u8>,
    ) -> Result<CanBackend, ConfigError> {
        let mut over: BackendSection = src.deserialize_at(at)?.unwrap_or_default();
        over.kind = Some("c620".into());
        over.simulated_drive = None;
        if let Some(b) = bus {
            over.bus = Some(b.into());
        }
        if drive_id.is_some() {
            over.drive_id = drive_id;
        }
        let base = profile.backend.clone().unwrap_or_default();
        let place = |key: &str, _, m| {
            let mut p = at.to_vec();
            p.push(Key::from(key));
            src.error_at(&p, m)
        };
        base.resolve(&over, profile.sensors.joint_encoder_bits, place)?
            .ok_or_else(|| src.error_at(at, "no bus: give --bus sim:NAME"))
    }

    /// This section with `over`'s keys over it, validated; None when
    /// simulated. `err(key, from_over, message)` places an error.
    pub fn resolve(
        &self,
        over: &BackendSection,
        joint_encoder_bits: u32,
        err: impl Fn(&str, bool, String) -> ConfigError,
    ) -> Result<Option<CanBackend>, ConfigError> {
        macro_rules! pick {
            ($f:ident) => {
                (over.$f.clone().or(self.$f.clone()), over.$f.is_some())
            };
        }
        let (kind, kind_here) = pick!(kind);
        let c620 = match kind.as_deref().unwrap_or("simulated") {
            "simulated" => false,
            "c620" => true,
            other => {
                return Err(err(
                    "kind",
                    kind_here,
                    format!("unknown backend {other:?}: \"simulated\" or \"c620\""),
                ));
            }
        };
        let (bus, bus_here) = pick!(bus);
        let bus = match bus {
            Some(b) => Some(BusSpec::parse(&b).map_err(|m| err("bus", bus_here, m))?),
            None => None,
        };
        let (drive_id, id_here) = pick!(drive_id);
        let drive_id = drive_id.unwrap_or(1);
        if !c620::valid_drive(drive_id) {
            return Err(err(
                "drive_id",
                id_here,
                format!("a C620's id is 1 to 8 (got {drive_id})"),
            ));
        }
        let (feedback, fb_here) = pick!(feedback_timeout_s);
        let feedback_timeout_s = feedback.map_or(0.005, Positive::get);
        if feedback_timeout_s > 0.1 {
            return Err(err(
                "feedback_timeout_s",
                fb_here,
                format!(
                    "{} s is too long: a drive silent for more than 0.1 s is not controlled",
                    tonus_config::sig6(feedback_timeout_s)
                ),
            ));
        }
        if feedback_timeout_s < C620_FEEDBACK_PERIOD_S {
            return Err(err(
                "feedback_timeout_s",
                fb_here,
                format!(
                    "{} s is shorter than the C620's feedback period ({C620_FEEDBACK_PERIOD_S} s): \
                     it would latch a fault between two frames",
                    tonus_config::sig6(feedback_timeout_s)
                ),
            ));
        }
        let (answer, answer_here) = pick!(answer_timeout_s);
        let answer_timeout_s = answer.map_or(0.5, Positive::get);
        if !(C620_FEEDBACK_PERIOD_S..=MAX_ANSWER_TIMEOUT_S).contains(&answer_timeout_s) {
            return Err(err(
                "answer_timeout_s",
                answer_here,
                format!(
                    "{} s: a drive answers within a minute or not at all, and not before its first \
                     frame; from {C620_FEEDBACK_PERIOD_S} to {MAX_ANSWER_TIMEOUT_S} s",
                    tonus_config::sig6(answer_timeout_s)
                ),
            ));
        }
        let (temperature, t_here) = pick!(temperature_limit_c);
        let temperature_limit_c = temperature.map_or(80.0, Positive::get);
        if temperature_limit_c > MAX_WINDING_C {
            return Err(err(
                "temperature_limit_c",
                t_here,
                format!(
                    "{} °C is beyond what a motor's windings survive (insulation class F, \
                     {MAX_WINDING_C} °C): the derate would never act; at most that",
                    tonus_config::sig6(temperature_limit_c)
                ),
            ));
        }
        let (eid, eid_here) = pick!(joint_encoder_id);
        let id = eid.unwrap_or(0x301);
        if id > 0x7FF || (0x1FF..=0x208).contains(&id) {
            return Err(err(
                "joint_encoder_id",
                eid_here,
                format!(
                    "{id:#x} must be an 11-bit identifier (at most 0x7ff) outside the C620's 0x1ff-0x208"
                ),
            ));
        }
        let (bytes, bytes_here) = pick!(joint_encoder_bytes);
        let bytes = bytes.unwrap_or(2);
        if !(2..=4).contains(&bytes) {
            return Err(err(
                "joint_encoder_bytes",
                bytes_here,
                format!("must be 2, 3 or 4 (got {bytes})"),
            ));
        }
        let (byte, byte_here) = pick!(joint_encoder_byte);
        let byte = byte.unwrap_or(0);
        if usize::from(byte) + usize::from(bytes) > 8 {
            return Err(err(
                "joint_encoder_byte",
                byte_here,
                format!("{bytes} bytes from byte {byte} run past the frame's 8"),
            ));
        }
        let (cpr, cpr_here) = pick!(joint_encoder_counts_per_rev);
        let counts_per_rev = cpr.unwrap_or(1 << joint_encoder_bits.min(31));
        if counts_per_rev < 4 || u64::from(counts_per_rev) > 1u64 << (8 * u32::from(bytes)) {
            return Err(err(
                "joint_encoder_counts_per_rev",
                cpr_here,
                format!(
                    "{counts_per_rev} counts do not fit {bytes} bytes (at least 4, at most 2^{})",
                    8 * bytes
                ),
            ));
        }
        let zero_rad = pick!(joint_encoder_zero_deg)
            .0
            .map_or(0.0, |z| z.get().to_radians());
        let (simulated_drive, sd_here) = pick!(simulated_drive);
        let simulated_drive = simulated_drive.unwrap_or(false);
        if simulated_drive && !(c620 && matches!(bus, Some(BusSpec::Virtual(_)))) {
            return Err(err(
                "simulated_drive",
                sd_here,
                "the simulated drive needs kind = \"c620\" on a virtual bus (bus = \"sim:NAME\")"
                    .into(),
            ));
        }
        if !c620 {
            return Ok(None);
        }
        let Some(bus) = bus else {
            return Err(err(
                "kind",
                kind_here,
                "kind = \"c620\" needs bus = \"can0\" (an adapter) or \"sim:NAME\" (a virtual bus)"
                    .into(),
            ));
        };
        Ok(Some(CanBackend {
            bus,
            drive_id,
            feedback_timeout_s,
            answer_timeout_s,
            temperature_limit_c,
            encoder: JointEncoder {
                id,
                byte: usize::from(byte),
                bytes: usize::from(bytes),
                counts_per_rev,
                zero_rad,
            },
            simulated_drive,
        }))
    }
}

impl ElbowProfile {
    /// The backend of the profile with a session's `[trainer.backend]` at
    /// `at` over it: None when simulated. (The profile's own section was
    /// checked when it loaded; an error here points at the session.)
    pub fn can_backend(
        &self,
        session: &Source,
        at: &[Key],
    ) -> Result<Option<CanBackend>, ConfigError> {
        let over: BackendSection = session.deserialize_at(at)?.unwrap_or_default();
        let base = self.backend.clone().unwrap_or_default();
        base.resolve(
            &over,
            self.sensors.joint_encoder_bits,
            |key, here, message| {
                let mut p = at.to_vec();
                if here {
                    p.push(Key::from(key));
                }
                session.error_at(&p, message)
            },
        )
    }

    /// The backend as the runtime lists it, with the frames each period
    /// puts on its 1 Mbit/s bus: the set-point frame (shared by drives 1-4,
    /// or 5-8), the drive's feedback and the encoder's frame.
    pub fn backend_of(&self, session: &Source, at: &[Key]) -> Result<Backend, ConfigError> {
        Ok(match self.can_backend(session, at)? {
            None => Backend::simulated(),
            Some(b) => {
                let (setpoints, _) = c620::setpoint_slot(b.drive_id);
                let frame = |id: u32, bytes: usize, what: String, shared: bool| BusFrame {
                    id,
                    bytes: bytes as u8,
                    what,
                    shared,
                };
                Backend {
                    kind: "c620".into(),
                    bus: Some(b.bus.to_string()),
                    bitrate_bit_s: c620::BITRATE_BIT_S,
                    drive: format!("C620 drive {}", b.drive_id),
                    simulated_drive: b.simulated_drive.then(|| "c620".to_string()),
                    frames: vec![
                        frame(setpoints, 8, "C620 set-points".into(), true),
                        frame(
                            c620::feedback_id(b.drive_id),
                            8,
                            format!("C620 drive {} feedback", b.drive_id),
                            false,
                        ),
                        frame(
                            b.encoder.id,
                            b.encoder.byte + b.encoder.bytes,
                            "the elbow's encoder".into(),
                            false,
                        ),
                    ],
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_joint_encoder_reads_its_bytes_big_endian() {
        let e = JointEncoder {
            id: 0x301,
            byte: 1,
            bytes: 2,
            counts_per_rev: 65536,
            zero_rad: 0.0,
        };
        // 90 deg = a quarter turn = 16384 = 0x4000, in bytes 1-2.
        let d = e.encode(core::f64::consts::FRAC_PI_2);
        assert_eq!(d, [0, 0x40, 0x00, 0, 0, 0, 0, 0]);
        assert!((e.angle(&d).unwrap() - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // 150 deg: 27306.67 counts -> 27307 = 0x6AAB.
        let d = e.encode(150f64.to_radians());
        assert_eq!(d[1..3], [0x6A, 0xAB]);
        assert!((e.angle(&d).unwrap().to_degrees() - 150.0).abs() < 360.0 / 65536.0);
        // Past half a turn from the zero it reads negative: -10 deg.
        let d = e.encode(-10f64.to_radians());
        assert!((e.angle(&d).unwrap().to_degrees() + 10.0).abs() < 0.01);
        assert_eq!(e.angle(&[0, 1]), None);
        let three = JointEncoder {
            bytes: 3,
            byte: 0,
            counts_per_rev: 1 << 20,
            ..e
        };
        assert_eq!(three.encode(core::f64::consts::PI)[..3], [0x08, 0x00, 0x00]);
    }
}
