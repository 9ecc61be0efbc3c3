//! The simulated person at the trainer: a clinician's arm that performs passive
//! stretches, or a fixture that blocks the output.

use serde::Deserialize;
use tonus_config::{ConfigError, Finite, Key, NonNegative, Positive, Source, sig6};

/// `[trainer.operator]` with `kind = "examiner"`: a clinician performing
/// passive stretches. The hand holds the forearm through the arm's impedance
/// (stiffness, damping) and its own inertia, and tracks a minimum-jerk
/// movement from `start_deg` to `end_deg` and back.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExaminerSpec {
    /// `"examiner"`.
    pub kind: String,
    /// Where each stretch starts (the flexed end).
    #[serde(default = "d_start")]
    pub start_deg: Finite,
    /// Where each stretch ends (the extended end).
    #[serde(default = "d_end")]
    pub end_deg: Finite,
    /// Duration of the stretch (extension).
    #[serde(default = "d_stretch")]
    pub stretch_time_s: Positive,
    /// Duration of the way back (flexion); default: as the stretch.
    pub return_time_s: Option<Positive>,
    /// Pause at each end.
    #[serde(default = "d_hold")]
    pub hold_s: NonNegative,
    /// Rest before the first stretch.
    #[serde(default = "d_rest")]
    pub rest_s: NonNegative,
    /// How many stretch-and-return cycles.
    #[serde(default = "d_reps")]
    pub repetitions: u32,
    /// Stiffness of the examiner's arm at the trainer's elbow axis.
    #[serde(default = "d_k")]
    pub stiffness_nm_per_rad: Positive,
    /// Damping of the examiner's arm.
    #[serde(default = "d_b")]
    pub damping_nms_per_rad: NonNegative,
    /// Inertia of the examiner's hand and forearm, moving with the trainer's forearm.
    #[serde(default = "d_i")]
    pub hand_inertia_kgm2: NonNegative,
}

fn d_start() -> Finite {
    Finite::literal(45.0)
}
fn d_end() -> Finite {
    Finite::literal(150.0)
}
fn d_stretch() -> Positive {
    Positive::literal(1.0)
}
fn d_hold() -> NonNegative {
    NonNegative::literal(0.5)
}
fn d_rest() -> NonNegative {
    NonNegative::literal(0.5)
}
fn d_reps() -> u32 {
    2
}
// A clinician's grip at ~0.25 m from the elbow with an end-point stiffness of
// ~650 N/m gives ~40 N·m/rad; damping ratio ~0.6 with the combined inertia.
fn d_k() -> Positive {
    Positive::literal(40.0)
}
fn d_b() -> NonNegative {
    NonNegative::literal(2.0)
}
fn d_i() -> NonNegative {
    NonNegative::literal(0.02)
}

/// `[trainer.operator]` with `kind = "blocked"`: the forearm clamped at an angle
/// (the identification set-up of eq. 13).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockedSpec {
    /// `"blocked"`.
    pub kind: String,
    /// Where the forearm is clamped.
    pub angle_deg: Finite,
    /// How long to hold it.
    #[serde(default = "d_blocked_duration")]
    pub duration_s: Positive,
}

fn d_blocked_duration() -> Positive {
    Positive::literal(5.0)
}

#[derive(Deserialize)]
struct KindOnly {
    kind: String,
}

/// A validated operator.
#[derive(Debug, Clone)]
pub enum Operator {
    /// A clinician stretching the arm.
    Examiner(Examiner),
    /// A clamp.
    Blocked {
        /// Clamp angle, rad.
        angle_rad: f64,
        /// Hold time, s.
        duration_s: f64,
    },
}

