//! Filtered position, velocity and acceleration from a sampled position.

use crate::expm;

/// A second-order state-variable filter x'' = ω² (u − x) − 2ζω x',
/// discretized exactly with the measurement extrapolated linearly over each
/// period from its last two samples (a causal first-order hold). Its outputs
/// are the filtered position, velocity and acceleration; the velocity and
/// acceleration are the filter's states, so no noisy finite difference is taken.
///
/// Why not a zero-order hold: a held ramp is a staircase, and at the sample
/// instants the filter's velocity sits at one phase of the ripple each step
/// excites. At 150 Hz and 1 kHz that read a steady ramp 7 % slow (0.3 % at
/// 30 Hz). The extrapolated hold passes a ramp exactly.
#[derive(Debug, Clone, Copy)]
pub struct Differentiator {
    /// Maps (x, v, u_k, slope_k) to (x, v) one period later.
    phi: [[f64; 4]; 2],
    dt: f64,
    x: f64,
    v: f64,
    last: f64,
    primed: bool,
}

impl Differentiator {
    /// A differentiator with bandwidth `cutoff_hz` and damping `zeta` at period `dt_s`.
    pub fn new(cutoff_hz: f64, zeta: f64, dt_s: f64) -> Self {
        let wn = 2.0 * core::f64::consts::PI * cutoff_hz;
        // States x, v and the input u(τ) = a + b τ over the period (a' = b, b' = 0).
        let m = [
            [0.0, dt_s, 0.0, 0.0],
            [
                -wn * wn * dt_s,
                -2.0 * zeta * wn * dt_s,
                wn * wn * dt_s,
                0.0,
            ],
            [0.0, 0.0, 0.0, dt_s],
            [0.0, 0.0, 0.0, 0.0],
        ];
        let e = expm(m);
        Self {
            phi: [e[0], e[1]],
            dt: dt_s,
            x: 0.0,
            v: 0.0,
            last: 0.0,
            primed: false,
        }
    }

    /// Adds a measurement; returns (position, velocity, acceleration).
    pub fn step(&mut self, u: f64) -> (f64, f64, f64) {
        if !self.primed {
            self.x = u;
            self.v = 0.0;
            self.last = u;
            self.primed = true;
        }
        let slope = (u - self.last) / self.dt;
        self.last = u;
        // The states describe the filter at this sample; then advance them
        // over one period along the extrapolated measurement.
        // The acceleration is the mean over the coming period: the exact
        // derivative ω²(u − x) would amplify the hold's corners by ω².
        let (x, v) = (self.x, self.v);
        let p = &self.phi;
        self.x = p[0][0] * x + p[0][1] * v + p[0][2] * u + p[0][3] * slope;
        self.v = p[1][0] * x + p[1][1] * v + p[1][2] * u + p[1][3] * slope;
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

    /// A ramp's slope exactly, at the fast cutoffs a motor encoder uses too
    /// (a zero-order hold read 2.78 for 3.0 at 150 Hz).
    #[test]
    fn a_ramp_gives_its_slope() {
        for hz in [20.0, 150.0, 300.0] {
            let mut d = Differentiator::new(hz, 0.707, 1e-3);
            let mut last = (0.0, 0.0, 0.0);
            for k in 0..2000 {
                last = d.step(3.0 * k as f64 * 1e-3 - 1.0);
            }
            assert!((last.1 - 3.0).abs() < 1e-6, "{hz} Hz: velocity {}", last.1);
            assert!(last.2.abs() < 1e-6, "{hz} Hz: acceleration {}", last.2);
        }
    }
}
