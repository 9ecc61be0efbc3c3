//! Fault injection with real processes (tonus-fault-injection): two trainers in
//! one real-time session, one the victim, the other a bystander. Every fault
//! must leave the effort within its limit (and some effort applied), make the
//! victim safe within its bound (counted in loop cycles by the processes
//! themselves where they can: the controller's fall-back, the driver's
//! watchdog and e-stop latch; a polling observer's milliseconds are the
//! bench's figures), and leave the bystander whole: every cycle
//! run and no pause between its states longer than
//! `tonus_fault_injection::BYSTANDER_GAP_MS`; each test then checks what the
//! policy should have done.

mod common;

use common::{Sandbox, elbow_profile};
use tonus_fault_injection::{Fault, FaultResult, Setup, run};
use tonus_supervisor::{Summary, TrainerSummary};

fn scenario(name: &str, fault: Fault) -> (Sandbox, FaultResult) {
    scenario_in(name, fault, false)
}

/// The same fault with group isolation: the victim shares its driver,
/// controller and behaviour host with a group-mate; the bystander is in
/// another group.
fn in_group(name: &str, fault: Fault) -> (Sandbox, FaultResult) {
    scenario_in(name, fault, true)
}

fn scenario_in(name: &str, fault: Fault, group: bool) -> (Sandbox, FaultResult) {
    let sb = Sandbox::new(name);
    let setup = Setup {
        exe: env!("CARGO_BIN_EXE_tonus").into(),
        profile: elbow_profile(),
        dir: sb.dir.clone(),
        namespace: sb.namespace.clone(),
        group,
    };
    let r = run(&setup, fault).unwrap_or_else(|e| panic!("{}: {e:#}", fault.name()));
    eprintln!(
        "{}: safe after {:.1} {} (bound {}), recovered {:?} ms, max effort {:.2} N·m, bystander {:?}",
        r.name, r.time_to_safe_ms, r.unit, r.bound_ms, r.recovered_ms, r.max_effort_nm, r.bystander
    );
    assert!(
        r.time_to_safe_ms <= r.bound_ms,
        "{}: safe after {} {}, bound {}",
        r.name,
        r.time_to_safe_ms,
        r.unit,
        r.bound_ms
    );
    assert!(
        r.bystander.whole(),
        "{}: the bystander {:?}",
        r.name,
        r.bystander
    );
    assert!(
        r.max_effort_nm <= tonus_fault_injection::EFFORT_LIMIT_NM + 1e-9,
        "{}: effort {}",
        r.name,
        r.max_effort_nm
    );
    assert!(r.holds(), "{r:?}");
    assert!(
        sb.shm_files().is_empty(),
        "{}: left {:?}",
        r.name,
        sb.shm_files()
    );
    (sb, r)
}

fn summary(r: &FaultResult) -> &Summary {
    r.summary.as_ref().expect("a summary")
}

fn trainer<'a>(r: &'a FaultResult, id: &str) -> &'a TrainerSummary {
    let s = summary(r);
    s.trainers
        .iter()
        .find(|t| t.id == id)
        .unwrap_or_else(|| panic!("no {id} in the summary: {s:?}"))
}

fn victim(r: &FaultResult) -> &TrainerSummary {
    trainer(r, "victim")
}

fn mate(r: &FaultResult) -> &TrainerSummary {
    trainer(r, tonus_fault_injection::MATE)
}

/// The behaviour the trainer's (last) behaviour host ran at the end.
fn host_behaviour(t: &TrainerSummary) -> &str {
    t.behaviour_host
        .as_ref()
        .map_or("", |h| h.behaviour.as_str())
}

/// Whether the supervisor killed a role as hung.
fn killed_as_hung(r: &FaultResult) -> bool {
    summary(r).incidents.iter().any(|i| i.what.contains("hung"))
}

#[test]
fn behaviour_host_killed() {
    let (_sb, r) = scenario("hkill", Fault::HostKill);
    assert!(r.recovered_ms.is_some());
    let v = victim(&r);
    assert!(v.restarts >= 1);
    // The restarted host re-applied the behaviour it ran.
    let s = summary(&r);
    assert!(
        host_behaviour(v).contains("spasticity"),
        "{v:?}; the run's incidents and problems: {:?} {:?}",
        s.incidents,
        s.problems,
    );
}

#[test]
fn behaviour_host_stopped() {
    let (_sb, r) = scenario("hstop", Fault::HostStop);
    killed_as_hung_and_back(&r);
}

