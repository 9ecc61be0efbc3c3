//! Fault injection with real processes: two trainers in one session, one the
//! victim of a fault, the other a bystander. Each test asserts that the
//! commanded effort never exceeded the limit, that the victim reached a safe
//! state within its bound, and that the bystander ran every cycle.

mod common;

use common::{EXAMINER, Sandbox, alive, elbow_profile, json};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};
use tonus_ipc::{Namespace, Node, Publisher, Subscriber, topics};
use tonus_messages::{
    CommandMode, DeviceState, DriverControl, DriverRequest, DriverState, MotorCommand,
};

const EFFORT_LIMIT_NM: f64 = 25.0;

fn session(victim_behaviour: &str) -> String {
    let trainer = |id: &str, behaviour: &str| {
        format!(
            "[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n\n[trainer.behaviour]\n{behaviour}\n\n[trainer.operator]\n{}\n",
            elbow_profile().display(),
            EXAMINER.replace("repetitions = 2", "repetitions = 10")
        )
    };
    format!(
        "[session]\nname = \"faults\"\nclock = \"realtime\"\n\n{}\n{}",
        trainer("victim", victim_behaviour),
        trainer("other", "name = \"lead-pipe\"\nupdrs = \"2\"")
    )
}

struct Live {
    child: Child,
    ns: Namespace,
    _node: Node,
    state: Subscriber<DeviceState>,
    command: Subscriber<MotorCommand>,
    seconds: u32,
}

fn start(sb: &Sandbox, victim_behaviour: &str, seconds: u32) -> Live {
    let path = sb.write("faults.toml", &session(victim_behaviour));
    let child = sb
        .tonus()
        .args([
            "run",
            path.to_str().unwrap(),
            "--json",
            "--duration",
            &seconds.to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let ns = Namespace::trainer(&sb.namespace, "victim").unwrap();
    // Our node may only join once the supervisor has claimed the namespace.
    let up = wait(Duration::from_secs(20), || {
        ns.live_node_pids().iter().any(|(n, _)| n == "driver")
    });
    assert!(up.is_some(), "the victim's driver did not start");
    let node = ns.node("test-observer").unwrap();
    let state = ns.subscriber::<DeviceState>(&node, topics::STATE).unwrap();
    let command = ns
        .subscriber::<MotorCommand>(&node, topics::COMMAND)
        .unwrap();
    let live = Live {
        child,
        ns,
        _node: node,
        state,
        command,
        seconds,
    };
    // Running: an active driver and an answered command.
    let ok = wait(Duration::from_secs(20), || {
        live.state
            .latest()
            .unwrap()
            .is_some_and(|s| s.driver_state == DriverState::Active as u32 && s.seq > 300)
    });
    assert!(ok.is_some(), "the victim did not start");
    live
}

fn pid(ns: &Namespace, node: &str) -> u32 {
    ns.live_node_pids()
        .into_iter()
        .find(|(n, _)| n == node)
        .map(|(_, p)| p)
        .unwrap_or_else(|| panic!("no {node} node in {}", ns.prefix()))
}

fn kill(pid: u32, sig: i32) {
    // SAFETY: signalling a process of this test's own session.
    unsafe { libc::kill(pid as i32, sig) };
}

/// Polls `f` every millisecond; the time it took to become true.
fn wait(timeout: Duration, mut f: impl FnMut() -> bool) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if f() {
            return Some(start.elapsed());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

impl Live {
    fn fallback(&self) -> impl FnMut() -> bool + '_ {
        move || {
            self.command
                .latest()
                .unwrap()
                .is_some_and(|c| c.flags & MotorCommand::FLAG_FALLBACK != 0)
        }
    }
    fn fresh(&self) -> impl FnMut() -> bool + '_ {
        move || {
            self.command
                .latest()
                .unwrap()
                .is_some_and(|c| c.flags & MotorCommand::FLAG_FALLBACK == 0)
        }
    }
    fn latched(&self) -> impl FnMut() -> bool + '_ {
        move || {
            self.state
                .latest()
                .unwrap()
                .is_some_and(|s| s.driver_state == DriverState::FaultLatched as u32)
        }
    }
    fn active(&self) -> impl FnMut() -> bool + '_ {
        move || {
            self.state
                .latest()
                .unwrap()
                .is_some_and(|s| s.driver_state == DriverState::Active as u32)
        }
    }

    /// The session's summary, after checking the invariants every fault must keep.
    fn finish(self) -> serde_json::Value {
        // Our observer leaves first, so the supervisor can clean the namespace.
        let Live {
            child,
            seconds,
            ns,
            _node,
            state,
            command,
        } = self;
        drop((state, command, _node, ns));
        let v = json(&child.wait_with_output().unwrap());
        for t in v["trainers"].as_array().unwrap() {
            if let Some(d) = t["driver"].as_object() {
                let peak = d["joints"][0]["effort_peak"].as_f64().unwrap();
                assert!(
                    peak <= EFFORT_LIMIT_NM + 1e-9,
                    "{}: effort {peak} over the limit",
                    t["id"]
                );
            }
        }
        let other = v["trainers"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["id"] == "other")
            .unwrap();
        assert_eq!(
            other["driver"]["cycles"].as_u64().unwrap(),
            seconds as u64 * 1000,
            "the bystander lost cycles"
        );
        assert_eq!(other["restarts"], 0);
        v
    }
}

