//! What holds the exoskeleton's outputs: a lock, or a person moving their arm
//! (stiffly: the person imposes the joint trajectories, and what the joints
//! feel is the parasitic torque). In the person's joint coordinates.
//!
//! - `locked`: every output held at `pose_deg` (the bench's mechanical stop);
//! - `metronome`: the elbow flexes and extends by `amplitude_deg` about
//!   `centre_deg`, `cycles_per_frequency` cycles at each of `frequencies_hz`
//!   (0.2 to 2 Hz by default), the other joints held (Sec. III-B 3);
//! - `circle`: the hand draws a vertical circle of `radius_m` (136 mm) in
//!   front of the shoulder (the plane of the arm and the vertical), one turn
//!   per beat at `bpm`, through the DH model
//!   (inverse kinematics with the humeral rotation held);
//! - `pour`: water pouring at `bpm`: reach forward and up, turn the humerus
//!   to pour, come back (a joint-space cycle, assumed: the paper shows only
//!   its hand path).

use crate::kinematics::Arm;
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use tonus_config::{ConfigError, Key, Source, sig6};

/// `[trainer.operator]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorSpec {
    /// "locked", "metronome", "circle" or "pour".
    pub kind: String,
    /// Held pose (locked; the other joints for metronome), deg.
    #[serde(default = "d_pose")]
    pub pose_deg: [f64; 4],
    /// Metronome: half the elbow's swing, deg.
    #[serde(default = "d_amplitude")]
    pub amplitude_deg: f64,
    /// Metronome: the swing's centre, deg.
    #[serde(default = "d_centre")]
    pub centre_deg: f64,
    /// Metronome: the frequencies, Hz.
    #[serde(default = "d_freqs")]
    pub frequencies_hz: Vec<f64>,
    /// Metronome: cycles at each frequency.
    #[serde(default = "d_cycles_per_f")]
    pub cycles_per_frequency: u32,
    /// Circle and pour: movement cycles per minute.
    #[serde(default = "d_bpm")]
    pub bpm: f64,
    /// Circle and pour: how many cycles.
    #[serde(default = "d_cycles")]
    pub cycles: u32,
    /// Circle: radius, m.
    #[serde(default = "d_radius")]
    pub radius_m: f64,
    /// Locked: how long, s.
    #[serde(default = "d_duration")]
    pub duration_s: f64,
}

fn d_pose() -> [f64; 4] {
    [20.0, 40.0, -20.0, -60.0]
}
fn d_amplitude() -> f64 {
    35.0
}
fn d_centre() -> f64 {
    -60.0
}
fn d_freqs() -> Vec<f64> {
    (1..=10).map(|i| 0.2 * i as f64).collect()
}
fn d_cycles_per_f() -> u32 {
    4
}
fn d_bpm() -> f64 {
    22.0
}
fn d_cycles() -> u32 {
    10
}
fn d_radius() -> f64 {
    0.136
}
fn d_duration() -> f64 {
    5.0
}

/// The forearm's length to the hand (assumed, about 0.25 m), m.
pub const FOREARM_M: f64 = 0.25;

/// Joint positions, velocities and accelerations at one instant.
pub type Motion = [(f64, f64, f64); 4];

/// A movement of the outputs.
#[derive(Debug, Clone)]
pub enum Operator {
    /// Held still.
    Locked {
        /// Pose, rad.
        pose: [f64; 4],
    },
    /// The elbow to a metronome.
    Metronome {
        /// Pose of the other joints, rad.
        pose: [f64; 4],
        /// Amplitude and centre, rad.
        amplitude: f64,
        /// Centre, rad.
        centre: f64,
        /// (start time, frequency) of each step.
        steps: Vec<(f64, f64)>,
    },
    /// A periodic joint-space table (circle, pour).
    Cycle {
        /// One period, sampled evenly: positions.
        table: Vec<[f64; 4]>,
        /// Period, s.
        period_s: f64,
    },
}

