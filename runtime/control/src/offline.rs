//! Offline filtering of recorded signals, as scipy.signal does it: a digital
//! Butterworth low-pass (`butter`) and zero-phase forward-backward filtering
//! (`filtfilt`, odd extension of 3 × the filter length, steady-state initial
//! conditions). For benchmarks, not loops: these allocate.

use rustfft::num_complex::Complex64;

/// A transfer function b(z⁻¹) / a(z⁻¹), `a[0] = 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tf {
    /// Numerator, in powers of z⁻¹.
    pub b: Vec<f64>,
    /// Denominator, `a[0] = 1`.
    pub a: Vec<f64>,
}

/// Coefficients of ∏ (z − r) for roots `r`, highest power first.
fn poly(roots: &[Complex64]) -> Vec<f64> {
    let mut c = vec![Complex64::new(1.0, 0.0)];
    for r in roots {
        let mut next = vec![Complex64::new(0.0, 0.0); c.len() + 1];
        for (i, ci) in c.iter().enumerate() {
            next[i] += ci;
            next[i + 1] -= ci * r;
        }
        c = next;
    }
    c.iter().map(|x| x.re).collect()
}

/// A digital Butterworth low-pass of `order` with its −3 dB point at
/// `cutoff_hz`, sampled at `fs_hz`: the analog prototype's poles,
/// pre-warped, through the bilinear transform (scipy's `butter`).
pub fn butter_lowpass(order: usize, cutoff_hz: f64, fs_hz: f64) -> Tf {
    let n = order.max(1);
    let fs2 = 2.0 * fs_hz;
    let warped = fs2 * (core::f64::consts::PI * cutoff_hz / fs_hz).tan();
    let poles: Vec<Complex64> = (0..n)
        .map(|k| {
            let theta = core::f64::consts::PI * (2 * k + n + 1) as f64 / (2 * n) as f64;
            warped * Complex64::new(theta.cos(), theta.sin())
        })
        .collect();
    // Bilinear: p → (2fs + p) / (2fs − p); the zeros at infinity go to −1.
    let zpoles: Vec<Complex64> = poles.iter().map(|p| (fs2 + p) / (fs2 - p)).collect();
    let zeros = vec![Complex64::new(-1.0, 0.0); n];
    let gain: Complex64 = poles.iter().map(|p| -p).product::<Complex64>()
        / poles.iter().map(|p| fs2 - p).product::<Complex64>();
    let b = poly(&zeros).iter().map(|c| c * gain.re).collect();
    Tf {
        b,
        a: poly(&zpoles),
    }
}

/// Direct-form II transposed filtering of `x` from state `zi` (length n − 1).
fn lfilter(tf: &Tf, x: &[f64], zi: &[f64]) -> Vec<f64> {
    let n = tf.a.len().max(tf.b.len());
    let coef = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(0.0);
    let mut z = zi.to_vec();
    z.resize(n - 1, 0.0);
    x.iter()
        .map(|&xi| {
            let y = coef(&tf.b, 0) * xi + z.first().copied().unwrap_or(0.0);
            for i in 0..n - 1 {
                let next = z.get(i + 1).copied().unwrap_or(0.0);
                z[i] = coef(&tf.b, i + 1) * xi - coef(&tf.a, i + 1) * y
                    + if i + 1 < n - 1 { next } else { 0.0 };
            }
            y
        })
        .collect()
}

/// The state a unit step would leave: the filter's steady state for a
/// constant input of 1 (scipy's `lfilter_zi`).
fn lfilter_zi(tf: &Tf) -> Vec<f64> {
    let n = tf.a.len().max(tf.b.len());
    let coef = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(0.0);
    // With y = H(1) for a constant input 1, the transposed states are
    // z_i = Σ_{j>i} (b_j − a_j H(1)).
    let h1 =
        (0..n).map(|i| coef(&tf.b, i)).sum::<f64>() / (0..n).map(|i| coef(&tf.a, i)).sum::<f64>();
    (0..n - 1)
        .map(|i| {
            (i + 1..n)
                .map(|j| coef(&tf.b, j) - coef(&tf.a, j) * h1)
                .sum()
        })
        .collect()
}

/// Zero-phase filtering: forward, then backward, with the signal extended at
/// both ends by its odd reflection over 3 × the filter's length and each pass
/// started in steady state (scipy's `filtfilt` defaults). Signals no longer
/// than the extension are returned unfiltered.
pub fn filtfilt(tf: &Tf, x: &[f64]) -> Vec<f64> {
    let n = tf.a.len().max(tf.b.len());
    let pad = 3 * n;
    if x.len() <= pad {
        return x.to_vec();
    }
    let (first, last) = (x[0], x[x.len() - 1]);
    let mut ext = Vec::with_capacity(x.len() + 2 * pad);
    ext.extend((1..=pad).rev().map(|i| 2.0 * first - x[i]));
    ext.extend_from_slice(x);
    ext.extend((1..=pad).map(|i| 2.0 * last - x[x.len() - 1 - i]));
    let zi = lfilter_zi(tf);
    let scaled = |s: f64| zi.iter().map(|z| z * s).collect::<Vec<_>>();
    let forward = lfilter(tf, &ext, &scaled(ext[0]));
    let mut back: Vec<f64> = forward.iter().rev().copied().collect();
    back = lfilter(tf, &back, &scaled(back[0]));
    back.reverse();
    back[pad..pad + x.len()].to_vec()
}

/// The median of the values that are not NaN (NaN for none).
pub fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn butterworth_gain_is_half_power_at_the_cutoff_and_one_at_dc() {
        for order in 1..=4 {
            let tf = butter_lowpass(order, 4.0, 1000.0);
            let at = |f: f64| {
                let z = Complex64::from_polar(1.0, -core::f64::consts::TAU * f / 1000.0);
                let eval = |c: &[f64]| {
                    c.iter()
                        .enumerate()
                        .map(|(k, ck)| ck * z.powu(k as u32))
                        .sum::<Complex64>()
                };
                (eval(&tf.b) / eval(&tf.a)).norm()
            };
            assert!((at(0.0) - 1.0).abs() < 1e-7, "{order}: {}", at(0.0));
            assert!(
                (at(4.0) - core::f64::consts::FRAC_1_SQRT_2).abs() < 1e-7,
                "{order}"
            );
        }
    }

    #[test]
    fn filtfilt_keeps_a_constant_and_a_slow_sine_in_phase() {
        let tf = butter_lowpass(3, 4.0, 1000.0);
        let c = filtfilt(&tf, &[2.5; 5000]);
        assert!(c.iter().all(|y| (y - 2.5).abs() < 1e-9));
        let x: Vec<f64> = (0..20000)
            .map(|k| (core::f64::consts::TAU * 0.5 * k as f64 / 1000.0).sin())
            .collect();
        let y = filtfilt(&tf, &x);
        let worst = x[2000..18000]
            .iter()
            .zip(&y[2000..18000])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-3, "{worst}");
    }
}
