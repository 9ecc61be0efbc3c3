//! The trainer's low-level loop (Sec. II-C of the task-trainer paper).
//!
//! Desired user torque, eq. (7): τ_user_d = τ_muscle + τ_dyn, with the virtual
//! human forearm τ_dyn = I_H θ_F'' + m_H g l cos θ_F (eq. 11). Behaviours
//! report the torque they render *on the person* (a resisting tissue pushes
//! against the motion), which is the opposite of the paper's felt τ_muscle:
//! τ_muscle = −τ_behaviour.
//!
//! Feedback C_FB: a torque loop on e = τ_user_d − τ̂_user (eq. 17) whose output is
//! a change of motor velocity added to the motor velocity measured at the
//! previous step, θ_m'_d = θ_m'_prev + Δθ_m'_d, inside a PI velocity loop that
//! outputs the geared motor torque the drive applies through its current loop.
//!
//! How the paper's words are read, and why:
//!
//! - The torque loop is a PI in incremental form,
//!   Δθ_m'_d = −[k_p (e_k − e_(k−1)) + k_i T e_k]. With a velocity loop that
//!   holds the velocity it is given, the increments sum to the classic
//!   velocity-sourced SEA law θ_m'_d = −(k_p e + k_i ∫e), whose closed-loop
//!   torque bandwidth with the forearm grounded is set by k_s k_p (tuned to the
//!   paper's ~4 Hz and ~7.5 Hz). Read as a positional PI whose output is added
//!   each step, the loop integrates twice; every such setting we tried on this
//!   plant that reaches those bandwidths was unstable.
//! - Δθ_m'_d also carries the change of the forearm velocity over the step.
//!   The paper calls adding the previous motor velocity "in the same spirit of
//!   load motion compensation" [32]; with an integrating velocity loop the
//!   previous velocity alone is forgotten by the integrator, and the error of
//!   a 1 s stretch with feedback only is ~3.8 N·m, an order of magnitude above
//!   Table VI's C_FB column. With the forearm's velocity change it is ~0.2 N·m.
//! - With the previous measured velocity as its base, the velocity PI's
//!   integral gain times the period acts as its proportional gain (k_i T = 44
//!   N·m·s/rad gives the stated ~40 Hz on I_m = 0.15 kg·m²), and its
//!   proportional gain as a small virtual inertia.

use crate::profile::{ControllerSection, ElbowProfile, G};
use tonus_control::{Dob, Pi, Tf2};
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
    gains: ControllerSection,
    dt: f64,
    velocity: Pi,
    torque_kp: f64,
    torque_ki: f64,
    prev_error: Option<f64>,
    prev_motor_velocity: Option<f64>,
    dob: Option<Dob>,
}

