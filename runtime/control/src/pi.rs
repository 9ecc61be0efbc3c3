//! Proportional-integral control with a clamped output.

/// u = kp e + ki ∫e dt, the integral frozen while the output is clamped.
#[derive(Debug, Clone, Copy)]
pub struct Pi {
    kp: f64,
    ki: f64,
    dt: f64,
    limit: f64,
    integral: f64,
}

impl Pi {
    /// A PI with gains `kp` and `ki` (per second), period `dt_s` and output limit ±`limit`.
    pub fn new(kp: f64, ki: f64, dt_s: f64, limit: f64) -> Self {
        Self {
            kp,
            ki,
            dt: dt_s,
            limit: limit.abs(),
            integral: 0.0,
        }
    }

    /// The proportional gain.
    pub fn kp(&self) -> f64 {
        self.kp
    }

    /// Sets the gains (bumpless: the integral state is kept).
    pub fn set_gains(&mut self, kp: f64, ki: f64) {
        self.kp = kp;
        self.ki = ki;
    }

    /// One step on error `e`; returns the clamped output.
    pub fn step(&mut self, e: f64) -> f64 {
        let integral = self.integral + self.ki * e * self.dt;
        let u = self.kp * e + integral;
        if u > self.limit {
            // Conditional integration: keep the integral unless it pulls back inside.
            if e < 0.0 {
                self.integral = integral;
            }
            self.limit
        } else if u < -self.limit {
            if e > 0.0 {
                self.integral = integral;
            }
            -self.limit
        } else {
            self.integral = integral;
            u
        }
    }

    /// Clears the integral.
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrates_and_clamps() {
        let mut pi = Pi::new(1.0, 100.0, 0.01, 3.0);
        // kp e + ki e dt = 1 + 1
        assert!((pi.step(1.0) - 2.0).abs() < 1e-12);
        assert!((pi.step(1.0) - 3.0).abs() < 1e-12); // 1 + 2 = 3
        assert_eq!(pi.step(1.0), 3.0); // clamped, integral frozen at 2
        assert!((pi.step(-1.0) - 0.0).abs() < 1e-12); // -1 + (2 - 1)
    }
}
