//! The trainer's low-level loop (Sec. II-C of the task-trainer paper).
//!
//! Desired user torque, eq. (7): τ_user_d = τ_muscle + τ_dyn, with the virtual
//! human forearm τ_dyn = I_H θ_F'' + m_H g l cos θ_F (eq. 11). Behaviours
//! report the torque they render *on the person* (a resisting tissue pushes
//! against the motion), which is the opposite of the paper's felt τ_muscle:
//! τ_muscle = −τ_behaviour.
//!
//! Three parts, each switchable for the ablation of Table VI:
//!
//! - C_FB: a torque loop on e = τ_user_d − τ̂_user (eq. 17) whose output is the
//!   motor velocity θ_m'_d, inside a velocity loop whose output is the geared
//!   motor torque the drive applies through its current loop.
//! - C_FF, eq. (12): τ_m,ff = I_m θ_m,d'' − τ_s,d, with τ_s,d = τ_muscle +
//!   I_Δ θ_F'' + m_Δ g l cos θ_F the spring torque that gives τ_user_d. That is
//!   eq. (8) solved for the motor torque along the desired spring torque, so
//!   the motor trajectory it implies, θ_m,d = θ_F − τ_s,d / k_s, is fed to the
//!   velocity loop too (θ_m,d' = θ_F' − τ_s,d' / k_s).
//! - C_DOB, eqs. (14)-(15): the observer around the motor-torque-to-spring-torque
//!   plant, with the nominal P_n (8 Hz) and the 15 Hz Butterworth Q.
//!
//! How the paper's words are read, and why:
//!
//! - The paper adds the torque loop's output to the motor velocity measured at
//!   the previous step, θ_m'_d = θ_m'_prev + Δθ_m'_d, and closes a PI velocity
//!   loop on it. Summed over the steps, that is the velocity-sourced SEA law
//!   θ_m'_d = θ_F' − (k_p e + k_i ∫e) (the forearm's velocity is the "load
//!   motion compensation" the paper cites), the velocity PI's integral gain
//!   times the period acting as its proportional gain (k_i T = 44 N·m·s/rad
//!   gives the stated ~40 Hz on I_m = 0.15 kg·m²) and its proportional gain as
//!   a small virtual inertia. The loop is written in that summed form because
//!   its state then survives the drive's limits: in the incremental form the
//!   P action lives in the velocity PI's integral, and an anti-windup that
//!   freezes the integral while the drive is saturated threw away every
//!   increment of those steps (a spasticity catch took ~400 ms to build
//!   instead of ~40 ms); one that lets it run wound it up while the driver's
//!   bumper held the arm at the end of its range. Here only ∫e is frozen, and
//!   only while the last command was not applied as computed.
//! - The torque gains are SI values tuned on this plant to the paper's
//!   closed-loop bandwidths with the forearm grounded: 4.0 Hz, and 7.65 Hz for
//!   the high-gain setting (the paper: ~4 and ~7.5 Hz; tests/loop_bandwidth.rs).
//! - C_FF needs τ_s,d' and τ_s,d''. Taken from an ideal step (spasticity's
//!   catch) they are impulses no drive gives; clipped by the drive, their
//!   braking half survives the accelerating half and the inversion drives the
//!   motor the wrong way (+8 N·m of error at MAS 3). So τ_s,d is first shaped
//!   to what the drive can follow (`tonus_control::Shaper`, time-optimal for
//!   a step: |τ_s''| at most k_s / I_m times the drive's peak torque and
//!   `feedforward_effort_fraction`, the drivetrain's losses left to the
//!   feedback), then differentiated through `feedforward_filter_hz` (25 Hz). The virtual inertia's
//!   share I_Δ θ_F'' is left out of the differentiation: it is θ_F'' already,
//!   and its derivatives would be the encoder's noise.
//! - The paper also feeds the previous step's spring torque forward. Eq. (12)
//!   already is the whole motor torque for the desired spring torque; adding
//!   τ_s,prev counts the spring twice and raised the error in every condition
//!   we simulated, so it is left out.

use crate::profile::{ElbowProfile, G};
use tonus_control::{Differentiator, Dob, Shaper, Tf2};
use tonus_messages::{BehaviourRef, CommandMode, DeviceState, MotorCommand};

/// Which parts of the controller are on (the ablation of Table VI).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Settings {
    /// C_FF, eq. (12).
    pub feedforward: bool,
    /// C_DOB, eqs. (14)-(15).
    pub disturbance_observer: bool,
    /// The high-gain torque loop.
    pub high_gain: bool,
}

/// Nominal model the controller uses, SI, joint side.
#[derive(Debug, Clone, Copy)]
pub struct Model {
    /// I_m.
    pub motor_inertia: f64,
    /// k_s.
    pub spring_stiffness: f64,
    /// I_T.
    pub trainer_inertia: f64,
    /// m_T.
    pub trainer_mass: f64,
    /// l.
    pub com_distance: f64,
    /// I_H.
    pub human_inertia: f64,
    /// m_H.
    pub human_mass: f64,
    /// Largest geared motor torque.
    pub effort_max: f64,
}

