//! `tonus new-device NAME`, as a lab adding a fifth robot would use it: in a
//! copy of this checkout, the new robot's crate builds, passes its own
//! tests, is formatted, and the rebuilt `tonus` checks its profile, runs its
//! session and its bench, whose step response matches the analytic
//! second-order one computed here from the profile's numbers.

mod common;

use common::{Sandbox, json, stderr};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Removes the copy (sources and its own build) however the test ends.
struct Copy(PathBuf);

impl Drop for Copy {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// This checkout's files as git knows them (tracked, and new ones not
/// ignored), copied under `to`.
fn copy_checkout(to: &Path) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new("git")
        .current_dir(root)
        .args([
            "ls-files",
            "-z",
            "--cached",
            "--others",
            "--exclude-standard",
        ])
        .output()
        .expect("git is needed to list the checkout's files (the test copies them)");
    assert!(out.status.success(), "git ls-files: {}", stderr(&out));
    for name in out.stdout.split(|&b| b == 0).filter(|n| !n.is_empty()) {
        let name = std::str::from_utf8(name).unwrap();
        let (from, dest) = (root.join(name), to.join(name));
        if !from.is_file() {
            continue; // deleted in the work tree, not yet committed
        }
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        std::fs::copy(&from, &dest).unwrap();
        // With its time: cargo then finds the copy's crates as fresh as the
        // seeded artefacts built from them (below).
        let modified = std::fs::metadata(&from).unwrap().modified().unwrap();
        std::fs::File::options()
            .write(true)
            .open(&dest)
            .unwrap()
            .set_modified(modified)
            .unwrap();
    }
}

/// The copy's target directory, seeded from this build: hard links to the
/// third-party artefacts, copies (with their times) of the workspace's, which
/// the copy may rebuild in place. Cargo names a workspace crate's artefacts by
/// its path inside the workspace, so only what `new-device` changed (the new
/// crate and the `tonus` crate that registers it) is compiled again.
fn seed_target(target: &Path) {
    let built = Path::new(env!("CARGO_BIN_EXE_tonus")).parent().unwrap();
    for dir in ["deps", "build", ".fingerprint"] {
        let to = target.join("debug").join(dir);
        std::fs::create_dir_all(&to).unwrap();
        let Ok(entries) = std::fs::read_dir(built.join(dir)) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let ours = name.starts_with("tonus") || name.starts_with("libtonus");
            let status = Command::new("cp")
                .arg(if ours { "-a" } else { "-al" })
                .arg(e.path())
                .arg(&to)
                .status()
                .unwrap();
            assert!(status.success(), "cp {}", e.path().display());
        }
    }
}

fn cargo(copy: &Path, target: &Path, args: &[&str]) {
    let out = common::cargo()
        .current_dir(copy)
        .args(args)
        .env("CARGO_TARGET_DIR", target)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cargo {args:?} in the copy:\n{}",
        stderr(&out)
    );
}

