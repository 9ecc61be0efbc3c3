//! One reaction-force-sensing SEA (Sec. II-B), simplified as the paper does
//! for eq. (11) (I_S, I_CS, B_S, B_Fc and B_cg neglected): the spring's
//! deflection θ_s obeys, from eq. (3),
//!
//! ```text
//! J θ_s'' + B θ_s' + K_s θ_s = −(N+1) τ_m + N(N+1) I_M θ_o'' + B θ_o'
//! ```
//!
//! with J = N² I_M, B = (N+1)² B_F, the output θ_o moved by whatever holds it
//! (the person, or a lock), and the measured torque τ = −K_s θ_s (eq. 4).

use crate::design::Rfsea;

/// The unit's state.
#[derive(Debug, Clone, Copy)]
pub struct Sea {
    plant: Rfsea,
    /// θ_s, rad.
    deflection: f64,
    /// θ_s', rad/s.
    rate: f64,
}

impl Sea {
    /// At rest.
    pub fn new(plant: Rfsea) -> Self {
        Self {
            plant,
            deflection: 0.0,
            rate: 0.0,
        }
    }

    /// The spring torque τ = −K_s θ_s, N·m.
    pub fn torque(&self) -> f64 {
        -self.plant.k_s * self.deflection
    }

    /// Advances by `dt_s` with the motor torque `tau_m` held and the output's
    /// velocity and acceleration given at the start and the end of the step
    /// (linear in between), in `substeps` RK4 steps.
    pub fn step(&mut self, tau_m: f64, output: [(f64, f64); 2], dt_s: f64, substeps: usize) {
        let p = self.plant;
        let (j, b, k, n) = (p.j(), p.b(), p.k_s, p.n);
        let drive = |frac: f64| {
            let w = output[0].0 + (output[1].0 - output[0].0) * frac;
            let a = output[0].1 + (output[1].1 - output[0].1) * frac;
            -(n + 1.0) * tau_m + n * (n + 1.0) * p.i_m * a + b * w
        };
        let f = |x: f64, v: f64, u: f64| (v, (u - b * v - k * x) / j);
        let h = dt_s / substeps as f64;
        for i in 0..substeps {
            let t0 = i as f64 / substeps as f64;
            let th = (i as f64 + 0.5) / substeps as f64;
            let t1 = (i as f64 + 1.0) / substeps as f64;
            let (x, v) = (self.deflection, self.rate);
            let (k1x, k1v) = f(x, v, drive(t0));
            let (k2x, k2v) = f(x + 0.5 * h * k1x, v + 0.5 * h * k1v, drive(th));
            let (k3x, k3v) = f(x + 0.5 * h * k2x, v + 0.5 * h * k2v, drive(th));
            let (k4x, k4v) = f(x + h * k3x, v + h * k3v, drive(t1));
            self.deflection = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
            self.rate = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ELBOW: Rfsea = Rfsea {
        k_s: 190.0,
        n: 100.0,
        i_m: 5e-6,
        b_f: 1e-3,
    };

    #[test]
    fn locked_output_settles_at_the_gear_gain() {
        // Eq. (11) at DC: τ = (N+1) τ_m = 101 × 0.02 = 2.02 N·m.
        let mut s = Sea::new(ELBOW);
        for _ in 0..2000 {
            s.step(0.02, [(0.0, 0.0); 2], 1e-3, 4);
        }
        assert!((s.torque() - 2.02).abs() < 1e-9, "{}", s.torque());
    }

    #[test]
    fn a_moving_output_meets_the_friction_b_times_speed() {
        // τ_m = 0, output at constant speed ω = 1.5 rad/s: θ_s = B ω / K_s
        // and τ = −B ω, with B = (N+1)² B_F = 101² × 1e-3 = 10.201 N·m·s/rad
        // (by hand): τ = −15.3015 N·m.
        let mut s = Sea::new(ELBOW);
        for _ in 0..3000 {
            s.step(0.0, [(1.5, 0.0); 2], 1e-3, 4);
        }
        assert!((s.torque() + 15.3015).abs() < 1e-9, "{}", s.torque());
    }

    #[test]
    fn the_locked_unit_settles_at_its_slow_root() {
        // Free response of J θ_s'' + B θ_s' + K_s θ_s = 0 after a torque
        // pulse, with J = N² I_M = 100² × 5e-6 = 0.05 kg·m², K_s = 190,
        // B = 10.201: ω_n = √(190 / 0.05) = 61.644 rad/s, ζ = B / (2 √(K_s J))
        // = 10.201 / (2 × 3.0822) = 1.655: overdamped, no overshoot; the
        // slow root is −ζω_n + ω_n √(ζ² − 1) = −102.02 + 81.29 = −20.73 1/s.
        let mut s = Sea::new(ELBOW);
        for _ in 0..50 {
            s.step(0.01, [(0.0, 0.0); 2], 1e-3, 8);
        }
        let x0 = s.torque();
        for _ in 0..100 {
            s.step(0.0, [(0.0, 0.0); 2], 1e-3, 8);
            // Overdamped: it never swings through zero.
            assert!(s.torque() * x0 > 0.0, "swung through zero");
        }
        // After 100 ms only the slow root is left: x ∝ exp(−20.73 t).
        let x1 = s.torque();
        for _ in 0..100 {
            s.step(0.0, [(0.0, 0.0); 2], 1e-3, 8);
        }
        let rate = (s.torque() / x1).ln() / 0.1;
        assert!((rate + 20.73).abs() < 0.1, "decay rate {rate} 1/s");
    }
}
