//! A reference a plant can follow: the target tracked as fast as a bounded
//! second derivative allows.

/// Follows a target signal with |r''| ≤ `acceleration_max` and
/// |r'| ≤ `rate_max`: a step becomes the time-optimal bang-bang transition
/// (full acceleration, then full braking, no overshoot), and a smooth target
/// within the bounds is followed with its own rate fed forward, so with no
/// lag once the transient is over. Near the target the braking curve is cut
/// to a linear approach with time constant 1 / `approach_hz`·2π, which keeps
/// the sampled bang-bang from chattering.
///
/// A feedforward that inverts a plant needs the reference's first and second
/// derivatives. Taken from an ideal step they are impulses the drive cannot
/// give; clipped by the drive, their second half (the braking) survives
/// the first, and the inversion drives the wrong way.
#[derive(Debug, Clone, Copy)]
pub struct Shaper {
    acceleration_max: f64,
    rate_max: f64,
    approach: f64,
    dt: f64,
    r: f64,
    rate: f64,
    last: Option<f64>,
}

impl Shaper {
    /// A shaper with the given bounds at period `dt_s`.
    pub fn new(acceleration_max: f64, rate_max: f64, approach_hz: f64, dt_s: f64) -> Self {
        Self {
            acceleration_max: acceleration_max.abs(),
            rate_max: rate_max.abs(),
            approach: 2.0 * core::f64::consts::PI * approach_hz,
            dt: dt_s,
            r: 0.0,
            rate: 0.0,
            last: None,
        }
    }

    /// Adds a target sample; returns (reference, its rate, its second
    /// derivative over the coming period).
    pub fn step(&mut self, target: f64) -> (f64, f64, f64) {
        let last = *self.last.get_or_insert_with(|| {
            self.r = target;
            target
        });
        let target_rate = (target - last) / self.dt;
        self.last = Some(target);
        let (r, rate) = (self.r, self.rate);
        let x = target - r;
        // The braking curve of the sampled system: at rate v it stops within
        // v² / 2R + v dt / 2, so the largest rate that can still stop at x is
        // the positive root of that.
        let half = 0.5 * self.acceleration_max * self.dt;
        let braking = ((2.0 * self.acceleration_max * x.abs()) + half * half).sqrt() - half;
        let wanted = target_rate + x.signum() * braking.min(self.approach * x.abs());
        let wanted = wanted.clamp(-self.rate_max, self.rate_max);
        let step_max = self.acceleration_max * self.dt;
        let next_rate = rate + (wanted - rate).clamp(-step_max, step_max);
        self.rate = next_rate;
        self.r = r + 0.5 * (rate + next_rate) * self.dt;
        (r, rate, (next_rate - rate) / self.dt)
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.last = None;
        self.rate = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A step of A under |r''| ≤ R: the time-optimal transition takes
    /// 2 sqrt(A / R) and never overshoots.
    #[test]
    fn a_step_is_the_bang_bang_transition() {
        let (a, rmax, dt) = (6.0, 6000.0, 1e-4);
        let mut s = Shaper::new(rmax, 1e9, 200.0, dt);
        s.step(0.0);
        let optimal = 2.0 * (a / rmax).sqrt();
        let mut reached = None;
        let mut peak: f64 = 0.0;
        for k in 1..20000 {
            let (r, _, acc) = s.step(a);
            assert!(acc.abs() <= rmax * (1.0 + 1e-9), "acceleration {acc}");
            peak = peak.max(r);
            if reached.is_none() && r > 0.99 * a {
                reached = Some(k as f64 * dt);
            }
        }
        let t = reached.expect("never reached the step");
        // 99 % of the way: the bang-bang reaches it at 2 sqrt(A/R) (1 − sqrt(0.005)).
        let t99 = optimal * (1.0 - 0.005f64.sqrt());
        assert!((t - t99).abs() < 0.1 * optimal, "{t} s vs {t99} s");
        assert!(peak < a * 1.002, "overshoot to {peak}");
    }

    /// Inside the bounds a ramp is followed with no lag.
    #[test]
    fn a_ramp_is_followed_without_lag() {
        let dt = 1e-3;
        let mut s = Shaper::new(1e4, 1e3, 40.0, dt);
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            let t = k as f64 * dt;
            let (r, rate, _) = s.step(5.0 * t);
            if t > 0.5 {
                worst = worst.max((r - 5.0 * t).abs()).max((rate - 5.0).abs() * dt);
            }
        }
        assert!(worst < 1e-6, "lag {worst}");
    }
}
