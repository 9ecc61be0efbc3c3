//! `tonus replay REC.mcap`: the recorded `/state` stream fed, cycle by
//! cycle, to a behaviour, and the new reference written beside the
//! recorded one.
//!
//! Without `--behaviour` the recorded behaviours run again as the host ran
//! them: the one the host started with, from the first recorded step; each
//! swap's behaviour from the cycle of its first shadow step, with the
//! parameters the recording's events carry; a recorded fault of the active
//! behaviour hands over to the safe behaviour at its cycle. With
//! `--behaviour NAME|PATH` that one behaviour runs over the whole
//! recording. The behaviour steps on exactly the states the host stepped on
//! (the recorded references say which), at the device time the host gave
//! it. Everything written is a function of the recording, the plugin files
//! and the arguments: the same inputs give the same bytes.

use crate::{Offline, Sample, Step, load, with_set, write_file};
use anyhow::{Context, bail};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use tonus_behaviour_host::{Plugins, Prepared};
use tonus_plugin::{MAX_JOINTS, Value};
use tonus_plugin_host::SearchPath;
use tonus_recorder::reader::Recording;
use tonus_recorder::schema::{parameters_json, parameters_of};
use tonus_recorder::{EventRecord, ReferenceRecord, StateRecord};

/// `tonus replay`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct Options {
    /// The recording (MCAP) of one trainer.
    pub recording: PathBuf,
    /// The trainer the recording must hold (refused if it holds another).
    #[arg(long)]
    pub trainer: Option<String>,
    /// Replay this behaviour instead of the recorded ones: a plugin name
    /// (found on the trainer's search path, as a swap finds it) or a file.
    #[arg(long)]
    pub behaviour: Option<String>,
    /// A parameter or choice, e.g. `--set mas=2`; without --behaviour,
    /// laid over the recorded parameters.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The folder for replay.csv, summary.json and replay.png (default:
    /// REC.replay beside the recording); made if missing, and refused if it
    /// holds anything else.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also draw replay.png: the recorded and the replayed effort, and the
    /// position, per joint.
    #[arg(long)]
    pub plots: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// A behaviour the replay ran.
#[derive(Debug, Clone, Serialize)]
pub struct Replayed {
    /// Its name or path, as recorded or given.
    pub behaviour: String,
    /// Its plugin's version ("" for the built-in safe behaviour).
    pub version: String,
    /// The plugin file replayed.
    pub file: String,
    /// SHA-256 of that file, hex.
    pub file_sha256: String,
    /// SHA-256 of the file the recording ran, hex ("" if not recorded).
    pub recorded_file_sha256: String,
    /// Its parameters, as written.
    pub parameters: BTreeMap<String, serde_json::Value>,
    /// The cycle of its first step.
    pub from_cycle: u64,
}

/// What a replay found.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The recording.
    pub recording: String,
    /// The trainer it holds.
    pub trainer: String,
    /// The behaviours replayed, in the order they started.
    pub behaviours: Vec<Replayed>,
    /// Behaviour steps replayed (one per recorded reference).
    pub cycles: u64,
    /// Of those outside a cross-fade, the ones whose effort, stiffness and
    /// damping equal the recorded ones exactly.
    pub identical_cycles: u64,
    /// Steps in a swap's cross-fade (recorded or replayed), not judged.
    pub crossfade_cycles: u64,
    /// Steps outside cross-fades that differ from the recording.
    pub differing_cycles: u64,
    /// The first of them.
    pub first_difference_cycle: Option<u64>,
    /// Root mean square of replayed minus recorded effort, over every step
    /// and joint: N·m or N (see `units`).
    pub rmse_vs_recorded: f64,
    /// Largest change of the replayed effort from one step to the next.
    pub max_effort_step: f64,
    /// The same of the recorded effort.
    pub max_effort_step_recorded: f64,
    /// Energy the recorded reference gave the person, `Σ τ ω Δt`, J
    /// (negative: it took energy, as a resistance does).
    pub energy_recorded: f64,
    /// Energy the replayed reference would have given, J.
    pub energy_replayed: f64,
    /// The units of the figures.
    pub units: BTreeMap<&'static str, &'static str>,
    /// Faults and refused swaps of the replayed behaviours.
    pub missteps: Vec<crate::Misstep>,
    /// Cycles at which the recording says its active behaviour faulted
    /// (the replay runs the safe behaviour from there, as the host did).
    pub recorded_faults: Vec<u64>,
    /// What else the reader should know.
    pub notes: Vec<String>,
    /// The CSV written.
    pub csv: String,
    /// The plot written, with --plots.
    pub plot: Option<String>,
}

