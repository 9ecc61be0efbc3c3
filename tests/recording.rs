//! Recording: `tonus run --record FILE` writes an MCAP file that the official
//! Python `mcap` reader opens; every cycle is in it or counted as missing (in
//! lockstep none is missing), its values agree with the controller's own trace,
//! the swap appears as events, and the metadata names the session, the
//! profile and every plugin that ran (with the hash of its file).

mod common;

use common::{EXAMINER, Sandbox, elbow_session, json, python, root, wait_for_trainer};
use std::collections::BTreeMap;
use std::process::Command;
use std::time::Duration;
use tonus_ipc::Namespace;

fn plugin_hash(name: &str) -> String {
    let dir = std::path::Path::new(env!("CARGO_BIN_EXE_tonus"))
        .parent()
        .unwrap()
        .to_path_buf();
    common::sha256sum(&dir.join(tonus_plugin_host::library_file_name(name)))
}

#[test]
fn a_realtime_recording_is_whole_and_the_official_reader_reads_it() {
    let sb = Sandbox::new("rec");
    let session = sb.write(
        "s.toml",
        &elbow_session(
            "realtime",
            "name = \"spasticity\"\nmas = \"1+\"",
            &common::examiner(3),
        ),
    );
    let file = sb.dir.join("run.mcap");
    let trace = sb.dir.join("trace");
    std::fs::create_dir_all(&trace).unwrap();
    let child = sb.spawn_run(
        &session,
        4,
        &[
            "--record".as_ref(),
            file.as_os_str(),
            "--trace".as_ref(),
            trace.as_os_str(),
        ],
    );
    wait_for_trainer(&sb, "elbow-1", 4);
    let swapped = json(&sb.run(&[
        "swap",
        "--trainer",
        "elbow-1",
        "lead-pipe",
        "--set",
        "updrs=2",
        "--json",
    ]));
    let takeover = swapped["takeover_cycle"].as_u64().unwrap();
    let summary = json(&child.wait_with_output().unwrap());
    let t = &summary["trainers"][0];
    let cycles = t["driver"]["cycles"].as_u64().unwrap();
    assert_eq!(cycles, 4000, "{t}");
    let rec = &t["recorder"];
    // In real time a stalled machine may make the recorder miss states (it
    // never slows the loop for them): every cycle is recorded or counted as
    // missing, and the file agrees. Whole recordings are the lockstep test's.
    let count = |topic: &str| rec["messages"][topic].as_u64().unwrap();
    let gaps = |topic: &str| rec["gaps"][topic].as_u64().unwrap();
    assert_eq!(count("/state") + gaps("/state"), cycles, "{rec}");

    // The official reader.
    let out = Command::new(python())
        .arg(root().join("scripts/oracles/read_mcap.py"))
        .arg(&file)
        .output()
        .unwrap();
    let v = json(&out);
    let ch = &v["channels"];
    for (topic, schema) in [
        ("/state", "tonus.DeviceState"),
        ("/command", "tonus.MotorCommand"),
        ("/reference", "tonus.BehaviourRef"),
        ("/events", "tonus.Event"),
    ] {
        let c = &ch[topic];
        assert_eq!(c["schema"], schema);
        assert_eq!(c["schema_encoding"], "jsonschema");
        assert_eq!(c["message_encoding"], "json");
        assert_eq!(c["schema_is_json"], true);
        if topic != "/events" {
            assert_eq!(c["seq_gaps"], gaps(topic), "{topic}: {c}");
        }
        if topic != "/events" {
            // The schema declares exactly the fields a message carries (an
            // event's optional fields come and go with its kind).
            assert_eq!(c["schema_properties"], c["message_keys"], "{topic}");
        }
        assert_eq!(c["sequence_mismatches"], 0, "{topic}");
        assert_eq!(c["log_time_mismatches"], 0, "{topic}");
    }
    // Every cycle: states 0..N-1 (those missed counted), a command for each.
    assert_eq!(ch["/state"]["count"], count("/state"));
    assert_eq!(ch["/state"]["last_seq"], cycles - 1);
    assert_eq!(
        ch["/command"]["count"].as_u64().unwrap() + gaps("/command"),
        t["controller"]["cycles"].as_u64().unwrap(),
        "{}",
        t["controller"]
    );
    let total: u64 = ["/state", "/command", "/reference", "/events"]
        .iter()
        .map(|k| ch[*k]["count"].as_u64().unwrap())
        .sum();
    assert_eq!(v["statistics_message_count"], total);
    // Values: the examiner moved the arm through the ROM (45-150 deg).
    let s = &ch["/state"]["values"];
    let (lo, hi) = (
        s["position_min"].as_f64().unwrap().to_degrees(),
        s["position_max"].as_f64().unwrap().to_degrees(),
    );
    assert!(
        lo > 44.0 && lo < 50.0 && hi > 140.0 && hi < 151.0,
        "{lo}..{hi}"
    );
    // The desired torque of every command is the one the controller traced.
    let csv = std::fs::read_to_string(trace.join("elbow-1.csv")).unwrap();
    let mut traced = BTreeMap::new();
    for line in csv.lines().skip(1) {
        let f: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        traced.insert((f[0] * 1000.0).round() as u64, f[3]);
    }
    let recorded = ch["/command"]["values"]["desired_by_state"]
        .as_object()
        .unwrap();
    assert_eq!(recorded.len(), traced.len());
    for (seq, desired) in recorded {
        let seq: u64 = seq.parse().unwrap();
        let d = desired.as_f64().unwrap();
        assert!(
            (d - traced[&seq]).abs() < 2e-6,
            "state {seq}: {d} vs {}",
            traced[&seq]
        );
    }
    // Events: the start, the swap asked and the takeover at the swap's cycle.
    let events = v["events"].as_array().unwrap();
    let find = |kind: &str| {
        events
            .iter()
            .find(|e| e["kind"] == kind)
            .unwrap_or_else(|| panic!("no {kind} event in {events:?}"))
    };
    assert_eq!(find("started")["behaviour"], "spasticity");
    assert_eq!(find("swap_asked")["behaviour"], "lead-pipe");
    let took = find("took_over");
    assert_eq!(took["behaviour"], "lead-pipe");
    assert_eq!(took["cycle"], takeover);
    assert!((took["time_s"].as_f64().unwrap() - takeover as f64 * 1e-3).abs() < 1e-9);
    // Metadata: where it came from, and every plugin with its file's hash.
    let m = &v["metadata"];
    assert_eq!(m["session"]["name"], "test");
    assert_eq!(m["session"]["clock"], "realtime");
    assert_eq!(m["trainer"]["id"], "elbow-1");
    assert_eq!(m["profile"]["kind"], "elbow-trainer");
    // The joint fields' units: the format (version 2 names them for the
    // quantity) and the joint's kind.
    assert_eq!(m["format"]["version"], "2", "{m}");
    assert!(
        m["format"]["joint_units"]
            .as_str()
            .is_some_and(|u| u.contains("revolute rad") && u.contains("prismatic m")),
        "{m}"
    );
    assert_eq!(m["profile"]["joint_kinds"], "revolute");
    assert!(
        ch["/state"]["message_keys"]
            .as_array()
            .unwrap()
            .iter()
            .any(|k| k == "position")
    );
    for name in ["spasticity", "lead-pipe"] {
        let p = &m[format!("plugin:{name}")];
        assert_eq!(p["name"], name, "{m}");
        assert_eq!(p["version"], "1.0.0", "{m}");
        assert_eq!(p["file_sha256"], plugin_hash(name), "{m}");
    }
    assert_eq!(m["recording"]["/state gaps"], gaps("/state").to_string());

    // `tonus plot` draws it, from the same messages the reader counted.
    let png = sb.dir.join("run.png");
    let out = sb.run(&["plot", file.to_str().unwrap(), "-o", png.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        said.contains(&format!(
            "{} commands, {} states, {} events",
            ch["/command"]["count"], ch["/state"]["count"], ch["/events"]["count"]
        )),
        "{said}"
    );
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");

    // `tonus replay` runs the recorded behaviours again, the swap at its
    // cycles with its parameters: every step outside the cross-fade as the
    // loop rendered it (the recording is the reference), in real time too.
    let out = sb.run(&["replay", file.to_str().unwrap(), "--json"]);
    let r = json(&out);
    let replayed = r["behaviours"].as_array().unwrap();
    assert_eq!(replayed.len(), 2, "{r}");
    assert_eq!(replayed[1]["behaviour"], "lead-pipe");
    assert_eq!(replayed[1]["parameters"]["updrs"], 2.0, "{r}");
    // Its first shadow step is the one the loop recorded (the host's
    // requested cycle is the one before, which says nothing of a swap taken
    // at cycle 0), and the takeover came 5 shadow steps and the 50 of the
    // fade after it: 55 of the host's steps (its references' `seq`). In
    // real time a host held past a period steps on the newest state, so
    // the cycles between them may be more than the steps.
    let first = took["first_cycle"].as_u64().unwrap();
    assert_eq!(
        replayed[1]["from_cycle"].as_u64().unwrap(),
        first,
        "its first shadow step: {r}"
    );
    let mut step_of = BTreeMap::new();
    tonus_recorder::reader::Recording::open(&file)
        .unwrap()
        .each(&["/reference"], |_, v, _| {
            step_of.insert(v["state_seq"].as_u64().unwrap(), v["seq"].as_u64().unwrap());
        })
        .unwrap();
    match (step_of.get(&first), step_of.get(&takeover)) {
        (Some(a), Some(b)) => assert_eq!(b - a, 5 + 50 - 1, "steps from {first} to {takeover}"),
        // The recorder missed one of the two (counted in its gaps).
        _ => assert!(takeover >= first + 5 + 50 - 1, "{first} to {takeover}"),
    }
    // Every recorded reference whose state the recorder has (it may miss
    // states in real time, never slowing the loop for them).
    let references = ch["/reference"]["count"].as_u64().unwrap();
    let steps = r["cycles"].as_u64().unwrap();
    assert!(
        steps <= references && steps + gaps("/state") >= references,
        "{r}"
    );
    assert_eq!(
        r["crossfade_cycles"], 50,
        "the session's 50 ms fade at 1 kHz: {r}"
    );
    assert_eq!(r["differing_cycles"], 0, "{r}");
    // The cross-fade too: the swap at the recorded cycles blends the same.
    assert_eq!(r["rmse_vs_recorded"], 0.0, "{r}");
    assert_eq!(
        r["identical_cycles"].as_u64().unwrap() + 50,
        r["cycles"].as_u64().unwrap(),
        "{r}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn plot_refuses_a_file_that_is_not_a_recording() {
    let sb = Sandbox::new("plotbad");
    let bad = sb.write("not.mcap", "hello");
    let out = sb.run(&["plot", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is not an MCAP file"), "{err}");
    let missing = sb.run(&["plot", "/nonexistent/x.mcap"]);
    assert!(String::from_utf8_lossy(&missing.stderr).contains("reading /nonexistent/x.mcap"));
}

#[test]
fn plot_refuses_a_recording_in_another_format() {
    // An MCAP file as a tonus before format 2 wrote it, by the official
    // writer: the same channel, a state named for a revolute joint, and no
    // `format` record.
    let sb = Sandbox::new("plotold");
    let old = sb.dir.join("old.mcap");
    let script = r#"
import sys, json
import pins
pins.require("mcap", "zstandard", "lz4")
from mcap.writer import Writer
with open(sys.argv[1], "wb") as f:
    w = Writer(f)
    w.start(profile="tonus", library="tonus 0.1.0")
    s = w.register_schema(name="tonus.DeviceState", encoding="jsonschema", data=b"{}")
    c = w.register_channel(topic="/state", message_encoding="json", schema_id=s)
    w.add_metadata("session", {"name": "old"})
    body = {"seq": 0, "time_s": 0.0, "driver_state": 2, "position_rad": [1.0]}
    w.add_message(channel_id=c, log_time=0, publish_time=0, sequence=0, data=json.dumps(body).encode())
    w.finish()
"#;
    let out = Command::new(python())
        .arg("-c")
        .arg(script)
        .arg(&old)
        .current_dir(root().join("scripts/oracles"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the mcap writer: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = sb.run(&["plot", old.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("has no format record") && err.contains("this tonus reads format 2"),
        "{err}"
    );
}

#[test]
fn a_lockstep_recording_is_whole_too() {
    // Lockstep runs many times faster than real time; the driver waits for
    // a recorder that falls behind rather than let it lose a cycle.
    let sb = Sandbox::new("reclock");
    let session = sb.write(
        "s.toml",
        &elbow_session("lockstep", "name = \"spasticity\"\nmas = \"2\"", EXAMINER),
    );
    let file = sb.dir.join("{trainer}.mcap");
    let child = sb.spawn_run(&session, 20, &["--record".as_ref(), file.as_os_str()]);
    // The recorder stalls for 700 ms (as a loaded machine may stall it):
    // far longer than its buffer lasts at lockstep speed, and longer than the
    // supervisor lets a silent driver be (the waiting driver keeps its
    // heartbeat going).
    wait_for_trainer(&sb, "elbow-1", 4);
    let ns = Namespace::trainer(&sb.namespace, "elbow-1").unwrap();
    let (_, pid) = ns
        .live_node_pids()
        .into_iter()
        .find(|(n, _)| n == "recorder")
        .expect("a recorder node");
    common::stall_process(pid, 700);
    let summary = json(&child.wait_with_output().unwrap());
    let t = &summary["trainers"][0];
    assert_eq!(t["driver"]["cycles"], 20000);
    assert_eq!(summary["incidents"], serde_json::json!([]), "{summary}");
    let rec = &t["recorder"];
    assert_eq!(rec["messages"]["/state"], 20000, "{rec}");
    assert_eq!(rec["messages"]["/command"], 20000, "{rec}");
    for topic in ["/state", "/command", "/reference"] {
        assert_eq!(rec["gaps"][topic], 0, "{rec}");
    }
    assert_eq!(
        rec["path"],
        sb.dir.join("elbow-1.mcap").display().to_string()
    );
    assert!(sb.dir.join("elbow-1.mcap").exists());
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
    applied_effort_is_what_the_driver_applied(&sb.dir.join("elbow-1.mcap"));
}

/// Each state's `applied_effort` is the effort the driver applied over the
/// period before it, by the rule it documents: the command computed from the
/// previous state, clamped to the profile's effort limit, and past either
/// end of the range of motion (as the previous state saw the joint) the
/// bumper's: no effort outward, and a push back that reaches the limit 5 %
/// of the range beyond it. Exact, in every cycle the driver was active.
fn applied_effort_is_what_the_driver_applied(file: &std::path::Path) {
    let profile = (tonus_elbow_trainer::KIND.load)(
        &tonus_config::Source::read(common::elbow_profile()).unwrap(),
    )
    .unwrap();
    let l = &profile.limits()[0];
    let rec = tonus_recorder::reader::Recording::open(file).unwrap();
    let (mut states, mut commands) = (BTreeMap::new(), BTreeMap::new());
    rec.each(&["/state", "/command"], |topic, v, _| {
        if topic == "/state" {
            states.insert(v["seq"].as_u64().unwrap(), v.clone());
        } else {
            commands.insert(v["state_seq"].as_u64().unwrap(), v.clone());
        }
    })
    .unwrap();
    let at = |v: &serde_json::Value, k: &str| v[k][0].as_f64().unwrap();
    let k_bumper = l.effort_max / (0.05 * (l.position_max - l.position_min));
    let (mut checked, mut in_bumper) = (0, 0);
    for (k, state) in states.iter().skip(1) {
        let applied = at(state, "applied_effort");
        assert!(applied.abs() <= l.effort_max, "state {k}: {applied}");
        if state["driver_state"] != 2 {
            continue;
        }
        let (before, command) = (&states[&(k - 1)], &commands[&(k - 1)]);
        let (p, e) = (
            at(before, "position"),
            at(command, "effort").clamp(-l.effort_max, l.effort_max),
        );
        let want = if p > l.position_max {
            in_bumper += 1;
            (e.min(0.0) - k_bumper * (p - l.position_max)).clamp(-l.effort_max, l.effort_max)
        } else if p < l.position_min {
            in_bumper += 1;
            (e.max(0.0) + k_bumper * (l.position_min - p)).clamp(-l.effort_max, l.effort_max)
        } else {
            e
        };
        assert!(
            (applied - want).abs() <= 1e-12 * l.effort_max,
            "state {k}: {applied} against {want}"
        );
        checked += 1;
    }
    assert_eq!(checked, 19_800, "every active cycle");
    assert!(
        in_bumper > 0 && in_bumper < checked,
        "{in_bumper} of {checked} in the bumper"
    );
}

/// A recorder is not a safety role: when it dies the trainer runs on, the
/// run reports it, and it is not restarted (a new one would start the file
/// anew).
#[test]
fn a_recorder_that_dies_is_reported_and_not_restarted() {
    let sb = Sandbox::new("recdie");
    let session = sb.write(
        "s.toml",
        &elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(5)),
    );
    let file = sb.dir.join("run.mcap");
    let child = sb.spawn_run(&session, 3, &["--record".as_ref(), file.as_os_str()]);
    let pid = common::node_pid(&sb, "elbow-1", "recorder");
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: a signal to this test's recorder.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    let v = json(&child.wait_with_output().unwrap());
    assert_eq!(v["trainers"][0]["driver"]["cycles"], 3000, "{v}");
    let incidents = v["incidents"].as_array().unwrap();
    assert!(
        incidents
            .iter()
            .any(|i| i["role"] == "recorder"
                && i["action"].as_str().unwrap().contains("not restarted")),
        "{v}"
    );
    let recorders = v["processes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["role"] == "recorder")
        .count();
    assert_eq!(recorders, 1, "restarted: {v}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// In lockstep the driver keeps a recorder within half its buffer, but not
/// forever: a recorder silent for a second is gone, and the loop goes on.
#[test]
fn the_lockstep_driver_gives_up_on_a_silent_recorder() {
    let sb = Sandbox::new("recstop");
    let session = sb.write(
        "s.toml",
        &elbow_session("lockstep", "name = \"lead-pipe\"", &common::examiner(5)),
    );
    let file = sb.dir.join("run.mcap");
    let child = sb.spawn_run(&session, 20, &["--record".as_ref(), file.as_os_str()]);
    let pid = common::node_pid(&sb, "elbow-1", "recorder");
    // Once the driver is up (the recorder is ready before it starts), the
    // recorder goes silent.
    common::node_pid(&sb, "elbow-1", "driver");
    // SAFETY: signals to this test's recorder.
    unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
    let v = json(&child.wait_with_output().unwrap());
    let d = &v["trainers"][0]["driver"];
    // Every cycle ran; the driver waited (until its recorder had been silent
    // for a second, counted from the recorder's last heartbeat), then went on.
    assert_eq!(d["cycles"], 20000, "{d}");
    assert_eq!(d["recorder_given_up"], true, "{d}");
    let waited = d["recorder_wait_s"].as_f64().unwrap();
    assert!((0.5..5.0).contains(&waited), "{d}");
    // What the recorder missed meanwhile, it counted.
    let rec = &v["trainers"][0]["recorder"];
    let states = rec["messages"]["/state"].as_u64().unwrap();
    assert!(
        states + rec["gaps"]["/state"].as_u64().unwrap() == 20000 && states < 20000,
        "{rec}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// A behaviour host's stall is in the recording, told apart by what held it:
/// a plugin step that sleeps 15 ms is `slow` (the host's own step took the
/// time, blocked), a driver stopped for 60 ms is `held` (the host waited: no
/// state came). The bounds are the times the test imposed.
#[test]
fn a_stalled_host_is_recorded_held_or_slow() {
    let sb = Sandbox::new("recstall");
    let session = sb.write(
        "s.toml",
        &elbow_session(
            "realtime",
            "name = \"faulty\"\nmode = \"slow\"\nslow_ms = 15.0\nafter_steps = 500\ntorque_nm = 0.0",
            &common::examiner(3),
        ),
    );
    let file = sb.dir.join("run.mcap");
    let child = sb.spawn_run(&session, 3, &["--record".as_ref(), file.as_os_str()]);
    wait_for_trainer(&sb, "elbow-1", 4);
    std::thread::sleep(Duration::from_millis(1500));
    let driver = common::node_pid(&sb, "elbow-1", "driver");
    common::stall_process(driver, 60);
    json(&child.wait_with_output().unwrap());
    let rec = tonus_recorder::reader::Recording::open(&file).unwrap();
    // (word, gap ms, step ms, cycle) of each stall, from its detail, and
    // whether its numbers say held: the loop waited most of the gap, or its
    // steps neither ran nor blocked most of theirs.
    let mut stalls = Vec::new();
    let mut labels = Vec::new();
    rec.each(&["/events"], |_, v, _| {
        if v["kind"] == "stalled" {
            let detail = v["detail"].as_str().unwrap().to_string();
            let (word, rest) = detail.split_once(": ").unwrap();
            let ms: Vec<f64> = rest
                .split(' ')
                .filter_map(|w| w.parse::<f64>().ok())
                .collect();
            let (gap, step, cpu, blocked) = (ms[0], ms[1], ms[2], ms[3]);
            labels.push((
                word == "held",
                step * 2.0 < gap || (cpu * 2.0 < step && blocked == 0.0),
            ));
            stalls.push((word.to_string(), gap, step, v["cycle"].as_u64().unwrap()));
        }
    })
    .unwrap();
    // Each label follows its numbers.
    for (said, numbers) in &labels {
        assert_eq!(said, numbers, "{stalls:?}");
    }
    assert!(
        stalls.iter().any(|(w, gap, step, cycle)| w == "slow"
            && *step >= 15.0
            && *gap >= 15.0
            && *cycle > 500),
        "the 15 ms plugin step: {stalls:?}"
    );
    assert!(
        stalls
            .iter()
            .any(|(w, gap, _, _)| w == "held" && *gap >= 59.0),
        "the 60 ms without a state: {stalls:?}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// The recorder's writer (JSON, compression, the disk) held up for two
/// seconds while the loop runs on: the states it had not written wait in
/// memory and every one reaches the file (its reader, which only copies
/// them out of the topics, keeps up). The hold is made by the test: the
/// writing thread alone at `SCHED_IDLE`, on a CPU where the test spins.
#[test]
fn a_recorder_whose_writer_is_held_loses_nothing() {
    let sb = Sandbox::new("recheld");
    let session = sb.write(
        "s.toml",
        &elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(5)),
    );
    let file = sb.dir.join("run.mcap");
    let child = sb.spawn_run(&session, 5, &["--record".as_ref(), file.as_os_str()]);
    wait_for_trainer(&sb, "elbow-1", 4);
    std::thread::sleep(Duration::from_millis(500));
    let recorder = common::node_pid(&sb, "elbow-1", "recorder") as i32;
    // Its writing thread is its main one; the reader is named.
    let comm = |tid: i32| {
        std::fs::read_to_string(format!("/proc/{recorder}/task/{tid}/comm")).unwrap_or_default()
    };
    assert_eq!(
        std::fs::read_dir(format!("/proc/{recorder}/task"))
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<i32>().ok())
            .filter(|t| comm(*t).trim() == "recorder-read")
            .count(),
        1,
        "the recorder's reading thread"
    );
    let set = |tid: i32, policy: libc::c_int, cpu: Option<usize>| {
        // SAFETY: plain structs we own, for a thread of this test's session.
        unsafe {
            let mut mask: libc::cpu_set_t = std::mem::zeroed();
            match cpu {
                Some(c) => libc::CPU_SET(c, &mut mask),
                None => (0..libc::CPU_SETSIZE as usize).for_each(|c| libc::CPU_SET(c, &mut mask)),
            }
            assert_eq!(
                libc::sched_setaffinity(tid, std::mem::size_of_val(&mask), &mask),
                0
            );
            let p = libc::sched_param { sched_priority: 0 };
            assert_eq!(libc::sched_setscheduler(tid, policy, &p), 0);
        }
    };
    let ns = tonus_ipc::Namespace::trainer(&sb.namespace, "elbow-1").unwrap();
    let node = ns.node("test-observer").unwrap();
    let mut slots = tonus_client::Slots::new(&ns, &node, "test-observer-group").unwrap();
    let states = slots
        .wait(Duration::from_secs(2))
        .expect("the trainer's seat")
        .every_state()
        .unwrap();
    let beats = ns
        .subscriber(&node, tonus_ipc::topics::HEARTBEAT_RECORDER)
        .unwrap();
    let spin = std::thread::spawn(move || {
        set(0, libc::SCHED_OTHER, Some(0));
        let t = std::time::Instant::now();
        while t.elapsed() < Duration::from_secs(2) {
            std::hint::black_box(0);
        }
    });
    set(recorder, libc::SCHED_IDLE, Some(0));
    // How far behind the loop the writer fell, in states.
    let mut behind = 0;
    let t = std::time::Instant::now();
    while t.elapsed() < Duration::from_millis(1900) {
        let mut newest = None;
        states.drain(|s| newest = Some(*s)).unwrap();
        if let (Some(s), Some(h)) = (newest, beats.latest().unwrap()) {
            behind = behind.max(s.seq.saturating_sub(h.last_state_seq));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    spin.join().unwrap();
    set(recorder, libc::SCHED_OTHER, None);
    drop((states, slots, beats, node));
    let v = json(&child.wait_with_output().unwrap());
    let rec = &v["trainers"][0]["recorder"];
    // Held far past the topics' own buffers (256 states), and nothing lost.
    assert!(
        behind > 2 * tonus_ipc::RECORD_DEPTH as u64,
        "{behind} states behind"
    );
    assert_eq!(rec["messages"]["/state"], 5000, "{rec}");
    for topic in ["/state", "/command", "/reference"] {
        assert_eq!(rec["gaps"][topic], 0, "{topic}: {rec}");
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
