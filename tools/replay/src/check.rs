//! `tonus plugin check PATH|NAME`: a behaviour run offline over a standard
//! set of passive stretches, before anyone feels it.
//!
//! On each joint of the profile (default the elbow trainer's): a slow and a
//! fast stretch through the whole range and back, starting from either end,
//! and on the elbow trainer also the examiner's movement of each shipped
//! session. Each stretch is a minimum-jerk movement there and back with a
//! rest before and holds at the ends; the other joints rest mid-range; the
//! person holds the limb against what the behaviour renders (their effort
//! is the behaviour's, opposite). A fresh instance renders each stretch,
//! clamped to the profile's effort limit, at its behaviour rate.
//!
//! Per stretch it reports the largest step of the effort from one step to
//! the next and the energy the behaviour gave the person, `Σ τ ω Δt` (J):
//! a resistance takes energy, a spring gives back what it stored, so over
//! a movement there and back a passive behaviour's energy stays at or below
//! the profile's passivity allowance (`passivity_threshold_j`, what the
//! live passivity controller allows before it damps). A behaviour is
//! passive when it declares itself so and every stretch is.

use crate::{Offline, Sample, load, with_set};
use anyhow::Context;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use tonus_behaviour_host::Plugins;
use tonus_device::{DeviceKind, JointKind};
use tonus_elbow_trainer::examiner::{Examiner, ExaminerSpec};
use tonus_plugin::{Activity, MAX_JOINTS};
use tonus_plugin_host::SearchPath;

/// `tonus plugin check`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct Options {
    /// The behaviour: a plugin name (on the standard search path, as
    /// `tonus plugins` lists them) or a plugin file.
    pub behaviour: String,
    /// A parameter or choice, e.g. `--set mas=2`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The device whose range, effort limit, rate and passivity allowance
    /// the stretches use: a shipped profile's name or a profile file.
    #[arg(long, default_value = "elbow-trainer")]
    pub profile: String,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// One stretch's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Stretch {
    /// What it was.
    pub name: String,
    /// The joint moved, by its profile name.
    pub joint: String,
    /// Where it started, rad or m (`unit`).
    pub from: f64,
    /// Where it turned back.
    pub to: f64,
    /// `rad` or `m`.
    pub unit: &'static str,
    /// Duration of each way, s.
    pub each_way_s: f64,
    /// Largest change of the effort from one step to the next: N·m or N.
    pub max_effort_step: f64,
    /// Energy the behaviour gave the person over the stretch, J (negative:
    /// it took energy).
    pub energy_j: f64,
    /// The behaviour faulted in it (the safe behaviour rendered the rest).
    pub fault: Option<String>,
    /// Within the allowance, without a fault.
    pub passive: bool,
}

/// What `plugin check` found.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The behaviour's name.
    pub behaviour: String,
    /// Its plugin's version.
    pub version: String,
    /// The plugin file.
    pub file: String,
    /// What it declares: `passive` or `active`.
    pub declared: &'static str,
    /// Declared passive and passive in every stretch.
    pub passive: bool,
    /// The profile the stretches used.
    pub profile: String,
    /// Its passivity allowance, J.
    pub threshold_j: f64,
    /// The unit of the effort figures.
    pub effort_unit: &'static str,
    /// Per stretch.
    pub stretches: Vec<Stretch>,
}

impl Report {
    /// A behaviour that says it is passive and is not, or that faulted:
    /// the check fails.
    pub fn failed(&self) -> bool {
        self.stretches.iter().any(|s| s.fault.is_some())
            || (self.declared == "passive" && !self.passive)
    }
}

/// The examiners of the shipped sessions in `sessions` (their files), one
/// per distinct movement, named by the sessions that use it.
fn examiners(sessions: &[PathBuf]) -> Vec<(String, Examiner)> {
    let mut out: Vec<(Vec<String>, Examiner)> = Vec::new();
    for file in sessions {
        let Ok(source) = tonus_config::Source::read(file) else {
            continue;
        };
        let Ok(table) = source.deserialize::<toml::Table>() else {
            continue;
        };
        let trainers = table
            .get("trainer")
            .and_then(|t| t.as_array())
            .cloned()
            .unwrap_or_default();
        for (i, t) in trainers.iter().enumerate() {
            let examiner = t
                .get("operator")
                .and_then(|o| o.get("kind"))
                .and_then(|k| k.as_str())
                == Some("examiner");
            let at = [
                "trainer".into(),
                tonus_config::Key::Index(i),
                "operator".into(),
            ];
            let Some(spec) = examiner
                .then(|| source.deserialize_at::<ExaminerSpec>(&at).ok().flatten())
                .flatten()
            else {
                continue;
            };
            let mut e = Examiner::new(&spec);
            e.repetitions = 1;
            let session = file
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            let same = |o: &Examiner| {
                (o.start, o.end, o.stretch_s, o.return_s, o.hold_s)
                    == (e.start, e.end, e.stretch_s, e.return_s, e.hold_s)
            };
            match out.iter_mut().find(|(_, o)| same(o)) {
                Some((names, _)) if !names.contains(&session) => names.push(session),
                Some(_) => {}
                None => out.push((vec![session], e)),
            }
        }
    }
    out.into_iter()
        .map(|(names, e)| (format!("examiner of {}", names.join(", ")), e))
        .collect()
}

