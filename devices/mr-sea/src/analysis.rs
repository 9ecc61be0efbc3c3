//! The paper's analyses of recorded signals (Sec. IV-B): the zero-force
//! impedance fit of Table II and the stiffness transfer function of Fig. 9.
//! Shared by `tonus bench mr-sea` and the tests; signals at 1 kHz, SI.

use tonus_control::spectral::{Complex64, Welch};

/// Least squares by the normal equations (a handful of regressors).
fn least_squares(rows: &[Vec<f64>], y: &[f64]) -> Vec<f64> {
    let n = rows.first().map_or(0, |r| r.len());
    let mut a = vec![vec![0.0; n]; n];
    let mut b = vec![0.0; n];
    for (r, yi) in rows.iter().zip(y) {
        for i in 0..n {
            for j in 0..n {
                a[i][j] += r[i] * r[j];
            }
            b[i] += r[i] * yi;
        }
    }
    // Gaussian elimination with partial pivoting.
    for i in 0..n {
        let p = (i..n)
            .max_by(|&x, &z| a[x][i].abs().total_cmp(&a[z][i].abs()))
            .unwrap_or(i);
        a.swap(i, p);
        b.swap(i, p);
        for r in i + 1..n {
            let f = a[r][i] / a[i][i];
            let (pivot, below) = a.split_at_mut(r);
            for (x, p) in below[0][i..].iter_mut().zip(&pivot[i][i..]) {
                *x -= f * p;
            }
            b[r] -= f * b[i];
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|c| a[i][c] * x[c]).sum();
        x[i] = (b[i] - s) / a[i][i];
    }
    x
}

/// The zero-force impedance (Table II) as a resistance to the motion.
#[derive(Debug, Clone, Copy)]
pub struct ZeroForce {
    /// b_eq of `F = b v + F_static sign(v)`, N·s/m.
    pub b_eq: f64,
    /// F_static of the same model, N.
    pub f_static: f64,
    /// m_eq of `F = b v + F_static sign(v) + m a`, kg.
    pub m_eq: f64,
    /// b of that mass-damper model, N·s/m.
    pub b_eq_mass_model: f64,
}

/// Fits Table II's two models to `resistance_n` (the force against the
/// motion: −F_S, or the hand's F_L) over `velocity_m_s`, sampled at `dt_s`,
/// skipping the first `skip` samples. sign(v) is smoothed with atan, as the
/// paper did.
pub fn fit_zero_force(
    velocity_m_s: &[f64],
    resistance_n: &[f64],
    dt_s: f64,
    skip: usize,
) -> ZeroForce {
    let v = velocity_m_s;
    let n = v.len().min(resistance_n.len());
    let a: Vec<f64> = (0..n)
        .map(|i| {
            if i == 0 || i + 1 == n {
                0.0
            } else {
                (v[i + 1] - v[i - 1]) / (2.0 * dt_s)
            }
        })
        .collect();
    let sgn = |x: f64| (2.0 / core::f64::consts::PI) * (x / 0.002).atan();
    let idx: Vec<usize> = (skip.min(n)..n.saturating_sub(1)).collect();
    let rows1: Vec<Vec<f64>> = idx.iter().map(|&i| vec![v[i], sgn(v[i])]).collect();
    let rows2: Vec<Vec<f64>> = idx.iter().map(|&i| vec![v[i], sgn(v[i]), a[i]]).collect();
    let y: Vec<f64> = idx.iter().map(|&i| resistance_n[i]).collect();
    let m1 = least_squares(&rows1, &y);
    let m2 = least_squares(&rows2, &y);
    ZeroForce {
        b_eq: m1.first().copied().unwrap_or(f64::NAN),
        f_static: m1.get(1).copied().unwrap_or(f64::NAN),
        m_eq: m2.get(2).copied().unwrap_or(f64::NAN),
        b_eq_mass_model: m2.first().copied().unwrap_or(f64::NAN),
    }
}

/// The largest |force| while the slider cruises at `speed_m_s`: speed within
/// 5 % and acceleration under 0.5 m/s² (over ±10 samples), so that inertia
/// is not counted.
pub fn max_force_at_speed(
    velocity_m_s: &[f64],
    force_n: &[f64],
    dt_s: f64,
    speed_m_s: f64,
    skip: usize,
) -> f64 {
    let v = velocity_m_s;
    let n = v.len().min(force_n.len());
    (skip.max(10)..n.saturating_sub(10))
        .filter(|&i| {
            (v[i].abs() - speed_m_s).abs() <= 0.05 * speed_m_s
                && ((v[i + 10] - v[i - 10]) / (20.0 * dt_s)).abs() < 0.5
        })
        .map(|i| force_n[i].abs())
        .fold(0.0, f64::max)
}

/// Welch segment length of the stiffness estimate (4.1 s at 1 kHz).
pub const NPERSEG: usize = 4096;