impl ElbowController {
    /// A controller for `profile` with the given settings, at period `dt_s`.
    pub fn new(profile: &ElbowProfile, settings: Settings, dt_s: f64) -> Self {
        let model = Model::from_profile(profile);
        let gains = profile.controller.clone();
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
            velocity: Pi::new(
                gains.velocity_kp_nms_per_rad.get(),
                gains.velocity_ki_nm_per_rad.get(),
                dt_s,
                model.effort_max,
            ),
            torque_kp: kp,
            torque_ki: ki,
            prev_error: None,
            dob: settings.disturbance_observer.then(|| {
                let c = &profile.controller;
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
            gains,
            dt: dt_s,
            prev_motor_velocity: None,
        }
    }

    /// The settings in use.
    pub fn settings(&self) -> Settings {
        self.settings
    }

    /// One step: returns (geared motor torque command, τ_user_d, τ̂_user).
    pub fn step(&mut self, m: &Measured, behaviour_torque: f64) -> (f64, f64, f64) {
        let muscle = -behaviour_torque;
        let desired = muscle + self.model.virtual_forearm(m.angle, m.acceleration);
        let error = desired - m.user_torque;
        // τ_s = k_s (θ_F − θ_m): turning the motor forward lowers the user torque.
        let prev_error = self.prev_error.unwrap_or(error);
        self.prev_error = Some(error);
        // The torque loop's change of motor velocity (an incremental PI on the
        // torque error), plus the forearm's own change of velocity over the
        // step: load motion compensation, so the motor follows the person.
        let delta = -(self.torque_kp * (error - prev_error) + self.torque_ki * error * self.dt)
            + m.acceleration * self.dt;
        let prev = self.prev_motor_velocity.unwrap_or(m.motor_velocity);
        let limit = self.gains.velocity_limit_rad_s.get();
        let velocity_ref = (prev + delta).clamp(-limit, limit);
        self.prev_motor_velocity = Some(m.motor_velocity);
        let mut command = self.velocity.step(velocity_ref - m.motor_velocity);
        if self.settings.feedforward {
            command += self.feedforward(m, muscle, (velocity_ref - prev) / self.dt);
        }
        if let Some(dob) = self.dob.as_mut() {
            // The observer's plant output: the spring torque the motor transmits.
            command = dob.step(command, -m.spring_torque);
        }
        let applied = command.clamp(-self.model.effort_max, self.model.effort_max);
        if let Some(dob) = self.dob.as_mut() {
            dob.applied(applied);
        }
        (applied, desired, m.user_torque)
    }

    /// C_FF, eq. (12): the inertia and gravity difference between the human and
    /// the trainer forearm, the motor inertia at the reference acceleration, and
    /// the muscle torque.
    ///
    /// The paper also feeds the previous step's spring torque forward. Eq. (12)
    /// already is the whole motor torque for the desired user torque
    /// (τ_m = I_m θ_m'' − τ_s,desired, from eqs. 8-10): adding τ_s,prev counts
    /// the spring twice, and raised the tracking error in every condition we
    /// simulated, so it is left out.
    fn feedforward(&self, m: &Measured, muscle: f64, motor_acceleration_ref: f64) -> f64 {
        let md = &self.model;
        let inertia_delta = md.human_inertia - md.trainer_inertia;
        let mass_delta = md.human_mass - md.trainer_mass;
        -inertia_delta * m.acceleration - mass_delta * G * md.com_distance * m.angle.cos()
            + md.motor_inertia * motor_acceleration_ref
            - muscle
    }
}

/// What the controller reads of a state, SI, joint side.
#[derive(Debug, Clone, Copy, Default)]
pub struct Measured {
    /// θ_F.
    pub angle: f64,
    /// θ_F'' (filtered).
    pub acceleration: f64,
    /// θ_m' (filtered).
    pub motor_velocity: f64,
    /// τ_s = k_s (θ_F − θ_m), eq. (16).
    pub spring_torque: f64,
    /// τ̂_user, eq. (17).
    pub user_torque: f64,
}

impl Measured {
    /// From a device state's first joint.
    pub fn from_state(state: &DeviceState) -> Self {
        Self {
            angle: state.position_rad[0],
            acceleration: state.acceleration_rad_s2[0],
            motor_velocity: state.motor_velocity_rad_s[0],
            spring_torque: state.spring_torque_nm[0],
            user_torque: state.interaction_torque_nm[0],
        }
    }

    /// From a sensor reading of the simulated trainer.
    pub fn from_reading(r: &crate::plant::Reading) -> Self {
        Self {
            angle: r.forearm_angle,
            acceleration: r.forearm_acceleration,
            motor_velocity: r.motor_velocity,
            spring_torque: r.spring_torque,
            user_torque: r.user_torque,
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
            self.step(&Measured::from_state(state), reference.torque_nm[0]);
        command.joints = 1;
        command.mode[0] = CommandMode::Effort as u32;
        command.effort[0] = effort;
        command.desired_torque_nm[0] = desired;
        command.estimated_torque_nm[0] = estimated;
    }

    fn reset(&mut self) {
        self.velocity.reset();
        self.prev_error = None;
        self.prev_motor_velocity = None;
        if let Some(d) = self.dob.as_mut() {
            d.reset();
        }
    }
}
