//! The torque loop: τ_m = τ_d + k_p (τ_d − τ_s) − k_d ω_m.

use crate::profile::__Type__Profile;
use tonus_messages::{BehaviourRef, CommandMode, DeviceState, MotorCommand};

/// The controller.
#[derive(Debug, Clone)]
pub struct __Type__Controller {
    kp: f64,
    kd_nms_per_rad: f64,
}

impl __Type__Controller {
    /// For `profile`.
    pub fn new(profile: &__Type__Profile) -> Self {
        Self {
            kp: profile.controller.kp.get(),
            kd_nms_per_rad: profile.controller.kd_nms_per_rad.get(),
        }
    }

    /// One step on numbers: the motor torque for the desired torque
    /// `desired_nm`, the spring's `spring_nm` and the motor's speed.
    pub fn step(&self, desired_nm: f64, spring_nm: f64, motor_rad_s: f64) -> f64 {
        desired_nm + self.kp * (desired_nm - spring_nm) - self.kd_nms_per_rad * motor_rad_s
    }
}

impl tonus_device::Controller for __Type__Controller {
    fn update(
        &mut self,
        state: &DeviceState,
        reference: &BehaviourRef,
        command: &mut MotorCommand,
    ) {
        let desired = reference.effort[0];
        let spring = state.spring_effort[0];
        command.joints = 1;
        command.mode[0] = CommandMode::Effort as u32;
        command.effort[0] = self.step(desired, spring, state.motor_velocity[0]);
        command.desired_effort[0] = desired;
        command.estimated_effort[0] = spring;
    }

    fn reset(&mut self) {}
}
