//! Welch's method: averaged, windowed periodograms for spectra, cross-spectra,
//! transfer functions and coherence (as scipy.signal.welch / csd / coherence
//! with a Hann window, 50 % overlap, mean detrending and one-sided density
//! scaling). For benchmarks, not loops.

use rustfft::FftPlanner;
/// The complex type of the spectra.
pub use rustfft::num_complex::Complex64;

/// Welch estimates of one input/output pair.
#[derive(Debug, Clone)]
pub struct Welch {
    /// Frequencies, Hz.
    pub freqs_hz: Vec<f64>,
    /// P_xx, one-sided power spectral density of the input.
    pub pxx: Vec<f64>,
    /// P_yy.
    pub pyy: Vec<f64>,
    /// P_xy, cross spectral density (conj(X) Y, as scipy's csd(x, y)).
    pub pxy: Vec<Complex64>,
}

impl Welch {
    /// Estimates from `x` and `y` sampled at `fs` Hz with segments of `nperseg`.
    pub fn new(x: &[f64], y: &[f64], fs: f64, nperseg: usize) -> Self {
        let n = x.len().min(y.len());
        let nperseg = nperseg.min(n).max(2);
        let step = nperseg / 2;
        let window: Vec<f64> = (0..nperseg)
            .map(|i| 0.5 - 0.5 * (2.0 * core::f64::consts::PI * i as f64 / nperseg as f64).cos())
            .collect();
        let scale = 1.0 / (fs * window.iter().map(|w| w * w).sum::<f64>());
        let bins = nperseg / 2 + 1;
        let mut pxx = vec![0.0; bins];
        let mut pyy = vec![0.0; bins];
        let mut pxy = vec![Complex64::new(0.0, 0.0); bins];
        let fft = FftPlanner::new().plan_fft_forward(nperseg);
        let mut segments = 0usize;
        let mut start = 0;
        let mut bx = vec![Complex64::new(0.0, 0.0); nperseg];
        let mut by = vec![Complex64::new(0.0, 0.0); nperseg];
        while start + nperseg <= n {
            let mx = x[start..start + nperseg].iter().sum::<f64>() / nperseg as f64;
            let my = y[start..start + nperseg].iter().sum::<f64>() / nperseg as f64;
            for i in 0..nperseg {
                bx[i] = Complex64::new((x[start + i] - mx) * window[i], 0.0);
                by[i] = Complex64::new((y[start + i] - my) * window[i], 0.0);
            }
            fft.process(&mut bx);
            fft.process(&mut by);
            for k in 0..bins {
                pxx[k] += bx[k].norm_sqr();
                pyy[k] += by[k].norm_sqr();
                pxy[k] += bx[k].conj() * by[k];
            }
            segments += 1;
            start += step;
        }
        let segments = segments.max(1) as f64;
        for k in 0..bins {
            // One-sided: double every bin but DC and (for even lengths) Nyquist.
            let one_sided = if k == 0 || (nperseg.is_multiple_of(2) && k == bins - 1) {
                1.0
            } else {
                2.0
            };
            let f = scale * one_sided / segments;
            pxx[k] *= f;
            pyy[k] *= f;
            pxy[k] *= f;
        }
        Self {
            freqs_hz: (0..bins).map(|k| k as f64 * fs / nperseg as f64).collect(),
            pxx,
            pyy,
            pxy,
        }
    }

    /// The transfer function estimate H = P_xy / P_xx.
    pub fn transfer(&self) -> Vec<Complex64> {
        self.pxy
            .iter()
            .zip(&self.pxx)
            .map(|(c, p)| c / p.max(f64::MIN_POSITIVE))
            .collect()
    }

    /// Magnitude-squared coherence |P_xy|² / (P_xx P_yy).
    pub fn coherence(&self) -> Vec<f64> {
        self.pxy
            .iter()
            .zip(self.pxx.iter().zip(&self.pyy))
            .map(|(c, (a, b))| c.norm_sqr() / (a * b).max(f64::MIN_POSITIVE))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pure_gain_and_a_sine_power() {
        let fs = 1000.0;
        let x: Vec<f64> = (0..8192)
            .map(|k| (2.0 * core::f64::consts::PI * 50.0 * k as f64 / fs).sin())
            .collect();
        let y: Vec<f64> = x.iter().map(|v| 3.0 * v).collect();
        let w = Welch::new(&x, &y, fs, 1000);
        let h = w.transfer();
        let k50 = 50;
        assert!((w.freqs_hz[k50] - 50.0).abs() < 1e-12);
        assert!((h[k50].re - 3.0).abs() < 1e-9 && h[k50].im.abs() < 1e-9);
        assert!((w.coherence()[k50] - 1.0).abs() < 1e-9);
        // Parseval: the density integrates to the variance, 1/2 for a unit sine.
        let power: f64 = w.pxx.iter().sum::<f64>() * fs / 1000.0;
        assert!((power - 0.5).abs() < 0.01, "{power}");
    }
}