impl Model {
    /// From a profile.
    pub fn from_profile(p: &ElbowProfile) -> Self {
        let plant = p.plant_params();
        Self {
            motor_inertia: plant.motor_inertia,
            spring_stiffness: plant.spring_stiffness,
            trainer_inertia: plant.forearm_inertia,
            trainer_mass: plant.forearm_mass,
            com_distance: plant.com_distance,
            human_inertia: p.virtual_forearm.inertia_kgm2.get(),
            human_mass: p.virtual_forearm.mass_kg.get(),
            effort_max: plant.effort_max,
        }
    }

    /// τ_dyn of eq. (11): the virtual human forearm.
    pub fn virtual_forearm(&self, angle: f64, acceleration: f64) -> f64 {
        self.human_inertia * acceleration + self.human_mass * G * self.com_distance * angle.cos()
    }
}

/// The elbow trainer's controller.
#[derive(Debug, Clone)]
pub struct ElbowController {
    model: Model,
    settings: Settings,
    /// The largest motor velocity the torque loop may ask for.
    velocity_limit: f64,
    dt: f64,
    velocity_kp: f64,
    velocity_ki: f64,
    torque_kp: f64,
    torque_ki: f64,
    /// ∫ (τ_user_d − τ̂_user) dt, N·m·s.
    torque_integral: f64,
    /// The motor velocity asked for at the last step, θ_m'_d.
    prev_target: Option<f64>,
    /// θ_m'_d − θ_m' at the last step.
    prev_miss: Option<f64>,
    dob: Option<Dob>,
    /// τ_s,d as the drive can follow it, with its derivatives (C_FF).
    spring_ref: Shaper,
    spring_ref_rate: Differentiator,
    /// The command of the last step, before and after the drive's limit.
    last_command: Option<f64>,
    last_applied: Option<f64>,
}

impl ElbowController {
    /// A controller for `profile` with the given settings, at period `dt_s`.
    pub fn new(profile: &ElbowProfile, settings: Settings, dt_s: f64) -> Self {
        let model = Model::from_profile(profile);
        let gains = &profile.controller;
        let (kp, ki) = if settings.high_gain {
            (
                gains.torque_kp_high_gain_rad_per_nms.get(),
                gains.torque_ki_high_gain_rad_per_nms2.get(),
            )
        } else {
            (
                gains.torque_kp_rad_per_nms.get(),
                gains.torque_ki_rad_per_nms2.get(),
            )
        };
        Self {
            velocity_kp: gains.velocity_kp_nms_per_rad.get(),
            velocity_ki: gains.velocity_ki_nm_per_rad.get(),
            torque_integral: 0.0,
            prev_target: None,
            prev_miss: None,
            torque_kp: kp,
            torque_ki: ki,
            dob: settings.disturbance_observer.then(|| {
                let c = gains;
                Dob::new(
                    Tf2::second_order(
                        c.dob_nominal_numerator_per_s2.get(),
                        c.dob_nominal_damping_per_s.get(),
                        c.dob_nominal_stiffness_per_s2.get(),
                    ),
                    Tf2::second_order(
                        c.dob_q_numerator_per_s2.get(),
                        c.dob_q_damping_per_s.get(),
                        c.dob_q_stiffness_per_s2.get(),
                    ),
                    dt_s,
                )
            }),
            model,
            settings,
            velocity_limit: gains.velocity_limit_rad_s.get(),
            dt: dt_s,
            // The motor's acceleration with the share of the drive allowed,
            // and half its speed limit (the other half follows the person),
            // as rates of the spring torque.
            spring_ref: Shaper::new(
                model.spring_stiffness * gains.feedforward_effort_fraction.get() * model.effort_max
                    / model.motor_inertia,
                model.spring_stiffness * 0.5 * gains.velocity_limit_rad_s.get(),
                gains.feedforward_filter_hz.get(),
                dt_s,
            ),
            spring_ref_rate: Differentiator::new(
                gains.feedforward_filter_hz.get(),
                std::f64::consts::FRAC_1_SQRT_2,
                dt_s,
            ),
            last_command: None,
            last_applied: None,
        }
    }

    /// The settings in use.
    pub fn settings(&self) -> Settings {
        self.settings
    }

