//! The simulated C620 and M3508 with the trainer's plant behind them, on a
//! bus: `tonus can sim-drive --kind c620`. It answers the drive's set-point
//! frames with the drive's feedback frames and the elbow encoder's,
//! quantized as the real ones report (the rotor's 13-bit angle, whole rpm, the current's
//! 1/819.2 A, whole °C; the encoder's counts), so a session runs the
//! hardware backend end to end on any machine.
//!
//! - **Real time**: on its own 1 kHz clock, as the drive streams; the plant
//!   advances while set-points flow (one within the last three periods),
//!   so the person waits while nobody commands the drive.
//! - **Lockstep**: one period per set-point frame, answered at once (the
//!   first one, the driver's probe, is answered before time passes), so
//!   the tests over the wire are deterministic.
//!
//! Faults a test can inject at a time of the plant: the drive falls silent,
//! the bus goes off (an error frame, then silence), the motor overheats.
//!
//! Its own guard, in real time: once set-points have flowed, none for
//! [`SimDrive::SETPOINT_TIMEOUT_S`] (a driver killed before it could send
//! its zero) turns the current to zero, and the feedback says so. (Assumed:
//! the C620's manual states no such timeout; check the drive on the bench
//! before relying on it, and see the README's hardware section.)

use crate::backend::CanBackend;
use crate::examiner::Operator;
use crate::plant::Plant;
use crate::profile::ElbowProfile;
use core::f64::consts::TAU;
use tonus_can::c620::{self, Feedback};
use tonus_can::{Bus, ERR_BUSOFF, Frame};
use tonus_ipc::clock::{Periodic, monotonic_ns};

/// A fault the simulated drive plays at a time of its plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Injection {
    /// It stops sending (a cut wire, a drive that lost power).
    Silent,
    /// An error frame reports bus-off, then nothing more is sent.
    BusOff,
    /// The motor's temperature jumps to [`SimDrive::HOT_C`].
    Overheat,
}

impl Injection {
    /// Reads `silent@2.5`, `bus-off@1`, `overheat@0.5` (seconds of the plant).
    pub fn parse(text: &str) -> Result<(Self, f64), String> {
        let bad = || format!("{text:?}: write KIND@SECONDS, KIND one of silent, bus-off, overheat");
        let (kind, at) = text.split_once('@').ok_or_else(bad)?;
        let at: f64 = at
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .ok_or_else(bad)?;
        let kind = match kind {
            "silent" => Injection::Silent,
            "bus-off" => Injection::BusOff,
            "overheat" => Injection::Overheat,
            _ => return Err(bad()),
        };
        Ok((kind, at))
    }
}

/// The drive, its motor and the plant.
pub struct SimDrive {
    plant: Plant,
    cfg: CanBackend,
    /// N·m at the elbow per ampere: k_t N.
    nm_per_amp: f64,
    ratio: f64,
    setpoint_a: f64,
    temperature_c: u8,
    injections: Vec<(Injection, f64)>,
    silent: bool,
    /// Its own timeout ran out: the current is zero until a set-point.
    timed_out: bool,
    /// Set-points taken, and the plant's periods stepped.
    pub setpoints: u64,
    /// Periods the plant advanced.
    pub steps: u64,
}

impl SimDrive {
    /// The temperature an overheating motor reports, °C.
    pub const HOT_C: u8 = 120;
    /// The temperature it reports otherwise (assumed: a motor at room temperature).
    pub const COLD_C: u8 = 30;
    /// How long without a set-point, once they flowed, before it zeroes its
    /// current on its own, s (assumed, as a drive configured for it).
    pub const SETPOINT_TIMEOUT_S: f64 = 0.1;

    /// The simulated drive of `profile` with `operator` on the trainer's arm.
    pub fn new(profile: &ElbowProfile, operator: Operator, cfg: CanBackend) -> Self {
        let p = profile.plant_params();
        Self {
            plant: Plant::new(p, operator),
            nm_per_amp: profile.motor.torque_constant_nm_per_a.get() * p.drivetrain_ratio,
            ratio: p.total_ratio,
            cfg,
            setpoint_a: 0.0,
            temperature_c: Self::COLD_C,
            injections: Vec::new(),
            silent: false,
            timed_out: false,
            setpoints: 0,
            steps: 0,
        }
    }

    /// Plays `what` once the plant's time reaches `at_s`.
    pub fn inject(&mut self, what: Injection, at_s: f64) {
        self.injections.push((what, at_s));
    }