/// The stiffness transfer function from load position to spring force on the
/// paper's grid: 51 logarithmically spaced frequencies over 0.01-100 Hz, each
/// the mean (in dB) of the Welch bins within half a grid step of it whose
/// coherence is above 0.8; grid points without such bins are left out.
/// (frequency Hz, |K_V| N/m).
pub fn stiffness_response(position_m: &[f64], force_n: &[f64], fs_hz: f64) -> Vec<(f64, f64)> {
    let w = Welch::new(position_m, force_n, fs_hz, NPERSEG);
    let h = w.transfer();
    let coh = w.coherence();
    let half_step = 10f64.powf(2.0 / 50.0);
    (0..51)
        .map(|i| 10f64.powf(-2.0 + 4.0 * i as f64 / 50.0))
        .filter_map(|g| {
            let db: Vec<f64> = w
                .freqs_hz
                .iter()
                .enumerate()
                .filter(|(k, f)| **f >= g / half_step && **f < g * half_step && coh[*k] > 0.8)
                .map(|(k, _)| 20.0 * h[k].norm().log10())
                .collect();
            (!db.is_empty()).then(|| {
                (
                    g,
                    10f64.powf(db.iter().sum::<f64>() / db.len() as f64 / 20.0),
                )
            })
        })
        .collect()
}

/// The stiffness bandwidth as we read the paper's (Sec. IV-B.2, after ref. \[34\]):
/// the frequency at or above 0.2 Hz where |K_V| / k_V first leaves ±3 dB
/// among the coherent grid points (the points of Fig. 9), interpolated in log
/// frequency between neighbouring ones. `Err(f)` when it stays within 3 dB up
/// to the highest coherent frequency `f`: the bandwidth is then at least `f`,
/// which is all such a trial can demonstrate (the paper's abstract: "8 Hz is
/// demonstrated at higher stiffness"), and what we take the paper's 8-9 Hz
/// at high k_V to be, since no 3 dB crossing exists there (see
/// [`LinearStiffness`]).
pub fn bandwidth(points: &[(f64, f64)], kv_n_per_m: f64) -> Result<f64, f64> {
    let off = |m: f64| 20.0 * (m / kv_n_per_m).log10();
    let mut prev: Option<(f64, f64)> = None;
    for &(f, m) in points.iter().filter(|(f, _)| *f >= 0.2) {
        let d = off(m);
        if d.abs() > 3.0 {
            return Ok(match prev {
                Some((pf, pd)) => {
                    let s = ((3.0 * d.signum() - pd) / (d - pd)).clamp(0.0, 1.0);
                    10f64.powf(pf.log10() + s * (f.log10() - pf.log10()))
                }
                None => f,
            });
        }
        prev = Some((f, d));
    }
    Err(prev.map_or(0.0, |(f, _)| f))
}

/// The paper's linear model of stiffness control (Sec. III-B, eq. 5 and 7):
/// a velocity source behind the spring, whose velocity loop is a first-order
/// low-pass (what the compensation leaves of it, Fig. 3d and 5e), under the
/// proportional force loop v = k_pf (F_des − F_S) with F_des = −k_V x_L.
/// The dead-zone, the 14 rpm floor and the bearing are left out.
#[derive(Debug, Clone, Copy)]
pub struct LinearStiffness {
    /// k_S, N/m.
    pub ks_n_per_m: f64,
    /// k_V, N/m.
    pub kv_n_per_m: f64,
    /// k_pf, m/(s·N).
    pub kpf_m_per_ns: f64,
    /// The velocity loop's bandwidth, Hz; `None`: an ideal velocity source.
    pub loop_hz: Option<f64>,
}

impl LinearStiffness {
    /// K_V(j 2π f) = −F_S / x_L =
    /// k_S (s + H k_pf k_V) / (s + H k_pf k_S), H = 1 / (1 + s / ω_c), N/m.
    pub fn response(&self, f_hz: f64) -> Complex64 {
        let s = Complex64::new(0.0, core::f64::consts::TAU * f_hz);
        let h = match self.loop_hz {
            Some(fc) => 1.0 / (1.0 + s / (core::f64::consts::TAU * fc)),
            None => Complex64::new(1.0, 0.0),
        };
        let a = h * self.kpf_m_per_ns;
        self.ks_n_per_m * (s + a * self.kv_n_per_m) / (s + a * self.ks_n_per_m)
    }

    /// |K_V| / k_V in dB at `f_hz`.
    pub fn db_over_kv(&self, f_hz: f64) -> f64 {
        20.0 * (self.response(f_hz).norm() / self.kv_n_per_m).log10()
    }

    /// The first frequency from 0.2 Hz to `f_max_hz` where |K_V| / k_V leaves
    /// ±3 dB (a scan 0.1 % apart, then bisection); `None` if it never does.
    pub fn bandwidth_hz(&self, f_max_hz: f64) -> Option<f64> {
        let out = |f: f64| self.db_over_kv(f).abs() > 3.0;
        let mut lo = 0.2;
        if out(lo) {
            return Some(lo);
        }
        while lo < f_max_hz {
            let hi = (lo * 1.001).min(f_max_hz);
            if out(hi) {
                let (mut a, mut b) = (lo, hi);
                for _ in 0..40 {
                    let m = (a * b).sqrt();
                    if out(m) { b = m } else { a = m }
                }
                return Some(b);
            }
            lo = hi;
        }
        None
    }
}

