//! The paper's data processing (Sec. II-G) and model predictions (eqs.
//! 10-14), shared by `tonus bench assistance` and the tests.

use crate::participant::{G, forearm};
use tonus_control::offline::{butter_lowpass, filtfilt};

/// Instantaneous movement frequency (rad/s) at each upward zero crossing of
/// the angle sampled at `fs_hz`: low-passed forward and backward (3rd-order
/// Butterworth, 4 Hz), its offset (the same filter at 0.1 Hz) removed, then
/// 2π over the time since the previous upward crossing. (time s, ω rad/s).
pub fn movement_frequency(angle_rad: &[f64], fs_hz: f64) -> Vec<(f64, f64)> {
    let smooth = filtfilt(&butter_lowpass(3, 4.0, fs_hz), angle_rad);
    let offset = filtfilt(&butter_lowpass(3, 0.1, fs_hz), angle_rad);
    let x: Vec<f64> = smooth.iter().zip(&offset).map(|(s, o)| s - o).collect();
    let dt = 1.0 / fs_hz;
    let crossings: Vec<f64> = (1..x.len())
        .filter(|&i| x[i - 1] < 0.0 && x[i] >= 0.0)
        .map(|i| (i - 1) as f64 * dt + dt * x[i - 1] / (x[i - 1] - x[i]))
        .collect();
    crossings
        .windows(2)
        .map(|w| (w[1], core::f64::consts::TAU / (w[1] - w[0])))
        .collect()
}

pub use tonus_control::offline::median;

/// Ranks 1..n, ties given their average rank.
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..values.len()).collect();
    idx.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut r = vec![0.0; values.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && values[idx[j + 1]] == values[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            r[idx[k]] = avg;
        }
        i = j + 1;
    }
    r
}

/// The complementary error function (W. J. Cody's rational Chebyshev
/// approximations, relative error below 1e-14 over the real line).
// The coefficients as Cody published them.
#[allow(clippy::excessive_precision)]
pub fn erfc(x: f64) -> f64 {
    let ax = x.abs();
    let r = if ax < 0.5 {
        let t = x * x;
        let p = [
            3.16112374387056560e00,
            1.13864154151050156e02,
            3.77485237685302021e02,
            3.20937758913846947e03,
            1.85777706184603153e-1,
        ];
        let q = [
            2.36012909523441209e01,
            2.44024637934444173e02,
            1.28261652607737228e03,
            2.84423683343917062e03,
        ];
        let num = (((p[4] * t + p[0]) * t + p[1]) * t + p[2]) * t + p[3];
        let den = (((t + q[0]) * t + q[1]) * t + q[2]) * t + q[3];
        return 1.0 - x * num / den;
    } else if ax < 4.0 {
        let p = [
            5.64188496988670089e-1,
            8.88314979438837594e00,
            6.61191906371416295e01,
            2.98635138197400131e02,
            8.81952221241769090e02,
            1.71204761263407058e03,
            2.05107837782607147e03,
            1.23033935479799725e03,
            2.15311535474403846e-8,
        ];
        let q = [
            1.57449261107098347e01,
            1.17693950891312499e02,
            5.37181101862009858e02,
            1.62138957456669019e03,
            3.29079923573345963e03,
            4.36261909014324716e03,
            3.43936767414372164e03,
            1.23033935480374942e03,
        ];
        let mut num = p[8] * ax;
        let mut den = ax;
        for i in 0..7 {
            num = (num + p[i]) * ax;
            den = (den + q[i]) * ax;
        }
        let frac = (num + p[7]) / (den + q[7]);
        (-ax * ax).exp() * frac
    } else {
        let p = [
            3.05326634961232344e-1,
            3.60344899949804439e-1,
            1.25781726111229246e-1,
            1.60837851487422766e-2,
            6.58749161529837803e-4,
            1.63153871373020978e-2,
        ];
        let q = [
            2.56852019228982242e00,
            1.87295284992346725e00,
            5.27905102951428412e-1,
            6.05183413124413191e-2,
            2.33520497626869185e-3,
        ];
        let z = 1.0 / (ax * ax);
        let mut num = p[5] * z;
        let mut den = z;
        for i in 0..4 {
            num = (num + p[i]) * z;
            den = (den + q[i]) * z;
        }
        let frac = z * (num + p[4]) / (den + q[4]);
        let frac = (1.0 / core::f64::consts::PI.sqrt() - frac) / ax;
        (-ax * ax).exp() * frac
    };
    if x < 0.0 { 2.0 - r } else { r }
}