impl Operator {
    /// Reads `[trainer.operator]` (default: locked) for `arm`. Returns the
    /// operator and how long it lasts.
    pub fn load(session: &Source, at: &[Key], arm: &Arm) -> Result<(Self, f64), ConfigError> {
        let spec: Option<OperatorSpec> = session.deserialize_at(at)?;
        let spec = spec.unwrap_or(OperatorSpec {
            kind: "locked".into(),
            pose_deg: d_pose(),
            amplitude_deg: d_amplitude(),
            centre_deg: d_centre(),
            frequencies_hz: d_freqs(),
            cycles_per_frequency: d_cycles_per_f(),
            bpm: d_bpm(),
            cycles: d_cycles(),
            radius_m: d_radius(),
            duration_s: d_duration(),
        });
        let key = |k: &str| {
            let mut p = at.to_vec();
            p.push(k.into());
            p
        };
        let at_index = |k: &str, i: usize| {
            let mut p = key(k);
            p.push(i.into());
            p
        };
        for (i, q) in spec.pose_deg.iter().enumerate() {
            if !(q.is_finite() && q.abs() <= 360.0) {
                return Err(session.error_at(
                    &at_index("pose_deg", i),
                    format!(
                        "must be an angle between -360 and 360 deg (got {})",
                        sig6(*q)
                    ),
                ));
            }
        }
        let pose = spec.pose_deg.map(f64::to_radians);
        let positive = |k: &str, v: f64, max: f64, unit: &str| {
            if v.is_finite() && v > 0.0 && v <= max {
                Ok(())
            } else {
                Err(session.error_at(
                    &key(k),
                    format!(
                        "must be greater than 0 and at most {} {unit} (got {})",
                        sig6(max),
                        sig6(v)
                    ),
                ))
            }
        };
        positive("bpm", spec.bpm, 600.0, "beats per minute")?;
        positive("duration_s", spec.duration_s, 86_400.0, "s")?;
        positive("amplitude_deg", spec.amplitude_deg, 180.0, "deg")?;
        positive("radius_m", spec.radius_m, 2.0, "m")?;
        if !(spec.centre_deg.is_finite() && spec.centre_deg.abs() <= 360.0) {
            return Err(session.error_at(
                &key("centre_deg"),
                format!(
                    "must be an angle between -360 and 360 deg (got {})",
                    sig6(spec.centre_deg)
                ),
            ));
        }
        for (k, n) in [
            ("cycles", spec.cycles),
            ("cycles_per_frequency", spec.cycles_per_frequency),
        ] {
            if n == 0 {
                return Err(session.error_at(&key(k), "must be at least 1"));
            }
        }
        let period_s = 60.0 / spec.bpm;
        match spec.kind.as_str() {
            "locked" => Ok((Self::Locked { pose }, spec.duration_s)),
            "metronome" => {
                if spec.frequencies_hz.is_empty() {
                    return Err(session.error_at(
                        &key("frequencies_hz"),
                        "lists no frequency; give at least one, Hz (for example [0.5, 1.0])",
                    ));
                }
                for (i, f) in spec.frequencies_hz.iter().enumerate() {
                    if !(f.is_finite() && *f > 0.0 && *f <= 20.0) {
                        return Err(session.error_at(
                            &at_index("frequencies_hz", i),
                            format!(
                                "must be a frequency greater than 0 and at most 20 Hz (got {})",
                                sig6(*f)
                            ),
                        ));
                    }
                }
                let mut steps = Vec::new();
                let mut t = 0.0;
                for f in &spec.frequencies_hz {
                    steps.push((t, *f));
                    t += spec.cycles_per_frequency as f64 / f;
                }
                Ok((
                    Self::Metronome {
                        pose,
                        amplitude: spec.amplitude_deg.to_radians(),
                        centre: spec.centre_deg.to_radians(),
                        steps,
                    },
                    t,
                ))
            }
            "circle" => {
                let table = circle(arm, pose, spec.radius_m).map_err(|e| session.error_at(&key("radius_m"), e))?;
                Ok((Self::Cycle { table, period_s }, period_s * spec.cycles as f64))
            }
            "pour" => Ok((
                Self::Cycle {
                    table: pour(),
                    period_s,
                },
                period_s * spec.cycles as f64,
            )),
            other => Err(session.error_at(
                &key("kind"),
                format!("unknown operator {other:?} for NESM-gamma; use \"locked\", \"metronome\", \"circle\" or \"pour\""),
            )),
        }
    }

