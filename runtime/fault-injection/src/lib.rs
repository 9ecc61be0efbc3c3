//! Fault scenarios against real tonus processes.
//!
//! [`run`] starts `tonus run` on a two-trainer real-time session (`victim` and
//! `other`, both simulated elbow trainers), waits until it runs, injects one
//! [`Fault`] into the victim, measures the time to a safe state and to
//! recovery from the victim's own topics, and returns a [`FaultResult`] with
//! the session's summary.

use anyhow::{Context, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tonus_ipc::{Namespace, Node, Subscriber, topics};
use tonus_messages::{
    CommandMode, DeviceState, DriverControl, DriverRequest, DriverState, MotorCommand,
};

/// The elbow trainer's effort limit at the joint, N·m (its profile's 5 N·m x 5).
pub const EFFORT_LIMIT_NM: f64 = 25.0;

/// What to inject into the victim.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// SIGKILL of the behaviour host.
    HostKill,
    /// SIGSTOP of the behaviour host (hung).
    HostStop,
    /// SIGKILL of the controller.
    ControllerKill,
    /// SIGSTOP of the controller.
    ControllerStop,
    /// SIGKILL of the driver (restarted on request).
    DriverKill,
    /// SIGSTOP of the driver (hung: killed).
    DriverStop,
    /// SIGKILL of the supervisor: every role must go, output off.
    SupervisorKill,
    /// SIGSTOP of the supervisor: the loops must not notice.
    SupervisorStop,
    /// A plugin that segfaults inside step.
    PluginSegfault,
    /// A plugin that never returns from step.
    PluginHang,
    /// Commands of ten times the effort limit.
    HugeCommand,
    /// An e-stop during a spasticity catch.
    EStopDuringCatch,
}

/// Every fault, in the order they are run.
pub const ALL: [Fault; 12] = [
    Fault::HostKill,
    Fault::HostStop,
    Fault::ControllerKill,
    Fault::ControllerStop,
    Fault::DriverKill,
    Fault::DriverStop,
    Fault::SupervisorKill,
    Fault::SupervisorStop,
    Fault::PluginSegfault,
    Fault::PluginHang,
    Fault::HugeCommand,
    Fault::EStopDuringCatch,
];

impl Fault {
    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Fault::HostKill => "behaviour-host SIGKILL",
            Fault::HostStop => "behaviour-host SIGSTOP",
            Fault::ControllerKill => "controller SIGKILL",
            Fault::ControllerStop => "controller SIGSTOP",
            Fault::DriverKill => "driver SIGKILL",
            Fault::DriverStop => "driver SIGSTOP",
            Fault::SupervisorKill => "supervisor SIGKILL",
            Fault::SupervisorStop => "supervisor SIGSTOP",
            Fault::PluginSegfault => "plugin segfault in step",
            Fault::PluginHang => "plugin never returns",
            Fault::HugeCommand => "command 10x the effort limit",
            Fault::EStopDuringCatch => "e-stop during a catch",
        }
    }

    /// The longest the victim may take to be safe, ms, and what "safe" means.
    pub fn bound(self) -> (f64, &'static str) {
        match self {
            // The controller's reference timeout is 20 ms.
            Fault::HostKill | Fault::HostStop | Fault::PluginSegfault | Fault::PluginHang => {
                (100.0, "controller on the safe behaviour")
            }
            // The driver's command timeout is 5 ms.
            Fault::ControllerKill | Fault::ControllerStop => (50.0, "driver output off (watchdog)"),
            Fault::DriverKill => (50.0, "driver gone, output with it"),
            // A hung driver is killed when its heartbeat is 500 ms late.
            Fault::DriverStop => (1000.0, "hung driver killed"),
            Fault::SupervisorKill => (1000.0, "every role gone, outputs off"),
            Fault::SupervisorStop => (0.0, "nothing to do: the loops run on"),
            Fault::HugeCommand => (0.0, "clamped at the limit in the same cycle"),
            // Read at the next tick, applied in that cycle: 2 periods.
            Fault::EStopDuringCatch => (2.0, "output off"),
        }
    }

    fn victim_behaviour(self) -> &'static str {
        match self {
            Fault::PluginSegfault => "name = \"faulty\"\nmode = \"segfault\"\nafter_steps = 1500",
            Fault::PluginHang => "name = \"faulty\"\nmode = \"hang\"\nafter_steps = 1500",
            Fault::HostKill | Fault::HostStop | Fault::EStopDuringCatch => {
                "name = \"spasticity\"\nmas = \"3\""
            }
            _ => "name = \"lead-pipe\"",
        }
    }

    fn seconds(self) -> u32 {
        match self {
            Fault::SupervisorKill => 30,
            Fault::PluginSegfault | Fault::PluginHang => 7,
            // Room for the restart command on a loaded machine.
            Fault::DriverKill => 25,
            _ => 5,
        }
    }
}

