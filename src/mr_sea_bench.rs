//! `tonus bench mr-sea`: the MR-SEA paper's figures from our simulated actuator,
//! in lockstep through the real processes.

use crate::plot::{Panel, Series, read_csv, stacked};
use anyhow::Context;
use plotters::style::RGBColor;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_config::Clock;
use tonus_control::spectral::Welch;
use tonus_supervisor::RunOptions;

/// k_S of the profile, N/m.
const KS: f64 = 3850.0;
/// The stiffness experiment's k_V / k_S.
pub const KV_OVER_KS: [f64; 7] = [0.1, 0.25, 0.5, 0.75, 0.9, 1.1, 1.25];

/// One run of the actuator under a behaviour and a hand pattern: the trace.
pub fn trial(
    namespace: &str,
    work: &Path,
    tag: &str,
    behaviour: &str,
    hand: &str,
    controller: &str,
    seconds: f64,
) -> anyhow::Result<BTreeMap<String, Vec<f64>>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let profile = root.join("profiles/mr-sea.toml").canonicalize()?;
    let text = format!(
        "[session]\nname = \"mr-sea-bench\"\nclock = \"lockstep\"\n\n[[trainer]]\nid = \"mr-sea\"\nprofile = \"{}\"\n\n\
         [trainer.behaviour]\n{behaviour}\n\n[trainer.operator]\nkind = \"hand\"\nduration_s = {seconds}\n{hand}\n\n[trainer.controller]\n{controller}\n",
        profile.display()
    );
    let dir = work.join(tag);
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("session.toml");
    std::fs::write(&path, text)?;
    let session = crate::load(&path)?;
    let opts = RunOptions {
        session_path: path,
        namespace_base: format!("{namespace}mrs{}_", tag.replace('.', "")),
        clock: Some(Clock::Lockstep),
        duration_s: None,
        exe: std::env::current_exe()?,
        trace_dir: Some(dir.clone()),
    };
    tonus_supervisor::run(&session, &opts)?;
    read_csv(&dir.join("mr-sea.csv"))
}

/// Least squares for small systems (normal equations).
fn least_squares(rows: &[Vec<f64>], y: &[f64]) -> Vec<f64> {
    let n = rows.first().map_or(0, |r| r.len());
    let mut a = vec![vec![0.0; n]; n];
    let mut b = vec![0.0; n];
    for (r, yi) in rows.iter().zip(y) {
        for i in 0..n {
            for j in 0..n {
                a[i][j] += r[i] * r[j];
            }
            b[i] += r[i] * yi;
        }
    }
    // Gaussian elimination with partial pivoting.
    for i in 0..n {
        let p = (i..n).max_by(|&x, &z| a[x][i].abs().total_cmp(&a[z][i].abs())).unwrap_or(i);
        a.swap(i, p);
        b.swap(i, p);
        for r in i + 1..n {
            let f = a[r][i] / a[i][i];
            for c in i..n {
                a[r][c] -= f * a[i][c];
            }
            b[r] -= f * b[i];
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|c| a[i][c] * x[c]).sum();
        x[i] = (b[i] - s) / a[i][i];
    }
    x
}

/// Zero-force impedance fit (Table II): F_S = −(b v + F_static sign(v) + m a).
pub struct ZeroForce {
    /// b_eq, N·s/m.
    pub b_eq: f64,
    /// F_static, N.
    pub f_static: f64,
    /// m_eq, kg (mass-damper model).
    pub m_eq: f64,
    /// b of the mass-damper model.
    pub b_eq_mass_model: f64,
}

/// Fits Table II's two models on a zero-force trace.
pub fn fit_zero_force(t: &BTreeMap<String, Vec<f64>>) -> ZeroForce {
    let v = &t["velocity_rad_s"];
    let f = &t["estimated_torque_nm"];
    let dt = 1e-3;
    // Acceleration by a central difference of the filtered velocity.
    let a: Vec<f64> = (0..v.len())
        .map(|i| if i == 0 || i + 1 == v.len() { 0.0 } else { (v[i + 1] - v[i - 1]) / (2.0 * dt) })
        .collect();
    // sign(v) smoothed with atan, as the paper did.
    let sgn = |x: f64| (2.0 / core::f64::consts::PI) * (x / 0.002).atan();
    let skip = 500;
    let idx: Vec<usize> = (skip..v.len() - 1).collect();
    let rows1: Vec<Vec<f64>> = idx.iter().map(|&i| vec![v[i], sgn(v[i])]).collect();
    let rows2: Vec<Vec<f64>> = idx.iter().map(|&i| vec![v[i], sgn(v[i]), a[i]]).collect();
    let y: Vec<f64> = idx.iter().map(|&i| -f[i]).collect();
    let m1 = least_squares(&rows1, &y);
    let m2 = least_squares(&rows2, &y);
    ZeroForce { b_eq: m1[0], f_static: m1[1], m_eq: m2[2], b_eq_mass_model: m2[0] }
}

