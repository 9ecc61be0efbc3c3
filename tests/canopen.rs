//! The elbow pendulum on its EPOS2 over CANopen, on a virtual bus: the
//! driver configures the drive by SDO, enables it through CiA 402's state
//! machine and drives it with one RPDO and a SYNC a period; `tonus can
//! sim-drive --kind epos2` plays the drive, the motor and the participant.
//! In lockstep, so every figure is deterministic; the frames are read off
//! the bus with `tonus can dump`.

mod common;

use common::bus::{
    drive_timeout_after_a_killed_driver, dump, sim_drive as spawn_sim_drive, stop, stop_dump,
};
use common::{Sandbox, json, root, stderr};
use std::process::{Child, Stdio};

/// The shipped assistance session and its over-the-wire twin, run as a
/// user runs them (in lockstep, 10 s of the participant).
#[test]
fn the_assistance_session_over_canopen_runs_as_the_direct_simulation() {
    let sb = Sandbox::new("coassist");
    let bus = dump(&sb, "pendulum");
    let run = |session: &str| {
        json(&sb.run(&["run", session, "--lockstep", "--duration", "10", "--json"]))
    };
    let wire = run("profiles/sessions/elbow-assistance-canopen.toml");
    let frames = stop_dump(bus);
    let direct = run("profiles/sessions/elbow-assistance.toml");
    let (w, d) = (&wire["trainers"][0], &direct["trainers"][0]);
    assert_eq!(w["driver"]["ended"], "duration reached", "{wire}");
    assert_eq!(w["driver"]["cycles"], 10_000);
    assert_eq!(w["driver"]["cycles"], d["driver"]["cycles"]);
    assert!(w["driver"]["device_fault"].is_null(), "{w}");
    // The loop over the wire allocates nothing, as the direct one.
    assert_eq!(
        w["driver"]["steady"]["allocations"], 0,
        "{}",
        w["driver"]["steady"]
    );
    // The assistance torque tracks as directly: the only difference is the
    // drive's integer position set-point (0.018 deg).
    let rmse = |v: &serde_json::Value| v["controller"]["rmse_nm"][0].as_f64().unwrap();
    let (rw, rd) = (rmse(w), rmse(d));
    assert!(
        (rw - rd).abs() <= 0.02 * rd,
        "assistance torque RMSE over the wire {rw} vs direct {rd}"
    );
    // The movement is the same: its range to well under an encoder count.
    for key in ["position_min", "position_max"] {
        let (a, b) = (
            w["driver"]["joints"][0][key].as_f64().unwrap(),
            d["driver"]["joints"][0][key].as_f64().unwrap(),
        );
        assert!((a - b).abs().to_degrees() < 0.018, "{key}: {a} vs {b}");
    }
    // The dump decodes the start and the loop as CANopen.
    let text = frames.join("\n");
    for expect in [
        "NMT enter pre-operational, node 1",
        "SDO request to node 1: read 1000.00",
        "SDO request to node 1: write 6060.00",
        "SDO request to node 1: write 1600.01",
        "NMT start, node 1",
        "node 1 RPDO1: 6040.00 = 15",
        "statusword 0x0237: Some(OperationEnabled)",
        "SYNC",
    ] {
        assert!(text.contains(expect), "{expect:?} not in the dump");
    }
    // One RPDO and one SYNC per period (and one SYNC to start).
    let count = |what: &str| frames.iter().filter(|l| l.contains(what)).count();
    // (cycles 1 to 9999 step the device, then the driver's last off
    // period and its way out.)
    let rpdos = count("node 1 RPDO1:");
    assert!((10_000..=10_001).contains(&rpdos), "{rpdos} RPDOs");
    // The way out: disable voltage, the last command on the bus.
    let last = frames
        .iter()
        .rev()
        .find(|l| l.contains("node 1 RPDO1:"))
        .unwrap();
    assert!(last.contains("6040.00 = 0,"), "{last}");
}

