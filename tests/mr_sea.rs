//! The MR-SEA through the real processes, in lockstep: the zero-force mode
//! renders eq. 7's damper, stiffness mode renders eq. 9's spring at low
//! frequency, and the Welch estimates behind `tonus bench mr-sea` match
//! scipy's on the same recorded signals.

mod common;

use common::{Sandbox, json, mr_sea_profile, python};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use tonus_control::spectral::Welch;
use tonus_mr_sea::analysis;

const DT: f64 = 1e-3;
const SKIP: usize = 500;

fn session(behaviour: &str, hand: &str, seconds: f64) -> String {
    format!(
        "[session]\nname = \"mr-sea-test\"\nclock = \"lockstep\"\n\n[[trainer]]\nid = \"mr-sea\"\nprofile = \"{}\"\n\n\
         [trainer.behaviour]\n{behaviour}\n\n[trainer.operator]\nkind = \"hand\"\nduration_s = {seconds}\n{hand}\n",
        mr_sea_profile().display()
    )
}

/// Runs a session with a trace; the trace's columns and the run's JSON summary.
fn run(sb: &Sandbox, text: &str) -> (BTreeMap<String, Vec<f64>>, serde_json::Value) {
    let path = sb.write("session.toml", text);
    let trace = sb.dir.join("trace");
    let out = sb.run(&[
        "run",
        path.to_str().unwrap(),
        "--json",
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (read_csv(&trace.join("mr-sea.csv")), json(&out))
}

fn read_csv(path: &Path) -> BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut cols: BTreeMap<String, Vec<f64>> =
        header.iter().map(|h| (h.to_string(), Vec::new())).collect();
    for line in lines {
        for (h, v) in header.iter().zip(line.split(',')) {
            cols.get_mut(*h).unwrap().push(v.parse().unwrap());
        }
    }
    cols
}

fn no_faults(summary: &serde_json::Value) {
    let d = &summary["trainers"][0]["driver"];
    for k in ["watchdog_trips", "overspeed_trips", "estops"] {
        assert_eq!(d[k], 0, "{k}: {d}");
    }
}

#[test]
fn zero_force_mode_renders_the_damper_of_eq_7() {
    let sb = Sandbox::new("mrzf");
    let (t, summary) = run(
        &sb,
        &session("name = \"transparency\"", "pattern = \"sines\"", 16.0),
    );
    no_faults(&summary);
    assert_eq!(
        summary["trainers"][0]["driver"]["joints"][0]["kind"],
        "prismatic"
    );
    let resisting: Vec<f64> = t["estimated_force_n"].iter().map(|f| -f).collect();
    let fit = analysis::fit_zero_force(&t["velocity_m_s"], &resisting, DT, SKIP);
    // eq. 7: b_eq = 1 / k_pf = 8.33 N·s/m; the 0.19 N dead-zone adds about
    // itself to the static term (the paper identified 8.81 and 0.18).
    assert!((fit.b_eq / (1.0 / 0.12) - 1.0).abs() < 0.15, "{fit:?}");
    assert!((fit.f_static - 0.19).abs() < 0.1, "{fit:?}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn stiffness_mode_welch_matches_scipy_and_renders_k_v_at_low_frequency() {
    let sb = Sandbox::new("mrkv");
    let kv = 0.5 * 3850.0;
    let (t, summary) = run(
        &sb,
        &session(
            &format!("name = \"virtual-spring\"\nstiffness_n_per_m = {kv}\nrest_position_m = 0.0"),
            "pattern = \"mixed\"\namplitude_m = 0.01\nstiffness_n_per_m = 1500",
            16.0,
        ),
    );
    no_faults(&summary);
    let (x, f) = (&t["position_m"][SKIP..], &t["estimated_force_n"][SKIP..]);

    // eq. 9 at low frequency: |K_V| is k_V within 1 dB below 2 Hz.
    let k = analysis::stiffness_response(x, f, 1.0 / DT);
    let low: Vec<&(f64, f64)> = k.iter().filter(|(hz, _)| (0.3..2.0).contains(hz)).collect();
    assert!(low.len() >= 5, "{k:?}");
    for (hz, m) in low {
        assert!(
            (20.0 * (m / kv).log10()).abs() < 1.0,
            "{hz} Hz: {m} N/m against {kv}"
        );
    }

    // The estimate itself against scipy.
    let w = Welch::new(x, f, 1.0 / DT, analysis::NPERSEG);
    let coh = w.coherence();
    let spectra = serde_json::json!({
        "csv": sb.dir.join("trace/mr-sea.csv"),
        "x": "position_m",
        "y": "estimated_force_n",
        "skip": SKIP,
        "fs_hz": 1.0 / DT,
        "nperseg": analysis::NPERSEG,
        "freqs_hz": w.freqs_hz,
        "pxx": w.pxx,
        "pyy": w.pyy,
        "pxy_re": w.pxy.iter().map(|c| c.re).collect::<Vec<_>>(),
        "pxy_im": w.pxy.iter().map(|c| c.im).collect::<Vec<_>>(),
        "coherence": coh,
    });
    let path = sb.write("welch.json", &spectra.to_string());
    let script = common::root().join("scripts/oracles/check_welch.py");
    let out = Command::new(python())
        .arg(script)
        .arg(&path)
        .output()
        .expect("running the Python oracle");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    assert!(out.status.success(), "oracle disagrees or failed:\n{text}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn a_rotational_parameter_name_on_the_linear_joint_is_refused() {
    let sb = Sandbox::new("mrname");
    let text = session(
        "name = \"virtual-spring\"\nstiffness_nm_per_rad = 1925.0",
        "pattern = \"rest\"",
        1.0,
    );
    let path = sb.write("wall.toml", &text);
    let out = sb.run(&["check", path.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("wall.toml:") && err.contains("write `stiffness_n_per_m`"),
        "{err}"
    );
}

/// `tonus bench mr-sea`, whole, against the paper's own numbers (Table II,
/// Fig. 9), recomputed from its JSON rather than read from its flags.
#[test]
fn the_bench_reproduces_table_ii_and_the_low_stiffness_bandwidth() {
    let sb = Sandbox::new("mrbench");
    let plots = sb.dir.join("plots");
    let out = sb.run(&[
        "bench",
        "mr-sea",
        "--json",
        "--plots",
        plots.to_str().unwrap(),
    ]);
    let v = common::json(&out);
    // Fig. 9 drawn: a PNG of a real size.
    let png = std::fs::read(plots.join("fig9-stiffness.png")).expect("the Fig. 9 plot");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "{} bytes",
        png.len()
    );
    // The linear model the bench prints beside each trial, against
    // python-control built from the paper's numbers alone.
    let path = sb.write("bench.json", &v.to_string());
    let check = Command::new(python())
        .arg(common::root().join("scripts/oracles/check_stiffness_model.py"))
        .arg(&path)
        .output()
        .expect("running the Python oracle");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
    assert!(
        check.status.success(),
        "oracle disagrees or failed:\n{text}"
    );
    // Table II: the zero-force damper, 1/k_pf = 8.33 rendered, 8.81 identified.
    let b_eq = v["b_eq_ns_per_m"].as_f64().unwrap();
    assert!(
        (8.33 * 0.95..=8.81 * 1.05).contains(&b_eq),
        "b_eq {b_eq} N·s/m"
    );
    // Its static friction: 0.18 N identified (within 25 %).
    let f_static = v["f_static_n"].as_f64().unwrap();
    assert!(
        (f_static / 0.18 - 1.0).abs() < 0.25,
        "static friction {f_static} N"
    );
    // Its mass-damper fit: the mass the velocity loop's lag renders,
    // Z_S = (tau s + 1) / (k_pf + s (tau s + 1) / k_S), whose s term is
    // tau / k_pf - 1 / (k_pf^2 k_S): 0.070 kg with the loop at 15 Hz (to
    // 75 rpm), 0.361 kg at 3.5 Hz (above 125 rpm), k_pf 0.12, k_S 3850 N/m.
    // Where between depends on how fast the hand moves; the paper's 0.26 kg
    // and ours both lie in it (ours, a hand under 0.08 m/s as the paper's,
    // nearer the low-speed end; the paper's hand is not described enough to
    // place it).
    let mass = |loop_hz: f64| {
        let (kpf, ks) = (0.12_f64, 3850.0_f64);
        1.0 / (std::f64::consts::TAU * loop_hz) / kpf - 1.0 / (kpf * kpf * ks)
    };
    let m_eq = v["m_eq_kg"].as_f64().unwrap();
    assert!(
        (mass(15.0)..=mass(3.5)).contains(&m_eq),
        "Z_S mass {m_eq} kg, the loop's {} to {} kg",
        mass(15.0),
        mass(3.5)
    );
    // Table II's user side (Z_L, the hand's own force, the bearings' friction
    // and the slider's mass in it): b 8.3 N·s/m, F_static 0.62 N, m 0.30 kg.
    // The paper's fit explains 92 % of its variance (R^2 0.92) from a
    // person's perturbations, ours a simulated hand's sines: 15 % on the
    // damper and the mass, 20 % on the friction (its sign smoothed over
    // 2 mm/s, as the paper's atan).
    let user = &v["user_side"];
    let (b_l, f_l, m_l) = (
        user["b_eq_ns_per_m"].as_f64().unwrap(),
        user["f_static_n"].as_f64().unwrap(),
        user["m_eq_kg"].as_f64().unwrap(),
    );
    assert!((b_l / 8.3 - 1.0).abs() < 0.15, "Z_L damper {b_l} N·s/m");
    assert!((f_l / 0.62 - 1.0).abs() < 0.20, "Z_L friction {f_l} N");
    assert!((m_l / 0.30 - 1.0).abs() < 0.15, "Z_L mass {m_l} kg");
    // Backdriving at 10 cm/s, as the paper reckons it from Z_L
    // (F_static + b v: its 0.62 + 0.83 = 1.45 N): under 1.5 N, from the fit
    // to the trace.
    let backdrive = f_l + b_l * 0.1;
    assert!(backdrive > 0.0 && backdrive < 1.5, "{backdrive} N");
    // Fig. 9: 4 Hz at 0.1 k_S with the scheduled gain; the fixed
    // high-stiffness gain there gives less (the paper: 1.5 Hz).
    let low = v["stiffness"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["kv_over_ks"] == 0.1)
        .unwrap();
    let scheduled = low["bandwidth_hz"].as_f64().unwrap();
    let fixed = low["bandwidth_fixed_gain_hz"].as_f64().unwrap();
    assert!(
        (3.0..=5.0).contains(&scheduled),
        "{scheduled} Hz at 0.1 k_S (paper 4)"
    );
    assert!(
        fixed < 0.75 * scheduled,
        "fixed {fixed} Hz, scheduled {scheduled} Hz"
    );
    // Coupled stability over the paper's whole range, 0.1 to 1.25 k_S: after
    // a held 8 N released at once, no driver fault and the slider at rest in
    // the last second (its peak-to-peak under 0.2 mm, a tenth of what the
    // release caused); the bench's own verdict must say the same.
    for s in v["stiffness"].as_array().unwrap() {
        let first = s["release_p2p_first_half_s_m"].as_f64().unwrap();
        let last = s["release_p2p_last_s_m"].as_f64().unwrap();
        let stable = s["release_faults"] == 0 && (last < 0.2e-3 || last < 0.1 * first);
        assert!(stable && first > 1e-3, "{s}");
        assert_eq!(s["stable"], stable, "{s}");
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
