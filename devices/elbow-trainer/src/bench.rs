//! `tonus bench ablation`: Table VI of the task-trainer paper from our
//! controller on our simulated trainer, in lockstep, through the real processes.

use crate::conditions::{CONDITIONS, Condition, Family};
use anyhow::Context as _;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_bench_kit::plot::{Panel, Series, read_csv, stacked};
use tonus_bench_kit::{Context, PaperBench, progress};
use tonus_config::{Clock, Isolation, SessionFile, TrainerEntry, table};
use tonus_supervisor::RunOptions;

/// `tonus bench ablation`.
pub const BENCH: PaperBench<Options> = PaperBench {
    name: "ablation",
    about: "Table VI of the task-trainer paper: tracking RMSE of four controller settings, 15 conditions",
    run,
};

/// `tonus bench ablation`'s options.
#[derive(clap::Args)]
pub struct Options {
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write Fig. 7 and Fig. 3 style PNGs here (needs every condition).
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Only these conditions, comma-separated labels as in the table
    /// ("LR UPDRS 2,Biceps SP MAS 1+"; default: all 15).
    #[arg(long, value_delimiter = ',')]
    pub conditions: Vec<String>,
    /// Keep the final setting's per-cycle traces here, one CSV per condition
    /// and trial (`LR_UPDRS_2-0.csv`: the controller's `--trace` columns).
    #[arg(long, value_name = "DIR")]
    pub traces: Option<PathBuf>,
    /// The sessions' passivity observer and controller: enforce (the
    /// default, as every session), observe or off.
    #[arg(long, value_enum, default_value_t = Passivity::Enforce)]
    pub passivity: Passivity,
}

/// `--passivity`, as a session's `[session] passivity`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Passivity {
    /// Neither observes nor acts.
    Off,
    /// Observes and reports.
    Observe,
    /// Keeps a passive behaviour passive.
    Enforce,
}

impl Passivity {
    fn mode(self) -> tonus_config::PassivityMode {
        match self {
            Passivity::Off => tonus_config::PassivityMode::Off,
            Passivity::Observe => tonus_config::PassivityMode::Observe,
            Passivity::Enforce => tonus_config::PassivityMode::Enforce,
        }
    }
}

/// The four controller settings of Table VI.
const SETTINGS: [(&str, bool, bool, bool); 4] = [
    ("C_FB", false, false, false),
    ("C_FB+C_FF", true, false, false),
    ("C_FB+C_FF+C_DOB", true, true, false),
    ("C_FB+C_FF+C_DOB(HG)", true, true, true),
];

/// Three examiners around "through the ROM within about 1 s": stretch time,
/// arm stiffness, arm damping.
const TRIALS: [(f64, f64, f64); 3] = [(0.9, 35.0, 1.8), (1.0, 40.0, 2.0), (1.1, 45.0, 2.2)];

/// Table VI: mean RMSE, N·m, per setting (biceps spasticity, rigidity).
fn paper(c: &Condition) -> Option<[f64; 4]> {
    Some(match (c.family, c.severity) {
        (Family::BicepsSpasticity, "1") => [0.36, 0.27, 0.19, 0.12],
        (Family::BicepsSpasticity, "1+") => [0.34, 0.26, 0.19, 0.12],
        (Family::BicepsSpasticity, "2") => [0.47, 0.39, 0.29, 0.21],
        (Family::BicepsSpasticity, "3") => [0.66, 0.41, 0.31, 0.24],
        (Family::LeadPipe, "1") => [0.14, 0.10, 0.08, 0.07],
        (Family::LeadPipe, "2") => [0.16, 0.11, 0.09, 0.07],
        (Family::LeadPipe, "3") => [0.16, 0.11, 0.10, 0.09],
        (Family::Cogwheel, "1") => [0.33, 0.17, 0.12, 0.09],
        (Family::Cogwheel, "2") => [0.29, 0.24, 0.16, 0.11],
        (Family::Cogwheel, "3") => [0.40, 0.34, 0.19, 0.13],
        _ => return None,
    })
}

/// The paper's error bound for the final setting, % of peak torque.
fn paper_bound(c: &Condition) -> f64 {
    match c.family {
        Family::LeadPipe => 2.5,
        Family::Cogwheel => 2.8,
        _ => 2.3,
    }
}

/// One condition under one setting.
#[derive(Debug, Clone, serde::Serialize)]
struct Cell {
    rmse_nm: f64,
    rmse_se_nm: f64,
    error_pct: f64,
    peak_nm: f64,
    trials_nm: Vec<f64>,
    /// Spasticity, final setting: the least RMSE the drive allows for the
    /// catch and release steps of these trials (`crate::floor`).
    #[serde(skip_serializing_if = "Option::is_none")]
    floor_nm: Option<f64>,
}

