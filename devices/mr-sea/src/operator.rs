//! The person's hand on the slider.

use serde::Deserialize;
use tonus_config::{ConfigError, Key, NonNegative, Positive, Source};

/// What the hand does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pattern {
    /// Holds still.
    Rest,
    /// Roughly sinusoidal motion, 0.5 to 3 Hz, up to the peak speed.
    Sines,
    /// Impulse-like pushes.
    Impulses,
    /// Sines and impulses alternating (the paper's stiffness experiment).
    Mixed,
    /// Back and forth at a constant speed (backdrive force).
    ConstantSpeed,
    /// A constant force, then released at once (the most destabilizing case).
    StepRelease,
}

/// `[trainer.operator]` with `kind = "hand"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandSpec {
    /// `"hand"`.
    pub kind: String,
    /// What the hand does.
    pub pattern: Pattern,
    /// How long.
    pub duration_s: Positive,
    /// Stiffness of the hand and arm holding the slider.
    #[serde(default = "d_k")]
    pub stiffness_n_per_m: Positive,
    /// Damping of the hand.
    #[serde(default = "d_b")]
    pub damping_ns_per_m: NonNegative,
    /// Mass of the hand moving with the slider.
    #[serde(default = "d_m")]
    pub mass_kg: NonNegative,
    /// Peak speed of the motion.
    #[serde(default = "d_v")]
    pub peak_speed_m_s: Positive,
    /// Largest displacement from the start.
    #[serde(default = "d_a")]
    pub amplitude_m: Positive,
    /// Lowest frequency of the sines.
    #[serde(default = "d_f0")]
    pub f_min_hz: Positive,
    /// Highest frequency of the sines.
    #[serde(default = "d_f1")]
    pub f_max_hz: Positive,
    /// Force of the step before the release.
    #[serde(default = "d_force")]
    pub force_n: Positive,
    /// When the step force is released.
    #[serde(default = "d_release")]
    pub release_s: Positive,
}

fn d_k() -> Positive {
    // A hand pinching a slider: a few hundred N/m (assumed).
    Positive::literal(600.0)
}
fn d_b() -> NonNegative {
    NonNegative::literal(6.0)
}
fn d_m() -> NonNegative {
    NonNegative::literal(0.15)
}
fn d_v() -> Positive {
    Positive::literal(0.08)
}
fn d_a() -> Positive {
    Positive::literal(0.012)
}
fn d_f0() -> Positive {
    Positive::literal(0.5)
}
fn d_f1() -> Positive {
    Positive::literal(3.0)
}
fn d_force() -> Positive {
    Positive::literal(10.0)
}
fn d_release() -> Positive {
    Positive::literal(1.0)
}

#[derive(Deserialize)]
struct KindOnly {
    kind: String,
}

/// The hand, SI.
#[derive(Debug, Clone)]
pub struct Hand {
    /// Pattern.
    pub pattern: Pattern,
    /// Duration, s.
    pub duration_s: f64,
    /// N/m.
    pub stiffness: f64,
    /// N·s/m.
    pub damping: f64,
    /// kg.
    pub mass: f64,
    /// m/s.
    pub peak_speed: f64,
    /// m.
    pub amplitude: f64,
    /// Hz.
    pub f_min: f64,
    /// Hz.
    pub f_max: f64,
    /// N.
    pub force: f64,
    /// s.
    pub release_s: f64,
}

impl Hand {
    /// Reads `[trainer.operator]` at `at`; absent: a resting hand for 5 s.
    pub fn load(session: &Source, at: &[Key]) -> Result<Self, ConfigError> {
        let text = match session.deserialize_at::<KindOnly>(at)? {
            None => None,
            Some(k) if k.kind == "hand" => Some(()),
            Some(k) => {
                let mut p = at.to_vec();
                p.push("kind".into());
                return Err(session.error_at(&p, format!("unknown operator {:?} for the MR-SEA; use \"hand\"", k.kind)));
            }
        };
        let spec: HandSpec = match text {
            Some(()) => session.deserialize_at(at)?.ok_or_else(|| session.error_at(at, "missing operator"))?,
            None => Source::from_text("<default>", "kind = \"hand\"\npattern = \"rest\"\nduration_s = 5\n").deserialize()?,
        };
        if spec.f_min_hz.get() >= spec.f_max_hz.get() {
            let mut p = at.to_vec();
            p.push("f_min_hz".into());
            return Err(session.error_at(&p, "f_min_hz must be below f_max_hz"));
        }
        Ok(Self {
            pattern: spec.pattern,
            duration_s: spec.duration_s.get(),
            stiffness: spec.stiffness_n_per_m.get(),
            damping: spec.damping_ns_per_m.get(),
            mass: spec.mass_kg.get(),
            peak_speed: spec.peak_speed_m_s.get(),
            amplitude: spec.amplitude_m.get(),
            f_min: spec.f_min_hz.get(),
            f_max: spec.f_max_hz.get(),
            force: spec.force_n.get(),
            release_s: spec.release_s.get(),
        })
    }