/// The largest |F_S| while the slider moves at 10 cm/s (within 10 %).
pub fn max_backdrive(t: &BTreeMap<String, Vec<f64>>) -> f64 {
    t["velocity_rad_s"]
        .iter()
        .zip(&t["estimated_torque_nm"])
        .skip(500)
        .filter(|(v, _)| (0.09..=0.11).contains(&v.abs()))
        .map(|(_, f)| f.abs())
        .fold(0.0, f64::max)
}

/// |K_V(f)| / k_S where the coherence is above 0.8, and the 3 dB bandwidth
/// (the lowest frequency where |K_V| / k_V leaves ±3 dB).
pub fn stiffness_response(t: &BTreeMap<String, Vec<f64>>, kv: f64) -> (Vec<(f64, f64)>, Option<f64>) {
    let w = Welch::new(&t["position_rad"], &t["estimated_torque_nm"], 1000.0, 4096);
    let h = w.transfer();
    let coh = w.coherence();
    let mut points = Vec::new();
    let mut bandwidth = None;
    for (k, f) in w.freqs_hz.iter().enumerate() {
        if *f < 0.2 || *f > 60.0 || coh[k] < 0.8 {
            continue;
        }
        let mag = h[k].norm();
        points.push((*f, mag / KS));
        let ratio_db: f64 = 20.0 * (mag / kv).log10();
        if bandwidth.is_none() && ratio_db.abs() > 3.0 {
            bandwidth = Some(*f);
        }
    }
    (points, bandwidth)
}

/// After a step force released at once: the slider's oscillation in the last
/// second against the first half second after the release (peak to peak, m).
pub fn release_oscillation(t: &BTreeMap<String, Vec<f64>>, release_s: f64) -> (f64, f64) {
    let x = &t["position_rad"];
    let ts = &t["time_s"];
    let p2p = |from: f64, to: f64| {
        let seg: Vec<f64> = ts.iter().zip(x).filter(|(t, _)| **t >= from && **t < to).map(|(_, x)| *x).collect();
        seg.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - seg.iter().cloned().fold(f64::INFINITY, f64::min)
    };
    let end = ts.last().copied().unwrap_or(0.0);
    (p2p(release_s, release_s + 0.5), p2p(end - 1.0, end))
}

