//! Filtered position, velocity and acceleration from a sampled position.

use crate::expm;

/// A second-order state-variable filter x'' = ω² (u − x) − 2ζω x',
/// discretized exactly (zero-order hold on the measurement). Its outputs are the
/// filtered position, velocity and acceleration; the velocity and acceleration
/// are the filter's states, so no noisy finite difference is taken.
#[derive(Debug, Clone, Copy)]
pub struct Differentiator {
    phi: [[f64; 2]; 2],
    gamma: [f64; 2],
    dt: f64,
    x: f64,
    v: f64,
    primed: bool,
}

impl Differentiator {
    /// A differentiator with bandwidth `cutoff_hz` and damping `zeta` at period `dt_s`.
    pub fn new(cutoff_hz: f64, zeta: f64, dt_s: f64) -> Self {
        let wn = 2.0 * core::f64::consts::PI * cutoff_hz;
        let m = [
            [0.0, dt_s, 0.0],
            [-wn * wn * dt_s, -2.0 * zeta * wn * dt_s, wn * wn * dt_s],
            [0.0, 0.0, 0.0],
        ];
        let e = expm(m);
        Self {
            phi: [[e[0][0], e[0][1]], [e[1][0], e[1][1]]],
            gamma: [e[0][2], e[1][2]],
            dt: dt_s,
            x: 0.0,
            v: 0.0,
            primed: false,
        }
    }

    /// Adds a measurement; returns (position, velocity, acceleration).
    pub fn step(&mut self, u: f64) -> (f64, f64, f64) {
        if !self.primed {
            self.x = u;
            self.v = 0.0;
            self.primed = true;
        }
        // The states describe the filter at this sample; then advance them
        // over one period with the measurement held.
        // The acceleration is the mean over the coming period: the exact
        // derivative ω²(u − x) would amplify the hold's staircase by ω².
        let (x, v) = (self.x, self.v);
        self.x = self.phi[0][0] * x + self.phi[0][1] * v + self.gamma[0] * u;
        self.v = self.phi[1][0] * x + self.phi[1][1] * v + self.gamma[1] * u;
        (x, v, (self.v - v) / self.dt)
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.primed = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn recovers_derivatives_of_a_slow_sine() {
        let dt = 1e-3;
        let f = 1.0;
        let w = 2.0 * PI * f;
        let mut d = Differentiator::new(40.0, 0.707, dt);
        let mut worst_v: f64 = 0.0;
        let mut worst_a: f64 = 0.0;
        for k in 0..3000 {
            let t = k as f64 * dt;
            let (_, v, a) = d.step((w * t).sin());
            if t > 1.0 {
                // A 40 Hz filter lags a 1 Hz signal by about 2ζ/ωn = 5.6 ms.
                let lag = 2.0 * 0.707 / (2.0 * PI * 40.0);
                worst_v = worst_v.max((v - w * (w * (t - lag)).cos()).abs());
                worst_a = worst_a.max((a + w * w * (w * (t - lag)).sin()).abs());
            }
        }
        assert!(worst_v < 0.01 * w, "velocity error {worst_v}");
        assert!(worst_a < 0.02 * w * w, "acceleration error {worst_a}");
    }
}