#[test]
fn a_new_robot_from_the_template_builds_tests_runs_and_benches() {
    let sb = Sandbox::new("newdev");
    let place =
        Copy(Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("new-device-{}", sb.namespace)));
    let (copy, target) = (place.0.join("checkout"), place.0.join("target"));
    copy_checkout(&copy);
    seed_target(&target);
    let in_copy = |args: &[&str]| {
        sb.tonus()
            .current_dir(&copy)
            .env_remove("TONUS_PROFILES")
            .args(args)
            .output()
            .unwrap()
    };

    // Refused before anything is written: a bad name, a robot that exists.
    for (name, says) in [
        ("Wrist", "must be lowercase letters"),
        ("wrist-", "must be lowercase letters"),
        ("mr-sea", "already a robot or a bench"),
        ("ablation", "already a robot or a bench"),
    ] {
        let out = in_copy(&["new-device", name]);
        assert!(
            !out.status.success() && stderr(&out).contains(says),
            "{name}: {}",
            stderr(&out)
        );
    }
    let out = in_copy(&["new-device", "wrist-sea"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(text.contains("cargo test -p tonus-wrist-sea"), "{text}");
    // What a new robot touches outside its folder: its profile and session,
    // one dependency (two lines of Cargo.toml) and two registration lines.
    let registry = std::fs::read_to_string(copy.join("src/devices.rs")).unwrap();
    assert!(
        registry.contains("    tonus_wrist_sea::KIND,\n];")
            && registry.contains("    &tonus_wrist_sea::bench::BENCH,\n];"),
        "{registry}"
    );
    let manifest = std::fs::read_to_string(copy.join("Cargo.toml")).unwrap();
    assert!(
        manifest.contains("tonus-wrist-sea = { path = \"devices/wrist-sea\" }")
            && manifest
                .contains("\ntonus-wrist-sea = { workspace = true, features = [\"bench\"] }\n"),
        "{manifest}"
    );
    // A second time it refuses, and writes nothing.
    let out = in_copy(&["new-device", "wrist-sea"]);
    assert!(
        !out.status.success() && stderr(&out).contains("already exists"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        std::fs::read_to_string(copy.join("src/devices.rs")).unwrap(),
        registry
    );

    cargo(&copy, &target, &["fmt", "--check", "-p", "tonus-wrist-sea"]);
    cargo(
        &copy,
        &target,
        &["test", "--quiet", "-p", "tonus-wrist-sea"],
    );
    // The whole workspace, as scripts/test builds it: its features resolve as
    // this build's did, so the seeded artefacts serve (a `-p` selection
    // resolves some dependencies' features differently and rebuilds them).
    cargo(&copy, &target, &["build", "--quiet", "--workspace"]);
    let exe = target.join("debug/tonus");
    let new_tonus = |args: &[&str]| {
        Command::new(&exe)
            .current_dir(&copy)
            .env("TONUS_NAMESPACE", &sb.namespace)
            .env_remove("TONUS_PROFILES")
            .env_remove("TONUS_PLUGIN_PATH")
            .args(args)
            .output()
            .unwrap()
    };
    let out = new_tonus(&[
        "check",
        "profiles/wrist-sea.toml",
        "profiles/sessions/wrist-sea.toml",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v = json(&new_tonus(&[
        "run",
        "profiles/sessions/wrist-sea.toml",
        "--duration",
        "2",
        "--json",
    ]));
    let t = &v["trainers"][0];
    assert_eq!(t["driver"]["cycles"], 2000, "{v}");
    assert_eq!(t["driver"]["estops"], 0, "{v}");
    assert_eq!(t["behaviour_host"]["faults"], 0, "{v}");

    // The bench, against the clamped loop of the profile's numbers
    // (J 0.02 kg·m², k 50 N·m/rad, k_p 1, k_d 1.4 N·m·s/rad, b 0).
    let out = new_tonus(&["bench", "wrist-sea", "--json"]);
    let v = json(&out);
    let (j, k, kp, kd) = (0.02_f64, 50.0_f64, 1.0_f64, 1.4_f64);
    let wn = (k * (1.0 + kp) / j).sqrt();
    let zeta = kd / (2.0 * (j * k * (1.0 + kp)).sqrt());
    let overshoot_pct = 100.0 * (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
    let peak_s = std::f64::consts::PI / (wn * (1.0 - zeta * zeta).sqrt());
    let m = &v["measured"];
    assert!(
        (m["overshoot_pct"].as_f64().unwrap() - overshoot_pct).abs() < 2.0,
        "{v} against {overshoot_pct} %"
    );
    assert!(
        (m["peak_time_s"].as_f64().unwrap() - peak_s).abs() < 0.1 * peak_s,
        "{v} against {peak_s} s"
    );
    assert!(m["final_error_pct"].as_f64().unwrap().abs() < 1.0, "{v}");
    assert_eq!(v["all_outcomes_hold"], true, "{v}");
    // And `tonus bench --help` lists it beside the papers' benches.
    let help = String::from_utf8_lossy(&new_tonus(&["bench", "--help"]).stdout).to_string();
    assert!(
        help.contains("wrist-sea") && help.contains("mr-sea") && help.contains("ablation"),
        "{help}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());

    // Outside any checkout it says what it needs.
    let out = sb
        .tonus()
        .current_dir(&sb.dir)
        .args(["new-device", "elsewhere"])
        .output()
        .unwrap();
    assert!(
        !out.status.success() && stderr(&out).contains("no tonus checkout"),
        "{}",
        stderr(&out)
    );
}
