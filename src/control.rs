//! `tonus status`, `tonus estop`, `tonus restart`: talking to a running session.

use anyhow::{Context, bail};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, next_response, topics};
use tonus_messages::{
    DeviceState, DriverControl, DriverRequest, DriverState, SessionStatus, SupervisorRequest,
    TrainerState, TrainerStatus, read_str, write_str,
};

/// The running session's latest status, waiting up to `timeout` for one.
pub fn session_status(namespace: &str, timeout: Duration) -> anyhow::Result<SessionStatus> {
    let host = Namespace::host(namespace)?;
    if !host.live_node_pids().iter().any(|(n, _)| n == "supervisor") {
        bail!("no session is running in namespace {namespace}");
    }
    let node = host.node(&format!("status-{}-{}", std::process::id(), unique()))?;
    let sub = host.subscriber(&node, topics::SESSION_STATUS)?;
    let start = Instant::now();
    loop {
        if let Some(s) = sub.latest()? {
            return Ok(s);
        }
        if start.elapsed() > timeout {
            bail!("the session in namespace {namespace} published no status within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// One trainer of the session's status as `tonus status --json` prints it.
pub fn trainer_json(t: &TrainerStatus) -> serde_json::Value {
    serde_json::json!({
        "id": read_str(&t.id),
        "state": TrainerState::from_u32(t.state).name(),
        "processes": { "driver": t.pids[0], "controller": t.pids[1], "behaviour_host": t.pids[2] },
        "behaviour": read_str(&t.behaviour),
        "rate_hz": t.rate_hz,
        "cycles": t.cycles,
        "missed_deadlines": t.missed_deadlines,
        "latency_us": { "p50": t.latency_p50_us, "max": t.latency_max_us },
        "faults": t.faults,
        "last_fault": read_str(&t.last_fault),
        "restarts": t.restarts,
        "recording": read_str(&t.recording),
        "realtime": {
            "driver": realtime_json(&t.realtime[0]),
            "controller": realtime_json(&t.realtime[1]),
            "behaviour_host": realtime_json(&t.realtime[2]),
        },
    })
}

/// How one role's loop runs, as `tonus status --json` and the station say it.
pub fn realtime_json(s: &tonus_messages::RealtimeState) -> serde_json::Value {
    serde_json::json!({
        "policy": tonus_realtime::policy_name(s),
        "priority": s.priority,
        "cpu": (s.cpu >= 0).then_some(s.cpu),
        "memory_locked": s.flags & tonus_messages::RealtimeState::FLAG_LOCKED != 0,
        "why_not": tonus_realtime::why_words(s),
    })
}

/// The kind of joint `j` of trainer `t`, as its status says.
pub fn joint_kind(t: &tonus_messages::TrainerStatus, j: usize) -> tonus_device::JointKind {
    if t.prismatic(j) {
        tonus_device::JointKind::Prismatic
    } else {
        tonus_device::JointKind::Revolute
    }
}

/// The session's status as `tonus status --json` prints it.
pub fn status_json(s: &SessionStatus) -> serde_json::Value {
    let trainers = &s.trainers[..(s.count as usize).min(s.trainers.len())];
    let list: Vec<serde_json::Value> = trainers.iter().map(trainer_json).collect();
    serde_json::json!({ "session": read_str(&s.session), "supervisor_pid": s.pid, "trainers": list })
}

/// `tonus status`.
pub fn status(namespace: &str, json: bool) -> anyhow::Result<ExitCode> {
    let s = match session_status(namespace, Duration::from_secs(2)) {
        Ok(s) => s,
        Err(e) if json => {
            println!("{}", serde_json::json!({ "error": format!("{e:#}") }));
            return Ok(ExitCode::FAILURE);
        }
        Err(e) => return Err(e),
    };
    let trainers = &s.trainers[..(s.count as usize).min(s.trainers.len())];
    if json {
        println!("{}", status_json(&s));
    } else {
        println!(
            "session {} (supervisor pid {})",
            read_str(&s.session),
            s.pid
        );
        println!(
            "{:<12} {:<9} {:>7} {:>7} {:>7} {:<24} {:>8} {:>7} {:>9} {:>9} {:>6}",
            "trainer",
            "state",
            "driver",
            "ctrl",
            "host",
            "behaviour",
            "rate Hz",
            "missed",
            "lat p50",
            "lat max",
            "faults"
        );
        for t in trainers {
            println!(
                "{:<12} {:<9} {:>7} {:>7} {:>7} {:<24} {:>8.1} {:>7} {:>7.0}us {:>7.0}us {:>6}",
                read_str(&t.id),
                TrainerState::from_u32(t.state).name(),
                t.pids[0],
                t.pids[1],
                t.pids[2],
                read_str(&t.behaviour),
                t.rate_hz,
                t.missed_deadlines,
                t.latency_p50_us,
                t.latency_max_us,
                t.faults
            );
            println!(
                "{:<12} real time: driver {}, controller {}, host {}",
                "",
                tonus_realtime::state_line(&t.realtime[0]),
                tonus_realtime::state_line(&t.realtime[1]),
                tonus_realtime::state_line(&t.realtime[2])
            );
            let f = read_str(&t.last_fault);
            if !f.is_empty() {
                println!("{:<12} last fault: {f}", "");
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The trainer's namespace and its running driver (node name, pid).
fn running_driver(namespace: &str, trainer: &str) -> anyhow::Result<(Namespace, (String, u32))> {
    let ns = Namespace::trainer(namespace, trainer)?;
    let driver = ns
        .live_node_pids()
        .into_iter()
        .find(|(n, _)| n == "driver")
        .with_context(|| {
            format!(
                "trainer {trainer} has no running driver in namespace {}",
                ns.prefix()
            )
        })?;
    Ok((ns, driver))
}

/// Sends `request` to the driver (stamped now) and wakes it; the ports are
/// returned, since a latest-value topic keeps the request for the driver only
/// while its publisher lives.
fn request_driver(
    ns: &Namespace,
    node: &tonus_ipc::Node,
    request: DriverRequest,
) -> anyhow::Result<(tonus_ipc::Publisher<DriverControl>, tonus_ipc::Wake)> {
    let publisher = ns.publisher(node, topics::CONTROL_DRIVER)?;
    let wake = ns.notifier(node, topics::WAKE_DRIVER)?;
    let now = monotonic_ns();
    publisher.publish(&DriverControl {
        seq: now,
        sent_mono_ns: now,
        request: request as u32,
        reserved: 0,
    })?;
    wake.notify()?;
    Ok((publisher, wake))
}

/// `tonus estop`.
pub fn estop(namespace: &str, trainer: &str, use_signal: bool) -> anyhow::Result<ExitCode> {
    let (ns, driver) = running_driver(namespace, trainer)?;
    if use_signal {
        // A group's driver steps several devices: the signal stops them all.
        let mates: Vec<String> = tonus_ipc::namespaces_in_shm()
            .into_iter()
            .filter(|(base, id)| base == namespace && id != trainer && id != tonus_ipc::HOST_ID)
            .filter(|(base, id)| {
                Namespace::trainer(base, id).is_ok_and(|n| {
                    n.live_node_pids()
                        .iter()
                        .any(|(name, pid)| name == "driver" && *pid == driver.1)
                })
            })
            .map(|(_, id)| id)
            .collect();
        if !mates.is_empty() {
            println!(
                "the driver of {trainer} also drives {} (one execution group): the signal stops every one of them",
                mates.join(", ")
            );
        }
        // SAFETY: a signal to a process id we just found alive.
        let rc = unsafe { libc::kill(driver.1 as libc::pid_t, libc::SIGUSR1) };
        if rc != 0 {
            bail!("could not signal the driver (pid {})", driver.1);
        }
    } else {
        send_estop(&ns)?;
    }
    println!("e-stop sent to the driver of {trainer} (pid {})", driver.1);
    Ok(ExitCode::SUCCESS)
}

/// Sends the e-stop request to trainer `trainer`'s driver and stays until
/// the driver has taken it; the driver's pid.
pub fn estop_request(namespace: &str, trainer: &str) -> anyhow::Result<u32> {
    let (ns, driver) = running_driver(namespace, trainer)?;
    send_estop(&ns)?;
    Ok(driver.1)
}

fn send_estop(ns: &Namespace) -> anyhow::Result<()> {
    let node = ns.node(&format!("estop-{}-{}", std::process::id(), unique()))?;
    let state = ns.subscriber(&node, topics::STATE)?;
    let sent = monotonic_ns();
    let _ports = request_driver(ns, &node, DriverRequest::EStop)?;
    // Stay until the driver has taken it (a latest-value topic keeps it for
    // the driver only while this publisher lives): a state published two
    // periods after the request says latched (an earlier one may be latched
    // by a watchdog trip, before the driver read the request), or 50 ms
    // have passed.
    let started = Instant::now();
    while started.elapsed() < Duration::from_millis(50) {
        if let Some(s) = state.latest()?
            && s.publish_mono_ns > sent + 2_000_000
            && DriverState::from_u32(s.driver_state) == DriverState::FaultLatched
        {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

/// A number unique within this process, for node names of concurrent requests.
fn unique() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// `tonus estop --release`: an enable request to the trainer's driver,
/// followed until the output ramps back on.
pub fn release(namespace: &str, trainer: &str) -> anyhow::Result<ExitCode> {
    println!("{}", release_request(namespace, trainer)?);
    Ok(ExitCode::SUCCESS)
}

/// Releases trainer `trainer`'s latch and follows it until the output ramps
/// back on; what happened, in a sentence.
pub fn release_request(namespace: &str, trainer: &str) -> anyhow::Result<String> {
    let (ns, driver) = running_driver(namespace, trainer)?;
    let node = ns.node(&format!("release-{}-{}", std::process::id(), unique()))?;
    let state = ns.subscriber(&node, topics::STATE)?;
    let latched =
        |s: &DeviceState| DriverState::from_u32(s.driver_state) == DriverState::FaultLatched;
    let started = Instant::now();
    let first = loop {
        if let Some(s) = state.latest()? {
            break s;
        }
        if started.elapsed() > Duration::from_secs(2) {
            bail!("no state from the driver of {trainer} within 2 s");
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    if !latched(&first) {
        return Ok(format!(
            "trainer {trainer} is not stopped (its output is on); nothing to release"
        ));
    }
    let _ports = request_driver(&ns, &node, DriverRequest::Enable)?;
    // The publisher stays until the driver has left the latch.
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(2) {
        if let Some(s) = state.latest()?
            && !latched(&s)
        {
            return Ok(format!(
                "released the driver of {trainer} (pid {}): the output ramps back on",
                driver.1
            ));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    bail!("the driver of {trainer} did not leave its latch within 2 s");
}

/// `tonus restart`.
pub fn restart(namespace: &str, trainer: &str, role: &str) -> anyhow::Result<ExitCode> {
    let (ok, message) = restart_request(namespace, trainer, role)?;
    println!("{message}");
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Asks the supervisor to restart one role; (done, the supervisor's answer).
pub fn restart_request(
    namespace: &str,
    trainer: &str,
    role: &str,
) -> anyhow::Result<(bool, String)> {
    let host = Namespace::host(namespace)?;
    if !host.live_node_pids().iter().any(|(n, _)| n == "supervisor") {
        bail!("no session is running in namespace {namespace}");
    }
    let node = host.node(&format!("restart-{}-{}", std::process::id(), unique()))?;
    let client = host.client(&node, topics::CONTROL_SUPERVISOR)?;
    let mut req = SupervisorRequest::default();
    write_str(&mut req.trainer, trainer);
    write_str(&mut req.role, role);
    let pending = client.send(req)?;
    let start = Instant::now();
    loop {
        if let Some(r) = next_response(&pending)? {
            return Ok((r.ok == 1, read_str(&r.message)));
        }
        if start.elapsed() > Duration::from_secs(5) {
            bail!("the supervisor did not answer");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
