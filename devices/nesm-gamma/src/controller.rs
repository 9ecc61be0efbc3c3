//! The low-level layer (Sec. II-E, Fig. 7) at 1 kHz, per joint: the placed
//! 2p2z controller (see [`crate::design`]) from the torque error to the motor
//! torque, on the desired torque τ_G + τ_h (eq. 10's gravity compensation
//! from the DH model plus the behaviour's torque on the person; τ_h = 0 is the
//! transparent mode). The sI/E joint works at the humerus: its SEA gives
//! torques × r_t and turns by angles / r_t (eq. 7).

use crate::design::{Rfsea, place};
use crate::kinematics::Arm;
use crate::profile::NesmProfile;
use tonus_control::Biquad;
use tonus_messages::{BehaviourRef, CommandMode, DeviceState, MotorCommand};

/// The four joints' torque loops.
#[derive(Debug, Clone)]
pub struct NesmController {
    arm: Arm,
    loops: Vec<Biquad>,
    gear: [f64; 4],
    scale: [f64; 4],
    limit: [f64; 4],
    gravity: bool,
}

/// The unit of joint `i` as eq. (11) sees it.
pub fn rfsea(p: &NesmProfile, i: usize) -> Rfsea {
    let j = &p.joint[i];
    Rfsea {
        k_s: j.stiffness_nm_per_rad.get(),
        n: j.gear_ratio.get(),
        i_m: j.motor_inertia_kgm2.get(),
        b_f: j.motor_damping_nms_per_rad.get(),
    }
}

/// Person-side units over SEA-side units for joint `i` (r_t on sI/E).
pub fn scale(p: &NesmProfile, i: usize) -> f64 {
    if i == 2 {
        p.differential.z.get() / 2.0
    } else {
        1.0
    }
}

impl NesmController {
    /// Designs the four loops from `p` by pole placement.
    pub fn new(p: &NesmProfile, gravity: bool) -> Result<Self, String> {
        let c = &p.controller;
        let nyquist_quarter = 0.25 * p.device.rate_hz.get();
        if c.pole_pair_hz.get() > nyquist_quarter {
            return Err(format!(
                "pole_pair_hz = {} Hz is out of range: the discrete controller places poles up to rate_hz / 4 = {} Hz",
                tonus_config::sig6(c.pole_pair_hz.get()),
                tonus_config::sig6(nyquist_quarter)
            ));
        }
        let w0 = std::f64::consts::TAU * c.pole_pair_hz.get();
        let mut loops = Vec::new();
        for i in 0..4 {
            let d = place(
                &rfsea(p, i),
                w0,
                c.pole_pair_damping.get(),
                [c.real_pole_factors[0].get(), c.real_pole_factors[1].get()],
            )
            .map_err(|e| format!("joint {}: {e}", p.joint[i].name))?;
            loops.push(d.discretize(p.device.period_s()));
        }
        Ok(Self {
            arm: Arm::new(p),
            loops,
            gear: std::array::from_fn(|i| p.joint[i].gear_ratio.get() + 1.0),
            scale: std::array::from_fn(|i| scale(p, i)),
            limit: std::array::from_fn(|i| p.joint[i].torque_max_nm.get()),
            gravity,
        })
    }
}

impl tonus_device::Controller for NesmController {
    fn update(
        &mut self,
        state: &DeviceState,
        reference: &BehaviourRef,
        command: &mut MotorCommand,
    ) {
        let q: [f64; 4] = std::array::from_fn(|i| state.position[i]);
        let tau_g = if self.gravity {
            self.arm.compensation(&q)
        } else {
            [0.0; 4]
        };
        command.joints = 4;
        for (i, g) in tau_g.iter().enumerate() {
            let behaviour = if reference.effort[i].is_finite() {
                reference.effort[i]
            } else {
                0.0
            };
            let desired = (g + behaviour) / self.scale[i];
            let measured = state.spring_effort[i] / self.scale[i];
            let tau_m = self.loops[i].step(desired - measured);
            // The motor's torque as the output would see it at DC, within the unit's limit.
            let effort = (self.gear[i] * tau_m).clamp(-self.limit[i], self.limit[i]);
            command.mode[i] = CommandMode::Effort as u32;
            command.effort[i] = effort;
            command.desired_effort[i] = behaviour;
            command.estimated_effort[i] = state.spring_effort[i] - g;
        }
    }

    fn reset(&mut self) {
        for l in &mut self.loops {
            l.reset();
        }
    }
}