impl Operator {
    /// Reads `[trainer.operator]` at `at` in `session`; absent means the default examiner.
    pub fn load(session: &Source, at: &[Key], rom_deg: (f64, f64)) -> Result<Self, ConfigError> {
        let Some(kind) = session.deserialize_at::<KindOnly>(at)? else {
            let spec: ExaminerSpec =
                tonus_config::Source::from_text("<default>", "kind = \"examiner\"\n")
                    .deserialize()?;
            return Ok(Operator::Examiner(Examiner::new(&spec)));
        };
        let key = |k: &str| {
            let mut p = at.to_vec();
            p.push(k.into());
            p
        };
        match kind.kind.as_str() {
            "examiner" => {
                let spec: ExaminerSpec = session.deserialize_at(at)?.ok_or_else(|| {
                    session.error_at(at, "missing operator table")
                })?;
                let (lo, hi) = (spec.start_deg.get(), spec.end_deg.get());
                if lo >= hi {
                    return Err(session.error_at(
                        &key("start_deg"),
                        format!(
                            "start_deg ({}) must be below end_deg ({})",
                            sig6(lo),
                            sig6(hi)
                        ),
                    ));
                }
                if lo < rom_deg.0 - 10.0 || hi > rom_deg.1 + 10.0 {
                    return Err(session.error_at(
                        &key("end_deg"),
                        format!(
                            "the stretch {}..{} deg reaches more than 10 deg past the \
                             trainer's range of motion {}..{} deg",
                            sig6(lo),
                            sig6(hi),
                            sig6(rom_deg.0),
                            sig6(rom_deg.1)
                        ),
                    ));
                }
                if spec.repetitions == 0 {
                    return Err(session.error_at(&key("repetitions"), "must be at least 1"));
                }
                Ok(Operator::Examiner(Examiner::new(&spec)))
            }
            "blocked" => {
                let spec: BlockedSpec = session
                    .deserialize_at(at)?
                    .ok_or_else(|| session.error_at(at, "missing operator table"))?;
                Ok(Operator::Blocked {
                    angle_rad: spec.angle_deg.get().to_radians(),
                    duration_s: spec.duration_s.get(),
                })
            }
            other => Err(session.error_at(
                &key("kind"),
                format!("unknown operator {other:?} for the elbow trainer; use \"examiner\" or \"blocked\""),
            )),
        }
    }

    /// How long the operator's movements last.
    pub fn duration_s(&self) -> f64 {
        match self {
            Operator::Examiner(e) => e.duration_s(),
            Operator::Blocked { duration_s, .. } => *duration_s,
        }
    }

    /// Where the forearm starts, rad.
    pub fn start_rad(&self) -> f64 {
        match self {
            Operator::Examiner(e) => e.start,
            Operator::Blocked { angle_rad, .. } => *angle_rad,
        }
    }
}

/// The examiner's movement and arm impedance, SI.
#[derive(Debug, Clone)]
pub struct Examiner {
    /// Start of each stretch, rad.
    pub start: f64,
    /// End of each stretch, rad.
    pub end: f64,
    /// Stretch duration, s.
    pub stretch_s: f64,
    /// Return duration, s.
    pub return_s: f64,
    /// Pause at each end, s.
    pub hold_s: f64,
    /// Initial rest, s.
    pub rest_s: f64,
    /// Repetitions.
    pub repetitions: u32,
    /// Arm stiffness, N·m/rad.
    pub stiffness: f64,
    /// Arm damping, N·m·s/rad.
    pub damping: f64,
    /// Hand inertia, kg·m².
    pub hand_inertia: f64,
}

/// Minimum-jerk profile on [0, 1]: position, velocity and acceleration factors.
fn min_jerk(s: f64) -> (f64, f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let s2 = s * s;
    let s3 = s2 * s;
    (
        10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2,
        30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2,
        60.0 * s - 180.0 * s2 + 120.0 * s3,
    )
}

impl Examiner {
    /// From a validated spec.
    pub fn new(spec: &ExaminerSpec) -> Self {
        Self {
            start: spec.start_deg.get().to_radians(),
            end: spec.end_deg.get().to_radians(),
            stretch_s: spec.stretch_time_s.get(),
            return_s: spec
                .return_time_s
                .map_or(spec.stretch_time_s.get(), |r| r.get()),
            hold_s: spec.hold_s.get(),
            rest_s: spec.rest_s.get(),
            repetitions: spec.repetitions,
            stiffness: spec.stiffness_nm_per_rad.get(),
            damping: spec.damping_nms_per_rad.get(),
            hand_inertia: spec.hand_inertia_kgm2.get(),
        }
    }

    /// One stretch-and-return cycle, s.
    pub fn cycle_s(&self) -> f64 {
        self.stretch_s + self.return_s + 2.0 * self.hold_s
    }

