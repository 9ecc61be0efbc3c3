//! `tonus bench mr-sea`: the MR-SEA paper's figures from our simulated actuator,
//! in lockstep through the real processes.

use crate::plot::{Panel, Series, read_csv, stacked};
use anyhow::Context;
use plotters::style::RGBColor;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_mr_sea::analysis as an;
use tonus_supervisor::RunOptions;

/// The stiffness experiment's k_V / k_S.
pub const KV_OVER_KS: [f64; 7] = [0.1, 0.25, 0.5, 0.75, 0.9, 1.1, 1.25];

/// One run of the actuator under a behaviour and a hand pattern.
pub struct Trial {
    /// The controller's trace, by column.
    pub trace: BTreeMap<String, Vec<f64>>,
    /// Driver faults (watchdog, over-speed, e-stop) during the run.
    pub faults: u64,
}

fn profile_path() -> anyhow::Result<PathBuf> {
    crate::home::profile("mr-sea.toml")
}

/// Runs one trial.
pub fn trial(
    namespace: &str,
    work: &Path,
    tag: &str,
    behaviour: &str,
    hand: &str,
    controller: &str,
    seconds: f64,
) -> anyhow::Result<Trial> {
    let profile = profile_path()?;
    let text = format!(
        "[session]\nname = \"mr-sea-bench\"\nclock = \"lockstep\"\n\n[[trainer]]\nid = \"mr-sea\"\nprofile = \"{}\"\n\n\
         [trainer.behaviour]\n{behaviour}\n\n[trainer.operator]\nkind = \"hand\"\nduration_s = {seconds}\n{hand}\n\n[trainer.controller]\n{controller}\n",
        profile.display()
    );
    let dir = work.join(tag);
    std::fs::create_dir_all(&dir)?;
    let (session, opts) = crate::bench::generated_session(
        &dir.join("session.toml"),
        &text,
        format!("{namespace}-mrs{}", tag.replace('.', "")),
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

/// The loop period of the profile, s.
const DT_S: f64 = 1e-3;
/// Samples skipped at the start of every trace (the hand's first touch).
const SKIP: usize = 500;

/// Runs the whole bench.
pub fn run(namespace: &str, json: bool, plots: Option<&Path>) -> anyhow::Result<ExitCode> {
    let profile = tonus_config::Source::read(profile_path()?)
        .and_then(|src| tonus_mr_sea::profile::MrSeaProfile::load(&src))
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
            crate::progress::report(done, total, started, what);
        }
    };
    // A measurement is only a figure of the controller if the driver never
    // took the output away.
    let measure = |tag: &str, behaviour: &str, hand: &str, controller: &str, seconds: f64| {
        let t = trial(namespace, &work, tag, behaviour, hand, controller, seconds)?;
        if t.faults > 0 {
            anyhow::bail!(
                "trial {tag}: the driver faulted {} time(s); its figures would not be the controller's",
                t.faults
            );
        }
        Ok(t.trace)
    };
    // 1. Zero-force mode under sines (Table II).
    let zf = measure(
        "zf",
        "name = \"transparency\"",
        "pattern = \"sines\"",
        "",
        24.0,
    )?;
    let resisting: Vec<f64> = zf["estimated_torque_nm"].iter().map(|f| -f).collect();
    let fit = an::fit_zero_force(&zf["velocity_rad_s"], &resisting, DT_S, SKIP);
    let fit_l = an::fit_zero_force(
        &zf["velocity_rad_s"],
        &zf["interaction_torque_nm"],
        DT_S,
        SKIP,
    );
    // The paper's figure (Sec. V): the user-side model at 10 cm/s.
    let backdrive_model = fit_l.f_static + fit_l.b_eq * 0.1;
    step("zero-force fit");
    // 2. Backdrive at 10 cm/s.
    let bd = measure(
        "bd",
        "name = \"transparency\"",
        "pattern = \"constant-speed\"\npeak_speed_m_s = 0.1\namplitude_m = 0.015\nstiffness_n_per_m = 3000",
        "",
        8.0,
    )?;
    let backdrive_cruise = an::max_force_at_speed(
        &bd["velocity_rad_s"],
        &bd["estimated_torque_nm"],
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
        let beh =
            format!("name = \"virtual-spring\"\nstiffness_n_per_m = {kv}\nrest_position_m = 0.0");
        let hand = "pattern = \"mixed\"\namplitude_m = 0.01\nstiffness_n_per_m = 1500";
        let t = measure(&format!("s{i}"), &beh, hand, "gain_scheduling = true", 24.0)?;
        let sched = an::stiffness_response(
            &t["position_rad"][SKIP..],
            &t["estimated_torque_nm"][SKIP..],
            1.0 / DT_S,
        );
        let bw = an::bandwidth(&sched, kv);
        step(&format!("k_V {r} k_S scheduled"));
        let t = measure(
            &format!("f{i}"),
            &beh,
            hand,
            "gain_scheduling = false",
            24.0,
        )?;
        let fixed = an::stiffness_response(
            &t["position_rad"][SKIP..],
            &t["estimated_torque_nm"][SKIP..],
            1.0 / DT_S,
        );
        let bw_fixed = an::bandwidth(&fixed, kv);
        step(&format!("k_V {r} k_S fixed gain"));
        let rel = trial(
            namespace,
            &work,
            &format!("r{i}"),
            &beh,
            "pattern = \"step-release\"\nforce_n = 8\nrelease_s = 1.0",
            "gain_scheduling = true",
            4.0,
        )?;
        let (ts, x) = (&rel.trace["time_s"], &rel.trace["position_rad"]);
        let end = ts.last().copied().unwrap_or(0.0);
        let after = an::peak_to_peak(ts, x, 1.0, 1.5);
        let last = an::peak_to_peak(ts, x, end - 1.0, end);
        // No sustained oscillation: the last second's motion is small and a
        // fraction of what the release caused; and no fault stopped it.
        let stable = rel.faults == 0 && (last < 0.2e-3 || last < 0.1 * after);
        step(&format!("k_V {r} k_S step release"));
        curves.push((*r, sched));
        // Within 3 dB over the whole coherent range: the bandwidth is at
        // least that range, and the JSON says so.
        stiffness.push(serde_json::json!({
            "kv_over_ks": r,
            "bandwidth_hz": bw.unwrap_or_else(|f| f),
            "bandwidth_is_lower_bound": bw.is_err(),
            "bandwidth_fixed_gain_hz": bw_fixed.unwrap_or_else(|f| f),
            "bandwidth_fixed_gain_is_lower_bound": bw_fixed.is_err(),
            "stable": stable,
            "release_p2p_first_half_s_m": after,
            "release_p2p_last_s_m": last,
            "release_faults": rel.faults,
        }));
    }
    if !json {
        crate::progress::finish();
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
            "  stiffness bandwidth (3 dB from k_V), Hz [paper: ~4 at low k_V, 8-9 at high; fixed gain at 0.1 k_S: 1.5]:"
        );
        println!(
            "    {:>8} {:>10} {:>12} {:>8}",
            "k_V/k_S", "scheduled", "fixed gain", "stable"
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
            println!(
                "    {:>8} {:>10} {:>12} {:>8}",
                s["kv_over_ks"],
                f("bandwidth_hz"),
                f("bandwidth_fixed_gain_hz"),
                s["stable"]
            );
        }
        println!("  outcomes: {outcomes}");
    }
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir)?;
        let palette = [
            RGBColor(31, 119, 180),
            RGBColor(255, 127, 14),
            RGBColor(44, 160, 44),
            RGBColor(214, 39, 40),
            RGBColor(148, 103, 189),
            RGBColor(140, 86, 75),
            RGBColor(227, 119, 194),
        ];
        let labels: Vec<String> = curves
            .iter()
            .map(|(r, _)| format!("k_V = {r} k_S"))
            .collect();
        let series: Vec<Series> = curves
            .iter()
            .zip(&labels)
            .enumerate()
            .map(|(i, ((_, pts), label))| Series {
                label,
                color: palette[i % palette.len()],
                points: pts
                    .iter()
                    .map(|(f, m)| (f.log10(), 20.0 * (m / ks).log10()))
                    .collect(),
            })
            .collect();
        stacked(
            &dir.join("fig9-stiffness.png"),
            900,
            500,
            &[Panel {
                title: "Normalized virtual stiffness |K_V(f)| / k_S (coherence > 0.8)".into(),
                x: "log10 frequency (Hz)",
                y: "magnitude (dB)",
                series,
            }],
        )
        .context("plotting")?;
        if !json {
            println!("plot in {}", dir.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