/// One trial's session: every chosen condition under every setting, each a
/// trainer of its own (`c{condition}-s{setting}`), all with the same examiner.
/// They run in execution groups: a trainer's simulation, controller and
/// behaviour are its own whatever shares its processes (`tests/groups.rs`),
/// and 60 trainers in four groups cost a fraction of 60 sessions.
fn session_file(
    profile: &Path,
    chosen: &[Condition],
    trial: (f64, f64, f64),
    passivity: Passivity,
) -> SessionFile {
    let mut trainers = Vec::new();
    for (ci, c) in chosen.iter().enumerate() {
        for (si, (_, ff, dob, hg)) in SETTINGS.iter().enumerate() {
            let mut entry = TrainerEntry::new(
                &trainer_id(ci, si),
                &profile.display().to_string(),
                c.behaviour,
            );
            for (k, v) in c.choices {
                entry = entry.set(k, *v);
            }
            trainers.push(
                entry
                    .operator(table([
                        ("kind", "examiner".into()),
                        ("stretch_time_s", trial.0.into()),
                        ("stiffness_nm_per_rad", trial.1.into()),
                        ("damping_nms_per_rad", trial.2.into()),
                        ("hold_s", 0.5.into()),
                        ("rest_s", 0.5.into()),
                        ("repetitions", 1.into()),
                    ]))
                    .controller(table([
                        ("feedforward", (*ff).into()),
                        ("disturbance_observer", (*dob).into()),
                        ("high_gain", (*hg).into()),
                    ])),
            );
        }
    }
    let mut file = SessionFile::of("ablation", Clock::Lockstep, trainers);
    file.session.isolation_written = Some(Isolation::Group);
    file.session.passivity = passivity.mode();
    file
}

fn trainer_id(condition: usize, setting: usize) -> String {
    format!("c{condition}-s{setting}")
}

/// One trial of one condition under one setting.
struct Trial {
    rmse_nm: f64,
    peak_nm: f64,
    floor_nm: Option<f64>,
}

