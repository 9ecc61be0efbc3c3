//! The simulated MR-SEA: velocity-sourced motor, cable, springs, slider, hand.

use crate::operator::Hand;
use crate::profile::MrSeaProfile;
use tonus_control::Differentiator;

/// Sub-steps per loop period: the slider (80 g on 3.85 N/mm, 35 Hz) and the
/// bearing's stick-slip want a fine step; 20 µs is far inside both.
const SUBSTEPS: usize = 50;

/// Time constant of the motor's stop when unpowered: 2 ms is four of them.
const UNPOWER_TAU_S: f64 = 0.5e-3;

/// The true mechanical state.
#[derive(Debug, Clone, Copy, Default)]
pub struct Mechanics {
    /// Cable (motor) position, m.
    pub motor_position: f64,
    /// Motor speed, rpm.
    pub motor_rpm: f64,
    /// Velocity loop state: output, rpm.
    pub loop_y: f64,
    /// Velocity loop state: its rate, rpm/s.
    pub loop_dy: f64,
    /// Amplitude of the desired speed (its peak, held and released), rpm:
    /// what picks the loop's regime.
    pub amplitude_rpm: f64,
    /// Slider position, m.
    pub load_position: f64,
    /// Slider velocity, m/s.
    pub load_velocity: f64,
}

/// How the motor's velocity follows its target.
#[derive(Debug, Clone, Copy)]
enum LoopDynamics {
    /// A first-order lag.
    FirstOrder { tau_s: f64 },
    /// Two poles.
    SecondOrder { wn_rad_s: f64, zeta: f64 },
}

/// The simulated actuator and the hand on it.
pub struct Plant {
    p: MrSeaProfile,
    hand: Hand,
    m: Mechanics,
    t: f64,
    hand_force: f64,
    stuck: bool,
}

impl Plant {
    /// At rest, springs balanced, slider at the middle of its travel.
    pub fn new(p: MrSeaProfile, hand: Hand) -> Self {
        let mid = 0.5 * (p.joint.rom_min_m.get() + p.joint.rom_max_m.get());
        Self {
            m: Mechanics {
                motor_position: mid,
                load_position: mid,
                ..Mechanics::default()
            },
            p,
            hand,
            t: 0.0,
            hand_force: 0.0,
            stuck: true,
        }
    }

    /// The mechanics.
    pub fn mechanics(&self) -> &Mechanics {
        &self.m
    }

    /// The hand.
    pub fn hand(&self) -> &Hand {
        &self.hand
    }