    /// Where the joints are at time `t_s`, with their velocities and accelerations.
    pub fn at(&self, t_s: f64) -> Motion {
        match self {
            Self::Locked { pose } => pose.map(|q| (q, 0.0, 0.0)),
            Self::Metronome {
                pose,
                amplitude,
                centre,
                steps,
            } => {
                let mut m = pose.map(|q| (q, 0.0, 0.0));
                let (start, f) = steps
                    .iter()
                    .rev()
                    .find(|(s, _)| t_s >= *s)
                    .copied()
                    .unwrap_or((0.0, steps[0].1));
                let w = std::f64::consts::TAU * f;
                let ph = w * (t_s - start);
                // Flex from the centre and back: sin starts and ends each step at 0.
                m[3] = (
                    centre + amplitude * ph.sin(),
                    amplitude * w * ph.cos(),
                    -amplitude * w * w * ph.sin(),
                );
                m
            }
            Self::Cycle { table, period_s } => {
                let n = table.len();
                let h = period_s / n as f64;
                let x = (t_s.rem_euclid(*period_s)) / h;
                let i = x.floor() as usize % n;
                let frac = x - x.floor();
                let at = |k: usize| table[k % n];
                std::array::from_fn(|j| {
                    let (a, b) = (at(i)[j], at(i + 1)[j]);
                    let q = a + (b - a) * frac;
                    // Central differences on the periodic table.
                    let v = |k: usize| (at(k + 1)[j] - at(k + n - 1)[j]) / (2.0 * h);
                    let acc =
                        |k: usize| (at(k + 1)[j] - 2.0 * at(k)[j] + at(k + n - 1)[j]) / (h * h);
                    let w = v(i) + (v(i + 1) - v(i)) * frac;
                    let al = acc(i) + (acc(i + 1) - acc(i)) * frac;
                    (q, w, al)
                })
            }
        }
    }
}

/// One turn of a vertical circle (in the plane across the body, x fixed) of
/// `radius` about the hand's position at `pose`, as joint positions, by
/// Newton's method on the shoulder and elbow with the humeral rotation held.
fn circle(arm: &Arm, pose: [f64; 4], radius: f64) -> Result<Vec<[f64; 4]>, String> {
    let centre = arm.hand(&pose, FOREARM_M);
    let n = 1000;
    let mut q = pose;
    let mut out = Vec::with_capacity(n);
    for i in 0..=n {
        let ph = std::f64::consts::TAU * i as f64 / n as f64;
        let target = centre + Vector3::new(radius * ph.cos() - radius, 0.0, radius * ph.sin());
        for _ in 0..200 {
            let e = target - arm.hand(&q, FOREARM_M);
            if e.norm() < 1e-9 {
                break;
            }
            let mut jac = Matrix3::zeros();
            for (c, j) in [0usize, 1, 3].iter().enumerate() {
                let mut d = q;
                d[*j] += 1e-6;
                let col = (arm.hand(&d, FOREARM_M) - arm.hand(&q, FOREARM_M)) / 1e-6;
                jac.set_column(c, &col);
            }
            // Damped least squares, steps of at most 0.1 rad.
            let jt = jac.transpose();
            let Some(inv) = (jt * jac + Matrix3::identity() * 1e-8).try_inverse() else {
                return Err("the circle passes through a singular pose".into());
            };
            let mut dq = inv * jt * e;
            let big = dq.amax();
            if big > 0.1 {
                dq *= 0.1 / big;
            }
            q[0] += dq[0];
            q[1] += dq[1];
            q[3] += dq[2];
        }
        let miss = (target - arm.hand(&q, FOREARM_M)).norm();
        if miss > 1e-4 {
            return Err(format!(
                "the arm cannot reach the circle of {radius} m ({:.1} mm off at {:.0} deg)",
                miss * 1e3,
                ph.to_degrees()
            ));
        }
        if i < n {
            out.push(q);
        }
    }
    Ok(out)
}

/// One water-pouring cycle: lift the cup forward and up (shoulder flexion and
/// abduction, elbow extension), turn the humerus to pour, return.
fn pour() -> Vec<[f64; 4]> {
    let n = 1000;
    (0..n)
        .map(|i| {
            let ph = std::f64::consts::TAU * i as f64 / n as f64;
            let lift = 0.5 * (1.0 - ph.cos()); // 0 → 1 → 0
            let tilt = 0.5 * (1.0 - (2.0 * ph).cos()) * lift; // the pour at the top
            [
                (15.0 + 15.0 * lift).to_radians(),
                (25.0 + 30.0 * lift).to_radians(),
                (-15.0 - 45.0 * tilt).to_radians(),
                (-80.0 + 40.0 * lift).to_radians(),
            ]
        })
        .collect()
}
