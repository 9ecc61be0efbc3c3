//! The arm's kinematics and gravity (Sec. II-D): the modified DH chain of
//! Fig. 2b with the differential's virtual joint J_v, the gravity torque
//! vectors of eq. (9) and the SEA torques that balance them.
//!
//! Joint coordinates are the person's: shoulder abduction q1, flexion q2,
//! humeral rotation q_e and elbow flexion q4. The differential turns the
//! humerus by q_e while the planet carrier turns by half of it (eqs. 5-7:
//! ω_c = ω_o / z, ω_e = 2 ω_o / z), so the chain's J_v and J3 each turn q_e / 2.
//!
//! The sI/E SEA balances gravity with τ_o = −(G_zv + G_z3) / z: eq. (8) with
//! G_c = G_zv − G_z3 and τ_e = G_z3. Eq. (10) as printed, −(G_zv − G_z3) / z,
//! drops eq. (8)'s 2 τ_e / z term; the energy balance (the test below) agrees
//! with eq. (8), which this follows.

use crate::profile::NesmProfile;
use nalgebra::{Matrix4, Vector3, Vector4};

pub use tonus_models::G;

/// The DH chain with the links' masses.
#[derive(Debug, Clone)]
pub struct Arm {
    /// Per frame 1, 2, v, 3, 4: α_{i-1}, a_{i-1}, d_i, offset (rad, m).
    rows: [[f64; 4]; 5],
    masses: [f64; 5],
    coms: [Vector3<f64>; 5],
    z: f64,
}

/// T = RotX(α) TransX(a) RotZ(θ) TransZ(d), Craig's modified convention.
fn dh(alpha: f64, a: f64, theta: f64, d: f64) -> Matrix4<f64> {
    let (sa, ca) = alpha.sin_cos();
    let (st, ct) = theta.sin_cos();
    Matrix4::new(
        ct,
        -st,
        0.0,
        a,
        st * ca,
        ct * ca,
        -sa,
        -sa * d,
        st * sa,
        ct * sa,
        ca,
        ca * d,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

impl Arm {
    /// From a profile.
    pub fn new(p: &NesmProfile) -> Self {
        let mut rows = [[0.0; 4]; 5];
        let mut masses = [0.0; 5];
        let mut coms = [Vector3::zeros(); 5];
        for (i, l) in p.link.iter().enumerate().take(5) {
            rows[i] = [
                l.alpha_deg.get().to_radians(),
                l.a_m.get(),
                l.d_m.get(),
                l.offset_deg.get().to_radians(),
            ];
            masses[i] = l.mass_kg.get();
            coms[i] = Vector3::from(l.com_m);
        }
        Self {
            rows,
            masses,
            coms,
            z: p.differential.z.get(),
        }
    }

    /// z of the differential.
    pub fn z(&self) -> f64 {
        self.z
    }

    /// The chain's five joint angles for the person's four.
    pub fn chain(q: &[f64; 4]) -> [f64; 5] {
        [q[0], q[1], 0.5 * q[2], 0.5 * q[2], q[3]]
    }

    /// T_0k of every frame.
    pub fn frames(&self, q: &[f64; 4]) -> [Matrix4<f64>; 5] {
        let c = Self::chain(q);
        let mut out = [Matrix4::identity(); 5];
        let mut t = Matrix4::identity();
        for k in 0..5 {
            let [alpha, a, d, offset] = self.rows[k];
            t *= dh(alpha, a, c[k] + offset, d);
            out[k] = t;
        }
        out
    }

    /// The centres of mass in the world frame.
    pub fn centres_of_mass(&self, q: &[f64; 4]) -> [Vector3<f64>; 5] {
        let f = self.frames(q);
        std::array::from_fn(|k| {
            let p = f[k] * Vector4::new(self.coms[k].x, self.coms[k].y, self.coms[k].z, 1.0);
            Vector3::new(p.x, p.y, p.z)
        })
    }

    /// The wrist (frame 4's origin, plus `forearm_m` along its x axis).
    pub fn hand(&self, q: &[f64; 4], forearm_m: f64) -> Vector3<f64> {
        let f = self.frames(q)[4];
        let p = f * Vector4::new(forearm_m, 0.0, 0.0, 1.0);
        Vector3::new(p.x, p.y, p.z)
    }

    /// Eq. (9): G_zj, the z component of gravity's torque about every frame's
    /// axis from the links after it, each in its own frame.
    pub fn gravity_z(&self, q: &[f64; 4]) -> [f64; 5] {
        let f = self.frames(q);
        let g0 = Vector3::new(0.0, 0.0, -G);
        std::array::from_fn(|j| {
            let inv = f[j].try_inverse().unwrap_or_else(Matrix4::identity);
            let r_j0 = f[j].fixed_view::<3, 3>(0, 0).transpose();
            let gj = r_j0 * g0;
            let mut sum = Vector3::zeros();
            for ((fk, com), m) in f.iter().zip(&self.coms).zip(&self.masses).skip(j) {
                let p = inv * fk * Vector4::new(com.x, com.y, com.z, 1.0);
                let r = Vector3::new(p.x, p.y, p.z);
                sum += r.cross(&(*m * gj));
            }
            sum.z
        })
    }

    /// The torques that hold the arm against gravity, at the person's joints
    /// (the sI/E one at the humerus: the SEA gives it times 1/r_t).
    pub fn compensation(&self, q: &[f64; 4]) -> [f64; 4] {
        let gz = self.gravity_z(q);
        // At the SEA: −(G_zv + G_z3)/z; at the humerus (× r_t = z/2): −(G_zv + G_z3)/2.
        [-gz[0], -gz[1], -(gz[2] + gz[3]) / 2.0, -gz[4]]
    }

    /// The potential energy of the links, J (zero at the shoulder's height).
    pub fn potential(&self, q: &[f64; 4]) -> f64 {
        self.centres_of_mass(q)
            .iter()
            .zip(&self.masses)
            .map(|(c, m)| m * G * c.z)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile() -> NesmProfile {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../profiles/nesm-gamma.toml"
        );
        NesmProfile::load(&tonus_config::Source::read(path).unwrap()).unwrap()
    }

    /// The torques that hold the arm are the gradient of its potential energy:
    /// an independent computation (positions only, no cross products), by
    /// central differences, at random poses within the ROM.
    #[test]
    fn compensation_is_the_gradient_of_the_potential_energy() {
        let p = profile();
        let arm = Arm::new(&p);
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        let mut uniform = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut largest: f64 = 0.0;
        for _ in 0..200 {
            let q: [f64; 4] = std::array::from_fn(|i| {
                let j = &p.joint[i];
                let (lo, hi) = (j.rom_min_deg.get(), j.rom_max_deg.get());
                (lo + (hi - lo) * uniform()).to_radians()
            });
            let tau = arm.compensation(&q);
            for i in 0..4 {
                let h = 1e-6;
                let (mut a, mut b) = (q, q);
                a[i] += h;
                b[i] -= h;
                let grad = (arm.potential(&a) - arm.potential(&b)) / (2.0 * h);
                assert!(
                    (tau[i] - grad).abs() < 1e-6 * (1.0 + grad.abs()),
                    "joint {i} at {q:?}: eq. 9 gives {}, the energy {grad}",
                    tau[i]
                );
                largest = largest.max(grad.abs());
            }
        }
        // The check is not empty: the shoulder carries newton-metres.
        assert!(largest > 5.0, "{largest}");
    }

    #[test]
    fn the_moving_mass_is_the_papers() {
        assert!((profile().moving_mass_kg() - 12.8).abs() < 1e-9);
    }
}