/// The files a replay writes; its folder may hold nothing else.
const OUTPUTS: [&str; 3] = ["replay.csv", "summary.json", "replay.png"];

/// What the recording says the host stepped with.
struct Setup {
    trainer: String,
    period_ns: u64,
    dt_s: f64,
    /// Device joint per behaviour joint.
    map: Vec<usize>,
    effort_max: Vec<f64>,
    shadow_steps: u32,
    fade_steps: u32,
    plugins: Plugins,
    linear: bool,
    joint_names: Vec<String>,
    prismatic: Vec<bool>,
}

fn setup(rec: &Recording, path: &Path, trainer: Option<&str>) -> anyhow::Result<Setup> {
    let meta = rec.metadata()?;
    let get = |record: &str, key: &str| -> anyhow::Result<String> {
        meta.get(record)
            .and_then(|m| m.get(key))
            .cloned()
            .with_context(|| {
                format!(
                    "{} has no `{record}.{key}` metadata: it was recorded by a tonus that did not \
                     record what a replay needs (record the session again with this tonus)",
                    path.display()
                )
            })
    };
    let id = get("trainer", "id")?;
    if let Some(want) = trainer
        && want != id
    {
        bail!(
            "{} holds trainer {id:?}, not {want:?} (a recording holds one trainer)",
            path.display()
        );
    }
    let number = |record: &str, key: &str| -> anyhow::Result<f64> {
        let text = get(record, key)?;
        text.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .with_context(|| {
                format!(
                    "{}: `{record}.{key}` = {text:?} is not a number",
                    path.display()
                )
            })
    };
    let list = |record: &str, key: &str| -> anyhow::Result<Vec<String>> {
        let text = get(record, key)?;
        Ok(text
            .split(',')
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect())
    };
    let joint_names = list("profile", "joints")?;
    let prismatic: Vec<bool> = list("profile", "joint_kinds")?
        .iter()
        .map(|k| k == "prismatic")
        .collect();
    let map = list("replay", "behaviour_joints")?
        .iter()
        .map(|d| d.parse::<usize>().ok().filter(|d| *d < joint_names.len()))
        .collect::<Option<Vec<_>>>()
        .with_context(|| {
            format!(
                "{}: `replay.behaviour_joints` names no joint of its profile",
                path.display()
            )
        })?;
    if map.is_empty() || map.len() > MAX_JOINTS {
        bail!(
            "{}: `replay.behaviour_joints` names no joint",
            path.display()
        );
    }
    let effort_max = list("replay", "effort_max")?
        .iter()
        .map(|e| e.parse::<f64>().ok())
        .collect::<Option<Vec<_>>>()
        .filter(|e| e.len() == joint_names.len())
        .with_context(|| {
            format!(
                "{}: `replay.effort_max` is not one number per joint",
                path.display()
            )
        })?;
    let dirs: Vec<PathBuf> = get("replay", "plugin_dirs")?
        .lines()
        .filter(|l| !l.is_empty())
        .map(PathBuf::from)
        .collect();
    let whole = |v: f64| v >= 0.0 && v.fract() == 0.0;
    let (period, shadow, fade) = (
        number("replay", "period_ns")?,
        number("replay", "shadow_steps")?,
        number("replay", "fade_steps")?,
    );
    if !(whole(period) && period > 0.0 && whole(shadow) && whole(fade)) {
        bail!(
            "{}: the `replay` metadata holds a step that is not a whole count",
            path.display()
        );
    }
    let linear = map.iter().all(|&d| prismatic.get(d) == Some(&true));
    Ok(Setup {
        trainer: id,
        period_ns: period as u64,
        dt_s: number("replay", "behaviour_dt_s")?,
        effort_max: map.iter().map(|&d| effort_max[d]).collect(),
        map,
        shadow_steps: shadow as u32,
        fade_steps: fade as u32,
        plugins: Plugins {
            path: SearchPath::with(&dirs, Path::new("/")),
            pin: None,
        },
        linear,
        joint_names,
        prismatic,
    })
}

