//! Every command a user types and every shipped session, run once exactly as
//! the README says (lockstep where a session runs longer than a test should
//! wait: the same processes and messages), each checked for what it prints.

mod common;

use common::{Sandbox, json};

fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).to_string()
}

/// The README's first command: `tonus run`, no arguments, from the checkout.
#[test]
fn tonus_run_with_no_arguments_runs_the_demo_in_real_time() {
    let sb = Sandbox::new("demo");
    let out = sb
        .tonus()
        .current_dir(common::root())
        .arg("run")
        .output()
        .unwrap();
    let text = stdout(&out);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.starts_with("session demo (realtime, 7.0 s): session complete"),
        "{text}"
    );
    assert!(
        text.contains("trainer elbow-1") && text.contains("torque tracking RMSE"),
        "{text}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// Every shipped session runs to its end and its devices stay healthy.
/// A shipped session, run as a user runs it: whole, in lockstep (the same
/// processes and messages, faster than real time), and for 3 s in real time
/// (its own clock), each checked on what the loops report.
fn shipped_session_runs(name: &str) {
    let sb = Sandbox::new(&name.replace('-', ""));
    let path = common::root().join(format!("profiles/sessions/{name}.toml"));
    let path = path.to_str().unwrap();
    let whole = json(&sb.run(&["run", path, "--lockstep", "--json"]));
    let short = json(&sb.run(&["run", path, "--duration", "3", "--json"]));
    assert_eq!(short["clock"], "realtime", "{name}: {short}");
    for (v, realtime) in [(&whole, false), (&short, true)] {
        assert_eq!(v["ended"], "session complete", "{name}: {v}");
        assert!(v["incidents"].as_array().unwrap().is_empty(), "{name}: {v}");
        assert_eq!(v["problems"], serde_json::json!([]), "{name}: {v}");
        let d = &v["trainers"][0]["driver"];
        let cycles = d["cycles"].as_f64().unwrap();
        assert!(
            (cycles - v["duration_s"].as_f64().unwrap() * 1000.0).abs() < 1.5,
            "{name}: {d}"
        );
        assert_eq!(d["overspeed_trips"], 0, "{name}: {d}");
        // In lockstep nothing can be late; in real time the output goes off
        // only for the machine's stalls (a kernel without preemption holds a
        // loop a few ms on a busy machine), each resumed by the driver itself,
        // and its cycles latched are within those intervals.
        let off = d["off_intervals"].as_array().unwrap();
        assert_eq!(d["off_intervals_total"], off.len(), "{name}: {d}");
        if realtime {
            assert!(
                off.iter().all(tonus_roles::OffInterval::machine_stall_json),
                "{name}: {d}"
            );
            // An interval still open at the end (a stall in the last
            // cycles, its ramp unfinished) lasts to the end of the run.
            let end = d["cycles"].as_u64().unwrap();
            let stalled: u64 = off
                .iter()
                .map(|x| {
                    x["cycles"].as_u64().unwrap_or_else(|| {
                        end.saturating_sub(x["start_cycle"].as_u64().unwrap_or(end))
                    })
                })
                .sum();
            assert!(
                d["fault_cycles"].as_u64().is_some_and(|c| c <= stalled),
                "{name}: {d}"
            );
        } else {
            assert_eq!(d["fault_cycles"], 0, "{name}: {d}");
            assert!(off.is_empty() && d["watchdog_trips"] == 0, "{name}: {d}");
        }
        assert!(d["device_fault"].is_null(), "{name}: {d}");
        assert_eq!(
            v["trainers"][0]["behaviour_host"]["faults"], 0,
            "{name}: {v}"
        );
    }
    assert!(sb.shm_files().is_empty(), "{name}: {:?}", sb.shm_files());
}

#[test]
fn the_shipped_demo_session_runs() {
    shipped_session_runs("demo");
}

#[test]
fn the_shipped_mr_sea_session_runs() {
    shipped_session_runs("mr-sea");
}

#[test]
fn the_shipped_mr_sea_wall_session_runs() {
    shipped_session_runs("mr-sea-wall");
}

#[test]
fn the_shipped_elbow_assistance_session_runs() {
    shipped_session_runs("elbow-assistance");
}

#[test]
fn the_shipped_nesm_transparency_session_runs() {
    shipped_session_runs("nesm-transparency");
}

/// `tonus bench loop`: one trainer in real time, beside a bare timer.
#[test]
fn bench_loop_prints_the_loop_beside_a_bare_timer() {
    let sb = Sandbox::new("bloop");
    let v = json(&sb.run(&[
        "bench",
        "loop",
        "--duration",
        "1",
        "--record",
        "--load",
        "1",
        "--realtime",
        "off,on",
        "--json",
    ]));
    assert_eq!(v["bench"], "loop");
    // Real time off and on side by side, a CPU hog beside both.
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2, "{v}");
    for (run, (mode, policy)) in runs.iter().zip([("off", "other"), ("on", "fifo")]) {
        assert_eq!(run["realtime"], mode, "{run}");
        assert_eq!(run["load"], 1, "{run}");
        assert_eq!(run["cycles"], 1000, "{run}");
        assert_eq!(run["roles"]["driver"]["policy"], policy, "{run}");
        assert_eq!(run["roles"]["behaviour_host"]["policy"], policy, "{run}");
        // Measured by the loops themselves: no step allocates.
        assert_eq!(run["allocations_per_cycle"], 0.0, "{run}");
        assert!(run["port_allocations"].is_u64(), "{run}");
        assert!(run["watchdog_trips"].is_u64(), "{run}");
        assert!(run["page_faults"]["major"].is_u64(), "{run}");
        assert_eq!(run["bare_timer"]["ticks"], 1000, "{run}");
    }
    assert_eq!(runs[1]["page_faults"]["major"], 0, "{v}");
    assert_eq!(v["cycles"], 1000, "{v}");
    assert_eq!(v["recorded"]["cycles"], 1000, "{v}");
    assert_eq!(v["bare_timer"]["ticks"], 1000, "{v}");
    for k in ["p50", "p99", "p999", "max"] {
        assert!(v["latency_us"][k].as_f64().unwrap() > 0.0, "{v}");
    }
    // The recorded run had its recorder (what it wrote is its own count;
    // that a recording holds every state is tests/recording.rs's, read back
    // with the official MCAP reader).
    let states = v["recorded"]["recorder"]["messages"]["/state"]
        .as_u64()
        .unwrap();
    assert!(states > 0, "{v}");
    // The passivity observer's cost, the same loop without it beside it.
    let text = stdout(&sb.run(&["bench", "loop", "--duration", "0.5", "--passivity"]));
    assert!(
        text.contains("a bare 1 kHz timer on this machine"),
        "{text}"
    );
    let cpu = text
        .lines()
        .find(|l| l.contains("controller CPU/cycle (us)"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(text.contains("passivity off"), "{text}");
    // One figure per column, the observer's run and the one without it.
    assert!(
        cpu.split_whitespace()
            .filter(|w| w.parse::<f64>().is_ok())
            .count()
            >= 2,
        "{cpu}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus bench scale`: several trainers in real time, their cost.
#[test]
fn bench_scale_runs_each_count() {
    let sb = Sandbox::new("bscale");
    let out = sb.run(&[
        "bench",
        "scale",
        "--counts",
        "1,3",
        "--duration",
        "2.5",
        "--load",
        "1",
        "--realtime",
        "on",
        "--json",
    ]);
    // What the supervisor warned of (a report it could not find), for a failure below.
    let said = common::stderr(&out);
    let v = json(&out);
    // The floor under it all: three bare processes waking each other.
    for key in ["unpinned_us_per_cycle", "pinned_us_per_cycle"] {
        let us = v["wake_floor"][key].as_f64().unwrap();
        assert!(us > 0.0 && us < 1000.0, "{key}: {us}");
        assert_eq!(
            v["wake_floor"][key], v["wake_floor"]["futex"][key],
            "the loops' own"
        );
    }
    // The runs are real time: the loops' floor at their priorities too.
    let fifo_floor = &v["wake_floor"]["futex"]["fifo"];
    for key in ["unpinned_us_per_cycle", "pinned_us_per_cycle"] {
        let us = fifo_floor[key].as_f64().unwrap_or(f64::NAN);
        assert!(us > 0.0 && us < 1000.0, "fifo {key}: {us}");
    }
    // Both wake-ups measured, in series too; the loops' futex loses none.
    // iceoryx2's socket events lost one round of 5000 once in the suite (a
    // notification that never arrived, the round's second of patience
    // spent): counted, and few.
    for (m, may_lose) in [("futex", 0), ("socket", 50)] {
        let f = &v["wake_floor"][m];
        let lost = f["serial_lost_rounds"].as_u64().unwrap();
        assert!(lost <= may_lose, "{m}: {f}");
        assert!(
            f["serial_wall_us_per_round"].as_f64().unwrap() > 0.0,
            "{m}: {f}"
        );
    }
    // One trainer in lockstep, its duration of device time.
    assert_eq!(v["lockstep"]["cycles"], 2500, "{v}");
    // Read against the serial floor measured beside it, none lost.
    let l = &v["lockstep"];
    let wall = l["wall_us_per_cycle"].as_f64().unwrap();
    let serial = l["serial_floor_us_per_round"].as_f64().unwrap();
    assert!(wall > 0.0 && serial > 0.0, "{l}");
    assert_eq!(l["serial_floor_lost_rounds"], 0, "{l}");
    let ratio = l["vs_serial_floor"].as_f64().unwrap();
    assert!((ratio - wall / serial).abs() < 1e-9 * ratio, "{l}");
    // Both isolations by default, each count in each.
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4, "{v}");
    let expected = [
        ("trainer", 1u64, 3u64),
        ("trainer", 3, 9),
        ("group", 1, 3),
        ("group", 3, 3),
    ];
    for (run, (isolation, n, processes)) in runs.iter().zip(expected) {
        assert_eq!(run["isolation"], isolation, "{run}");
        assert_eq!(run["trainers"], n, "{run}");
        assert_eq!(
            (run["realtime"].as_str(), run["fifo"].as_bool()),
            (Some("on"), Some(true)),
            "{run}"
        );
        assert_eq!(run["load"], 1, "{run}");
        assert_eq!(run["processes"], processes, "{run}");
        assert_eq!(run["cycles"], n * 2500, "{run}");
        assert!(run["cpu_pct"].as_f64().unwrap() > 0.0, "{run}");
        // What the loops cost while they ran (the supervisor's windows of the
        // kernel's accounting) is part of what the whole run cost the bench's
        // children, start and end included (getrusage).
        let whole_us = run["cpu_us_per_trainer_cycle"].as_f64().unwrap() * n as f64;
        let loop_us = run["loop_cpu_us_per_cycle"].as_f64().unwrap();
        assert!(run["loop_windows"].as_u64().unwrap() >= 1, "{run}");
        assert!(loop_us > 0.0 && loop_us < whole_us, "{run}");
        // Each run beside the floor of its own pinning and scheduling (a
        // lone trainer and trainers side by side unpinned, a group pinned;
        // all at SCHED_FIFO here), and the ratio is to that floor.
        let pinned = isolation == "group";
        assert_eq!(run["pinned"], pinned, "{run}");
        let floor_us = &fifo_floor[if pinned {
            "pinned_us_per_cycle"
        } else {
            "unpinned_us_per_cycle"
        }];
        assert_eq!(&run["floor_us_per_cycle"], floor_us, "{run}");
        let ratio = run["loop_vs_floor"].as_f64().unwrap();
        let expected = loop_us / floor_us.as_f64().unwrap();
        assert!(
            ratio > 0.0 && (ratio - expected).abs() < 1e-9 * expected,
            "{run}"
        );
        // The roles time their own work inside the loop (wall time); the
        // bench takes the processes' CPU from the kernel: the work fits in it,
        // and leaves a rest (the wake-ups and the ports).
        let split = &run["split_us_per_trainer_cycle"];
        for k in ["simulation", "control_law", "behaviour_steps", "rest"] {
            assert!(split[k].as_f64().unwrap() > 0.0, "{k}: {run}\n{said}");
        }
        assert!(run["bare_timer_late_rate"].is_f64(), "{run}");
    }
    // The table shows both modes side by side, and says which floor the
    // real-time runs are read against.
    let text = stdout(&sb.run(&["bench", "scale", "--counts", "2", "--duration", "0.5"]));
    assert!(
        text.contains("at the loops' real-time priorities (SCHED_FIFO 49, 48, 46)"),
        "{text}"
    );
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.trim_start().starts_with('2'))
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
    assert!(
        rows[0].contains("trainer") && rows[1].contains("group"),
        "{text}"
    );
    // One isolation when asked for one; at normal priority, no floor at
    // real-time priorities to read it against.
    let text = stdout(&sb.run(&[
        "bench",
        "scale",
        "--isolation",
        "group",
        "--counts",
        "2",
        "--duration",
        "0.5",
        "--realtime",
        "off",
    ]));
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.trim_start().starts_with('2'))
        .collect();
    assert!(rows.len() == 1 && rows[0].contains("group"), "{text}");
    assert!(
        rows[0].contains("off") && !rows[0].contains("fifo"),
        "{text}"
    );
    assert!(!text.contains("real-time priorities"), "{text}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus bench faults` as a user runs it, in each output and isolation.
/// Every scenario in both isolations is tests/faults.rs's (through the same
/// library, each once); here, that the command runs what it is asked, prints
/// its table, and its JSON holds each figure against its bound.
#[test]
fn bench_faults_runs_the_scenarios_asked() {
    let sb = Sandbox::new("bfaults");
    let out = sb.run(&[
        "bench",
        "faults",
        "--only",
        "supervisor-stop",
        "--isolation",
        "group",
    ]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("supervisor SIGSTOP"))
        .collect();
    assert_eq!(rows.len(), 1, "{text}");
    assert!(
        rows[0].contains("group") && !rows[0].contains("BOUND MISSED"),
        "{text}"
    );
    assert!(text.contains("bystander whole: yes"), "{text}");

    let out = sb.run(&[
        "bench",
        "faults",
        "--only",
        "huge-command,supervisor-stop",
        "--isolation",
        "trainer",
        "--json",
    ]);
    let v = json(&out);
    let faults = v["faults"].as_array().unwrap();
    let names: Vec<&str> = faults.iter().filter_map(|f| f["name"].as_str()).collect();
    assert_eq!(
        names,
        ["command 10x the effort limit", "supervisor SIGSTOP"],
        "{v}"
    );
    for f in faults {
        assert_eq!(f["isolation"], "trainer", "{f}");
        let (safe, bound) = (
            f["time_to_safe_ms"].as_f64(),
            f["bound_ms"].as_f64().unwrap(),
        );
        assert!(safe.is_some_and(|s| s <= bound), "{f}");
        assert!(
            f["max_effort_nm"].as_f64().unwrap() <= tonus_fault_injection::EFFORT_LIMIT_NM + 1e-9,
            "{f}"
        );
        // The bystander by the fault scenarios' own rule (every cycle, off
        // only in the machine's stalls, a fall-back only where its loops
        // were held): what `bench faults` prints is what `faults.rs` judges.
        let b: tonus_fault_injection::Bystander =
            serde_json::from_value(f["bystander"].clone()).unwrap();
        assert!(b.whole(), "{f}");
    }
    assert_eq!(v["all_within_bounds"], true, "{v}");

    // A scenario that does not exist is named, with the ones that do.
    let out = sb.run(&["bench", "faults", "--only", "gremlins"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("\"gremlins\"") && err.contains("host-kill"),
        "{err}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
