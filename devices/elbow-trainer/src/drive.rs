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
//!   counted from the wrapping 13-bit reading (`tonus_can::c620::Turns`); the drive knows
//!   no absolute turn, so the motor's angle is referred to the elbow's at
//!   the first feedback: **the spring must be unloaded when the device
//!   opens** (as the simulation starts).
//!
//! The drive's protocol is `tonus_can::c620::C620`, and its bus safety
//! `tonus_can::drive::DriveLink`'s, shared with every backend (latched
//! faults: no feedback for `feedback_timeout_s`, an error frame, a send that
//! fails; over-temperature ramps the current down over the profile's
//! `fault_ramp_s` first; every way out sends a zero set-point). This file
//! is the elbow's part: kinematics and its encoder on the same bus.

use crate::backend::{CanBackend, JointEncoder};
use crate::plant::Sensors;
use tonus_can::c620::C620;
use tonus_can::drive::{DriveLink, Extra, LinkConfig, Setpoint, Stage};
use tonus_can::{EFF_FLAG, Frame};
use tonus_config::DeviceSection;
use tonus_device::{Device, JointLimits};
use tonus_messages::{CommandMode, DeviceState, MotorCommand};

/// The elbow's absolute encoder, on the drive's bus.
struct Encoder {
    encoder: JointEncoder,
    angle: Option<f64>,
}

impl Extra for Encoder {
    fn take(&mut self, frame: &Frame) -> bool {
        if frame.raw_id() != self.encoder.id || frame.id & EFF_FLAG != 0 {
            return false;
        }
        match self.encoder.angle(frame.bytes()) {
            Some(a) => {
                self.angle = Some(a);
                true
            }
            None => false,
        }
    }

    fn ready(&self) -> bool {
        self.angle.is_some()
    }

    fn waiting_for(&self, bus: &str, within_s: f64) -> String {
        format!(
            "the elbow's encoder sends no frame {:#x} on {bus} within {within_s} s \
             (the profile's [backend] joint_encoder_id)",
            self.encoder.id
        )
    }
}

/// The C620-driven trainer: the drive's link and the elbow's kinematics.
pub struct C620Elbow {
    link: DriveLink,
    encoder: Encoder,
    sensors: Sensors,
    limits: Vec<JointLimits>,
    /// A/N·m at the elbow: 1 / (k_t N).
    amps_per_nm: f64,
    /// Rotor turns per elbow turn (19 × N).
    ratio: f64,
    /// Elbow angle of the rotor's first reading, rad.
    motor_offset: f64,
}

impl C620Elbow {
    /// Opens the drive on its bus and waits (up to `answer_timeout_s`) for
    /// its first feedback and the encoder's first frame; sends a zero
    /// set-point first, which a lockstep simulated drive answers. `device`
    /// is the profile's loop timing.
    #[allow(clippy::too_many_arguments)]
    pub fn open(
        cfg: CanBackend,
        base: &str,
        lockstep: bool,
        sensors: Sensors,
        limits: Vec<JointLimits>,
        amps_per_nm: f64,
        current_limit_a: f64,
        ratio: f64,
        device: &DeviceSection,
    ) -> Result<Self, String> {
        let bus = cfg.bus.open(base).map_err(|e| e.to_string())?;
        let mut encoder = Encoder {
            encoder: cfg.encoder,
            angle: None,
        };
        let link = DriveLink::open(
            bus,
            Box::new(C620::new(cfg.drive_id, current_limit_a)),
            LinkConfig {
                period_s: device.period_s(),
                feedback_timeout_s: cfg.feedback_timeout_s,
                answer_timeout_s: cfg.answer_timeout_s,
                temperature_limit_c: Some(cfg.temperature_limit_c),
                fault_ramp_s: device.fault_ramp_s.get(),
                lockstep,
                stall_resume_s: device.watchdog_resume_s.get(),
            },
            &mut encoder,
        )?;
        // The drive knows no absolute turn: its first reading is referred
        // to the elbow's (the spring unloaded).
        let (joint, rotor) = (
            encoder.angle.unwrap_or(0.0),
            link.feedback().map_or(0.0, |f| f.position_rad),
        );
        Ok(Self {
            link,
            encoder,
            sensors,
            limits,
            amps_per_nm,
            ratio,
            motor_offset: joint - rotor / ratio,
        })
    }
}

impl Device for C620Elbow {
    fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    fn step(&mut self, command: &MotorCommand, _dt_s: f64) {
        let nm = match CommandMode::from_u32(command.mode[0]) {
            CommandMode::Effort => command.effort[0],
            _ => 0.0,
        };
        self.link.send(Setpoint::Current(nm * self.amps_per_nm));
    }

    fn set_stage(&mut self, stage: Stage) {
        self.link.set_stage(stage);
    }

    fn read(&mut self, state: &mut DeviceState) {
        self.link.read(&mut self.encoder);
        let (Some(fb), Some(joint)) = (self.link.feedback(), self.encoder.angle) else {
            return;
        };
        let motor = self.motor_offset + fb.position_rad / self.ratio;
        let r = self.sensors.estimate(joint, motor);
        r.write(state);
    }

    fn fault(&self) -> bool {
        self.link.fault().is_some()
    }

    fn feedback_stale(&self) -> bool {
        self.link.stale()
    }

    fn describe_fault(&self) -> String {
        self.link.describe_fault()
    }

    fn counters(&self) -> Vec<(String, u64)> {
        self.link.counters()
    }
}
