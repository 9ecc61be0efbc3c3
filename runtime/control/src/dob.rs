//! A disturbance observer around an actuator: d̂ = Q (P_n⁻¹ y − u), u = u_ref − d̂.
//!
//! Q is discretized with a zero-order hold, so it never feeds through: the
//! estimate at step k uses the commands up to k−1, and there is no algebraic
//! loop. P_n⁻¹ Q is biproper (relative degree of Q equals that of P_n) and is
//! discretized with Tustin, pre-warped at Q's cut-off. With y = P_n u_ref the
//! observer is silent; a disturbance d at the plant input is rejected by
//! 1 − Q below Q's cut-off.

use crate::Biquad;

/// Continuous second-order transfer function (n0 s² + n1 s + n2) / (d0 s² + d1 s + d2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tf2 {
    /// Numerator n0, n1, n2.
    pub num: [f64; 3],
    /// Denominator d0, d1, d2.
    pub den: [f64; 3],
}

impl Tf2 {
    /// ωn² / (s² + 2ζωn s + ωn²) written as `k / (s² + a s + b)`.
    pub fn second_order(k: f64, a: f64, b: f64) -> Self {
        Self {
            num: [0.0, 0.0, k],
            den: [1.0, a, b],
        }
    }
}

/// The observer's filters and state.
#[derive(Debug, Clone, Copy)]
pub struct Dob {
    /// Q(z), zero-order hold.
    pub q: Biquad,
    /// P_n⁻¹(z) Q(z), Tustin pre-warped at Q's natural frequency.
    pub pinv_q: Biquad,
    pending: Option<f64>,
    estimate: f64,
}

impl Dob {
    /// An observer for nominal plant `pn` (strictly proper, second order, no
    /// numerator zeros) with low-pass `q` of the same relative degree, at `dt_s`.
    pub fn new(pn: Tf2, q: Tf2, dt_s: f64) -> Self {
        // P_n⁻¹ Q = (pn.den / pn.num[2]) · (q.num[2] / q.den)
        let k = q.num[2] / pn.num[2];
        let num = [k * pn.den[0], k * pn.den[1], k * pn.den[2]];
        let warp_hz = (q.den[2] / q.den[0]).sqrt() / (2.0 * core::f64::consts::PI);
        Self {
            q: Biquad::zoh(q.num, q.den, dt_s),
            pinv_q: Biquad::tustin(num, q.den, dt_s, Some(warp_hz)),
            pending: None,
            estimate: 0.0,
        }
    }

    /// One step: the measured plant output `y` and the reference command
    /// `u_ref`; returns the command to apply, u = u_ref − d̂.
    pub fn step(&mut self, u_ref: f64, y: f64) -> f64 {
        if let Some(u) = self.pending.take() {
            self.q.step(u);
        }
        // Q u from the commands up to the previous step: the ZOH section has no
        // direct feed-through, so this needs no algebraic loop.
        self.estimate = self.pinv_q.step(y) - self.q.next_output();
        let u = u_ref - self.estimate;
        self.pending = Some(u);
        u
    }

    /// Tells the observer the command actually applied (after a limit), so its
    /// estimate does not wind up against a saturated actuator.
    pub fn applied(&mut self, u: f64) {
        self.pending = Some(u);
    }

    /// The current disturbance estimate.
    pub fn estimate(&self) -> f64 {
        self.estimate
    }

    /// Clears the state.
    pub fn reset(&mut self) {
        self.q.reset();
        self.pinv_q.reset();
        self.pending = None;
        self.estimate = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The task-trainer paper's eqs. (14)-(15).
    fn paper() -> (Tf2, Tf2) {
        (
            Tf2::second_order(2524.0, 13.0, 2524.0),
            Tf2::second_order(8883.0, 133.3, 8883.0),
        )
    }

    #[test]
    fn silent_on_the_nominal_plant_and_rejects_a_constant_disturbance() {
        let (pn, q) = paper();
        let dt = 1e-3;
        let mut dob = Dob::new(pn, q, dt);
        // The nominal plant, discretized the same way Q is.
        let mut plant = Biquad::zoh(pn.num, pn.den, dt);
        let (mut y, mut y_clean) = (0.0, 0.0);
        let mut clean = Biquad::zoh(pn.num, pn.den, dt);
        for k in 0..4000 {
            let u_ref = if k > 100 { 1.0 } else { 0.0 };
            let d = if k > 2000 { 0.5 } else { 0.0 };
            let u = dob.step(u_ref, y);
            y = plant.step(u + d);
            y_clean = clean.step(u_ref);
            if k == 1999 {
                // No disturbance yet: the loop behaves as the nominal plant.
                assert!((y - y_clean).abs() < 0.01, "y {y} vs {y_clean}");
            }
        }
        // A constant input disturbance is rejected completely (Q(0) = 1).
        assert!((y - y_clean).abs() < 1e-5, "y {y} vs nominal {y_clean}");
        assert!((dob.estimate() - 0.5).abs() < 1e-5);
    }
}
