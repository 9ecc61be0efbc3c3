//! The hardware path on a virtual CAN bus: the elbow trainer's driver talks
//! to a C620 drive by its frames, and `tonus can sim-motor` plays the drive,
//! the motor and the plant behind the wire. In lockstep, so every figure is
//! deterministic; the frames are read off the bus with `tonus can dump`.

mod common;

use common::bus::{drive_timeout_after_a_killed_driver, dump, started, stop, stop_dump};
use common::{EXAMINER, Sandbox, elbow_profile, json, root, stderr};
use std::process::{Child, Stdio};

/// A session of `elbow-1` on the C620 over `bus` (with `backend` lines
/// added), and, if `bystander`, a simulated `elbow-2` beside it.
fn session(sb: &Sandbox, bus: &str, backend: &str, bystander: bool) -> std::path::PathBuf {
    let profile = elbow_profile();
    let mut text = format!(
        "[session]\nname = \"can\"\nclock = \"lockstep\"\n\n[[trainer]]\nid = \"elbow-1\"\nprofile = \"{}\"\n\n[trainer.backend]\nkind = \"c620\"\nbus = \"{bus}\"\n{backend}\n\n[trainer.behaviour]\nname = \"spasticity\"\nmuscle = \"biceps\"\nmas = \"1+\"\n\n[trainer.operator]\n{EXAMINER}",
        profile.display()
    );
    if bystander {
        text += &format!(
            "\n[[trainer]]\nid = \"elbow-2\"\nprofile = \"{}\"\n\n[trainer.behaviour]\nname = \"spasticity\"\nmuscle = \"biceps\"\nmas = \"1+\"\n\n[trainer.operator]\n{EXAMINER}",
            profile.display()
        );
    }
    sb.write("can.toml", &text)
}

/// The simulated drive of `elbow-1` of `session`, lockstep, with `inject`.
fn sim_motor(sb: &Sandbox, session: &std::path::Path, extra: &[&str]) -> Child {
    let child = sb
        .tonus()
        .args([
            "can",
            "sim-motor",
            "--lockstep",
            "--trainer",
            "elbow-1",
            "--session",
        ])
        .arg(session)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    started(child, false, "ready: C620 drive").0
}

/// The set-points of drive 1 in dumped lines (`200#...`), A x 819.2.
fn setpoints(lines: &[String]) -> Vec<i16> {
    lines
        .iter()
        .filter_map(|l| l.split_whitespace().nth(1))
        .filter_map(|f| f.strip_prefix("200#"))
        .map(|d| {
            i16::from_str_radix(&d[0..4], 16)
                .unwrap_or_else(|_| u16::from_str_radix(&d[0..4], 16).unwrap() as i16)
        })
        .collect()
}

