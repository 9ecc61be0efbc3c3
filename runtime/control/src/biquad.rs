//! Second-order sections discretized from continuous transfer functions.

use crate::expm;

/// y = (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²) u, direct form II transposed.
#[derive(Debug, Clone, Copy)]
pub struct Biquad {
    /// Numerator b0, b1, b2.
    pub b: [f64; 3],
    /// Denominator 1, a1, a2 (`a[0]` is always 1).
    pub a: [f64; 3],
    s1: f64,
    s2: f64,
}

impl Biquad {
    /// A section from discrete coefficients; `a` is normalized so that a0 = 1.
    pub fn new(b: [f64; 3], a: [f64; 3]) -> Self {
        let a0 = a[0];
        Self {
            b: [b[0] / a0, b[1] / a0, b[2] / a0],
            a: [1.0, a[1] / a0, a[2] / a0],
            s1: 0.0,
            s2: 0.0,
        }
    }

    /// Tustin (bilinear) discretization of (n0 s² + n1 s + n2) / (d0 s² + d1 s + d2)
    /// at period `dt_s`, pre-warped to match exactly at `warp_hz` when given.
    pub fn tustin(num: [f64; 3], den: [f64; 3], dt_s: f64, warp_hz: Option<f64>) -> Self {
        let c = match warp_hz {
            Some(f) if f > 0.0 => {
                let w = 2.0 * core::f64::consts::PI * f;
                w / (w * dt_s / 2.0).tan()
            }
            _ => 2.0 / dt_s,
        };
        let c2 = c * c;
        let map = |p: [f64; 3]| {
            [
                p[0] * c2 + p[1] * c + p[2],
                -2.0 * p[0] * c2 + 2.0 * p[2],
                p[0] * c2 - p[1] * c + p[2],
            ]
        };
        Self::new(map(num), map(den))
    }

    /// Zero-order-hold discretization of the strictly proper
    /// (n1 s + n2) / (d0 s² + d1 s + d2) (`num[0]` must be 0) at period `dt_s`.
    /// The result has b0 = 0: the output never depends on the same step's input.
    pub fn zoh(num: [f64; 3], den: [f64; 3], dt_s: f64) -> Self {
        assert!(
            num[0] == 0.0,
            "zero-order hold needs a strictly proper transfer function"
        );
        let (a1, a0) = (den[1] / den[0], den[2] / den[0]);
        let (c1, c0) = (num[1] / den[0], num[2] / den[0]);
        // Controllable canonical form: x' = A x + B u, y = C x.
        // Augmented [[A, B], [0, 0]] exponential gives Φ and Γ.
        let m = [
            [0.0, dt_s, 0.0],
            [-a0 * dt_s, -a1 * dt_s, dt_s],
            [0.0, 0.0, 0.0],
        ];
        let e = expm(m);
        let phi = [[e[0][0], e[0][1]], [e[1][0], e[1][1]]];
        let gamma = [e[0][2], e[1][2]];
        let c = [c0, c1];
        // H(z) = C (zI - Φ)⁻¹ Γ: denominator z² - tr z + det,
        // numerator C adj(zI - Φ) Γ.
        let tr = phi[0][0] + phi[1][1];
        let det = phi[0][0] * phi[1][1] - phi[0][1] * phi[1][0];
        let n1 = c[0] * gamma[0] + c[1] * gamma[1];
        let n2 = c[0] * (phi[0][1] * gamma[1] - phi[1][1] * gamma[0])
            + c[1] * (phi[1][0] * gamma[0] - phi[0][0] * gamma[1]);
        Self::new([0.0, n1, n2], [1.0, -tr, det])
    }

    /// The next output, when it does not depend on the next input (b0 = 0):
    /// what a zero-order-hold section gives from past inputs only.
    pub fn next_output(&self) -> f64 {
        debug_assert!(
            self.b[0] == 0.0,
            "next_output needs a strictly proper section"
        );
        self.s1
    }

    /// One sample.
    pub fn step(&mut self, u: f64) -> f64 {
        let y = self.b[0] * u + self.s1;
        self.s1 = self.b[1] * u - self.a[1] * y + self.s2;
        self.s2 = self.b[2] * u - self.a[2] * y;
        y
    }