    /// The sines: a logarithmic sweep from f_min to f_max and back, each
    /// frequency at the amplitude the peak speed allows. (position, velocity).
    fn sines(&self, t: f64, period_s: f64) -> (f64, f64) {
        // Phase of a sweep f(t) = f0 (f1/f0)^(τ/T) on a triangle τ over the period.
        let k = (self.f_max / self.f_min).ln();
        let half = period_s / 2.0;
        let cycle = t % period_s;
        let tau = if cycle < half { cycle } else { period_s - cycle };
        let f = self.f_min * (k * tau / half).exp();
        // Phase integral of the up-sweep, mirrored for the down-sweep.
        let up = |tt: f64| self.f_min * half / k * ((k * tt / half).exp() - 1.0);
        let phase_up = up(half);
        let cycles = (t / period_s).floor();
        let phase = 2.0 * core::f64::consts::PI
            * (cycles * 2.0 * phase_up + if cycle < half { up(cycle) } else { 2.0 * phase_up - up(period_s - cycle) });
        let amp = self.amplitude.min(self.peak_speed / (2.0 * core::f64::consts::PI * f));
        (amp * phase.sin(), amp * 2.0 * core::f64::consts::PI * f * phase.cos())
    }

    /// Impulse-like pushes: 40 ms raised-cosine displacements every 0.5 s,
    /// alternating in direction.
    fn impulses(&self, t: f64) -> (f64, f64) {
        let every = 0.5;
        let width = 0.04;
        let n = (t / every).floor();
        let local = t - n * every;
        if local > width {
            return (0.0, 0.0);
        }
        let sign = if (n as i64) % 2 == 0 { 1.0 } else { -1.0 };
        let a = 0.25 * self.amplitude * sign;
        let w = 2.0 * core::f64::consts::PI / width;
        (a * 0.5 * (1.0 - (w * local).cos()), a * 0.5 * w * (w * local).sin())
    }

    /// Where the hand wants the slider, relative to where it started, and how fast.
    pub fn reference(&self, t: f64) -> (f64, f64) {
        match self.pattern {
            Pattern::Rest | Pattern::StepRelease => (0.0, 0.0),
            Pattern::Sines => self.sines(t, 20.0),
            Pattern::Impulses => self.impulses(t),
            Pattern::Mixed => {
                // 8 s of sines, 4 s of impulses, repeated.
                let c = t % 12.0;
                if c < 8.0 { self.sines(c, 8.0) } else { self.impulses(c - 8.0) }
            }
            Pattern::ConstantSpeed => {
                // A triangle at the peak speed over ± the amplitude.
                let a = self.amplitude;
                let period = 4.0 * a / self.peak_speed;
                let c = (t + period / 4.0) % period;
                if c < period / 2.0 {
                    (-a + self.peak_speed * c, self.peak_speed)
                } else {
                    (a - self.peak_speed * (c - period / 2.0), -self.peak_speed)
                }
            }
        }
    }

    /// Is the hand still on the slider at `t`?
    pub fn attached(&self, t: f64) -> bool {
        !(self.pattern == Pattern::StepRelease && t >= self.release_s)
    }

    /// Force of the hand on the slider at `t` for slider position `x` (from its
    /// start) and velocity `v`.
    pub fn force(&self, t: f64, x: f64, v: f64) -> f64 {
        match self.pattern {
            Pattern::StepRelease => {
                if t < self.release_s {
                    self.force
                } else {
                    0.0
                }
            }
            _ => {
                let (r, rv) = self.reference(t);
                self.stiffness * (r - x) + self.damping * (rv - v)
            }
        }
    }
}