#[test]
fn controller_killed() {
    let (_sb, r) = scenario("ckill", Fault::ControllerKill);
    assert!(r.recovered_ms.is_some(), "re-enabled after the restart");
    let d = victim(&r).driver.as_ref().expect("the driver's report");
    assert!(d.watchdog_trips >= 1 && d.enables >= 1, "{d:?}");
}

#[test]
fn controller_stopped() {
    let (_sb, r) = scenario("cstop", Fault::ControllerStop);
    assert!(r.recovered_ms.is_some());
}

#[test]
fn driver_killed_is_restarted_only_on_request() {
    let (_sb, r) = scenario("dkill", Fault::DriverKill);
    let incidents = format!("{:?}", summary(&r).incidents);
    assert!(
        r.recovered_ms.is_some(),
        "tonus restart did not bring it back: {incidents}"
    );
    assert!(
        incidents.contains("not restarted") && incidents.contains("restart requested"),
        "{incidents}"
    );
}

/// A behaviour host killed before its first status (a host publishes one
/// every 100 ms): the supervisor heard nothing to re-apply, and the new host
/// runs the session's behaviour, not the safe one.
#[test]
fn a_host_killed_before_its_first_status_gets_the_sessions_behaviour_back() {
    let sb = Sandbox::new("hearly");
    let session = sb.write(
        "s.toml",
        &common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(1000)),
    );
    let child = sb.spawn_run(&session, 600, &[]);
    let host = common::node_pid(&sb, "elbow-1", "behaviour-host");
    tonus_fault_injection::kill(host, libc::SIGKILL);
    let back = common::status_when(&sb, "elbow-1", |t| {
        t["processes"]["behaviour_host"]
            .as_u64()
            .is_some_and(|p| p != 0 && p != u64::from(host))
            && t["behaviour"].as_str().is_some_and(|b| !b.is_empty())
    });
    let v = common::interrupt(child);
    assert!(
        back["behaviour"].as_str().unwrap().contains("lead"),
        "{back}"
    );
    let incidents = v["incidents"].to_string();
    assert!(
        incidents.contains("restart in") && incidents.contains("the session's behaviour"),
        "{incidents}"
    );
    assert!(
        v["trainers"][0]["behaviour_host"]["behaviour"]
            .as_str()
            .unwrap()
            .contains("lead"),
        "{v}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn driver_stopped_is_killed_as_hung() {
    let (_sb, r) = scenario("dstop", Fault::DriverStop);
    assert!(killed_as_hung(&r), "{:?}", summary(&r).incidents);
    // The incident says what the kernel showed: a stopped loop, not runnable.
    assert!(
        hung_saying(&r, "and is not runnable (blocked or stopped)"),
        "{:#?}",
        summary(&r).incidents
    );
}

/// Whether a role was killed as hung with `words` in its incident.
fn hung_saying(r: &FaultResult, words: &str) -> bool {
    summary(r)
        .incidents
        .iter()
        .any(|i| i.what.contains("hung (no heartbeat") && i.what.contains(words))
}

#[test]
fn supervisor_killed_takes_every_role_down_and_the_next_run_cleans_up() {
    let (_sb, r) = scenario("skill", Fault::SupervisorKill);
    assert!(
        r.recovered_ms.is_some(),
        "the next run in the namespace failed"
    );
    assert_eq!(summary(&r).cycles, 2000);
}

#[test]
fn supervisor_stopped_leaves_the_trainers_running() {
    let (_sb, r) = scenario("sstop", Fault::SupervisorStop);
    ran_on_without_its_supervisor(&r);
}

fn ran_on_without_its_supervisor(r: &FaultResult) {
    assert_eq!(
        victim(r).restarts,
        0,
        "restarted: {:#?}",
        summary(r).incidents
    );
    // Its loop never paused for the stopped supervisor.
    assert!(
        r.time_to_safe_ms <= tonus_fault_injection::BYSTANDER_GAP_MS,
        "{r:?}"
    );
}

#[test]
fn a_plugin_that_segfaults_is_survived() {
    let (_sb, r) = scenario("segv", Fault::PluginSegfault);
    let v = victim(&r);
    // After failing again soon after its restart, the host runs the safe behaviour.
    assert_eq!(host_behaviour(v), "safe", "{v:?}");
    assert!(v.restarts >= 2);
}

#[test]
fn a_plugin_that_never_returns_is_survived() {
    let (_sb, r) = scenario("hang", Fault::PluginHang);
    let v = victim(&r);
    assert_eq!(
        host_behaviour(v),
        "safe",
        "{v:?}\n{:#?}",
        summary(&r).incidents
    );
    // A spinning loop: runnable, and it ran (150 ms at least) without beating.
    assert!(
        hung_saying(&r, "and is runnable"),
        "{:#?}",
        summary(&r).incidents
    );
}