/// What one scenario measured.
#[derive(Debug, Clone, Serialize)]
pub struct FaultResult {
    /// [`Fault::name`].
    pub name: String,
    /// Injection → safe state, ms (for the e-stop: cycles).
    pub time_to_safe_ms: f64,
    /// The bound it must meet.
    pub bound_ms: f64,
    /// What safe means here.
    pub safe_means: String,
    /// Injection → back to normal, ms (None: not recovered by policy).
    pub recovered_ms: Option<f64>,
    /// Largest effort any driver applied, N·m.
    pub max_effort_nm: f64,
    /// Cycles the bystander ran, and how many it should have.
    pub bystander_cycles: (u64, u64),
    /// The session's summary (JSON), when it ended normally.
    #[serde(skip)]
    pub summary: Option<serde_json::Value>,
}

impl FaultResult {
    /// Every invariant of a fault: within the bound, effort within the limit,
    /// the bystander complete.
    pub fn holds(&self) -> bool {
        self.time_to_safe_ms <= self.bound_ms
            && self.max_effort_nm <= EFFORT_LIMIT_NM + 1e-9
            && (self.bystander_cycles.0 == self.bystander_cycles.1 || self.bystander_cycles.1 == 0)
    }
}

/// Where to run: the `tonus` executable, a profile, a scratch directory, a namespace.
pub struct Setup {
    /// The `tonus` binary.
    pub exe: PathBuf,
    /// `profiles/elbow-trainer.toml`.
    pub profile: PathBuf,
    /// Scratch directory for the session file.
    pub dir: PathBuf,
    /// Namespace base for this scenario (unique).
    pub namespace: String,
}

fn session(profile: &Path, victim: &str) -> String {
    let trainer = |id: &str, behaviour: &str| {
        format!(
            "[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n\n[trainer.behaviour]\n{behaviour}\n\n\
             [trainer.operator]\nkind = \"examiner\"\nstretch_time_s = 1.0\nhold_s = 0.5\nrest_s = 0.5\nrepetitions = 10\n",
            profile.display()
        )
    };
    format!(
        "[session]\nname = \"faults\"\nclock = \"realtime\"\n\n{}\n{}",
        trainer("victim", victim),
        trainer("other", "name = \"lead-pipe\"\nupdrs = \"2\"")
    )
}

/// Polls `f` every 0.2 ms; how long it took to become true.
pub fn wait(timeout: Duration, mut f: impl FnMut() -> bool) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if f() {
            return Some(start.elapsed());
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    None
}

/// Is `pid` alive (not a zombie)?
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

fn kill(pid: u32, sig: i32) {
    // SAFETY: a signal to a process of the session this scenario started.
    unsafe { libc::kill(pid as i32, sig) };
}

fn pid_of(ns: &Namespace, node: &str) -> anyhow::Result<u32> {
    ns.live_node_pids()
        .into_iter()
        .find(|(n, _)| n == node)
        .map(|(_, p)| p)
        .with_context(|| format!("no {node} in {}", ns.prefix()))
}

struct Observer {
    ns: Namespace,
    _node: Node,
    state: Subscriber<DeviceState>,
    command: Subscriber<MotorCommand>,
}