/// A movement from `from` to `to` and back, `each_way_s` each way, after a
/// 0.5 s rest, holding 0.5 s at each end.
fn stretch(from: f64, to: f64, each_way_s: f64) -> Examiner {
    Examiner {
        start: from,
        end: to,
        stretch_s: each_way_s,
        return_s: each_way_s,
        hold_s: 0.5,
        rest_s: 0.5,
        repetitions: 1,
        stiffness: 0.0,
        damping: 0.0,
        hand_inertia: 0.0,
    }
}

/// Checks `o.behaviour` on the profile in `profile_file` (of the kinds
/// `devices`), with the examiners of the session files `sessions`.
pub fn check(
    o: &Options,
    profile_file: &Path,
    sessions: &[PathBuf],
    devices: &[DeviceKind],
) -> anyhow::Result<Report> {
    let source = tonus_config::Source::read(profile_file).map_err(|e| anyhow::anyhow!("{e}"))?;
    let profile =
        tonus_device::load_profile(&source, devices).map_err(|e| anyhow::anyhow!("{e}"))?;
    let device = profile.device();
    let limits = profile.limits();
    let joints = limits.len().min(MAX_JOINTS);
    let linear = limits.iter().all(|l| l.kind == JointKind::Prismatic);
    let plugins = Plugins {
        path: SearchPath::standard(),
        pin: None,
    };
    let prepared = load(
        &o.behaviour,
        with_set(Vec::new(), &o.set)?,
        linear,
        &plugins,
    )
    .with_context(|| format!("plugin check {}", o.behaviour))?;
    let info = prepared.library.as_ref().map(|l| l.info().clone());
    let declared = match info.as_ref().and_then(|i| i.activity) {
        Some(Activity::Active) => "active",
        _ => "passive",
    };
    let dt_s = device.behaviour_decimation() as f64 * device.period_s();
    let threshold_j = device.passivity_threshold_j.get();
    let effort_max: Vec<f64> = limits.iter().take(joints).map(|l| l.effort_max).collect();
    let mid: Vec<f64> = limits
        .iter()
        .take(joints)
        .map(|l| 0.5 * (l.position_min + l.position_max))
        .collect();
    let mut movements: Vec<(String, usize, Examiner)> = Vec::new();
    for (j, l) in limits.iter().take(joints).enumerate() {
        let (lo, hi) = (l.position_min, l.position_max);
        if !(lo.is_finite() && hi.is_finite() && hi > lo) {
            continue;
        }
        // Fast: as quick as the joint's speed limit allows with a margin
        // (a minimum-jerk movement peaks at 1.875 times its mean speed),
        // and no quicker than half a second.
        let fast = (1.875 * (hi - lo) / (0.8 * l.velocity_max)).max(0.5);
        for (speed, each_way) in [("slow", 4.0), ("fast", fast)] {
            movements.push((
                format!("{speed}, from the lower end"),
                j,
                stretch(lo, hi, each_way),
            ));
            movements.push((
                format!("{speed}, from the upper end"),
                j,
                stretch(hi, lo, each_way),
            ));
        }
    }
    if device.kind == tonus_elbow_trainer::KIND.name {
        for (name, e) in examiners(sessions) {
            movements.push((name, 0, e));
        }
    }
    let mut stretches = Vec::new();
    for (name, j, movement) in movements {
        let mut offline = Offline::new(joints, dt_s, &effort_max, 0, 1);
        offline.install(&prepared)?;
        let steps = (movement.duration_s() / dt_s).ceil() as u64 + 1;
        let mut samples: Vec<Sample> = mid
            .iter()
            .map(|&p| Sample {
                position: p,
                ..Sample::default()
            })
            .collect();
        let (mut energy, mut max_step) = (0.0, 0.0f64);
        let mut prev: Option<[f64; MAX_JOINTS]> = None;
        for k in 0..steps {
            let t = k as f64 * dt_s;
            let (p, v, a) = movement.reference(t);
            samples[j].position = p;
            samples[j].velocity = v;
            samples[j].acceleration = a;
            let step = offline.step(&samples, t, k);
            for i in 0..joints {
                energy += step.effort[i] * samples[i].velocity * dt_s;
                if let Some(prev) = prev {
                    max_step = max_step.max((step.effort[i] - prev[i]).abs());
                }
                samples[i].user_effort = -step.effort[i];
            }
            prev = Some(step.effort);
        }
        let fault = offline
            .missteps
            .first()
            .map(|m| format!("at {:.3} s: {}", m.cycle as f64 * dt_s, m.what));
        let passive = fault.is_none() && energy <= threshold_j;
        let limit = &limits[j];
        stretches.push(Stretch {
            name,
            joint: limit.name.clone(),
            from: movement.start,
            to: movement.end,
            unit: if limit.kind == JointKind::Prismatic {
                "m"
            } else {
                "rad"
            },
            each_way_s: movement.stretch_s,
            max_effort_step: max_step,
            energy_j: energy,
            fault,
            passive,
        });
    }
    Ok(Report {
        behaviour: info
            .as_ref()
            .map_or(prepared.name.clone(), |i| i.name.clone()),
        version: info.as_ref().map_or(String::new(), |i| i.version.clone()),
        file: prepared
            .library
            .as_ref()
            .map_or(String::new(), |l| l.path().display().to_string()),
        declared,
        passive: declared == "passive" && stretches.iter().all(|s| s.passive),
        profile: profile_file.display().to_string(),
        threshold_j,
        effort_unit: if linear { "N" } else { "N·m" },
        stretches,
    })
}

