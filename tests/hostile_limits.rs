//! Hostile input, second round: a run that went wrong never exits 0, every
//! limit binds by what the profile's actuator delivers, `check` applies the
//! plugin's and the station's own rules, and every refusal says what is
//! wrong and where, without Debug text or a file's contents. (The
//! recording-path cases are in `recording_target.rs`, the seconds that
//! panicked in `hostile.rs`.)

mod common;

use common::{EXAMINER, Sandbox, elbow_session, root, stderr};
use std::path::Path;

/// `tonus check FILE` in the sandbox: (accepted, stderr).
fn check(sb: &Sandbox, file: &Path) -> (bool, String) {
    let out = sb.run(&["check", file.to_str().unwrap()]);
    (out.status.success(), stderr(&out))
}

/// `file` of `profiles/` with `from` replaced by `to` (which must be there).
fn mutated(file: &str, from: &str, to: &str) -> String {
    let text = std::fs::read_to_string(root().join("profiles").join(file)).unwrap();
    assert!(text.contains(from), "{file} has no {from:?}");
    text.replacen(from, to, 1)
}

/// A shipped session written into the sandbox with its profiles absolute.
fn session_of(file: &str) -> String {
    let text = std::fs::read_to_string(root().join("profiles/sessions").join(file)).unwrap();
    text.replace("\"../", &format!("\"{}/profiles/", root().display()))
}

