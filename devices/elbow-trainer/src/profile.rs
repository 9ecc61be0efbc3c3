//! The elbow trainer's profile schema, and the SI parameters derived from it.

use serde::Deserialize;
use tonus_config::{ConfigError, DeviceSection, Finite, Key, NonNegative, Positive, Source};

pub use tonus_models::G;

/// `[joint]`: the elbow.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSection {
    /// Joint name.
    pub name: String,
    /// Flexed end of the range of motion (mechanical stop).
    pub rom_min_deg: Finite,
    /// Extended end of the range of motion (mechanical stop).
    pub rom_max_deg: Finite,
    /// Above this speed the driver faults.
    pub velocity_limit_deg_s: Positive,
    /// Stiffness of the mechanical stops.
    pub stop_stiffness_nm_per_rad: Positive,
    /// Damping of the mechanical stops while engaged.
    pub stop_damping_nms_per_rad: NonNegative,
    /// Viscous friction of the elbow bearing.
    pub joint_damping_nms_per_rad: NonNegative,
}

/// `[motor]`: BLDC with its gearbox and drivetrain.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorSection {
    /// Integrated planetary gearbox ratio.
    pub gearbox_ratio: Positive,
    /// Drivetrain from gearbox to elbow (bevel x belt): N of eq. (13).
    pub drivetrain_ratio: Positive,
    /// Peak torque at the gearbox output.
    pub peak_torque_nm: Positive,
    /// Torque per ampere at the gearbox output.
    pub torque_constant_nm_per_a: Positive,
    /// Current limit of the motor drive.
    pub current_limit_a: Positive,
    /// Time constant of the drive's current loop.
    pub current_loop_time_constant_s: NonNegative,
}

/// `[plant]`: the identified open-loop plant of eq. (13), output blocked.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// Numerator of eq. (13), 1/s² (η ωn²).
    pub p_ol_numerator_per_s2: Positive,
    /// s¹ coefficient of eq. (13)'s denominator, 1/s (2 ζ ωn).
    pub p_ol_damping_per_s: Positive,
    /// s⁰ coefficient of eq. (13)'s denominator, 1/s² (ωn²).
    pub p_ol_stiffness_per_s2: Positive,
    /// Motor, gearbox and drivetrain inertia reflected to the elbow: I_m.
    pub reflected_motor_inertia_kgm2: Positive,
    /// Part of eq. (13)'s damping that acts between the motor and the frame
    /// (gearbox friction); the rest acts across the spring (crank-slider and
    /// spring-cage friction). A blocked output cannot tell them apart.
    pub motor_damping_nms_per_rad: NonNegative,
    /// Elbow angle at which eq. (13) was identified.
    pub identified_at_deg: Finite,
}

/// `[forearm]`: the trainer's own forearm (Table I).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForearmSection {
    /// m_T.
    pub mass_kg: Positive,
    /// I_T about the elbow.
    pub inertia_kgm2: Positive,
    /// l: elbow to forearm centre of mass.
    pub com_distance_m: Positive,
}

/// `[virtual_forearm]`: the human forearm the trainer must feel like (Table I).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualForearmSection {
    /// m_H.
    pub mass_kg: Positive,
    /// I_H about the elbow.
    pub inertia_kgm2: Positive,
}

/// `[sensors]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSection {
    /// Resolution of the absolute encoder on the elbow.
    pub joint_encoder_bits: u32,
    /// Counts per rotor revolution of the motor encoder.
    pub motor_encoder_counts_per_rev: u32,
    /// Bandwidth of the joint's velocity and acceleration estimate.
    pub joint_filter_hz: Positive,
    /// Bandwidth of the motor's velocity estimate.
    pub motor_filter_hz: Positive,
    /// Damping ratio of both estimates.
    pub filter_damping_ratio: Positive,
}