#[test]
fn the_demo_over_the_wire_tracks_as_the_direct_simulation_and_no_frame_exceeds_the_current_limit() {
    let sb = Sandbox::new("candemo");
    let bus = dump(&sb, "elbow-1");
    // The shipped session, as a user runs it, in lockstep.
    let wire = json(&sb.run(&[
        "run",
        "profiles/sessions/demo-can.toml",
        "--lockstep",
        "--json",
    ]));
    let frames = stop_dump(bus);
    let direct = json(&sb.run(&["run", "profiles/sessions/demo.toml", "--lockstep", "--json"]));
    let (w, d) = (&wire["trainers"][0], &direct["trainers"][0]);
    assert_eq!(wire["ended"], "session complete", "{wire}");
    assert_eq!(w["driver"]["cycles"], d["driver"]["cycles"]);
    let rmse = |v: &serde_json::Value| v["controller"]["rmse_nm"][0].as_f64().unwrap();
    let (rw, rd) = (rmse(w), rmse(d));
    assert!(
        (rw - rd).abs() <= 0.10 * rd,
        "RMSE over the wire {rw} vs direct {rd}"
    );
    for key in ["position_min", "position_max"] {
        let (a, b) = (
            w["driver"]["joints"][0][key].as_f64().unwrap(),
            d["driver"]["joints"][0][key].as_f64().unwrap(),
        );
        assert!((a - b).abs().to_degrees() < 0.5, "{key}: {a} vs {b}");
    }
    let counters = &w["driver"]["device_counters"];
    // Each cycle the drive answers with two frames (encoder, feedback).
    assert_eq!(counters["can_frames_received"], 2 * 7000, "{counters}");
    assert_eq!(counters["can_frames_ignored"], 0, "{counters}");
    // Every set-point on the wire: the profile's 16.7 A at most (25 N·m was
    // asked at the peak), and the last one zero.
    let sp = setpoints(&frames);
    assert!(sp.len() >= 7000, "{} set-points dumped", sp.len());
    // The effort limit binds first: 25 N·m / (0.3 N·m/A x 5) = 16.667 A.
    let limit = (16.7f64 * 819.2).round() as u16;
    let peak = sp.iter().map(|v| v.unsigned_abs()).max().unwrap();
    assert!(peak <= limit, "peak set-point {peak}, limit {limit}");
    assert_eq!(peak, (25.0f64 / 1.5 * 819.2).round() as u16);
    assert_eq!(*sp.last().unwrap(), 0);
    assert!(
        frames
            .iter()
            .any(|l| l.contains("C620 drive 1 feedback: angle"))
    );
}

#[test]
fn feedback_lost_mid_run_turns_the_output_off_within_the_bound_and_spares_the_other_trainer() {
    let sb = Sandbox::new("cansilent");
    let s = session(&sb, "sim:t1", "answer_timeout_s = 0.05", true);
    let bus = dump(&sb, "t1");
    let drive = sim_motor(&sb, &s, &["--inject", "silent@2"]);
    let out = sb.run(&["run", s.to_str().unwrap(), "--json"]);
    stop(drive);
    let frames = stop_dump(bus);
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(text.trim())
        .unwrap_or_else(|e| panic!("{e}: {text} {}", stderr(&out)));
    let victim = &v["trainers"][0];
    let fault = &victim["driver"]["device_fault"];
    // The plant's 2 s are cycle 2000 (the probe's answer took no time);
    // five cycles without feedback latch the fault.
    let cycle = fault["cycle"].as_u64().unwrap();
    assert!((2000..=2006).contains(&cycle), "{fault}");
    let what = fault["what"].as_str().unwrap();
    assert!(
        what.contains("no feedback from C620 drive 1 on sim:t1 for 5 cycles"),
        "{what}"
    );
    assert!(
        v["incidents"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["trainer"] == "elbow-1"
                && i["what"]
                    .as_str()
                    .unwrap()
                    .contains("no feedback from C620 drive 1")),
        "{}",
        v["incidents"]
    );
    // The last set-point on the bus is zero current.
    assert_eq!(*setpoints(&frames).last().unwrap(), 0);
    // The other trainer ran its whole session, untouched.
    let other = &v["trainers"][1];
    assert_eq!(other["driver"]["cycles"], 7000, "{other}");
    assert!(other["driver"]["device_fault"].is_null());
    assert!(
        v["incidents"]
            .as_array()
            .unwrap()
            .iter()
            .all(|i| i["trainer"] != "elbow-2")
    );
}

