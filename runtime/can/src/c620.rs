//! The frames of DJI's C620 drive (the M3508 motor's), at 1 Mbit/s.
//!
//! From the drive's user guide (RoboMaster C620 Brushless DC Motor Speed
//! Controller, "CAN communication protocol"):
//!
//! - **Set-points**, sent by the controller: identifier 0x200 for drives 1
//!   to 4, 0x1FF for drives 5 to 8; eight bytes, one big-endian `int16` per
//!   drive in id order (drive 1 or 5 in bytes 0-1, ...). −16384..16384 is
//!   −20..20 A of torque current.
//! - **Feedback**, sent by drive n at 1 kHz: identifier 0x200 + n; bytes
//!   0-1 the rotor angle, 0..8191 for one mechanical turn of the rotor
//!   (before the gearbox); bytes 2-3 the rotor speed, rpm, signed; bytes
//!   4-5 the actual torque current, the set-point's scale; byte 6 the
//!   motor's temperature, °C; byte 7 unused. All big-endian.
//!
//! ```
//! use tonus_can::c620::{Feedback, setpoints, raw_from_amps};
//! let f = setpoints(0x200, [raw_from_amps(1.0), raw_from_amps(-20.0), 0, 0]);
//! assert_eq!(f.bytes(), &[0x03, 0x33, 0xC0, 0x00, 0, 0, 0, 0]);
//! let fb = Feedback::decode(&tonus_can::Frame::new(0x201, &[0x1F, 0xFF, 0xFF, 0x9C, 0x00, 0x00, 36, 0])).unwrap();
//! assert_eq!((fb.drive, fb.angle, fb.speed_rpm, fb.temperature_c), (1, 8191, -100, 36));
//! ```

use crate::drive::{self, Drive, Setpoint, Taken};
use crate::{Bus, BusError, Frame};
use core::f64::consts::TAU;

/// The C620's bus runs at 1 Mbit/s.
pub const BITRATE_BIT_S: f64 = 1_000_000.0;
/// Set-point units per ampere: 16384 for 20 A.
pub const RAW_PER_AMP: f64 = 16384.0 / 20.0;
/// The largest set-point, ±20 A.
pub const RAW_MAX: i16 = 16384;
/// Rotor angle counts per mechanical turn (13 bits).
pub const COUNTS_PER_TURN: u16 = 8192;
/// The identifier of the set-points of drives 1 to 4.
pub const SETPOINTS_1_TO_4: u32 = 0x200;
/// The identifier of the set-points of drives 5 to 8.
pub const SETPOINTS_5_TO_8: u32 = 0x1FF;

/// Drive ids are 1 to 8 (the drive's own setting).
pub fn valid_drive(id: u8) -> bool {
    (1..=8).contains(&id)
}

/// The set-point frame that carries drive `id` (1-8), and its slot in it.
pub fn setpoint_slot(id: u8) -> (u32, usize) {
    let slot = usize::from(id.saturating_sub(1) % 4);
    if id <= 4 {
        (SETPOINTS_1_TO_4, slot)
    } else {
        (SETPOINTS_5_TO_8, slot)
    }
}

/// The feedback identifier of drive `id`.
pub fn feedback_id(id: u8) -> u32 {
    0x200 + u32::from(id)
}

/// The set-point for `amps`, rounded, within ±20 A (a NaN: 0).
pub fn raw_from_amps(amps: f64) -> i16 {
    if amps.is_nan() {
        return 0;
    }
    (amps * RAW_PER_AMP)
        .round()
        .clamp(-f64::from(RAW_MAX), f64::from(RAW_MAX)) as i16
}

/// The current of a set-point or feedback value, A.
pub fn amps_from_raw(raw: i16) -> f64 {
    f64::from(raw) / RAW_PER_AMP
}

/// A set-point frame (`base` 0x200 or 0x1FF) with four drives' values.
pub fn setpoints(base: u32, raw: [i16; 4]) -> Frame {
    let mut data = [0u8; 8];
    for (i, r) in raw.iter().enumerate() {
        data[2 * i..2 * i + 2].copy_from_slice(&r.to_be_bytes());
    }
    Frame::new(base, &data)
}

/// The set-point of drive `id` in `frame`, if the frame carries it.
pub fn setpoint_of(frame: &Frame, id: u8) -> Option<i16> {
    let (base, slot) = setpoint_slot(id);
    (frame.raw_id() == base && !frame.is_error() && frame.len == 8)
        .then(|| i16::from_be_bytes([frame.data[2 * slot], frame.data[2 * slot + 1]]))
}

/// One feedback frame, as the drive reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Feedback {
    /// The drive's id, 1-8.
    pub drive: u8,
    /// Rotor angle, 0..8191 per mechanical turn of the rotor.
    pub angle: u16,
    /// Rotor speed, rpm.
    pub speed_rpm: i16,
    /// Actual torque current, set-point units ([`amps_from_raw`]).
    pub current: i16,
    /// Motor temperature, °C.
    pub temperature_c: u8,
}

