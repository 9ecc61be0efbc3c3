//! The low-level torque controller of Sec. II-E, designed when the
//! controller starts: a 2-pole-2-zero controller with an integrator,
//!
//! ```text
//! C(s) = K (s² + S s + P) / (s (s + a1)),
//! ```
//!
//! placed on the RFSEA's locked-output plant of eq. (11),
//!
//! ```text
//! τ/τ_m = K_s (N+1) / (J s² + B s + K_s),  J = N² I_M,  B = (N+1)² B_F,
//! ```
//!
//! so that the closed loop's characteristic polynomial
//! s (s + a1)(J s² + B s + K_s) + K K_s (N+1)(s² + S s + P) has the poles the
//! profile asks for: a pair (ω0, ζ) and two real poles at f1 ω0 and f2 ω0.
//! Four unknowns (K, a1, S, P), four coefficients.

use tonus_control::Biquad;

/// Eq. (11) for one unit.
#[derive(Debug, Clone, Copy)]
pub struct Rfsea {
    /// K_s, N·m/rad.
    pub k_s: f64,
    /// N.
    pub n: f64,
    /// I_M, kg·m².
    pub i_m: f64,
    /// B_F, N·m·s/rad.
    pub b_f: f64,
}

impl Rfsea {
    /// J = N² I_M.
    pub fn j(&self) -> f64 {
        self.n * self.n * self.i_m
    }

    /// B = (N+1)² B_F.
    pub fn b(&self) -> f64 {
        (self.n + 1.0).powi(2) * self.b_f
    }
}

/// The placed controller.
#[derive(Debug, Clone, Copy)]
pub struct Design {
    /// K.
    pub k: f64,
    /// The pole a1, rad/s.
    pub a1: f64,
    /// Sum of the zeros, S = b1 + b2.
    pub s: f64,
    /// Their product, P = b1 b2.
    pub p: f64,
}

/// The monic polynomial with roots −ζω0 ± jω0√(1−ζ²), −f1 ω0 and −f2 ω0:
/// [c3, c2, c1, c0] of s⁴ + c3 s³ + c2 s² + c1 s + c0.
pub fn desired(w0: f64, zeta: f64, factors: [f64; 2]) -> [f64; 4] {
    let (a, b) = (2.0 * zeta * w0, w0 * w0); // s² + a s + b
    let (r1, r2) = (factors[0] * w0, factors[1] * w0); // (s + r1)(s + r2) = s² + c s + d
    let (c, d) = (r1 + r2, r1 * r2);
    [a + c, b + a * c + d, a * d + b * c, b * d]
}

/// Places the poles; refuses a design whose controller would be unstable or
/// of the wrong sign.
pub fn place(plant: &Rfsea, w0: f64, zeta: f64, factors: [f64; 2]) -> Result<Design, String> {
    use tonus_config::sig6;
    let (j, b, ks) = (plant.j(), plant.b(), plant.k_s);
    let hz = w0 / std::f64::consts::TAU;
    for (what, v) in [
        ("the reflected inertia J (kg·m²)", j),
        ("the damping b (N·m·s/rad)", b),
        ("the spring stiffness k_s (N·m/rad)", ks),
        ("the pole pair's frequency (rad/s)", w0),
    ] {
        if !v.is_finite() || v < 0.0 || (v == 0.0 && what != "the damping b (N·m·s/rad)") {
            return Err(format!(
                "{what} is {}, out of range: no controller can be placed; check the profile",
                sig6(v)
            ));
        }
    }
    let [c3, c2, c1, c0] = desired(w0, zeta, factors);
    let a1 = c3 - b / j;
    let kp = c2 * j - ks - a1 * b; // K K_s (N+1)
    if !(a1.is_finite() && kp.is_finite()) {
        return Err(format!(
            "J = {} kg·m², b = {} N·m·s/rad and k_s = {} N·m/rad give no finite design at {} Hz: one of them is out of range",
            sig6(j),
            sig6(b),
            sig6(ks),
            sig6(hz)
        ));
    }
    if a1 <= 0.0 {
        return Err(format!(
            "poles at {} Hz are too slow for this unit: its damping b/J = {} 1/s exceeds the poles' sum {} 1/s; raise pole_pair_hz or lower the damping",
            sig6(hz),
            sig6(b / j),
            sig6(c3)
        ));
    }
    if kp <= 0.0 {
        return Err(format!(
            "poles at {} Hz are too slow for this unit: its spring k_s = {} N·m/rad is above the {} N·m/rad they can place on J = {} kg·m²; lower k_s or raise pole_pair_hz",
            sig6(hz),
            sig6(ks),
            sig6(c2 * j - a1 * b),
            sig6(j)
        ));
    }
    let s = (c1 * j - a1 * ks) / kp;
    let p = c0 * j / kp;
    Ok(Design {
        k: kp / (ks * (plant.n + 1.0)),
        a1,
        s,
        p,
    })
}