/// Wilcoxon rank-sum test of `x` against `y` (scipy.stats.ranksums: the
/// normal approximation, no tie correction): (z, two-sided p).
pub fn ranksums(x: &[f64], y: &[f64]) -> (f64, f64) {
    let (n1, n2) = (x.len() as f64, y.len() as f64);
    if x.is_empty() || y.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let all: Vec<f64> = x.iter().chain(y).copied().collect();
    let r = ranks(&all);
    let s: f64 = r[..x.len()].iter().sum();
    let expected = n1 * (n1 + n2 + 1.0) / 2.0;
    let z = (s - expected) / (n1 * n2 * (n1 + n2 + 1.0) / 12.0).sqrt();
    (z, erfc(z.abs() / core::f64::consts::SQRT_2))
}

/// What the model of Sec. II-C predicts for an assisted forearm: the
/// resonance frequency ω̃_r (eqs. 10-12) of the perceived dynamics, rad/s,
/// for assistance `kappa` and errors e_l, e_I, e_b as fractions.
pub fn predicted_resonance(
    body_mass_kg: f64,
    forearm_length_m: f64,
    damping_ratio: f64,
    kappa: f64,
    e_l: f64,
    e_i: f64,
    e_b: f64,
) -> f64 {
    let (m, l, i, b) = forearm(body_mass_kg, forearm_length_m, damping_ratio);
    let it = i - kappa * (1.0 + e_i) * i;
    let bt = b - kappa * (1.0 + e_b) * b;
    let mlt = m * l - kappa * m * (1.0 + e_l) * l;
    let w0 = (mlt * G / it).sqrt();
    let zeta = bt / (2.0 * it * w0);
    w0 * (1.0 - 2.0 * zeta * zeta).max(0.0).sqrt()
}

/// Eq. (14): (ω₊ − ω₋) / ω₀ over the relative change of the parameter.
pub fn sensitivity(minus: f64, nominal: f64, plus: f64, relative_change: f64) -> f64 {
    (plus - minus) / nominal / relative_change
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clean_sine_has_its_frequency_at_every_crossing() {
        let fs = 1000.0;
        let w = core::f64::consts::TAU * 0.9;
        let x: Vec<f64> = (0..60000)
            .map(|k| 0.02 + 0.4 * (w * k as f64 / fs).sin())
            .collect();
        let f = movement_frequency(&x, fs);
        assert!(f.len() > 50);
        for (t, wi) in &f[5..f.len() - 5] {
            assert!((wi / w - 1.0).abs() < 1e-3, "{t}: {wi}");
        }
    }

    #[test]
    fn erfc_at_known_points() {
        // erfc(0) = 1, erfc(1) = 0.157299207050285, erfc(3) = 2.20904969985854e-5.
        assert!((erfc(0.0) - 1.0).abs() < 1e-15);
        assert!((erfc(1.0) / 0.157299207050285 - 1.0).abs() < 1e-13);
        assert!((erfc(3.0) / 2.20904969985854e-5 - 1.0).abs() < 1e-12);
        assert!((erfc(-1.0) - (2.0 - 0.157299207050285)).abs() < 1e-13);
        assert!((erfc(5.0) / 1.53745979442803e-12 - 1.0).abs() < 1e-11);
    }

    #[test]
    fn with_no_error_assistance_leaves_the_resonance_where_it_was() {
        let none = predicted_resonance(75.0, 0.27, 0.1, 0.0, 0.0, 0.0, 0.0);
        let assisted = predicted_resonance(75.0, 0.27, 0.1, 1.0 / 3.0, 0.0, 0.0, 0.0);
        assert!((none / assisted - 1.0).abs() < 1e-12);
        // Sec. II-C's predicted directions.
        let at = |l, i, b| predicted_resonance(75.0, 0.27, 0.1, 1.0 / 3.0, l, i, b);
        assert!(at(0.5, 0.0, 0.0) < none && at(-0.5, 0.0, 0.0) > none);
        assert!(at(0.0, 0.2, 0.0) > none && at(0.0, -0.2, 0.0) < none);
        assert!(at(0.0, 0.0, 1.0) > none && at(0.0, 0.0, -1.0) < none);
    }
}
