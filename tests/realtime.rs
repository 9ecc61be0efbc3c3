//! Real time (`[session] realtime`): each role's scheduling read with an
//! independent tool (`chrt -p`, /proc/PID/task/TID), the fall-back and the
//! refusal on a host that does not allow it (`setpriv`, `prlimit`), and the
//! loops' own allocation count.
//!
//! These tests need a host that allows real time (root, CAP_SYS_NICE or
//! RLIMIT_RTPRIO 50), as CI's is; elsewhere they fail and say so.

mod common;

use common::*;
use std::process::Command;
use std::time::{Duration, Instant};

fn needs_realtime() {
    if let Err(d) = tonus_realtime::permission() {
        panic!("this test needs a host that allows real time: {d}");
    }
}

/// What `chrt -p PID` says of a thread: (policy, priority).
fn chrt(tid: u32) -> (String, u32) {
    let out = Command::new("chrt")
        .args(["-p", &tid.to_string()])
        .output()
        .unwrap_or_else(|e| panic!("chrt (util-linux) is needed for this test: {e}"));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let line = |what: &str| {
        text.lines()
            .find(|l| l.contains(what))
            .and_then(|l| l.rsplit(": ").next())
            .unwrap_or_else(|| panic!("chrt -p {tid}: {text}"))
            .trim()
            .to_string()
    };
    let policy = line("scheduling policy");
    let priority = line("scheduling priority").parse().unwrap();
    (policy, priority)
}

/// A process's threads by name: (tid, comm).
fn threads(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        let tid: u32 = e.file_name().to_string_lossy().parse().unwrap();
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        out.push((tid, comm.trim().to_string()));
    }
    out
}