    /// The hand's force on the slider, N.
    pub fn hand_force(&self) -> f64 {
        self.hand_force
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// The speed the velocity controller regulates for a command of `rpm`:
    /// the voltage map (nothing below its linear region), then eq. (4)'s
    /// minimum and maximum.
    pub fn regulated_rpm(&self, rpm: f64) -> f64 {
        if rpm == 0.0 {
            return 0.0;
        }
        self.rpm_at_volts(self.volts_for_rpm(rpm.abs())) * rpm.signum()
    }

    /// The command voltage that asks for `rpm` (≥ 0) through the inverse of
    /// the paper's linear map w = 49.25 v − 6.62 (Fig. 4), never below the
    /// linear region's lowest voltage.
    pub fn volts_for_rpm(&self, rpm: f64) -> f64 {
        let mo = &self.p.motor;
        ((rpm - mo.rpm_offset.get()) / mo.rpm_per_volt.get()).max(mo.volt_min.get())
    }

    /// The speed the velocity controller regulates at a command voltage:
    /// the linear map, between the smallest and the largest regulated speed
    /// (eq. 4).
    pub fn rpm_at_volts(&self, volts: f64) -> f64 {
        let mo = &self.p.motor;
        (mo.rpm_per_volt.get() * volts + mo.rpm_offset.get())
            .clamp(mo.min_rpm.get(), mo.max_rpm.get())
    }

    /// The velocity loop's dynamics at a desired-speed amplitude: the paper
    /// measured them per peak speed of its test signal (Fig. 5a and 5e), so
    /// the amplitude, not the instant, picks the regime.
    fn loop_dynamics(&self, amplitude_rpm: f64) -> LoopDynamics {
        let mo = &self.p.motor;
        let s = ((amplitude_rpm - mo.low_speed_rpm.get())
            / (mo.high_speed_rpm.get() - mo.low_speed_rpm.get()))
        .clamp(0.0, 1.0);
        if mo.compensation {
            // Compensated (Fig. 5e): the resonance cancelled, a low-pass whose
            // bandwidth falls with speed, as in the paper's own model (Fig. 3d, eq. 5).
            let f = mo.compensated_low_hz.get()
                + s * (mo.compensated_high_hz.get() - mo.compensated_low_hz.get());
            LoopDynamics::FirstOrder {
                tau_s: 1.0 / (core::f64::consts::TAU * f),
            }
        } else {
            // Factory loop (Fig. 5a): two underdamped poles, less damped at high amplitude.
            let z = mo.loop_damping_low.get()
                + s * (mo.loop_damping_high.get() - mo.loop_damping_low.get());
            LoopDynamics::SecondOrder {
                wn_rad_s: core::f64::consts::TAU * mo.loop_natural_hz.get(),
                zeta: z,
            }
        }
    }

    /// Advances by `dt_s` with a cable velocity command of `command_m_s`
    /// (`None`: motor off).
    pub fn step(&mut self, command_m_s: Option<f64>, dt_s: f64) {
        let p = &self.p;
        let r = p.motor.pulley_radius_m.get();
        let rpm_per_m_s = 60.0 / (core::f64::consts::TAU * r);
        let target = match command_m_s {
            Some(v) => self.regulated_rpm(v * rpm_per_m_s),
            None => 0.0,
        };
        // The amplitude: the peak of |w_des|, released over amplitude_release_s.
        let release = (-dt_s / p.motor.amplitude_release_s.get()).exp();
        self.m.amplitude_rpm = target.abs().max(self.m.amplitude_rpm * release);
        let dynamics = match command_m_s {
            // Footnote 8: unpowered, the velocity falls to zero in under 2 ms.
            None => LoopDynamics::FirstOrder {
                tau_s: UNPOWER_TAU_S,
            },
            Some(_) => self.loop_dynamics(self.m.amplitude_rpm),
        };
        let ks = p.spring.stiffness_n_per_m.get();
        let mass = p.slider.mass_kg.get()
            + if self.hand.attached(self.t) {
                self.hand.mass
            } else {
                0.0
            };
        let f_static = p.slider.static_friction_n.get();
        let f_sliding = p.slider.sliding_friction_n.get();
        let b = p.slider.viscous_friction_ns_per_m.get();
        let y = p.motor.admittance_rpm_per_nm.get();
        let h = dt_s / SUBSTEPS as f64;
        let start = 0.5 * (p.joint.rom_min_m.get() + p.joint.rom_max_m.get());
        for _ in 0..SUBSTEPS {
            let m = &mut self.m;
            // The factory velocity loop, as a second-order filter of the target.
            match dynamics {
                LoopDynamics::FirstOrder { tau_s } => {
                    m.loop_dy = (target - m.loop_y) / tau_s;
                    m.loop_y += h * m.loop_dy;
                }
                LoopDynamics::SecondOrder { wn_rad_s: wn, zeta } => {
                    let ddy = wn * wn * (target - m.loop_y) - 2.0 * zeta * wn * m.loop_dy;
                    m.loop_dy += h * ddy;
                    m.loop_y += h * m.loop_dy;
                }
            }
            // The spring pulls the cable; the load torque barely changes the speed.
            let spring = ks * (m.motor_position - m.load_position);
            m.motor_rpm = if command_m_s.is_none() && m.loop_y.abs() < 0.5 {
                // Powered off: the ultrasonic motor holds (not backdrivable).
                0.0
            } else {
                m.loop_y - y * spring * r
            };
            m.motor_position += h * m.motor_rpm / rpm_per_m_s;
            // The slider: spring, hand, bearing friction (stick-slip).
            let hand = if self.hand.attached(self.t) {
                self.hand
                    .force(self.t, m.load_position - start, m.load_velocity)
            } else {
                0.0
            };
            self.hand_force = hand;
            let drive = spring + hand - b * m.load_velocity;
            if self.stuck {
                if drive.abs() > f_static {
                    self.stuck = false;
                } else {
                    m.load_velocity = 0.0;
                }
            }
            if !self.stuck {
                let v_before = m.load_velocity;
                let friction = if v_before != 0.0 {
                    f_sliding * v_before.signum()
                } else {
                    f_sliding * drive.signum()
                };
                m.load_velocity += h * (drive - friction) / mass;
                // Crossing zero speed under a force below the stiction: stick.
                if v_before * m.load_velocity < 0.0 && (drive.abs() <= f_static) {
                    m.load_velocity = 0.0;
                    self.stuck = true;
                }
            }
            m.load_position += h * m.load_velocity;
            self.t += h;
        }
    }
}

/// What the encoders and the estimator make of the mechanics.
#[derive(Debug, Clone, Copy, Default)]
pub struct Reading {
    /// Load position (linear encoder), m.
    pub load_position: f64,
    /// Filtered load velocity, m/s.
    pub load_velocity: f64,
    /// Filtered load acceleration, m/s².
    pub load_acceleration: f64,
    /// Cable position (motor encoder), m.
    pub motor_position: f64,
    /// Filtered cable velocity, m/s.
    pub motor_velocity: f64,
    /// F_S = k_S (x_M − x_L): the actuator's force on the load, N.
    pub spring_force: f64,
    /// F_L: the hand's force on the slider, N (ideal sensor).
    pub hand_force: f64,
}

/// Encoders and filters.
pub struct Sensors {
    ks: f64,
    motor_q: f64,
    linear_q: f64,
    load: Differentiator,
    motor: Differentiator,
}

fn quantize(x: f64, q: f64) -> f64 {
    (x / q).round() * q
}

impl Sensors {
    /// From a profile, at period `dt_s`.
    pub fn new(p: &MrSeaProfile, dt_s: f64) -> Self {
        let s = &p.sensors;
        Self {
            ks: p.spring.stiffness_n_per_m.get(),
            motor_q: core::f64::consts::TAU * p.motor.pulley_radius_m.get()
                / s.motor_counts_per_rev as f64,
            linear_q: 0.0254 / (s.linear_lines_per_inch.get() * s.linear_counts_per_line as f64),
            load: Differentiator::new(s.filter_hz.get(), core::f64::consts::FRAC_1_SQRT_2, dt_s),
            motor: Differentiator::new(s.filter_hz.get(), core::f64::consts::FRAC_1_SQRT_2, dt_s),
        }
    }

    /// One sample.
    pub fn read(&mut self, m: &Mechanics, hand_force_n: f64) -> Reading {
        let load_position = quantize(m.load_position, self.linear_q);
        let motor_position = quantize(m.motor_position, self.motor_q);
        let (_, load_velocity, load_acceleration) = self.load.step(load_position);
        let (_, motor_velocity, _) = self.motor.step(motor_position);
        Reading {
            load_position,
            load_velocity,
            load_acceleration,
            motor_position,
            motor_velocity,
            spring_force: self.ks * (motor_position - load_position),
            hand_force: hand_force_n,
        }
    }
}