    /// One step: returns (geared motor torque command, τ_user_d, τ̂_user).
    pub fn step(&mut self, m: &Measured, behaviour_torque: f64) -> (f64, f64, f64) {
        let md = self.model;
        // Was the last command applied as computed? The drive's limit, the
        // driver's enable ramp, its bumper at the range of motion or a fault
        // ramp may have changed it; the observer must learn what was applied,
        // and the torque loop's integral must not wind up meanwhile.
        let applied_last = m.applied_effort.or(self.last_applied);
        let limited = match (applied_last, self.last_command) {
            (Some(applied), Some(computed)) => (applied - computed).abs() > 1e-9,
            _ => false,
        };
        if let (Some(applied), Some(dob)) = (applied_last, self.dob.as_mut()) {
            dob.applied(applied);
        }
        let muscle = -behaviour_torque;
        let desired = muscle + md.virtual_forearm(m.angle, m.acceleration);
        // C_FF's reference. τ_s,d, the spring torque that gives τ_user_d
        // (eq. 17 solved for τ_s), has a smooth part (muscle and gravity) and
        // the virtual inertia's share, which is θ_F'' already: differentiated
        // again it would be the encoder's noise. The smooth part is shaped to
        // what the drive can follow, then differentiated.
        let inertia_share = (md.human_inertia - md.trainer_inertia) * m.acceleration;
        let smooth =
            muscle + (md.human_mass - md.trainer_mass) * G * md.com_distance * m.angle.cos();
        let (mut ff_velocity, mut ff) = (0.0, 0.0);
        if self.settings.feedforward {
            let (shaped, _, _) = self.spring_ref.step(smooth);
            let (_, rate, _) = self.spring_ref_rate.step(shaped);
            // The motor trajectory that makes it: θ_m,d = θ_F − τ_s,d / k_s.
            ff_velocity = -rate / md.spring_stiffness;
            // Eq. (12) without its inertia term, added below: −τ_s,d.
            ff = -(shaped + inertia_share);
        }
        // The torque loop: the motor velocity asked for is the forearm's
        // (load motion compensation, so the motor follows the person), the
        // feedforward's, and the PI on the torque error. τ_s = k_s (θ_F − θ_m):
        // turning the motor forward lowers the user torque.
        let error = desired - m.user_torque;
        if !limited {
            self.torque_integral += error * self.dt;
        }
        let limit = self.velocity_limit;
        let target = (m.velocity + ff_velocity
            - self.torque_kp * error
            - self.torque_ki * self.torque_integral)
            .clamp(-limit, limit);
        let step_change = target - self.prev_target.unwrap_or(target);
        self.prev_target = Some(target);
        // The velocity loop.
        let miss = target - m.motor_velocity;
        let miss_change = miss - self.prev_miss.unwrap_or(miss);
        self.prev_miss = Some(miss);
        let mut command = self.velocity_ki * self.dt * miss + self.velocity_kp * miss_change;
        if self.settings.feedforward {
            // Eq. (12): τ_m = I_m θ_m,d'' − τ_s,d, θ_m,d'' the velocity reference's rate.
            ff += md.motor_inertia * step_change / self.dt;
        }
        command += ff;
        if let Some(dob) = self.dob.as_mut() {
            // The observer's plant output: the spring torque the motor transmits.
            command = dob.step(command, -m.spring_torque);
        }
        let applied = command.clamp(-md.effort_max, md.effort_max);
        self.last_command = Some(command);
        self.last_applied = Some(applied);
        (applied, desired, m.user_torque)
    }
}

/// What the controller reads of a state, SI, joint side.
#[derive(Debug, Clone, Copy, Default)]
pub struct Measured {
    /// θ_F.
    pub angle: f64,
    /// θ_F' (filtered).
    pub velocity: f64,
    /// θ_F'' (filtered).
    pub acceleration: f64,
    /// θ_m' (filtered).
    pub motor_velocity: f64,
    /// τ_s = k_s (θ_F − θ_m), eq. (16).
    pub spring_torque: f64,
    /// τ̂_user = τ_s + I_T θ_F'' + m_T g l cos θ_F, eq. (17).
    pub user_torque: f64,
    /// The effort the driver applied over the last period, when known (its
    /// enable ramp, bumper or fault ramp may have changed the command).
    pub applied_effort: Option<f64>,
}

impl Measured {
    /// From a device state's first joint.
    pub fn from_state(state: &DeviceState) -> Self {
        Self {
            angle: state.position[0],
            velocity: state.velocity[0],
            acceleration: state.acceleration[0],
            motor_velocity: state.motor_velocity[0],
            spring_torque: state.spring_effort[0],
            user_torque: state.interaction_effort[0],
            applied_effort: Some(state.applied_effort[0]),
        }
    }

    /// From a sensor reading of the simulated trainer.
    pub fn from_reading(r: &crate::plant::Reading) -> Self {
        Self {
            angle: r.forearm_angle,
            velocity: r.forearm_velocity,
            acceleration: r.forearm_acceleration,
            motor_velocity: r.motor_velocity,
            spring_torque: r.spring_torque,
            user_torque: r.user_torque,
            applied_effort: None,
        }
    }
}

impl tonus_device::Controller for ElbowController {
    fn update(
        &mut self,
        state: &DeviceState,
        reference: &BehaviourRef,
        command: &mut MotorCommand,
    ) {
        let (effort, desired, estimated) =
            self.step(&Measured::from_state(state), reference.effort[0]);
        command.joints = 1;
        command.mode[0] = CommandMode::Effort as u32;
        command.effort[0] = effort;
        command.desired_effort[0] = desired;
        command.estimated_effort[0] = estimated;
    }

    fn reset(&mut self) {
        self.torque_integral = 0.0;
        self.prev_target = None;
        self.prev_miss = None;
        self.spring_ref.reset();
        self.spring_ref_rate.reset();
        self.last_command = None;
        self.last_applied = None;
        if let Some(d) = self.dob.as_mut() {
            d.reset();
        }
    }
}
