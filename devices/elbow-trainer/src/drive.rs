//! The trainer's hardware backend: its M3508 on a C620 drive over CAN, and
//! the elbow's absolute encoder bridged to the same bus. The driver sees
//! the same [`Device`] as the simulation: the command's torque at the elbow
//! goes out as the drive's current set-point, and the drive's and the
//! encoder's frames come back as the same [`DeviceState`], through the same
//! estimator ([`Sensors::estimate`]).
//!
//! Conversions (the profile's `[motor]`):
//! - torque at the elbow N·τ_m = current × k_t (at the gearbox output) × N
//!   (the 2 × 2.5 drivetrain);
//! - motor angle at the elbow = rotor angle / (19 × N), the rotor's turns
//!   counted from the wrapping 13-bit reading ([`Turns`]); the drive knows
//!   no absolute turn, so the motor's angle is referred to the elbow's at
//!   the first feedback: **the spring must be unloaded when the device
//!   opens** (as the simulation starts).
//!
//! Faults, latched (the driver turns the output off and ends the loop; a
//! restart of the driver recovers): no feedback for `feedback_timeout_s`, an
//! error frame (bus-off, bus errors), a send that fails; over-temperature
//! ramps the current down over the profile's `fault_ramp_s` first. Every
//! way out sends a zero set-point, dropping the device included.

use crate::backend::CanBackend;
use crate::plant::Sensors;
use core::f64::consts::TAU;
use tonus_can::c620::{self, Feedback, Turns};
use tonus_can::{Bus, Frame};
use tonus_device::{Device, JointLimits};
use tonus_ipc::clock::monotonic_ns;
use tonus_messages::{CommandMode, DeviceState, MotorCommand};

/// A latched fault of the drive or the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveFault {
    /// No feedback frame for this many cycles.
    Silent(u64),
    /// An error frame of this class (the `ERR_*` bits).
    Bus(u32),
    /// Sending failed.
    Send,
    /// The motor's temperature, °C, over the limit (after the ramp down).
    Hot(u8),
}

/// The C620-driven trainer.
pub struct C620Elbow {
    bus: Box<dyn Bus>,
    cfg: CanBackend,
    lockstep: bool,
    sensors: Sensors,
    limits: Vec<JointLimits>,
    /// A/N·m at the elbow: 1 / (k_t N).
    amps_per_nm: f64,
    current_limit_a: f64,
    /// rad at the elbow per rotor count.
    rad_per_count: f64,
    turns: Turns,
    /// Elbow angle of rotor count 0, rad (set at the first feedback).
    motor_offset: Option<f64>,
    feedback: Option<Feedback>,
    /// Feedback frames of this drive so far.
    feedbacks: u64,
    joint_angle: Option<f64>,
    /// A set-point went out since the last read (lockstep waits for its answer).
    awaiting: bool,
    silent_cycles: u64,
    timeout_cycles: u64,
    ramp_cycles: u64,
    /// Over-temperature: cycles of the ramp down left.
    derate: Option<u64>,
    fault: Option<DriveFault>,
    received: u64,
    ignored: u64,
    sent: u64,
}

impl C620Elbow {
    /// Opens the drive on its bus and waits (up to `answer_timeout_s`) for
    /// its first feedback and the encoder's first frame; sends a zero
    /// set-point first, which a lockstep simulated drive answers.
    #[allow(clippy::too_many_arguments)]
    pub fn open(
        cfg: CanBackend,
        base: &str,
        lockstep: bool,
        sensors: Sensors,
        limits: Vec<JointLimits>,
        amps_per_nm: f64,
        current_limit_a: f64,
        rad_per_count: f64,
        period_s: f64,
        fault_ramp_s: f64,
    ) -> Result<Self, String> {
        let bus = cfg.bus.open(base).map_err(|e| e.to_string())?;
        let mut d = Self {
            bus,
            lockstep,
            sensors,
            limits,
            amps_per_nm,
            current_limit_a,
            rad_per_count,
            turns: Turns::default(),
            motor_offset: None,
            feedback: None,
            feedbacks: 0,
            joint_angle: None,
            awaiting: false,
            silent_cycles: 0,
            timeout_cycles: ((cfg.feedback_timeout_s / period_s).round() as u64).max(1),
            ramp_cycles: ((fault_ramp_s / period_s).round() as u64).max(1),
            derate: None,
            fault: None,
            received: 0,
            ignored: 0,
            sent: 0,
            cfg,
        };
        d.send_amps(0.0);
        let deadline = monotonic_ns() + (d.cfg.answer_timeout_s * 1e9) as u64;
        while d.feedback.is_none() || d.joint_angle.is_none() {
            if let Some(f) = d.fault {
                return Err(d.describe(f));
            }
            match d.bus.recv(deadline) {
                Ok(Some(frame)) => d.take(&frame),
                Ok(None) => {
                    let what = if d.feedback.is_none() {
                        format!(
                            "no C620 drive {} answers on {} (no frame {:#x} within {} s): \
                             is the drive powered, on this bus, and set to id {}? \
                             (`tonus can probe --bus {}` lists the drives that answer)",
                            d.cfg.drive_id,
                            d.bus.name(),
                            c620::feedback_id(d.cfg.drive_id),
                            d.cfg.answer_timeout_s,
                            d.cfg.drive_id,
                            d.bus.name()
                        )
                    } else {
                        format!(
                            "the elbow's encoder sends no frame {:#x} on {} within {} s \
                             (the profile's [backend] joint_encoder_id)",
                            d.cfg.encoder.id,
                            d.bus.name(),
                            d.cfg.answer_timeout_s
                        )
                    };
                    return Err(what);
                }
                Err(e) => return Err(e.to_string()),
            }
        }
        d.awaiting = false;
        Ok(d)
    }