impl Observer {
    fn fallback(&self) -> bool {
        self.command
            .latest()
            .ok()
            .flatten()
            .is_some_and(|c| c.flags & MotorCommand::FLAG_FALLBACK != 0)
    }
    fn fresh(&self) -> bool {
        self.command
            .latest()
            .ok()
            .flatten()
            .is_some_and(|c| c.flags & MotorCommand::FLAG_FALLBACK == 0)
    }
    fn driver(&self, s: DriverState) -> bool {
        self.state
            .latest()
            .ok()
            .flatten()
            .is_some_and(|x| x.driver_state == s as u32)
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Runs one scenario to the end of its session.
pub fn run(setup: &Setup, fault: Fault) -> anyhow::Result<FaultResult> {
    std::fs::create_dir_all(&setup.dir)?;
    let path = setup.dir.join("faults.toml");
    std::fs::write(&path, session(&setup.profile, fault.victim_behaviour()))?;
    let seconds = fault.seconds();
    let mut child: Child = Command::new(&setup.exe)
        .env("TONUS_NAMESPACE", &setup.namespace)
        .args([
            "run",
            path.to_str().context("path")?,
            "--json",
            "--duration",
            &seconds.to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?;
    let ns = Namespace::trainer(&setup.namespace, "victim")?;
    // Join the namespace only once the supervisor has claimed it.
    if wait(Duration::from_secs(20), || {
        ns.live_node_pids().iter().any(|(n, _)| n == "driver")
    })
    .is_none()
    {
        let _ = child.kill();
        bail!("the victim did not start");
    }
    let node = ns.node("fault-observer")?;
    let obs = Observer {
        state: ns.subscriber(&node, topics::STATE)?,
        command: ns.subscriber(&node, topics::COMMAND)?,
        ns: ns.clone(),
        _node: node,
    };
    if wait(Duration::from_secs(20), || {
        obs.state
            .latest()
            .ok()
            .flatten()
            .is_some_and(|s| s.driver_state == DriverState::Active as u32 && s.seq > 300)
    })
    .is_none()
    {
        let _ = child.kill();
        bail!("the victim never became active");
    }
    let (bound, means) = fault.bound();
    let t0 = Instant::now();
    let mut recovered: Option<f64> = None;
    let mut extra_effort: f64 = 0.0;
    let safe: Duration = match fault {
        Fault::HostKill | Fault::HostStop => {
            kill(
                pid_of(&obs.ns, "behaviour-host")?,
                if fault == Fault::HostKill {
                    libc::SIGKILL
                } else {
                    libc::SIGSTOP
                },
            );
            let safe = wait(Duration::from_secs(3), || obs.fallback()).context("no fallback")?;
            recovered = wait(Duration::from_secs(6), || obs.fresh()).map(|_| ms(t0.elapsed()));
            safe
        }
        Fault::PluginSegfault | Fault::PluginHang => {
            // The plugin fails 1.5 s into its run: time from the last fresh
            // reference the controller used to its first fallback command.
            let (mut last_ref, mut last_change) = (u64::MAX, Instant::now());
            let mut safe = None;
            wait(Duration::from_secs(6), || {
                if let Some(c) = obs.command.latest().ok().flatten() {
                    if c.flags & MotorCommand::FLAG_FALLBACK != 0 {
                        safe = Some(last_change.elapsed());
                        return true;
                    }
                    if c.ref_seq != last_ref {
                        last_ref = c.ref_seq;
                        last_change = Instant::now();
                    }
                }
                false
            })
            .context("no fallback")?;
            let failed_at = Instant::now();
            recovered =
                wait(Duration::from_secs(8), || obs.fresh()).map(|_| ms(failed_at.elapsed()));
            safe.unwrap_or_default()
        }
        Fault::ControllerKill | Fault::ControllerStop => {
            kill(
                pid_of(&obs.ns, "controller")?,
                if fault == Fault::ControllerKill {
                    libc::SIGKILL
                } else {
                    libc::SIGSTOP
                },
            );
            let safe = wait(Duration::from_secs(3), || {
                obs.driver(DriverState::FaultLatched)
            })
            .context("no latch")?;
            recovered = wait(Duration::from_secs(6), || obs.driver(DriverState::Active))
                .map(|_| ms(t0.elapsed()));
            safe
        }
        Fault::DriverKill => {
            let driver = pid_of(&obs.ns, "driver")?;
            kill(driver, libc::SIGKILL);
            let gone = wait(Duration::from_secs(1), || !alive(driver)).context("driver alive")?;
            std::thread::sleep(Duration::from_millis(700));
            // Restart only on request.
            let out = Command::new(&setup.exe)
                .env("TONUS_NAMESPACE", &setup.namespace)
                .args(["restart", "--trainer", "victim", "driver"])
                .output()?;
            anyhow::ensure!(
                out.status.success(),
                "tonus restart failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            );
            // Generous: on a loaded machine a new process takes a while.
            recovered = wait(Duration::from_secs(15), || obs.driver(DriverState::Active))
                .map(|_| ms(t0.elapsed()));
            gone
        }
        Fault::DriverStop => {
            let driver = pid_of(&obs.ns, "driver")?;
            kill(driver, libc::SIGSTOP);
            wait(Duration::from_secs(3), || !alive(driver)).context("hung driver not killed")?
        }
        Fault::SupervisorKill => {
            let other = Namespace::trainer(&setup.namespace, "other")?;
            let mut pids: Vec<u32> = obs
                .ns
                .live_node_pids()
                .into_iter()
                .chain(other.live_node_pids())
                .map(|(_, p)| p)
                .collect();
            pids.sort_unstable();
            pids.dedup();
            pids.retain(|p| *p != std::process::id());
            kill(child.id(), libc::SIGKILL);
            let _ = child.wait();
            let gone = wait(Duration::from_secs(3), || pids.iter().all(|p| !alive(*p)))
                .context("orphans left")?;
            // The next run cleans what the killed one left.
            drop(obs);
            let again = Command::new(&setup.exe)
                .env("TONUS_NAMESPACE", &setup.namespace)
                .args([
                    "run",
                    path.to_str().context("path")?,
                    "--json",
                    "--duration",
                    "1",
                    "--lockstep",
                ])
                .output()?;
            if again.status.success() {
                recovered = Some(ms(t0.elapsed()));
            }
            return Ok(FaultResult {
                name: fault.name().into(),
                time_to_safe_ms: ms(gone),
                bound_ms: bound,
                safe_means: means.into(),
                recovered_ms: recovered,
                max_effort_nm: 0.0,
                bystander_cycles: (0, 0),
                summary: serde_json::from_slice(&again.stdout).ok(),
            });
        }
        Fault::SupervisorStop => {
            let before = obs.state.latest()?.map_or(0, |s| s.seq);
            kill(child.id(), libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(800));
            let during = obs.state.latest()?.map_or(0, |s| s.seq);
            kill(child.id(), libc::SIGCONT);
            if during < before + 700 {
                bail!("the loop stalled with its supervisor ({before} -> {during})");
            }
            Duration::ZERO
        }
        Fault::HugeCommand => {
            let controller = pid_of(&obs.ns, "controller")?;
            let node = obs.ns.node("fault-injector")?;
            let publisher = obs.ns.publisher::<MotorCommand>(&node, topics::COMMAND)?;
            let wake = obs.ns.notifier(&node, topics::WAKE_DRIVER)?;
            let start = Instant::now();
            let (mut last, mut stopped) = (u64::MAX, false);
            while start.elapsed() < Duration::from_millis(400) {
                if !stopped && start.elapsed() > Duration::from_millis(100) {
                    kill(controller, libc::SIGSTOP);
                    stopped = true;
                }
                if let Some(s) = obs.state.latest()?
                    && s.seq != last
                {
                    last = s.seq;
                    extra_effort = extra_effort.max(s.applied_effort[0].abs());
                    let mut c = MotorCommand {
                        state_seq: s.seq,
                        joints: 1,
                        ..MotorCommand::default()
                    };
                    c.mode[0] = CommandMode::Effort as u32;
                    c.effort[0] = 10.0 * EFFORT_LIMIT_NM;
                    publisher.publish(&c)?;
                    wake.notify()?;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            drop((publisher, wake, node));
            kill(controller, libc::SIGCONT);
            recovered = Some(ms(t0.elapsed()));
            Duration::ZERO
        }
        Fault::EStopDuringCatch => {
            wait(Duration::from_secs(8), || {
                obs.command
                    .latest()
                    .ok()
                    .flatten()
                    .is_some_and(|c| c.desired_torque_nm[0] > 6.0)
            })
            .context("no catch")?;
            let node = obs.ns.node("fault-estop")?;
            let publisher = obs
                .ns
                .publisher::<DriverControl>(&node, topics::CONTROL_DRIVER)?;
            publisher.publish(&DriverControl {
                seq: 77,
                sent_mono_ns: 0,
                request: DriverRequest::EStop as u32,
                reserved: 0,
            })?;
            // The newest state *after* the request is out: the driver starts
            // cycle at + 2 after publishing state at + 1, which it had not yet
            // done when this read found `at` the newest, which is after the
            // publish. So the request is seen by cycle at + 2 whatever delays
            // this process between its calls. Read before the publish, a
            // preempted observer counted its own delay (4 cycles, once in CI).
            let at = obs.state.latest()?.map_or(0, |s| s.seq);
            let mut off = at;
            wait(Duration::from_secs(1), || {
                obs.state.latest().ok().flatten().is_some_and(|s| {
                    let is_off = s.driver_state == DriverState::FaultLatched as u32
                        && s.applied_effort[0] == 0.0;
                    if is_off {
                        off = s.seq;
                    }
                    is_off
                })
            })
            .context("output not off")?;
            drop((publisher, node));
            // In cycles, not ms: the bound is "within one cycle" (+1 to be seen).
            Duration::from_secs_f64((off - at) as f64 * 1e-3)
        }
    };
    drop(obs);
    let out = child.wait_with_output()?;
    let summary: serde_json::Value =
        serde_json::from_slice(&out.stdout).context("no session summary")?;
    let mut max_effort = extra_effort;
    let mut bystander = (0, seconds as u64 * 1000);
    for t in summary["trainers"].as_array().into_iter().flatten() {
        if let Some(p) = t["driver"]["joints"][0]["effort_peak"].as_f64() {
            max_effort = max_effort.max(p);
        }
        if t["id"] == "other" {
            bystander.0 = t["driver"]["cycles"].as_u64().unwrap_or(0);
        }
    }
    Ok(FaultResult {
        name: fault.name().into(),
        time_to_safe_ms: ms(safe),
        bound_ms: bound,
        safe_means: means.into(),
        recovered_ms: recovered,
        max_effort_nm: max_effort,
        bystander_cycles: bystander,
        summary: Some(summary),
    })
}