/// A behaviour to start at a cycle: at once (`first_cycle` None: the
/// host's first), or as a swap whose shadow steps begin at `first_cycle`.
struct Planned {
    name: String,
    entries: Vec<(String, Value)>,
    recorded_sha256: String,
    first_cycle: Option<u64>,
}

/// What runs when: the recorded behaviours and faults, or the one given.
fn plan(
    o: &Options,
    events: &[EventRecord],
    path: &Path,
) -> anyhow::Result<(Vec<Planned>, Vec<u64>)> {
    if let Some(name) = &o.behaviour {
        let entries = with_set(Vec::new(), &o.set)?;
        return Ok((
            vec![Planned {
                name: name.clone(),
                entries,
                recorded_sha256: String::new(),
                first_cycle: None,
            }],
            Vec::new(),
        ));
    }
    let host: Vec<&EventRecord> = events
        .iter()
        .filter(|e| e.source == "behaviour-host")
        .collect();
    let started: Vec<&&EventRecord> = host.iter().filter(|e| e.kind == "started").collect();
    let first = match started.as_slice() {
        [one] => *one,
        [] => bail!(
            "{} does not say how its behaviour started (the recording began after it did); \
             give the behaviour to replay with --behaviour NAME",
            path.display()
        ),
        [_, second, ..] => bail!(
            "the behaviour host restarted in {} (at {:.3} s), so its recorded behaviours do not \
             follow one run; give the behaviour to replay with --behaviour NAME",
            path.display(),
            second.time_s
        ),
    };
    let planned = |e: &EventRecord, first_cycle: Option<u64>| -> anyhow::Result<Planned> {
        let parameters = e.parameters.as_ref().with_context(|| {
            format!(
                "{}: its events do not carry the behaviours' parameters (recorded by an older \
                 tonus); give the behaviour to replay with --behaviour NAME --set ...",
                path.display()
            )
        })?;
        Ok(Planned {
            name: e.behaviour.clone().unwrap_or_default(),
            entries: with_set(parameters_of(parameters), &o.set)?,
            recorded_sha256: e.library_sha256.clone().unwrap_or_default(),
            first_cycle,
        })
    };
    let mut plans = vec![planned(first, None)?];
    let mut swaps: Vec<&EventRecord> = host
        .iter()
        .copied()
        .filter(|e| e.kind == "took_over")
        .collect();
    swaps.sort_by_key(|e| e.first_cycle.or(e.cycle).unwrap_or(0));
    for e in swaps {
        plans.push(planned(e, Some(e.first_cycle.or(e.cycle).unwrap_or(0)))?);
    }
    let mut faults: Vec<u64> = host
        .iter()
        .filter(|e| e.kind == "fault")
        .filter_map(|e| e.cycle)
        .collect();
    faults.sort();
    Ok((plans, faults))
}

/// The run a message of cycle `seq` belongs to: a new one when the cycles
/// start again (a restarted driver).
fn next_run(run: &mut (u32, Option<u64>), seq: u64) -> u32 {
    if run.1.is_some_and(|last| seq <= last) {
        run.0 += 1;
    }
    run.1 = Some(seq);
    run.0
}

/// One replayed step, for the CSV and the plot.
struct Row {
    cycle: u64,
    time_s: f64,
    position: Vec<f64>,
    velocity: Vec<f64>,
    recorded: Vec<f64>,
    replayed: Vec<f64>,
    crossfade: bool,
    /// Effort, stiffness and damping equal the recorded ones.
    same: bool,
}

/// The folder the outputs go to, made if missing; one that holds anything
/// but a replay's files is refused (nothing of the user's is replaced).
fn out_dir(o: &Options) -> anyhow::Result<PathBuf> {
    let dir = o.out.clone().unwrap_or_else(|| {
        let mut name = o.recording.file_stem().unwrap_or_default().to_os_string();
        name.push(".replay");
        o.recording.with_file_name(name)
    });
    match std::fs::symlink_metadata(&dir) {
        Err(_) => {
            std::fs::create_dir_all(&dir).with_context(|| format!("making {}", dir.display()))?
        }
        Ok(m) if !m.is_dir() => bail!("--out {} is not a folder", dir.display()),
        Ok(_) => {
            for entry in
                std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))?
            {
                let name = entry?.file_name();
                if !OUTPUTS.iter().any(|o| name == *o) {
                    bail!(
                        "{} holds {} and other files that a replay did not write; give an empty \
                         or a new folder with --out",
                        dir.display(),
                        name.to_string_lossy()
                    );
                }
            }
        }
    }
    Ok(dir)
}

