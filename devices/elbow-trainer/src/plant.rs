//! The simulated trainer: two-mass SEA (eqs. 8-9), forearm gravity, hard stops,
//! motor drive limits, the operator, and the sensors.

use crate::examiner::Operator;
use crate::profile::{G, PlantParams};
use tonus_control::Differentiator;

/// State of the simulated mechanics, joint side.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Mechanics {
    /// θ_m: motor angle reflected to the elbow, rad.
    pub motor_angle: f64,
    /// θ_m'.
    pub motor_velocity: f64,
    /// θ_F: forearm angle, rad.
    pub forearm_angle: f64,
    /// θ_F'.
    pub forearm_velocity: f64,
    /// Geared motor torque N·τ_m delivered by the drive's current loop (before η).
    pub drive_torque: f64,
}

/// The trainer's mechanics with its operator; advanced by [`Plant::step`].
#[derive(Debug, Clone)]
pub struct Plant {
    p: PlantParams,
    operator: Operator,
    m: Mechanics,
    t: f64,
    interaction: f64,
    forearm_acceleration: f64,
}

/// Sub-steps of the integrator per loop period: the hard stops (~2000 N·m/rad on
/// ~0.07 kg·m²) ring at ~27 Hz and the coupled spring modes below 10 Hz, so
/// four RK4 steps per millisecond are far inside stability and accuracy.
const SUBSTEPS: usize = 4;

impl Plant {
    /// A plant at rest at the operator's start angle, spring relaxed.
    pub fn new(p: PlantParams, operator: Operator) -> Self {
        let start = operator.start_rad();
        Self {
            p,
            operator,
            m: Mechanics {
                motor_angle: start,
                forearm_angle: start,
                ..Mechanics::default()
            },
            t: 0.0,
            interaction: 0.0,
            forearm_acceleration: 0.0,
        }
    }

    /// Physical parameters.
    pub fn params(&self) -> &PlantParams {
        &self.p
    }

