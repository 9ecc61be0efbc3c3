//! Torque by deflection (Sec. II-E): the assistive torque τ_d is set by
//! commanding the motor to the pendulum's angle plus τ_d / k_SEE, kept inside
//! the SEE's stops.

use crate::profile::PendulumProfile;
use tonus_messages::{BehaviourRef, CommandMode, DeviceState, MotorCommand};

/// The pendulum's controller.
#[derive(Debug, Clone)]
pub struct PendulumController {
    k: f64,
    limit: f64,
}

impl PendulumController {
    /// For `profile`.
    pub fn new(p: &PendulumProfile) -> Self {
        Self {
            k: p.see.stiffness_nm_per_rad.get(),
            limit: p.controller.deflection_margin.get() * p.see_torque_max_nm(),
        }
    }

    /// The torque it will ask for `desired` (within the stops), N·m.
    pub fn torque(&self, desired_nm: f64) -> f64 {
        if desired_nm.is_finite() {
            desired_nm.clamp(-self.limit, self.limit)
        } else {
            0.0
        }
    }

    /// The motor set point for `torque_nm` at pendulum angle `angle`.
    pub fn motor_target(&self, angle: f64, torque_nm: f64) -> f64 {
        angle + torque_nm / self.k
    }
}

impl tonus_device::Controller for PendulumController {
    fn update(
        &mut self,
        state: &DeviceState,
        reference: &BehaviourRef,
        command: &mut MotorCommand,
    ) {
        let tau = self.torque(reference.effort[0]);
        command.joints = 1;
        command.mode[0] = CommandMode::Position as u32;
        command.position[0] = self.motor_target(state.position[0], tau);
        command.desired_effort[0] = tau;
        command.estimated_effort[0] = state.spring_effort[0];
    }

    fn reset(&mut self) {}
}