/// The recording's events.
fn events(rec: &Recording, path: &Path) -> anyhow::Result<Vec<EventRecord>> {
    let mut events = Vec::new();
    let mut bad = None;
    rec.each_raw(&["/events"], |_, bytes| {
        match serde_json::from_slice::<EventRecord>(bytes) {
            Ok(e) => events.push(e),
            Err(e) => bad = bad.take().or(Some(e)),
        }
    })?;
    match bad {
        Some(e) => bail!("{}: an event that does not read: {e}", path.display()),
        None => Ok(events),
    }
}

/// Every recorded reference with the state it answered, in the order the
/// host stepped them, and how many references have no recorded state. The
/// recorder writes each topic in order, not the two in step (a reference
/// may come before its state), so they pair by the driver's run (a
/// restarted driver counts from 0 again) and cycle.
fn pairs(
    rec: &Recording,
    path: &Path,
) -> anyhow::Result<(Vec<(StateRecord, ReferenceRecord)>, u64)> {
    let mut states: HashMap<(u32, u64), StateRecord> = HashMap::new();
    let mut refs: Vec<(u32, ReferenceRecord)> = Vec::new();
    let (mut state_run, mut ref_run) = ((0u32, None::<u64>), (0u32, None::<u64>));
    let mut failure: Option<anyhow::Error> = None;
    rec.each_raw(&["/state", "/reference"], |topic, bytes| {
        let read = if topic == "/state" {
            serde_json::from_slice::<StateRecord>(bytes).map(|st| {
                let run = next_run(&mut state_run, st.seq);
                states.insert((run, st.seq), st);
            })
        } else {
            serde_json::from_slice::<ReferenceRecord>(bytes).map(|r| {
                let run = next_run(&mut ref_run, r.state_seq);
                refs.push((run, r));
            })
        };
        if let Err(e) = read {
            failure.get_or_insert(anyhow::anyhow!("a {topic} message that does not read: {e}"));
        }
    })?;
    if let Some(e) = failure {
        return Err(e.context(format!("replaying {}", path.display())));
    }
    let mut unmatched = 0u64;
    let mut out = Vec::with_capacity(refs.len());
    for (run, r) in refs {
        match states.remove(&(run, r.state_seq)) {
            Some(st) => out.push((st, r)),
            None => unmatched += 1,
        }
    }
    Ok((out, unmatched))
}

