//! The pendulum's hardware backend: its EPOS2 over CANopen
//! ([`tonus_canopen::master::Cia402Drive`] behind `tonus-can`'s drive link,
//! which holds the bus safety every backend shares). The driver sees the
//! same [`Device`] as the simulation: a position command goes out as the
//! drive's position set-point, and its two encoders come back through the
//! same estimator ([`Sensors::estimate`]).

use crate::backend::CanopenBackend;
use crate::plant::Sensors;
use tonus_can::drive::{DriveLink, LinkConfig, Setpoint, Stage};
use tonus_canopen::master::Cia402Drive;
use tonus_config::DeviceSection;
use tonus_device::{Device, JointLimits};
use tonus_messages::{CommandMode, DeviceState, MotorCommand};

/// The pendulum on its EPOS2.
pub struct CanopenPendulum {
    link: DriveLink,
    sensors: Sensors,
    limits: Vec<JointLimits>,
}

impl CanopenPendulum {
    /// Starts the drive on its bus (configured by SDO, enabled) and waits
    /// up to `answer_timeout_s` for its first TPDOs; `device` is the
    /// profile's loop timing.
    pub fn open(
        cfg: &CanopenBackend,
        base: &str,
        lockstep: bool,
        sensors: Sensors,
        limits: Vec<JointLimits>,
        device: &DeviceSection,
    ) -> Result<Self, String> {
        let bus = cfg.bus.open(base).map_err(|e| e.to_string())?;
        let drive = Cia402Drive::new(cfg.drive.clone())?;
        let link = DriveLink::open(
            bus,
            Box::new(drive),
            LinkConfig {
                period_s: device.period_s(),
                feedback_timeout_s: cfg.feedback_timeout_s,
                answer_timeout_s: cfg.answer_timeout_s,
                temperature_limit_c: None,
                fault_ramp_s: device.fault_ramp_s.get(),
                lockstep,
                stall_resume_s: device.watchdog_resume_s.get(),
            },
            &mut (),
        )?;
        Ok(Self {
            link,
            sensors,
            limits,
        })
    }
}

impl Device for CanopenPendulum {
    fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    /// A position command is the drive's target; anything else is off (the
    /// stage disabled: the gearbox holds the motor, as the simulation's).
    fn step(&mut self, command: &MotorCommand, _dt_s: f64) {
        let setpoint = match CommandMode::from_u32(command.mode[0]) {
            CommandMode::Position => Setpoint::Position(command.position[0]),
            _ => Setpoint::Off,
        };
        self.link.send(setpoint);
    }

    fn set_stage(&mut self, stage: Stage) {
        self.link.set_stage(stage);
    }

    fn read(&mut self, state: &mut DeviceState) {
        self.link.read(&mut ());
        let Some(fb) = self.link.feedback() else {
            return;
        };
        let angle = fb.aux_position_rad.unwrap_or(f64::NAN);
        // The device has no sensor for the person's torque.
        self.sensors
            .estimate(angle, fb.position_rad)
            .write(state, 0.0);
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