/// `tonus status --json` of the sandbox's session, once every trainer's
/// three roles run.
fn running_status(sb: &Sandbox, trainers: usize) -> serde_json::Value {
    let started = Instant::now();
    loop {
        let out = sb.run(&["status", "--json"]);
        if out.status.success() {
            let v: serde_json::Value =
                serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
            let list = v["trainers"].as_array().cloned().unwrap_or_default();
            let up = list.len() == trainers
                && list.iter().all(|t| {
                    t["state"] == "active"
                        && t["realtime"]["behaviour_host"]["policy"] != "unknown"
                        && t["realtime"]["driver"]["policy"] != "unknown"
                });
            if up {
                return v;
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "the session did not come up: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn fifo_session(sb: &Sandbox, extra: &str) -> std::path::PathBuf {
    let text = elbow_session("realtime", "name = \"virtual-spring\"", &examiner(20)).replace(
        "clock = \"realtime\"",
        &format!("clock = \"realtime\"\n{extra}"),
    );
    sb.write("rt.toml", &text)
}

/// The test: with `realtime = "on"`, the driver, controller and
/// behaviour host loops run SCHED_FIFO (reset on fork) at 49, 48 and 46, the
/// driver above the controller above the host, as `chrt` reads them; the
/// supervisor and the recorder stay at normal priority; `tonus status`
/// says the same, and so does the run's summary.
#[test]
fn realtime_on_runs_the_loops_fifo_in_order_and_the_rest_normal() {
    needs_realtime();
    let sb = Sandbox::new("rton");
    let rec = sb.dir.join("rt.mcap");
    let session = fifo_session(
        &sb,
        &format!("realtime = \"on\"\nrecord = \"{}\"", rec.display()),
    );
    let child = sb.spawn_run(&session, 4, &[]);
    let v = running_status(&sb, 1);
    let t = &v["trainers"][0];
    let pid = |role: &str| t["processes"][role].as_u64().unwrap() as u32;
    let (driver, controller, host) = (pid("driver"), pid("controller"), pid("behaviour_host"));
    let supervisor = v["supervisor_pid"].as_u64().unwrap() as u32;
    let fifo = |p: u32| {
        let (policy, prio) = chrt(p);
        assert!(policy.starts_with("SCHED_FIFO"), "pid {p}: {policy}");
        assert!(policy.contains("SCHED_RESET_ON_FORK"), "pid {p}: {policy}");
        prio
    };
    let (d, c, h) = (fifo(driver), fifo(controller), fifo(host));
    assert_eq!((d, c, h), (49, 48, 46));
    assert!(d > c && c > h);
    // The host's control thread (loading plugins) is not a loop.
    let control = threads(host)
        .into_iter()
        .find(|(_, n)| n == "control")
        .expect("the host's control thread");
    assert_eq!(chrt(control.0).0, "SCHED_OTHER");
    assert_eq!(chrt(supervisor).0, "SCHED_OTHER");
    // The recorder: the one process left in the trainer's namespace.
    let recorder = std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_string_lossy().parse::<u32>().ok())
        .find(|p| {
            std::fs::read(format!("/proc/{p}/cmdline"))
                .map(|c| {
                    let c = String::from_utf8_lossy(&c);
                    c.contains("recorder") && c.contains(&sb.namespace)
                })
                .unwrap_or(false)
        })
        .expect("the recorder's process");
    assert_eq!(chrt(recorder).0, "SCHED_OTHER");
    // tonus status says what chrt says.
    let rt = &t["realtime"];
    assert_eq!(rt["driver"]["policy"], "fifo", "{rt}");
    assert_eq!(rt["driver"]["priority"], 49, "{rt}");
    assert_eq!(rt["controller"]["priority"], 48, "{rt}");
    assert_eq!(rt["behaviour_host"]["priority"], 46, "{rt}");
    assert_eq!(rt["driver"]["memory_locked"], true, "{rt}");
    let text = String::from_utf8_lossy(&sb.run(&["status"]).stdout).to_string();
    assert!(text.contains("real time: driver fifo 49"), "{text}");
    let out = child.wait_with_output().unwrap();
    let s = json(&out);
    assert_eq!(s["realtime"]["mode"], "on");
    assert_eq!(s["realtime"]["supervisor"]["policy"], "other");
    let tr = &s["trainers"][0];
    for role in ["driver", "controller", "behaviour_host"] {
        assert_eq!(tr[role]["realtime"]["policy"], "fifo", "{role}: {tr}");
        assert_eq!(tr[role]["realtime"]["memory_locked"], true, "{role}: {tr}");
        let steady = &tr[role]["steady"];
        // Locked and prefaulted: no page fault once warm.
        assert_eq!(steady["page_faults"]["major"], 0, "{role}: {steady}");
        assert_eq!(steady["page_faults"]["minor"], 0, "{role}: {steady}");
    }
    assert_eq!(tr["recorder"]["realtime"]["policy"], "other", "{tr}");
    // The recording's realtime record says it too (read with the mcap reader).
    let meta = recording_metadata(&rec, "realtime");
    assert_eq!(meta["driver.policy"], "fifo", "{meta:?}");
    assert_eq!(meta["driver.priority"], "49", "{meta:?}");
    assert_eq!(meta["behaviour_host.memory_locked"], "true", "{meta:?}");
    assert_eq!(meta["recorder.policy"], "other", "{meta:?}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// A metadata record of an MCAP file, read with the pinned Python mcap
/// reader (an independent implementation of the format).
fn recording_metadata(path: &std::path::Path, name: &str) -> serde_json::Value {
    let script = format!(
        "import json, sys\nfrom mcap.reader import make_reader\nr = make_reader(open(sys.argv[1], 'rb'))\n\
         print(json.dumps({{m.name: dict(m.metadata) for m in r.iter_metadata()}}.get({name:?})))"
    );
    let out = Command::new(python())
        .args(["-c", &script])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the mcap reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// In a group, the behaviour host's stuck-step watch is its own thread, at
/// SCHED_FIFO above the host's loop (47 over 46), so that a plugin spinning
/// at real-time priority is caught (tests/faults.rs spins one).
#[test]
fn a_groups_stuck_step_watch_runs_above_its_loop() {
    needs_realtime();
    let sb = Sandbox::new("rtwatch");
    let profile = elbow_profile();
    let mut text =
        "[session]\nname = \"g\"\nclock = \"realtime\"\nisolation = \"group\"\nrealtime = \"on\"\n"
            .to_string();
    for id in ["a", "b"] {
        text += &format!(
            "\n[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n[trainer.behaviour]\nname = \"virtual-spring\"\n[trainer.operator]\n{}",
            profile.display(),
            examiner(20)
        );
    }
    let session = sb.write("g.toml", &text);
    let child = sb.spawn_run(&session, 3, &[]);
    let v = running_status(&sb, 2);
    let host = v["trainers"][0]["processes"]["behaviour_host"]
        .as_u64()
        .unwrap() as u32;
    let watch = threads(host)
        .into_iter()
        .find(|(_, n)| n == "stuck-watch")
        .expect("the stuck-step watch thread");
    let (policy, prio) = chrt(watch.0);
    assert!(policy.starts_with("SCHED_FIFO"), "{policy}");
    assert_eq!(prio, 47);
    assert_eq!(chrt(host).1, 46);
    json(&child.wait_with_output().unwrap());
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus` without CAP_SYS_NICE and with RLIMIT_RTPRIO 0 (setpriv drops the
/// capability from the bounding set, prlimit sets the limit).
fn unprivileged(sb: &Sandbox, args: &[&str]) -> std::process::Output {
    let mut cmd = Command::new("setpriv");
    cmd.args(["--bounding-set=-sys_nice", "--inh-caps=-sys_nice", "--"])
        .args(["prlimit", "--rtprio=0:0", "--"])
        .arg(env!("CARGO_BIN_EXE_tonus"))
        .args(args)
        .env("TONUS_NAMESPACE", &sb.namespace)
        .env("TONUS_PLUGIN_PATH", &sb.dir);
    cmd.output()
        .unwrap_or_else(|e| panic!("setpriv and prlimit (util-linux) are needed: {e}"))
}

/// The test: where the host does not allow real time, `auto` runs
/// at normal priority and says why and how to grant it, once; `on` refuses
/// to start with the same words.
#[test]
fn without_permission_auto_falls_back_saying_why_and_on_refuses() {
    let sb = Sandbox::new("rtperm");
    let session = fifo_session(&sb, "");
    let path = session.to_str().unwrap();
    let out = unprivileged(&sb, &["run", path, "--duration", "1", "--json"]);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let s = json(&out);
    let warned = stderr
        .matches("warning: the loops run at normal priority")
        .count();
    assert_eq!(warned, 1, "{stderr}");
    for grant in [
        "CAP_SYS_NICE",
        "limits.conf",
        "LimitRTPRIO",
        "--cap-add=sys_nice",
    ] {
        assert!(stderr.contains(grant), "{grant}: {stderr}");
    }
    assert_eq!(s["realtime"]["permitted"], false, "{s}");
    let t = &s["trainers"][0];
    for role in ["driver", "controller", "behaviour_host"] {
        let rt = &t[role]["realtime"];
        assert_eq!(rt["policy"], "other", "{role}: {rt}");
        assert_eq!(rt["memory_locked"], false, "{role}: {rt}");
        assert!(
            rt["why_not"].as_str().unwrap().contains("RLIMIT_RTPRIO"),
            "{role}: {rt}"
        );
    }
    assert_eq!(t["driver"]["cycles"], 1000);
    // `on`: refused before anything starts, by the session or the command line.
    let on = fifo_session(&sb, "realtime = \"on\"");
    for args in [
        vec!["run", on.to_str().unwrap(), "--duration", "1"],
        vec!["run", path, "--duration", "1", "--realtime", "on"],
    ] {
        let out = unprivileged(&sb, &args);
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(!out.status.success(), "{args:?}");
        assert!(
            stderr.contains("realtime = \"on\", but this host does not allow it"),
            "{stderr}"
        );
        assert!(stderr.contains("LimitRTPRIO"), "{stderr}");
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus check` and `tonus run` refuse a mode that is not auto, on or off.
#[test]
fn a_bad_realtime_mode_is_refused_where_it_is_written() {
    let sb = Sandbox::new("rtbad");
    let session = fifo_session(&sb, "realtime = \"always\"");
    let out = sb.run(&["check", session.to_str().unwrap()]);
    let stderr =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success());
    assert!(stderr.contains("rt.toml:4"), "{stderr}");
    assert!(stderr.contains("realtime"), "{stderr}");
    let good = fifo_session(&sb, "");
    let out = sb.run(&["run", good.to_str().unwrap(), "--realtime", "always"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("auto, on or off"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The test: the loops' allocation count is a measurement. The
/// demo's loops allocate nothing per cycle in their steady state; a plugin
/// whose step allocates shows in its host's count, once per step, and in
/// no other role's.
#[test]
fn the_allocation_count_sees_a_step_that_allocates() {
    let sb = Sandbox::new("rtalloc");
    let run = |behaviour: &str, name: &str| {
        let text = elbow_session("realtime", behaviour, &examiner(20));
        let session = sb.write(name, &text);
        json(&sb.run(&[
            "run",
            session.to_str().unwrap(),
            "--duration",
            "2",
            "--json",
        ]))
    };
    let quiet = run("name = \"virtual-spring\"", "quiet.toml");
    let t = &quiet["trainers"][0];
    for role in ["driver", "controller", "behaviour_host"] {
        let s = &t[role]["steady"];
        assert!(s["cycles"].as_u64().unwrap() > 1000, "{role}: {s}");
        assert_eq!(s["allocations"], 0, "{role}: {s}");
    }
    let noisy = run(
        "name = \"faulty\"\nmode = \"allocate\"\ntorque_nm = 0.0",
        "noisy.toml",
    );
    let t = &noisy["trainers"][0];
    let host = &t["behaviour_host"]["steady"];
    let per_cycle = host["allocations_per_cycle"].as_f64().unwrap();
    assert!((0.95..=1.1).contains(&per_cycle), "{host}");
    for role in ["driver", "controller"] {
        assert_eq!(t[role]["steady"]["allocations"], 0, "{role}: {t}");
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// A client that comes and goes (`tonus status`, an e-stop and its
/// release) makes iceoryx2 connect the driver's ports to it inside the
/// loop's next send or receive, which allocates: counted as the ports'
/// (`port_allocations`), not as the loop's own work, which stays at 0.
/// (Beside a loaded machine a peer the session starts late connects the
/// same way; it once read as the driver allocating.)
#[test]
fn a_client_that_comes_and_goes_is_counted_as_the_ports_and_not_the_loops() {
    let sb = Sandbox::new("rtport");
    let session = sb.write(
        "clients.toml",
        &elbow_session("realtime", "name = \"virtual-spring\"", &examiner(20)),
    );
    let child = sb.spawn_run(&session, 600, &[]);
    running_status(&sb, 1);
    // Past the warm-up (500 cycles), then the clients.
    std::thread::sleep(Duration::from_millis(1000));
    for args in [
        &["status", "--json"][..],
        &["estop", "--trainer", "elbow-1"],
        &["estop", "--trainer", "elbow-1", "--release"],
        &["status", "--json"],
    ] {
        let out = sb.run(args);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let v = interrupt(child);
    let d = &v["trainers"][0]["driver"];
    assert_eq!(d["estops"], 1, "{d}");
    let s = &d["steady"];
    assert_eq!(s["allocations"], 0, "{s}");
    assert!(s["port_allocations"].as_u64().is_some_and(|p| p > 0), "{s}");
    // Mapping a new peer's memory, locked, faults its pages in: the ports'
    // too, not the loop's.
    assert_eq!(s["page_faults"]["minor"], 0, "{s}");
    assert_eq!(s["page_faults"]["major"], 0, "{s}");
    eprintln!("driver steady state with clients coming and going: {s}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