/// Replays `o.recording` as `o` says, writes the CSV, the summary and (with
/// `--plots`) the plot, and says what it found.
pub fn replay(o: &Options) -> anyhow::Result<Summary> {
    let path = &o.recording;
    let rec = Recording::open(path)?;
    rec.check_format()?;
    let s = setup(&rec, path, o.trainer.as_deref())?;
    let (plans, faults) = plan(o, &events(&rec, path)?, path)?;
    let what = if o.behaviour.is_some() {
        "--behaviour"
    } else {
        "the recorded behaviour"
    };
    let prepared = plans
        .iter()
        .map(|p| {
            load(&p.name, p.entries.clone(), s.linear, &s.plugins)
                .with_context(|| format!("{what} {:?}", p.name))
        })
        .collect::<anyhow::Result<Vec<Prepared>>>()?;
    let dir = out_dir(o)?;
    let (pairs, unmatched) = pairs(&rec, path)?;
    let Some(first_step) = pairs.first().map(|(_, r)| r.seq) else {
        bail!(
            "{} holds no behaviour reference to replay against",
            path.display()
        );
    };
    let mut offline = Offline::new(
        s.map.len(),
        s.dt_s,
        &s.effort_max,
        s.shadow_steps,
        s.fade_steps,
    );
    let mut replayed: Vec<Replayed> = Vec::new();
    let (mut next_plan, mut next_fault) = (0, 0);
    let mut rows: Vec<Row> = Vec::with_capacity(pairs.len());
    for (state, r) in pairs {
        let c = r.state_seq;
        // The behaviours due: the first at once, a swap from its first
        // shadow cycle (or the first stepped after it).
        while let Some(p) = plans.get(next_plan)
            && p.first_cycle.is_none_or(|f| f <= c)
        {
            let at = match p.first_cycle {
                None => {
                    offline.install(&prepared[next_plan])?;
                    c
                }
                Some(f) => {
                    offline.offer(&prepared[next_plan], f.max(c))?;
                    f.max(c)
                }
            };
            replayed.push(described(&prepared[next_plan], p, at));
            next_plan += 1;
        }
        while faults.get(next_fault).is_some_and(|&f| f <= c) {
            offline.clear();
            next_fault += 1;
        }
        let samples: Vec<Sample> = s
            .map
            .iter()
            .map(|&d| Sample {
                position: state.position.get(d).copied().unwrap_or(0.0),
                velocity: state.velocity.get(d).copied().unwrap_or(0.0),
                acceleration: state.acceleration.get(d).copied().unwrap_or(0.0),
                user_effort: state.interaction_effort.get(d).copied().unwrap_or(0.0),
            })
            .collect();
        // As the host: the state's device time, from its cycle.
        let time_s = (c * s.period_ns) as f64 * 1e-9;
        let step = offline.step(&samples, time_s, c);
        rows.push(row(&s, c, time_s, &samples, &r, &step));
    }
    let mut notes = Vec::new();
    if first_step > 0 {
        notes.push(format!(
            "the recording starts at the behaviour's step {first_step}, not its first: a behaviour with a \
             memory of its past steps may differ"
        ));
    }
    if unmatched > 0 {
        notes.push(format!(
            "{unmatched} references had no recorded state and were not replayed"
        ));
    }
    for r in &replayed {
        if !r.recorded_file_sha256.is_empty()
            && !r.file_sha256.is_empty()
            && r.recorded_file_sha256 != r.file_sha256
        {
            notes.push(format!(
                "{} is not the file the recording ran (its SHA-256 differs): a rebuilt plugin, \
                 checked against its past",
                r.file
            ));
        }
    }
    let mut summary = summarize(&s, &rows, &offline, replayed, &faults, notes, path);
    let csv = dir.join("replay.csv");
    write_file(&csv, csv_text(&s, &rows).as_bytes())?;
    summary.csv = csv.display().to_string();
    if o.plots {
        let png = dir.join("replay.png");
        plot(&s, &rows, &png, &summary)?;
        summary.plot = Some(png.display().to_string());
    }
    let mut json = serde_json::to_string_pretty(&summary)?;
    json.push('\n');
    write_file(&dir.join("summary.json"), json.as_bytes())?;
    Ok(summary)
}

fn described(p: &Prepared, plan: &Planned, from_cycle: u64) -> Replayed {
    let lib = p.library.as_ref();
    Replayed {
        behaviour: p.name.clone(),
        version: lib.map_or(String::new(), |l| l.info().version.clone()),
        file: lib.map_or(String::new(), |l| l.path().display().to_string()),
        file_sha256: lib.map_or(String::new(), |l| tonus_messages::hex(l.sha256())),
        // All zeros: the built-in behaviour, no file.
        recorded_file_sha256: if plan.recorded_sha256.trim_start_matches('0').is_empty() {
            String::new()
        } else {
            plan.recorded_sha256.clone()
        },
        parameters: parameters_json(&p.entries).into_iter().collect(),
        from_cycle,
    }
}

fn row(
    s: &Setup,
    cycle: u64,
    time_s: f64,
    samples: &[Sample],
    r: &ReferenceRecord,
    step: &Step,
) -> Row {
    let at = |v: &[f64], d: usize| v.get(d).copied().unwrap_or(0.0);
    let recorded: Vec<f64> = s.map.iter().map(|&d| at(&r.effort, d)).collect();
    let replayed: Vec<f64> = (0..s.map.len()).map(|j| step.effort[j]).collect();
    let same = s.map.iter().enumerate().all(|(j, &d)| {
        let valid = step.impedance_mask & (1 << j) != 0;
        let (k, b) = if valid {
            (step.stiffness[j], step.damping[j])
        } else {
            (0.0, 0.0)
        };
        replayed[j] == recorded[j] && k == at(&r.stiffness, d) && b == at(&r.damping, d)
    });
    Row {
        cycle,
        time_s,
        position: samples.iter().map(|x| x.position).collect(),
        velocity: samples.iter().map(|x| x.velocity).collect(),
        recorded,
        replayed,
        crossfade: r.crossfade || step.crossfade,
        same,
    }
}