/// Runs the whole bench.
pub fn run(namespace: &str, json: bool, plots: Option<&Path>) -> anyhow::Result<ExitCode> {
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
    // 1. Zero-force mode under sines (Table II).
    let zf = trial(namespace, &work, "zf", "name = \"transparency\"", "pattern = \"sines\"", "", 24.0)?;
    let fit = fit_zero_force(&zf);
    step("zero-force fit");
    // 2. Backdrive at 10 cm/s.
    let bd = trial(
        namespace,
        &work,
        "bd",
        "name = \"transparency\"",
        "pattern = \"constant-speed\"\npeak_speed_m_s = 0.1\namplitude_m = 0.015\nstiffness_n_per_m = 3000",
        "",
        8.0,
    )?;
    let backdrive = max_backdrive(&bd);
    step("backdrive");
    // 3. Stiffness mode, scheduled and fixed gain; 4. step release.
    let mut stiffness = Vec::new();
    let mut curves = Vec::new();
    for (i, r) in KV_OVER_KS.iter().enumerate() {
        let kv = r * KS;
        let beh = format!("name = \"virtual-spring\"\nstiffness_nm_per_rad = {kv}\nrest_position_rad = 0.0");
        let hand = "pattern = \"mixed\"\namplitude_m = 0.01\nstiffness_n_per_m = 1500";
        let sched = trial(namespace, &work, &format!("s{i}"), &beh, hand, "gain_scheduling = true", 24.0)?;
        let (points, bw) = stiffness_response(&sched, kv);
        step(&format!("k_V {r} k_S scheduled"));
        let fixed = trial(namespace, &work, &format!("f{i}"), &beh, hand, "gain_scheduling = false", 24.0)?;
        let (_, bw_fixed) = stiffness_response(&fixed, kv);
        step(&format!("k_V {r} k_S fixed gain"));
        let rel = trial(namespace, &work, &format!("r{i}"), &beh, "pattern = \"step-release\"\nforce_n = 8\nrelease_s = 1.0", "gain_scheduling = true", 4.0)?;
        let (after, last) = release_oscillation(&rel, 1.0);
        // No sustained oscillation: the last second's motion is small and a
        // fraction of what the release caused.
        let stable = last < 0.2e-3 || last < 0.1 * after;
        step(&format!("k_V {r} k_S step release"));
        curves.push((*r, points));
        stiffness.push(serde_json::json!({
            "kv_over_ks": r,
            "bandwidth_hz": bw,
            "bandwidth_fixed_gain_hz": bw_fixed,
            "stable": stable,
            "release_p2p_first_half_s_m": after,
            "release_p2p_last_s_m": last,
        }));
    }
    if !json {
        crate::progress::finish();
    }
    let _ = std::fs::remove_dir_all(&work);
    let bw = |i: usize, key: &str| stiffness[i][key].as_f64();
    let outcomes = serde_json::json!({
        "b_eq_within_15pct_of_8_33_to_8_81": fit.b_eq >= 8.33 * 0.85 && fit.b_eq <= 8.81 * 1.15,
        "backdrive_below_1_5_n": backdrive < 1.5,
        "bandwidth_grows_with_kv": (1..stiffness.len()).all(|i| bw(i, "bandwidth_hz").unwrap_or(f64::INFINITY) >= bw(i - 1, "bandwidth_hz").unwrap_or(0.0) - 0.25),
        "at_least_3_hz_at_0_1_ks": bw(0, "bandwidth_hz").unwrap_or(f64::INFINITY) >= 3.0,
        "at_least_6_hz_at_0_9_ks": bw(4, "bandwidth_hz").unwrap_or(f64::INFINITY) >= 6.0,
        "scheduling_beats_fixed_at_0_1_ks": bw(0, "bandwidth_hz").unwrap_or(f64::INFINITY) > bw(0, "bandwidth_fixed_gain_hz").unwrap_or(0.0),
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
                "max_backdrive_n": backdrive,
                "stiffness": stiffness,
                "outcomes": outcomes,
            })
        );
    } else {
        println!("bench mr-sea (lockstep): figures beside the paper's");
        println!("  zero-force mode, k_pf = 0.12 m/(s·N) (Table II):");
        println!("    b_eq      {:6.2} N·s/m   [model 8.33, measured 8.81]", fit.b_eq);
        println!("    F_static  {:6.2} N       [0.18]", fit.f_static);
        println!("    m_eq      {:6.3} kg      [0.26] (mass-damper model, b_eq {:.2})", fit.m_eq, fit.b_eq_mass_model);
        println!("  largest backdriving force at 10 cm/s: {backdrive:.2} N [under 1.5 N]");
        println!("  stiffness bandwidth (3 dB from k_V), Hz [paper: ~4 at low k_V, 8-9 at high; fixed gain at 0.1 k_S: 1.5]:");
        println!("    {:>8} {:>10} {:>12} {:>8}", "k_V/k_S", "scheduled", "fixed gain", "stable");
        for s in &stiffness {
            let f = |v: &serde_json::Value| v.as_f64().map(|x| format!("{x:.2}")).unwrap_or_else(|| "> 60".into());
            println!("    {:>8} {:>10} {:>12} {:>8}", s["kv_over_ks"], f(&s["bandwidth_hz"]), f(&s["bandwidth_fixed_gain_hz"]), s["stable"]);
        }
        println!("  outcomes: {outcomes}");
    }
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir)?;
        let palette = [
            RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40),
            RGBColor(148, 103, 189), RGBColor(140, 86, 75), RGBColor(227, 119, 194),
        ];
        let labels: Vec<String> = curves.iter().map(|(r, _)| format!("k_V = {r} k_S")).collect();
        let series: Vec<Series> = curves
            .iter()
            .zip(&labels)
            .enumerate()
            .map(|(i, ((_, pts), label))| Series {
                label,
                color: palette[i % palette.len()],
                points: pts.iter().map(|(f, m)| (f.log10(), 20.0 * m.log10())).collect(),
            })
            .collect();
        stacked(
            &dir.join("fig9-stiffness.png"),
            900,
            500,
            &[Panel { title: "Normalized virtual stiffness |K_V(f)| / k_S (coherence > 0.8)".into(), x: "log10 frequency (Hz)", y: "magnitude (dB)", series }],
        )
        .context("plotting")?;
        if !json {
            println!("plot in {}", dir.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