#[test]
fn bus_off_and_over_temperature_fault_with_their_reason_and_a_zero_last_frame() {
    for (inject, expect) in [
        ("bus-off@1", "sim:t2: error frame: bus-off"),
        (
            "overheat@1",
            "the motor is at 120 degC, over the profile's 80 degC: current ramped down",
        ),
    ] {
        let sb = Sandbox::new("canfault");
        let s = session(&sb, "sim:t2", "answer_timeout_s = 0.05", false);
        let bus = dump(&sb, "t2");
        let drive = sim_motor(&sb, &s, &["--inject", inject]);
        let out = sb.run(&["run", s.to_str().unwrap(), "--json"]);
        stop(drive);
        let frames = stop_dump(bus);
        let text = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value =
            serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
        let fault = &v["trainers"][0]["driver"]["device_fault"];
        assert!(
            fault["what"].as_str().is_some_and(|w| w.contains(expect)),
            "{inject}: {fault}"
        );
        let cycle = fault["cycle"].as_u64().unwrap();
        let sp = setpoints(&frames);
        assert_eq!(*sp.last().unwrap(), 0, "{inject}");
        if inject.starts_with("overheat") {
            // Ramped down over the profile's fault_ramp_s (the default 10
            // ms: 10 cycles) from the cycle that saw 120 degC, then off.
            assert!((1010..=1012).contains(&cycle), "{fault}");
            // The probe's set-point is the first: cycle k's is sp[k]. Within
            // the ramp the set-point is the limited command (at most the
            // effort limit's 13653) scaled down a tenth per cycle.
            let full = (25.0f64 / 1.5 * 819.2).round();
            for j in 0..12 {
                let bound = (full * (10.0 - j as f64) / 10.0).max(0.0) + 2.0;
                let v = f64::from(sp[1002 + j]).abs();
                assert!(
                    v <= bound,
                    "cycle {}: set-point {v} over the ramp's {bound}",
                    1002 + j
                );
            }
            assert!(
                sp[cycle as usize..].iter().all(|&v| v == 0),
                "not off after the fault"
            );
        } else {
            assert!((1000..=1002).contains(&cycle), "{fault}");
        }
    }
}

#[test]
fn a_drive_id_that_never_answers_refuses_to_start_and_names_the_bus_and_the_id() {
    let sb = Sandbox::new("canid");
    let s = session(&sb, "sim:t3", "drive_id = 2\nanswer_timeout_s = 0.1", false);
    // The drive on the bus is drive 1.
    let drive = sim_motor(&sb, &s, &["--drive-id", "1"]);
    let out = sb.run(&["run", s.to_str().unwrap(), "--json"]);
    stop(drive);
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(
        err.contains("no C620 drive 2 answers on sim:t3 (no frame 0x202 within 0.1 s)"),
        "{err}"
    );
    // Beside a trainer that runs, the same: the run fails and says which
    // trainer did not run, the other ran whole.
    let s = session(&sb, "sim:t3", "drive_id = 2\nanswer_timeout_s = 0.1", true);
    let drive = sim_motor(&sb, &s, &["--drive-id", "1"]);
    let out = sb.run(&["run", s.to_str().unwrap(), "--json"]);
    stop(drive);
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("no C620 drive 2 answers on sim:t3"), "{err}");
    assert!(
        err.contains("elbow-1: its driver left no report, so the trainer did not run"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["trainers"][0]["driver"].is_null(), "{v}");
    assert!(
        v["trainers"][1]["driver"]["cycles"].as_u64().unwrap() > 0,
        "{v}"
    );
    assert!(v["trainers"][1]["driver"]["device_fault"].is_null(), "{v}");
}