    fn send_amps(&mut self, amps: f64) {
        let raw = c620::raw_from_amps(amps.clamp(-self.current_limit_a, self.current_limit_a));
        let (id, slot) = c620::setpoint_slot(self.cfg.drive_id);
        let mut values = [0i16; 4];
        values[slot] = raw;
        if self.bus.send(&c620::setpoints(id, values)).is_err() && self.fault.is_none() {
            self.fault = Some(DriveFault::Send);
        }
        self.sent += 1;
        self.awaiting = true;
    }

    /// One frame from the bus.
    fn take(&mut self, frame: &Frame) {
        self.received += 1;
        if frame.is_error() {
            self.fault
                .get_or_insert(DriveFault::Bus(frame.id & 0x1FFF_FFFF));
            return;
        }
        if let Some(fb) = Feedback::decode(frame).filter(|f| f.drive == self.cfg.drive_id) {
            let counts = self.turns.update(fb.angle) as f64;
            if self.motor_offset.is_none()
                && let Some(joint) = self.joint_angle
            {
                self.motor_offset = Some(joint - counts * self.rad_per_count);
            }
            self.feedback = Some(fb);
            self.feedbacks += 1;
            self.awaiting = false;
        } else if frame.raw_id() == self.cfg.encoder.id && frame.id & tonus_can::EFF_FLAG == 0 {
            match self.cfg.encoder.angle(frame.bytes()) {
                Some(a) => self.joint_angle = Some(a),
                None => self.ignored += 1,
            }
        } else {
            self.ignored += 1;
        }
    }

    fn describe(&self, f: DriveFault) -> String {
        let (id, bus) = (self.cfg.drive_id, self.bus.name());
        match f {
            DriveFault::Silent(n) => format!(
                "no feedback from C620 drive {id} on {bus} for {n} cycles (the profile's \
                 feedback_timeout_s is {} s): output off; restart the driver once the drive answers",
                self.cfg.feedback_timeout_s
            ),
            DriveFault::Bus(class) => format!(
                "{bus}: {} (error class {class:#x}): output off; restart the driver once the bus is up",
                tonus_can::c620::describe(&Frame::error(class)).unwrap_or_default()
            ),
            DriveFault::Send => {
                format!("{bus}: a set-point for C620 drive {id} could not be sent: output off")
            }
            DriveFault::Hot(t) => format!(
                "C620 drive {id} on {bus}: the motor is at {t} degC, over the profile's {} degC: \
                 current ramped down, output off",
                self.cfg.temperature_limit_c
            ),
        }
    }
}

impl Device for C620Elbow {
    fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    fn step(&mut self, command: &MotorCommand, _dt_s: f64) {
        let mut nm = match CommandMode::from_u32(command.mode[0]) {
            CommandMode::Effort if self.fault.is_none() => command.effort[0],
            _ => 0.0,
        };
        if let Some(left) = self.derate {
            nm *= left as f64 / self.ramp_cycles as f64;
        }
        self.send_amps(nm * self.amps_per_nm);
    }

    fn read(&mut self, state: &mut DeviceState) {
        // Lockstep: the simulated drive answers this cycle's set-point;
        // real time: what arrived since the last cycle (the drive streams
        // at 1 kHz on its own clock).
        let expected = !self.lockstep || self.awaiting;
        let deadline = monotonic_ns() + (self.cfg.answer_timeout_s * 1e9) as u64;
        let before = self.feedbacks;
        loop {
            let wait = if self.lockstep && self.awaiting {
                deadline
            } else {
                0
            };
            match self.bus.recv(wait) {
                Ok(Some(frame)) => self.take(&frame),
                Ok(None) => break,
                Err(_) => {
                    self.fault.get_or_insert(DriveFault::Bus(0));
                    break;
                }
            }
        }
        if self.feedbacks != before || !expected {
            self.silent_cycles = 0;
        } else {
            self.silent_cycles += 1;
            if self.silent_cycles >= self.timeout_cycles {
                self.fault
                    .get_or_insert(DriveFault::Silent(self.silent_cycles));
            }
        }
        if let Some(fb) = self.feedback {
            if f64::from(fb.temperature_c) > self.cfg.temperature_limit_c && self.derate.is_none() {
                self.derate = Some(self.ramp_cycles);
            }
            if let Some(left) = self.derate {
                if left == 0 {
                    self.fault.get_or_insert(DriveFault::Hot(fb.temperature_c));
                }
                self.derate = Some(left.saturating_sub(1));
            }
        }
        let (Some(_), Some(joint)) = (self.feedback, self.joint_angle) else {
            return;
        };
        let counts = self.turns.counts() as f64;
        let motor = self.motor_offset.unwrap_or(joint) + counts * self.rad_per_count;
        let r = self.sensors.estimate(joint, motor);
        r.write(state);
    }

    fn fault(&self) -> bool {
        self.fault.is_some()
    }

    fn describe_fault(&self) -> String {
        self.fault.map(|f| self.describe(f)).unwrap_or_default()
    }

    fn counters(&self) -> Vec<(String, u64)> {
        vec![
            ("can_frames_received".into(), self.received),
            ("can_frames_ignored".into(), self.ignored),
            ("can_frames_sent".into(), self.sent),
        ]
    }
}

impl Drop for C620Elbow {
    /// Whatever ends the driver (a stop, an error, a panic unwinding), the
    /// drive's last set-point is zero.
    fn drop(&mut self) {
        self.send_amps(0.0);
    }
}

/// rad at the elbow per rotor count of a 13-bit rotor encoder through `ratio`.
pub fn rad_per_count(ratio: f64) -> f64 {
    TAU / (f64::from(c620::COUNTS_PER_TURN) * ratio)
}
