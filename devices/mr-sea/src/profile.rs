//! The MR-SEA's profile schema.

use serde::Deserialize;
use tonus_config::{
    ConfigError, DeviceSection, Finite, Fraction, Key, NonNegative, Positive, Source,
};

/// `[joint]`: the slider's travel.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSection {
    /// Joint name.
    pub name: String,
    /// Lower end of the travel.
    pub rom_min_m: Finite,
    /// Upper end of the travel.
    pub rom_max_m: Finite,
    /// Above this speed the driver faults.
    pub velocity_limit_m_s: Positive,
    /// Largest force the actuator may render.
    pub force_limit_n: Positive,
}

/// `[motor]`: the ultrasonic motor and its factory velocity controller.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorSection {
    /// Radius of the threaded pulley the cable winds on.
    pub pulley_radius_m: Positive,
    /// Slope of the static map ω = a v + b (Sec. III-A).
    pub rpm_per_volt: Positive,
    /// Offset b of the static map, rpm.
    pub rpm_offset: Finite,
    /// Lowest voltage of the linear region.
    pub volt_min: NonNegative,
    /// Smallest regulated speed (eq. 4's v_min).
    pub min_rpm: Positive,
    /// Largest speed (eq. 4's v_max).
    pub max_rpm: Positive,
    /// Natural frequency of the uncompensated velocity loop.
    pub loop_natural_hz: Positive,
    /// Its damping ratio at low command amplitude.
    pub loop_damping_low: Positive,
    /// Its damping ratio at high command amplitude (overshoot grows with amplitude).
    pub loop_damping_high: Positive,
    /// Use the amplitude-dependent compensation (Sec. III-A.1).
    pub compensation: bool,
    /// Compensated bandwidth at low speed.
    pub compensated_low_hz: Positive,
    /// Compensated bandwidth at high speed.
    pub compensated_high_hz: Positive,
    /// Up to this speed the loop is "low speed".
    pub low_speed_rpm: Positive,
    /// From this speed the loop is "high speed".
    pub high_speed_rpm: Positive,
    /// The speed that picks the loop's regime is the amplitude of the desired
    /// speed: its peak, held and released with this time constant (Fig. 5
    /// is parameterised by the peak of the test signal); 0: the instantaneous
    /// desired speed, as the compensator weighs its two halves (Fig. 5d).
    pub amplitude_release_s: NonNegative,
    /// Change of speed per load torque on the shaft (Fig. 6: < 1 rpm at 0.092 N·m).
    pub admittance_rpm_per_nm: NonNegative,
}

/// `[spring]`: the two preloaded extension springs, in parallel.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpringSection {
    /// k_S of both springs together (eq. 6).
    pub stiffness_n_per_m: Positive,
    /// Largest force of one spring.
    pub max_force_n: Positive,
}

/// `[slider]`: the carriage on its linear bearing.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SliderSection {
    /// Moving mass.
    pub mass_kg: Positive,
    /// Breakaway (static) friction of the bearing (eq. 6).
    pub static_friction_n: NonNegative,
    /// Bearing friction while sliding (Coulomb), no more than the breakaway.
    pub sliding_friction_n: NonNegative,
    /// Viscous friction of the bearing (eq. 6: below 0.1 N·s/m).
    pub viscous_friction_ns_per_m: NonNegative,
}

/// `[sensors]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSection {
    /// Motor encoder counts per revolution (1000 pulses, quadrature).
    pub motor_counts_per_rev: u32,
    /// Lines per inch of the load's linear encoder strip.
    pub linear_lines_per_inch: Positive,
    /// Counts per line (quadrature: 4).
    pub linear_counts_per_line: u32,
    /// Bandwidth of the velocity and acceleration estimates.
    pub filter_hz: Positive,
}

/// `[controller]`: cascaded force-velocity control (Sec. III-B, IV-B).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// k_pf in zero-force mode (and whenever no stiffness is rendered).
    pub zero_force_kpf_m_per_ns: Positive,
    /// Schedule: k_pf at the low stiffness point.
    pub kpf_low_m_per_ns: Positive,
    /// Schedule: the low stiffness point, as a fraction of k_S.
    pub kv_low_over_ks: Positive,
    /// Schedule: k_pf at the high stiffness point.
    pub kpf_high_m_per_ns: Positive,
    /// Schedule: the high stiffness point, as a fraction of k_S.
    pub kv_high_over_ks: Positive,
    /// Schedule: the line continues past the high point down to this gain.
    pub kpf_min_m_per_ns: Positive,
    /// Use the schedule (false: the high-stiffness gain at every stiffness).
    pub gain_scheduling: bool,
    /// Force-error dead-zone; the motor is off inside it.
    pub dead_zone_n: NonNegative,
}

/// A whole MR-SEA profile.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MrSeaProfile {
    /// `[device]`.
    pub device: DeviceSection,
    /// `[joint]`.
    pub joint: JointSection,
    /// `[motor]`.
    pub motor: MotorSection,
    /// `[spring]`.
    pub spring: SpringSection,
    /// `[slider]`.
    pub slider: SliderSection,
    /// `[sensors]`.
    pub sensors: SensorSection,
    /// `[controller]`.
    pub controller: ControllerSection,
}

