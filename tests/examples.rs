//! Every example under `examples/`, run as its doc says a user runs it.

mod common;

use common::*;
use std::path::PathBuf;

/// Where cargo put the examples it built with this test (`target/debug/examples`).
fn examples_dir() -> PathBuf {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_tonus"));
    let dir = exe.parent().unwrap().join("examples");
    assert!(
        dir.is_dir(),
        "{} missing: the examples are built with the tests (cargo nextest run / cargo test)",
        dir.display()
    );
    dir
}

/// The minimal plugin, its folder on the plugin path: `tonus plugins` lists it, and in
/// a lockstep session every reference it gives is −b·ω of the state it
/// stepped on, as the controller's trace shows.
#[test]
fn the_minimal_plugin_resists_velocity_by_its_damping() {
    let sb = Sandbox::new("explugin");
    let lib = examples_dir().join("libtonus_plugin_example_viscosity.so");
    assert!(lib.is_file(), "{} missing", lib.display());
    // The name its doc tells a session to use is the one it exports.
    let source = std::fs::read_to_string(root().join("examples/minimal_plugin.rs")).unwrap();
    assert!(source.contains("//! name = \"example-viscosity\""));
    // Its folder on the plugin path, as its doc says.
    let tonus = || {
        let mut cmd = sb.tonus();
        cmd.env("TONUS_PLUGIN_PATH", examples_dir());
        cmd
    };
    let out = tonus().arg("plugins").output().unwrap();
    let listed = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success() && listed.contains("example-viscosity"),
        "{listed}{}",
        stderr(&out)
    );
    let b = 0.4;
    let session = sb.write(
        "s.toml",
        &elbow_session(
            "lockstep",
            &format!("name = \"example-viscosity\"\ndamping_nms_per_rad = {b}"),
            EXAMINER,
        ),
    );
    let trace = sb.dir.join("trace");
    let out = tonus()
        .args([
            "run",
            session.to_str().unwrap(),
            "--duration",
            "3",
            "--trace",
        ])
        .arg(&trace)
        .arg("--json")
        .output()
        .unwrap();
    let v = json(&out);
    assert_eq!(v["trainers"][0]["behaviour_host"]["faults"], 0, "{v}");
    let csv = std::fs::read_to_string(trace.join("elbow-1.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (vel, tau) = (col("velocity_rad_s"), col("behaviour_torque_nm"));
    let (mut worst, mut largest, mut rows) = (0.0f64, 0.0f64, 0);
    for line in csv.lines().skip(1) {
        let f: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        worst = worst.max((f[tau] + b * f[vel]).abs());
        largest = largest.max((b * f[vel]).abs());
        rows += 1;
    }
    assert_eq!(rows, 3000);
    // The examiner's stretches peak near 3.8 rad/s: about 1.5 N·m.
    assert!(largest > 0.5, "the arm hardly moved: {largest} N·m");
    // The trace prints velocity and torque to 6 decimals: each off by
    // 5e-7 at most, so −b·ω to within (1 + b) 5e-7 = 7e-7 N·m.
    assert!(
        worst < 1e-6,
        "a reference off −b·ω by {worst} N·m (of {largest})"
    );
}

/// The client example against a running session: it reads the trainer's
/// state and swaps its behaviour; the session's summary counts the swap.
#[test]
fn the_client_example_reads_a_trainer_and_swaps_its_behaviour() {
    let sb = Sandbox::new("exclient");
    let session = sb.write(
        "s.toml",
        &elbow_session(
            "realtime",
            "name = \"lead-pipe\"",
            "kind = \"examiner\"\nstart_deg = 45.0\nend_deg = 150.0\nstretch_time_s = 1.0\nhold_s = 0.5\nrest_s = 0.5\nrepetitions = 100\n",
        ),
    );
    let child = sb.spawn_run(&session, 60, &[]);
    wait_for_trainer(&sb, "elbow-1", 3);
    let out = std::process::Command::new(examples_dir().join("read_and_swap"))
        .args([
            sb.namespace.as_str(),
            "elbow-1",
            "virtual-spring",
            "stiffness_nm_per_rad=5",
            "rest_position_rad=1.5",
        ])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    let v = interrupt(child);
    assert!(out.status.success(), "{said}{}", stderr(&out));
    assert!(said.starts_with("elbow-1: cycle "), "{said}");
    assert!(said.contains("took over at cycle"), "{said}");
    let host = &v["trainers"][0]["behaviour_host"];
    assert_eq!(host["swaps"], 1, "{v}");
    assert!(
        host["behaviour"]
            .as_str()
            .unwrap()
            .contains("virtual-spring"),
        "{v}"
    );
    // Refused as a user would be told: a trainer that is not there.
    let out = std::process::Command::new(examples_dir().join("read_and_swap"))
        .args([sb.namespace.as_str(), "elbow-9", "virtual-spring"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(stderr(&out).contains("read_and_swap:"), "{}", stderr(&out));
}

/// The session built in code: the file it writes is what `tonus check`
/// reads, and its run is the one the file asks for (4 s in lockstep at
/// 1 kHz, lead-pipe).
#[test]
fn the_session_built_in_code_runs_as_written() {
    let sb = Sandbox::new("exsession");
    let file = sb.dir.join("built.toml");
    let out = std::process::Command::new(examples_dir().join("session_in_code"))
        .arg(&file)
        .env("TONUS_NAMESPACE", &sb.namespace)
        .env("TONUS_BIN", env!("CARGO_BIN_EXE_tonus"))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{said}{}", stderr(&out));
    assert!(said.contains("ran 4000 cycles with lead-pipe"), "{said}");
    let check = sb.run(&["check", file.to_str().unwrap()]);
    assert!(check.status.success(), "{}", stderr(&check));
    let text = std::fs::read_to_string(&file).unwrap();
    let written: toml::Table = text.parse().unwrap();
    assert_eq!(written["session"]["clock"].as_str(), Some("lockstep"));
    assert_eq!(
        written["trainer"][0]["behaviour"]["updrs"].as_str(),
        Some("2")
    );
}