    /// The true mechanical state.
    pub fn mechanics(&self) -> &Mechanics {
        &self.m
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// The true torque the operator applies to the trainer's forearm, N·m.
    pub fn true_interaction_torque(&self) -> f64 {
        self.interaction
    }

    /// The true forearm acceleration, rad/s².
    pub fn true_forearm_acceleration(&self) -> f64 {
        self.forearm_acceleration
    }

    /// The operator.
    pub fn operator(&self) -> &Operator {
        &self.operator
    }

    /// Torque of the mechanical stops on the forearm.
    fn stop_torque(&self, angle: f64, velocity: f64) -> f64 {
        let p = &self.p;
        if angle < p.rom_min {
            (p.stop_stiffness * (p.rom_min - angle) - p.stop_damping * velocity).max(0.0)
        } else if angle > p.rom_max {
            (p.stop_stiffness * (p.rom_max - angle) - p.stop_damping * velocity).min(0.0)
        } else {
            0.0
        }
    }

    /// Where the operator's hand aims at time `t`: the examiner's reference
    /// angle and velocity (a blocked forearm aims nowhere).
    fn aim(&self, t: f64) -> (f64, f64) {
        match &self.operator {
            Operator::Blocked { .. } => (0.0, 0.0),
            Operator::Examiner(e) => {
                let (r, rv, _) = e.reference(t);
                (r, rv)
            }
        }
    }

    /// Time derivatives of the mechanics under commanded geared torque
    /// `command`, the operator aiming at `aim` (see [`Plant::aim`]); returns
    /// them with the operator's torque on the forearm.
    fn derivatives(&self, aim: (f64, f64), m: &Mechanics, command: f64) -> (Mechanics, f64, f64) {
        let p = &self.p;
        let drive_rate = if p.current_tau > 0.0 {
            (command - m.drive_torque) / p.current_tau
        } else {
            0.0
        };
        // Torque the spring and the friction across it transmit to the forearm.
        let forearm_velocity = match self.operator {
            Operator::Blocked { .. } => 0.0,
            Operator::Examiner(_) => m.forearm_velocity,
        };
        let spring = p.spring_stiffness * (m.motor_angle - m.forearm_angle)
            + p.spring_damping * (m.motor_velocity - forearm_velocity);
        let motor_acc =
            (p.efficiency * m.drive_torque - p.motor_damping * m.motor_velocity - spring)
                / p.motor_inertia;
        let (forearm_acc, interaction) = match &self.operator {
            Operator::Blocked { .. } => (0.0, -spring),
            Operator::Examiner(e) => {
                let arm = e.arm_torque(aim, m.forearm_angle, m.forearm_velocity);
                let gravity = p.forearm_mass * G * p.com_distance * m.forearm_angle.cos();
                let passive = spring - gravity - p.joint_damping * m.forearm_velocity
                    + self.stop_torque(m.forearm_angle, m.forearm_velocity);
                // The hand moves with the forearm: its inertia adds to the trainer's.
                let acc = (arm + passive) / (p.forearm_inertia + e.hand_inertia);
                (acc, arm - e.hand_inertia * acc)
            }
        };
        (
            Mechanics {
                motor_angle: m.motor_velocity,
                motor_velocity: motor_acc,
                forearm_angle: forearm_velocity,
                forearm_velocity: forearm_acc,
                drive_torque: drive_rate,
            },
            interaction,
            forearm_acc,
        )
    }

    /// Advances by `dt_s` with the geared motor torque command `command_nm`
    /// (N·τ_m at the elbow, clamped to the drive's limit).
    pub fn step(&mut self, command_nm: f64, dt_s: f64) {
        let command = command_nm.clamp(-self.p.effort_max, self.p.effort_max);
        if self.p.current_tau == 0.0 {
            self.m.drive_torque = command;
        }
        let h = dt_s / SUBSTEPS as f64;
        let mut x: [f64; 5] = self.m.into();
        let mut t = self.t;
        // The operator's aim depends on time alone: k2 and k3 share the
        // midpoint's, k4 and the next sub-step's k1 the end's.
        let mut aim = self.aim(t);
        {
            let f = |aim: (f64, f64), x: [f64; 5]| {
                self.derivatives(aim, &Mechanics::from(x), command).0.into()
            };
            for _ in 0..SUBSTEPS {
                let mid = self.aim(t + h / 2.0);
                let end = self.aim(t + h);
                let k1: [f64; 5] = f(aim, x);
                let k2: [f64; 5] = f(mid, axpy(x, k1, h / 2.0));
                let k3: [f64; 5] = f(mid, axpy(x, k2, h / 2.0));
                let k4: [f64; 5] = f(end, axpy(x, k3, h));
                for i in 0..5 {
                    x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
                t += h;
                aim = end;
            }
        }
        self.m = Mechanics::from(x);
        self.t = t;
        let (_, interaction, acc) = self.derivatives(aim, &self.m, command);
        self.interaction = interaction;
        self.forearm_acceleration = acc;
    }
}

fn axpy(x: [f64; 5], d: [f64; 5], h: f64) -> [f64; 5] {
    core::array::from_fn(|i| x[i] + h * d[i])
}

impl From<Mechanics> for [f64; 5] {
    fn from(m: Mechanics) -> Self {
        [
            m.motor_angle,
            m.motor_velocity,
            m.forearm_angle,
            m.forearm_velocity,
            m.drive_torque,
        ]
    }
}

impl From<[f64; 5]> for Mechanics {
    fn from(x: [f64; 5]) -> Self {
        Self {
            motor_angle: x[0],
            motor_velocity: x[1],
            forearm_angle: x[2],
            forearm_velocity: x[3],
            drive_torque: x[4],
        }
    }
}

/// What the sensors and the estimator make of the mechanics.
#[derive(Debug, Clone, Copy, Default)]
pub struct Reading {
    /// Joint encoder, rad.
    pub forearm_angle: f64,
    /// Filtered θ_F'.
    pub forearm_velocity: f64,
    /// Filtered θ_F''.
    pub forearm_acceleration: f64,
    /// Motor encoder at the elbow, rad.
    pub motor_angle: f64,
    /// Filtered θ_m'.
    pub motor_velocity: f64,
    /// τ_s = k_s (θ_F − θ_m), eq. (16).
    pub spring_torque: f64,
    /// τ̂_user = τ_s + I_T θ_F'' + m_T g l cos θ_F, eq. (17).
    pub user_torque: f64,
}

impl Reading {
    /// Fills the joint fields of `state` with this reading (the simulation's
    /// and the hardware's; the driver writes what it applied).
    pub fn write(&self, state: &mut tonus_messages::DeviceState) {
        state.joints = 1;
        state.position[0] = self.forearm_angle;
        state.velocity[0] = self.forearm_velocity;
        state.acceleration[0] = self.forearm_acceleration;
        state.motor_position[0] = self.motor_angle;
        state.motor_velocity[0] = self.motor_velocity;
        state.spring_effort[0] = self.spring_torque;
        state.interaction_effort[0] = self.user_torque;
    }
}

/// Encoders (quantization) and the estimator (filters, eq. 17).
#[derive(Debug, Clone)]
pub struct Sensors {
    p: PlantParams,
    joint: Differentiator,
    motor: Differentiator,
}

fn quantize(x: f64, q: f64) -> f64 {
    (x / q).round() * q
}

impl Sensors {
    /// Sensors with the given filter bandwidths at period `dt_s`.
    pub fn new(p: PlantParams, joint_hz: f64, motor_hz: f64, zeta: f64, dt_s: f64) -> Self {
        Self {
            p,
            joint: Differentiator::new(joint_hz, zeta, dt_s),
            motor: Differentiator::new(motor_hz, zeta, dt_s),
        }
    }

    /// One sample of the mechanics.
    pub fn read(&mut self, m: &Mechanics) -> Reading {
        let forearm_angle = quantize(m.forearm_angle, self.p.joint_quantum);
        let motor_angle = quantize(m.motor_angle, self.p.motor_quantum);
        self.estimate(forearm_angle, motor_angle)
    }

    /// The estimate from the two encoders' readings at the elbow, rad (the
    /// hardware backend's, from the drive's and the joint encoder's frames).
    pub fn estimate(&mut self, forearm_angle: f64, motor_angle: f64) -> Reading {
        let p = &self.p;
        let (_, forearm_velocity, forearm_acceleration) = self.joint.step(forearm_angle);
        let (_, motor_velocity, _) = self.motor.step(motor_angle);
        let spring_torque = p.spring_stiffness * (forearm_angle - motor_angle);
        let user_torque = spring_torque
            + p.forearm_inertia * forearm_acceleration
            + p.forearm_mass * G * p.com_distance * forearm_angle.cos();
        Reading {
            forearm_angle,
            forearm_velocity,
            forearm_acceleration,
            motor_angle,
            motor_velocity,
            spring_torque,
            user_torque,
        }
    }
}