/// Runs every condition (or those named in `--conditions`), setting and
/// trial; prints Table VI.
pub fn run(ctx: &Context, options: &Options) -> anyhow::Result<ExitCode> {
    let (json, plots, only) = (
        options.json,
        options.plots.as_deref(),
        options.conditions.as_slice(),
    );
    for name in only {
        if !CONDITIONS.iter().any(|c| c.label == name.trim()) {
            let labels: Vec<&str> = CONDITIONS.iter().map(|c| c.label).collect();
            anyhow::bail!(
                "unknown condition {name:?}; the conditions are: {}",
                labels.join(", ")
            );
        }
    }
    if plots.is_some() && !only.is_empty() {
        anyhow::bail!("--plots draws every behaviour and severity: run it without --conditions");
    }
    let chosen: Vec<Condition> = CONDITIONS
        .iter()
        .filter(|c| only.is_empty() || only.iter().any(|n| n.trim() == c.label))
        .copied()
        .collect();
    let profile = ctx.profile("elbow-trainer.toml")?;
    let elbow = crate::profile::ElbowProfile::load(&tonus_config::Source::read(&profile)?)?;
    let work = std::env::temp_dir().join(format!("tonus-ablation-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir)?;
    }
    if let Some(dir) = &options.traces {
        std::fs::create_dir_all(dir).with_context(|| format!("--traces {}", dir.display()))?;
    }
    tonus_ipc::signals::install();
    // trials[condition][setting]: one per examiner.
    let mut trials: Vec<Vec<Vec<Trial>>> = chosen
        .iter()
        .map(|_| SETTINGS.iter().map(|_| Vec::new()).collect())
        .collect();
    // Per condition: the periods the passivity controller acted in, and
    // the largest energy a behaviour gave the person, J.
    let mut passivity = vec![(0u64, f64::NEG_INFINITY); chosen.len()];
    let started = std::time::Instant::now();
    for (ti, trial) in TRIALS.iter().enumerate() {
        if tonus_ipc::signals::stop_requested() {
            anyhow::bail!("stopped");
        }
        let (session, opts) = ctx.generated_session(
            &work.join("session.toml"),
            &session_file(&profile, &chosen, *trial, options.passivity),
            format!("{}-abl{ti}", ctx.namespace),
        )?;
        // Every trainer's trace: the final setting's give the drive's floor
        // and the plots.
        let opts = RunOptions {
            trace_dir: Some(work.clone()),
            ..opts
        };
        let summary = tonus_supervisor::run(&session, &opts)?;
        // A figure from a run with an incident is not the simulated
        // device's: no trainer may have lost a role or its driver's report.
        // A notice of the machine's load is none (lockstep waits for
        // every step, however slowly the machine gives them).
        let lost: Vec<String> = summary
            .incidents
            .iter()
            .filter(|i| !i.load)
            .map(|i| format!("{} {}: {}", i.trainer, i.role, i.what))
            .chain(
                summary
                    .trainers
                    .iter()
                    .filter(|t| t.driver.is_none())
                    .map(|t| format!("{}: no driver report", t.id)),
            )
            .collect();
        if !lost.is_empty() {
            anyhow::bail!("trial {ti}'s run was not whole: {}", lost.join("; "));
        }
        for (ci, c) in chosen.iter().enumerate() {
            for (si, cell) in trials[ci].iter_mut().enumerate() {
                let id = trainer_id(ci, si);
                let ctl = summary
                    .trainers
                    .iter()
                    .find(|t| t.id == id)
                    .and_then(|t| t.controller.clone())
                    .with_context(|| format!("no controller report of {}", c.label))?;
                let p = &mut passivity[ci];
                p.0 += ctl.passivity.acted_cycles;
                p.1 = ctl
                    .passivity
                    .max_passive_energy_j
                    .iter()
                    .fold(p.1, |m, e| m.max(*e));
                let trace = work.join(format!("{id}.csv"));
                let floor_nm = if si == SETTINGS.len() - 1 {
                    let file = trace_file(&work, c.label, ti);
                    std::fs::rename(&trace, &file)?;
                    match c.family {
                        Family::BicepsSpasticity | Family::TricepsSpasticity => {
                            Some(floor_of(&file, &elbow, c.family)?)
                        }
                        _ => None,
                    }
                } else {
                    std::fs::remove_file(&trace)?;
                    None
                };
                cell.push(Trial {
                    // Spasticity in the stretching direction of its muscle only.
                    rmse_nm: match c.family {
                        Family::BicepsSpasticity => ctl.rmse_positive_nm[0],
                        Family::TricepsSpasticity => ctl.rmse_negative_nm[0],
                        _ => ctl.rmse_nm[0],
                    },
                    // % of the peak desired torque over the same samples (as
                    // the paper's "red curve in Fig. 3"): the muscle torque
                    // alone cannot be it, 0.07 N·m would be 3.5 % of LR UPDRS
                    // 1's 2 N·m where the paper reports < 2.5 %.
                    peak_nm: match c.family {
                        Family::BicepsSpasticity => ctl.peak_desired_positive_nm[0],
                        Family::TricepsSpasticity => ctl.peak_desired_negative_nm[0],
                        _ => ctl.peak_desired_positive_nm[0].max(ctl.peak_desired_negative_nm[0]),
                    },
                    floor_nm,
                });
            }
        }
        if !json {
            progress::report(
                ti + 1,
                TRIALS.len(),
                started,
                &format!("{} trainers", chosen.len() * SETTINGS.len()),
            );
        }
    }
    let table: Vec<(Condition, Vec<Cell>)> = chosen
        .iter()
        .zip(&trials)
        .map(|(c, settings)| (*c, settings.iter().map(|t| cell(t)).collect()))
        .collect();
    if !json {
        progress::finish();
    }
    let mut all_hold = true;
    let mut rows = Vec::new();
    for (c, cells) in &table {
        let falls = cells.windows(2).all(|w| w[1].rmse_nm < w[0].rmse_nm);
        let below = cells[3].error_pct < paper_bound(c);
        all_hold &= falls && below;
        rows.push((c, cells, falls, below));
    }
    if json {
        let conditions: Vec<serde_json::Value> = rows
            .iter()
            .zip(&passivity)
            .map(|((c, cells, falls, below), (acted, energy))| {
                let settings: serde_json::Map<String, serde_json::Value> = SETTINGS
                    .iter()
                    .zip(cells.iter())
                    .map(|((name, ..), cell)| {
                        (
                            name.to_string(),
                            serde_json::to_value(cell).unwrap_or_default(),
                        )
                    })
                    .collect();
                serde_json::json!({
                    "condition": c.label,
                    "drive_floor_pct": cells[3].floor_nm.map(|f| 100.0 * f / cells[3].peak_nm),
                    "settings": settings,
                    "paper_rmse_nm": paper(c),
                    "rmse_falls_with_each_part": falls,
                    "paper_bound_pct": paper_bound(c),
                    "final_below_paper_bound": below,
                    "passivity_acted_cycles": acted,
                    "passivity_max_energy_j": energy.is_finite().then_some(*energy),
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({ "bench": "ablation", "conditions": conditions, "all_outcomes_hold": all_hold })
        );
    } else {
        println!(
            "Table VI: torque tracking RMSE, mean (SE) over 3 trials, N·m; [paper]; final error as % of peak torque"
        );
        println!(
            "{:<18} {:>22} {:>22} {:>22} {:>22} {:>14}",
            "condition",
            SETTINGS[0].0,
            SETTINGS[1].0,
            SETTINGS[2].0,
            SETTINGS[3].0,
            "final % [paper]"
        );
        for (c, cells, falls, below) in &rows {
            let p = paper(c);
            let mut line = format!("{:<18}", c.label);
            for (i, cell) in cells.iter().enumerate() {
                let pv = p
                    .map(|p| format!("[{:.2}]", p[i]))
                    .unwrap_or_else(|| "[ - ]".into());
                line += &format!(" {:>7.3} ({:.3}) {:>6}", cell.rmse_nm, cell.rmse_se_nm, pv);
            }
            line += &format!(" {:>6.2} [<{}]", cells[3].error_pct, paper_bound(c));
            if !falls {
                line += "  (not falling)";
            }
            if !below {
                line += &format!("  (above {} %)", paper_bound(c));
            }
            if let Some(f) = cells[3].floor_nm {
                line += &format!(
                    "  drive floor {f:.3} N·m = {:.1} %",
                    100.0 * f / cells[3].peak_nm
                );
            }
            println!("{line}");
        }
        if rows
            .iter()
            .any(|(_, cells, ..)| cells[3].floor_nm.is_some())
        {
            println!(
                "drive floor: the least RMSE any controller reaches for the catch and release steps on this \
                 drive, (23/60) A² T per step of A over the window, T = 2 sqrt(A / R) the bang-bang time, \
                 R = {:.0} N·m/s² (eq. 13's numerator x the peak geared torque)",
                crate::floor::acceleration_max(&elbow)
            );
        }
        println!(
            "outcomes: RMSE falls with each part and final error below the paper's bound (2.3 % SP, 2.5 % LR, 2.8 % CR) for every condition: {}",
            if all_hold { "yes" } else { "no" }
        );
    }
    if let Some(dir) = &options.traces {
        for e in std::fs::read_dir(&work)?.flatten() {
            if e.path().extension().is_some_and(|x| x == "csv") {
                std::fs::copy(e.path(), dir.join(e.file_name()))
                    .with_context(|| format!("--traces {}", dir.display()))?;
            }
        }
    }
    if let Some(dir) = plots {
        plot_fig7(&work, dir)?;
        plot_fig3(&work, dir)?;
        if !json {
            println!("plots in {}", dir.display());
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    Ok(ExitCode::SUCCESS)
}

const BLUE: RGBColor = RGBColor(31, 119, 180);
const RED: RGBColor = RGBColor(214, 39, 40);
const GREY: RGBColor = RGBColor(90, 90, 90);
const PALETTE: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];

/// A setting's figures over its trials: mean RMSE with its standard error,
/// as % of the mean peak.
fn cell(trials: &[Trial]) -> Cell {
    let n = trials.len() as f64;
    let rmses: Vec<f64> = trials.iter().map(|t| t.rmse_nm).collect();
    let mean = rmses.iter().sum::<f64>() / n;
    let sd = (rmses.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let peak = trials.iter().map(|t| t.peak_nm).sum::<f64>() / n;
    let floors: Vec<f64> = trials.iter().filter_map(|t| t.floor_nm).collect();
    Cell {
        rmse_nm: mean,
        rmse_se_nm: sd / n.sqrt(),
        error_pct: 100.0 * mean / peak,
        peak_nm: peak,
        trials_nm: rmses,
        floor_nm: (!floors.is_empty()).then(|| floors.iter().sum::<f64>() / floors.len() as f64),
    }
}

fn trace_file(work: &Path, label: &str, trial: usize) -> PathBuf {
    work.join(format!(
        "{}-{trial}.csv",
        label.replace(' ', "_").replace('+', "plus")
    ))
}

/// The drive's floor for one spasticity trial's trace: the catch and release
/// steps inside the samples the RMSE counts, over their duration.
fn floor_of(
    file: &Path,
    elbow: &crate::profile::ElbowProfile,
    family: Family,
) -> anyhow::Result<f64> {
    use crate::floor;
    let cols = read_csv(file)?;
    let col = |name: &str| {
        cols.get(name)
            .with_context(|| format!("{}: no column {name}", file.display()))
    };
    let (t, pos, vel, beh) = (
        col("time_s")?,
        col("position_rad")?,
        col("velocity_rad_s")?,
        col("behaviour_torque_nm")?,
    );
    let limits = elbow.joint_limits();
    let counts = |k: usize| {
        let direction = match family {
            Family::TricepsSpasticity => vel[k] < 0.0,
            _ => vel[k] > 0.0,
        };
        direction && limits.in_motion(pos[k], vel[k])
    };
    let period = if t.len() > 1 { t[1] - t[0] } else { 1e-3 };
    let window: Vec<usize> = (1..beh.len()).filter(|&k| counts(k)).collect();
    let steps = floor::steps(window.iter().map(|&k| beh[k] - beh[k - 1]));
    Ok(floor::floor_rmse(
        &steps,
        floor::acceleration_max(elbow),
        window.len() as f64 * period,
    ))
}

/// Fig. 7: desired vs estimated user torque and the elbow angle, one trial per behaviour.
fn plot_fig7(work: &Path, dir: &Path) -> anyhow::Result<()> {
    for label in [
        "Healthy",
        "LR UPDRS 2",
        "CR UPDRS 2",
        "Biceps SP MAS 2",
        "Triceps SP MAS 2",
    ] {
        let cols = read_csv(&trace_file(work, label, 1))?;
        let t = &cols["time_s"];
        let pick = |name: &str| {
            t.iter()
                .copied()
                .zip(cols[name].iter().copied())
                .collect::<Vec<_>>()
        };
        let angle: Vec<(f64, f64)> = t
            .iter()
            .copied()
            .zip(cols["position_rad"].iter().map(|a| a.to_degrees()))
            .collect();
        let file = dir.join(format!(
            "fig7-{}.png",
            label.to_lowercase().replace(' ', "-").replace('+', "plus")
        ));
        stacked(
            &file,
            900,
            320,
            &[
                Panel {
                    title: format!("{label}: user torque, C_FB+C_FF+C_DOB(HG)"),
                    x: "time (s)",
                    y: "torque (N·m)",
                    series: vec![
                        Series {
                            label: "desired",
                            color: RED,
                            points: pick("desired_torque_nm"),
                        },
                        Series {
                            label: "estimated",
                            color: BLUE,
                            points: pick("estimated_torque_nm"),
                        },
                    ],
                },
                Panel {
                    title: "elbow angle".into(),
                    x: "time (s)",
                    y: "angle (deg)",
                    series: vec![Series {
                        label: "angle",
                        color: GREY,
                        points: angle,
                    }],
                },
            ],
        )?;
    }
    Ok(())
}

/// Fig. 3: muscle torque profiles across severities, per behaviour.
fn plot_fig3(work: &Path, dir: &Path) -> anyhow::Result<()> {
    let families: [(&str, &[&str]); 4] = [
        (
            "Lead-pipe rigidity",
            &["LR UPDRS 1", "LR UPDRS 2", "LR UPDRS 3"],
        ),
        (
            "Cogwheel rigidity",
            &["CR UPDRS 1", "CR UPDRS 2", "CR UPDRS 3"],
        ),
        (
            "Biceps spasticity",
            &[
                "Biceps SP MAS 1",
                "Biceps SP MAS 1+",
                "Biceps SP MAS 2",
                "Biceps SP MAS 3",
            ],
        ),
        (
            "Triceps spasticity",
            &[
                "Triceps SP MAS 1",
                "Triceps SP MAS 1+",
                "Triceps SP MAS 2",
                "Triceps SP MAS 3",
            ],
        ),
    ];
    let mut panels = Vec::new();
    for (title, labels) in families {
        let mut series = Vec::new();
        for (i, label) in labels.iter().enumerate() {
            let cols = read_csv(&trace_file(work, label, 1))?;
            // The muscle tone the trainee feels, τ_muscle = −τ_behaviour.
            let points = cols["time_s"]
                .iter()
                .copied()
                .zip(cols["behaviour_torque_nm"].iter().map(|b| -b))
                .collect();
            series.push(Series {
                label,
                color: PALETTE[i % PALETTE.len()],
                points,
            });
        }
        panels.push(Panel {
            title: format!("{title}: muscle tone over one stretch and return"),
            x: "time (s)",
            y: "tau_muscle (N·m)",
            series,
        });
    }
    stacked(&dir.join("fig3-profiles.png"), 900, 300, &panels)
}
