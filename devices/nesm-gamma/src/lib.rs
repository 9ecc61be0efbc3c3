//! NESM-gamma, the shoulder-elbow exoskeleton of the NESM-gamma paper:
//! four reaction-force-sensing SEAs with harmonic
//! drives, a differential on the humeral rotation, gravity compensation from
//! a DH model, and pole-placement torque control.
//!
//! Units at the boundary: positions, velocities and torques of the person's
//! joints (the sI/E joint at the humerus); `MotorCommand::effort` is the
//! motor torque times N+1 (the output torque it makes at DC), limited to the
//! unit's peak torque.
//!
//! ```
//! use std::path::Path;
//! use tonus_config::Source;
//! let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/nesm-gamma.toml");
//! let profile = (tonus_nesm_gamma::KIND.load)(&Source::read(path).unwrap()).unwrap();
//! assert_eq!(profile.limits().len(), 4);
//! ```

#![warn(missing_docs)]

#[cfg(feature = "bench")]
pub mod bench;
pub mod controller;
pub mod design;
pub mod kinematics;
pub mod operator;
pub mod profile;
pub mod sea;

use controller::{NesmController, rfsea, scale};
use kinematics::Arm;
use operator::Operator;
use profile::NesmProfile;
use sea::Sea;
use tonus_config::{ConfigError, DeviceSection, Key, Source};
use tonus_device::{Controller, Device, DeviceKind, JointKind, JointLimits, Profile, Simulation};
use tonus_messages::{DeviceState, MotorCommand};

/// The device kind profiles name.
pub const KIND: DeviceKind = DeviceKind {
    name: "nesm-gamma",
    load: load_profile,
};

fn load_profile(src: &Source) -> Result<Box<dyn Profile>, ConfigError> {
    let p = NesmProfile::load(src)?;
    // The loops are designed now, so that a profile they cannot be placed on
    // is refused when it is read.
    NesmController::new(&p, true).map_err(|e| src.error_at(&[Key::from("controller")], e))?;
    Ok(Box::new(p))
}

impl NesmProfile {
    fn joint_limits(&self) -> Vec<JointLimits> {
        self.joint
            .iter()
            .map(|j| JointLimits {
                name: j.name.clone(),
                kind: JointKind::Revolute,
                effort_max: j.torque_max_nm.get(),
                velocity_max: j.velocity_limit_rad_s.get(),
                position_min: j.rom_min_deg.get().to_radians(),
                position_max: j.rom_max_deg.get().to_radians(),
            })
            .collect()
    }
}

/// `[trainer.controller]`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Overrides {
    /// Add eq. (10)'s gravity compensation to the desired torque (default true).
    gravity_compensation: Option<bool>,
}

impl Profile for NesmProfile {
    fn device(&self) -> &DeviceSection {
        &self.device
    }

    fn limits(&self) -> Vec<JointLimits> {
        self.joint_limits()
    }

    fn simulate(&self, session: &Source, at: &[Key]) -> Result<Simulation, ConfigError> {
        let arm = Arm::new(self);
        let (operator, natural_duration_s) = Operator::load(session, at, &arm)?;
        Ok(Simulation {
            device: Box::new(NesmDevice {
                seas: std::array::from_fn(|i| Sea::new(rfsea(self, i))),
                gear: std::array::from_fn(|i| self.joint[i].gear_ratio.get() + 1.0),
                scale: std::array::from_fn(|i| scale(self, i)),
                operator,
                arm,
                t_s: 0.0,
                effort: [0.0; 4],
                limits: self.joint_limits(),
            }),
            natural_duration_s,
        })
    }

    fn controller(&self, session: &Source, at: &[Key]) -> Result<Box<dyn Controller>, ConfigError> {
        let o: Option<Overrides> = session.deserialize_at(at)?;
        let gravity = o.and_then(|o| o.gravity_compensation).unwrap_or(true);
        let c = NesmController::new(self, gravity).map_err(|e| session.error_at(at, e))?;
        Ok(Box::new(c))
    }
}

/// The simulated exoskeleton as the driver sees it.
pub struct NesmDevice {
    seas: [Sea; 4],
    gear: [f64; 4],
    scale: [f64; 4],
    operator: Operator,
    arm: Arm,
    t_s: f64,
    effort: [f64; 4],
    limits: Vec<JointLimits>,
}

impl Device for NesmDevice {
    fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    fn step(&mut self, command: &MotorCommand, dt_s: f64) {
        let (a, b) = (
            self.operator.at(self.t_s),
            self.operator.at(self.t_s + dt_s),
        );
        for i in 0..4 {
            let effort = if command.effort[i].is_finite() {
                command.effort[i]
            } else {
                0.0
            };
            self.effort[i] = effort;
            // The SEA's output turns by the person's angle / r_t.
            let s = self.scale[i];
            let out = [(a[i].1 / s, a[i].2 / s), (b[i].1 / s, b[i].2 / s)];
            self.seas[i].step(effort / self.gear[i], out, dt_s, 4);
        }
        self.t_s += dt_s;
    }

    fn read(&mut self, state: &mut DeviceState) {
        let m = self.operator.at(self.t_s);
        let q: [f64; 4] = std::array::from_fn(|i| m[i].0);
        let tau_g = self.arm.compensation(&q);
        state.joints = 4;
        for i in 0..4 {
            let spring = self.seas[i].torque() * self.scale[i];
            state.position[i] = m[i].0;
            state.velocity[i] = m[i].1;
            state.acceleration[i] = m[i].2;
            state.motor_position[i] = m[i].0;
            state.motor_velocity[i] = m[i].1;
            state.spring_effort[i] = spring;
            // What the person gives the robot beyond its weight (simulation truth).
            state.interaction_effort[i] = tau_g[i] - spring;
        }
    }
}