impl Feedback {
    /// Reads a feedback frame (identifier 0x201-0x208, eight bytes).
    pub fn decode(frame: &Frame) -> Option<Self> {
        let id = frame.raw_id();
        if frame.is_error() || frame.len != 8 || !(0x201..=0x208).contains(&id) {
            return None;
        }
        let d = &frame.data;
        Some(Self {
            drive: (id - 0x200) as u8,
            angle: u16::from_be_bytes([d[0], d[1]]),
            speed_rpm: i16::from_be_bytes([d[2], d[3]]),
            current: i16::from_be_bytes([d[4], d[5]]),
            temperature_c: d[6],
        })
    }

    /// The frame that carries it.
    pub fn encode(&self) -> Frame {
        let mut d = [0u8; 8];
        d[0..2].copy_from_slice(&(self.angle % COUNTS_PER_TURN).to_be_bytes());
        d[2..4].copy_from_slice(&self.speed_rpm.to_be_bytes());
        d[4..6].copy_from_slice(&self.current.to_be_bytes());
        d[6] = self.temperature_c;
        Frame::new(feedback_id(self.drive), &d)
    }
}

/// The rotor's angle over many turns from the wrapping 13-bit reading: a
/// jump of more than half a turn between two readings is a wrap (at 1 kHz
/// that is 30,000 rpm, three times an M3508's top speed).
#[derive(Debug, Clone, Copy, Default)]
pub struct Turns {
    last: Option<u16>,
    counts: i64,
}

impl Turns {
    /// The angle of the last reading, counts (0 before the first).
    pub fn counts(&self) -> i64 {
        self.counts
    }

    /// Takes a reading; returns the rotor angle since the first reading's
    /// turn began, in counts.
    pub fn update(&mut self, angle: u16) -> i64 {
        let angle = angle % COUNTS_PER_TURN;
        let half = i64::from(COUNTS_PER_TURN / 2);
        let full = i64::from(COUNTS_PER_TURN);
        match self.last {
            None => self.counts = i64::from(angle),
            Some(last) => {
                let mut delta = i64::from(angle) - i64::from(last);
                if delta > half {
                    delta -= full;
                } else if delta < -half {
                    delta += full;
                }
                self.counts += delta;
            }
        }
        self.last = Some(angle);
        self.counts
    }
}

/// A C620 behind the drive interface: current set-points, the rotor's
/// angle counted over turns, its speed, current and temperature.
pub struct C620 {
    id: u8,
    current_limit_a: f64,
    turns: Turns,
    feedback: Option<drive::Feedback>,
}

impl C620 {
    /// Drive `id` (1-8), its current held within ±`current_limit_a`.
    pub fn new(id: u8, current_limit_a: f64) -> Self {
        Self {
            id,
            current_limit_a,
            turns: Turns::default(),
            feedback: None,
        }
    }

    fn send_amps(&mut self, bus: &mut dyn Bus, amps: f64) -> Result<(), BusError> {
        let raw = raw_from_amps(amps.clamp(-self.current_limit_a, self.current_limit_a));
        let (id, slot) = setpoint_slot(self.id);
        let mut values = [0i16; 4];
        values[slot] = raw;
        bus.send(&setpoints(id, values))
    }
}

impl Drive for C620 {
    fn describe(&self) -> String {
        format!("C620 drive {}", self.id)
    }

    /// A zero set-point: the drive streams its feedback anyway; a lockstep
    /// simulated drive answers it.
    fn begin(&mut self, bus: &mut dyn Bus) -> Result<(), BusError> {
        self.send_amps(bus, 0.0)
    }

    fn ready(&self) -> bool {
        self.feedback.is_some()
    }

    fn waiting_for(&self, bus: &str, within_s: f64) -> String {
        format!(
            "no C620 drive {id} answers on {bus} (no frame {:#x} within {within_s} s): \
             is the drive powered, on this bus, and set to id {id}? \
             (`tonus can probe --bus {bus}` lists the drives that answer)",
            feedback_id(self.id),
            id = self.id,
        )
    }

    /// A current set-point; anything else (the C620 takes current only) is
    /// zero.
    fn send(&mut self, bus: &mut dyn Bus, setpoint: Setpoint) -> Result<(), BusError> {
        let amps = match setpoint {
            Setpoint::Current(a) => a,
            _ => 0.0,
        };
        self.send_amps(bus, amps)
    }

    fn take(&mut self, frame: &Frame, _: &mut dyn Bus) -> Taken {
        match Feedback::decode(frame).filter(|f| f.drive == self.id) {
            Some(fb) => {
                let counts = self.turns.update(fb.angle) as f64;
                self.feedback = Some(drive::Feedback {
                    position_rad: counts * TAU / f64::from(COUNTS_PER_TURN),
                    velocity_rad_s: f64::from(fb.speed_rpm) * TAU / 60.0,
                    current_a: amps_from_raw(fb.current),
                    temperature_c: Some(f64::from(fb.temperature_c)),
                    aux_position_rad: None,
                });
                Taken::Feedback
            }
            None => Taken::Other,
        }
    }

    fn feedback(&self) -> Option<drive::Feedback> {
        self.feedback
    }

