//! `tonus bench nesm`: the NESM-gamma paper's characterization (Sec. III-B,
//! Figs. 8-9) from our simulated exoskeleton, in lockstep through the real
//! processes, each run recorded and read back from its MCAP file (every
//! joint, every cycle).

use anyhow::{Context as _, bail};
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_bench_kit::plot::{Panel, Series, stacked};
use tonus_bench_kit::{Context, PaperBench, Scratch, progress};
use tonus_config::{Clock, SessionFile, Table, TrainerEntry, table};
use tonus_control::offline::median;
use tonus_control::spectral::Welch;
use tonus_supervisor::RunOptions;

/// `tonus bench nesm`.
pub const BENCH: PaperBench<Options> = PaperBench {
    name: "nesm",
    about: "NESM-gamma: step, chirp, transparency and the multi-joint tasks (Figs. 8-9)",
    run,
};

/// `tonus bench nesm`'s options.
#[derive(clap::Args)]
pub struct Options {
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write Fig. 8 and Fig. 9 style PNGs here.
    #[arg(long)]
    pub plots: Option<PathBuf>,
}

const JOINTS: [&str; 4] = ["sA/A", "sF/E", "sI/E", "eF/E"];
const SPEEDS_BPM: [f64; 3] = [22.0, 32.0, 42.0];
const ELBOW: usize = 3;

/// One recorded run, every joint.
#[derive(Default)]
struct Run {
    time_s: Vec<f64>,
    position: Vec<[f64; 4]>,
    /// From the commands, at the state they were computed from.
    desired: Vec<[f64; 4]>,
    /// Spring torque minus gravity compensation: the net torque on the person.
    estimated: Vec<[f64; 4]>,
}

fn joints(v: &serde_json::Value, key: &str) -> [f64; 4] {
    std::array::from_fn(|i| {
        v[key]
            .get(i)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0)
    })
}

fn read_recording(path: &Path) -> anyhow::Result<Run> {
    let mut states = std::collections::BTreeMap::new();
    let mut commands = std::collections::BTreeMap::new();
    tonus_recorder::reader::Recording::open(path)?.each(
        &["/state", "/command"],
        |topic, v, _| {
            if topic == "/state" {
                let seq = v["seq"].as_u64().unwrap_or(0);
                let t = v["time_s"].as_f64().unwrap_or(0.0);
                states.insert(seq, (t, joints(v, "position")));
            } else {
                let seq = v["state_seq"].as_u64().unwrap_or(0);
                commands.insert(
                    seq,
                    (joints(v, "desired_effort"), joints(v, "estimated_effort")),
                );
            }
        },
    )?;
    let mut run = Run::default();
    for (seq, (t, q)) in states {
        if let Some((d, e)) = commands.get(&seq) {
            run.time_s.push(t);
            run.position.push(q);
            run.desired.push(*d);
            run.estimated.push(*e);
        }
    }
    if run.time_s.is_empty() {
        bail!("{} holds no states with their commands", path.display());
    }
    Ok(run)
}

fn trial(
    ctx: &Context,
    work: &Path,
    tag: &str,
    behaviour: (&str, Table),
    operator: Table,
) -> anyhow::Result<Run> {
    let profile = ctx.profile("nesm-gamma.toml")?;
    let file = SessionFile::of(
        "nesm-bench",
        Clock::Lockstep,
        vec![
            TrainerEntry::new("nesm", &profile.display().to_string(), behaviour.0)
                .behaviour_table(behaviour.1)
                .operator(operator),
        ],
    );
    let dir = work.join(tag);
    std::fs::create_dir_all(&dir)?;
    let record = dir.join("run.mcap");
    let (session, opts) = ctx.generated_session(
        &dir.join("session.toml"),
        &file,
        format!("{}-nesm{tag}", ctx.namespace),
    )?;
    let opts = RunOptions {
        record: Some(record.clone()),
        ..opts
    };
    let summary = tonus_supervisor::run(&session, &opts)?;
    let t = summary.trainers.first().context("no trainer report")?;
    if let Some(d) = &t.driver
        && d.watchdog_trips + d.overspeed_trips + d.estops > 0
    {
        bail!(
            "trial {tag}: the driver faulted ({} watchdog, {} over-speed)",
            d.watchdog_trips,
            d.overspeed_trips
        );
    }
    if let Some(r) = &t.recorder
        && r.gaps.values().sum::<u64>() > 0
    {
        bail!("trial {tag}: the recording has gaps: {:?}", r.gaps);
    }
    read_recording(&record)
}