#[test]
fn behaviour_host_killed_or_stopped() {
    for sig in [libc::SIGKILL, libc::SIGSTOP] {
        let sb = Sandbox::new(if sig == libc::SIGKILL {
            "hkill"
        } else {
            "hstop"
        });
        let live = start(&sb, "name = \"spasticity\"\nmas = \"2\"", 5);
        kill(pid(&live.ns, "behaviour-host"), sig);
        let safe = wait(Duration::from_secs(2), live.fallback()).expect("no fallback");
        assert!(
            safe < Duration::from_millis(100),
            "safe after {safe:?} (reference timeout 20 ms)"
        );
        let back = wait(Duration::from_secs(4), live.fresh()).expect("not recovered");
        let v = live.finish();
        let victim = &v["trainers"][0];
        assert!(victim["restarts"].as_u64().unwrap() >= 1);
        // The restarted host re-applied the behaviour it ran.
        assert!(
            victim["behaviour_host"]["behaviour"]
                .as_str()
                .unwrap()
                .contains("spasticity"),
            "{victim}"
        );
        eprintln!("behaviour host {sig}: safe {safe:?}, recovered {back:?}");
        assert!(sb.shm_files().is_empty());
    }
}

#[test]
fn controller_killed_or_stopped() {
    for sig in [libc::SIGKILL, libc::SIGSTOP] {
        let sb = Sandbox::new(if sig == libc::SIGKILL {
            "ckill"
        } else {
            "cstop"
        });
        let live = start(&sb, "name = \"lead-pipe\"", 5);
        kill(pid(&live.ns, "controller"), sig);
        let safe = wait(Duration::from_secs(2), live.latched()).expect("driver never latched");
        assert!(
            safe < Duration::from_millis(50),
            "output off after {safe:?} (watchdog 5 ms)"
        );
        let back = wait(Duration::from_secs(4), live.active()).expect("not re-enabled");
        let v = live.finish();
        let d = &v["trainers"][0]["driver"];
        assert!(d["watchdog_trips"].as_u64().unwrap() >= 1);
        assert!(d["enables"].as_u64().unwrap() >= 1);
        eprintln!("controller {sig}: safe {safe:?}, recovered {back:?}");
        assert!(sb.shm_files().is_empty());
    }
}