    /// A zero set-point.
    fn stop(&mut self, bus: &mut dyn Bus) {
        let _ = self.send_amps(bus, 0.0);
    }
}

/// What `tonus can dump` prints after a frame it knows.
pub fn describe(frame: &Frame) -> Option<String> {
    if frame.is_error() {
        return Some(crate::describe_error(frame.id & 0x1FFF_FFFF));
    }
    if let Some(f) = Feedback::decode(frame) {
        return Some(format!(
            "C620 drive {} feedback: angle {} ({:.1} deg of the rotor), {} rpm, {:+.3} A, {} degC",
            f.drive,
            f.angle,
            f64::from(f.angle) * 360.0 / f64::from(COUNTS_PER_TURN),
            f.speed_rpm,
            amps_from_raw(f.current),
            f.temperature_c
        ));
    }
    let id = frame.raw_id();
    if (id == SETPOINTS_1_TO_4 || id == SETPOINTS_5_TO_8)
        && frame.len == 8
        && frame.id & crate::EFF_FLAG == 0
    {
        let first = if id == SETPOINTS_1_TO_4 { 1 } else { 5 };
        let amps: Vec<String> = (0..4u8)
            .map(|i| {
                let raw = setpoint_of(frame, first + i).unwrap_or(0);
                format!("{}: {:+.3} A", first + i, amps_from_raw(raw))
            })
            .collect();
        return Some(format!("C620 set-points, drive {}", amps.join(", ")));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_points_by_hand() {
        // 1 A = 819.2 -> 819 = 0x0333; -20 A = -16384 = 0xC000; 20.5 A clamps to 0x4000.
        let f = setpoints(
            0x200,
            [
                raw_from_amps(1.0),
                raw_from_amps(-20.0),
                raw_from_amps(20.5),
                -1,
            ],
        );
        assert_eq!(f.id, 0x200);
        assert_eq!(f.bytes(), &[0x03, 0x33, 0xC0, 0x00, 0x40, 0x00, 0xFF, 0xFF]);
        assert_eq!(setpoint_of(&f, 1), Some(819));
        assert_eq!(setpoint_of(&f, 3), Some(16384));
        assert_eq!(setpoint_of(&f, 4), Some(-1));
        assert_eq!(setpoint_of(&f, 5), None);
        assert_eq!(raw_from_amps(-1e9), -16384);
        assert_eq!(raw_from_amps(f64::NAN), 0);
        assert_eq!(setpoint_slot(1), (0x200, 0));
        assert_eq!(setpoint_slot(4), (0x200, 3));
        assert_eq!(setpoint_slot(5), (0x1FF, 0));
        assert_eq!(setpoint_slot(8), (0x1FF, 3));
        let g = setpoints(0x1FF, [0, 0, 0x1234, 0]);
        assert_eq!(g.bytes()[4..6], [0x12, 0x34]);
        assert_eq!(setpoint_of(&g, 7), Some(0x1234));
        assert!((amps_from_raw(16384) - 20.0).abs() < 1e-12);
    }

    #[test]
    fn feedback_by_hand() {
        // Drive 3: angle 4096 (0x1000), -1 rpm (0xFFFF), current -819 (0xFCCD), 40 degC.
        let frame = Frame::new(0x203, &[0x10, 0x00, 0xFF, 0xFF, 0xFC, 0xCD, 40, 0]);
        let f = Feedback::decode(&frame).unwrap();
        assert_eq!(
            f,
            Feedback {
                drive: 3,
                angle: 4096,
                speed_rpm: -1,
                current: -819,
                temperature_c: 40
            }
        );
        assert_eq!(f.encode(), frame);
        assert_eq!(Feedback::decode(&Frame::new(0x209, &[0; 8])), None);
        assert_eq!(Feedback::decode(&Frame::new(0x201, &[0; 7])), None);
        assert_eq!(Feedback::decode(&Frame::error(crate::ERR_BUSOFF)), None);
        assert!(
            describe(&frame)
                .unwrap()
                .contains("drive 3 feedback: angle 4096 (180.0 deg")
        );
        assert!(
            describe(&Frame::error(crate::ERR_BUSOFF))
                .unwrap()
                .contains("bus-off")
        );
        assert!(describe(&Frame::new(0x300, &[1])).is_none());
    }

    #[test]
    fn the_angle_unwraps_across_turns_both_ways() {
        let mut t = Turns::default();
        assert_eq!(t.update(8000), 8000);
        assert_eq!(t.update(100), 8192 + 100); // forward across 8191 -> 0
        assert_eq!(t.update(8100), 8100); // back across 0
        assert_eq!(t.update(4200), 4200); // less than half a turn back: no wrap
        assert_eq!(t.update(8), 8200); // 4192 back is more than half a turn: 4000 forward
        let mut u = Turns::default();
        u.update(0);
        let mut x = 0i64;
        for _ in 0..100 {
            x -= 3000;
            u.update(x.rem_euclid(8192) as u16);
        }
        assert_eq!(u.update(x.rem_euclid(8192) as u16), -300_000);
    }
}