    /// Takes a frame off the bus: `true` if it was a set-point for this drive.
    pub fn take(&mut self, frame: &Frame) -> bool {
        match c620::setpoint_of(frame, self.cfg.drive_id) {
            Some(raw) => {
                self.setpoint_a = c620::amps_from_raw(raw);
                self.setpoints += 1;
                self.timed_out = false;
                true
            }
            None => false,
        }
    }

    /// Advances the plant one period of `dt_s` under the last set-point.
    pub fn advance(&mut self, dt_s: f64) {
        self.plant.step(self.setpoint_a * self.nm_per_amp, dt_s);
        self.steps += 1;
    }

    /// Sends what the drive and the encoder report now: the encoder's
    /// frame, then the drive's feedback (nothing once silent).
    pub fn report(&mut self, bus: &mut dyn Bus) -> Result<(), tonus_can::BusError> {
        let t = self.plant.time_s();
        for (what, _) in self.injections.iter().filter(|(_, at)| t >= *at) {
            match what {
                Injection::Silent => self.silent = true,
                Injection::BusOff if !self.silent => {
                    bus.send(&Frame::error(ERR_BUSOFF))?;
                    self.silent = true;
                }
                Injection::BusOff => {}
                Injection::Overheat => self.temperature_c = Self::HOT_C,
            }
        }
        if self.silent {
            return Ok(());
        }
        let m = *self.plant.mechanics();
        let e = self.cfg.encoder;
        bus.send(&Frame::new(
            e.id,
            &e.encode(m.forearm_angle)[..e.byte + e.bytes],
        ))?;
        let rotor_counts =
            (m.motor_angle * self.ratio / TAU * f64::from(c620::COUNTS_PER_TURN)).round();
        let rpm = (m.motor_velocity * self.ratio * 60.0 / TAU).round();
        let fb = Feedback {
            drive: self.cfg.drive_id,
            angle: rotor_counts.rem_euclid(f64::from(c620::COUNTS_PER_TURN)) as u16,
            speed_rpm: rpm.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16,
            current: if self.timed_out {
                0
            } else {
                c620::raw_from_amps(m.drive_torque / self.nm_per_amp)
            },
            temperature_c: self.temperature_c,
        };
        bus.send(&fb.encode())
    }

    /// Runs on `bus` until `stop()` or `duration_s` of the plant: real time
    /// on its own clock of `period_s`, or lockstep.
    pub fn run(
        &mut self,
        bus: &mut dyn Bus,
        period_s: f64,
        lockstep: bool,
        duration_s: f64,
        stop: impl Fn() -> bool,
    ) -> Result<(), tonus_can::BusError> {
        let period_ns = (period_s * 1e9).round() as u64;
        if lockstep {
            while !stop() && self.plant.time_s() < duration_s {
                let Some(frame) = bus.recv(monotonic_ns() + 50_000_000)? else {
                    continue;
                };
                if self.take(&frame) {
                    if self.setpoints > 1 {
                        self.advance(period_s);
                    }
                    self.report(bus)?;
                }
            }
            return Ok(());
        }
        let mut tick = Periodic::start(period_ns);
        let mut last_setpoint = 0u64;
        let mut k = 0u64;
        while !stop() && self.plant.time_s() < duration_s {
            tick.wait_next();
            k += 1;
            while let Some(frame) = bus.recv(0)? {
                if self.take(&frame) {
                    last_setpoint = k;
                }
            }
            // The probe's set-point alone does not start the person.
            if self.setpoints > 1 && k - last_setpoint < 3 {
                self.advance(period_s);
            }
            let quiet_s = (k - last_setpoint) as f64 * period_s;
            if self.setpoints > 1 && !self.timed_out && quiet_s >= Self::SETPOINT_TIMEOUT_S {
                self.setpoint_a = 0.0;
                self.timed_out = true;
                eprintln!(
                    "sim-drive: no set-point for {:.0} ms: the drive's own timeout, current zero",
                    quiet_s * 1e3
                );
            }
            self.report(bus)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn injections_parse() {
        assert_eq!(
            Injection::parse("silent@2.5").unwrap(),
            (Injection::Silent, 2.5)
        );
        assert_eq!(
            Injection::parse("bus-off@0").unwrap(),
            (Injection::BusOff, 0.0)
        );
        for bad in ["silent", "boom@1", "silent@-1", "silent@x"] {
            assert!(Injection::parse(bad).is_err(), "{bad}");
        }
    }
}
