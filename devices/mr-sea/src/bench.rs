//! `tonus bench mr-sea`: the MR-SEA paper's figures from our simulated actuator,
//! in lockstep through the real processes.

use crate::analysis as an;
use anyhow::Context as _;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_bench_kit::plot::read_csv;
use tonus_bench_kit::{Context, PaperBench, plot, progress};
use tonus_config::{Clock, SessionFile, Table, TrainerEntry, table};
use tonus_supervisor::RunOptions;

/// `tonus bench mr-sea`.
pub const BENCH: PaperBench<Options> = PaperBench {
    name: "mr-sea",
    about: "The MR-SEA: zero-force impedance, backdrive force, stiffness bandwidth, coupled stability",
    run,
};

/// `tonus bench mr-sea`'s options.
#[derive(clap::Args)]
pub struct Options {
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write a Fig. 9 style PNG here.
    #[arg(long)]
    pub plots: Option<PathBuf>,
}

/// The stiffness experiment's k_V / k_S.
pub const KV_OVER_KS: [f64; 7] = [0.1, 0.25, 0.5, 0.75, 0.9, 1.1, 1.25];

/// One run of the actuator under a behaviour and a hand pattern.
pub struct Trial {
    /// The controller's trace, by column.
    pub trace: BTreeMap<String, Vec<f64>>,
    /// Driver faults (watchdog, over-speed, e-stop) during the run.
    pub faults: u64,
}

fn profile_path(ctx: &Context) -> anyhow::Result<PathBuf> {
    ctx.profile("mr-sea.toml")
}

/// A behaviour: its plugin's name and its parameters.
pub type Behaviour = (&'static str, Table);

/// Runs one trial.
pub fn trial(
    ctx: &Context,
    work: &Path,
    tag: &str,
    behaviour: &Behaviour,
    hand: Table,
    controller: Table,
    seconds: f64,
) -> anyhow::Result<Trial> {
    let profile = profile_path(ctx)?;
    let mut operator = table([("kind", "hand".into()), ("duration_s", seconds.into())]);
    operator.extend(hand);
    let file = SessionFile::of(
        "mr-sea-bench",
        Clock::Lockstep,
        vec![
            TrainerEntry::new("mr-sea", &profile.display().to_string(), behaviour.0)
                .behaviour_table(behaviour.1.clone())
                .operator(operator)
                .controller(controller),
        ],
    );
    let dir = work.join(tag);
    std::fs::create_dir_all(&dir)?;
    let (session, opts) = ctx.generated_session(
        &dir.join("session.toml"),
        &file,
        format!("{}-mrs{}", ctx.namespace, tag.replace('.', "")),
    )?;
    let opts = RunOptions {
        trace_dir: Some(dir.clone()),
        ..opts
    };
    let summary = tonus_supervisor::run(&session, &opts)?;
    let faults = summary
        .trainers
        .iter()
        .filter_map(|t| t.driver.as_ref())
        .map(|d| d.watchdog_trips + d.overspeed_trips + d.estops)
        .sum();
    Ok(Trial {
        trace: read_csv(&dir.join("mr-sea.csv"))?,
        faults,
    })
}

/// Highest frequency the linear model's bandwidth is looked for at, Hz.
const MODEL_MAX_HZ: f64 = 200.0;

/// One k_V's stiffness estimate, for Fig. 9.
struct Curve {
    kv_over_ks: f64,
    /// (frequency Hz, |K_V| / k_V dB) at the coherent grid points.
    points: Vec<(f64, f64)>,
    /// The paper's linear model at the same k_V (low-speed loop).
    model: an::LinearStiffness,
}

/// Fig. 9 of the paper as |K_V| / k_V: every k_V's coherent points, the paper's linear model
/// beside each as a thin dashed line, the ±3 dB band, and the paper's
/// bandwidths (4 Hz at low k_V, 8-9 Hz at high).
fn fig9(path: &Path, curves: &[Curve]) -> anyhow::Result<()> {
    plot::init_font()?;
    let palette = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
    ];
    let (f0, f1) = (0.1f64, 100.0f64);
    let root = BitMapBackend::new(path, (1000, 620)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "MR-SEA Fig. 9: |K_V(f)| / k_V, coherence > 0.8 (dashed: the paper's linear model, 15 Hz loop)",
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d((f0..f1).log_scale(), -6.0f64..32.0)?;
    chart
        .configure_mesh()
        .x_desc("frequency (Hz)")
        .y_desc("|K_V| / k_V (dB)")
        .label_style(("sans-serif", 13))
        .draw()?;
    // The paper's bandwidths: 4 Hz at low k_V, the 8-9 Hz band at high.
    let grey = RGBColor(120, 120, 120);
    chart.draw_series(std::iter::once(Rectangle::new(
        [(8.0, -6.0), (9.0, 32.0)],
        RGBColor(200, 200, 200).mix(0.5).filled(),
    )))?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(4.0, -6.0), (4.0, 32.0)],
            grey.stroke_width(2),
        )))?
        .label("paper: 4 Hz (low k_V), 8-9 Hz band (high k_V)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], grey.stroke_width(2)));
    for level in [3.0, -3.0] {
        chart.draw_series(DashedLineSeries::new(
            vec![(f0, level), (f1, level)],
            6,
            4,
            BLACK.stroke_width(1),
        ))?;
    }
    for (i, c) in curves.iter().enumerate() {
        let color = palette[i % palette.len()];
        let points: Vec<(f64, f64)> = c
            .points
            .iter()
            .filter(|(f, _)| *f >= f0)
            .map(|&(f, d)| (f, d.clamp(-6.0, 32.0)))
            .collect();
        chart
            .draw_series(LineSeries::new(
                points.iter().copied(),
                color.stroke_width(2),
            ))?
            .label(format!("k_V = {} k_S", c.kv_over_ks))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
        let model: Vec<(f64, f64)> = (0..=300)
            .map(|k| f0 * (f1 / f0).powf(k as f64 / 300.0))
            .map(|f| (f, c.model.db_over_kv(f).clamp(-6.0, 32.0)))
            .collect();
        chart.draw_series(DashedLineSeries::new(model, 4, 4, color.stroke_width(1)))?;
    }
    plot::legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    root.present().context("writing the PNG")?;
    Ok(())
}