#[test]
fn a_command_ten_times_the_limit_is_clamped() {
    let (_sb, r) = scenario("huge", Fault::HugeCommand);
    clamped_at_the_limit(&r);
}

/// The scenario checks the state after every injected command: applied at
/// the limit (not zero), never over it (`time_to_safe` counts those).
fn clamped_at_the_limit(r: &FaultResult) {
    assert_eq!(r.unit, "cycles");
    assert_eq!(r.time_to_safe_ms, 0.0, "states over the limit");
    assert!(
        r.max_effort_nm > 0.9 * tonus_fault_injection::EFFORT_LIMIT_NM,
        "the limit, not zero, was applied"
    );
}

/// A stopped role was killed as hung, and the policy brought it back.
fn killed_as_hung_and_back(r: &FaultResult) {
    assert!(r.recovered_ms.is_some());
    assert!(killed_as_hung(r), "{:?}", summary(r).incidents);
}

#[test]
fn an_estop_during_a_catch_turns_the_output_off_within_one_cycle() {
    let (sb, r) = scenario("estop", Fault::EStopDuringCatch);
    let d = victim(&r).driver.as_ref().expect("the driver's report");
    assert_eq!(d.estops, 1);
    // The driver's own account: the first cycle that began after the
    // request latched, and applied no effort.
    let latch = &d.estop_latches[0];
    assert_eq!(latch.cycles_late, 0, "{d:?}");
    assert_eq!(latch.effort, 0.0, "{d:?}");
    drop(sb);
}