/// A session of `pendulum` on its EPOS2 (node 1) on `bus`, with a
/// simulated `bystander` pendulum beside it if asked; the participant
/// swings for 3 s.
fn session(sb: &Sandbox, bus: &str, bystander: bool) -> std::path::PathBuf {
    let profile = root().join("profiles/elbow-pendulum.toml");
    let trainer = |id: &str, backend: &str| {
        format!(
            "[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n{backend}\n[trainer.behaviour]\nname = \"assistance\"\nkappa = 0.3333333333333333\nbody_mass_kg = 75.0\nforearm_length_m = 0.27\n\n[trainer.operator]\nkind = \"participant\"\nbody_mass_kg = 75.0\nforearm_length_m = 0.27\namplitude_deg = 25.0\nduration_s = 3.0\n\n",
            profile.display()
        )
    };
    let text = format!(
        "[session]\nname = \"canopen\"\nclock = \"lockstep\"\n\n{}{}",
        trainer(
            "pendulum",
            &format!(
                "\n[trainer.backend]\nkind = \"canopen\"\nbus = \"{bus}\"\nnode = 1\nanswer_timeout_s = 0.3\n"
            )
        ),
        if bystander {
            trainer("bystander", "")
        } else {
            String::new()
        }
    );
    sb.write("canopen.toml", &text)
}

/// The simulated EPOS2 of `pendulum`, lockstep, with `extra` arguments.
fn sim_drive(sb: &Sandbox, session: &std::path::Path, extra: &[&str]) -> Child {
    let mut args: Vec<&std::ffi::OsStr> = [
        "--kind",
        "epos2",
        "--lockstep",
        "--trainer",
        "pendulum",
        "--session",
    ]
    .map(std::ffi::OsStr::new)
    .to_vec();
    args.push(session.as_os_str());
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    spawn_sim_drive(sb, &args, Stdio::null(), "ready: EPOS2 node")
}

/// Each fault the drive or its bus can have, injected at 1 s of the
/// plant: the output off within its bound, the fault in the drive's own
/// words, the last command on the bus disable voltage, the bystander whole.
#[test]
fn emcy_lost_heartbeat_bus_off_and_silence_turn_the_output_off_in_the_drives_words() {
    // (injection, what the driver says, the cycles it may latch in): 1 s is
    // cycle 1000 (the first SYNC took no time); an EMCY or bus-off is read
    // in the cycle it comes; five silent cycles are the feedback timeout;
    // the heartbeat (every 100 ms) is missed after 300 ms.
    for (inject, expect, cycles) in [
        (
            "emcy@1",
            "EPOS2 node 1 on sim:cf: EMCY 0x2310 (continuous over-current), error register 0x03: output off",
            1000..=1002,
        ),
        (
            "bus-off@1",
            "sim:cf: error frame: bus-off (error class 0x40)",
            1000..=1002,
        ),
        (
            "silent@1",
            "no feedback from EPOS2 node 1 on sim:cf for 5 cycles",
            1000..=1006,
        ),
        (
            "heartbeat-lost@1",
            "EPOS2 node 1 on sim:cf: no heartbeat from node 1 for 301 periods",
            1200..=1402,
        ),
    ] {
        let sb = Sandbox::new("cofault");
        let s = session(&sb, "sim:cf", true);
        let bus = dump(&sb, "cf");
        let drive = sim_drive(&sb, &s, &["--inject", inject]);
        let out = sb.run(&["run", s.to_str().unwrap(), "--json"]);
        stop(drive);
        let frames = stop_dump(bus);
        let text = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value = serde_json::from_str(text.trim())
            .unwrap_or_else(|e| panic!("{inject}: {e}: {text} {}", stderr(&out)));
        let victim = &v["trainers"][0];
        let fault = &victim["driver"]["device_fault"];
        let what = fault["what"].as_str().unwrap_or_default();
        assert!(what.contains(expect), "{inject}: {what}");
        let cycle = fault["cycle"].as_u64().unwrap();
        assert!(cycles.contains(&cycle), "{inject}: {fault}");
        assert!(
            v["incidents"]
                .as_array()
                .unwrap()
                .iter()
                .any(|i| i["trainer"] == "pendulum"
                    && i["what"].as_str().unwrap_or_default().contains(expect)),
            "{inject}: {}",
            v["incidents"]
        );
        // The last command on the bus: disable voltage.
        let last = frames
            .iter()
            .rev()
            .find(|l| l.contains("node 1 RPDO1:"))
            .unwrap();
        assert!(last.contains("6040.00 = 0,"), "{inject}: {last}");
        // The bystander ran its whole session.
        let other = &v["trainers"][1];
        assert_eq!(other["driver"]["cycles"], 3000, "{inject}: {other}");
        assert!(other["driver"]["device_fault"].is_null());
    }
}

