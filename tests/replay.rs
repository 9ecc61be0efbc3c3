//! `tonus replay` and `tonus plugin check`, as a user runs them: a
//! recording replayed through its own behaviour gives back the recorded
//! reference exactly; another behaviour's reference and energy follow its
//! law, computed here by hand; the same inputs give the same bytes; every
//! refusal names its place. `plugin check` on every shipped plugin, and on
//! a damper whose energy per stretch is known in closed form.

mod common;

use common::{Sandbox, elbow_session, json, stderr};
use std::path::Path;

/// A lockstep recording of the elbow trainer with `behaviour`, one
/// stretch; returns the file and the run's summary.
fn record(sb: &Sandbox, behaviour: &str) -> (std::path::PathBuf, serde_json::Value) {
    let session = sb.write(
        "s.toml",
        &elbow_session("lockstep", behaviour, &common::examiner(1)),
    );
    let file = sb.dir.join("run.mcap");
    let out = sb
        .tonus()
        .arg("run")
        .arg(&session)
        .args(["--json", "--record"])
        .arg(&file)
        .output()
        .unwrap();
    (file, json(&out))
}

fn replay(sb: &Sandbox, args: &[&str]) -> std::process::Output {
    let mut all = vec!["replay"];
    all.extend_from_slice(args);
    sb.run(&all)
}

/// The columns of `replay.csv` in `dir`, by name.
fn columns(dir: &Path) -> std::collections::BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("replay.csv")).unwrap();
    let mut lines = text.lines();
    let names: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut out: std::collections::BTreeMap<String, Vec<f64>> =
        names.iter().map(|n| (n.to_string(), Vec::new())).collect();
    for line in lines {
        for (n, v) in names.iter().zip(line.split(',')) {
            out.get_mut(*n).unwrap().push(v.parse().unwrap());
        }
    }
    out
}

#[test]
fn a_recording_replays_through_its_own_behaviour_exactly_and_another_follows_its_law() {
    let sb = Sandbox::new("replay");
    let (file, run) = record(
        &sb,
        "name = \"spasticity\"\nmuscle = \"biceps\"\nmas = \"2\"",
    );
    let rec = file.to_str().unwrap();
    let t = &run["trainers"][0];
    let cycles = t["driver"]["cycles"].as_u64().unwrap();

    // Its own behaviour, its recorded parameters: every step identical.
    let out_dir = sb.dir.join("own");
    let own = json(&replay(
        &sb,
        &[rec, "--out", out_dir.to_str().unwrap(), "--plots", "--json"],
    ));
    assert_eq!(own["cycles"], cycles, "{own}");
    assert_eq!(own["identical_cycles"], cycles, "{own}");
    assert_eq!(own["crossfade_cycles"], 0);
    assert_eq!(own["rmse_vs_recorded"], 0.0);
    assert_eq!(own["behaviours"][0]["behaviour"], "spasticity");
    assert_eq!(own["behaviours"][0]["parameters"]["mas"], "2", "{own}");
    assert_eq!(
        own["behaviours"][0]["file_sha256"],
        own["behaviours"][0]["recorded_file_sha256"]
    );
    // The recorded energy is what the controller's passivity observer
    // summed in the loop (its own code, its own samples).
    let observed = t["controller"]["passivity"]["energy_j"][0]
        .as_f64()
        .unwrap();
    let recorded = own["energy_recorded"].as_f64().unwrap();
    assert!(
        (recorded - observed).abs() < 1e-6 * observed.abs().max(1.0),
        "replay {recorded} J, observer {observed} J"
    );
    assert!(recorded < -1.0, "a spasticity takes energy: {recorded}");
    assert_eq!(own["energy_replayed"], own["energy_recorded"]);
    common::plotted(&out_dir);

    // The same inputs, the same bytes.
    let before: Vec<Vec<u8>> = ["replay.csv", "summary.json", "replay.png"]
        .iter()
        .map(|f| std::fs::read(out_dir.join(f)).unwrap())
        .collect();
    let again = replay(&sb, &[rec, "--out", out_dir.to_str().unwrap(), "--plots"]);
    assert!(again.status.success(), "{}", stderr(&again));
    for (f, b) in ["replay.csv", "summary.json", "replay.png"]
        .iter()
        .zip(&before)
    {
        assert_eq!(&std::fs::read(out_dir.join(f)).unwrap(), b, "{f} changed");
    }

    // A damper over the recorded states: its effort is -b ω of each
    // recorded velocity, and its energy -b Σ ω² Δt, both by hand here.
    let b = 0.8;
    let damper_dir = sb.dir.join("damper");
    let damper = json(&replay(
        &sb,
        &[
            rec,
            "--behaviour",
            "virtual-spring",
            "--set",
            "stiffness_nm_per_rad=0",
            "--set",
            &format!("damping_nms_per_rad={b}"),
            "--out",
            damper_dir.to_str().unwrap(),
            "--json",
        ],
    ));
    let c = columns(&damper_dir);
    let (v, replayed, recorded_effort) = (
        &c["elbow_velocity_rad_per_s"],
        &c["elbow_replayed_effort_nm"],
        &c["elbow_recorded_effort_nm"],
    );
    assert_eq!(v.len() as u64, cycles);
    for (w, tau) in v.iter().zip(replayed) {
        assert!(
            (tau + b * w).abs() <= 1e-12 * (1.0 + w.abs()),
            "{tau} vs -{b} * {w}"
        );
    }
    let dt = 1e-3;
    let by_hand: f64 = v.iter().map(|w| -b * w * w * dt).sum();
    let energy = damper["energy_replayed"].as_f64().unwrap();
    assert!(
        (energy - by_hand).abs() < 1e-9 * by_hand.abs(),
        "{energy} vs {by_hand}"
    );
    let rmse = (replayed
        .iter()
        .zip(recorded_effort)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        / v.len() as f64)
        .sqrt();
    assert!((damper["rmse_vs_recorded"].as_f64().unwrap() - rmse).abs() < 1e-12);
    assert!(
        damper["identical_cycles"].as_u64().unwrap() < cycles / 10,
        "{damper}"
    );
    let steps = replayed
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    assert_eq!(damper["max_effort_step"].as_f64().unwrap(), steps);
    // Another behaviour's figures do not make the command fail; its own
    // past not reproduced does (below, in the refusals test).
    let human = replay(
        &sb,
        &[
            rec,
            "--behaviour",
            "lead-pipe",
            "--out",
            damper_dir.to_str().unwrap(),
        ],
    );
    assert!(human.status.success(), "{}", stderr(&human));
    let text = String::from_utf8_lossy(&human.stdout);
    assert!(
        text.contains("lead-pipe") && text.contains("energy given to the person"),
        "{text}"
    );
}