/// The report, as `tonus plugin check` prints it.
pub fn text(r: &Report) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{} {} ({}), declared {}; on {} (passivity allowance {} J)",
        r.behaviour, r.version, r.file, r.declared, r.profile, r.threshold_j
    );
    let width = r
        .stretches
        .iter()
        .map(|s| s.name.len() + s.joint.len() + 2)
        .max()
        .unwrap_or(8);
    let _ = writeln!(
        out,
        "  {:width$}  {:>12}  {:>9}  {:>16}  {:>22}",
        "stretch",
        "range",
        "each way",
        format!("largest step {}", r.effort_unit),
        "energy to the person J"
    );
    for s in &r.stretches {
        let (from, to) = if s.unit == "rad" {
            (
                format!("{:.0}", s.from.to_degrees()),
                format!("{:.0} deg", s.to.to_degrees()),
            )
        } else {
            (format!("{:.3}", s.from), format!("{:.3} m", s.to))
        };
        let _ = writeln!(
            out,
            "  {:width$}  {:>12}  {:>7.2} s  {:>16.4}  {:>22.4}{}",
            format!("{}: {}", s.joint, s.name),
            format!("{from}..{to}"),
            s.each_way_s,
            s.max_effort_step,
            s.energy_j,
            match (&s.fault, s.passive) {
                (Some(f), _) => format!("  FAULT {f}"),
                (None, true) => String::new(),
                (None, false) => "  gave energy".into(),
            }
        );
    }
    let verdict = match (r.declared, r.passive, r.failed()) {
        (_, _, true) if r.stretches.iter().any(|s| s.fault.is_some()) => {
            "check failed: the behaviour faulted (the host would drop it for the safe behaviour)".to_string()
        }
        ("passive", true, _) => format!(
            "passive: no stretch gave the person more than the {} J allowance",
            r.threshold_j
        ),
        ("passive", false, _) => format!(
            "check failed: declared passive, but it gave the person energy beyond the {} J \
             allowance; live, the passivity controller would damp it",
            r.threshold_j
        ),
        _ => "active (declared): it may give the person energy; the passivity controller leaves it alone"
            .to_string(),
    };
    let _ = writeln!(out, "{verdict}");
    out
}

/// `tonus plugin check`: the profile by its name in `profiles` (the folder
/// of shipped profiles and sessions) or as a file, the examiners of the
/// sessions there; the report printed (`--json`: one object); exit 1 when a
/// behaviour declared passive gave energy, or one faulted.
pub fn run(
    o: &Options,
    profiles: &Path,
    devices: &[DeviceKind],
) -> anyhow::Result<std::process::ExitCode> {
    let given = Path::new(&o.profile);
    let profile = if given.is_file() {
        given.to_path_buf()
    } else {
        let shipped = profiles.join(format!("{}.toml", o.profile));
        anyhow::ensure!(
            shipped.is_file(),
            "--profile {}: no such profile file, and no shipped profile of that name in {}",
            o.profile,
            profiles.display()
        );
        shipped
    };
    let mut sessions: Vec<PathBuf> = std::fs::read_dir(profiles.join("sessions"))
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    sessions.sort();
    let r = check(o, &profile, &sessions, devices)?;
    match o.json {
        true => println!("{}", serde_json::to_string(&r)?),
        false => print!("{}", text(&r)),
    }
    Ok(std::process::ExitCode::from(u8::from(r.failed())))
}
