//! `tonus bench assistance`: the elbow-assistance paper's protocol (Sec.
//! II-F) with simulated participants, in lockstep through the real processes:
//! per participant one session of alternating one-minute trials without
//! assistance and with kappa = 1/3 under the seven model-error conditions in a
//! random order, the behaviour swapped at each minute without stopping the
//! loop; then Sec. II-G's analysis, Table I and Fig. 6's sensitivities.

use crate::analysis as an;
use anyhow::{Context as _, bail};
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;
use tonus_bench_kit::plot::{self, Panel, Series, read_csv, stacked};
use tonus_bench_kit::{Context, PaperBench, Scratch, progress};
use tonus_config::{Clock, SessionFile, Table, TrainerEntry, table};
use tonus_ipc::{Namespace, topics};
use tonus_messages::SwapStatus;
use tonus_models::Oscillator;
use tonus_plugin::Value;
use tonus_supervisor::RunOptions;

/// Five participants of 60-90 kg (Sec. II-D); the forearm lengths are assumed.
pub const PARTICIPANTS: [(f64, f64); 5] = [
    (60.0, 0.25),
    (68.0, 0.26),
    (75.0, 0.27),
    (82.0, 0.28),
    (90.0, 0.29),
];

/// Sec. II-F's conditions: name, (e_l, e_I, e_b).
pub const CONDITIONS: [(&str, [f64; 3]); 7] = [
    ("l-", [-0.5, 0.0, 0.0]),
    ("l+", [0.5, 0.0, 0.0]),
    ("I-", [0.0, -0.2, 0.0]),
    ("I+", [0.0, 0.2, 0.0]),
    ("b-", [0.0, 0.0, -1.0]),
    ("b+", [0.0, 0.0, 1.0]),
    ("none", [0.0, 0.0, 0.0]),
];

/// Table I's comparisons: (a, b, predicted ω_a > ω_b).
const COMPARISONS: [(&str, &str, bool); 9] = [
    ("l-", "none", true),
    ("none", "l+", true),
    ("l-", "l+", true),
    ("I-", "none", false),
    ("none", "I+", false),
    ("I-", "I+", false),
    ("b-", "none", false),
    ("none", "b+", false),
    ("b-", "b+", false),
];

const KAPPA: f64 = 1.0 / 3.0;
const DAMPING_RATIO: f64 = 0.1;
/// Behaviour steps per trial start the replayed oscillator is reset before the
/// takeover: the host's five shadow steps and the 50 ms (3-step) cross-fade.
const SHADOW_AND_FADE_STEPS: u64 = 8;

/// `tonus bench assistance`.
pub const BENCH: PaperBench<Options> = PaperBench {
    name: "assistance",
    about: "The elbow-assistance protocol: movement frequency under model errors, Table I, sensitivities",
    run,
};

/// `tonus bench assistance`'s options: what a run may shorten, for a quick look.
#[derive(clap::Args)]
pub struct Options {
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write Fig. 4 and Fig. 6 style PNGs here.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// How many of the five participants (for a quick look).
    #[arg(long, default_value_t = 5)]
    pub participants: usize,
    /// Seconds per trial (the paper: 60).
    #[arg(long, default_value_t = 60.0)]
    pub trial_s: f64,
    /// Only these assisted conditions, comma-separated (default: all seven).
    #[arg(long, value_delimiter = ',')]
    pub conditions: Vec<String>,
    /// The pendulum simulated directly, or over the wire: its EPOS2 over
    /// CANopen on a virtual bus, played by `tonus can sim-drive`.
    #[arg(long, value_enum, default_value_t = Backend::Direct)]
    pub backend: Backend,
}

/// How the bench's pendulum is driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The plant stepped in the driver.
    Direct,
    /// The EPOS2 over CANopen, simulated on a virtual bus.
    Canopen,
}

impl Backend {
    /// The trainer's `[trainer.backend]`, if not the profile's simulation.
    fn table(self) -> Option<Table> {
        match self {
            Backend::Direct => None,
            Backend::Canopen => Some(table([
                ("kind", "canopen".into()),
                ("bus", "sim:pendulum".into()),
                ("node", 1.into()),
                ("simulated_drive", true.into()),
            ])),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Backend::Direct => "direct",
            Backend::Canopen => "canopen",
        }
    }
}

