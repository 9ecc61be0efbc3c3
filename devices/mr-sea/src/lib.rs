//! The MR-compatible linear SEA: a prismatic joint, so the
//! joint fields of the messages carry m, m/s and N.
//!
//! ```
//! use std::path::Path;
//! use tonus_config::Source;
//! let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/mr-sea.toml");
//! let profile = (tonus_mr_sea::KIND.load)(&Source::read(path).unwrap()).unwrap();
//! assert_eq!(profile.limits()[0].kind, tonus_device::JointKind::Prismatic);
//! ```

#![warn(missing_docs)]

pub mod analysis;
#[cfg(feature = "bench")]
pub mod bench;
pub mod controller;
pub mod operator;
pub mod plant;
pub mod profile;

use controller::MrSeaController;
use operator::Hand;
use plant::{Plant, Sensors};
use profile::MrSeaProfile;
use serde::Deserialize;
use tonus_config::{ConfigError, DeviceSection, Key, Source};
use tonus_device::{Controller, Device, DeviceKind, JointKind, JointLimits, Profile, Simulation};
use tonus_messages::{CommandMode, DeviceState, MotorCommand};

/// The device kind profiles name.
pub const KIND: DeviceKind = DeviceKind {
    name: "mr-sea",
    load: load_profile,
};

fn load_profile(src: &Source) -> Result<Box<dyn Profile>, ConfigError> {
    Ok(Box::new(MrSeaProfile::load(src)?))
}

/// `[trainer.controller]`: what a session may change of the controller.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerOverrides {
    /// Schedule k_pf with the stiffness (false: the high-stiffness gain).
    pub gain_scheduling: Option<bool>,
    /// k_pf in zero-force mode.
    pub zero_force_kpf_m_per_ns: Option<f64>,
}

impl MrSeaProfile {
    /// The slider's limits.
    pub fn joint_limits(&self) -> JointLimits {
        JointLimits {
            name: self.joint.name.clone(),
            kind: JointKind::Prismatic,
            effort_max: self.joint.force_limit_n.get(),
            velocity_max: self.joint.velocity_limit_m_s.get(),
            position_min: self.joint.rom_min_m.get(),
            position_max: self.joint.rom_max_m.get(),
        }
    }
}

impl Profile for MrSeaProfile {
    fn device(&self) -> &DeviceSection {
        &self.device
    }

    fn limits(&self) -> Vec<JointLimits> {
        vec![self.joint_limits()]
    }

    fn simulate(&self, session: &Source, at: &[Key]) -> Result<Simulation, ConfigError> {
        let hand = Hand::load(session, at)?;
        let natural_duration_s = hand.duration_s;
        Ok(Simulation {
            device: Box::new(MrSeaDevice {
                plant: Plant::new(self.clone(), hand),
                sensors: Sensors::new(self, self.device.period_s()),
                limits: vec![self.joint_limits()],
            }),
            natural_duration_s,
        })
    }

    fn controller(&self, session: &Source, at: &[Key]) -> Result<Box<dyn Controller>, ConfigError> {
        let o: ControllerOverrides = session.deserialize_at(at)?.unwrap_or_default();
        let mut p = self.clone();
        if let Some(g) = o.gain_scheduling {
            p.controller.gain_scheduling = g;
        }
        if let Some(k) = o.zero_force_kpf_m_per_ns {
            let mut path = at.to_vec();
            path.push("zero_force_kpf_m_per_ns".into());
            p.controller.zero_force_kpf_m_per_ns =
                tonus_config::Positive::new(k).map_err(|e| session.error_at(&path, e))?;
        }
        Ok(Box::new(MrSeaController::new(&p)))
    }
}

/// The simulated MR-SEA as the driver sees it.
pub struct MrSeaDevice {
    plant: Plant,
    sensors: Sensors,
    limits: Vec<JointLimits>,
}

impl Device for MrSeaDevice {
    fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    fn step(&mut self, command: &MotorCommand, dt_s: f64) {
        let v = match CommandMode::from_u32(command.mode[0]) {
            CommandMode::Velocity => Some(command.velocity[0]),
            _ => None,
        };
        self.plant.step(v, dt_s);
    }

    fn read(&mut self, state: &mut DeviceState) {
        let r = self
            .sensors
            .read(self.plant.mechanics(), self.plant.hand_force());
        state.joints = 1;
        state.position[0] = r.load_position;
        state.velocity[0] = r.load_velocity;
        state.acceleration[0] = r.load_acceleration;
        state.motor_position[0] = r.motor_position;
        state.motor_velocity[0] = r.motor_velocity;
        state.spring_effort[0] = r.spring_force;
        // The bench's force sensor between hand and slider (the paper's
        // Nano17, F_L): what the person feels, spring and bearing together.
        state.interaction_effort[0] = r.hand_force;
    }
}