fn summarize(
    s: &Setup,
    rows: &[Row],
    offline: &Offline,
    behaviours: Vec<Replayed>,
    faults: &[u64],
    notes: Vec<String>,
    path: &Path,
) -> Summary {
    let (mut identical, mut crossfade, mut differing, mut first) = (0, 0, 0, None);
    let (mut sq, mut n) = (0.0, 0usize);
    let (mut step, mut step_rec) = (0.0f64, 0.0f64);
    let (mut e_rec, mut e_rep) = (0.0, 0.0);
    for (i, r) in rows.iter().enumerate() {
        if r.crossfade {
            crossfade += 1;
        } else if r.same {
            identical += 1;
        } else {
            differing += 1;
            first.get_or_insert(r.cycle);
        }
        for j in 0..r.replayed.len() {
            sq += (r.replayed[j] - r.recorded[j]).powi(2);
            n += 1;
            e_rec += r.recorded[j] * r.velocity[j] * s.dt_s;
            e_rep += r.replayed[j] * r.velocity[j] * s.dt_s;
            if let Some(prev) = i.checked_sub(1).map(|p| &rows[p]) {
                step = step.max((r.replayed[j] - prev.replayed[j]).abs());
                step_rec = step_rec.max((r.recorded[j] - prev.recorded[j]).abs());
            }
        }
    }
    let effort = effort_unit(s);
    Summary {
        recording: path.display().to_string(),
        trainer: s.trainer.clone(),
        behaviours,
        cycles: rows.len() as u64,
        identical_cycles: identical,
        crossfade_cycles: crossfade,
        differing_cycles: differing,
        first_difference_cycle: first,
        rmse_vs_recorded: (sq / n.max(1) as f64).sqrt(),
        max_effort_step: step,
        max_effort_step_recorded: step_rec,
        energy_recorded: e_rec,
        energy_replayed: e_rep,
        units: BTreeMap::from([
            ("rmse_vs_recorded", effort),
            ("max_effort_step", effort),
            ("max_effort_step_recorded", effort),
            ("energy_recorded", "J"),
            ("energy_replayed", "J"),
        ]),
        missteps: offline.missteps.clone(),
        recorded_faults: faults.to_vec(),
        notes,
        csv: String::new(),
        plot: None,
    }
}

/// The behaviour joints' effort unit.
fn effort_unit(s: &Setup) -> &'static str {
    let linear = |d: &usize| s.prismatic.get(*d) == Some(&true);
    if s.map.iter().all(linear) {
        "N"
    } else if s.map.iter().any(linear) {
        "N·m or N"
    } else {
        "N·m"
    }
}

/// `replay.csv`: per step, the cycle, the device time, and per behaviour
/// joint its position, velocity, recorded and replayed effort (units in
/// the names), then whether a cross-fade produced it.
fn csv_text(s: &Setup, rows: &[Row]) -> String {
    let mut out = String::from("cycle,time_s");
    for &d in &s.map {
        let name = s.joint_names.get(d).map_or("joint", String::as_str);
        let (pos, vel, eff) = if s.prismatic.get(d) == Some(&true) {
            ("m", "m_per_s", "n")
        } else {
            ("rad", "rad_per_s", "nm")
        };
        let _ = write!(
            out,
            ",{name}_position_{pos},{name}_velocity_{vel},{name}_recorded_effort_{eff},{name}_replayed_effort_{eff}"
        );
    }
    out.push_str(",crossfade\n");
    for r in rows {
        let _ = write!(out, "{},{}", r.cycle, r.time_s);
        for j in 0..r.replayed.len() {
            let _ = write!(
                out,
                ",{},{},{},{}",
                r.position[j], r.velocity[j], r.recorded[j], r.replayed[j]
            );
        }
        let _ = writeln!(out, ",{}", u8::from(r.crossfade));
    }
    out
}

