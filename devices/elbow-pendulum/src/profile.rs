//! The elbow pendulum's profile schema.

use serde::Deserialize;
use tonus_config::{
    ConfigError, DeviceSection, Finite, Fraction, Key, NonNegative, Positive, Source,
};

/// `[joint]`: the pendulum beside the forearm; 0 rad hangs straight down.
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

/// `[see]`: the series elastic element between motor and pendulum.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeeSection {
    /// k_SEE.
    pub stiffness_nm_per_rad: Positive,
    /// The deflection the disks' stops allow.
    pub max_deflection_rad: Positive,
    /// Stiffness of those stops.
    pub stop_stiffness_nm_per_rad: Positive,
}

/// `[motor]`: the geared DC motor under its position-controlled driver.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorSection {
    /// Output torque limit after the gearbox (the driver's current limit).
    pub torque_limit_nm: Positive,
    /// The driver's current limit.
    pub current_limit_a: Positive,
    /// Torque per ampere after the gearbox (the motor's constant times the
    /// gearbox's ratio and efficiency).
    pub torque_constant_nm_per_a: Positive,
    /// Bandwidth of the driver's position loop.
    pub position_loop_hz: Positive,
    /// Its damping ratio.
    pub position_loop_damping: Positive,
}

/// `[pendulum]`: the device's own link and handle.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PendulumSection {
    /// Inertia about the axis.
    pub inertia_kgm2: NonNegative,
    /// Mass times the distance of its centre of mass from the axis.
    pub mass_length_kgm: NonNegative,
    /// Bearing damping.
    pub damping_nms_per_rad: NonNegative,
}

/// `[sensors]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSection {
    /// Counts per revolution of both encoders.
    pub counts_per_rev: u32,
    /// Bandwidth of the velocity estimate.
    pub velocity_filter_hz: Positive,
}

/// `[controller]`: torque by deflection.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Commanded deflections stay within this fraction of the stops.
    pub deflection_margin: Positive,
}

/// A whole elbow-pendulum profile.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PendulumProfile {
    /// `[device]`.
    pub device: DeviceSection,
    /// `[joint]`.
    pub joint: JointSection,
    /// `[see]`.
    pub see: SeeSection,
    /// `[motor]`.
    pub motor: MotorSection,
    /// `[pendulum]`.
    pub pendulum: PendulumSection,
    /// `[sensors]`.
    pub sensors: SensorSection,
    /// `[controller]`.
    pub controller: ControllerSection,
    /// `[backend]`: simulated (absent) or CANopen.
    #[serde(default)]
    pub backend: Option<crate::backend::BackendSection>,
}

impl PendulumProfile {
    /// Reads and validates a profile.
    pub fn load(src: &Source) -> Result<Self, ConfigError> {
        let p: PendulumProfile = src.deserialize()?;
        let at = |a: &str, b: &str| [Key::from(a), Key::from(b)];
        if p.joint.rom_min_rad.get() >= p.joint.rom_max_rad.get() {
            return Err(src.error_at(
                &at("joint", "rom_min_rad"),
                "rom_min_rad must be below rom_max_rad",
            ));
        }
        if Fraction::new(p.controller.deflection_margin.get()).is_err() {
            return Err(src.error_at(
                &at("controller", "deflection_margin"),
                "a fraction of the stops, at most 1",
            ));
        }
        let deliverable = p.motor.torque_constant_nm_per_a.get() * p.motor.current_limit_a.get();
        if p.motor.torque_limit_nm.get() > deliverable * 1.01 {
            return Err(src.error_at(
                &at("motor", "torque_limit_nm"),
                format!(
                    "{} N·m is more than the motor delivers: torque_constant_nm_per_a x \
                     current_limit_a = {} N·m; at most that",
                    tonus_config::sig6(p.motor.torque_limit_nm.get()),
                    tonus_config::sig6(deliverable)
                ),
            ));
        }
        let nyquist = p.device.rate_hz.get() / 2.0;
        if p.sensors.velocity_filter_hz.get() >= nyquist {
            return Err(src.error_at(
                &at("sensors", "velocity_filter_hz"),
                format!(
                    "{} Hz is not below half the loop rate ({} Hz): the velocity estimate \
                     would be unstable",
                    tonus_config::sig6(p.sensors.velocity_filter_hz.get()),
                    tonus_config::sig6(nyquist)
                ),
            ));
        }
        if p.sensors.counts_per_rev < 4 {
            return Err(src.error_at(
                &at("sensors", "counts_per_rev"),
                "at least 4 counts per revolution",
            ));
        }
        if let Some(b) = &p.backend {
            b.resolve(&Default::default(), &p, |key, _, message| {
                src.error_at(&at("backend", key), message)
            })?;
        }
        Ok(p)
    }

    /// The largest torque the SEE carries before its stops: k max_deflection.
    pub fn see_torque_max_nm(&self) -> f64 {
        self.see.stiffness_nm_per_rad.get() * self.see.max_deflection_rad.get()
    }
}