/// A drive that is not there, or answers at another node id, refuses the
/// start within the answer timeout, naming the bus, the node and what to
/// do; with nothing ever enabled.
#[test]
fn a_node_that_never_answers_and_a_wrong_node_id_refuse_to_start() {
    for other_node in [None, Some("2")] {
        let sb = Sandbox::new("conode");
        let s = session(&sb, "sim:cn", false);
        let drive = other_node.map(|n| sim_drive(&sb, &s, &["--node", n]));
        let out = sb.run(&["run", s.to_str().unwrap()]);
        if let Some(d) = drive {
            stop(d);
        }
        assert!(!out.status.success(), "{other_node:?}");
        let err = stderr(&out);
        assert!(
            err.contains(
                "no CANopen node 1 answers on sim:cn (no SDO answer to reading 1000.00 within 0.3 s"
            ) && err.contains("at node id 1?")
                && err.contains("tonus can probe --bus sim:cn"),
            "{other_node:?}: {err}"
        );
    }
}

/// `tonus can probe` finds the simulated EPOS2 by SDO and reads its
/// identity; `tonus can sim-drive` refuses a bad injection.
#[test]
fn probe_lists_the_canopen_node_with_its_identity() {
    let sb = Sandbox::new("coprobe");
    let profile = root().join("profiles/elbow-pendulum.toml");
    let mut args: Vec<&std::ffi::OsStr> = [
        "--kind",
        "epos2",
        "--lockstep",
        "--bus",
        "sim:cp",
        "--node",
        "7",
        "--profile",
    ]
    .map(std::ffi::OsStr::new)
    .to_vec();
    args.push(profile.as_os_str());
    let drive = spawn_sim_drive(&sb, &args, Stdio::null(), "ready: EPOS2 node 7");
    let out = sb.run(&["can", "probe", "--bus", "sim:cp", "--seconds", "0.2"]);
    stop(drive);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text} {}", stderr(&out));
    // Maxon's vendor id is 0xFB; a CiA 402 servo drive's type 0x00020192.
    assert!(
        text.contains("CANopen node 7: device type 0x00020192 (profile 402), vendor 0x000000fb"),
        "{text}"
    );
    let bad = sb.run(&[
        "can",
        "sim-drive",
        "--kind",
        "epos2",
        "--bus",
        "sim:cp",
        "--inject",
        "boom@1",
        "--profile",
        root()
            .join("profiles/elbow-pendulum.toml")
            .to_str()
            .unwrap(),
    ]);
    assert!(!bad.status.success());
    assert!(
        stderr(&bad).contains("emcy, heartbeat-lost, bus-off, silent"),
        "{}",
        stderr(&bad)
    );
}