#[test]
fn can_commands_report_what_is_on_the_bus_and_refuse_bad_input() {
    let sb = Sandbox::new("cancmd");
    // A real-time simulated drive streams its feedback: probe lists it.
    let drive = sb
        .tonus()
        .args(["can", "sim-motor", "--bus", "sim:p", "--profile"])
        .arg(elbow_profile())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (drive, _) = started(drive, false, "ready: C620 drive 1 on sim:p");
    let out = sb.run(&["can", "probe", "--bus", "sim:p"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("C620 drive 1 (feedback 0x201):"), "{text}");
    assert!(text.contains("other frames 301:"), "{text}");
    stop(drive);
    // Nothing on another bus.
    let out = sb.run(&["can", "probe", "--bus", "sim:q", "--seconds", "0.1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("no C620 drive answers on sim:q"));
    // A frame sent is a frame dumped, decoded.
    let bus = dump(&sb, "p");
    let sent = sb.run(&["can", "send", "--bus", "sim:p", "200#0333C00000000000"]);
    assert!(sent.status.success(), "{}", stderr(&sent));
    std::thread::sleep(std::time::Duration::from_millis(100));
    let lines = stop_dump(bus);
    assert!(
        lines.iter().any(|l| l.contains("200#0333C00000000000")
            && l.contains("C620 set-points, drive 1: +1.000 A, 2: -20.000 A")),
        "{lines:?}"
    );
    for (args, says) in [
        (
            &["can", "send", "--bus", "sim:p", "200#0"][..],
            "is not a frame",
        ),
        (
            &["can", "dump", "--bus", "sim:a.b"][..],
            "must be a SocketCAN interface",
        ),
        (
            &[
                "can",
                "sim-motor",
                "--bus",
                "sim:p",
                "--profile",
                "profiles/elbow-trainer.toml",
                "--inject",
                "boom@1",
            ][..],
            "write KIND@SECONDS",
        ),
        (
            &[
                "can",
                "sim-motor",
                "--bus",
                "sim:p",
                "--profile",
                "profiles/elbow-trainer.toml",
                "--drive-id",
                "9",
            ][..],
            "a C620's id is 1 to 8",
        ),
    ] {
        let out = sb.tonus().args(args).current_dir(root()).output().unwrap();
        assert!(!out.status.success(), "{args:?}");
        assert!(stderr(&out).contains(says), "{args:?}: {}", stderr(&out));
    }
}

#[test]
fn a_session_refuses_a_bad_backend_with_its_place() {
    let sb = Sandbox::new("cancheck");
    for (bus, backend, says) in [
        ("sim:c", "drive_id = 9", "a C620's id is 1 to 8 (got 9)"),
        (
            "can0",
            "simulated_drive = true",
            "the simulated drive needs kind = \"c620\" on a virtual bus",
        ),
        (
            "sim:c",
            "joint_encoder_id = 0x201",
            "outside the C620's 0x1ff-0x208",
        ),
        (
            "sim:c",
            "feedback_timeout_s = 1.0",
            "a drive silent for more than 0.1 s is not controlled",
        ),
        (
            "sim:a.b",
            "",
            "must be a SocketCAN interface (can0, vcan0) or sim:NAME",
        ),
    ] {
        let s = session(&sb, bus, backend, false);
        let out = sb.run(&["check", s.to_str().unwrap()]);
        assert!(!out.status.success(), "{backend}");
        let all = format!("{}{}", String::from_utf8_lossy(&out.stdout), stderr(&out));
        assert!(all.contains(says), "{backend}: {all}");
        assert!(
            all.contains("trainer.backend")
                || all.contains("[[trainer]]")
                || all.contains("backend"),
            "{all}"
        );
    }
    // A robot without hardware refuses the table.
    let mr = common::mr_sea_profile();
    let s = sb.write(
        "mr.toml",
        &format!("[session]\nname = \"m\"\nclock = \"lockstep\"\n\n[[trainer]]\nid = \"m\"\nprofile = \"{}\"\n\n[trainer.backend]\nkind = \"c620\"\n\n[trainer.behaviour]\nname = \"safe\"\n", mr.display()),
    );
    let out = sb.run(&["check", s.to_str().unwrap()]);
    let all = format!("{}{}", String::from_utf8_lossy(&out.stdout), stderr(&out));
    assert!(all.contains("runs simulated only"), "{all}");
}

/// SocketCAN: the same session over a kernel `vcan0`, the simulated drive
/// on the same interface. This machine (and CI) has no vcan module; on one
/// that has, create the interface (README, "Real hardware") and run
/// `cargo test --test can -- --ignored`.
#[test]
#[ignore = "needs a vcan0 interface (sudo modprobe vcan; see the README)"]
fn the_session_runs_over_socketcan_vcan0() {
    let sb = Sandbox::new("vcan");
    let s = session(&sb, "vcan0", "", false);
    let drive = sim_motor(&sb, &s, &[]);
    let wire = json(&sb.run(&["run", s.to_str().unwrap(), "--json"]));
    stop(drive);
    let t = &wire["trainers"][0];
    assert_eq!(t["driver"]["cycles"], 7000, "{t}");
    assert_eq!(
        t["driver"]["device_counters"]["can_frames_received"],
        2 * 7000,
        "{t}"
    );
}

#[test]
fn bench_loop_prints_the_wire_beside_the_direct_simulation() {
    let sb = Sandbox::new("canbench");
    let out = sb
        .tonus()
        .args([
            "bench",
            "loop",
            "--session",
            "profiles/sessions/demo-can.toml",
            "--duration",
            "1",
            "--json",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    let v = json(&out);
    assert_eq!(v["cycles"], 1000, "{v}");
    assert_eq!(v["direct"]["cycles"], 1000, "{v}");
    // The wire ran: the drive answered every cycle or so (real time: the
    // drive streams on its own clock).
    let received = v["device_counters"]["can_frames_received"]
        .as_u64()
        .unwrap();
    assert!(received > 1500, "{v}");
    assert!(v["direct"]["device_step_us_per_cycle"].as_f64().unwrap() > 0.0);
    assert!(v["rmse_nm"].as_f64().unwrap() > 0.0 && v["direct"]["rmse_nm"].as_f64().unwrap() > 0.0);
}

/// A driver killed (SIGKILL: no last zero set-point) leaves its C620 with
/// the last current and no one commanding it; the drive's own timeout
/// zeroes it. In real time, the drive on its own clock.
#[test]
fn a_killed_driver_leaves_the_drive_to_its_own_timeout() {
    let sb = Sandbox::new("cankill");
    let s = sb.write(
        "kill.toml",
        &format!(
            "[session]\nname = \"kill\"\nclock = \"realtime\"\n\n[[trainer]]\nid = \"elbow-1\"\nprofile = \"{}\"\n\n[trainer.backend]\nkind = \"c620\"\nbus = \"sim:ck\"\nanswer_timeout_s = 5.0\n\n[trainer.behaviour]\nname = \"spasticity\"\nmuscle = \"biceps\"\nmas = \"1+\"\n\n[trainer.operator]\n{EXAMINER}",
            elbow_profile().display()
        ),
    );
    // Its 100 ms, as the drive counts them on its own 1 kHz clock.
    let ms = drive_timeout_after_a_killed_driver(
        &sb,
        &s,
        ("c620", "elbow-1"),
        "the drive's own timeout, current zero",
    );
    assert!((100.0..=101.0).contains(&ms), "{ms} ms");
}

/// A simulated drive says `ready` (which the supervisor and these tests
/// start on) only once it is at its real-time setting: locking its memory
/// takes tens of ms, in which it answers nothing, and a driver started on
/// an earlier word latched "no feedback for 5 cycles". Read from /proc the
/// moment the line arrives: the loop's policy (`stat` field 41, 1 is
/// SCHED_FIFO) and its locked memory (`status` VmLck).
#[test]
fn a_simulated_drive_is_ready_only_at_its_real_time_setting() {
    let sb = Sandbox::new("canready");
    for (profile, ready) in [
        (elbow_profile(), "ready: C620 drive 1"),
        (
            root().join("profiles/elbow-pendulum.toml"),
            "ready: EPOS2 node 1",
        ),
    ] {
        let child = sb
            .tonus()
            .args(["can", "sim-drive", "--realtime", "on", "--bus", "sim:rdy"])
            .arg("--profile")
            .arg(&profile)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let (child, _) = started(child, false, ready);
        let pid = child.id();
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
        stop(child);
        let after_comm = stat.rsplit_once(')').unwrap().1;
        // Field 41 counted from the pid; after the command, field 3 is the first.
        let policy = after_comm.split_whitespace().nth(41 - 3).unwrap();
        assert_eq!(policy, "1", "{ready}: not yet SCHED_FIFO when it said so");
        let locked_kb: u64 = status
            .lines()
            .find_map(|l| l.strip_prefix("VmLck:"))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap();
        assert!(locked_kb > 0, "{ready}: its memory not yet locked");
    }
}
