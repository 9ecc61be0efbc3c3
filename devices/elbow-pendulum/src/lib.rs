//! The 1-DOF elbow assistance device of the adaptive-oscillator paper: a
//! pendulum beside the forearm driven through a series
//! elastic element by a position-controlled motor, with a simulated
//! participant swinging the forearm.
//!
//! ```
//! use std::path::Path;
//! use tonus_config::Source;
//! let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/elbow-pendulum.toml");
//! let profile = (tonus_elbow_pendulum::KIND.load)(&Source::read(path).unwrap()).unwrap();
//! assert!((profile.limits()[0].effort_max - 1.14).abs() < 1e-9);
//! ```

#![warn(missing_docs)]

pub mod analysis;
pub mod backend;
#[cfg(feature = "bench")]
pub mod bench;
pub mod controller;
pub mod drive;
pub mod participant;
pub mod plant;
pub mod profile;
pub mod sim_drive;

use controller::PendulumController;
use participant::Participant;
use plant::{Plant, Sensors};
use profile::PendulumProfile;
use tonus_config::{ConfigError, DeviceSection, Key, Source};
use tonus_device::{
    Backend, Controller, Device, DeviceKind, JointKind, JointLimits, Opening, Profile, Simulation,
};
use tonus_messages::{CommandMode, DeviceState, MotorCommand};

/// The device kind profiles name.
pub const KIND: DeviceKind = DeviceKind {
    name: "elbow-pendulum",
    load: load_profile,
};

fn load_profile(src: &Source) -> Result<Box<dyn Profile>, ConfigError> {
    Ok(Box::new(PendulumProfile::load(src)?))
}

impl PendulumProfile {
    /// The joint's limits: what reaches the person is the SEE's torque.
    pub fn joint_limits(&self) -> JointLimits {
        JointLimits {
            name: self.joint.name.clone(),
            kind: JointKind::Revolute,
            effort_max: self.see_torque_max_nm(),
            velocity_max: self.joint.velocity_limit_rad_s.get(),
            position_min: self.joint.rom_min_rad.get(),
            position_max: self.joint.rom_max_rad.get(),
        }
    }
}

impl Profile for PendulumProfile {
    fn device(&self) -> &DeviceSection {
        &self.device
    }

    fn limits(&self) -> Vec<JointLimits> {
        vec![self.joint_limits()]
    }

    fn simulate(&self, session: &Source, at: &[Key]) -> Result<Simulation, ConfigError> {
        let person = Participant::load(session, at, self.device.period_s())?;
        let natural_duration_s = person.duration_s;
        Ok(Simulation {
            device: Box::new(PendulumDevice {
                plant: Plant::new(self.clone(), person),
                sensors: Sensors::new(self, self.device.period_s()),
                limits: vec![self.joint_limits()],
            }),
            natural_duration_s,
        })
    }

    fn controller(&self, session: &Source, at: &[Key]) -> Result<Box<dyn Controller>, ConfigError> {
        // Nothing of it is a session's to change: any key is refused.
        let _: Option<NoOverrides> = session.deserialize_at(at)?;
        Ok(Box::new(PendulumController::new(self)))
    }

    fn backend(&self, session: &Source, at: &[Key]) -> Result<Backend, ConfigError> {
        self.backend_of(session, at)
    }

    fn open(&self, o: &Opening<'_>) -> Result<Box<dyn Device>, String> {
        let Some(cfg) = self
            .canopen_backend(o.session, o.backend_at)
            .map_err(|e| e.to_string())?
        else {
            let sim = self
                .simulate(o.session, o.operator_at)
                .map_err(|e| e.to_string())?;
            return Ok(sim.device);
        };
        let period = self.device.period_s();
        Ok(Box::new(drive::CanopenPendulum::open(
            &cfg,
            o.base,
            o.lockstep,
            Sensors::new(self, period),
            vec![self.joint_limits()],
            &self.device,
        )?))
    }
}

/// `[trainer.controller]`: empty.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct NoOverrides {}

/// The simulated pendulum as the driver sees it.
pub struct PendulumDevice {
    plant: Plant,
    sensors: Sensors,
    limits: Vec<JointLimits>,
}

impl Device for PendulumDevice {
    fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    fn step(&mut self, command: &MotorCommand, dt_s: f64) {
        let target = match CommandMode::from_u32(command.mode[0]) {
            CommandMode::Position => Some(command.position[0]),
            _ => None,
        };
        self.plant.step(target, dt_s);
    }

    fn read(&mut self, state: &mut DeviceState) {
        // The person's own torque: simulation truth (the device has no sensor
        // for it), recorded so that effort can be studied.
        let person = self.plant.mechanics().person_torque;
        self.sensors
            .read(self.plant.mechanics())
            .write(state, person);
    }
}