/// Least-squares amplitude and phase of the `f_hz` sinusoid in `x` over `t`.
fn sine_fit(t: &[f64], x: &[f64], f_hz: f64) -> (f64, f64) {
    let w = std::f64::consts::TAU * f_hz;
    let (mut ss, mut sc, mut cc, mut xs, mut xc, mut s1, mut c1, mut n, mut x1) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (&ti, &xi) in t.iter().zip(x) {
        let (s, c) = (w * ti).sin_cos();
        ss += s * s;
        sc += s * c;
        cc += c * c;
        xs += xi * s;
        xc += xi * c;
        s1 += s;
        c1 += c;
        n += 1.0;
        x1 += xi;
    }
    // Solve [ss sc s1; sc cc c1; s1 c1 n] [a b d] = [xs xc x1].
    let m = nalgebra::Matrix3::new(ss, sc, s1, sc, cc, c1, s1, c1, n);
    let r = nalgebra::Vector3::new(xs, xc, x1);
    let sol = m.lu().solve(&r).unwrap_or_else(nalgebra::Vector3::zeros);
    (
        (sol[0] * sol[0] + sol[1] * sol[1]).sqrt(),
        sol[1].atan2(sol[0]),
    )
}

/// `tonus bench nesm [--json] [--plots DIR]`.
pub fn run(ctx: &Context, options: &Options) -> anyhow::Result<ExitCode> {
    let (json, plots) = (options.json, options.plots.as_deref());
    let scratch = Scratch::new("nesm-bench", format!("{}-nesm", ctx.namespace))?;
    let work = scratch.path();
    tonus_ipc::signals::install();
    let total = 3 + 2 * SPEEDS_BPM.len();
    let started = std::time::Instant::now();
    let mut done = 0;
    let mut progress = |what: &str| {
        progress::report(done, total, started, what);
        done += 1;
    };
    let locked = |duration_s: f64| {
        table([
            ("kind", "locked".into()),
            ("duration_s", duration_s.into()),
            ("pose_deg", vec![20.0, 40.0, -20.0, -60.0].into()),
        ])
    };
    let elbow_signal = |parameters: Table| {
        let mut p = table([("joints", vec!["eF/E"].into())]);
        p.extend(parameters);
        ("torque-signal", p)
    };
    let transparency = || ("transparency", Table::new());

    // Step, elbow, 2 to 5 N·m, output locked (Fig. 8b).
    progress("step");
    let step = trial(
        ctx,
        work,
        "step",
        elbow_signal(table([
            ("base_nm", 2.0.into()),
            ("step_nm", 5.0.into()),
            ("step_at_s", 1.0.into()),
        ])),
        locked(2.0),
    )?;
    let at = step.time_s.iter().position(|t| *t >= 1.0).unwrap_or(0);
    let e: Vec<f64> = step.estimated.iter().map(|x| x[ELBOW]).collect();
    // The reference changes at the behaviour's first step on or after 1 s.
    let moved = (at..e.len())
        .find(|&k| step.desired[k][ELBOW] > 3.5)
        .unwrap_or(at);
    let (lo, hi) = (2.0, 5.0);
    let peak = e[moved..].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let overshoot_pct = 100.0 * (peak - hi) / (hi - lo);
    let cross = |level: f64| {
        (moved..e.len())
            .find(|&k| e[k] >= level)
            .map(|k| step.time_s[k])
    };
    let rise_time_s = match (cross(lo + 0.1 * (hi - lo)), cross(lo + 0.9 * (hi - lo))) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };

    // Chirp, 1 N·m, 0.01 to 10 Hz, output locked (Fig. 8c-d).
    progress("chirp");
    let chirp = trial(
        ctx,
        work,
        "chirp",
        elbow_signal(table([
            ("chirp_amplitude_nm", 1.0.into()),
            ("chirp_start_hz", 0.01.into()),
            ("chirp_end_hz", 10.0.into()),
            ("chirp_duration_s", 60.0.into()),
            ("chirp_at_s", 0.5.into()),
        ])),
        locked(60.5),
    )?;
    let (cd, ce): (Vec<f64>, Vec<f64>) = chirp
        .desired
        .iter()
        .zip(&chirp.estimated)
        .map(|(d, e)| (d[ELBOW], e[ELBOW]))
        .unzip();
    let welch = Welch::new(&cd, &ce, 1000.0, 4096);
    let h = welch.transfer();
    let coherence = welch.coherence();
    let bode: Vec<(f64, f64, f64)> = welch
        .freqs_hz
        .iter()
        .zip(&h)
        .zip(&coherence)
        .filter(|((f, _), c)| **f >= 0.2 && **f <= 10.5 && **c > 0.9)
        .map(|((f, h), _)| (*f, 20.0 * h.norm().log10(), h.arg().to_degrees()))
        .collect();
    let bandwidth_hz = bode.iter().find(|b| b.1 < -3.0).map(|b| b.0);
    let near10 = bode
        .iter()
        .min_by(|a, b| (a.0 - 10.0).abs().total_cmp(&(b.0 - 10.0).abs()))
        .copied()
        .unwrap_or((f64::NAN, f64::NAN, f64::NAN));
    let error_at_10hz_pct = 100.0 * (1.0 - 10f64.powf(near10.1 / 20.0)).abs();
    let lag_at_10hz_deg = -near10.2;

    // Transparency, elbow to a metronome 0.2-2 Hz (Fig. 8e-f).
    progress("transparency");
    let tr = trial(
        ctx,
        work,
        "transp",
        transparency(),
        table([("kind", "metronome".into())]),
    )?;
    let freqs: Vec<f64> = (1..=10).map(|i| 0.2 * i as f64).collect();
    let mut start = 0.0;
    let mut parasitic = Vec::new();
    let mut impedance = Vec::new();
    for f in &freqs {
        let end = start + 4.0 / f;
        let idx: Vec<usize> = (0..tr.time_s.len())
            .filter(|&k| tr.time_s[k] >= start + 1.0 / f && tr.time_s[k] < end)
            .collect();
        let t: Vec<f64> = idx.iter().map(|&k| tr.time_s[k]).collect();
        let q: Vec<f64> = idx.iter().map(|&k| tr.position[k][ELBOW]).collect();
        let tau: Vec<f64> = idx.iter().map(|&k| tr.estimated[k][ELBOW]).collect();
        let peak = tau.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let (aq, _) = sine_fit(&t, &q, *f);
        let (at_, _) = sine_fit(&t, &tau, *f);
        parasitic.push(peak);
        impedance.push(20.0 * (at_ / aq / 190.0).log10());
        start = end;
    }
    let impedance_db_at_2hz = *impedance.last().unwrap_or(&f64::NAN);

    // Multi-joint tasks at three speeds (Fig. 9).
    let mut residual = serde_json::Map::new();
    let mut fig9 = Vec::new();
    for task in ["circle", "pour"] {
        let mut per_speed = serde_json::Map::new();
        for bpm in SPEEDS_BPM {
            progress(&format!("{task} at {bpm} bpm"));
            let r = trial(
                ctx,
                work,
                &format!("{task}{bpm}"),
                transparency(),
                table([
                    ("kind", task.into()),
                    ("bpm", bpm.into()),
                    ("cycles", 10.into()),
                    ("pose_deg", vec![25.0, 45.0, -30.0, -50.0].into()),
                ]),
            )?;
            let period = 60.0 / bpm;
            let mut per_joint = Vec::new();
            for j in 0..4 {
                // Per cycle, the peak |parasitic torque|; the median over the last cycles.
                let mut peaks = Vec::new();
                for c in 2..10 {
                    let (a, b) = (c as f64 * period, (c + 1) as f64 * period);
                    let p = (0..r.time_s.len())
                        .filter(|&k| r.time_s[k] >= a && r.time_s[k] < b)
                        .map(|k| r.estimated[k][j].abs())
                        .fold(0.0f64, f64::max);
                    peaks.push(p);
                }
                per_joint.push(median(&peaks));
            }
            if (bpm - 22.0).abs() < 1e-9 || (bpm - 42.0).abs() < 1e-9 {
                fig9.push((task, bpm, r.time_s, r.estimated, period));
            }
            per_speed.insert(format!("{bpm}"), serde_json::json!(per_joint));
        }
        residual.insert(task.to_string(), serde_json::Value::Object(per_speed));
    }
    progress::report(total, total, started, "done");
    progress::finish();

    let at22_ok = ["circle", "pour"].iter().all(|task| {
        residual[*task]["22"]
            .as_array()
            .is_some_and(|a| a.iter().all(|v| v.as_f64().is_some_and(|x| x < 0.5)))
    });
    let growing = ["circle", "pour"].iter().all(|task| {
        (0..4).all(|j| {
            let at = |bpm: &str| residual[*task][bpm][j].as_f64().unwrap_or(f64::NAN);
            at("22") < at("32") && at("32") < at("42")
        })
    });
    let outcomes = serde_json::json!({
        "overshoot_5_to_15_pct": (5.0..=15.0).contains(&overshoot_pct),
        "rise_time_below_0_05_s": rise_time_s < 0.05,
        "no_3db_drop_below_10_hz": bandwidth_hz.is_none_or(|b| b >= 10.0),
        "residual_below_0_5_nm_at_22_bpm": at22_ok,
        "residual_grows_with_speed": growing,
    });
    let out = serde_json::json!({
        "bench": "nesm",
        "step": { "overshoot_pct": overshoot_pct, "rise_time_s": rise_time_s, "paper_overshoot_pct": 10.3, "paper_rise_time_s": "< 0.05" },
        "chirp": { "bandwidth_hz": bandwidth_hz, "error_at_10hz_pct": error_at_10hz_pct, "lag_at_10hz_deg": lag_at_10hz_deg,
                   "paper_error_at_10hz_pct": 13.4, "paper_lag_at_10hz_deg": 71.5 },
        "transparency": { "frequencies_hz": freqs, "parasitic_nm": parasitic, "impedance_db": impedance,
                          "impedance_db_at_2hz": impedance_db_at_2hz, "paper_impedance_db_at_2hz": -43.1 },
        "residual_nm": residual,
        "joints": JOINTS,
        "outcomes": outcomes,
    });
    if json {
        println!("{out}");
    } else {
        println!("bench nesm (lockstep): the elbow unit, then all four joints");
        println!(
            "  step 2 -> 5 N·m, output locked: overshoot {overshoot_pct:.1} % [paper 10.3 %], rise (10-90 %) {:.1} ms [paper < 50 ms]",
            rise_time_s * 1e3
        );
        println!(
            "  chirp 1 N·m, 0.01-10 Hz: -3 dB at {} [paper: none below 10 Hz]; at 10 Hz error {error_at_10hz_pct:.1} % [13.4 %], lag {lag_at_10hz_deg:.1} deg [71.5 deg]",
            bandwidth_hz.map_or("none below 10.5 Hz".to_string(), |b| format!("{b:.2} Hz"))
        );
        println!(
            "  transparency, elbow > 60 deg to a metronome: peak parasitic torque per frequency"
        );
        for (f, (p, z)) in freqs.iter().zip(parasitic.iter().zip(&impedance)) {
            println!("    {f:.1} Hz  {p:.3} N·m  normalized impedance {z:.1} dB");
        }
        println!(
            "    at 2 Hz: {impedance_db_at_2hz:.1} dB [paper -43.1 dB; parasitic above 1 N·m only near 2 Hz]"
        );
        println!(
            "  median peak parasitic torque, N·m ({}) [paper: < 0.5 at 22 bpm, growing with speed]",
            JOINTS.join(", ")
        );
        for task in ["circle", "pour"] {
            for bpm in SPEEDS_BPM {
                let v: Vec<String> = residual[task][format!("{bpm}")]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(|x| format!("{:.3}", x.as_f64().unwrap_or(f64::NAN)))
                    .collect();
                println!("    {task:<6} {bpm:.0} bpm: {}", v.join("  "));
            }
        }
        println!("  outcomes: {outcomes}");
    }
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir)?;
        let pts = |t: &[f64], x: Vec<f64>| t.iter().copied().zip(x).collect::<Vec<_>>();
        let blue = RGBColor(31, 119, 180);
        let red = RGBColor(214, 39, 40);
        let from = step.time_s.iter().position(|t| *t >= 0.8).unwrap_or(0);
        let to = step
            .time_s
            .iter()
            .position(|t| *t >= 1.4)
            .unwrap_or(step.time_s.len());
        let ts = &step.time_s[from..to];
        stacked(
            &dir.join("fig8b-step.png"),
            900,
            380,
            &[Panel {
                title: format!(
                    "Fig. 8b: step 2 -> 5 N·m, elbow, output locked (overshoot {overshoot_pct:.1} %)"
                ),
                x: "time (s)",
                y: "torque (N·m)",
                series: vec![
                    Series {
                        label: "desired",
                        color: blue,
                        points: pts(
                            ts,
                            step.desired[from..to].iter().map(|d| d[ELBOW]).collect(),
                        ),
                    },
                    Series {
                        label: "measured (spring − gravity)",
                        color: red,
                        points: pts(
                            ts,
                            step.estimated[from..to].iter().map(|d| d[ELBOW]).collect(),
                        ),
                    },
                ],
            }],
        )?;
        stacked(
            &dir.join("fig8cd-chirp.png"),
            1000,
            320,
            &[
                Panel {
                    title: "Fig. 8c: chirp 1 N·m, 0.01-10 Hz, elbow, output locked".into(),
                    x: "time (s)",
                    y: "torque (N·m)",
                    series: vec![
                        Series {
                            label: "desired",
                            color: blue,
                            points: pts(&chirp.time_s, cd.clone())
                                .into_iter()
                                .step_by(5)
                                .collect(),
                        },
                        Series {
                            label: "measured",
                            color: red,
                            points: pts(&chirp.time_s, ce.clone())
                                .into_iter()
                                .step_by(5)
                                .collect(),
                        },
                    ],
                },
                Panel {
                    title: "Fig. 8d: magnitude (Welch, coherence > 0.9)".into(),
                    x: "frequency (Hz)",
                    y: "dB",
                    series: vec![
                        Series {
                            label: "measured / desired",
                            color: blue,
                            points: bode.iter().map(|b| (b.0, b.1)).collect(),
                        },
                        Series {
                            label: "-3 dB",
                            color: red,
                            points: vec![(0.2, -3.0), (10.5, -3.0)],
                        },
                    ],
                },
                Panel {
                    title: "Fig. 8d: phase".into(),
                    x: "frequency (Hz)",
                    y: "deg",
                    series: vec![Series {
                        label: "measured / desired",
                        color: blue,
                        points: bode.iter().map(|b| (b.0, b.2)).collect(),
                    }],
                },
            ],
        )?;
        stacked(
            &dir.join("fig8ef-transparency.png"),
            1000,
            320,
            &[
                Panel {
                    title: "Fig. 8e: parasitic torque, elbow to a metronome 0.2-2 Hz".into(),
                    x: "time (s)",
                    y: "N·m",
                    series: vec![Series {
                        label: "spring − gravity compensation",
                        color: red,
                        points: pts(&tr.time_s, tr.estimated.iter().map(|e| e[ELBOW]).collect())
                            .into_iter()
                            .step_by(5)
                            .collect(),
                    }],
                },
                Panel {
                    title: "elbow angle".into(),
                    x: "time (s)",
                    y: "deg",
                    series: vec![Series {
                        label: "eF/E",
                        color: blue,
                        points: pts(
                            &tr.time_s,
                            tr.position.iter().map(|q| q[ELBOW].to_degrees()).collect(),
                        )
                        .into_iter()
                        .step_by(5)
                        .collect(),
                    }],
                },
                Panel {
                    title: "Fig. 8f: normalized impedance |τ/θ| / K_s".into(),
                    x: "frequency (Hz)",
                    y: "dB",
                    series: vec![Series {
                        label: "measured",
                        color: blue,
                        points: freqs
                            .iter()
                            .copied()
                            .zip(impedance.iter().copied())
                            .collect(),
                    }],
                },
            ],
        )?;
        let palette = [
            RGBColor(31, 119, 180),
            RGBColor(255, 127, 14),
            RGBColor(44, 160, 44),
            RGBColor(214, 39, 40),
        ];
        let mut panels = Vec::new();
        for (task, bpm, t, est, period) in &fig9 {
            let (a, b) = (5.0 * period, 6.0 * period);
            let idx: Vec<usize> = (0..t.len()).filter(|&k| t[k] >= a && t[k] < b).collect();
            panels.push(Panel {
                title: format!("Fig. 9b: {task} at {bpm:.0} bpm, one cycle: parasitic torque"),
                x: "time in the cycle (s)",
                y: "N·m",
                series: (0..4)
                    .map(|j| Series {
                        label: JOINTS[j],
                        color: palette[j],
                        points: idx.iter().map(|&k| (t[k] - a, est[k][j])).collect(),
                    })
                    .collect(),
            });
        }
        stacked(&dir.join("fig9b-residual.png"), 1000, 300, &panels)?;
        if !json {
            println!("plots in {}", dir.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