/// `[controller]`: the low-level loop (the paper's Sec. II-C).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Velocity loop P gain: joint-side torque per motor velocity error.
    pub velocity_kp_nms_per_rad: Positive,
    /// Velocity loop I gain.
    pub velocity_ki_nm_per_rad: NonNegative,
    /// Torque loop P gain (motor velocity change per torque error change).
    pub torque_kp_rad_per_nms: Positive,
    /// Torque loop I gain.
    pub torque_ki_rad_per_nms2: NonNegative,
    /// Torque loop P gain of the high-gain setting.
    pub torque_kp_high_gain_rad_per_nms: Positive,
    /// Torque loop I gain of the high-gain setting.
    pub torque_ki_high_gain_rad_per_nms2: NonNegative,
    /// Largest motor velocity the torque loop may ask for.
    pub velocity_limit_rad_s: Positive,
    /// How fast the feedforward's reference closes on the desired spring
    /// torque near it (see `tonus_control::Shaper`).
    pub feedforward_filter_hz: Positive,
    /// Share of the drive's torque the feedforward's reference may take to
    /// accelerate the motor (the rest is left to the feedback and the spring).
    pub feedforward_effort_fraction: Positive,
    /// Nominal plant of the disturbance observer, eq. (14): numerator, 1/s².
    pub dob_nominal_numerator_per_s2: Positive,
    /// Nominal plant: s¹ coefficient of the denominator, 1/s.
    pub dob_nominal_damping_per_s: Positive,
    /// Nominal plant: s⁰ coefficient of the denominator, 1/s².
    pub dob_nominal_stiffness_per_s2: Positive,
    /// Low-pass Q of the disturbance observer, eq. (15): numerator, 1/s².
    pub dob_q_numerator_per_s2: Positive,
    /// Q: s¹ coefficient of the denominator, 1/s.
    pub dob_q_damping_per_s: Positive,
    /// Q: s⁰ coefficient of the denominator, 1/s².
    pub dob_q_stiffness_per_s2: Positive,
    /// Use the feedforward of eq. (12).
    pub feedforward: bool,
    /// Use the disturbance observer of eqs. (14)-(15).
    pub disturbance_observer: bool,
    /// Use the high-gain torque loop.
    pub high_gain: bool,
}

/// A whole elbow-trainer profile.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElbowProfile {
    /// `[device]`.
    pub device: DeviceSection,
    /// `[joint]`.
    pub joint: JointSection,
    /// `[motor]`.
    pub motor: MotorSection,
    /// `[plant]`.
    pub plant: PlantSection,
    /// `[forearm]`.
    pub forearm: ForearmSection,
    /// `[virtual_forearm]`.
    pub virtual_forearm: VirtualForearmSection,
    /// `[sensors]`.
    pub sensors: SensorSection,
    /// `[controller]`.
    pub controller: ControllerSection,
    /// `[backend]`: simulated (absent) or the C620 on a CAN bus.
    #[serde(default)]
    pub backend: Option<crate::backend::BackendSection>,
}

/// Physical parameters of the simulated trainer, SI, joint side.
#[derive(Debug, Clone, Copy)]
pub struct PlantParams {
    /// I_m.
    pub motor_inertia: f64,
    /// k_s.
    pub spring_stiffness: f64,
    /// Viscous damping between the motor and the frame.
    pub motor_damping: f64,
    /// Viscous damping across the spring (between motor and forearm).
    pub spring_damping: f64,
    /// η: drivetrain efficiency (DC gain of eq. 13).
    pub efficiency: f64,
    /// Total ratio rotor → elbow.
    pub total_ratio: f64,
    /// N: gearbox output → elbow.
    pub drivetrain_ratio: f64,
    /// Largest geared torque at the elbow, N·τ_m max.
    pub effort_max: f64,
    /// Current loop time constant.
    pub current_tau: f64,
    /// I_T.
    pub forearm_inertia: f64,
    /// m_T.
    pub forearm_mass: f64,
    /// l.
    pub com_distance: f64,
    /// Bearing damping.
    pub joint_damping: f64,
    /// ROM, rad.
    pub rom_min: f64,
    /// ROM, rad.
    pub rom_max: f64,
    /// Stop stiffness.
    pub stop_stiffness: f64,
    /// Stop damping.
    pub stop_damping: f64,
    /// Joint encoder quantum, rad.
    pub joint_quantum: f64,
    /// Motor encoder quantum at the elbow, rad.
    pub motor_quantum: f64,
}

impl ElbowProfile {
    /// Reads and validates a profile.
    pub fn load(src: &Source) -> Result<Self, ConfigError> {
        let p: ElbowProfile = src.deserialize()?;
        p.check(src)?;
        Ok(p)
    }