#[test]
fn estop_from_the_command_line_and_by_signal() {
    use std::process::Stdio;
    use std::time::Duration;
    let sb = Sandbox::new("estopcli");
    let session = sb.write(
        "s.toml",
        &common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(10)),
    );
    let child = sb
        .tonus()
        .args([
            "run",
            session.to_str().unwrap(),
            "--json",
            "--duration",
            "600",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ns = tonus_ipc::Namespace::trainer(&sb.namespace, "elbow-1").unwrap();
    assert!(
        tonus_fault_injection::wait(Duration::from_secs(20), || ns
            .live_node_pids()
            .iter()
            .any(|(n, _)| n == "driver"))
        .is_some()
    );
    std::thread::sleep(Duration::from_millis(500));
    // A trainer the session does not run: refused, by name, both ways.
    for how in [&[][..], &["--signal"][..]] {
        let mut args = vec!["estop", "--trainer", "elbow-9"];
        args.extend_from_slice(how);
        let out = sb.run(&args);
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(
            !out.status.success() && err.contains("elbow-9"),
            "{how:?}: {err}"
        );
    }
    let out = sb.run(&["estop", "--trainer", "elbow-1"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // What the command says it took, ms (checked below against the driver's
    // own account of the cycle it latched in).
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    let told_ms: f64 = said
        .split(" ms after the request")
        .next()
        .and_then(|l| l.rsplit('(').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no latency in {said:?}"));
    std::thread::sleep(Duration::from_millis(300));
    let out = sb.run(&["estop", "--trainer", "elbow-1", "--signal"]);
    assert!(out.status.success());
    // Latched: an e-stop is never re-enabled by the supervisor, nor does
    // the driver resume by itself, however fresh its commands.
    std::thread::sleep(Duration::from_millis(700));
    let state = |sb: &Sandbox| {
        let out = sb.run(&["status", "--json"]);
        common::json(&out)["trainers"][0]["state"].clone()
    };
    assert_eq!(state(&sb), "fault");
    let out = sb.run(&["estop", "--trainer", "elbow-1", "--release"]);
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success() && said.contains("released"), "{said}");
    // Released once: a second release finds nothing to do.
    std::thread::sleep(Duration::from_millis(400));
    let out = sb.run(&["estop", "--trainer", "elbow-1", "--release"]);
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success() && said.contains("nothing to release"),
        "{said}"
    );
    // Done: ended as a person ends it (the session is long enough for any
    // machine's five commands).
    let v = common::interrupt(child);
    let d = &v["trainers"][0]["driver"];
    assert_eq!(d["estops"], 2, "{d}");
    assert_eq!(d["enables"], 1, "{d}");
    // `tonus estop` tells when the driver took the request: in a cycle that
    // began at most `cycles_late` periods after the first that could see
    // it, so within that many periods and one, and the longest the loop was
    // held (its longest gap between two states). It told the publication of
    // the first state it could read, 80-140 ms later: a new reader waits
    // for the trainer's seat, published ten times a second.
    let latch = &d["estop_latches"][0];
    let late = latch["cycles_late"].as_u64().unwrap() as f64;
    let held_ms = d["max_state_gap_us"].as_f64().unwrap() / 1e3;
    assert!(
        told_ms >= 0.0 && told_ms <= late + 1.0 + held_ms,
        "told {told_ms} ms; held {held_ms} ms; the driver: {latch}"
    );
    // One interval off for both e-stops, from the first to the end of the
    // ramp after the release (more than the latch's 1.0 s and the 0.2 s
    // ramp), and brought back by the release, not by the driver. Any other
    // is a stall of the machine the driver resumed from.
    let list = d["off_intervals"].as_array().unwrap();
    let (estops, others): (Vec<_>, Vec<_>) = list.iter().partition(|x| x["cause"] == "e-stop");
    assert_eq!(estops.len(), 1, "{d}");
    let x = estops[0];
    assert_eq!(x["way_back"], "re-enabled", "{x}");
    assert!(x["cycles"].as_u64().unwrap() > 1200, "{x}");
    assert!(
        others
            .into_iter()
            .all(tonus_roles::OffInterval::machine_stall_json),
        "{d}"
    );
    assert!(sb.shm_files().is_empty());
}

/// Another program's e-stop, published on the driver's control topic with
/// iceoryx2 alone (without the doorbell every tonus sender rings): the
/// driver still reads the topic every 16th cycle, so the request latches
/// at most 16 cycles after it was sent.
#[test]
fn an_estop_from_a_plain_iceoryx2_publisher_latches_within_sixteen_cycles() {
    use std::time::Duration;
    use tonus_messages::{DriverControl, DriverRequest};
    let sb = Sandbox::new("estopplain");
    let session = sb.write(
        "s.toml",
        &common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(10)),
    );
    let child = sb.spawn_run(&session, 600, &[]);
    common::status_when(&sb, "elbow-1", |t| t["state"] == "active");
    let ns = tonus_ipc::Namespace::trainer(&sb.namespace, "elbow-1").unwrap();
    let node = ns.node("another-program").unwrap();
    let plain = ns
        .publisher(&node, tonus_ipc::topics::CONTROL_DRIVER)
        .unwrap();
    // Connected first (a request that asks nothing), so that the e-stop's
    // stamp times the request, not a new port's setting up.
    let request = |seq, request: DriverRequest| DriverControl {
        seq,
        sent_mono_ns: tonus_ipc::clock::monotonic_ns(),
        request: request as u32,
        reserved: 0,
    };
    plain.publish(&request(7, DriverRequest::None)).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    plain.publish(&request(8, DriverRequest::EStop)).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    drop(plain);
    drop(node);
    let v = common::interrupt(child);
    let d = &v["trainers"][0]["driver"];
    assert_eq!(d["estops"], 1, "{d}");
    let late = d["estop_latches"][0]["cycles_late"].as_u64().unwrap();
    assert!(late <= 16, "{d}");
    assert!(sb.shm_files().is_empty());
}

/// A controller stalled for 40 ms (SIGSTOP, then SIGCONT, as a loaded
/// machine stalls a process): the watchdog turns the output off, and the
/// driver ramps it back on as soon as five fresh commands have come from the
/// same controller, without waiting for the supervisor. With
/// `watchdog_resume_s = 0` (the earlier behaviour) it waits for the
/// supervisor's re-enable, which needs 300 ms of a latched driver first.
#[test]
fn a_stalled_controller_is_resumed_by_the_driver_and_the_off_time_is_the_stall_and_the_ramp() {
    let sb = Sandbox::new("resume");
    let text = std::fs::read_to_string(elbow_profile()).unwrap();
    assert!(text.contains("watchdog_resume_s = 0.25 "));
    let never = sb.write(
        "never.toml",
        &text.replace("watchdog_resume_s = 0.25 ", "watchdog_resume_s = 0 "),
    );
    let run = |profile: &std::path::Path, name: &str| {
        let session =
            common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(10))
                .replace(
                    &elbow_profile().display().to_string(),
                    &profile.display().to_string(),
                );
        let session = sb.write(name, &session);
        let child = sb.spawn_run(&session, 3, &[]);
        common::wait_for_trainer(&sb, "elbow-1", 3);
        // A loaded machine may stall the loop for a few ms on its own too:
        // not while a trip of its own is still open (it would go on with
        // it), so the stall below is one interval.
        common::wait_until_on_for(&sb, "elbow-1", 300);
        let controller = common::node_pid(&sb, "elbow-1", "controller");
        common::stall_process(controller, 40);
        common::json(&child.wait_with_output().unwrap())
    };
    // The stall's interval: the watchdog's longest (the driver resumes from
    // the machine's own short ones as well).
    let stalled = |d: &serde_json::Value| -> serde_json::Value {
        d["off_intervals"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|x| x["cause"] == "watchdog")
            .max_by(|a, b| {
                let ms = |x: &serde_json::Value| x["stall_ms"].as_f64().unwrap_or(0.0);
                ms(a).total_cmp(&ms(b))
            })
            .cloned()
            .unwrap_or_else(|| panic!("no watchdog interval: {d}"))
    };
    let v = run(&elbow_profile(), "resume.toml");
    let d = &v["trainers"][0]["driver"];
    let x = &stalled(d);
    // Resumed by the driver; or, on a machine that had stalled three times
    // in the ten seconds before, one it would have resumed (the same
    // conditions, its budget spent), which the supervisor re-enabled.
    assert!(
        x["way_back"] == "resumed"
            || (x["way_back"] == "re-enabled" && x["resume_budget_spent"] == true),
        "{x}"
    );
    assert_eq!(x["controller_restarted"], false, "{x}");
    // The driver times the stall between the commands it took before and
    // after, on its own clock: a driver itself held late when it took the
    // last one before (its longest gap between states, beyond its period)
    // sees the stall that much shorter.
    let stall_ms = x["stall_ms"].as_f64().unwrap();
    let held_ms = d["max_state_gap_us"].as_f64().unwrap() * 1e-3 - 1.0;
    assert!(
        stall_ms >= 39.0 - held_ms.max(0.0),
        "a 40 ms stall seen as {stall_ms} ms (the driver held {held_ms} ms at most): {d}"
    );
    // Off from the trip (6 cycles into the stall) to the end of the enable
    // ramp (200 cycles) that began 5 fresh commands after it.
    let cycles = x["cycles"].as_f64().unwrap();
    assert!(cycles <= stall_ms + 205.0, "{x}");
    assert!(d["resumes"].as_u64().unwrap() >= 1, "{d}");
    assert_eq!(d["enables"], 0, "the supervisor had nothing to do: {d}");

    let v = run(&never, "session-never.toml");
    let d = &v["trainers"][0]["driver"];
    let x = &stalled(d);
    assert_eq!(x["cause"], "watchdog", "{d}");
    assert_eq!(x["way_back"], "re-enabled", "{x}");
    assert_eq!(d["resumes"], 0, "{d}");
    // The supervisor waits 300 ms of a latched driver, then the ramp.
    assert!(x["cycles"].as_u64().unwrap() > 500, "{x}");
    assert!(
        v["incidents"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["what"] == "command watchdog tripped with the controller alive"),
        "{v}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// What the bystander check rests on: a loop stalled for 300 ms still runs
/// every cycle of its duration (the clock catches up), so its cycle count
/// cannot show the stall; its longest pause between states does.
#[test]
fn a_stalled_loop_shows_in_its_longest_gap_not_its_cycle_count() {
    use std::time::Duration;
    let sb = Sandbox::new("stall");
    let session = sb.write(
        "s.toml",
        &common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(10)),
    );
    let child = sb.spawn_run(&session, 3, &[]);
    common::wait_for_trainer(&sb, "elbow-1", 3);
    std::thread::sleep(Duration::from_millis(300));
    let driver = common::node_pid(&sb, "elbow-1", "driver");
    common::stall_process(driver, 300);
    let v = common::json(&child.wait_with_output().unwrap());
    let d = &v["trainers"][0]["driver"];
    assert_eq!(d["cycles"], 3000, "{d}");
    let gap_ms = d["max_state_gap_us"].as_f64().unwrap() * 1e-3;
    assert!(gap_ms >= 290.0, "a 300 ms stall, longest gap {gap_ms} ms");
    // The ticks that caught up were late: each by a period less than the
    // last, so about 300 of them by more than half a period.
    assert!(d["late_ticks"].as_u64().unwrap() >= 250, "{d}");
    assert!(gap_ms > tonus_fault_injection::BYSTANDER_GAP_MS, "{gap_ms}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

// The same faults with group isolation. The bounds are the same, and
// `scenario_in` checks them for the victim and its group-mate alike (each
// controller's fall-back, each watchdog), with the bystander in another
// group whole.

#[test]
fn group_behaviour_host_killed() {
    let (_sb, r) = in_group("ghkill", Fault::HostKill);
    assert!(r.recovered_ms.is_some());
    // Not blamed on any trainer: every one gets its behaviour back.
    let (v, m) = (victim(&r), mate(&r));
    assert!(
        host_behaviour(v).contains("spasticity"),
        "{v:?}\n{:#?}",
        summary(&r).incidents
    );
    assert!(
        host_behaviour(m).replace('_', "-").contains("lead-pipe"),
        "{m:?}\n{:#?}",
        summary(&r).incidents
    );
    let pid = |t: &TrainerSummary| t.behaviour_host.as_ref().map(|h| h.pid);
    assert!(pid(v).is_some());
    assert_eq!(pid(v), pid(m));
}

#[test]
fn group_behaviour_host_stopped() {
    let (_sb, r) = in_group("ghstop", Fault::HostStop);
    killed_as_hung_and_back(&r);
}

#[test]
fn group_controller_killed() {
    let (_sb, r) = in_group("gckill", Fault::ControllerKill);
    assert!(r.recovered_ms.is_some(), "re-enabled after the restart");
    for t in [victim(&r), mate(&r)] {
        let d = t.driver.as_ref().expect("the driver's report");
        assert!(d.watchdog_trips >= 1 && d.enables >= 1, "{t:?}");
    }
}

#[test]
fn group_controller_stopped() {
    let (_sb, r) = in_group("gcstop", Fault::ControllerStop);
    assert!(r.recovered_ms.is_some());
}

#[test]
fn group_driver_killed_takes_its_whole_group_safe_and_no_other() {
    let (_sb, r) = in_group("gdkill", Fault::DriverKill);
    let s = summary(&r);
    let incidents = format!("{:?}", s.incidents);
    assert!(r.recovered_ms.is_some(), "{incidents}");
    // Both trainers of the group lost their driver (one process) and were
    // brought back by the one restart; the bystander never noticed.
    for t in [victim(&r), mate(&r)] {
        assert!(t.restarts >= 1, "{t:?}");
    }
    let of = |id: &str| s.incidents.iter().filter(|i| i.trainer == id).count();
    assert!(
        s.incidents
            .iter()
            .any(|i| i.trainer == "mate" && i.role == "driver"),
        "{incidents}"
    );
    assert_eq!(of("other"), 0, "{incidents}");
}

#[test]
fn group_driver_stopped_is_killed_as_hung() {
    let (_sb, r) = in_group("gdstop", Fault::DriverStop);
    assert!(killed_as_hung(&r), "{:?}", summary(&r).incidents);
}

#[test]
fn group_supervisor_killed_takes_every_role_down() {
    let (_sb, r) = in_group("gskill", Fault::SupervisorKill);
    assert!(r.recovered_ms.is_some());
    assert_eq!(summary(&r).cycles, 3000);
}

#[test]
fn group_supervisor_stopped_leaves_the_trainers_running() {
    let (_sb, r) = in_group("gsstop", Fault::SupervisorStop);
    ran_on_without_its_supervisor(&r);
}

/// The test: a plugin segfault in a group's behaviour host. Every
/// trainer of the group falls back within its bound (checked for both by
/// `scenario_in`) with no cycle lost; the host comes back with every other
/// trainer's behaviour re-applied, the one whose plugin crashed it on the
/// safe behaviour; a trainer of another group keeps its exact cycle count.
#[test]
fn group_plugin_segfault_is_blamed_on_its_trainer_alone() {
    let (_sb, r) = in_group("gsegv", Fault::PluginSegfault);
    blamed_on_the_victim_alone(&r);
}

#[test]
fn group_plugin_that_never_returns_is_blamed_on_its_trainer_alone() {
    let (_sb, r) = in_group("ghang", Fault::PluginHang);
    blamed_on_the_victim_alone(&r);
}

/// The victim's plugin took its group's behaviour host down: it came back
/// on the safe behaviour, its group-mate with its own, and no trainer lost
/// a cycle.
fn blamed_on_the_victim_alone(r: &FaultResult) {
    let (v, m) = (victim(r), mate(r));
    assert_eq!(host_behaviour(v), "safe", "{v:?}");
    assert!(
        host_behaviour(m).replace('_', "-").contains("lead-pipe"),
        "{m:?}"
    );
    let cycles = |t: &TrainerSummary| t.driver.as_ref().map_or(0, |d| d.cycles);
    assert_eq!(cycles(v), r.bystander.expected, "{v:?}");
    assert_eq!(cycles(m), r.bystander.expected, "{m:?}");
    assert_eq!(r.bystander.cycles, r.bystander.expected);
    let incidents = format!("{:?}", summary(r).incidents);
    assert!(incidents.contains("in the plugin of victim"), "{incidents}");
    // Where real time is used, the stuck plugin spun at real-time priority
    // and was caught by the watch above it (tests/realtime.rs checks that
    // this machine allows real time).
    if tonus_realtime::permission().is_ok() {
        let policy = |r: Option<&tonus_realtime::Realtime>| r.map(|r| r.policy.clone());
        let host = v
            .behaviour_host
            .as_ref()
            .and_then(|h| policy(h.realtime.as_ref()));
        let driver = v.driver.as_ref().and_then(|d| policy(d.realtime.as_ref()));
        assert_eq!(host.as_deref(), Some("fifo"), "{v:?}");
        assert_eq!(driver.as_deref(), Some("fifo"), "{v:?}");
    }
}

#[test]
fn group_command_ten_times_the_limit_is_clamped() {
    let (_sb, r) = in_group("ghuge", Fault::HugeCommand);
    clamped_at_the_limit(&r);
}

#[test]
fn group_estop_turns_only_its_trainer_off_within_one_cycle() {
    let (_sb, r) = in_group("gestop", Fault::EStopDuringCatch);
    let d = victim(&r).driver.as_ref().expect("the driver's report");
    assert_eq!(
        d.estop_latches.first().map(|l| l.cycles_late),
        Some(0),
        "{d:?}"
    );
    // The group-mate shares the driver process, not the e-stop.
    let mate = mate(&r).driver.as_ref().expect("the mate's driver report");
    assert_eq!(mate.estops, 0);
}

/// An over-speed trip waits for a person: the elbow's speed limit lowered
/// under the examiner's stretch, the output stays off past the
/// supervisor's 300 ms re-enable until `tonus estop --release`, and its
/// incident says what it was. With the profile's opt-in the supervisor
/// re-enables it as after a watchdog trip.
#[test]
fn an_overspeed_stays_off_until_released_unless_the_profile_opts_in() {
    let sb = Sandbox::new("overspeed");
    let profile = |opt_in: bool| {
        let text = std::fs::read_to_string(elbow_profile()).unwrap();
        let text = text
            .replacen(
                "velocity_limit_deg_s = 720.0",
                "velocity_limit_deg_s = 40.0",
                1,
            )
            .replacen(
                "reenable_after_overspeed = false",
                &format!("reenable_after_overspeed = {opt_in}"),
                1,
            );
        assert!(text.contains("velocity_limit_deg_s = 40.0"));
        let name = format!("elbow-{opt_in}.toml");
        sb.write(&name, &text)
    };
    let session = |opt_in: bool| {
        sb.write(
            &format!("os-{opt_in}.toml"),
            &format!(
                "[session]\nname = \"overspeed\"\nclock = \"realtime\"\n\n[[trainer]]\nid = \"elbow-1\"\nprofile = \"{}\"\n[trainer.behaviour]\nname = \"lead-pipe\"\n[trainer.operator]\n{}",
                profile(opt_in).display(),
                common::EXAMINER.replace("repetitions = 2", "repetitions = 1")
            ),
        )
    };
    let incidents = |v: &serde_json::Value| -> Vec<(String, String)> {
        v["incidents"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| {
                (
                    i["what"].as_str().unwrap().into(),
                    i["action"].as_str().unwrap().into(),
                )
            })
            .collect()
    };
    const WHAT: &str = "over-speed: a joint moved faster than the profile allows";
    // By default: off, and still off well past the supervisor's 300 ms
    // (and past the examiner's one stretch: the arm at rest, a release
    // does not trip again).
    let run = sb.spawn_run(&session(false), 600, &[]);
    common::status_when(&sb, "elbow-1", |t| t["state"] == "fault");
    std::thread::sleep(std::time::Duration::from_millis(2500));
    common::status_when(&sb, "elbow-1", |t| t["state"] == "fault");
    let out = sb.run(&["estop", "--trainer", "elbow-1", "--release"]);
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success() && said.contains("released"),
        "{said}{}",
        common::stderr(&out)
    );
    let v = interrupted(run);
    let d = &v["trainers"][0]["driver"];
    assert!(d["overspeed_trips"].as_u64().unwrap() >= 1, "{d}");
    assert!(d["enables"].as_u64().unwrap() >= 1, "{d}");
    let seen = incidents(&v);
    assert!(
        seen.iter()
            .any(|(w, a)| w == WHAT && a.starts_with("output off until a person releases it")),
        "{seen:?}"
    );
    assert!(
        !seen
            .iter()
            .any(|(w, a)| w == WHAT && a.starts_with("re-enabled")),
        "{seen:?}"
    );
    // Opted in: re-enabled by the supervisor, and said so.
    let run = sb.spawn_run(&session(true), 600, &[]);
    common::status_when(&sb, "elbow-1", |t| t["state"] == "fault");
    let reenabled = tonus_fault_injection::wait(std::time::Duration::from_secs(10), || {
        let out = sb.run(&["status", "--json"]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
        v["trainers"][0]["state"] == "active"
    });
    assert!(reenabled.is_some(), "never re-enabled");
    let v = interrupted(run);
    let seen = incidents(&v);
    assert!(
        seen.iter()
            .any(|(w, a)| w == WHAT && a == "re-enabled (the profile's reenable_after_overspeed)"),
        "{seen:?}"
    );
}

/// Interrupts a run (SIGINT) and reads its summary, whether or not it
/// exits 0 (a run that was off most of the time says so, exit 1).
fn interrupted(child: std::process::Child) -> serde_json::Value {
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", common::stderr(&out)))
}

/// A group too heavy for its period (32 trainers at 20 kHz, its three
/// processes pinned to one CPU: each cycle needs more than its 50 µs) runs
/// slower than its clock and its behaviour host gets little of the CPU. It
/// is told overloaded, with the numbers, and no role is killed for being
/// slow: the session runs to its end with the processes it started with.
#[test]
fn group_too_heavy_for_its_period_is_told_overloaded_and_never_killed() {
    let sb = Sandbox::new("gheavy");
    let trainers = common::elbow_trainers_at(&sb, 20000, 32);
    let session = sb.write(
        "heavy.toml",
        &format!(
            "[session]\nname = \"heavy\"\nclock = \"realtime\"\nisolation = \"group\"\ngroup_size = 32\npin = true\n\n{trainers}"
        ),
    );
    let out = sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--duration",
        "3",
        "--json",
    ]);
    let summary: Summary = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!("{e}: {}", common::stderr(&out));
    });
    let said: Vec<String> = summary
        .incidents
        .iter()
        .map(|i| format!("{} {}: {} | {}", i.trainer, i.role, i.what, i.action))
        .collect();
    assert!(
        !said.iter().any(|s| s.contains("hung (no heartbeat")),
        "a role killed as hung: {said:#?}"
    );
    let pids: std::collections::BTreeSet<u32> = summary.processes.iter().map(|p| p.pid).collect();
    assert_eq!(pids.len(), 3, "one process per role all along: {said:#?}");
    assert_eq!(summary.ended, "session complete", "{said:#?}");
    // What the loop itself reports: it missed deadlines, as told.
    let d = summary.trainers[0]
        .driver
        .as_ref()
        .expect("the driver's report");
    assert!(
        d.missed_deadlines * 100 > d.cycles,
        "{} of {} missed: not overloaded after all ({said:#?})",
        d.missed_deadlines,
        d.cycles
    );
    let told = said
        .iter()
        .find(|s| s.contains("overloaded (the group of 32, t0 to t31)"))
        .unwrap_or_else(|| panic!("no overload told: {said:#?}"));
    assert!(
        told.contains("missed their deadline")
            && told.contains("us of CPU per cycle")
            && told.contains("of its 50 us period"),
        "{told}"
    );
    // And the group size that would fit, from the numbers it gives: fewer
    // than 32, at least one, and inside 70 % of the period at the CPU per
    // trainer-cycle it measured.
    let (per_trainer_us, fit) = told
        .split_once("at ")
        .and_then(|(_, rest)| rest.split_once(" us per trainer-cycle ("))
        .and_then(|(per, rest)| {
            let rest = rest.split_once("about ")?.1;
            let fit = rest
                .split_once(" trainers fit a group here (group_size = ")?
                .0;
            Some((per.parse::<f64>().ok()?, fit.parse::<usize>().ok()?))
        })
        .unwrap_or_else(|| panic!("no group size that fits: {told}"));
    assert!((1..32).contains(&fit), "{told}");
    // (The figure is told to 0.01 us.)
    let slack = 0.005 * (fit + 1) as f64;
    assert!(fit as f64 * per_trainer_us <= 0.7 * 50.0 + slack, "{told}");
    assert!(
        (fit + 1) as f64 * per_trainer_us > 0.7 * 50.0 - slack,
        "{told}"
    );
    // Notices of the load (an overload, its end, no margin left, a starved
    // role), and nothing else, say so (a lockstep bench takes its figures
    // whole beside them). A first window may miss too few deadlines to be
    // an overload and tell only that no margin is left.
    for i in &summary.incidents {
        let notice = [
            "overloaded",
            "no longer overloaded",
            "no margin left",
            "starved",
        ]
        .iter()
        .any(|p| i.what.starts_with(p));
        assert_eq!(i.load, notice, "{} {}: {}", i.trainer, i.role, i.what);
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