/// `tonus check` refuses what a bus cannot carry: a load over 80 % with the
/// numbers, two drives at one node id, two CANopen trainers' SYNCs, two
/// C620s whose set-points share a frame.
#[test]
fn check_refuses_an_overloaded_bus_and_drives_that_collide() {
    let sb = Sandbox::new("cobudget");
    let pendulum = root().join("profiles/elbow-pendulum.toml");
    let elbow = common::elbow_profile();
    let trainer = |id: &str, profile: &std::path::Path, backend: &str| {
        let operator = if profile == pendulum.as_path() {
            "kind = \"participant\"\nduration_s = 3.0\n".to_string()
        } else {
            common::EXAMINER.to_string()
        };
        let behaviour = if profile == pendulum.as_path() {
            "assistance"
        } else {
            "lead-pipe"
        };
        format!(
            "[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n[trainer.backend]\n{backend}\n[trainer.behaviour]\nname = \"{behaviour}\"\n[trainer.operator]\n{operator}\n",
            profile.display()
        )
    };
    let check = |name: &str, trainers: &[String]| {
        let s = sb.write(
            name,
            &format!("[session]\nname = \"b\"\n\n{}", trainers.concat()),
        );
        let out = sb.run(&["check", s.to_str().unwrap()]);
        (out.status.success(), stderr(&out))
    };
    // The pendulum's RPDO (115 bits), SYNC (55), TPDOs (115, 95) at 1 kHz
    // are 380 kbit/s: 152 % of 250 kbit/s.
    let slow = "kind = \"canopen\"\nbus = \"can0\"\nbitrate_bit_s = 250000\n";
    let (ok, err) = check("slow.toml", &[trainer("p1", &pendulum, slow)]);
    assert!(!ok);
    assert!(
        err.contains("bus can0 would be 152.0 % loaded at 250 kbit/s")
            && err.contains("p1 380 kbit/s (4 frames a period at 1000 Hz)")
            && err.contains("at most 80 %"),
        "{err}"
    );
    // At 1 Mbit/s, 38 %: valid.
    let fast = "kind = \"canopen\"\nbus = \"can0\"\n";
    let (ok, err) = check("fast.toml", &[trainer("p1", &pendulum, fast)]);
    assert!(ok, "{err}");
    let node = |n: u8| format!("kind = \"canopen\"\nbus = \"can0\"\nnode = {n}\n");
    let (ok, err) = check(
        "same.toml",
        &[
            trainer("p1", &pendulum, &node(1)),
            trainer("p2", &pendulum, &node(1)),
        ],
    );
    assert!(!ok);
    assert!(
        err.contains("p1 and p2 both answer with 0x201 (RPDO1 of node 1) on can0"),
        "{err}"
    );
    let (ok, err) = check(
        "sync.toml",
        &[
            trainer("p1", &pendulum, &node(1)),
            trainer("p2", &pendulum, &node(2)),
        ],
    );
    assert!(!ok);
    assert!(
        err.contains("p2 shares SYNC (0x080) with p1 on can0"),
        "{err}"
    );
    let c620 = |id: u8| {
        format!(
            "kind = \"c620\"\nbus = \"can1\"\ndrive_id = {id}\njoint_encoder_id = {}\n",
            0x300 + u32::from(id)
        )
    };
    let (ok, err) = check(
        "c620.toml",
        &[
            trainer("e1", &elbow, &c620(1)),
            trainer("e2", &elbow, &c620(2)),
        ],
    );
    assert!(!ok);
    assert!(
        err.contains("e2 shares C620 set-points (0x200) with e1 on can1"),
        "{err}"
    );
    // Drives 1 and 5 use the two set-point frames: they fit one bus.
    let (ok, err) = check(
        "c620-ok.toml",
        &[
            trainer("e1", &elbow, &c620(1)),
            trainer("e2", &elbow, &c620(5)),
        ],
    );
    assert!(ok, "{err}");
}

/// `tonus bench loop --session` of the CANopen session prints the loop over
/// the wire beside the same session simulated directly.
#[test]
fn bench_loop_prints_the_canopen_wire_beside_the_direct_simulation() {
    let sb = Sandbox::new("cobench");
    let out = sb.run(&[
        "bench",
        "loop",
        "--session",
        "profiles/sessions/elbow-assistance-canopen.toml",
        "--duration",
        "1",
        "--json",
    ]);
    let v = json(&out);
    assert_eq!(v["cycles"], 1000, "{v}");
    assert_eq!(v["direct"]["cycles"], 1000, "{v}");
    // Every period an RPDO and a SYNC out, two TPDOs back (real time: the
    // drive answers each SYNC at once).
    let c = &v["device_counters"];
    assert_eq!(c["can_frames_sent"], 1000, "{v}");
    assert!(c["can_frames_received"].as_u64().unwrap() >= 2 * 990, "{v}");
    assert!(v["direct"]["device_step_us_per_cycle"].as_f64().unwrap() > 0.0);
}