    /// Sets the state as if the input had been `u` forever (for a bumpless start).
    pub fn settle(&mut self, u: f64) {
        let dc = self.dc_gain();
        let y = dc * u;
        self.s2 = self.b[2] * u - self.a[2] * y;
        self.s1 = self.b[1] * u - self.a[1] * y + self.s2;
    }

    /// Clears the state.
    pub fn reset(&mut self) {
        self.s1 = 0.0;
        self.s2 = 0.0;
    }

    /// Gain at z = 1.
    pub fn dc_gain(&self) -> f64 {
        (self.b[0] + self.b[1] + self.b[2]) / (1.0 + self.a[1] + self.a[2])
    }

    /// Frequency response at `f_hz` for period `dt_s`, as (re, im).
    pub fn response(&self, f_hz: f64, dt_s: f64) -> (f64, f64) {
        let w = 2.0 * core::f64::consts::PI * f_hz * dt_s;
        // z⁻¹ = e^{-jw}
        let (c1, s1) = (w.cos(), -w.sin());
        let (c2, s2) = ((2.0 * w).cos(), -(2.0 * w).sin());
        let num = (
            self.b[0] + self.b[1] * c1 + self.b[2] * c2,
            self.b[1] * s1 + self.b[2] * s2,
        );
        let den = (
            1.0 + self.a[1] * c1 + self.a[2] * c2,
            self.a[1] * s1 + self.a[2] * s2,
        );
        let d = den.0 * den.0 + den.1 * den.1;
        (
            (num.0 * den.0 + num.1 * den.1) / d,
            (num.1 * den.0 - num.0 * den.1) / d,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    fn continuous(num: [f64; 3], den: [f64; 3], f_hz: f64) -> (f64, f64) {
        let w = 2.0 * PI * f_hz;
        // s = jw, s² = -w²
        let n = (num[2] - num[0] * w * w, num[1] * w);
        let d = (den[2] - den[0] * w * w, den[1] * w);
        let dd = d.0 * d.0 + d.1 * d.1;
        ((n.0 * d.0 + n.1 * d.1) / dd, (n.1 * d.0 - n.0 * d.1) / dd)
    }

    #[test]
    fn tustin_prewarped_matches_at_the_warp_frequency() {
        let (num, den) = ([0.0, 0.0, 8883.0], [1.0, 133.3, 8883.0]);
        let q = Biquad::tustin(num, den, 1e-3, Some(15.0));
        let (dr, di) = q.response(15.0, 1e-3);
        let (cr, ci) = continuous(num, den, 15.0);
        assert!((dr - cr).abs() < 1e-9 && (di - ci).abs() < 1e-9);
    }

    #[test]
    fn zoh_step_response_matches_the_continuous_solution() {
        // Underdamped second order, exact step response known in closed form.
        let (wn, zeta): (f64, f64) = (2.0 * PI * 3.0, 0.26);
        let mut h = Biquad::zoh([0.0, 0.0, wn * wn], [1.0, 2.0 * zeta * wn, wn * wn], 1e-3);
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let phi = zeta.acos();
        let mut y_prev = 0.0;
        for k in 0..1000 {
            let y = h.step(1.0);
            // Output at sample k is the state after k steps of a held unit input.
            let t = k as f64 * 1e-3;
            let exact =
                1.0 - (-zeta * wn * t).exp() * (wd * t + phi).sin() / (1.0 - zeta * zeta).sqrt();
            assert!((y - exact).abs() < 1e-9, "k={k} y={y} exact={exact}");
            y_prev = y;
        }
        assert!(y_prev > 0.9);
    }

    #[test]
    fn settle_starts_at_steady_state() {
        let mut q = Biquad::tustin([1.0, 13.0, 2524.0], [1.0, 133.3, 8883.0], 1e-3, None);
        q.settle(2.0);
        let dc = q.dc_gain();
        for _ in 0..5 {
            assert!((q.step(2.0) - 2.0 * dc).abs() < 1e-9);
        }
    }
}