#[test]
fn driver_killed_is_not_restarted_until_asked() {
    let sb = Sandbox::new("dkill");
    let live = start(&sb, "name = \"lead-pipe\"", 5);
    let driver = pid(&live.ns, "driver");
    kill(driver, libc::SIGKILL);
    let gone = wait(Duration::from_secs(1), || !alive(driver)).expect("driver still alive");
    assert!(gone < Duration::from_millis(50));
    std::thread::sleep(Duration::from_millis(700));
    assert!(
        !live.ns.live_node_pids().iter().any(|(n, _)| n == "driver"),
        "restarted without a request"
    );
    let out = sb.run(&["restart", "--trainer", "victim", "driver"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let back = wait(Duration::from_secs(5), live.active()).expect("restarted driver not active");
    eprintln!("driver SIGKILL: gone {gone:?}, restarted on request after {back:?}");
    let _ = live.finish();
    assert!(sb.shm_files().is_empty());
}

#[test]
fn driver_stopped_is_killed_as_hung() {
    let sb = Sandbox::new("dstop");
    let live = start(&sb, "name = \"lead-pipe\"", 4);
    let driver = pid(&live.ns, "driver");
    kill(driver, libc::SIGSTOP);
    let gone = wait(Duration::from_secs(3), || !alive(driver)).expect("hung driver not killed");
    assert!(
        gone < Duration::from_millis(1000),
        "hung driver killed after {gone:?}"
    );
    eprintln!("driver SIGSTOP: killed after {gone:?}");
    let v = live.finish();
    assert!(
        v["incidents"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["what"].as_str().unwrap().contains("hung"))
    );
    assert!(sb.shm_files().is_empty());
}

#[test]
fn supervisor_killed_takes_every_role_down_and_the_next_run_cleans_up() {
    let sb = Sandbox::new("skill");
    let live = start(&sb, "name = \"lead-pipe\"", 30);
    let mut pids: Vec<u32> = live
        .ns
        .live_node_pids()
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    let other = Namespace::trainer(&sb.namespace, "other").unwrap();
    pids.extend(other.live_node_pids().into_iter().map(|(_, p)| p));
    pids.sort();
    pids.dedup();
    pids.retain(|p| *p != std::process::id()); // our own observer node
    let supervisor = live.child.id();
    kill(supervisor, libc::SIGKILL);
    let Live {
        mut child,
        state,
        command,
        _node,
        ..
    } = live;
    let _ = child.wait();
    drop((state, command, _node));
    let gone =
        wait(Duration::from_secs(3), || pids.iter().all(|p| !alive(*p))).expect("orphans left");
    assert!(
        gone < Duration::from_millis(1000),
        "roles outlived the supervisor by {gone:?}"
    );
    eprintln!("supervisor SIGKILL: all roles gone after {gone:?}");
    // Its shared memory is left behind; the next run in the namespace cleans it.
    assert!(!sb.shm_files().is_empty());
    let path = sb.write("again.toml", &session("name = \"lead-pipe\""));
    let v = json(&sb.run(&[
        "run",
        path.to_str().unwrap(),
        "--json",
        "--duration",
        "1",
        "--lockstep",
    ]));
    assert_eq!(v["cycles"], 2000);
    assert!(sb.shm_files().is_empty(), "left: {:?}", sb.shm_files());
}

#[test]
fn supervisor_stopped_leaves_the_trainers_running() {
    let sb = Sandbox::new("sstop");
    let live = start(&sb, "name = \"lead-pipe\"", 4);
    let supervisor = live.child.id();
    let before = live.state.latest().unwrap().map_or(0, |s| s.seq);
    kill(supervisor, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(800));
    let during = live.state.latest().unwrap().map_or(0, |s| s.seq);
    kill(supervisor, libc::SIGCONT);
    assert!(
        during >= before + 700,
        "the loop stalled with its supervisor: {before} -> {during}"
    );
    let v = live.finish();
    assert_eq!(v["trainers"][0]["restarts"], 0);
    assert!(sb.shm_files().is_empty());
}

#[test]
fn a_plugin_that_segfaults_or_hangs_is_survived() {
    for mode in ["segfault", "hang"] {
        let sb = Sandbox::new(mode);
        let live = start(
            &sb,
            &format!("name = \"faulty\"\nmode = \"{mode}\"\nafter_steps = 1500"),
            6,
        );
        // The fault comes 1.5 s into the behaviour; the loop must not care.
        let safe = wait(Duration::from_secs(4), live.fallback()).expect("no fallback");
        let at = Instant::now();
        let back =
            wait(Duration::from_secs(6), live.fresh()).expect("never back to a fresh reference");
        let v = live.finish();
        let victim = &v["trainers"][0];
        // After crashing again soon after its restart, the host runs the safe behaviour.
        assert_eq!(
            victim["behaviour_host"]["behaviour"], "safe",
            "{mode}: {victim} {}",
            v["incidents"]
        );
        assert!(victim["restarts"].as_u64().unwrap() >= 2, "{mode}");
        eprintln!(
            "plugin {mode}: fallback seen after {safe:?} of waiting, recovered {:?} later",
            back.max(at.elapsed())
        );
        assert!(sb.shm_files().is_empty());
    }
}

#[test]
fn a_command_ten_times_the_limit_is_clamped() {
    let sb = Sandbox::new("huge");
    let live = start(&sb, "name = \"lead-pipe\"", 4);
    let controller = pid(&live.ns, "controller");
    // Answer every state with ten times the effort limit, as a broken controller
    // would; the real one is stopped once the injection runs (no watchdog gap).
    let node = live.ns.node("test-injector").unwrap();
    let publisher: Publisher<MotorCommand> = live.ns.publisher(&node, topics::COMMAND).unwrap();
    let wake = live.ns.notifier(&node, topics::WAKE_DRIVER).unwrap();
    let start = Instant::now();
    let mut last = u64::MAX;
    let mut worst: f64 = 0.0;
    let mut seen_active = 0;
    let mut stopped = false;
    while start.elapsed() < Duration::from_millis(400) {
        if !stopped && start.elapsed() > Duration::from_millis(100) {
            kill(controller, libc::SIGSTOP);
            stopped = true;
        }
        if let Some(s) = live.state.latest().unwrap()
            && s.seq != last
        {
            last = s.seq;
            worst = worst.max(s.applied_effort[0].abs());
            seen_active += (s.driver_state == DriverState::Active as u32) as u32;
            let mut c = MotorCommand {
                state_seq: s.seq,
                joints: 1,
                ..MotorCommand::default()
            };
            c.mode[0] = CommandMode::Effort as u32;
            c.effort[0] = 10.0 * EFFORT_LIMIT_NM;
            publisher.publish(&c).unwrap();
            wake.notify().unwrap();
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    drop((publisher, wake, node));
    kill(controller, libc::SIGCONT);
    assert!(seen_active > 100, "the injected commands were not applied");
    assert!(worst <= EFFORT_LIMIT_NM + 1e-9, "applied {worst} N·m");
    assert!(
        worst > 0.9 * EFFORT_LIMIT_NM,
        "the limit, not zero, was applied: {worst}"
    );
    let _ = live.finish();
    assert!(sb.shm_files().is_empty());
}

#[test]
fn an_estop_during_a_catch_turns_the_output_off_within_one_cycle() {
    let sb = Sandbox::new("estop");
    let live = start(&sb, "name = \"spasticity\"\nmas = \"3\"", 4);
    // Wait for the catch: the desired torque of the behaviour jumps during a stretch.
    let caught = wait(Duration::from_secs(6), || {
        live.command
            .latest()
            .unwrap()
            .is_some_and(|c| c.desired_torque_nm[0] > 6.0)
    });
    assert!(caught.is_some(), "no catch seen");
    let node = live.ns.node("test-estop").unwrap();
    let publisher: Publisher<DriverControl> =
        live.ns.publisher(&node, topics::CONTROL_DRIVER).unwrap();
    let at_seq = live.state.latest().unwrap().map_or(0, |s| s.seq);
    publisher
        .publish(&DriverControl {
            seq: 77,
            sent_mono_ns: 0,
            request: DriverRequest::EStop as u32,
            reserved: 0,
        })
        .unwrap();
    let mut off_seq = None;
    let off = wait(Duration::from_secs(1), || {
        live.state.latest().unwrap().is_some_and(|s| {
            let off =
                s.driver_state == DriverState::FaultLatched as u32 && s.applied_effort[0] == 0.0;
            if off {
                off_seq = Some(s.seq);
            }
            off
        })
    });
    assert!(off.is_some(), "output not off");
    let cycles = off_seq.unwrap() - at_seq;
    // The request is read at the next tick, applied in that cycle, and shown in the state after it.
    assert!(cycles <= 2, "output off {cycles} cycles after the e-stop");
    eprintln!("e-stop during a catch: output off {cycles} cycles later");
    drop((publisher, node));
    // The CLI and the signal do the same.
    let out = sb.run(&["estop", "--trainer", "other", "--signal"]);
    assert!(out.status.success());
    let v = live.finish_allowing_bystander_estop();
    assert_eq!(v["trainers"][0]["driver"]["estops"], 1);
    assert_eq!(v["trainers"][1]["driver"]["estops"], 1);
    assert!(sb.shm_files().is_empty());
}

impl Live {
    fn finish_allowing_bystander_estop(self) -> serde_json::Value {
        let Live {
            child,
            ns,
            _node,
            state,
            command,
            ..
        } = self;
        drop((state, command, _node, ns));
        json(&child.wait_with_output().unwrap())
    }
}
