//! The elbow task trainer of the spasticity/rigidity paper.
//!
//! ```
//! use std::path::Path;
//! use tonus_config::Source;
//! let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/elbow-trainer.toml");
//! let profile = (tonus_elbow_trainer::KIND.load)(&Source::read(path).unwrap()).unwrap();
//! assert_eq!(profile.device().rate_hz.get(), 1000.0);
//! let limits = profile.limits();
//! assert_eq!(limits[0].name, "elbow");
//! assert!((limits[0].position_min.to_degrees() - 45.0).abs() < 1e-9);
//! ```

#![warn(missing_docs)]

pub mod backend;
#[cfg(feature = "bench")]
pub mod bench;
pub mod conditions;
pub mod controller;
pub mod drive;
pub mod examiner;
pub mod floor;
pub mod plant;
pub mod profile;
pub mod sim_drive;

use controller::{ElbowController, Settings};
use examiner::Operator;
use plant::{Plant, Sensors};
use profile::ElbowProfile;
use serde::Deserialize;
use tonus_config::{ConfigError, DeviceSection, Key, Source};
use tonus_device::{
    Backend, Controller, Device, DeviceKind, JointKind, JointLimits, Opening, Profile, Simulation,
};
use tonus_messages::{CommandMode, DeviceState, MotorCommand};

/// The device kind profiles name.
pub const KIND: DeviceKind = DeviceKind {
    name: "elbow-trainer",
    load: load_profile,
};

fn load_profile(src: &Source) -> Result<Box<dyn Profile>, ConfigError> {
    Ok(Box::new(ElbowProfile::load(src)?))
}

/// `[trainer.controller]`: which parts of the controller a session turns on.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerOverrides {
    /// C_FF on or off.
    pub feedforward: Option<bool>,
    /// C_DOB on or off.
    pub disturbance_observer: Option<bool>,
    /// High-gain torque loop on or off.
    pub high_gain: Option<bool>,
}

impl ElbowProfile {
    /// The hard limits of the elbow.
    pub fn joint_limits(&self) -> JointLimits {
        let p = self.plant_params();
        JointLimits {
            name: self.joint.name.clone(),
            kind: JointKind::Revolute,
            effort_max: p.effort_max,
            velocity_max: self.joint.velocity_limit_deg_s.get().to_radians(),
            position_min: p.rom_min,
            position_max: p.rom_max,
        }
    }

    /// The controller settings of the profile, with a session's overrides.
    pub fn settings(&self, overrides: &ControllerOverrides) -> Settings {
        Settings {
            feedforward: overrides.feedforward.unwrap_or(self.controller.feedforward),
            disturbance_observer: overrides
                .disturbance_observer
                .unwrap_or(self.controller.disturbance_observer),
            high_gain: overrides.high_gain.unwrap_or(self.controller.high_gain),
        }
    }

    /// The trainer's encoders and estimator, read every period.
    pub fn sensors(&self) -> Sensors {
        let s = &self.sensors;
        Sensors::new(
            self.plant_params(),
            s.joint_filter_hz.get(),
            s.motor_filter_hz.get(),
            s.filter_damping_ratio.get(),
            self.device.period_s(),
        )
    }

    /// The simulated trainer with `operator`.
    pub fn device(&self, operator: Operator) -> ElbowDevice {
        ElbowDevice {
            plant: Plant::new(self.plant_params(), operator),
            sensors: self.sensors(),
            limits: vec![self.joint_limits()],
        }
    }
}

impl Profile for ElbowProfile {
    fn device(&self) -> &DeviceSection {
        &self.device
    }

    fn limits(&self) -> Vec<JointLimits> {
        vec![self.joint_limits()]
    }

    fn simulate(&self, session: &Source, at: &[Key]) -> Result<Simulation, ConfigError> {
        let rom = (self.joint.rom_min_deg.get(), self.joint.rom_max_deg.get());
        let operator = Operator::load(session, at, rom)?;
        let natural_duration_s = operator.duration_s();
        Ok(Simulation {
            device: Box::new(self.device(operator)),
            natural_duration_s,
        })
    }

    fn controller(&self, session: &Source, at: &[Key]) -> Result<Box<dyn Controller>, ConfigError> {
        let overrides: ControllerOverrides = session.deserialize_at(at)?.unwrap_or_default();
        Ok(Box::new(ElbowController::new(
            self,
            self.settings(&overrides),
            self.device.period_s(),
        )))
    }

    fn backend(&self, session: &Source, at: &[Key]) -> Result<Backend, ConfigError> {
        self.backend_of(session, at)
    }

    fn open(&self, o: &Opening<'_>) -> Result<Box<dyn Device>, String> {
        let Some(cfg) = self
            .can_backend(o.session, o.backend_at)
            .map_err(|e| e.to_string())?
        else {
            let sim = self
                .simulate(o.session, o.operator_at)
                .map_err(|e| e.to_string())?;
            return Ok(sim.device);
        };
        let p = self.plant_params();
        Ok(Box::new(drive::C620Elbow::open(
            cfg,
            o.base,
            o.lockstep,
            self.sensors(),
            vec![self.joint_limits()],
            1.0 / (self.motor.torque_constant_nm_per_a.get() * p.drivetrain_ratio),
            self.motor.current_limit_a.get(),
            p.total_ratio,
            &self.device,
        )?))
    }
}

/// The simulated trainer as the driver sees it.
pub struct ElbowDevice {
    plant: Plant,
    sensors: Sensors,
    limits: Vec<JointLimits>,
}

impl ElbowDevice {
    /// The simulated mechanics (for tests and benches).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }
}

impl Device for ElbowDevice {
    fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    fn step(&mut self, command: &MotorCommand, dt_s: f64) {
        let applied = match CommandMode::from_u32(command.mode[0]) {
            CommandMode::Effort => command.effort[0],
            // The trainer's drive takes current (torque) commands only.
            _ => 0.0,
        };
        self.plant.step(applied, dt_s);
    }

    fn read(&mut self, state: &mut DeviceState) {
        let r = self.sensors.read(self.plant.mechanics());
        r.write(state);
    }
}