    fn check(&self, src: &Source) -> Result<(), ConfigError> {
        let at = |a: &str, b: &str| [Key::from(a), Key::from(b)];
        if let Some(b) = &self.backend {
            b.resolve(
                &Default::default(),
                self.sensors.joint_encoder_bits,
                |key, _, message| src.error_at(&at("backend", key), message),
            )?;
        }
        if self.joint.rom_min_deg.get() >= self.joint.rom_max_deg.get() {
            return Err(src.error_at(
                &at("joint", "rom_min_deg"),
                format!(
                    "rom_min_deg ({}) must be below rom_max_deg ({})",
                    tonus_config::sig6(self.joint.rom_min_deg.get()),
                    tonus_config::sig6(self.joint.rom_max_deg.get())
                ),
            ));
        }
        let eff = self.plant.p_ol_numerator_per_s2.get() / self.plant.p_ol_stiffness_per_s2.get();
        if eff > 1.0 {
            return Err(src.error_at(
                &at("plant", "p_ol_numerator_per_s2"),
                format!(
                    "gives a drivetrain efficiency of {} (numerator / stiffness); \
                     it must be at most 1, so the numerator at most {}",
                    tonus_config::sig6(eff),
                    self.plant.p_ol_stiffness_per_s2
                ),
            ));
        }
        let total_damping =
            self.plant.p_ol_damping_per_s.get() * self.plant.reflected_motor_inertia_kgm2.get();
        if self.plant.motor_damping_nms_per_rad.get() > total_damping {
            return Err(src.error_at(
                &at("plant", "motor_damping_nms_per_rad"),
                format!(
                    "must not exceed the whole damping of eq. (13), {} N·m·s/rad \
                     (p_ol_damping_per_s x reflected_motor_inertia_kgm2)",
                    tonus_config::sig6(total_damping)
                ),
            ));
        }
        // The drive cannot give more than its current limit makes.
        let deliverable =
            self.motor.torque_constant_nm_per_a.get() * self.motor.current_limit_a.get();
        if self.motor.peak_torque_nm.get() > deliverable * 1.01 {
            return Err(src.error_at(
                &at("motor", "peak_torque_nm"),
                format!(
                    "{} N·m is more than the motor delivers: torque_constant_nm_per_a x \
                     current_limit_a = {} N·m; at most that",
                    tonus_config::sig6(self.motor.peak_torque_nm.get()),
                    tonus_config::sig6(deliverable)
                ),
            ));
        }
        let bits = self.sensors.joint_encoder_bits;
        if !(8..=24).contains(&bits) {
            return Err(src.error_at(
                &at("sensors", "joint_encoder_bits"),
                format!("must be between 8 and 24 (got {bits})"),
            ));
        }
        if self.sensors.motor_encoder_counts_per_rev < 4 {
            return Err(src.error_at(
                &at("sensors", "motor_encoder_counts_per_rev"),
                "must be at least 4",
            ));
        }
        let nyquist = self.device.rate_hz.get() / 2.0;
        for (key, f) in [
            ("joint_filter_hz", self.sensors.joint_filter_hz.get()),
            ("motor_filter_hz", self.sensors.motor_filter_hz.get()),
        ] {
            if f >= nyquist {
                return Err(src.error_at(
                    &at("sensors", key),
                    format!(
                        "{} Hz must be below the Nyquist frequency ({} Hz)",
                        tonus_config::sig6(f),
                        tonus_config::sig6(nyquist)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The simulated plant's parameters, SI, joint side.
    pub fn plant_params(&self) -> PlantParams {
        let im = self.plant.reflected_motor_inertia_kgm2.get();
        let wn2 = self.plant.p_ol_stiffness_per_s2.get();
        let n = self.motor.drivetrain_ratio.get();
        let peak = self
            .motor
            .peak_torque_nm
            .get()
            .min(self.motor.torque_constant_nm_per_a.get() * self.motor.current_limit_a.get());
        let total = self.motor.gearbox_ratio.get() * n;
        PlantParams {
            motor_inertia: im,
            spring_stiffness: wn2 * im,
            motor_damping: self.plant.motor_damping_nms_per_rad.get(),
            spring_damping: self.plant.p_ol_damping_per_s.get() * im
                - self.plant.motor_damping_nms_per_rad.get(),
            efficiency: self.plant.p_ol_numerator_per_s2.get() / wn2,
            total_ratio: total,
            drivetrain_ratio: n,
            effort_max: n * peak,
            current_tau: self.motor.current_loop_time_constant_s.get(),
            forearm_inertia: self.forearm.inertia_kgm2.get(),
            forearm_mass: self.forearm.mass_kg.get(),
            com_distance: self.forearm.com_distance_m.get(),
            joint_damping: self.joint.joint_damping_nms_per_rad.get(),
            rom_min: self.joint.rom_min_deg.get().to_radians(),
            rom_max: self.joint.rom_max_deg.get().to_radians(),
            stop_stiffness: self.joint.stop_stiffness_nm_per_rad.get(),
            stop_damping: self.joint.stop_damping_nms_per_rad.get(),
            joint_quantum: core::f64::consts::TAU
                / (1u64 << self.sensors.joint_encoder_bits) as f64,
            motor_quantum: core::f64::consts::TAU
                / (self.sensors.motor_encoder_counts_per_rev as f64 * total),
        }
    }
}