/// A driver killed (SIGKILL: no last frame) leaves its EPOS2 enabled with
/// no one commanding it; the drive's own RPDO timeout turns its stage off
/// (EMCY 0x8250), as a drive configured for it does. In real time, the
/// drive on its own clock.
#[test]
fn a_killed_driver_leaves_the_drive_to_its_own_timeout() {
    let sb = Sandbox::new("cokill");
    let profile = root().join("profiles/elbow-pendulum.toml");
    let s = sb.write(
        "kill.toml",
        &format!(
            "[session]\nname = \"kill\"\nclock = \"realtime\"\n\n[[trainer]]\nid = \"pendulum\"\nprofile = \"{}\"\n[trainer.backend]\nkind = \"canopen\"\nbus = \"sim:ck\"\nanswer_timeout_s = 5.0\n[trainer.behaviour]\nname = \"assistance\"\n[trainer.operator]\nkind = \"participant\"\nduration_s = 600.0\n",
            profile.display()
        ),
    );
    // Its 100 ms, as the drive counts them on its own 1 kHz clock.
    let ms = drive_timeout_after_a_killed_driver(
        &sb,
        &s,
        ("epos2", "pendulum"),
        "RPDO timeout (EMCY 0x8250), stage off",
    );
    assert!((100.0..=101.0).contains(&ms), "{ms} ms");
}

/// The session over SocketCAN's `vcan0`, the simulated EPOS2 on it:
/// `cargo test --test canopen -- --ignored`.
#[test]
#[ignore = "needs a vcan0 interface (sudo modprobe vcan; see the README)"]
fn the_session_runs_over_socketcan_vcan0() {
    let sb = Sandbox::new("covcan");
    let s = session(&sb, "vcan0", false);
    let drive = sim_drive(&sb, &s, &[]);
    let v = json(&sb.run(&["run", s.to_str().unwrap(), "--json"]));
    stop(drive);
    let t = &v["trainers"][0];
    assert_eq!(t["driver"]["cycles"], 3000, "{t}");
    assert!(t["driver"]["device_fault"].is_null(), "{t}");
}

/// The shipped CANopen session as a user runs it (real time, the
/// supervisor starting the simulated EPOS2), e-stopped and released: the
/// driver disables the drive's power stage for the e-stop (disable
/// voltage), walks it back through CiA 402's states for the release
/// (shutdown, then enable operation), and disables it on the way out.
#[test]
fn an_estop_disables_the_drive_and_a_release_enables_it_again() {
    let sb = Sandbox::new("coestop");
    let bus = dump(&sb, "pendulum");
    let shipped = root().join("profiles/sessions/elbow-assistance-canopen.toml");
    let run = std::cell::RefCell::new(Some(sb.spawn_run(&shipped, 600, &[])));
    // How the session ended (its summary and its words), for a failure.
    let ended = || {
        run.borrow_mut().take().map(|mut child| {
            // SAFETY: a signal to our own child.
            unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
            let _ = child.wait();
            let mut text = String::new();
            if let Some(mut o) = child.stdout.take() {
                let _ = std::io::Read::read_to_string(&mut o, &mut text);
            }
            if let Some(mut e) = child.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut e, &mut text);
            }
            text
        })
    };
    // The trainer's state as `tonus status` tells it, within 20 s.
    let when = |state: &str| {
        common::status_when_else(
            &sb,
            "pendulum",
            |t| t["state"] == state,
            || format!("the session said: {}", ended().unwrap_or_default()),
        )
    };
    when("active");
    // A command that fails says what the session said then, and how the
    // session ended.
    let ok = |out: std::process::Output| {
        if !out.status.success() {
            let status = sb.run(&["status", "--json"]);
            panic!(
                "{}\nthe session's status then: {}\nthe session said: {}",
                stderr(&out),
                String::from_utf8_lossy(&status.stdout),
                ended().unwrap_or_default()
            );
        }
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    ok(sb.run(&["estop", "--trainer", "pendulum"]));
    when("fault");
    std::thread::sleep(std::time::Duration::from_millis(200));
    let said = ok(sb.run(&["estop", "--trainer", "pendulum", "--release"]));
    assert!(said.contains("released"), "{said}");
    when("active");
    std::thread::sleep(std::time::Duration::from_millis(200));
    let run = run.borrow_mut().take().expect("the session");
    let v = common::interrupt(run);
    let frames = stop_dump(bus);
    let d = &v["trainers"][0]["driver"];
    assert_eq!(d["estops"], 1, "{d}");
    assert!(d["device_fault"].is_null(), "{d}");
    // The controlwords the driver sent, each run of one value once.
    let mut words: Vec<u16> = Vec::new();
    for l in &frames {
        let Some(w) = l
            .split("node 1 RPDO1: 6040.00 = ")
            .nth(1)
            .and_then(|r| r.split(',').next())
            .and_then(|n| n.trim().parse().ok())
        else {
            continue;
        };
        if words.last() != Some(&w) {
            words.push(w);
        }
    }
    // 15 enable operation, 0 disable voltage, 6 shutdown.
    let release = [15, 0, 6, 15];
    assert!(
        words.windows(4).any(|w| w == release),
        "no e-stop and release in the controlwords {words:?}"
    );
    assert_eq!(words.last(), Some(&0), "{words:?}");
}

