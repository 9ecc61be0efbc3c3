//! The simulated plant: the motor on its spring, the output held by a clamp.

use crate::profile::__Type__Profile;

/// Integration steps per loop period (semi-implicit Euler).
const SUBSTEPS: u32 = 10;

/// The motor's angle and speed; the clamp holds the output at 0 rad.
#[derive(Debug, Clone)]
pub struct Plant {
    inertia_kgm2: f64,
    damping_nms_per_rad: f64,
    stiffness_nm_per_rad: f64,
    /// Motor angle θ_m (joint side), rad.
    pub motor_rad: f64,
    /// Motor speed ω_m, rad/s.
    pub motor_rad_s: f64,
}

impl Plant {
    /// At rest, the spring relaxed.
    pub fn new(p: &__Type__Profile) -> Self {
        Self {
            inertia_kgm2: p.motor.inertia_kgm2.get(),
            damping_nms_per_rad: p.motor.damping_nms_per_rad.get(),
            stiffness_nm_per_rad: p.spring.stiffness_nm_per_rad.get(),
            motor_rad: 0.0,
            motor_rad_s: 0.0,
        }
    }

    /// The spring's torque on the output (and so on the clamp), N·m.
    pub fn spring_torque_nm(&self) -> f64 {
        self.stiffness_nm_per_rad * self.motor_rad
    }

    /// Advances `dt_s` with the motor giving `torque_nm`.
    pub fn step(&mut self, torque_nm: f64, dt_s: f64) {
        let h = dt_s / f64::from(SUBSTEPS);
        for _ in 0..SUBSTEPS {
            let accel =
                (torque_nm - self.damping_nms_per_rad * self.motor_rad_s - self.spring_torque_nm())
                    / self.inertia_kgm2;
            self.motor_rad_s += h * accel;
            self.motor_rad += h * self.motor_rad_s;
        }
    }
}