impl Design {
    /// C(z): Tustin at `dt_s`, from the torque error to the motor torque.
    pub fn discretize(&self, dt_s: f64) -> Biquad {
        Biquad::tustin(
            [self.k, self.k * self.s, self.k * self.p],
            [1.0, self.a1, 0.0],
            dt_s,
            None,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ELBOW: Rfsea = Rfsea {
        k_s: 190.0,
        n: 100.0,
        i_m: 2e-6,
        b_f: 1e-4,
    };

    /// The product of two polynomials (highest power first).
    fn conv(a: &[f64], b: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; a.len() + b.len() - 1];
        for (i, x) in a.iter().enumerate() {
            for (j, y) in b.iter().enumerate() {
                out[i + j] += x * y;
            }
        }
        out
    }

    #[test]
    fn the_closed_loop_has_the_poles_asked_for() {
        use nalgebra::{Complex, Matrix4};
        let (w0, zeta) = (std::f64::consts::TAU * 14.0, 0.2);
        let d = place(&ELBOW, w0, zeta, [0.8, 3.0]).unwrap();
        // The loop's polynomial from the controller's and the plant's own,
        // multiplied here (not from `desired`):
        // den_C den_P + num_C num_P, C = K (s² + S s + P) / (s (s + a1)),
        // P = K_s (N+1) / (J s² + B s + K_s).
        let mut poly = conv(&[1.0, d.a1, 0.0], &[ELBOW.j(), ELBOW.b(), ELBOW.k_s]);
        let gain = d.k * ELBOW.k_s * (ELBOW.n + 1.0);
        for (i, c) in [1.0, d.s, d.p].iter().enumerate() {
            poly[2 + i] += gain * c;
        }
        // Its roots: the companion matrix's eigenvalues.
        let c: Vec<f64> = poly.iter().map(|x| x / poly[0]).collect();
        let companion = Matrix4::new(
            -c[1], -c[2], -c[3], -c[4], 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        );
        let mut got: Vec<Complex<f64>> = companion.complex_eigenvalues().iter().copied().collect();
        // The poles asked for: the pair (ω0, ζ) and the real ones at 0.8 and 3 ω0.
        let wd = w0 * (1.0 - zeta * zeta).sqrt();
        let mut want = vec![
            Complex::new(-zeta * w0, wd),
            Complex::new(-zeta * w0, -wd),
            Complex::new(-0.8 * w0, 0.0),
            Complex::new(-3.0 * w0, 0.0),
        ];
        let key = |z: &Complex<f64>| (z.re, z.im);
        got.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap());
        want.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap());
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).norm() < 1e-6 * w0, "{got:?} vs {want:?}");
        }
        // An integrator: infinite DC gain of C(z), so no steady-state error.
        let c = d.discretize(1e-3);
        assert!(
            (c.a[1] + c.a[2] + 1.0).abs() < 1e-12,
            "a pole at z = 1: {:?}",
            c.a
        );
    }

    /// Not the design's algebra read backwards: the discrete controller runs
    /// at 1 kHz on the simulated unit (output locked) under a varying torque
    /// reference, and the closed loop identified from what it did (an
    /// ARX(4,4) fit, exact for this loop's order) has the poles asked for.
    /// By hand, for ω0 = 2π · 14 = 87.96 rad/s, ζ = 0.2, factors 0.8 and 3:
    /// −17.59 ± 86.19j, −70.37 and −263.89 1/s, each within 8 % (the zero-order
    /// hold and Tustin move the real poles by 3 to 5 %).
    #[test]
    fn the_discrete_loop_on_the_unit_has_the_poles_asked_for() {
        use nalgebra::{DMatrix, DVector, Matrix4};
        let w0 = std::f64::consts::TAU * 14.0;
        let d = place(&ELBOW, w0, 0.2, [0.8, 3.0]).unwrap();
        let dt = 1e-3;
        let mut c = d.discretize(dt);
        let mut sea = crate::sea::Sea::new(ELBOW);
        // A reference that steps every few tens of ms (seeded, so fixed).
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let (mut r, mut reference, mut torque) = (0.0, Vec::new(), Vec::new());
        for k in 0..3000 {
            if k % 37 == 0 {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                r = (seed % 400) as f64 / 100.0 - 2.0;
            }
            torque.push(sea.torque());
            reference.push(r);
            let u = c.step(r - sea.torque());
            sea.step(u, [(0.0, 0.0); 2], dt, 20);
        }
        let n = torque.len();
        let rows = n - 4;
        let mut m = DMatrix::zeros(rows, 8);
        let mut y = DVector::zeros(rows);
        for (i, k) in (4..n).enumerate() {
            for j in 0..4 {
                m[(i, j)] = -torque[k - 1 - j];
                m[(i, 4 + j)] = reference[k - 1 - j];
            }
            y[i] = torque[k];
        }
        let theta = m.svd(true, true).solve(&y, 1e-14).unwrap();
        let companion = Matrix4::new(
            -theta[0], -theta[1], -theta[2], -theta[3], //
            1.0, 0.0, 0.0, 0.0, //
            0.0, 1.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, 0.0,
        );
        let mut poles: Vec<(f64, f64)> = companion
            .complex_eigenvalues()
            .iter()
            .map(|z| (z.norm().ln() / dt, z.arg() / dt))
            .collect();
        poles.sort_by(|a, b| b.0.total_cmp(&a.0));
        let want: [(f64, f64); 4] = [
            (-17.59, 86.19),
            (-17.59, -86.19),
            (-70.37, 0.0),
            (-263.89, 0.0),
        ];
        for ((re, im), (wre, wim)) in poles.iter().zip(want) {
            let miss = ((re - wre).powi(2) + (im.abs() - wim.abs()).powi(2)).sqrt();
            let size = (wre * wre + wim * wim).sqrt();
            assert!(
                miss < 0.08 * size,
                "pole {re:.2}{im:+.2}j, wanted {wre}{wim:+}j: {poles:?}"
            );
        }
    }

    #[test]
    fn too_slow_poles_are_refused() {
        let slow = Rfsea { b_f: 1e-2, ..ELBOW };
        let e = place(&slow, std::f64::consts::TAU * 0.5, 0.8, [1.0, 1.0]).unwrap_err();
        assert!(e.contains("too slow"), "{e}");
    }
}
