//! The profile schema: every parameter of the robot, its unit in its name.

use serde::Deserialize;
use tonus_config::{ConfigError, DeviceSection, Finite, Key, NonNegative, Positive, Source};

/// `[joint]`: the output joint.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSection {
    /// Joint name.
    pub name: String,
    /// Lower end of the range of motion.
    pub rom_min_rad: Finite,
    /// Upper end.
    pub rom_max_rad: Finite,
    /// Above this speed the driver faults.
    pub velocity_limit_rad_s: Positive,
}

/// `[motor]`: the torque-sourced motor, at the joint side of its gearing.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorSection {
    /// Reflected inertia J.
    pub inertia_kgm2: Positive,
    /// Viscous damping b.
    pub damping_nms_per_rad: NonNegative,
    /// The largest torque the driver lets it give.
    pub torque_limit_nm: Positive,
    /// The driver's current limit.
    pub current_limit_a: Positive,
    /// Torque per ampere at the joint side of the gearing.
    pub torque_constant_nm_per_a: Positive,
}

/// `[spring]`: the series elastic element.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpringSection {
    /// Stiffness k.
    pub stiffness_nm_per_rad: Positive,
}

/// `[controller]`: the torque loop's gains.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Proportional gain on the torque error (N·m per N·m).
    pub kp: NonNegative,
    /// Damping injected on the motor's speed.
    pub kd_nms_per_rad: NonNegative,
}

/// A whole profile.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct __Type__Profile {
    /// `[device]`.
    pub device: DeviceSection,
    /// `[joint]`.
    pub joint: JointSection,
    /// `[motor]`.
    pub motor: MotorSection,
    /// `[spring]`.
    pub spring: SpringSection,
    /// `[controller]`.
    pub controller: ControllerSection,
}

impl __Type__Profile {
    /// Reads and validates a profile.
    pub fn load(src: &Source) -> Result<Self, ConfigError> {
        let p: Self = src.deserialize()?;
        if p.joint.rom_min_rad.get() >= p.joint.rom_max_rad.get() {
            return Err(src.error_at(
                &[Key::from("joint"), Key::from("rom_min_rad")],
                "rom_min_rad must be below rom_max_rad",
            ));
        }
        // A limit beyond what the actuator delivers protects nobody.
        let deliverable = p.motor.torque_constant_nm_per_a.get() * p.motor.current_limit_a.get();
        if p.motor.torque_limit_nm.get() > deliverable {
            return Err(src.error_at(
                &[Key::from("motor"), Key::from("torque_limit_nm")],
                format!(
                    "{} N·m is more than the motor delivers: torque_constant_nm_per_a x \
                     current_limit_a = {deliverable} N·m; at most that",
                    p.motor.torque_limit_nm
                ),
            ));
        }
        Ok(p)
    }

    /// The clamped loop's natural frequency, rad/s: √(k (1 + k_p) / J).
    pub fn natural_rad_s(&self) -> f64 {
        (self.spring.stiffness_nm_per_rad.get() * (1.0 + self.controller.kp.get())
            / self.motor.inertia_kgm2.get())
        .sqrt()
    }

    /// The clamped loop's damping ratio: (b + k_d) / (2 √(J k (1 + k_p))).
    pub fn damping_ratio(&self) -> f64 {
        (self.motor.damping_nms_per_rad.get() + self.controller.kd_nms_per_rad.get())
            / (2.0
                * (self.motor.inertia_kgm2.get()
                    * self.spring.stiffness_nm_per_rad.get()
                    * (1.0 + self.controller.kp.get()))
                .sqrt())
    }
}