/// The loop period of the profile, s.
const DT_S: f64 = 1e-3;
/// Samples skipped at the start of every trace (the hand's first touch).
const SKIP: usize = 500;

/// Runs the whole bench.
pub fn run(ctx: &Context, options: &Options) -> anyhow::Result<ExitCode> {
    let (json, plots) = (options.json, options.plots.as_deref());
    let profile = tonus_config::Source::read(profile_path(ctx)?)
        .and_then(|src| crate::profile::MrSeaProfile::load(&src))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    anyhow::ensure!(
        (profile.device.period_s() - DT_S).abs() < 1e-12,
        "the bench expects the profile's 1 kHz loop"
    );
    let ks = profile.spring.stiffness_n_per_m.get();
    let work = std::env::temp_dir().join(format!("tonus-mr-sea-bench-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;
    tonus_ipc::signals::install();
    let started = std::time::Instant::now();
    let total = 2 + 3 * KV_OVER_KS.len();
    let mut done = 0;
    let mut step = |what: &str| {
        done += 1;
        if !json {
            progress::report(done, total, started, what);
        }
    };
    // A measurement is only a figure of the controller if the driver never
    // took the output away.
    let measure = |tag: &str,
                   behaviour: &Behaviour,
                   hand: Table,
                   controller: Table,
                   seconds: f64| {
        let t = trial(ctx, &work, tag, behaviour, hand, controller, seconds)?;
        if t.faults > 0 {
            anyhow::bail!(
                "trial {tag}: the driver faulted {} time(s); its figures would not be the controller's",
                t.faults
            );
        }
        Ok(t.trace)
    };
    // 1. Zero-force mode under sines (Table II).
    let transparency: Behaviour = ("transparency", Table::new());
    let zf = measure(
        "zf",
        &transparency,
        table([("pattern", "sines".into())]),
        Table::new(),
        24.0,
    )?;
    let resisting: Vec<f64> = zf["estimated_force_n"].iter().map(|f| -f).collect();
    let fit = an::fit_zero_force(&zf["velocity_m_s"], &resisting, DT_S, SKIP);
    let fit_l = an::fit_zero_force(&zf["velocity_m_s"], &zf["interaction_force_n"], DT_S, SKIP);
    // The paper's figure (Sec. V): the user-side model at 10 cm/s.
    let backdrive_model = fit_l.f_static + fit_l.b_eq * 0.1;
    step("zero-force fit");
    // 2. Backdrive at 10 cm/s.
    let bd = measure(
        "bd",
        &transparency,
        table([
            ("pattern", "constant-speed".into()),
            ("peak_speed_m_s", 0.1.into()),
            ("amplitude_m", 0.015.into()),
            ("stiffness_n_per_m", 3000.0.into()),
        ]),
        Table::new(),
        8.0,
    )?;
    let backdrive_cruise = an::max_force_at_speed(
        &bd["velocity_m_s"],
        &bd["estimated_force_n"],
        DT_S,
        0.1,
        SKIP,
    );
    step("backdrive");
    // 3. Stiffness mode, scheduled and fixed gain; 4. step release.
    let mut stiffness = Vec::new();
    let mut curves = Vec::new();
    for (i, r) in KV_OVER_KS.iter().enumerate() {
        let kv = r * ks;
        let beh: Behaviour = (
            "virtual-spring",
            table([
                ("stiffness_n_per_m", kv.into()),
                ("rest_position_m", 0.0.into()),
            ]),
        );
        let hand = || {
            table([
                ("pattern", "mixed".into()),
                ("amplitude_m", 0.01.into()),
                ("stiffness_n_per_m", 1500.0.into()),
            ])
        };
        let scheduling = |on: bool| table([("gain_scheduling", on.into())]);
        let t = measure(&format!("s{i}"), &beh, hand(), scheduling(true), 24.0)?;
        let sched = an::stiffness_response(
            &t["position_m"][SKIP..],
            &t["estimated_force_n"][SKIP..],
            1.0 / DT_S,
        );
        let bw = an::bandwidth(&sched, kv);
        let coherent_to = sched.last().map_or(0.0, |p| p.0);
        // How fast the controller asked the motor to run: which of the
        // velocity loop's regimes (15 Hz to 75 rpm, 3.5 Hz above 125 rpm)
        // the trial exercised. The controller's own law on the trace.
        let controller = crate::controller::MrSeaController::new(&profile);
        let rpm_per_m_s = 60.0 / (std::f64::consts::TAU * profile.motor.pulley_radius_m.get());
        let command_rpm: Vec<f64> = t["estimated_force_n"][SKIP..]
            .iter()
            .zip(&t["desired_force_n"][SKIP..])
            .map(|(f_s, f_des)| {
                controller.step(*f_s, *f_des, Some(kv)).unwrap_or(0.0) * rpm_per_m_s
            })
            .collect();
        let command_rpm_p95 = an::abs_quantile(&command_rpm, 0.95);
        let slider_m_s_p95 = an::abs_quantile(&t["velocity_m_s"][SKIP..], 0.95);
        // The paper's linear model with its loop at each regime.
        let linear = |loop_hz: f64| an::LinearStiffness {
            ks_n_per_m: ks,
            kv_n_per_m: kv,
            kpf_m_per_ns: profile.kpf(Some(kv)),
            loop_hz: Some(loop_hz),
        };
        let model_low = linear(profile.motor.compensated_low_hz.get());
        let model_high = linear(profile.motor.compensated_high_hz.get());
        step(&format!("k_V {r} k_S scheduled"));
        let t = measure(&format!("f{i}"), &beh, hand(), scheduling(false), 24.0)?;
        let fixed = an::stiffness_response(
            &t["position_m"][SKIP..],
            &t["estimated_force_n"][SKIP..],
            1.0 / DT_S,
        );
        let bw_fixed = an::bandwidth(&fixed, kv);
        step(&format!("k_V {r} k_S fixed gain"));
        let rel = trial(
            ctx,
            &work,
            &format!("r{i}"),
            &beh,
            table([
                ("pattern", "step-release".into()),
                ("force_n", 8.0.into()),
                ("release_s", 1.0.into()),
            ]),
            scheduling(true),
            4.0,
        )?;
        let (ts, x) = (&rel.trace["time_s"], &rel.trace["position_m"]);
        let end = ts.last().copied().unwrap_or(0.0);
        let after = an::peak_to_peak(ts, x, 1.0, 1.5);
        let last = an::peak_to_peak(ts, x, end - 1.0, end);
        // No sustained oscillation: the last second's motion is small and a
        // fraction of what the release caused; and no fault stopped it.
        let stable = rel.faults == 0 && (last < 0.2e-3 || last < 0.1 * after);
        step(&format!("k_V {r} k_S step release"));
        curves.push(Curve {
            kv_over_ks: *r,
            points: sched
                .iter()
                .map(|(f, m)| (*f, 20.0 * (m / kv).log10()))
                .collect(),
            model: model_low,
        });
        // Within 3 dB over the whole coherent range: the bandwidth is at
        // least that range, and the JSON says so.
        stiffness.push(serde_json::json!({
            "kv_over_ks": r,
            "bandwidth_hz": bw.unwrap_or_else(|f| f),
            "bandwidth_is_lower_bound": bw.is_err(),
            "coherent_to_hz": coherent_to,
            "response_db_over_kv": sched.iter().map(|(f, m)| [*f, 20.0 * (m / kv).log10()]).collect::<Vec<_>>(),
            "command_rpm_p95": command_rpm_p95,
            "slider_speed_p95_m_s": slider_m_s_p95,
            "linear_model_bandwidth_hz": {
                "loop_low_speed": model_low.bandwidth_hz(MODEL_MAX_HZ),
                "loop_high_speed": model_high.bandwidth_hz(MODEL_MAX_HZ),
            },
            "bandwidth_fixed_gain_hz": bw_fixed.unwrap_or_else(|f| f),
            "bandwidth_fixed_gain_is_lower_bound": bw_fixed.is_err(),
            "stable": stable,
            "release_p2p_first_half_s_m": after,
            "release_p2p_last_s_m": last,
            "release_faults": rel.faults,
        }));
    }
    if !json {
        progress::finish();
    }
    let _ = std::fs::remove_dir_all(&work);
    // A lower bound counts as unbounded: the magnitude never left 3 dB.
    let bw = |i: usize, key: &str| {
        let lower = stiffness[i][format!("{}_is_lower_bound", key.trim_end_matches("_hz"))] == true;
        if lower {
            f64::INFINITY
        } else {
            stiffness[i][key].as_f64().unwrap_or(0.0)
        }
    };
    let outcomes = serde_json::json!({
        "b_eq_within_15pct_of_8_33_to_8_81": fit.b_eq >= 8.33 * 0.85 && fit.b_eq <= 8.81 * 1.15,
        "backdrive_below_1_5_n": backdrive_model < 1.5,
        // Growth within the estimate's 5 % scatter.
        "bandwidth_grows_with_kv": (1..stiffness.len()).all(|i| bw(i, "bandwidth_hz") >= 0.95 * bw(i - 1, "bandwidth_hz")),
        "at_least_3_hz_at_0_1_ks": bw(0, "bandwidth_hz") >= 3.0,
        "at_least_6_hz_at_0_9_ks": bw(4, "bandwidth_hz") >= 6.0,
        "scheduling_beats_fixed_at_0_1_ks": bw(0, "bandwidth_hz") > bw(0, "bandwidth_fixed_gain_hz"),
        "stable_up_to_1_25_ks": stiffness.iter().all(|s| s["stable"] == true),
    });
    if json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "mr-sea",
                "b_eq_ns_per_m": fit.b_eq,
                "f_static_n": fit.f_static,
                "m_eq_kg": fit.m_eq,
                "b_eq_mass_model_ns_per_m": fit.b_eq_mass_model,
                "max_backdrive_n": backdrive_model,
                "max_backdrive_cruise_n": backdrive_cruise,
                "user_side": {
                    "b_eq_ns_per_m": fit_l.b_eq,
                    "f_static_n": fit_l.f_static,
                    "m_eq_kg": fit_l.m_eq,
                },
                "stiffness": stiffness,
                "outcomes": outcomes,
            })
        );
    } else {
        println!("bench mr-sea (lockstep): figures beside the paper's");
        println!("  zero-force mode, k_pf = 0.12 m/(s·N) (Table II):");
        println!(
            "    b_eq      {:6.2} N·s/m   [model 8.33, measured 8.81]",
            fit.b_eq
        );
        println!("    F_static  {:6.2} N       [0.18]", fit.f_static);
        println!(
            "    m_eq      {:6.3} kg      [0.26] (mass-damper model, b_eq {:.2})",
            fit.m_eq, fit.b_eq_mass_model
        );
        println!(
            "              the velocity loop's lag renders tau/k_pf - 1/(k_pf^2 k_S): 0.070 kg at 15 Hz \
             (to 75 rpm), 0.361 kg at 3.5 Hz (above 125 rpm); where between, the hand's speeds decide"
        );
        println!("  user side (hand force F_L, the paper's Z_L row):");
        println!(
            "    b_eq      {:6.2} N·s/m   [8.3]   F_static {:5.2} N [0.62]   m_eq {:5.3} kg [0.30]",
            fit_l.b_eq, fit_l.f_static, fit_l.m_eq
        );
        println!(
            "  largest backdriving force at 10 cm/s, F_static + b_eq 0.1 m/s of F_L: {backdrive_model:.2} N [under 1.5 N]"
        );
        println!(
            "  measured while cruising at 10 cm/s after 0.15 s reversals: {backdrive_cruise:.2} N \
             (not in the paper: the 3.5 Hz high-speed loop and the 170 rpm = 0.113 m/s ceiling)"
        );
        println!(
            "  stiffness bandwidth, Hz: the first 3 dB departure of |K_V|/k_V among the coherent points, \
             or \"> f\" when it stays within 3 dB up to the highest coherent frequency f"
        );
        println!(
            "  [paper: ~4 at low k_V, 8-9 at high; fixed gain at 0.1 k_S: 1.5]; the paper's linear model \
             (eq. 5, 7) with its loop at {:.0} Hz (to 75 rpm) and {:.1} Hz (above 125 rpm):",
            profile.motor.compensated_low_hz.get(),
            profile.motor.compensated_high_hz.get()
        );
        println!(
            "    {:>8} {:>10} {:>11} {:>10} {:>10} {:>10} {:>10} {:>10} {:>7}",
            "k_V/k_S",
            "scheduled",
            "fixed gain",
            "coherent",
            "model lo",
            "model hi",
            "command",
            "slider",
            "stable"
        );
        println!(
            "    {:>8} {:>10} {:>11} {:>10} {:>10} {:>10} {:>10} {:>10} {:>7}",
            "", "", "", "to, Hz", "Hz", "Hz", "rpm p95", "m/s p95", ""
        );
        for s in &stiffness {
            let f = |key: &str| {
                let v = s[key].as_f64().unwrap_or(0.0);
                let lower = s[format!("{}_is_lower_bound", key.trim_end_matches("_hz"))] == true;
                if lower {
                    format!("> {v:.1}")
                } else {
                    format!("{v:.2}")
                }
            };
            let model = |key: &str| {
                s["linear_model_bandwidth_hz"][key]
                    .as_f64()
                    .map_or_else(|| "none".to_string(), |v| format!("{v:.2}"))
            };
            println!(
                "    {:>8} {:>10} {:>11} {:>10.1} {:>10} {:>10} {:>10.0} {:>10.3} {:>7}",
                s["kv_over_ks"],
                f("bandwidth_hz"),
                f("bandwidth_fixed_gain_hz"),
                s["coherent_to_hz"].as_f64().unwrap_or(0.0),
                model("loop_low_speed"),
                model("loop_high_speed"),
                s["command_rpm_p95"].as_f64().unwrap_or(0.0),
                s["slider_speed_p95_m_s"].as_f64().unwrap_or(0.0),
                s["stable"]
            );
        }
        println!("  outcomes: {outcomes}");
    }
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir)?;
        let path = dir.join("fig9-stiffness.png");
        fig9(&path, &curves).context("plotting Fig. 9")?;
        if !json {
            println!("plot: {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
