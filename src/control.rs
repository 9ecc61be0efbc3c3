//! `tonus status`, `tonus estop`, `tonus restart`: talking to a running session.

use anyhow::{Context, bail};
use std::process::ExitCode;
use std::time::Duration;
use tonus_ipc::Namespace;
use tonus_messages::{SessionStatus, TrainerState, read_str};

/// The running session's latest status, waiting up to `timeout` for one.
pub fn session_status(namespace: &str, timeout: Duration) -> anyhow::Result<SessionStatus> {
    tonus_client::Session::connect(namespace)?.status(timeout)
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
    let trainers = s.listed();
    if json {
        println!(
            "{}",
            serde_json::to_string(&tonus_client::report::SessionReport::of(&s))?
        );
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

/// `tonus estop`.
pub fn estop(namespace: &str, trainer: &str, use_signal: bool) -> anyhow::Result<ExitCode> {
    if !use_signal {
        let mut client = tonus_client::Session::connect(namespace)?;
        println!("{}", client.estop(trainer)?.words(trainer));
        return Ok(ExitCode::SUCCESS);
    }
    let ns = Namespace::trainer(namespace, trainer)?;
    let driver = ns
        .live_pid_of("driver", std::time::Duration::from_millis(500))
        .map(|pid| ("driver", pid))
        .with_context(|| {
            format!(
                "trainer {trainer} has no running driver in namespace {}",
                ns.prefix()
            )
        })?;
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
    println!("e-stop sent to the driver of {trainer} (pid {})", driver.1);
    Ok(ExitCode::SUCCESS)
}

/// `tonus estop --release`: an enable request to the trainer's driver,
/// followed until the output ramps back on.
pub fn release(namespace: &str, trainer: &str) -> anyhow::Result<ExitCode> {
    let mut client = tonus_client::Session::connect(namespace)?;
    println!("{}", client.release(trainer)?.words(trainer));
    Ok(ExitCode::SUCCESS)
}

/// `tonus restart`.
pub fn restart(namespace: &str, trainer: &str, role: &str) -> anyhow::Result<ExitCode> {
    let (ok, message) = tonus_client::Session::connect(namespace)?.restart(trainer, role)?;
    println!("{message}");
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