#[test]
fn replay_refuses_what_it_cannot_replay_and_says_where() {
    let sb = Sandbox::new("replayno");
    let (file, _) = record(&sb, "name = \"lead-pipe\"\nupdrs = 2");
    let rec = file.to_str().unwrap();
    let refused = |args: &[&str], words: &[&str]| {
        let out = replay(&sb, args);
        let err = stderr(&out);
        assert!(!out.status.success(), "{args:?} passed");
        for w in words {
            assert!(err.contains(w), "{args:?}: {err:?} lacks {w:?}");
        }
    };
    let text = sb.write("notes.txt", "not a recording\n");
    refused(
        &[text.to_str().unwrap()],
        &["notes.txt", "not an MCAP file"],
    );
    refused(
        &[rec, "--trainer", "elbow-9"],
        &["holds trainer \"elbow-1\"", "elbow-9"],
    );
    refused(
        &[rec, "--behaviour", "no-such-plugin"],
        &["--behaviour", "no-such-plugin"],
    );
    refused(&[rec, "--set", "updrs=9"], &["updrs"]);
    refused(&[rec, "--set", "updrs"], &["--set"]);
    // Another format: the recording's own format record says version 1.
    let mut bytes = std::fs::read(&file).unwrap();
    let key = b"\x07\x00\x00\x00version\x01\x00\x00\x002";
    let at = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("the format record");
    *bytes.get_mut(at + key.len() - 1).unwrap() = b'1';
    let old = sb.dir.join("old.mcap");
    std::fs::write(&old, &bytes).unwrap();
    refused(
        &[old.to_str().unwrap()],
        &["old.mcap", "format 1", "format 2"],
    );
    // A folder of the user's is never written into.
    let theirs = sb.dir.join("theirs");
    std::fs::create_dir_all(&theirs).unwrap();
    std::fs::write(theirs.join("notes.txt"), "mine").unwrap();
    refused(
        &[rec, "--out", theirs.to_str().unwrap()],
        &["theirs", "notes.txt", "--out"],
    );
    assert_eq!(std::fs::read_dir(&theirs).unwrap().count(), 1);
    assert_eq!(
        std::fs::read_to_string(theirs.join("notes.txt")).unwrap(),
        "mine"
    );

    // Its own past: the recorded behaviour reproduces it (exit 0); a plugin
    // file that renders otherwise does not (exit 1), and says where.
    let ok = replay(&sb, &[rec]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    assert!(sb.dir.join("run.replay/replay.csv").is_file());
    let set = json(&replay(&sb, &[rec, "--set", "updrs=3", "--json"]));
    assert!(set["differing_cycles"].as_u64().unwrap() > 0, "{set}");
}

/// `plugin check` on every shipped plugin, as a user runs it: the
/// assistance and the torque signal declare themselves active, the rest are
/// passive in every stretch.
#[test]
fn plugin_check_reports_every_shipped_plugin_passive_or_active() {
    let sb = Sandbox::new("pcheck");
    for (plugin, active) in [
        ("lead-pipe", false),
        ("cogwheel", false),
        ("spasticity", false),
        ("virtual-spring", false),
        ("transparency", false),
        ("assistance", true),
        ("torque-signal", true),
    ] {
        let out = sb.run(&["plugin", "check", plugin, "--json"]);
        let r = json(&out);
        assert_eq!(
            r["declared"],
            if active { "active" } else { "passive" },
            "{plugin}"
        );
        assert_eq!(r["passive"], !active, "{plugin}: {r}");
        let stretches = r["stretches"].as_array().unwrap();
        // Slow and fast from each end, and the shipped sessions' examiner.
        assert_eq!(stretches.len(), 5, "{plugin}: {r}");
        assert!(
            stretches
                .iter()
                .any(|s| s["name"].as_str().unwrap().contains("examiner of demo")),
            "{r}"
        );
        let human = sb.run(&["plugin", "check", plugin]);
        assert!(human.status.success(), "{plugin}: {}", stderr(&human));
        let text = String::from_utf8_lossy(&human.stdout);
        assert!(
            text.contains(if active {
                "active (declared)"
            } else {
                "passive:"
            }),
            "{text}"
        );
    }
    for (args, words) in [
        (
            &["lead-pipe", "--profile", "nope"][..],
            &["--profile nope", "no shipped profile"][..],
        ),
        (
            &["no-such-plugin"][..],
            &["no plugin named \"no-such-plugin\"", "installed:"][..],
        ),
        (&["lead-pipe", "--set", "updrs=9"][..], &["updrs"][..]),
    ] {
        let mut all = vec!["plugin", "check"];
        all.extend_from_slice(args);
        let out = sb.run(&all);
        assert!(!out.status.success(), "{args:?}");
        let err = stderr(&out);
        for w in words {
            assert!(err.contains(w), "{args:?}: {err:?} lacks {w:?}");
        }
    }
}

/// A damper `τ = -b ω` over a minimum-jerk movement of span `A` in `T`
/// each way, there and back: the energy it gives is `-b ∫ω² = -2 b A²/T ·
/// 10/7`. A negative damper gives it: the slow stretches stay inside the
/// elbow trainer's allowance, the fast ones do not, and the check fails.
#[test]
fn plugin_check_measures_a_dampers_energy_and_fails_a_negative_one() {
    let sb = Sandbox::new("pcheckb");
    let check = |b: f64| {
        let out = sb.run(&[
            "plugin",
            "check",
            "faulty",
            "--set",
            "mode=none",
            "--set",
            "torque_nm=0",
            "--set",
            &format!("damping_nms_per_rad={b}"),
            "--json",
        ]);
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        (out.status.code(), r)
    };
    for b in [1.0, -0.5] {
        let (code, r) = check(b);
        for s in r["stretches"].as_array().unwrap() {
            let span = (s["to"].as_f64().unwrap() - s["from"].as_f64().unwrap()).abs();
            let each = s["each_way_s"].as_f64().unwrap();
            let analytic = -2.0 * b * span * span / each * 10.0 / 7.0;
            let e = s["energy_j"].as_f64().unwrap();
            assert!(
                (e - analytic).abs() < 0.01 * analytic.abs(),
                "b {b}: {e} vs {analytic} ({s})"
            );
            assert_eq!(s["passive"], e <= 1.5, "{s}");
        }
        assert_eq!(r["passive"], b > 0.0, "{r}");
        assert_eq!(code, Some(if b > 0.0 { 0 } else { 1 }), "{r}");
    }
    let text = String::from_utf8_lossy(
        &sb.run(&[
            "plugin",
            "check",
            "faulty",
            "--set",
            "damping_nms_per_rad=-0.5",
        ])
        .stdout,
    )
    .to_string();
    assert!(text.contains("check failed: declared passive"), "{text}");
}