/// The `q`-quantile (0..=1, as `tonus_stats` defines it) of the finite
/// |x|; 0 for no samples.
pub fn abs_quantile(x: &[f64], q: f64) -> f64 {
    let a: Vec<f64> = x
        .iter()
        .map(|v| v.abs())
        .filter(|v| v.is_finite())
        .collect();
    tonus_stats::quantile_of(&a, q).unwrap_or(0.0)
}

/// Peak-to-peak of `x` over the samples with `from_s <= t < to_s`.
pub fn peak_to_peak(time_s: &[f64], x: &[f64], from_s: f64, to_s: f64) -> f64 {
    let seg = time_s
        .iter()
        .zip(x)
        .filter(|(t, _)| **t >= from_s && **t < to_s)
        .map(|(_, x)| *x);
    let (lo, hi) = seg.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if hi >= lo { hi - lo } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_a_known_damper_with_friction_and_mass() {
        let dt = 1e-3;
        let v: Vec<f64> = (0..20000)
            .map(|k| 0.05 * (2.0 * core::f64::consts::PI * 1.3 * k as f64 * dt).sin())
            .collect();
        let a: Vec<f64> = (0..v.len())
            .map(|i| {
                if i == 0 || i + 1 == v.len() {
                    0.0
                } else {
                    (v[i + 1] - v[i - 1]) / (2.0 * dt)
                }
            })
            .collect();
        let sgn = |x: f64| (2.0 / core::f64::consts::PI) * (x / 0.002).atan();
        let f: Vec<f64> = v
            .iter()
            .zip(&a)
            .map(|(v, a)| 8.0 * v + 0.2 * sgn(*v) + 0.3 * a)
            .collect();
        let z = fit_zero_force(&v, &f, dt, 10);
        assert!(
            (z.b_eq_mass_model - 8.0).abs() < 1e-6 && (z.m_eq - 0.3).abs() < 1e-6,
            "{z:?}"
        );
        // Without the mass term, quadrature inertia leaves b and F_static alone.
        assert!(
            (z.b_eq - 8.0).abs() < 0.05 && (z.f_static - 0.2).abs() < 0.02,
            "{z:?}"
        );
    }

    #[test]
    fn the_bandwidth_of_a_first_order_stiffness() {
        // K(f) = k_V |1 + j f / f0|: 3 dB above k_V at f0 exactly.
        let kv = 400.0;
        let f0 = 5.0;
        let pts: Vec<(f64, f64)> = (0..51)
            .map(|i| 10f64.powf(-2.0 + 4.0 * i as f64 / 50.0))
            .map(|f| (f, kv * (1.0 + (f / f0) * (f / f0)).sqrt()))
            .collect();
        let bw = bandwidth(&pts, kv).expect("leaves 3 dB");
        // Interpolation between grid points (20 % apart) is good to a few %.
        assert!((bw / f0 - 1.0).abs() < 0.03, "{bw}");
        assert_eq!(bandwidth(&pts[..20], kv), Err(pts[19].0));
    }

    #[test]
    fn the_linear_model_with_an_ideal_loop_has_the_closed_form_bandwidth() {
        // K / k_V = (k_S / k_V) (s + z) / (s + p), z = k_pf k_V, p = k_pf k_S:
        // |K / k_V|² = r² (3 dB: r² = 10^0.3) at
        // ω² = z² p² (r² − 1) / (p² − r² z²), which exists only for
        // k_V < k_S / r (about k_S / √2).
        let (ks, kpf) = (3850.0, 0.06);
        let ideal = |kv: f64| LinearStiffness {
            ks_n_per_m: ks,
            kv_n_per_m: kv,
            kpf_m_per_ns: kpf,
            loop_hz: None,
        };
        for kv in [385.0, 962.5, 1925.0, 2500.0] {
            let m = ideal(kv);
            let (z, p) = (kpf * kv, kpf * ks);
            let r2 = 10f64.powf(0.3);
            let want = z * p * ((r2 - 1.0) / (p * p - r2 * z * z)).sqrt() / core::f64::consts::TAU;
            let got = m.bandwidth_hz(1000.0).expect("a crossing below k_S / √2");
            assert!((got / want - 1.0).abs() < 1e-6, "k_V {kv}: {got} vs {want}");
        }
        for kv in [2750.0, 3465.0, 4235.0, 4812.5] {
            let m = ideal(kv);
            assert_eq!(m.bandwidth_hz(1000.0), None, "k_V {kv}");
            // Between k_V and k_S at every frequency.
            let hi = 20.0 * (ks / kv).log10();
            for f in [0.5, 5.0, 50.0, 500.0] {
                let d = m.db_over_kv(f);
                assert!(
                    d.abs() <= hi.abs() + 1e-9 && d * hi >= 0.0,
                    "{f} Hz: {d} dB"
                );
            }
        }
    }
}
