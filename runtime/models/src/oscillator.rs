//! The adaptive phase oscillator of eqs. (1)-(6) of the elbow-assistance
//! paper: it locks onto a joint angle and learns its
//! frequency ω, offset α₀ and amplitude α₁, and estimates the angle and its
//! first two derivatives from them.

/// The adaptive phase oscillator of eqs. (1)-(6).
#[derive(Debug, Clone, Copy)]
pub struct Oscillator {
    /// Phase φ, rad.
    pub phase: f64,
    /// Learned frequency ω, rad/s.
    pub omega: f64,
    /// Learned offset α₀, rad.
    pub offset: f64,
    /// Learned amplitude α₁, rad.
    pub amplitude: f64,
    /// Learning parameter ν.
    pub nu: f64,
    /// Integrator gain η.
    pub eta: f64,
}

impl Oscillator {
    /// At rest, starting from frequency `omega0` rad/s.
    pub fn new(omega0: f64, nu: f64, eta: f64) -> Self {
        Self {
            phase: 0.0,
            omega: omega0,
            offset: 0.0,
            amplitude: 0.0,
            nu,
            eta,
        }
    }

    /// Advances by `dt_s` in `substeps` Euler steps with the angle `theta` held.
    pub fn step(&mut self, theta: f64, dt_s: f64, substeps: u32) {
        let h = dt_s / substeps.max(1) as f64;
        for _ in 0..substeps.max(1) {
            let f = theta - (self.offset + self.amplitude * self.phase.sin());
            let (s, c) = self.phase.sin_cos();
            self.phase += h * (self.omega + self.nu * f * c);
            self.omega += h * self.nu * f * c;
            self.offset += h * self.eta * f;
            self.amplitude += h * self.eta * f * s;
        }
        self.phase %= core::f64::consts::TAU;
    }

    /// (θ̂, θ̂', θ̂''): eqs. (3), (5), (6).
    pub fn estimates(&self) -> (f64, f64, f64) {
        let (s, c) = self.phase.sin_cos();
        let w = self.omega;
        (
            self.offset + self.amplitude * s,
            self.amplitude * w * c,
            -self.amplitude * w * w * s,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The oscillator on a sampled sinusoid at the paper's 15 ms rate.
    fn lock(
        freq_hz: f64,
        amp: f64,
        offset: f64,
        dt: f64,
        substeps: u32,
        seconds: f64,
    ) -> Oscillator {
        let mut o = Oscillator::new(core::f64::consts::TAU * 0.7, 20.0, 5.0);
        let w = core::f64::consts::TAU * freq_hz;
        for k in 0..(seconds / dt) as usize {
            o.step(offset + amp * (w * k as f64 * dt).sin(), dt, substeps);
        }
        o
    }

    #[test]
    fn the_oscillator_learns_frequency_amplitude_and_offset() {
        for f in [0.6, 0.95, 1.3] {
            let o = lock(f, 0.4, 0.05, 0.015, 15, 60.0);
            let w = core::f64::consts::TAU * f;
            assert!(
                (o.omega / w - 1.0).abs() < 0.01,
                "{f} Hz: ω {} against {w}",
                o.omega
            );
            assert!((o.amplitude.abs() - 0.4).abs() < 0.02, "{o:?}");
            assert!((o.offset - 0.05).abs() < 0.01, "{o:?}");
        }
    }

    #[test]
    fn its_estimates_follow_the_signal_and_its_derivatives() {
        let (f, a, dt) = (0.95, 0.4, 0.015);
        let w = core::f64::consts::TAU * f;
        let mut o = Oscillator::new(core::f64::consts::TAU * 0.7, 20.0, 5.0);
        let mut worst = [0.0f64; 3];
        for k in 0..(60.0 / dt) as usize {
            let t = k as f64 * dt;
            o.step(a * (w * t).sin(), dt, 15);
            if t > 40.0 {
                // The oscillator's output is the signal at the end of the step.
                let t = t + dt;
                let (th, thd, thdd) = o.estimates();
                let truth = [
                    a * (w * t).sin(),
                    a * w * (w * t).cos(),
                    -a * w * w * (w * t).sin(),
                ];
                for (i, (e, x)) in [th, thd, thdd].iter().zip(truth).enumerate() {
                    worst[i] = worst[i].max((e - x).abs() / (a * w.powi(i as i32)));
                }
            }
        }
        assert!(worst.iter().all(|e| *e < 0.1), "relative errors {worst:?}");
    }
}