impl MrSeaProfile {
    /// Reads and validates a profile.
    pub fn load(src: &Source) -> Result<Self, ConfigError> {
        let p: MrSeaProfile = src.deserialize()?;
        let at = |a: &str, b: &str| [Key::from(a), Key::from(b)];
        if p.joint.rom_min_m.get() >= p.joint.rom_max_m.get() {
            return Err(src.error_at(
                &at("joint", "rom_min_m"),
                format!(
                    "rom_min_m ({}) must be below rom_max_m ({})",
                    p.joint.rom_min_m, p.joint.rom_max_m
                ),
            ));
        }
        // The paper's slider travels +-25 mm; a metre either way is no
        // linear SEA of this kind, and a typo that large would run.
        for (k, v) in [
            ("rom_min_m", p.joint.rom_min_m),
            ("rom_max_m", p.joint.rom_max_m),
        ] {
            if v.get().abs() > 1.0 {
                return Err(src.error_at(
                    &at("joint", k),
                    format!("{k} must be within 1 m of the centre (the paper's slider travels 25 mm either way); got {v}"),
                ));
            }
        }
        // The slider is pulled by its springs: no more than one spring's largest force.
        if p.joint.force_limit_n.get() > p.spring.max_force_n.get() {
            return Err(src.error_at(
                &at("joint", "force_limit_n"),
                format!(
                    "{} N is more than the springs deliver: one spring's largest force \
                     (max_force_n) is {} N; at most that",
                    tonus_config::sig6(p.joint.force_limit_n.get()),
                    tonus_config::sig6(p.spring.max_force_n.get())
                ),
            ));
        }
        if p.motor.min_rpm.get() >= p.motor.max_rpm.get() {
            return Err(src.error_at(&at("motor", "min_rpm"), "min_rpm must be below max_rpm"));
        }
        if p.motor.low_speed_rpm.get() >= p.motor.high_speed_rpm.get() {
            return Err(src.error_at(
                &at("motor", "low_speed_rpm"),
                "low_speed_rpm must be below high_speed_rpm",
            ));
        }
        if p.controller.kpf_min_m_per_ns.get() > p.controller.kpf_high_m_per_ns.get() {
            return Err(src.error_at(
                &at("controller", "kpf_min_m_per_ns"),
                "kpf_min_m_per_ns cannot exceed kpf_high_m_per_ns",
            ));
        }
        if p.controller.kv_low_over_ks.get() >= p.controller.kv_high_over_ks.get() {
            return Err(src.error_at(
                &at("controller", "kv_low_over_ks"),
                "kv_low_over_ks must be below kv_high_over_ks",
            ));
        }
        for (k, v) in [
            ("loop_damping_low", p.motor.loop_damping_low),
            ("loop_damping_high", p.motor.loop_damping_high),
        ] {
            if Fraction::new(v.get()).is_err() {
                return Err(src.error_at(
                    &at("motor", k),
                    format!("a damping ratio between 0 and 1 (got {v})"),
                ));
            }
        }
        if p.slider.sliding_friction_n.get() > p.slider.static_friction_n.get() {
            return Err(src.error_at(
                &at("slider", "sliding_friction_n"),
                "sliding friction cannot exceed the breakaway (static_friction_n)",
            ));
        }
        if p.sensors.motor_counts_per_rev < 4 || p.sensors.linear_counts_per_line < 1 {
            return Err(src.error_at(
                &at("sensors", "motor_counts_per_rev"),
                "encoder counts must be at least 4 (motor) and 1 (linear)",
            ));
        }
        Ok(p)
    }

    /// rpm → m/s of cable.
    pub fn rpm_to_m_s(&self, rpm: f64) -> f64 {
        rpm * core::f64::consts::TAU / 60.0 * self.motor.pulley_radius_m.get()
    }

    /// The stiffness-scheduled force gain for a rendered stiffness `kv` (N/m),
    /// or the zero-force gain when no stiffness is rendered.
    pub fn kpf(&self, kv: Option<f64>) -> f64 {
        let c = &self.controller;
        let Some(kv) = kv else {
            return c.zero_force_kpf_m_per_ns.get();
        };
        if !c.gain_scheduling {
            return c.kpf_high_m_per_ns.get();
        }
        let x = kv / self.spring.stiffness_n_per_m.get();
        let (x0, x1) = (c.kv_low_over_ks.get(), c.kv_high_over_ks.get());
        let (k0, k1) = (c.kpf_low_m_per_ns.get(), c.kpf_high_m_per_ns.get());
        // A line through the two points (Sec. IV-B.2: "a linear function of
        // the desired virtual stiffness"), never above the low-stiffness gain
        // and never below the floor.
        let s = ((x - x0) / (x1 - x0)).max(0.0);
        (k0 + s * (k1 - k0)).max(c.kpf_min_m_per_ns.get())
    }
}
