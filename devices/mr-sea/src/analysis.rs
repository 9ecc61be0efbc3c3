//! The paper's analyses of recorded signals (Sec. IV-B): the zero-force
//! impedance fit of Table II and the stiffness transfer function of Fig. 9.
//! Shared by `tonus bench mr-sea` and the tests; signals at 1 kHz, SI.

use tonus_control::spectral::Welch;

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

/// The 3 dB stiffness bandwidth (Sec. IV-B.2, after [34]): the frequency at
/// or above 0.2 Hz where |K_V| / k_V first leaves ±3 dB, interpolated in log
/// frequency between grid points; `Err(f)` when it stays within 3 dB up to the
/// highest coherent frequency `f`.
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
}