/// The pid of the simulated drive the supervisor started for the sandbox's
/// session (its command line: `--namespace NS can sim-drive ...`).
fn supervised_sim_drive(sb: &Sandbox) -> u32 {
    let find = || {
        std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
            let pid: u32 = e.file_name().to_str()?.parse().ok()?;
            let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
            let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
            let ours = args
                .windows(2)
                .any(|w| w[0] == b"--namespace" && w[1] == sb.namespace.as_bytes());
            (ours && args.contains(&&b"sim-drive"[..])).then_some(pid)
        })
    };
    let start = std::time::Instant::now();
    loop {
        if let Some(pid) = find() {
            return pid;
        }
        assert!(
            start.elapsed() < std::time::Duration::from_secs(20),
            "the supervisor's simulated drive never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// A simulated drive is a process of this host, and a stall of the machine
/// stops it as it stops the loops: in the shipped real-time session, the
/// simulated EPOS2 stopped 40 ms (as a stall of its CPU would) is a stall
/// the driver resumes from by itself, as from a stalled controller (its
/// commands, computed from old feedback, are not fresh: the watchdog turns
/// the output off), with no device fault; stopped longer than the profile's
/// resume window (0.25 s), its silence latches the device fault, in words
/// that say why it waited that long.
#[test]
fn a_simulated_drive_stalled_with_its_host_is_resumed_and_a_longer_silence_faults() {
    let sb = Sandbox::new("costall");
    let shipped = root().join("profiles/sessions/elbow-assistance-canopen.toml");
    let run = sb.spawn_run(&shipped, 600, &[]);
    common::wait_for_trainer(&sb, "pendulum", 3);
    let drive = supervised_sim_drive(&sb);
    common::wait_until_on_for(&sb, "pendulum", 300);
    common::stall_process(drive, 40);
    // Resumed: on again, for good (a device fault would end the loop).
    common::wait_until_on_for(&sb, "pendulum", 300);
    common::stall_process(drive, 400);
    // The device fault ends the pendulum's loop, and the session with it.
    let mut run = run;
    let ended = tonus_fault_injection::wait(std::time::Duration::from_secs(20), || {
        matches!(run.try_wait(), Ok(Some(_)))
    });
    if ended.is_none() {
        // SAFETY: a signal to our own child.
        unsafe { libc::kill(run.id() as i32, libc::SIGINT) };
    }
    let v = common::json_any(&run.wait_with_output().unwrap());
    assert!(
        ended.is_some(),
        "the session went on after its drive's fault: {v}"
    );
    let d = &v["trainers"][0]["driver"];
    // The 40 ms stall: the longest stall the driver resumed from (the
    // machine's own are shorter), timed on the driver's clock between the
    // commands computed from fresh feedback before and after it.
    let resumed = d["off_intervals"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|x| x["cause"] == "watchdog" && x["way_back"] == "resumed")
        .max_by(|a, b| {
            let ms = |x: &serde_json::Value| x["stall_ms"].as_f64().unwrap_or(0.0);
            ms(a).total_cmp(&ms(b))
        })
        .unwrap_or_else(|| panic!("no stall resumed from: {d}"));
    let stall_ms = resumed["stall_ms"].as_f64().unwrap();
    assert!((35.0..250.0).contains(&stall_ms), "{resumed}");
    assert_eq!(resumed["controller_restarted"], false, "{resumed}");
    // The 400 ms one: off from its trip (the watchdog's interval, never
    // resumed), then the device fault of a silent drive: no heartbeat for
    // its consumer's 300 ms (the last one came up to 100 ms before the
    // stall), or no feedback for 5 periods (feedback_timeout_s) and 250
    // more (watchdog_resume_s), whichever came first.
    let last = d["off_intervals"].as_array().unwrap().last().unwrap();
    assert_eq!(last["cause"], "watchdog", "{d}");
    assert!(last["way_back"].is_null(), "{last}");
    let fault = &d["device_fault"];
    let what = fault["what"].as_str().unwrap_or_default();
    let after = fault["cycle"].as_u64().unwrap() - last["start_cycle"].as_u64().unwrap();
    let silent = what.contains("no feedback from EPOS2 node 1 on sim:pendulum for 255 cycles")
        && what.contains("and 0.25 s more for a drive of this host");
    let unheard = what.contains("EPOS2 node 1 on sim:pendulum: no heartbeat from node 1");
    assert!(silent || unheard, "{fault}");
    // The trip came 5 cycles into the silence (the command timeout).
    let bound = if silent { 248..=251 } else { 190..=251 };
    assert!(
        bound.contains(&after),
        "{after} cycles after the trip: {fault}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus bench assistance` over the wire against the same bench simulated
/// directly, a participant through the forearm-length conditions (10 s
/// trials; the whole protocol, 45 directions and three sensitivities, is
/// the same bench without `--participants` and `--conditions`, too long
/// for the suite): every Table I direction the same, each trial's movement
/// frequency and the oscillator's estimate of it within 0.1 %, the length
/// sensitivity within 5 %.
#[test]
fn bench_assistance_over_canopen_keeps_its_directions_and_sensitivity() {
    let sb = Sandbox::new("coassistb");
    let bench = |backend: &str| {
        json(&sb.run(&[
            "bench",
            "assistance",
            "--participants",
            "1",
            "--trial-s",
            "10",
            "--conditions",
            "none,l-,l+",
            "--backend",
            backend,
            "--json",
        ]))
    };
    let (w, d) = (bench("canopen"), bench("direct"));
    assert_eq!(
        (w["backend"].as_str(), d["backend"].as_str()),
        (Some("canopen"), Some("direct"))
    );
    let (pw, pd) = (&w["participants"][0], &d["participants"][0]);
    let (cw, cd) = (
        pw["comparisons"].as_array().unwrap(),
        pd["comparisons"].as_array().unwrap(),
    );
    assert_eq!(cd.len(), 3, "{d}");
    for (a, b) in cw.iter().zip(cd) {
        assert_eq!(
            (&a["a"], &a["b"], &a["observed"]),
            (&b["a"], &b["b"], &b["observed"])
        );
    }
    assert_eq!(w["agreements"], d["agreements"]);
    let (tw, td) = (
        pw["trials"].as_array().unwrap(),
        pd["trials"].as_array().unwrap(),
    );
    assert_eq!(tw.len(), 7);
    let close = |a: &serde_json::Value, b: &serde_json::Value, key: &str, rel: f64| {
        let (x, y) = (a[key].as_f64().unwrap(), b[key].as_f64().unwrap());
        assert!(
            (x - y).abs() <= rel * y.abs(),
            "{key}: over the wire {x}, direct {y}"
        );
    };
    for (a, b) in tw.iter().zip(td) {
        assert_eq!(a["condition"], b["condition"]);
        close(a, b, "median_frequency_rad_s", 1e-3);
        close(a, b, "oscillator_median_rad_s", 1e-3);
    }
    close(&w["sensitivity"], &d["sensitivity"], "s_l", 0.05);
}