    /// All movements, plus a final rest as long as the first.
    pub fn duration_s(&self) -> f64 {
        2.0 * self.rest_s + self.repetitions as f64 * self.cycle_s()
    }

    /// Time `t` (>= 0) into its stretch-and-return cycle, s: `t % cycle_s`,
    /// which is exact, so `t` itself within the first cycle (the remainder
    /// costs a software division the simulation does 9 times per period).
    fn within_cycle(&self, t: f64) -> f64 {
        let cycle = self.cycle_s();
        if t < cycle { t } else { t % cycle }
    }

    /// The phase at time `t`: `Some(true)` during a stretch (extension),
    /// `Some(false)` during a return (flexion), `None` at rest or holding.
    pub fn moving(&self, t: f64) -> Option<bool> {
        let t = t - self.rest_s;
        if t < 0.0 || t >= self.repetitions as f64 * self.cycle_s() {
            return None;
        }
        let c = self.within_cycle(t);
        if c < self.stretch_s {
            Some(true)
        } else if c >= self.stretch_s + self.hold_s
            && c < self.stretch_s + self.hold_s + self.return_s
        {
            Some(false)
        } else {
            None
        }
    }

    /// The hand's intended angle, velocity and acceleration at time `t`.
    pub fn reference(&self, t: f64) -> (f64, f64, f64) {
        let t = t - self.rest_s;
        let span = self.end - self.start;
        if t <= 0.0 || t >= self.repetitions as f64 * self.cycle_s() {
            return (self.start, 0.0, 0.0);
        }
        let c = self.within_cycle(t);
        let (from, sign, s, dur) = if c < self.stretch_s {
            (self.start, 1.0, c / self.stretch_s, self.stretch_s)
        } else if c < self.stretch_s + self.hold_s {
            return (self.end, 0.0, 0.0);
        } else if c < self.stretch_s + self.hold_s + self.return_s {
            let r = c - self.stretch_s - self.hold_s;
            (self.end, -1.0, r / self.return_s, self.return_s)
        } else {
            return (self.start, 0.0, 0.0);
        };
        let (p, v, a) = min_jerk(s);
        (
            from + sign * span * p,
            sign * span * v / dur,
            sign * span * a / (dur * dur),
        )
    }

    /// Torque the examiner's arm applies (before its hand's inertia) toward
    /// the reference angle and velocity of [`Examiner::reference`], N·m.
    pub fn arm_torque(&self, (r, rv): (f64, f64), angle: f64, velocity: f64) -> f64 {
        self.stiffness * (r - angle) + self.damping * (rv - velocity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn default_examiner() -> Examiner {
        let spec: ExaminerSpec = Source::from_text("t", "kind = \"examiner\"\n")
            .deserialize()
            .unwrap();
        Examiner::new(&spec)
    }

    #[test]
    fn stretch_goes_through_the_rom_in_the_stretch_time() {
        let e = default_examiner();
        let (p0, v0, _) = e.reference(e.rest_s);
        assert!((p0 - 45f64.to_radians()).abs() < 1e-12 && v0.abs() < 1e-12);
        let (p1, v1, _) = e.reference(e.rest_s + e.stretch_s);
        assert!((p1 - 150f64.to_radians()).abs() < 1e-9 && v1.abs() < 1e-9);
        // Minimum jerk peaks at 1.875 x the mean speed, halfway.
        let (_, vm, am) = e.reference(e.rest_s + 0.5 * e.stretch_s);
        let mean = (150f64 - 45.0).to_radians() / e.stretch_s;
        assert!((vm - 1.875 * mean).abs() < 1e-9);
        assert!(am.abs() < 1e-9);
        assert_eq!(e.moving(e.rest_s + 0.5), Some(true));
        assert_eq!(e.moving(e.rest_s + 1.0 + e.hold_s + 0.5), Some(false));
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        let e = default_examiner();
        let h = 1e-6;
        for k in 0..400 {
            let t = k as f64 * 0.01;
            let (p0, _, _) = e.reference(t - h);
            let (p1, v, _) = e.reference(t + h);
            assert!(((p1 - p0) / (2.0 * h) - v).abs() < 1e-4, "t={t}");
        }
    }
}