/// Item 2: `demo-can.toml` with an operator whose damping (2^63 N·m·s/rad)
/// drags the elbow to 0°, 45° below its range, while the C620 (simulated
/// on the bus) stays finite: the run used to say "session complete", exit 0.
#[test]
fn a_run_that_left_its_range_exits_non_zero_and_says_why() {
    let sb = Sandbox::new("wrong");
    let text = session_of("demo-can.toml").replace(
        "damping_nms_per_rad = 2.0",
        "damping_nms_per_rad = 9223372036854775807",
    );
    let file = sb.write("can.toml", &text);
    let out = sb.run(&["run", file.to_str().unwrap(), "--lockstep", "--json"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("the run did not do what it was asked"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let problems: Vec<&str> = v["problems"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|p| p.as_str())
        .collect();
    let left: Vec<&&str> = problems
        .iter()
        .filter(|p| p.starts_with("elbow-1: joint elbow left its range of motion 45.0°..150.0°"))
        .collect();
    assert_eq!(left.len(), 1, "{problems:?}");
    // Dragged that hard the elbow also trips the over-speed guard, and the
    // supervisor re-enables it 300 ms later on its own (wall) clock, which a
    // lockstep run outpaces by a varying amount: some runs are then off for
    // most of their cycles. That is said too, as what it is, and nothing
    // else is.
    assert!(
        problems.iter().all(|p| p.contains("left its range")
            || (p.contains("the output was off") && !p.contains(" 0 over-speed trips"))),
        "{problems:?}"
    );
    // The driver's own report is the evidence: its smallest position is
    // more than a tenth of the 105° range below 45°.
    let j = &v["trainers"][0]["driver"]["joints"][0];
    assert!(
        j["position_min"].as_f64().unwrap() < (45.0f64 - 10.5).to_radians(),
        "{j}"
    );
    // The shipped session itself is a run that did what it was asked.
    let ok = sb.write("ok.toml", &session_of("demo-can.toml"));
    let out = sb.run(&["run", ok.to_str().unwrap(), "--lockstep", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["problems"], serde_json::json!([]), "{v}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// Item 3: `stretch_sign = 0` passed `check`; at start the plugin refused
/// it and the safe behaviour ran the whole session, exit 0. Now `check` and
/// `run` apply the plugin's own refusal, at its line, before anything runs.
#[test]
fn check_and_run_apply_the_plugins_own_refusal() {
    let sb = Sandbox::new("create");
    let text = elbow_session(
        "lockstep",
        "name = \"spasticity\"\nmuscle = \"biceps\"\nmas = \"1+\"\nstretch_sign = 0",
        EXAMINER,
    );
    let file = sb.write("sign.toml", &text);
    let (ok, err) = check(&sb, &file);
    assert!(!ok, "accepted");
    let line = text
        .lines()
        .position(|l| l.starts_with("stretch_sign"))
        .unwrap()
        + 1;
    assert!(
        err.contains(&format!("sign.toml:{line}:"))
            && err.contains("trainer[0].behaviour.stretch_sign")
            && err.contains("stretch_sign must be +1 (biceps) or -1 (triceps)"),
        "{err}"
    );
    let out = sb.run(&["run", file.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("stretch_sign must be +1"),
        "{}",
        stderr(&out)
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());

    // The assistance plugin's substeps are whole steps (1.5 was rounded).
    let text = session_of("elbow-assistance.toml").replacen(
        "name = \"assistance\"",
        "name = \"assistance\"\nsubsteps = 1.5",
        1,
    );
    let file = sb.write("substeps.toml", &text);
    let (ok, err) = check(&sb, &file);
    assert!(
        !ok && err.contains("behaviour.substeps") && err.contains("whole number"),
        "{err}"
    );
}

/// Item 4: the station did not start and the session ran on, exit 0. A
/// station that cannot start now stops the run before it begins, and
/// `check` refuses what `serve` would.
#[test]
fn a_station_that_cannot_start_stops_the_run() {
    let sb = Sandbox::new("station");
    // A port that is taken: `check` cannot know, `serve` fails to listen.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let text = elbow_session("lockstep", "name = \"safe\"", EXAMINER).replacen(
        "[session]\n",
        &format!("[session]\nserve = \"127.0.0.1:{port}\"\n"),
        1,
    );
    let file = sb.write("taken.toml", &text);
    assert!(check(&sb, &file).0, "{}", check(&sb, &file).1);
    let out = sb.run(&["run", file.to_str().unwrap(), "--json"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "the station ([session] serve = \"127.0.0.1:{port}\") did not start"
        )) && err.contains("listening on 127.0.0.1"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "a summary of a run that never ran");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());

    // What `serve` refuses, `check` refuses at its line.
    let token = sb.dir.join("token");
    std::fs::write(&token, "0123456789abcdef0123\n").unwrap();
    std::fs::set_permissions(&token, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
    let station = |extra: &str| {
        elbow_session("lockstep", "name = \"safe\"", EXAMINER).replacen(
            "[session]\n",
            &format!("[session]\nserve = \"127.0.0.1:0\"\n{extra}\n"),
            1,
        )
    };
    let cases = [
        (
            "endpoint",
            station("zenoh_listen = [\"tcp/a b c:7447\"]"),
            "zenoh_listen[0]",
            "is no Zenoh endpoint",
        ),
        (
            "readable",
            station(&format!("serve_token_file = \"{}\"", token.display())),
            "serve_token_file",
            "can be read by others (mode 644); chmod 600 it",
        ),
        (
            "folder",
            station(&format!("serve_token_file = \"{}\"", sb.dir.display())),
            "serve_token_file",
            "is not a file",
        ),
        (
            "dots",
            station("zenoh_listen = [\"tcp/127.0.0.1:0\"]\nzenoh_host = \"..\""),
            "zenoh_host",
            "not only dots",
        ),
        (
            "rate",
            station("zenoh_listen = [\"tcp/127.0.0.1:0\"]\nzenoh_rate_hz = 1e-320"),
            "zenoh_rate_hz",
            "from 1 to 1000",
        ),
    ];
    for (name, text, key, needle) in cases {
        let file = sb.write(&format!("{name}.toml"), &text);
        let (ok, err) = check(&sb, &file);
        let line = text
            .lines()
            .position(|l| l.starts_with(key.split('[').next().unwrap()))
            .unwrap()
            + 1;
        assert!(!ok, "{name}: accepted");
        assert!(
            err.contains(&format!("{name}.toml:{line}:"))
                && err.contains(key)
                && err.contains(needle),
            "{name}: {err}"
        );
        assert!(
            !err.contains("Json5Err") && !err.contains(".cargo"),
            "{name}: {err}"
        );
    }
    // `serve` itself says the same, in its own words.
    let out = sb.run(&["serve", "--zenoh-listen", "tcp/a b c:7447"]);
    let err = stderr(&out);
    assert!(
        !out.status.success()
            && err.contains("--zenoh-listen")
            && err.contains("is no Zenoh endpoint"),
        "{err}"
    );
    let out = sb.run(&["serve", "--token-file", sb.dir.to_str().unwrap()]);
    let err = stderr(&out);
    assert!(
        !out.status.success() && err.contains("is not a file"),
        "{err}"
    );
    drop(taken);
}

/// Item 5: a limit beyond what the profile's actuator delivers (its motor
/// constants, gearing, current limit, springs) or what any person's joint
/// does protects nobody: each is refused at its key, naming both figures.
#[test]
fn every_limit_binds() {
    let sb = Sandbox::new("limits");
    let cases = [
        (
            "nesm-gamma.toml",
            "torque_max_nm = 25.0",
            "torque_max_nm = 1e308",
            "joint[0].torque_max_nm",
            // 0.2 N·m at the motor through the 160:1 harmonic drive.
            "motor_peak_torque_nm x gear_ratio = 32 N·m",
        ),
        (
            "elbow-pendulum.toml",
            "torque_limit_nm = 15.0",
            "torque_limit_nm = 1e308",
            "motor.torque_limit_nm",
            // 5.70 N·m/A x 2.63 A.
            "current_limit_a = 14.991 N·m",
        ),
        (
            "elbow-trainer.toml",
            "peak_torque_nm = 5.0",
            "peak_torque_nm = 1e308",
            "motor.peak_torque_nm",
            // 0.3 N·m/A x 16.7 A.
            "current_limit_a = 5.01 N·m",
        ),
        (
            "mr-sea.toml",
            "force_limit_n = 20.0",
            "force_limit_n = 1e308",
            "joint.force_limit_n",
            "is 36 N",
        ),
        (
            "elbow-trainer.toml",
            "velocity_limit_deg_s = 720.0",
            "velocity_limit_deg_s = 1e308",
            "joint.velocity_limit_deg_s",
            // 50 rad/s in degrees.
            "faster than 2864.79 °/s",
        ),
        (
            "nesm-gamma.toml",
            "velocity_limit_rad_s = 6.0",
            "velocity_limit_rad_s = 1e308",
            "joint[0].velocity_limit_rad_s",
            "faster than 50 rad/s",
        ),
        (
            "elbow-trainer.toml",
            "rom_max_deg = 150.0",
            "rom_max_deg = 1e308",
            "joint.rom_max_deg",
            "within ±360 ° (one turn)",
        ),
        (
            "elbow-pendulum.toml",
            "rom_max_rad = 1.57",
            "rom_max_rad = 1e308",
            "joint.rom_max_rad",
            "within ±6.28319 rad (one turn)",
        ),
        (
            "elbow-trainer.toml",
            "temperature_limit_c = 80.0",
            "temperature_limit_c = 1e308",
            "backend.temperature_limit_c",
            "155 °C",
        ),
        (
            "elbow-trainer.toml",
            "watchdog_resume_s = 0.25",
            "watchdog_resume_s = 1e308",
            "device.watchdog_resume_s",
            "at most 1 s",
        ),
        (
            "mr-sea.toml",
            "command_timeout_s = 0.005",
            "command_timeout_s = 1e308",
            "device.command_timeout_s",
            "at most 0.1 s",
        ),
        (
            "elbow-trainer.toml",
            "answer_timeout_s = 0.5",
            "answer_timeout_s = 1e308",
            "backend.answer_timeout_s",
            "from 0.001 to 60 s",
        ),
        (
            "elbow-trainer.toml",
            "feedback_timeout_s = 0.005",
            "feedback_timeout_s = 1e-320",
            "backend.feedback_timeout_s",
            "shorter than the C620's feedback period",
        ),
        (
            "elbow-trainer.toml",
            "rate_hz = 1000 ",
            "rate_hz = 1e-320 ",
            "device.rate_hz",
            "too slow for a haptic loop",
        ),
        (
            "nesm-gamma.toml",
            "real_pole_factors = [1.0, 2.0]",
            "real_pole_factors = [1.0, 2.0, 3.0, 4.0, 5.0]",
            "real_pole_factors",
            "exactly 2 values; this one has 5",
        ),
        (
            "nesm-gamma.toml",
            "name = \"sF/E\"",
            "name = \"sA/A\"",
            "joint[1].name",
            "named twice",
        ),
    ];
    for (n, (file, from, to, key, needle)) in cases.into_iter().enumerate() {
        let text = mutated(file, from, to);
        let path = sb.write(&format!("p{n}.toml"), &text);
        let (ok, err) = check(&sb, &path);
        // The line of the value replaced (the same line count as before).
        let original = mutated(file, from, from);
        let line = original[..original.find(from).unwrap()].lines().count() + 1;
        assert!(!ok, "{to} in {file}: accepted");
        assert!(
            err.contains(&format!("p{n}.toml:{line}:"))
                && err.contains(key)
                && err.contains(needle),
            "{to} in {file}: {err}"
        );
        // In the unit it was written in: 1e308 °/s, not 1.7e306 rad/s.
        assert!(!err.contains("e306"), "{err}");
    }
}

/// Items 7, 9-13: a too-large session is refused before any profile is
/// read, at the trainer past the limit; messages name the key or table;
/// a file that is no TOML file is named, never quoted; no Debug text.
#[test]
fn refusals_say_what_is_wrong_and_where() {
    let sb = Sandbox::new("words");
    // 1,000 trainers whose profile does not exist: refused for their
    // number (not 1,000 missing profiles), at the 65th.
    let mut text = String::from("[session]\nname = \"big\"\nclock = \"lockstep\"\n");
    for i in 0..1000 {
        text.push_str(&format!(
            "\n[[trainer]]\nid = \"t{i}\"\nprofile = \"missing-{i}.toml\"\n[trainer.behaviour]\nname = \"safe\"\n"
        ));
    }
    let file = sb.write("big.toml", &text);
    let (ok, err) = check(&sb, &file);
    let line_65 = text.match_indices("[[trainer]]").nth(64).unwrap().0;
    let line_65 = text[..line_65].lines().count() + 1;
    assert!(!ok);
    assert!(
        err.contains(&format!("big.toml:{line_65}:"))
            && err.contains("at most 64 trainers; this one lists 1000")
            && !err.contains("missing-"),
        "{err}"
    );

    let cases = [
        (
            "dup",
            "[session]\nname = \"a\"\n[session]\nname = \"b\"\n",
            "dup.toml:3:",
            "duplicate key `session`",
        ),
        (
            "huge",
            "[session]\nname = \"a\"\nstep_budget_us = 18446744073709551616\n",
            "huge.toml:3:",
            "the integer 18446744073709551616 is too large for TOML",
        ),
        (
            "neither",
            "x = 1\n",
            "neither.toml:1:1: neither a profile",
            "nor a session",
        ),
    ];
    for (name, text, at, needle) in cases {
        let file = sb.write(&format!("{name}.toml"), text);
        let (ok, err) = check(&sb, &file);
        assert!(
            !ok && err.contains(at) && err.contains(needle),
            "{name}: {err}"
        );
        assert!(
            !err.contains("i128") && !err.contains("key ``"),
            "{name}: {err}"
        );
    }

    // A profile that is /etc/passwd: named, never quoted.
    let passwd = std::fs::read_to_string("/etc/passwd").unwrap();
    let first = passwd.lines().next().unwrap();
    let text = elbow_session("lockstep", "name = \"safe\"", EXAMINER).replace(
        &common::elbow_profile().display().to_string(),
        "/etc/passwd",
    );
    let file = sb.write("passwd.toml", &text);
    for out in [
        sb.run(&["check", file.to_str().unwrap()]),
        sb.run(&["check", "/etc/passwd"]),
        sb.run(&[
            "can",
            "sim-motor",
            "--profile",
            "/etc/passwd",
            "--bus",
            "sim:x",
        ]),
    ] {
        let err = stderr(&out);
        assert!(
            !out.status.success() && err.contains("/etc/passwd"),
            "{err}"
        );
        assert!(!err.contains(first), "quoted the file: {err}");
    }

    // A plot into a folder that is not there, and a recording cut short.
    let rec = sb.dir.join("run.mcap");
    let session = sb.write(
        "rec.toml",
        &elbow_session("lockstep", "name = \"safe\"", EXAMINER),
    );
    let out = sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = sb.run(&["plot", rec.to_str().unwrap(), "-o", "/nonexistent/x.png"]);
    let err = stderr(&out);
    assert!(
        !out.status.success()
            && err.contains("writing /nonexistent/x.png: No such file or directory"),
        "{err}"
    );
    assert!(
        !err.contains("ImageError") && !err.contains("Os {"),
        "{err}"
    );
    let bytes = std::fs::read(&rec).unwrap();
    let cut = sb.dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out = sb.run(&["plot", cut.to_str().unwrap()]);
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("ends before its footer: the recording was cut short"),
        "{err}"
    );
    let out = sb.run(&["plot", rec.to_str().unwrap()]);
    assert!(!stderr(&out).contains("cut short"), "{}", stderr(&out));

    // Names a crate or a trainer id cannot carry.
    let long = "a".repeat(300);
    for args in [
        ["new-plugin", long.as_str()],
        ["new-device", long.as_str()],
        ["new-device", "host"],
    ] {
        let mut cmd = sb.tonus();
        cmd.current_dir(&sb.dir).args(args);
        let out = cmd.output().unwrap();
        let err = stderr(&out);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            err.contains("too long: at most 32") || err.contains("\"host\" is reserved"),
            "{args:?}: {err}"
        );
        assert!(!err.contains("os error"), "{args:?}: {err}");
    }
}
