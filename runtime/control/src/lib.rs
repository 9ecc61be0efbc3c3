//! Allocation-free control building blocks.
//!
//! ```
//! use tonus_control::{Biquad, Pi};
//! // A 15 Hz second-order Butterworth low-pass at 1 kHz, held (no feed-through).
//! let wn = 2.0 * std::f64::consts::PI * 15.0;
//! let mut q = Biquad::zoh([0.0, 0.0, wn * wn], [1.0, 2f64.sqrt() * wn, wn * wn], 1e-3);
//! assert_eq!(q.step(1.0), 0.0); // the first output cannot see the first input
//! let mut y = 0.0;
//! for _ in 0..2000 { y = q.step(1.0); }
//! assert!((y - 1.0).abs() < 1e-9); // unit DC gain
//!
//! let mut pi = Pi::new(2.0, 10.0, 1e-3, 5.0);
//! assert!((pi.step(1.0) - 2.01).abs() < 1e-12);
//! ```

#![warn(missing_docs)]

mod biquad;
mod differentiator;
mod dob;
pub mod offline;
mod pi;
pub mod seeded;
mod shaper;
pub mod spectral;

pub use biquad::Biquad;
pub use differentiator::Differentiator;
pub use dob::{Dob, Tf2};
pub use pi::Pi;
pub use shaper::Shaper;

/// Exponential moving average: y += alpha (u - y).
#[derive(Debug, Clone, Copy)]
pub struct Ema {
    alpha: f64,
    y: f64,
    primed: bool,
}

impl Ema {
    /// An average whose time constant is `tau_s` at sample period `dt_s`.
    pub fn with_time_constant(tau_s: f64, dt_s: f64) -> Self {
        let alpha = if tau_s <= 0.0 {
            1.0
        } else {
            1.0 - (-dt_s / tau_s).exp()
        };
        Self {
            alpha,
            y: 0.0,
            primed: false,
        }
    }

    /// The smoothing factor per sample.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// Adds a sample; the first sample sets the average.
    pub fn step(&mut self, u: f64) -> f64 {
        if self.primed {
            self.y += self.alpha * (u - self.y);
        } else {
            self.y = u;
            self.primed = true;
        }
        self.y
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.primed = false;
        self.y = 0.0;
    }
}

/// exp(A) of a small square matrix by scaling and squaring of a Taylor series.
pub(crate) fn expm<const N: usize>(a: [[f64; N]; N]) -> [[f64; N]; N] {
    let norm = a
        .iter()
        .map(|row| row.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut squarings = 0;
    let mut scale = 1.0;
    while norm * scale > 0.5 {
        scale *= 0.5;
        squarings += 1;
    }
    let mut scaled = a;
    for row in scaled.iter_mut() {
        for v in row.iter_mut() {
            *v *= scale;
        }
    }
    let mut result = identity::<N>();
    let mut term = identity::<N>();
    for k in 1..=20 {
        term = matmul(term, scaled);
        for row in term.iter_mut() {
            for v in row.iter_mut() {
                *v /= k as f64;
            }
        }
        for i in 0..N {
            for j in 0..N {
                result[i][j] += term[i][j];
            }
        }
    }
    for _ in 0..squarings {
        result = matmul(result, result);
    }
    result
}

fn identity<const N: usize>() -> [[f64; N]; N] {
    let mut m = [[0.0; N]; N];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}

fn matmul<const N: usize>(a: [[f64; N]; N], b: [[f64; N]; N]) -> [[f64; N]; N] {
    let mut c = [[0.0; N]; N];
    for i in 0..N {
        for j in 0..N {
            for (k, bk) in b.iter().enumerate() {
                c[i][j] += a[i][k] * bk[j];
            }
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expm_of_rotation_is_cos_sin() {
        let w = 3.0;
        let e = expm([[0.0, w], [-w, 0.0]]);
        assert!((e[0][0] - w.cos()).abs() < 1e-12);
        assert!((e[0][1] - w.sin()).abs() < 1e-12);
    }

    #[test]
    fn ema_time_constant() {
        let mut ema = Ema::with_time_constant(0.01, 0.001);
        ema.step(0.0);
        let mut y = 0.0;
        for _ in 0..10 {
            y = ema.step(1.0);
        }
        // After one time constant: 1 - 1/e.
        assert!((y - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    }
}
