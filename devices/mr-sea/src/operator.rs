//! The person's hand on the slider.

use serde::Deserialize;
use tonus_config::{ConfigError, Key, NonNegative, Positive, Source};
use tonus_control::seeded::{hash, unit};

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
    /// Size of the impact-like pushes (their peak speed is π size / width).
    #[serde(default = "d_impulse_m")]
    pub impulse_m: Positive,
    /// Duration of one push.
    #[serde(default = "d_impulse_s")]
    pub impulse_width_s: Positive,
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
fn d_impulse_m() -> Positive {
    // Assumed: a quick 2.5 mm jab, 0.1 m/s at its fastest.
    Positive::literal(0.0025)
}
fn d_impulse_s() -> Positive {
    Positive::literal(0.08)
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
    /// Impulse size, m.
    pub impulse: f64,
    /// Impulse width, s.
    pub impulse_width: f64,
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
                return Err(session.error_at(
                    &p,
                    format!("unknown operator {:?} for the MR-SEA; use \"hand\"", k.kind),
                ));
            }
        };
        let spec: HandSpec = match text {
            Some(()) => session
                .deserialize_at(at)?
                .ok_or_else(|| session.error_at(at, "missing operator"))?,
            None => Source::from_text(
                "<default>",
                "kind = \"hand\"\npattern = \"rest\"\nduration_s = 5\n",
            )
            .deserialize()?,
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
            impulse: spec.impulse_m.get(),
            impulse_width: spec.impulse_width_s.get(),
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
        let tau = if cycle < half {
            cycle
        } else {
            period_s - cycle
        };
        let f = self.f_min * (k * tau / half).exp();
        // Phase integral of the up-sweep, mirrored for the down-sweep.
        let up = |tt: f64| self.f_min * half / k * ((k * tt / half).exp() - 1.0);
        let phase_up = up(half);
        let cycles = (t / period_s).floor();
        let phase = 2.0
            * core::f64::consts::PI
            * (cycles * 2.0 * phase_up
                + if cycle < half {
                    up(cycle)
                } else {
                    2.0 * phase_up - up(period_s - cycle)
                });
        let amp = self
            .amplitude
            .min(self.peak_speed / (2.0 * core::f64::consts::PI * f));
        (
            amp * phase.sin(),
            amp * 2.0 * core::f64::consts::PI * f * phase.cos(),
        )
    }

    /// Impact-like displacements: quick moves to a new place, held until the
    /// next. In each slot of 0.3 s (or four widths) the hand moves once, at a
    /// pseudo-random time, over a pseudo-random width (0.6-1.0 of the nominal,
    /// so that the moves fill each other's spectral nulls), to a pseudo-random
    /// place within ± `impulse` of the start; its peak speed is π Δ / (2 width)
    /// for a move of Δ. Before `until_s` ends the hand is back at the start.
    fn impulses(&self, t: f64, until_s: f64) -> (f64, f64) {
        let slot = (4.0 * self.impulse_width).max(0.3);
        let n = (t / slot).floor() as u64;
        let level = |n: u64| {
            if (n + 1) as f64 * slot > until_s {
                0.0
            } else {
                self.impulse * (2.0 * unit(hash(n).rotate_left(21)) - 1.0)
            }
        };
        let from = if n == 0 { 0.0 } else { level(n - 1) };
        let to = level(n);
        let h = hash(n);
        let width = self.impulse_width * (0.6 + 0.4 * unit(h.rotate_left(42)));
        let start = n as f64 * slot + unit(h) * (slot - width);
        let local = t - start;
        if local < 0.0 {
            return (from, 0.0);
        }
        if local > width {
            return (to, 0.0);
        }
        let w = core::f64::consts::PI / width;
        let d = to - from;
        (
            from + d * 0.5 * (1.0 - (w * local).cos()),
            d * 0.5 * w * (w * local).sin(),
        )
    }

    /// Back and forth over ± the amplitude at the peak speed, reversing
    /// smoothly (a half-cosine of speed over `REVERSE_S`).
    fn constant_speed(&self, t: f64) -> (f64, f64) {
        const REVERSE_S: f64 = 0.15;
        let (a, v) = (self.amplitude, self.peak_speed);
        // A reversal covers v·REVERSE_S/π on each side of its turning point.
        let turn = v * REVERSE_S / core::f64::consts::PI;
        let cruise_s = (2.0 * (a - turn)).max(0.0) / v;
        let half = cruise_s + REVERSE_S;
        // Start in the middle of a cruise, where the slider is.
        let cycle = (t + 0.5 * cruise_s) % (2.0 * half);
        let (c, dir) = if cycle < half {
            (cycle, 1.0)
        } else {
            (cycle - half, -1.0)
        };
        // Each half: cruise from -a+turn to a-turn, then reverse.
        let (x, xv) = if c < cruise_s {
            (-(a - turn) + v * c, v)
        } else {
            let u = (c - cruise_s) / REVERSE_S * core::f64::consts::PI;
            ((a - turn) + turn * u.sin(), v * u.cos())
        };
        (dir * x, dir * xv)
    }

    /// Where the hand wants the slider, relative to where it started, and how fast.
    pub fn reference(&self, t: f64) -> (f64, f64) {
        match self.pattern {
            Pattern::Rest | Pattern::StepRelease => (0.0, 0.0),
            Pattern::Sines => self.sines(t, 20.0),
            Pattern::Impulses => self.impulses(t, f64::INFINITY),
            Pattern::Mixed => {
                // 8 s of sines (tapered in and out over 0.5 s), 4 s of
                // impact-like moves, repeated.
                let c = t % 12.0;
                if c < 8.0 {
                    let (x, v) = self.sines(c, 8.0);
                    let (w, dw) = taper(c, 8.0, 0.5);
                    (x * w, v * w + x * dw)
                } else {
                    self.impulses(c - 8.0, 4.0)
                }
            }
            Pattern::ConstantSpeed => self.constant_speed(t),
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
                // A pressing hand is a force with the hand's own damping.
                if t < self.release_s {
                    self.force - self.damping * v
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

/// A raised-cosine taper over `edge_s` at both ends of [0, `length_s`]:
/// (weight, its rate).
fn taper(t: f64, length_s: f64, edge_s: f64) -> (f64, f64) {
    let w = core::f64::consts::PI / edge_s;
    let u = if t < edge_s {
        t
    } else if t > length_s - edge_s {
        length_s - t
    } else {
        return (1.0, 0.0);
    };
    let sign = if t < edge_s { 1.0 } else { -1.0 };
    (0.5 * (1.0 - (w * u).cos()), sign * 0.5 * w * (w * u).sin())
}