/// `replay.png`: per behaviour joint, the recorded and the replayed effort
/// against device time, then the position.
fn plot(s: &Setup, rows: &[Row], png: &Path, summary: &Summary) -> anyhow::Result<()> {
    use tonus_output::plot::{Panel, Series, stacked};
    let mut panels = Vec::new();
    for (j, &d) in s.map.iter().enumerate() {
        let name = s.joint_names.get(d).map_or("joint", String::as_str);
        let linear = s.prismatic.get(d) == Some(&true);
        let points =
            |f: &dyn Fn(&Row) -> f64| rows.iter().map(|r| (r.time_s, f(r))).collect::<Vec<_>>();
        panels.push(Panel {
            title: format!(
                "{name}: recorded and replayed effort (RMSE {:.4} {})",
                summary.rmse_vs_recorded,
                if linear { "N" } else { "N·m" }
            ),
            x: "time (s)",
            y: if linear { "force (N)" } else { "torque (N·m)" },
            series: vec![
                Series {
                    label: "recorded",
                    color: plotters::style::RGBColor(31, 119, 180),
                    points: points(&|r| r.recorded[j]),
                },
                Series {
                    label: "replayed",
                    color: plotters::style::RGBColor(214, 39, 40),
                    points: points(&|r| r.replayed[j]),
                },
            ],
        });
        panels.push(Panel {
            title: format!("{name}: position"),
            x: "time (s)",
            y: if linear {
                "position (m)"
            } else {
                "angle (deg)"
            },
            series: vec![Series {
                label: "position",
                color: plotters::style::RGBColor(44, 160, 44),
                points: points(&|r| {
                    if linear {
                        r.position[j]
                    } else {
                        r.position[j].to_degrees()
                    }
                }),
            }],
        });
    }
    let tmp = png.with_extension("tmp-tonus.png");
    stacked(&tmp, 1000, 300, &panels).with_context(|| format!("writing {}", png.display()))?;
    std::fs::rename(&tmp, png).with_context(|| format!("writing {}", png.display()))
}

/// The summary, as `tonus replay` prints it.
pub fn text(s: &Summary) -> String {
    let mut out = String::new();
    let unit = s.units.get("rmse_vs_recorded").copied().unwrap_or("");
    let _ = writeln!(
        out,
        "replayed trainer {} of {}: {} steps",
        s.trainer, s.recording, s.cycles
    );
    for b in &s.behaviours {
        let params: Vec<String> = b
            .parameters
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect();
        let _ = writeln!(
            out,
            "  {} {} from cycle {}{}{}",
            b.behaviour,
            b.version,
            b.from_cycle,
            if b.file.is_empty() {
                String::new()
            } else {
                format!(" ({})", b.file)
            },
            if params.is_empty() {
                String::new()
            } else {
                format!(": {}", params.join(", "))
            }
        );
    }
    let judged = s.cycles - s.crossfade_cycles;
    let _ = writeln!(
        out,
        "identical to the recording in {} of {judged} steps outside cross-fades ({} in cross-fades){}",
        s.identical_cycles,
        s.crossfade_cycles,
        s.first_difference_cycle.map_or(String::new(), |c| format!(
            "; the first difference at cycle {c}"
        ))
    );
    let _ = writeln!(
        out,
        "RMSE vs recorded {:.6} {unit}; largest step {:.6} {unit} (recorded {:.6} {unit})",
        s.rmse_vs_recorded, s.max_effort_step, s.max_effort_step_recorded
    );
    let _ = writeln!(
        out,
        "energy given to the person: recorded {:.6} J, replayed {:.6} J",
        s.energy_recorded, s.energy_replayed
    );
    for c in &s.recorded_faults {
        let _ = writeln!(
            out,
            "recorded fault at cycle {c}: the safe behaviour from there, as the host ran it"
        );
    }
    for m in &s.missteps {
        let _ = writeln!(
            out,
            "replayed instance {} at cycle {}: {}",
            m.instance, m.cycle, m.what
        );
    }
    for n in &s.notes {
        let _ = writeln!(out, "note: {n}");
    }
    let _ = writeln!(
        out,
        "wrote {}{}",
        s.csv,
        s.plot.as_ref().map_or(String::new(), |p| format!(", {p}"))
    );
    out
}

/// `tonus replay`: the summary printed (`--json`: one object), its files
/// written; exit 1 when the recorded behaviours (no --behaviour, no --set)
/// no longer reproduce their recording.
pub fn run(o: &Options) -> anyhow::Result<std::process::ExitCode> {
    let s = replay(o)?;
    match o.json {
        true => println!("{}", serde_json::to_string(&s)?),
        false => print!("{}", text(&s)),
    }
    let own_past = o.behaviour.is_none() && o.set.is_empty();
    Ok(std::process::ExitCode::from(u8::from(
        own_past && s.differing_cycles > 0,
    )))
}
