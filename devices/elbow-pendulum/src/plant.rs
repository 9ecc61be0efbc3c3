//! The simulated device and the arm on it: forearm and pendulum move as one
//! (the hand holds the handle), driven by the person and by the SEE, whose
//! other end the motor's position loop places.

use crate::participant::{G, Participant};
use crate::profile::PendulumProfile;
use tonus_control::Differentiator;

/// Sub-steps per loop period (the SEE-forearm mode is a few Hz; 0.1 ms is
/// far inside it and inside the stops' stiffness).
const SUBSTEPS: usize = 10;

/// The true mechanical state.
#[derive(Debug, Clone, Copy, Default)]
pub struct Mechanics {
    /// Forearm and pendulum angle from hanging straight down, rad.
    pub angle: f64,
    /// Its velocity, rad/s.
    pub velocity: f64,
    /// Motor-side angle of the SEE, rad.
    pub motor_angle: f64,
    /// Motor-side velocity, rad/s.
    pub motor_velocity: f64,
    /// The SEE's torque on the pendulum, N·m.
    pub see_torque: f64,
    /// The person's torque on the forearm, N·m.
    pub person_torque: f64,
}

/// The device with the participant's arm on it.
pub struct Plant {
    p: PendulumProfile,
    person: Participant,
    m: Mechanics,
    t: f64,
    last_target: Option<f64>,
}

impl Plant {
    /// The forearm at the participant's start angle, the SEE relaxed.
    pub fn new(p: PendulumProfile, person: Participant) -> Self {
        let start = person.start;
        Self {
            p,
            person,
            m: Mechanics {
                angle: start,
                motor_angle: start,
                ..Mechanics::default()
            },
            t: 0.0,
            last_target: None,
        }
    }

    /// The mechanics.
    pub fn mechanics(&self) -> &Mechanics {
        &self.m
    }

    /// The participant.
    pub fn participant(&self) -> &Participant {
        &self.person
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// The SEE's torque for a deflection (motor side minus pendulum side):
    /// the springs, then the stops past the largest deflection, within what
    /// the motor can hold.
    pub fn see_torque(&self, deflection: f64) -> f64 {
        let s = &self.p.see;
        let max = s.max_deflection_rad.get();
        let mut tau = s.stiffness_nm_per_rad.get() * deflection;
        if deflection.abs() > max {
            tau +=
                s.stop_stiffness_nm_per_rad.get() * (deflection.abs() - max) * deflection.signum();
        }
        let limit = self.p.motor.torque_limit_nm.get();
        tau.clamp(-limit, limit)
    }

    /// Advances by `dt_s` with a motor position set point (`None`: the
    /// driver is off and the gearbox holds the motor). The position loop is a
    /// second-order one with velocity feed-forward from the set points.
    pub fn step(&mut self, motor_target_rad: Option<f64>, dt_s: f64) {
        let person = self
            .person
            .step(self.t, self.m.angle, self.m.velocity, dt_s);
        self.m.person_torque = person;
        let (pd, mo) = (&self.p.pendulum, &self.p.motor);
        let inertia = self.person.inertia + pd.inertia_kgm2.get();
        let damping = self.person.damping + pd.damping_nms_per_rad.get();
        let gravity = (self.person.mass * self.person.length + pd.mass_length_kgm.get()) * G;
        let wn = core::f64::consts::TAU * mo.position_loop_hz.get();
        let zeta = mo.position_loop_damping.get();
        let h = dt_s / SUBSTEPS as f64;
        // The driver's velocity feed-forward: the set point's own rate.
        let target_velocity = match (motor_target_rad, self.last_target) {
            (Some(now), Some(before)) => (now - before) / dt_s,
            _ => 0.0,
        };
        self.last_target = motor_target_rad;
        for _ in 0..SUBSTEPS {
            match motor_target_rad {
                Some(target) => {
                    let a = wn * wn * (target - self.m.motor_angle)
                        + 2.0 * zeta * wn * (target_velocity - self.m.motor_velocity);
                    self.m.motor_velocity += h * a;
                    self.m.motor_angle += h * self.m.motor_velocity;
                }
                None => self.m.motor_velocity = 0.0,
            }
            let see = self.see_torque(self.m.motor_angle - self.m.angle);
            self.m.see_torque = see;
            let acc =
                (person + see - damping * self.m.velocity - gravity * self.m.angle.sin()) / inertia;
            self.m.velocity += h * acc;
            self.m.angle += h * self.m.velocity;
        }
        self.t += dt_s;
    }
}

/// What the encoders and the estimator make of the mechanics.
#[derive(Debug, Clone, Copy, Default)]
pub struct Reading {
    /// Pendulum angle, rad.
    pub angle: f64,
    /// Filtered velocity, rad/s.
    pub velocity: f64,
    /// Filtered acceleration, rad/s².
    pub acceleration: f64,
    /// Motor-side angle, rad.
    pub motor_angle: f64,
    /// Filtered motor-side velocity, rad/s.
    pub motor_velocity: f64,
    /// The SEE's torque from the two encoders, N·m.
    pub see_torque: f64,
}

impl Reading {
    /// Writes the reading into the driver's state; `person_nm` is the
    /// person's torque where it is known (the simulation's truth), else 0.
    pub fn write(&self, state: &mut tonus_messages::DeviceState, person_nm: f64) {
        state.joints = 1;
        state.position[0] = self.angle;
        state.velocity[0] = self.velocity;
        state.acceleration[0] = self.acceleration;
        state.motor_position[0] = self.motor_angle;
        state.motor_velocity[0] = self.motor_velocity;
        state.spring_effort[0] = self.see_torque;
        state.interaction_effort[0] = person_nm;
    }
}

/// Two encoders (0.018 deg) and the velocity estimates.
pub struct Sensors {
    quantum: f64,
    k: f64,
    pendulum: Differentiator,
    motor: Differentiator,
}

impl Sensors {
    /// From a profile, at period `dt_s`.
    pub fn new(p: &PendulumProfile, dt_s: f64) -> Self {
        let f = p.sensors.velocity_filter_hz.get();
        Self {
            quantum: core::f64::consts::TAU / p.sensors.counts_per_rev as f64,
            k: p.see.stiffness_nm_per_rad.get(),
            pendulum: Differentiator::new(f, core::f64::consts::FRAC_1_SQRT_2, dt_s),
            motor: Differentiator::new(f, core::f64::consts::FRAC_1_SQRT_2, dt_s),
        }
    }

    /// One sample.
    pub fn read(&mut self, m: &Mechanics) -> Reading {
        let q = |x: f64| (x / self.quantum).round() * self.quantum;
        self.estimate(q(m.angle), q(m.motor_angle))
    }

    /// One sample from the encoders' readings (rad, already quantized: a
    /// drive's counts).
    pub fn estimate(&mut self, angle: f64, motor_angle: f64) -> Reading {
        let (_, velocity, acceleration) = self.pendulum.step(angle);
        let (_, motor_velocity, _) = self.motor.step(motor_angle);
        Reading {
            angle,
            velocity,
            acceleration,
            motor_angle,
            motor_velocity,
            see_torque: self.k * (motor_angle - angle),
        }
    }
}