/// One trial of a participant's sequence.
#[derive(Debug, Clone)]
struct Trial {
    /// "off" (no assistance) or a condition.
    condition: String,
    /// First and last cycle of the trial.
    start_cycle: u64,
    end_cycle: u64,
}

/// The behaviour parameters of a trial.
fn entries(condition: &str, mass: f64, length: f64) -> Vec<(String, Value)> {
    let mut e = vec![
        ("body_mass_kg".to_string(), Value::Number(mass)),
        ("forearm_length_m".to_string(), Value::Number(length)),
        ("damping_ratio".to_string(), Value::Number(DAMPING_RATIO)),
    ];
    if condition == "off" {
        e.push(("kappa".into(), Value::Number(0.0)));
    } else {
        e.push(("kappa".into(), Value::Number(KAPPA)));
        e.push(("condition".into(), Value::Text(condition.into())));
    }
    e
}

/// The behaviour's parameters of a trial as a session's table.
fn behaviour_table(e: &[(String, Value)]) -> Table {
    e.iter()
        .map(|(k, v)| {
            let v = match v {
                Value::Number(n) => (*n).into(),
                Value::Text(t) => t.as_str().into(),
            };
            (k.clone(), v)
        })
        .collect()
}

/// Runs one participant's sequence; returns the trials and the trace.
/// A trace's columns by name.
type Columns = std::collections::BTreeMap<String, Vec<f64>>;
/// (time s, frequency rad/s) points.
type Curve = Vec<(f64, f64)>;

