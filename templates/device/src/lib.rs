//! __name__: a one-joint series-elastic actuator, its output clamped (made
//! by `tonus new-device`; replace this with your robot and its paper).
//!
//! ```
//! use std::path::Path;
//! use tonus_config::Source;
//! let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/__name__.toml");
//! let profile = (tonus___crate__::KIND.load)(&Source::read(path).unwrap()).unwrap();
//! assert_eq!(profile.limits()[0].kind, tonus_device::JointKind::Revolute);
//! ```

#![warn(missing_docs)]

pub mod analysis;
#[cfg(feature = "bench")]
pub mod bench;
pub mod controller;
pub mod plant;
pub mod profile;

use controller::__Type__Controller;
use plant::Plant;
use profile::__Type__Profile;
use serde::Deserialize;
use tonus_config::{ConfigError, DeviceSection, Key, Positive, Source};
use tonus_device::{Controller, Device, DeviceKind, JointKind, JointLimits, Profile, Simulation};
use tonus_messages::{CommandMode, DeviceState, MotorCommand};

/// The device kind profiles name.
pub const KIND: DeviceKind = DeviceKind {
    name: "__name__",
    load: load_profile,
};

fn load_profile(src: &Source) -> Result<Box<dyn Profile>, ConfigError> {
    Ok(Box::new(__Type__Profile::load(src)?))
}

impl __Type__Profile {
    /// The joint's limits.
    pub fn joint_limits(&self) -> JointLimits {
        JointLimits {
            name: self.joint.name.clone(),
            kind: JointKind::Revolute,
            effort_max: self.motor.torque_limit_nm.get(),
            velocity_max: self.joint.velocity_limit_rad_s.get(),
            position_min: self.joint.rom_min_rad.get(),
            position_max: self.joint.rom_max_rad.get(),
        }
    }
}

/// `[trainer.operator]`: what holds the output.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Operator {
    /// "clamp": the output held at 0 rad.
    kind: String,
    /// How long the session runs.
    duration_s: Positive,
}

impl Profile for __Type__Profile {
    fn device(&self) -> &DeviceSection {
        &self.device
    }

    fn limits(&self) -> Vec<JointLimits> {
        vec![self.joint_limits()]
    }

    fn simulate(&self, session: &Source, at: &[Key]) -> Result<Simulation, ConfigError> {
        let operator: Operator = session.deserialize_at(at)?.ok_or_else(|| {
            session.error_at(
                at,
                "__name__ needs [trainer.operator] kind = \"clamp\" and duration_s",
            )
        })?;
        if operator.kind != "clamp" {
            let mut key = at.to_vec();
            key.push("kind".into());
            return Err(session.error_at(
                &key,
                format!("unknown operator {:?}; use \"clamp\"", operator.kind),
            ));
        }
        Ok(Simulation {
            device: Box::new(__Type__Device {
                plant: Plant::new(self),
                limits: vec![self.joint_limits()],
            }),
            natural_duration_s: operator.duration_s.get(),
        })
    }

    fn controller(&self, session: &Source, at: &[Key]) -> Result<Box<dyn Controller>, ConfigError> {
        // Nothing of it is a session's to change: any key is refused.
        let _: Option<NoOverrides> = session.deserialize_at(at)?;
        Ok(Box::new(__Type__Controller::new(self)))
    }
}

/// `[trainer.controller]`: empty.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NoOverrides {}

/// The simulated actuator as the driver sees it.
pub struct __Type__Device {
    plant: Plant,
    limits: Vec<JointLimits>,
}

impl Device for __Type__Device {
    fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    fn step(&mut self, command: &MotorCommand, dt_s: f64) {
        let torque_nm = match CommandMode::from_u32(command.mode[0]) {
            CommandMode::Effort => command.effort[0],
            _ => 0.0,
        };
        self.plant.step(torque_nm, dt_s);
    }

    fn read(&mut self, state: &mut DeviceState) {
        state.joints = 1;
        // The clamp holds the output still.
        state.position[0] = 0.0;
        state.velocity[0] = 0.0;
        state.acceleration[0] = 0.0;
        state.motor_position[0] = self.plant.motor_rad;
        state.motor_velocity[0] = self.plant.motor_rad_s;
        state.spring_effort[0] = self.plant.spring_torque_nm();
        // What the clamp (the person, on a real robot) feels.
        state.interaction_effort[0] = self.plant.spring_torque_nm();
    }
}
