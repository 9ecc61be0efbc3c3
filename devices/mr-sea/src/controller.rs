//! Cascaded force-velocity control (Sec. III-B and IV-B of the MR-SEA paper).
//!
//! The motor is a velocity source: the outer loop asks for a cable velocity
//! proportional to the force error, v = k_pf (F_des − F_S), with F_S the
//! spring's force on the load. A 0.19 N dead-zone on the error keeps the motor
//! off around the set point (the velocity controller cannot regulate below
//! 14 rpm and would switch otherwise). k_pf is scheduled linearly with the
//! stiffness the behaviour renders; in zero-force mode it is 0.12 m/(s·N), a
//! damper of 1/k_pf = 8.33 N·s/m (eq. 7).

use crate::profile::MrSeaProfile;
use tonus_messages::{BehaviourRef, CommandMode, DeviceState, MotorCommand};

/// The MR-SEA's controller.
#[derive(Debug, Clone)]
pub struct MrSeaController {
    p: MrSeaProfile,
}

impl MrSeaController {
    /// For `profile` (with any session overrides already applied).
    pub fn new(profile: &MrSeaProfile) -> Self {
        Self { p: profile.clone() }
    }

    /// One step on numbers: the cable velocity to command (None: motor off).
    pub fn step(
        &self,
        spring_force_n: f64,
        desired_n: f64,
        stiffness_n_per_m: Option<f64>,
    ) -> Option<f64> {
        let kpf = self.p.kpf(stiffness_n_per_m);
        let e = desired_n - spring_force_n;
        let dz = self.p.controller.dead_zone_n.get();
        if e.abs() <= dz {
            return None;
        }
        // A continuous dead-zone: the error beyond it.
        Some(kpf * (e - dz * e.signum()))
    }
}

impl tonus_device::Controller for MrSeaController {
    fn update(
        &mut self,
        state: &DeviceState,
        reference: &BehaviourRef,
        command: &mut MotorCommand,
    ) {
        let stiffness = (reference.impedance_mask & 1 != 0).then_some(reference.stiffness[0]);
        let f_s = state.spring_effort[0];
        let f_des = reference.effort[0];
        command.joints = 1;
        match self.step(f_s, f_des, stiffness) {
            Some(v) => {
                command.mode[0] = CommandMode::Velocity as u32;
                command.velocity[0] = v;
            }
            None => {
                command.mode[0] = CommandMode::Off as u32;
                command.velocity[0] = 0.0;
            }
        }
        command.desired_effort[0] = f_des;
        command.estimated_effort[0] = f_s;
    }

    fn reset(&mut self) {}
}