fn session(
    ctx: &Context,
    work: &Path,
    index: usize,
    sequence: &[String],
    (trial_s, backend): (f64, Backend),
) -> anyhow::Result<(Vec<Trial>, Columns)> {
    let (mass, length) = PARTICIPANTS[index];
    let profile = ctx.profile("elbow-pendulum.toml")?;
    let total_s = trial_s * sequence.len() as f64;
    let mut trainer = TrainerEntry::new(
        &format!("p{index}"),
        &profile.display().to_string(),
        "assistance",
    )
    .behaviour_table(behaviour_table(&entries(&sequence[0], mass, length)))
    .operator(table([
        ("kind", "participant".into()),
        ("body_mass_kg", mass.into()),
        ("forearm_length_m", length.into()),
        ("damping_ratio", DAMPING_RATIO.into()),
        ("duration_s", total_s.into()),
    ]));
    if let Some(wire) = backend.table() {
        trainer = trainer.backend(wire);
    }
    let file = SessionFile::of("assistance-bench", Clock::Lockstep, vec![trainer]);
    let dir = work.join(format!("p{index}"));
    std::fs::create_dir_all(&dir)?;
    let base = format!("{}-asb{index}", ctx.namespace);
    let trainer = format!("p{index}");
    let (loaded, opts) = ctx.generated_session(&dir.join("session.toml"), &file, base.clone())?;
    let cycles_per_trial = (trial_s * 1000.0).round() as u64;
    // Device time waits at each boundary until its swap is asked: the
    // first here, each next one in the swap before it.
    let opts = RunOptions {
        trace_dir: Some(dir.clone()),
        hold_at_cycle: if sequence.len() > 1 {
            cycles_per_trial
        } else {
            0
        },
        ..opts
    };
    let runner = std::thread::spawn(move || tonus_supervisor::run(&loaded, &opts));
    // Until the behaviour host answers swaps: it publishes its status once
    // its control side is up.
    let ns = Namespace::trainer(&base, &trainer)?;
    let started = std::time::Instant::now();
    let mut watch = None;
    loop {
        if runner.is_finished() || started.elapsed() > Duration::from_secs(30) {
            break;
        }
        if watch.is_none()
            && ns
                .live_node_pids()
                .iter()
                .any(|(n, _)| n == "behaviour-host")
        {
            let node = ns.node(&format!("assistance-bench-{}", std::process::id()))?;
            let sub = ns.subscriber(&node, topics::STATUS_BEHAVIOUR_HOST)?;
            watch = Some((node, sub));
        }
        if let Some((_, sub)) = &watch
            && sub.latest()?.is_some()
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(watch);
    let mut trials = vec![Trial {
        condition: sequence[0].clone(),
        start_cycle: 0,
        end_cycle: cycles_per_trial,
    }];
    let swaps = swap_at_boundaries(
        &base,
        &trainer,
        &runner,
        sequence,
        (index, mass, length),
        cycles_per_trial,
        &mut trials,
    );
    if swaps.is_err() {
        // Stop the session rather than leave it running behind the error.
        tonus_ipc::signals::request_stop();
    }
    let ran = runner
        .join()
        .map_err(|_| anyhow::anyhow!("the session thread panicked"))?;
    ran?;
    swaps?;
    let trace = read_csv(&dir.join(format!("p{index}.csv")))?;
    // Every trial is analysed whole: a trace that stops early is an error, not
    // a shorter trial.
    let rows = trace.get("time_s").map_or(0, Vec::len) as u64;
    let wanted = cycles_per_trial * sequence.len() as u64;
    if rows < wanted {
        bail!("participant {index}: the trace holds {rows} of {wanted} cycles");
    }
    Ok((trials, trace))
}

/// Swaps the behaviour at every trial boundary, recording where each trial
/// really began (the cycle the new behaviour took over). Each swap is asked
/// ahead, for the boundary's cycle (`start_cycle`): the behaviour host holds
/// it until then, so where a trial begins does not depend on how fast the
/// request travelled. And device time never passes a boundary before its
/// swap is asked: the session starts holding at the first boundary, and each
/// swap names the next (`hold_at_cycle`), so however slowly this thread runs
/// on a loaded machine, the bench gives the same figures every run.
fn swap_at_boundaries(
    base: &str,
    trainer: &str,
    runner: &std::thread::JoinHandle<anyhow::Result<tonus_supervisor::Summary>>,
    sequence: &[String],
    (index, mass, length): (usize, f64, f64),
    cycles_per_trial: u64,
    trials: &mut Vec<Trial>,
) -> anyhow::Result<()> {
    let mut client = tonus_client::Session::connect(base)?;
    for (j, condition) in sequence.iter().enumerate().skip(1) {
        if runner.is_finished() {
            bail!("participant {index}: the session ended before trial {j}");
        }
        let boundary = j as u64 * cycles_per_trial;
        let mut req =
            tonus_client::swap::request("assistance", &entries(condition, mass, length), false)?;
        req.start_cycle = boundary;
        // The loop holds at the next boundary until that swap is asked.
        req.hold_at_cycle = if j + 1 < sequence.len() {
            boundary + cycles_per_trial
        } else {
            0
        };
        // Until the loop reaches the boundary, and the new behaviour's shadow
        // and fade after it: a trial of lockstep time at the slowest.
        let outcome = client.swap(trainer, req, Duration::from_secs(600))?;
        if outcome.status() != Some(SwapStatus::TookOver) {
            bail!(
                "participant {index}, trial {j}: {}",
                tonus_messages::read_str(&outcome.last.message)
            );
        }
        let at = outcome.last.takeover_cycle;
        if let Some(prev) = trials.last_mut() {
            prev.end_cycle = at;
        }
        trials.push(Trial {
            condition: condition.clone(),
            start_cycle: at,
            end_cycle: boundary + cycles_per_trial,
        });
    }
    Ok(())
}

/// The oscillator's frequency at every behaviour step, replayed from the
/// recorded angle (the plugin's algorithm on the states it stepped on),
/// restarted where each trial's instance started.
fn replay_oscillator(angle: &[f64], trials: &[Trial], decimation: usize) -> Vec<(f64, f64)> {
    let dt = decimation as f64 * 1e-3;
    let fresh = || Oscillator::new(core::f64::consts::TAU, 20.0, 5.0);
    let mut o = fresh();
    let restarts: Vec<u64> = trials
        .iter()
        .skip(1)
        .map(|t| {
            t.start_cycle
                .saturating_sub(SHADOW_AND_FADE_STEPS * decimation as u64)
        })
        .collect();
    let mut next = 0;
    let mut out = Vec::with_capacity(angle.len() / decimation + 1);
    for (seq, &a) in angle.iter().enumerate().step_by(decimation) {
        if next < restarts.len() && seq as u64 >= restarts[next] {
            o = fresh();
            next += 1;
        }
        o.step(a, dt, 15);
        out.push((seq as f64 * 1e-3, o.omega));
    }
    out
}

/// Runs the bench.
pub fn run(ctx: &Context, opts: &Options) -> anyhow::Result<ExitCode> {
    let (json, plots) = (opts.json, opts.plots.as_deref());
    let conditions: Vec<&str> = if opts.conditions.is_empty() {
        CONDITIONS.iter().map(|c| c.0).collect()
    } else {
        for c in &opts.conditions {
            if !CONDITIONS.iter().any(|k| k.0 == c) {
                bail!("unknown condition {c:?}; the conditions are l-, l+, I-, I+, b-, b+, none");
            }
        }
        opts.conditions.iter().map(String::as_str).collect()
    };
    if opts.trial_s.is_nan() || opts.trial_s < 10.0 {
        bail!("--trial-s must be at least 10 (the analysis uses each trial's second half)");
    }
    let count = opts.participants.clamp(1, PARTICIPANTS.len());
    let scratch = Scratch::new("assistance-bench", format!("{}-asb", ctx.namespace))?;
    let work = scratch.path();
    tonus_ipc::signals::install();
    let started = std::time::Instant::now();
    let mut per_participant = Vec::new();
    let mut fig4: Option<(Curve, Curve)> = None;
    let mut worst_estimate_pct: f64 = 0.0;
    for (index, &(mass, length)) in PARTICIPANTS.iter().enumerate().take(count) {
        if !json {
            progress::report(
                index,
                count,
                started,
                &format!("participant {} of {count}", index + 1),
            );
        }
        let mut order: Vec<String> = conditions.iter().map(|s| s.to_string()).collect();
        tonus_control::seeded::shuffle(&mut order, 1000 + index as u64);
        let mut sequence = vec!["off".to_string()];
        for c in &order {
            sequence.push(c.clone());
            sequence.push("off".into());
        }
        let (trials, trace) = session(ctx, work, index, &sequence, (opts.trial_s, opts.backend))?;
        let angle = &trace["position_rad"];
        let freq = an::movement_frequency(angle, 1000.0);
        let osc = replay_oscillator(angle, &trials, 15);
        // Per trial: the second half's instantaneous frequencies and medians.
        let mut rows = Vec::new();
        for t in &trials {
            let (a, b) = (t.start_cycle as f64 * 1e-3, t.end_cycle as f64 * 1e-3);
            let half = 0.5 * (a + b);
            let f: Vec<f64> = freq
                .iter()
                .filter(|(ti, _)| *ti >= half && *ti < b)
                .map(|x| x.1)
                .collect();
            let o: Vec<f64> = osc
                .iter()
                .filter(|(ti, _)| *ti >= half && *ti < b)
                .map(|x| x.1)
                .collect();
            let (fm, om) = (an::median(&f), an::median(&o));
            let err = 100.0 * (om / fm - 1.0);
            worst_estimate_pct = worst_estimate_pct.max(err.abs());
            rows.push((t.clone(), f, fm, om, err));
        }
        let assisted = |c: &str| rows.iter().find(|r| r.0.condition == c);
        let predicted = |c: &str| {
            CONDITIONS.iter().find(|k| k.0 == c).map(|k| {
                an::predicted_resonance(mass, length, DAMPING_RATIO, KAPPA, k.1[0], k.1[1], k.1[2])
            })
        };
        let mut comparisons = Vec::new();
        for (a, b, a_higher) in COMPARISONS {
            if let (Some(ra), Some(rb)) = (assisted(a), assisted(b)) {
                let (_, p) = an::ranksums(&ra.1, &rb.1);
                let observed_higher = ra.2 > rb.2;
                comparisons.push(serde_json::json!({
                    "a": a, "b": b, "predicted": if a_higher { ">" } else { "<" },
                    "observed": if observed_higher { ">" } else { "<" },
                    "agrees": observed_higher == a_higher, "p": p,
                }));
            }
        }
        let median_of = |c: &str| assisted(c).map(|r| r.2);
        let sens =
            |m: &str, p: &str, change: f64| match (median_of(m), median_of("none"), median_of(p)) {
                (Some(a), Some(o), Some(b)) => Some(an::sensitivity(a, o, b, change)),
                _ => None,
            };
        let model =
            |m: &str, p: &str, change: f64| match (predicted(m), predicted("none"), predicted(p)) {
                (Some(a), Some(o), Some(b)) => Some(an::sensitivity(a, o, b, change)),
                _ => None,
            };
        if index == 0 {
            fig4 = Some((freq.clone(), osc.clone()));
        }
        per_participant.push(serde_json::json!({
            "body_mass_kg": mass,
            "forearm_length_m": length,
            "order": order,
            "trials": rows.iter().map(|r| serde_json::json!({
                "condition": r.0.condition,
                "start_s": r.0.start_cycle as f64 * 1e-3,
                "end_s": r.0.end_cycle as f64 * 1e-3,
                "median_frequency_rad_s": r.2,
                "oscillator_median_rad_s": r.3,
                "oscillator_error_pct": r.4,
                "predicted_resonance_rad_s": if r.0.condition == "off" {
                    Some(an::predicted_resonance(mass, length, DAMPING_RATIO, 0.0, 0.0, 0.0, 0.0))
                } else { predicted(&r.0.condition) },
            })).collect::<Vec<_>>(),
            "comparisons": comparisons,
            "s_l": sens("l-", "l+", 1.0), "s_i": sens("I-", "I+", 0.4), "s_b": sens("b-", "b+", 2.0),
            "model_s_l": model("l-", "l+", 1.0), "model_s_i": model("I-", "I+", 0.4), "model_s_b": model("b-", "b+", 2.0),
        }));
    }
    if !json {
        progress::finish();
    }

    let agreements = per_participant
        .iter()
        .flat_map(|p| p["comparisons"].as_array().cloned().unwrap_or_default())
        .filter(|c| c["agrees"] == true)
        .count();
    let tests: usize = per_participant
        .iter()
        .map(|p| p["comparisons"].as_array().map_or(0, |c| c.len()))
        .sum();
    let stat = |key: &str| {
        let v: Vec<f64> = per_participant
            .iter()
            .filter_map(|p| p[key].as_f64())
            .collect();
        if v.is_empty() {
            return None;
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = if v.len() > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Some((mean, sd / n.sqrt()))
    };
    let sensitivity = serde_json::json!({
        "s_l": stat("s_l").map(|s| s.0), "s_l_sem": stat("s_l").map(|s| s.1),
        "s_i": stat("s_i").map(|s| s.0), "s_i_sem": stat("s_i").map(|s| s.1),
        "s_b": stat("s_b").map(|s| s.0), "s_b_sem": stat("s_b").map(|s| s.1),
        "model_s_l": stat("model_s_l").map(|s| s.0),
        "model_s_i": stat("model_s_i").map(|s| s.0),
        "model_s_b": stat("model_s_b").map(|s| s.0),
    });
    let s = |k: &str| sensitivity[k].as_f64();
    let outcomes = match (s("s_l"), s("s_i"), s("s_b")) {
        (Some(l), Some(i), Some(b)) => serde_json::json!({
            "oscillator_error_below_5_pct": worst_estimate_pct < 5.0,
            "at_least_39_of_45_agree": tests == 45 && agreements >= 39,
            "s_l_negative_s_i_s_b_positive": l < 0.0 && i > 0.0 && b > 0.0,
            "s_b_smallest": b.abs() < l.abs() && b.abs() < i.abs(),
            "all_below_0_3": l.abs() < 0.3 && i.abs() < 0.3 && b.abs() < 0.3,
        }),
        _ => serde_json::json!({ "oscillator_error_below_5_pct": worst_estimate_pct < 5.0 }),
    };
    if json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "assistance",
                "backend": opts.backend.name(),
                "trial_s": opts.trial_s,
                "agreements": agreements,
                "tests": tests,
                "worst_oscillator_error_pct": worst_estimate_pct,
                "sensitivity": sensitivity,
                "participants": per_participant,
                "outcomes": outcomes,
            })
        );
    } else {
        print_report(
            opts.backend,
            &per_participant,
            agreements,
            tests,
            worst_estimate_pct,
            &sensitivity,
            &outcomes,
        );
    }
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir)?;
        if let Some((freq, osc)) = &fig4 {
            let measured = Series {
                label: "measured (zero crossings)",
                color: RGBColor(31, 119, 180),
                points: freq.clone(),
            };
            let estimated = Series {
                label: "adaptive oscillator",
                color: RGBColor(214, 39, 40),
                points: osc.iter().filter(|(t, _)| *t > 2.0).copied().collect(),
            };
            stacked(
                &dir.join("fig4-frequency.png"),
                1100,
                420,
                &[Panel {
                    title: "Participant 1: movement frequency, measured and estimated".into(),
                    x: "time (s)",
                    y: "frequency (rad/s)",
                    series: vec![measured, estimated],
                }],
            )
            .context("plotting Fig. 4")?;
        }
        let keys = ["s_l", "s_i", "s_b"];
        let measured: Vec<(f64, f64)> = keys
            .iter()
            .map(|k| {
                (
                    s(k).unwrap_or(f64::NAN),
                    s(&format!("{k}_sem")).unwrap_or(0.0),
                )
            })
            .collect();
        let model: Vec<(f64, f64)> = keys
            .iter()
            .map(|k| (s(&format!("model_{k}")).unwrap_or(f64::NAN), 0.0))
            .collect();
        plot::bars(
            &dir.join("fig6-sensitivity.png"),
            "Sensitivities of the movement frequency, eq. 14",
            "sensitivity",
            &["S_l (length)", "S_I (inertia)", "S_b (damping)"],
            &[
                (
                    "participants (mean ± SEM)",
                    RGBColor(31, 119, 180),
                    measured,
                ),
                ("model (eqs. 10-12)", RGBColor(214, 39, 40), model),
            ],
        )
        .context("plotting Fig. 6")?;
        if !json {
            println!("plots in {}", dir.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn print_report(
    backend: Backend,
    per: &[serde_json::Value],
    agreements: usize,
    tests: usize,
    worst: f64,
    sensitivity: &serde_json::Value,
    outcomes: &serde_json::Value,
) {
    println!(
        "bench assistance (lockstep, {}): the protocol of Sec. II-F with simulated participants",
        match backend {
            Backend::Direct => "the pendulum simulated directly",
            Backend::Canopen => "the pendulum's EPOS2 over CANopen, simulated on a virtual bus",
        }
    );
    for (i, p) in per.iter().enumerate() {
        println!(
            "  participant {} ({} kg, forearm {} m), order {}:",
            i + 1,
            p["body_mass_kg"],
            p["forearm_length_m"],
            p["order"]
                .as_array()
                .map(|o| o
                    .iter()
                    .filter_map(|c| c.as_str())
                    .collect::<Vec<_>>()
                    .join(" "))
                .unwrap_or_default()
        );
        println!(
            "    {:>6} {:>10} {:>11} {:>9} {:>10}",
            "trial", "ω (rad/s)", "oscillator", "error %", "model ω_r"
        );
        for t in p["trials"].as_array().into_iter().flatten() {
            println!(
                "    {:>6} {:>10.3} {:>11.3} {:>9.2} {:>10.3}",
                t["condition"].as_str().unwrap_or(""),
                t["median_frequency_rad_s"].as_f64().unwrap_or(f64::NAN),
                t["oscillator_median_rad_s"].as_f64().unwrap_or(f64::NAN),
                t["oscillator_error_pct"].as_f64().unwrap_or(f64::NAN),
                t["predicted_resonance_rad_s"].as_f64().unwrap_or(f64::NAN)
            );
        }
        let marks: Vec<String> = p["comparisons"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|c| {
                format!(
                    "ω{}{}ω{} {} p={:.0e}",
                    c["a"].as_str().unwrap_or(""),
                    c["predicted"].as_str().unwrap_or(""),
                    c["b"].as_str().unwrap_or(""),
                    if c["agrees"] == true { "✓" } else { "✗" },
                    c["p"].as_f64().unwrap_or(f64::NAN)
                )
            })
            .collect();
        println!("    Table I: {}", marks.join(", "));
    }
    println!("  directions as predicted: {agreements} of {tests} [paper: 39 of 45]");
    println!("  worst oscillator frequency error (second halves): {worst:.2} % [under 5 %]");
    let f = |k: &str| {
        sensitivity[k]
            .as_f64()
            .map(|v| format!("{v:+.3}"))
            .unwrap_or_else(|| "-".into())
    };
    println!(
        "  sensitivities (mean ± SEM) [model]: S_l {} ± {} [{}], S_I {} ± {} [{}], S_b {} ± {} [{}]",
        f("s_l"),
        f("s_l_sem"),
        f("model_s_l"),
        f("s_i"),
        f("s_i_sem"),
        f("model_s_i"),
        f("s_b"),
        f("s_b_sem"),
        f("model_s_b")
    );
    println!("  outcomes: {outcomes}");
}
