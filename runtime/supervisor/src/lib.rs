//! The supervisor: spawns, watches, restarts and stops the roles of every
//! trainer of a session.
//!
//! Liveness: a role's exit is seen at once (its process is our child); a hung
//! role by its heartbeat, which must advance within `hung_after`. Policies:
//! - behaviour host: restart with backoff, re-applying the behaviour it last
//!   ran (the safe one if it dies again within `crash_loop` of a restart);
//!   meanwhile the controller renders the safe behaviour;
//! - controller: the driver's command watchdog has already turned the output
//!   off; restart with backoff, then re-enable the driver (it ramps back on);
//! - driver: never restarted by itself (`tonus restart --trainer ID driver`).
//!
//! Every trainer has its own namespace, processes and clock: a fault of one
//! never reaches another. The supervisor publishes a `SessionStatus` on the
//! host namespace and serves `SupervisorRequest`s there.

#![warn(missing_docs)]

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tonus_config::{Clock, RealtimeMode};
use tonus_device::Session;
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, Publisher, Server, Subscriber, respond, signals, topics};
use tonus_messages::{
    DriverControl, DriverRequest, DriverState, Heartbeat, HostStatus, MAX_TRAINERS, SessionStatus,
    SupervisorRequest, SupervisorResponse, TrainerState, TrainerStatus, read_str, write_str,
};
use tonus_roles::helpers::{SimDriveCommand, StationCommand};
use tonus_roles::{
    BehaviourOverride, ControllerReport, DriverReport, HostReport, LatencyUs, RecorderReport, Role,
    RoleCommand,
};

pub use per_role::{PerRole, ROLES};

/// What to run and how.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The session file.
    pub session_path: PathBuf,
    /// Prefix of every namespace this run creates (tests give each run its own).
    pub namespace_base: String,
    /// Overrides the session's clock.
    pub clock: Option<Clock>,
    /// Overrides the session's duration, s.
    pub duration_s: Option<f64>,
    /// The `tonus` executable that plays the roles.
    pub exe: PathBuf,
    /// Where controllers write their per-cycle traces (`<trainer>.csv`), if anywhere.
    pub trace_dir: Option<PathBuf>,
    /// Record every trainer to this MCAP file (see `Session::recordings`);
    /// overrides the session's `record`.
    pub record: Option<PathBuf>,
    /// Lockstep: the behaviour hosts start holding device time at this
    /// cycle until their first swap request arrives (a protocol that swaps
    /// at set moments; `SwapRequest::hold_at_cycle` holds for the next one);
    /// 0: no hold. A restarted host does not hold again.
    pub hold_at_cycle: u64,
    /// Overrides the session's `realtime`.
    pub realtime: Option<RealtimeMode>,
    /// Replace existing recordings (`tonus run --overwrite`, or the
    /// session's `record_overwrite`); never a session, a profile or a file
    /// that is not an MCAP recording.
    pub overwrite: bool,
}

/// One process of a trainer.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProcessInfo {
    /// Trainer id.
    pub trainer: String,
    /// Role name.
    pub role: String,
    /// Process id.
    pub pid: u32,
    /// Exit code (None: killed by a signal).
    pub exit_code: Option<i32>,
}

/// A role failure and what the supervisor did about it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Incident {
    /// Trainer id.
    pub trainer: String,
    /// Role.
    pub role: String,
    /// What happened ("exited with signal 9", "hung").
    pub what: String,
    /// Seconds since the session started.
    pub at_s: f64,
    /// When the supervisor saw it, on the host's monotonic clock (ns, the
    /// clock of every stamp the roles publish): how long it took to notice
    /// is measurable from outside.
    #[serde(default)]
    pub at_mono_ns: u64,
    /// What was done.
    pub action: String,
    /// A notice of the machine's load (a role starved of the CPU, a group
    /// overloaded or with no margin left, its end): no role failed, and a
    /// lockstep run's figures are whole.
    #[serde(default)]
    pub load: bool,
}

/// When the supervisor saw something happen: seconds into the session and
/// the host's monotonic clock.
#[derive(Debug, Clone, Copy)]
struct Seen {
    at_s: f64,
    at_mono_ns: u64,
}

impl Seen {
    fn now(session_started: Instant) -> Self {
        Seen {
            at_s: session_started.elapsed().as_secs_f64(),
            at_mono_ns: tonus_ipc::clock::monotonic_ns(),
        }
    }
}

impl Incident {
    /// What happened to `role` of `trainer`, seen at `seen`, and what was
    /// done about it.
    fn new(
        seen: Seen,
        trainer: &str,
        role: &str,
        what: impl Into<String>,
        action: impl Into<String>,
    ) -> Self {
        Incident {
            trainer: trainer.to_string(),
            role: role.to_string(),
            what: what.into(),
            at_s: seen.at_s,
            at_mono_ns: seen.at_mono_ns,
            action: action.into(),
            load: false,
        }
    }

    /// The same incident as a notice of the machine's load.
    pub fn of_load(self) -> Self {
        Self { load: true, ..self }
    }
}

/// What one trainer did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainerSummary {
    /// Trainer id.
    pub id: String,
    /// The namespace (iceoryx2 config prefix).
    pub namespace: String,
    /// The driver's report.
    pub driver: Option<DriverReport>,
    /// The controller's report (its last incarnation).
    pub controller: Option<ControllerReport>,
    /// The behaviour host's report (its last incarnation).
    pub behaviour_host: Option<HostReport>,
    /// Role restarts.
    pub restarts: u32,
    /// The recorder's report, when the trainer was recorded.
    pub recorder: Option<RecorderReport>,
}

/// What an execution group's three processes cost while its loop ran, from
/// the kernel's accounting over whole load windows ([`load::WINDOW`]): the
/// start (processes, ports, plugins) and the end are not in it.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct GroupCost {
    /// Its trainers, in slot order.
    pub trainers: Vec<String>,
    /// Windows measured.
    pub windows: u64,
    /// Group-cycles in them.
    pub cycles: u64,
    /// CPU per group-cycle over them, µs (0 without a window).
    pub cpu_us_per_cycle: f64,
    /// The heaviest window's.
    pub peak_cpu_us_per_cycle: f64,
}

/// What a run did: per trainer, and aggregated at the top.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    /// Session name.
    pub session: String,
    /// `realtime` or `lockstep`.
    pub clock: String,
    /// Requested duration, s.
    pub duration_s: f64,
    /// Loop cycles, summed over trainers.
    pub cycles: u64,
    /// Missed deadlines, summed over trainers.
    pub missed_deadlines: u64,
    /// State-to-command latency of the worst trainer.
    pub latency_us: LatencyUs,
    /// RMS of desired minus estimated interaction torque, first joint, over trainers.
    pub rmse_nm: f64,
    /// Every process that ran.
    pub processes: Vec<ProcessInfo>,
    /// Per trainer.
    pub trainers: Vec<TrainerSummary>,
    /// Role failures and what was done.
    pub incidents: Vec<Incident>,
    /// Why the run ended.
    pub ended: String,
    /// Files removed from /dev/shm at the end.
    pub shm_files_removed: usize,
    /// Real time: asked, allowed, and the supervisor's own; each role's
    /// loop says its own in its report (`realtime`, `steady`).
    pub realtime: RealtimeSummary,
    /// What each execution group's processes cost while its loop ran.
    #[serde(default)]
    pub groups: Vec<GroupCost>,
    /// What went wrong although the run ended in order: a trainer off or
    /// outside its range most of the run, a station that stopped
    /// ([`verdict`]). `tonus run` exits non-zero when there is any.
    #[serde(default)]
    pub problems: Vec<String>,
    /// How the host sized the session's groups, and what it measured
    /// (None: not the host's to size: see [`fit`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sizing: Option<fit::Sizing>,
}

/// Now, local time, as a recording's `{time}`: `20261218-225445`.
pub fn time_stamp() -> String {
    // SAFETY: time and localtime_r fill values we own.
    let tm = unsafe {
        let t = libc::time(core::ptr::null_mut());
        let mut tm: libc::tm = core::mem::zeroed();
        libc::localtime_r(&t, &mut tm);
        tm
    };
    format!(
        "{:04}{:02}{:02}-{:02}{:02}{:02}",
        tm.tm_year + 1900,
        tm.tm_mon + 1,
        tm.tm_mday,
        tm.tm_hour,
        tm.tm_min,
        tm.tm_sec
    )
}

/// How a session's loops are scheduled: what was asked, whether the host
/// allows it, and the supervisor's own (normal) scheduling.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RealtimeSummary {
    /// `auto`, `on` or `off`, as the session (or `--realtime`) asked.
    pub mode: String,
    /// Whether the host allows real time (None: not asked, off or lockstep).
    pub permitted: Option<bool>,
    /// Why not, and how to grant it.
    pub why_not: Option<String>,
    /// The kernel's RT throttling.
    pub rt_throttling: String,
    /// The supervisor itself (not a loop: normal priority).
    pub supervisor: tonus_realtime::Realtime,
}

/// What `realtime` comes to for this run: `on` and a host that refuses it
/// is an error; `auto` and a refusal warns once.
fn realtime_of(session: &Session, opts: &RunOptions, clock: Clock) -> anyhow::Result<Realtime> {
    let mode = opts.realtime.unwrap_or(session.file.session.realtime);
    let permission =
        (mode != RealtimeMode::Off && clock == Clock::Realtime).then(tonus_realtime::permission);
    match (&permission, mode) {
        (Some(Err(d)), RealtimeMode::On) => {
            bail!("realtime = \"on\", but this host does not allow it: {d}")
        }
        (Some(Err(d)), _) => {
            eprintln!("warning: the loops run at normal priority: {d}");
        }
        _ => {}
    }
    Ok(Realtime {
        mode,
        summary: RealtimeSummary {
            mode: mode.name().into(),
            permitted: permission.as_ref().map(Result::is_ok),
            why_not: permission.and_then(|p| p.err()).map(|d| d.words),
            rt_throttling: tonus_realtime::throttling().to_string(),
            supervisor: tonus_realtime::outside_loop(),
        },
    })
}

struct Realtime {
    mode: RealtimeMode,
    summary: RealtimeSummary,
}

pub mod fit;
pub mod load;
mod per_role;
pub mod policy;
pub mod text;
pub mod verdict;
use policy::Backoff;

struct Incarnation {
    child: Child,
    reader: Option<JoinHandle<Vec<String>>>,
    status: Option<ExitStatus>,
    started: Instant,
}

/// One role process of an execution group.
struct RoleSlot {
    role: Role,
    current: Option<Incarnation>,
    past: Vec<Incarnation>,
    restart_at: Option<Instant>,
    backoff: Backoff,
    /// The last heartbeat seq of each member trainer.
    last_hb_seq: Vec<Option<u64>>,
    /// When any member's heartbeat last advanced.
    last_hb_change: Instant,
    /// Behaviour host: what to re-apply at the next start, per trainer.
    behaviour: Vec<BehaviourOverride>,
    /// Its process's CPU accounting when its heartbeat last advanced.
    sched_at_hb: Option<load::Sched>,
    /// Quiet but starved of the CPU (not hung): told once per stretch.
    starved_told: bool,
}

/// Trainers that share their role processes (see `[session] isolation`).
struct Group {
    /// Indexes of its trainers in the run's list.
    members: Vec<usize>,
    /// The CPU its processes share (`[session] pin`).
    cpu: Option<usize>,
    /// Its driver, controller and behaviour host.
    slots: PerRole<RoleSlot>,
    /// Its clock's period, ns.
    period_ns: u64,
    /// Its load over the current window.
    load: GroupLoad,
}

/// Where a group's load window began: its driver's heartbeat then (time,
/// cycles, each member's missed deadlines) and its processes' CPU.
#[derive(Default)]
struct GroupLoad {
    start: Option<(u64, u64, Vec<u64>, u64)>,
    told: load::Told,
    margin_told: bool,
    /// Every whole window so far: (windows, cycles, CPU ns, the heaviest's
    /// CPU per cycle, µs).
    measured: (u64, u64, u64, f64),
    /// Measured, never told (a probe of the host).
    quiet: bool,
}

impl Group {
    /// What its windows measured.
    fn cost(&self, runs: &[TrainerRun]) -> GroupCost {
        let (windows, cycles, cpu_ns, peak) = self.load.measured;
        // All its windows as one.
        let whole = load::Window {
            cycles,
            missed: 0,
            cpu_ns,
            period_ns: self.period_ns,
            length: Duration::ZERO,
        };
        GroupCost {
            trainers: self.members.iter().map(|&m| runs[m].id.clone()).collect(),
            windows,
            cycles,
            cpu_us_per_cycle: whole.cpu_us_per_cycle(),
            peak_cpu_us_per_cycle: peak,
        }
    }
}

impl RoleSlot {
    fn pid(&self) -> u32 {
        self.current
            .as_ref()
            .filter(|i| i.status.is_none())
            .map_or(0, |i| i.child.id())
    }
}

/// The recorder of a trainer: not a safety role, so not restarted (a new
/// one would start the file anew); it starts first and stops last.
struct Recorder {
    path: PathBuf,
    process: Incarnation,
    heartbeat: Subscriber<Heartbeat>,
    reported_exit: bool,
}

struct TrainerRun {
    id: String,
    recorder: Option<Recorder>,
    ns: Namespace,
    /// The pids of its driver, controller and behaviour host (0: none running).
    pids: PerRole<u32>,
    _node: tonus_ipc::Node,
    heartbeats: PerRole<Subscriber<Heartbeat>>,
    host_status: Subscriber<HostStatus>,
    driver_control: tonus_ipc::RungPublisher<DriverControl>,
    control_seq: u64,
    /// The driver whose control port this publisher has connected to (with
    /// a request that asks nothing), so that a re-enable opens nothing new.
    primed_driver: u32,
    enable_after_controller: bool,
    latched_since: Option<Instant>,
    /// The profile lets an over-speed latch be re-enabled as a watchdog's.
    reenable_overspeed: bool,
    /// This over-speed latch is in the incidents.
    overspeed_told: bool,
    last_host_status: HostStatus,
    /// The last heartbeat of each role.
    last_hb: PerRole<Heartbeat>,
    restarts: u32,
    faults: u64,
    last_fault: String,
    done: bool,
    /// Its driver exited normally (the session's end).
    driver_ended_well: bool,
    /// (driver cycles, their heartbeat's publish time in ns, loop rate in Hz).
    rate: (u64, u64, f64),
    /// Bit i: joint i is prismatic ([`TrainerStatus::prismatic_joints`]).
    prismatic_joints: u32,
    /// How its driver, controller and behaviour host loops run, as their
    /// last heartbeats said.
    realtime: PerRole<tonus_messages::RealtimeState>,
}

impl TrainerRun {
    fn send_driver(&mut self, request: DriverRequest) {
        self.control_seq += 1;
        let c = DriverControl {
            seq: self.control_seq,
            sent_mono_ns: monotonic_ns(),
            request: request as u32,
            reserved: 0,
        };
        let _ = self.driver_control.publish(&c);
    }
}

/// The command line of `role` serving `trainers` in this run, told nothing
/// role-specific yet (the controller its trace folder).
fn role_command(
    opts: &RunOptions,
    clock: Clock,
    duration_s: f64,
    role: Role,
    trainers: Vec<String>,
) -> RoleCommand {
    RoleCommand {
        role,
        session: opts.session_path.clone(),
        namespace: opts.namespace_base.clone(),
        trainers,
        clock,
        duration_s,
        trace_dir: opts.trace_dir.clone().filter(|_| role == Role::Controller),
        behaviours: Vec::new(),
        out: None,
        recorded: Vec::new(),
        hold_at_cycle: 0,
        overwrite: role == Role::Recorder && opts.overwrite,
        // The recorder is not a loop: it stays at normal priority.
        realtime: if role == Role::Recorder {
            RealtimeMode::Off
        } else {
            // run() has made it the session's when not overridden.
            opts.realtime.unwrap_or_default()
        },
    }
}

/// Starts the role process `command` describes, on `cpu` if given.
fn spawn_role(
    opts: &RunOptions,
    command: &RoleCommand,
    cpu: Option<usize>,
) -> anyhow::Result<Incarnation> {
    let role = command.role;
    let parent = std::process::id() as libc::pid_t;
    let mut cmd = Command::new(&opts.exe);
    cmd.args(command.to_args());
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if let Some(cpu) = cpu {
                // A group's roles wake each other on one core.
                tonus_ipc::clock::pin_to_cpu(cpu);
            }
            // Own process group: a terminal's Ctrl-C reaches only the supervisor,
            // which stops the roles in a safe order.
            libc::setpgid(0, 0);
            // If the supervisor dies, the role gets SIGTERM and makes its output safe.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            if libc::getppid() != parent {
                libc::_exit(70);
            }
            Ok(())
        });
    }
    let who = command.trainers.join(", ");
    let mut child = cmd
        .spawn()
        .with_context(|| format!("spawning the {role} of {who} ({})", opts.exe.display()))?;
    let stdout = child.stdout.take().context("role stdout")?;
    // Its reports: one JSON line per trainer it served.
    let reader = std::thread::spawn(move || {
        BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
            .filter(|line| line.trim_start().starts_with('{'))
            .collect()
    });
    Ok(Incarnation {
        child,
        reader: Some(reader),
        status: None,
        started: Instant::now(),
    })
}

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: kill with a pid we own and a valid signal number.
    unsafe {
        libc::kill(child.id() as libc::pid_t, sig);
    }
}

/// Waits up to `timeout` for `p` to exit; kills it after that.
fn reap(p: &mut Incarnation, timeout: Duration) {
    if wait_exit(p, timeout) != Some(true) {
        signal(&p.child, libc::SIGKILL);
        p.status = p.child.wait().ok();
    }
}

/// Waits up to `timeout` for `p` to exit: whether it did, `None` when its
/// status cannot be read.
fn wait_exit(p: &mut Incarnation, timeout: Duration) -> Option<bool> {
    let start = Instant::now();
    while p.status.is_none() {
        match p.child.try_wait() {
            Ok(Some(status)) => p.status = Some(status),
            Ok(None) if start.elapsed() < timeout => std::thread::sleep(Duration::from_millis(5)),
            Ok(None) => return Some(false),
            Err(_) => return None,
        }
    }
    Some(true)
}

/// Stops every group's roles: the drivers first (their outputs go off
/// before any controller stops commanding), then the controllers, then the
/// behaviour hosts; each role of every group is signalled at once and then
/// given its grace (`policy::stop_grace`), so a session of many groups
/// stops in the time of its slowest group, not of their sum.
fn stop_groups(groups: &mut [Group], tracing: bool) {
    for role in ROLES {
        let signalled = Instant::now();
        for group in groups.iter_mut() {
            let slot = &mut group.slots[role];
            slot.restart_at = None;
            if let Some(inc) = slot.current.as_mut().filter(|i| i.status.is_none()) {
                // A stopped (SIGSTOP) process cannot act on SIGTERM.
                signal(&inc.child, libc::SIGCONT);
                signal(&inc.child, libc::SIGTERM);
            }
        }
        // Each one's loop as the kernel counted it when it was asked.
        let at_signal: Vec<Option<load::Sched>> = groups
            .iter()
            .map(|g| load::loop_sched_of(g.slots[role].pid()))
            .collect();
        for (group, at) in groups.iter_mut().zip(at_signal) {
            let grace = policy::stop_grace(role, tracing, group.members.len());
            if let Some(inc) = group.slots[role].current.as_mut() {
                reap_stopping(inc, grace, signalled, at);
            }
        }
    }
}

/// How much longer than its grace a stopping role starved of the CPU is
/// waited for.
const STARVED_STOP_EXTRA: Duration = Duration::from_secs(10);

/// Waits for a stopping role: its grace, then on while the kernel shows its
/// loop starved of the CPU (at most [`STARVED_STOP_EXTRA`] more): a role
/// killed while it only waits for a CPU loses its report. Then kills it.
fn reap_stopping(
    p: &mut Incarnation,
    grace: Duration,
    signalled: Instant,
    at_signal: Option<load::Sched>,
) {
    let mut until = grace;
    loop {
        match wait_exit(p, until.saturating_sub(signalled.elapsed())) {
            Some(true) => return,
            Some(false) => {}
            None => break,
        }
        let waited = signalled.elapsed();
        let starved = at_signal
            .zip(load::loop_sched_of(p.child.id()))
            .is_some_and(|(at, now)| load::starved(now.since(at), waited, false));
        if !starved || waited >= grace + STARVED_STOP_EXTRA {
            break;
        }
        until = waited + Duration::from_millis(100);
    }
    reap(p, Duration::ZERO);
}

/// The report of `trainer` among a role process's lines (one per trainer
/// it served; an older role's single line names none).
fn parse<T: for<'de> Deserialize<'de>>(lines: &[String], trainer: &str, what: &str) -> Option<T> {
    let Some(line) = lines.iter().find(|l| {
        serde_json::from_str::<serde_json::Value>(l).is_ok_and(|v| {
            v.get("trainer")
                .and_then(|t| t.as_str())
                .is_none_or(|t| t == trainer || t.is_empty())
        })
    }) else {
        if let Some(first) = lines.first() {
            let shown: String = first.chars().take(200).collect();
            tracing::warn!(
                "no {what} report of {trainer} among its {} line(s); the first: {shown}",
                lines.len()
            );
        }
        return None;
    };
    match serde_json::from_str(line) {
        Ok(v) => Some(v),
        Err(e) => {
            tracing::warn!("unreadable {what} report of {trainer}: {e}");
            None
        }
    }
}

fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "ended".into(),
    }
}

/// [`describe`] of a status that may not have come.
fn exit_words(status: Option<&ExitStatus>) -> String {
    status.map_or("no exit status".into(), describe)
}

/// Is another supervisor running in this namespace base?
fn other_supervisor(host: &Namespace) -> Option<u32> {
    host.live_node_pids()
        .into_iter()
        .find(|(name, pid)| name == "supervisor" && *pid != std::process::id())
        .map(|(_, pid)| pid)
}

/// Which of a session's trainers a run starts, and how it groups them.
struct Plan {
    /// Indexes into the session's trainers, in the run's order.
    trainers: Vec<usize>,
    /// Its execution groups, as ranges of `trainers`.
    groups: Vec<core::ops::Range<usize>>,
    /// A measurement of the host ([`fit`]): nothing recorded, no station or
    /// simulated drive, its load told to nobody.
    probe: bool,
}

impl Plan {
    /// Every trainer of the session, in consecutive groups of `group_size`
    /// (1 with trainer isolation).
    fn whole(session: &Session, group_size: usize) -> Plan {
        let count = session.trainers.len();
        Plan {
            trainers: (0..count).collect(),
            groups: tonus_config::consecutive_groups(count, group_size),
            probe: false,
        }
    }

    /// The ids of the run's trainer `i`'s execution group, in order.
    fn group_of(&self, session: &Session, i: usize) -> Vec<String> {
        self.groups
            .iter()
            .find(|r| r.contains(&i))
            .map_or_else(Vec::new, |r| {
                self.trainers[r.clone()]
                    .iter()
                    .map(|&t| session.trainers[t].id.clone())
                    .collect()
            })
    }
}

/// Whether a node of this name is a session's (its supervisor or a role),
/// not a reader's.
fn of_a_session(name: &str) -> bool {
    name == "behaviour-host-control" || Role::from_name(name).is_some()
}

/// The supervisor's side of trainer `t`: its namespace (refused if in
/// use, cleaned if a crashed run left it), its ports and its recorder.
fn open_trainer(
    opts: &RunOptions,
    clock: Clock,
    duration_s: f64,
    t: &tonus_device::Trainer,
    group: &[String],
    recordings: &[(String, PathBuf)],
    leftovers: &mut Leftovers,
) -> anyhow::Result<TrainerRun> {
    let ns = Namespace::trainer(&opts.namespace_base, &t.id)?;
    leftovers.0.push(ns.clone());
    // A session's own node: a reader that waits for the trainer (the
    // Python example started beside `tonus run`, `tonus top`) is no
    // session, and was there first while the host measured its groups.
    let alive: Vec<(String, u32)> = ns
        .live_node_pids()
        .into_iter()
        .filter(|(name, _)| of_a_session(name))
        .collect();
    if !alive.is_empty() {
        let pids: Vec<String> = alive
            .iter()
            .map(|(n, p)| format!("{n} (pid {p})"))
            .collect();
        bail!(
            "trainer {} is already running in namespace {}: {}",
            t.id,
            ns.prefix(),
            pids.join(", ")
        );
    }
    let stale = ns.remove_leftovers();
    if stale > 0 {
        tracing::info!(
            trainer = t.id,
            files = stale,
            "removed shared memory of an earlier run"
        );
    }
    let node = ns.node("supervisor")?;
    let heartbeats = PerRole {
        driver: ns.subscriber(&node, topics::HEARTBEAT_DRIVER)?,
        controller: ns.subscriber(&node, topics::HEARTBEAT_CONTROLLER)?,
        behaviour_host: ns.subscriber(&node, topics::HEARTBEAT_BEHAVIOUR_HOST)?,
    };
    let host_status = ns.subscriber(&node, topics::STATUS_BEHAVIOUR_HOST)?;
    let driver_control = ns.rung_publisher(&node, topics::CONTROL_DRIVER)?;
    let recording =
        recordings
            .iter()
            .find(|(id, _)| *id == t.id)
            .map(|(_, p)| match std::env::current_dir() {
                // Absolute, so that others (a protocol saving beside it) find it.
                Ok(cwd) if p.is_relative() => cwd.join(p),
                _ => p.clone(),
            });
    let recorder = match recording {
        Some(path) => Some(Recorder {
            heartbeat: ns.subscriber(&node, topics::HEARTBEAT_RECORDER)?,
            process: spawn_role(
                opts,
                // It reads its trainer's slot of the group's samples.
                &RoleCommand {
                    out: Some(path.clone()),
                    recorded: vec![t.id.clone()],
                    ..role_command(opts, clock, duration_s, Role::Recorder, group.to_vec())
                },
                None,
            )?,
            path,
            reported_exit: false,
        }),
        None => None,
    };
    Ok(TrainerRun {
        id: t.id.clone(),
        recorder,
        ns,
        pids: PerRole::default(),
        _node: node,
        heartbeats,
        host_status,
        driver_control,
        control_seq: 0,
        primed_driver: 0,
        enable_after_controller: false,
        latched_since: None,
        reenable_overspeed: t.profile.device().reenable_after_overspeed,
        overspeed_told: false,
        last_host_status: HostStatus::default(),
        last_hb: PerRole::default(),
        restarts: 0,
        faults: 0,
        last_fault: String::new(),
        done: false,
        driver_ended_well: false,
        rate: (0, 0, 0.0),
        realtime: Default::default(),
        prismatic_joints: t
            .profile
            .limits()
            .iter()
            .enumerate()
            .filter(|(_, l)| l.kind == tonus_device::JointKind::Prismatic)
            .fold(0, |mask, (j, _)| mask | 1 << j),
    })
}

/// `tonus restart --trainer ID ROLE`: kills the role's process of the
/// trainer's group, if it runs, and starts it again now.
fn answer_restart(
    asked: &SupervisorRequest,
    groups: &mut [Group],
    runs: &mut [TrainerRun],
    session_started: Instant,
    incidents: &mut Vec<Incident>,
) -> SupervisorResponse {
    let (trainer, role) = (read_str(&asked.trainer), read_str(&asked.role));
    let mut answer = SupervisorResponse::default();
    let index = runs.iter().position(|r| r.id == trainer);
    match (
        index.and_then(|i| groups.iter_mut().find(|g| g.members.contains(&i))),
        ROLES.iter().find(|r| r.name() == role),
    ) {
        (Some(group), Some(&role)) => {
            let slot = &mut group.slots[role];
            if let Some(inc) = slot.current.as_mut()
                && inc.status.is_none()
            {
                signal(&inc.child, libc::SIGKILL);
                reap(inc, Duration::from_millis(500));
            }
            slot.restart_at = Some(Instant::now());
            let others: Vec<String> = group
                .members
                .iter()
                .map(|&m| runs[m].id.clone())
                .filter(|id| *id != trainer)
                .collect();
            for &m in &group.members {
                runs[m].done = false;
            }
            answer.ok = 1;
            let shared = if others.is_empty() {
                String::new()
            } else {
                format!(" (its group's process: also {})", others.join(", "))
            };
            write_str(
                &mut answer.message,
                &format!("restarting the {role} of {trainer}{shared}"),
            );
            incidents.push(Incident::new(
                Seen::now(session_started),
                &trainer,
                role.name(),
                "restart requested",
                "restarting",
            ));
        }
        (None, _) => write_str(
            &mut answer.message,
            &format!("no trainer {trainer:?} in this session"),
        ),
        (_, None) => {
            let roles: Vec<&str> = ROLES.iter().map(|r| r.name()).collect();
            write_str(
                &mut answer.message,
                &format!(
                    "no role {role:?} to restart; the roles are {}",
                    roles.join(", ")
                ),
            )
        }
    }
    answer
}

/// The last report of each role of each trainer (by trainer), with every
/// process the run started in `processes`, and a driver that did not end
/// well in `failed`.
fn take_reports(
    groups: &mut [Group],
    runs: &[TrainerRun],
    failed: &mut Vec<String>,
    processes: &mut Vec<ProcessInfo>,
) -> Vec<PerRole<Vec<String>>> {
    let mut reports: Vec<PerRole<Vec<String>>> = vec![PerRole::default(); runs.len()];
    for group in groups.iter_mut() {
        for (r, slot) in group.slots.iter_mut() {
            let mut incarnations: Vec<Incarnation> = std::mem::take(&mut slot.past);
            incarnations.extend(slot.current.take());
            let count = incarnations.len();
            for (n, mut inc) in incarnations.into_iter().enumerate() {
                let lines = inc
                    .reader
                    .take()
                    .and_then(|h| h.join().ok())
                    .unwrap_or_default();
                let code = inc.status.and_then(|s| s.code());
                if n + 1 == count && lines.is_empty() {
                    let ids: Vec<&str> =
                        group.members.iter().map(|&m| runs[m].id.as_str()).collect();
                    tracing::warn!(
                        "the {} of {} left no report ({})",
                        slot.role,
                        ids.join(", "),
                        exit_words(inc.status.as_ref())
                    );
                }
                for &m in &group.members {
                    if n + 1 == count {
                        reports[m][r] = lines.clone();
                    }
                    processes.push(ProcessInfo {
                        trainer: runs[m].id.clone(),
                        role: slot.role.to_string(),
                        pid: inc.child.id(),
                        exit_code: code,
                    });
                }
                if n + 1 == count && code != Some(0) && slot.role == Role::Driver {
                    let ids: Vec<&str> =
                        group.members.iter().map(|&m| runs[m].id.as_str()).collect();
                    failed.push(format!(
                        "driver of {} ({})",
                        ids.join(", "),
                        exit_words(inc.status.as_ref())
                    ));
                }
            }
        }
    }
    reports
}

/// What trainer `run` did, from its roles' last reports (`lines`) and its
/// recorder's: a device fault named in its incident, a group's device
/// fault left to the trainers whose device it was.
fn trainer_summary(
    run: &mut TrainerRun,
    lines: &PerRole<Vec<String>>,
    incidents: &mut Vec<Incident>,
    failed: &mut Vec<String>,
    processes: &mut Vec<ProcessInfo>,
) -> TrainerSummary {
    let mut summary = TrainerSummary {
        id: run.id.clone(),
        namespace: run.ns.prefix().to_string(),
        driver: None,
        controller: None,
        behaviour_host: None,
        restarts: run.restarts,
        recorder: None,
    };
    if let Some(mut r) = run.recorder.take() {
        let lines = r
            .process
            .reader
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        let code = r.process.status.and_then(|s| s.code());
        if code != Some(0) {
            failed.push(format!(
                "recorder of {} ({})",
                run.id,
                exit_words(r.process.status.as_ref())
            ));
        }
        processes.push(ProcessInfo {
            trainer: run.id.clone(),
            role: "recorder".into(),
            pid: r.process.child.id(),
            exit_code: code,
        });
        summary.recorder = parse(&lines, &run.id, "recorder");
    }
    summary.driver = parse::<DriverReport>(&lines.driver, &run.id, "driver");
    if let Some(f) = summary
        .driver
        .as_ref()
        .and_then(|d| d.device_fault.as_ref())
        && let Some(i) = incidents.iter_mut().find(|i| {
            i.trainer == run.id && i.role == "driver" && i.what.ends_with(DEVICE_FAULT_EXIT)
        })
    {
        i.what = format!("device fault in cycle {}: {}", f.cycle, f.what);
    }
    // A group's driver exits so when any of its devices faulted: the
    // incident belongs to the trainers whose device it was.
    if summary
        .driver
        .as_ref()
        .is_some_and(|d| d.device_fault.is_none())
    {
        incidents.retain(|i| {
            !(i.trainer == run.id && i.role == "driver" && i.what.ends_with(DEVICE_FAULT_EXIT))
        });
    }
    summary.controller = parse(&lines.controller, &run.id, "controller");
    summary.behaviour_host = parse(&lines.behaviour_host, &run.id, "behaviour host");
    summary
}

/// The run's execution groups (`plan`), each on its CPU when the session
/// pins them, none of their processes started.
fn groups_of(session: &Session, plan: &Plan, clock: Clock) -> Vec<Group> {
    let cpus = if session.file.session.pin(session.trainers.len(), clock) {
        allowed_cpus()
    } else {
        Vec::new()
    };
    // Sessions side by side start their groups on different CPUs.
    let first_cpu = std::process::id() as usize;
    plan.groups
        .iter()
        .enumerate()
        .map(|(g, range)| Group {
            cpu: (!cpus.is_empty()).then(|| cpus[(first_cpu + g) % cpus.len()]),
            slots: PerRole::from_fn(|role| RoleSlot {
                role,
                current: None,
                past: Vec::new(),
                restart_at: None,
                backoff: Backoff::default(),
                last_hb_seq: vec![None; range.len()],
                last_hb_change: Instant::now(),
                behaviour: Vec::new(),
                sched_at_hb: None,
                starved_told: false,
            }),
            period_ns: session.trainers[plan.trainers[range.start]]
                .profile
                .device()
                .period_ns(),
            load: GroupLoad {
                quiet: plan.probe,
                ..GroupLoad::default()
            },
            members: range.clone().collect(),
        })
        .collect()
}

/// Starts every group's roles: controller and behaviour host first, the
/// driver waits for them. A role that does not start stops everything.
fn start_groups(
    opts: &RunOptions,
    clock: Clock,
    duration_s: f64,
    groups: &mut [Group],
    runs: &mut [TrainerRun],
) -> anyhow::Result<()> {
    for g in 0..groups.len() {
        // Controller and behaviour host first; the driver waits for them to be ready.
        for role in [Role::Controller, Role::BehaviourHost, Role::Driver] {
            let first = RoleCommand {
                hold_at_cycle: if role == Role::BehaviourHost {
                    opts.hold_at_cycle
                } else {
                    0
                },
                ..command_of(opts, clock, duration_s, &groups[g], runs, role)
            };
            match spawn_role(opts, &first, groups[g].cpu) {
                Ok(p) => groups[g].slots[role].current = Some(p),
                Err(e) => {
                    stop_groups(groups, opts.trace_dir.is_some());
                    for run in runs.iter_mut() {
                        stop_recorder(run);
                    }
                    return Err(e);
                }
            }
        }
        note_pids(&groups[g], runs);
    }
    Ok(())
}

/// What refuses a run before anything starts: a recording that would
/// replace a file it did not write, a duration that is no positive number,
/// too many trainers. Returns the run's duration, s.
fn refusals(session: &Session, opts: &RunOptions, stamp: &str) -> anyhow::Result<f64> {
    let problems = session.recording_problems(opts.record.as_deref(), opts.overwrite, stamp);
    if !problems.is_empty() {
        let list: Vec<String> = problems
            .iter()
            .map(|(id, p)| format!("the recording of {id}: {p}"))
            .collect();
        bail!("{}", list.join("; "));
    }
    let duration_s = opts.duration_s.unwrap_or_else(|| session.duration_s());
    if !(duration_s.is_finite() && duration_s > 0.0) {
        bail!("the duration must be a positive number of seconds (got {duration_s})");
    }
    if session.trainers.len() > MAX_TRAINERS {
        bail!(
            "a session runs at most {MAX_TRAINERS} trainers (this one lists {})",
            session.trainers.len()
        );
    }
    Ok(duration_s)
}

/// The simulated drives a session asks for, and its instructor's station
/// (outside every loop's path), whose index among them is returned.
fn start_drives_and_station(
    session: &Session,
    opts: &RunOptions,
    clock: Clock,
) -> anyhow::Result<(SimulatedDrives, Option<usize>)> {
    let mut drives = SimulatedDrives(Vec::new());
    for t in &session.trainers {
        if let Ok(tonus_device::Backend {
            simulated_drive: Some(kind),
            ..
        }) = t.profile.backend(&session.source, &t.backend_path())
        {
            drives
                .0
                .push(start_simulated_drive(opts, clock, &t.id, &kind)?);
        }
    }
    let station = match session.file.session.serve.as_ref() {
        Some(addr) => {
            drives.0.push(start_station(opts, session, addr)?);
            Some(drives.0.len() - 1)
        }
        None => None,
    };
    Ok((drives, station))
}

/// The supervisor's ports in the host's namespace.
struct HostPorts {
    /// Every trainer's status, five times a second.
    status: Publisher<SessionStatus>,
    /// `tonus restart`.
    restart: Server<SupervisorRequest, SupervisorResponse>,
}

/// The session's status before anything is heard.
fn session_status(session: &Session, clock: Clock, count: usize) -> SessionStatus {
    let mut status = SessionStatus {
        pid: std::process::id(),
        count: count as u32,
        lockstep: u32::from(matches!(clock, Clock::Lockstep)),
        ..SessionStatus::default()
    };
    write_str(&mut status.session, &session.file.session.name);
    let file = std::fs::canonicalize(session.source.path())
        .unwrap_or_else(|_| session.source.path().to_path_buf())
        .display()
        .to_string();
    if file.len() < status.session_file.len() {
        write_str(&mut status.session_file, &file);
    }
    status
}

/// Watches the groups until every trainer is done or a signal stops the
/// run, answering `tonus restart` and publishing the status. Returns how
/// the run ended and its incidents; an error (a role that cannot be
/// restarted) ends it at once.
fn supervise(
    opts: &RunOptions,
    clock: Clock,
    duration_s: f64,
    groups: &mut [Group],
    runs: &mut [TrainerRun],
    ports: &HostPorts,
    mut status: SessionStatus,
) -> anyhow::Result<(String, Vec<Incident>)> {
    let session_started = Instant::now();
    let mut incidents: Vec<Incident> = Vec::new();
    let mut last_status = Instant::now() - Duration::from_secs(1);
    loop {
        if signals::stop_requested() {
            let ended = format!("stopped by signal {}", signals::last_signal());
            return Ok((ended, incidents));
        }
        let now = Instant::now();
        for group in groups.iter_mut() {
            watch(
                group,
                runs,
                opts,
                clock,
                duration_s,
                session_started,
                &mut incidents,
            )?;
        }
        while let Ok(Some(req)) = ports.restart.receive() {
            let answer =
                answer_restart(req.payload(), groups, runs, session_started, &mut incidents);
            let _ = respond(&req, answer);
        }
        if now.duration_since(last_status) >= Duration::from_millis(200) {
            for (i, run) in runs.iter_mut().enumerate() {
                status.trainers[i] = trainer_status(run);
            }
            status.seq += 1;
            let _ = ports.status.publish(&status);
            last_status = now;
        }
        if runs.iter().all(|r| r.done) {
            return Ok(("session complete".into(), incidents));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// What trainer `summary` did not do as asked: its driver's problems, or,
/// beside trainers that ran, that it did not run (its driver never
/// reported: its device did not open).
fn trainer_problems(session: &Session, summary: &TrainerSummary) -> Vec<String> {
    let Some(d) = &summary.driver else {
        return vec![format!(
            "{}: its driver left no report, so the trainer did not run (its error is above)",
            summary.id
        )];
    };
    match session.trainers.iter().find(|t| t.id == summary.id) {
        Some(t) => verdict::driver_problems(&summary.id, d, &t.profile.limits()),
        None => Vec::new(),
    }
}

/// The trainers whose device faulted, if any did.
fn device_faults(trainers: &[TrainerSummary]) -> Option<String> {
    let faulted: Vec<&str> = trainers
        .iter()
        .filter(|t| t.driver.as_ref().is_some_and(|d| d.device_fault.is_some()))
        .map(|t| t.id.as_str())
        .collect();
    (!faulted.is_empty()).then(|| faulted.join(", "))
}

/// The worst of the drivers' latency figures, each on its own.
fn worst_latency(drivers: &[&DriverReport]) -> LatencyUs {
    let worst =
        |f: fn(&LatencyUs) -> f64| drivers.iter().map(|d| f(&d.latency_us)).fold(0.0, f64::max);
    LatencyUs {
        p50: worst(|l| l.p50),
        p99: worst(|l| l.p99),
        p999: worst(|l| l.p999),
        max: worst(|l| l.max),
    }
}

/// The RMS of the trainers' torque RMSEs (their first joint's), N·m; 0
/// when no controller reported one.
fn rms_of_rmse(trainers: &[TrainerSummary]) -> f64 {
    let rmse: Vec<f64> = trainers
        .iter()
        .filter_map(|t| {
            t.controller
                .as_ref()
                .and_then(|c| c.rmse_nm.first().copied())
        })
        .collect();
    if rmse.is_empty() {
        0.0
    } else {
        (rmse.iter().map(|r| r * r).sum::<f64>() / rmse.len() as f64).sqrt()
    }
}

/// The host's namespace for this run's supervisor, its node and ports;
/// refused while another supervisor runs in it.
fn claim_host(
    opts: &RunOptions,
    leftovers: &mut Leftovers,
) -> anyhow::Result<(Namespace, tonus_ipc::Node, HostPorts)> {
    let host = Namespace::host(&opts.namespace_base)?;
    leftovers.0.push(host.clone());
    host.remove_dead_nodes();
    if let Some(pid) = other_supervisor(&host) {
        bail!(
            "another session is running in namespace {} (supervisor pid {pid}); stop it or use another --namespace",
            opts.namespace_base
        );
    }
    let host_node = host.node("supervisor")?;
    if let Some(pid) = other_supervisor(&host) {
        bail!(
            "another session started in namespace {} at the same time (pid {pid})",
            opts.namespace_base
        );
    }
    let ports = HostPorts {
        status: host.publisher(&host_node, topics::SESSION_STATUS)?,
        restart: host.server(&host_node, topics::CONTROL_SUPERVISOR)?,
    };
    Ok((host, host_node, ports))
}

/// Runs a loaded session to its end (or Ctrl-C) and returns what it did.
/// A session whose groups the host sizes ([`fit`]) measures them first.
pub fn run(session: &Session, opts: &RunOptions) -> anyhow::Result<Summary> {
    let clock = opts.clock.unwrap_or(session.file.session.clock);
    let realtime = realtime_of(session, opts, clock)?;
    let opts = &RunOptions {
        realtime: Some(realtime.mode),
        overwrite: opts.overwrite || session.file.session.record_overwrite,
        ..opts.clone()
    };
    // Refused before anything starts.
    let stamp = time_stamp();
    let duration_s = refusals(session, opts, &stamp)?;
    let count = session.trainers.len();
    let sizing = size_groups(session, opts, clock, &realtime)?;
    let plan = Plan::whole(
        session,
        sizing.as_ref().map_or_else(
            || session.file.session.group_size_of(count),
            |s| s.group_size,
        ),
    );
    let told = sizing
        .as_ref()
        .and_then(|s| unfit(s, &session.trainers[0].id));
    let mut summary = run_plan(session, opts, clock, duration_s, &realtime, &plan, &stamp)?;
    summary.incidents.splice(0..0, told);
    summary.sizing = sizing;
    Ok(summary)
}

/// A session that does not fit its host, as an incident of its start
/// (told before it).
fn unfit(sizing: &fit::Sizing, trainer: &str) -> Option<Incident> {
    let short = sizing.short.as_ref()?;
    let start = Seen {
        at_s: 0.0,
        at_mono_ns: monotonic_ns(),
    };
    Some(
        Incident::new(
            start,
            trainer,
            "supervisor",
            format!("the session does not fit this host: {short}"),
            format!(
                "running on, every output under its watchdog; {}",
                sizing.describe()
            ),
        )
        .of_load(),
    )
}

/// How long the host's groups are measured ([`size_groups`]): a whole load
/// window of both once their loops run.
const PROBE_S: f64 = 2.5;

/// The group size of a session whose groups the host sizes
/// (`[session] isolation = "group"` without `group_size`, in real time, of
/// simulated trainers): its first trainer alone and the next (up to a
/// default group) as one group run side by side for [`PROBE_S`] in a
/// namespace of their own, and what their processes used per cycle gives
/// the size that keeps a margin ([`fit::Sizing`]). None: not the host's to
/// size. A session that does not fit is told here, before it starts.
fn size_groups(
    session: &Session,
    opts: &RunOptions,
    clock: Clock,
    realtime: &Realtime,
) -> anyhow::Result<Option<fit::Sizing>> {
    let count = session.trainers.len();
    if clock != Clock::Realtime || count < 2 || !session.file.session.sized_by_host(count) {
        return Ok(None);
    }
    let probed = count.min(tonus_config::DEFAULT_GROUP_SIZE + 1);
    // Drives are not run twice: a session with one is sized as written.
    let simulated = |t: &tonus_device::Trainer| {
        t.profile
            .backend(&session.source, &t.backend_path())
            .is_ok_and(|b| b.bus.is_none())
    };
    if !session.trainers[..probed].iter().all(simulated) {
        return Ok(None);
    }
    let base = &opts.namespace_base;
    // Checked before it is cut (letters, digits, '_' and '-': one byte each).
    tonus_ipc::check_base(base)?;
    let probe_opts = RunOptions {
        namespace_base: format!(
            "{}-fit",
            &base[..base.len().min(tonus_ipc::MAX_BASE_LEN - 4)]
        ),
        duration_s: Some(PROBE_S),
        record: None,
        trace_dir: None,
        hold_at_cycle: 0,
        ..opts.clone()
    };
    let plan = Plan {
        trainers: (0..probed).collect(),
        groups: vec![0..1, 1..probed],
        probe: true,
    };
    eprintln!(
        "sizing the groups: {probed} trainers measured for {PROBE_S} s (set [session] group_size to choose it yourself)"
    );
    let measured = run_plan(
        session,
        &probe_opts,
        clock,
        PROBE_S,
        realtime,
        &plan,
        &time_stamp(),
    )
    .context(
        "measuring the host to size the session's groups (set [session] group_size to skip it)",
    )?;
    if signals::stop_requested() {
        bail!(
            "stopped by signal {} before the session started",
            signals::last_signal()
        );
    }
    let [alone, group] = &measured.groups[..] else {
        bail!("measuring the host to size the session's groups: not two groups measured");
    };
    if alone.windows == 0 || group.windows == 0 {
        eprintln!(
            "warning: the session's groups keep the default size ({}): measuring the host, their loops did not run a whole second in {PROBE_S} s",
            session.file.session.group_size_of(count)
        );
        return Ok(None);
    }
    let period_us = session.trainers[0].profile.device().period_ns() as f64 / 1000.0;
    let cost = fit::Cost::from_probe(
        alone.cpu_us_per_cycle,
        group.cpu_us_per_cycle,
        group.trainers.len(),
    );
    let pinned = session.file.session.pin(count, clock);
    let sizing = fit::Sizing {
        measured_on: alone
            .trainers
            .iter()
            .chain(&group.trainers)
            .cloned()
            .collect(),
        alone_us_per_cycle: alone.cpu_us_per_cycle,
        group_us_per_cycle: group.cpu_us_per_cycle,
        ..fit::Sizing::choose(
            cost,
            period_us,
            count,
            tonus_config::DEFAULT_GROUP_SIZE,
            allowed_cpus().len(),
            pinned,
        )
    };
    if let Some(short) = &sizing.short {
        tracing::warn!(
            "the session does not fit this host: {short}; {}",
            sizing.describe()
        );
    }
    Ok(Some(sizing))
}

/// The supervisor's side of every trainer of `plan` ([`open_trainer`]):
/// a namespace in use is refused, one a crashed run left behind cleaned; a
/// refusal stops the recorders already started.
fn open_trainers(
    session: &Session,
    plan: &Plan,
    opts: &RunOptions,
    clock: Clock,
    duration_s: f64,
    recordings: &[(String, PathBuf)],
    leftovers: &mut Leftovers,
) -> anyhow::Result<Vec<TrainerRun>> {
    let mut runs = Vec::new();
    for (i, &t) in plan.trainers.iter().enumerate() {
        let (t, group) = (&session.trainers[t], plan.group_of(session, i));
        match open_trainer(opts, clock, duration_s, t, &group, recordings, leftovers) {
            Ok(run) => runs.push(run),
            Err(e) => {
                runs.iter_mut().for_each(stop_recorder);
                return Err(e);
            }
        }
    }
    Ok(runs)
}

/// Runs `plan` of a session to its end (or Ctrl-C).
#[allow(clippy::too_many_arguments)]
fn run_plan(
    session: &Session,
    opts: &RunOptions,
    clock: Clock,
    duration_s: f64,
    realtime: &Realtime,
    plan: &Plan,
    stamp: &str,
) -> anyhow::Result<Summary> {
    let recordings = if plan.probe {
        Vec::new()
    } else {
        session.recordings(opts.record.as_deref(), stamp)
    };
    // Whatever happens from here on, an error return included, the run's
    // namespaces leave nothing in /dev/shm once its ports are gone (a
    // namespace in which anything still lives is never touched). Declared
    // before every node, so it drops after them.
    let mut leftovers = Leftovers(Vec::new());
    // One session per namespace base: refuse a second supervisor.
    let (host, host_node, ports) = claim_host(opts, &mut leftovers)?;

    // The simulated drives and the station the session asks for: up before
    // any driver opens its bus, stopped after every role (and on any error
    // return).
    let (mut drives, station) = if plan.probe {
        (SimulatedDrives(Vec::new()), None)
    } else {
        start_drives_and_station(session, opts, clock)?
    };

    let mut runs = open_trainers(
        session,
        plan,
        opts,
        clock,
        duration_s,
        &recordings,
        &mut leftovers,
    )?;
    let mut groups = groups_of(session, plan, clock);
    // Recorders first, and ready before anything they record exists.
    if let Err(e) = runs.iter_mut().try_for_each(wait_for_recorder) {
        runs.iter_mut().for_each(stop_recorder);
        return Err(e);
    }
    start_groups(opts, clock, duration_s, &mut groups, &mut runs)?;
    let status = session_status(session, clock, runs.len());
    let supervised = supervise(
        opts,
        clock,
        duration_s,
        &mut groups,
        &mut runs,
        &ports,
        status,
    );
    stop_groups(&mut groups, opts.trace_dir.is_some());
    for run in runs.iter_mut() {
        stop_recorder(run);
    }
    let (mut ended, mut incidents) = supervised?;
    // The station the session asked for stops with the session, not before.
    let mut problems: Vec<String> = station
        .and_then(|i| drives.0[i].try_wait().ok().flatten())
        .map(|status| {
            format!(
                "the station ([session] serve) stopped during the run ({}; its message is above)",
                exit_words(Some(&status))
            )
        })
        .into_iter()
        .collect();
    drop(drives);
    // Every role process's reports, by trainer.
    let mut failed = Vec::new();
    let mut processes = Vec::new();
    let reports = take_reports(&mut groups, &runs, &mut failed, &mut processes);
    let costs: Vec<GroupCost> = groups.iter().map(|g| g.cost(&runs)).collect();
    let mut trainers = Vec::new();
    let mut shm_files_removed = 0;
    for (mut run, lines) in runs.into_iter().zip(reports) {
        let mut summary = trainer_summary(
            &mut run,
            &lines,
            &mut incidents,
            &mut failed,
            &mut processes,
        );
        // Our own ports and node first: the namespace is cleaned once nothing lives in it.
        let ns = run.ns.clone();
        drop(run);
        shm_files_removed += ns.remove_leftovers();
        account_for_unrecorded(&mut summary);
        problems.extend(trainer_problems(session, &summary));
        trainers.push(summary);
    }
    drop(ports);
    drop(host_node);
    shm_files_removed += host.remove_leftovers();
    // Cleaned, and counted: the guard has nothing left to do.
    leftovers.0.clear();
    if let Some(faulted) = device_faults(&trainers) {
        ended = format!("stopped on a device fault ({faulted})");
    }
    let drivers: Vec<&DriverReport> = trainers.iter().filter_map(|t| t.driver.as_ref()).collect();
    let (cycles, missed_deadlines) = (
        drivers.iter().map(|d| d.cycles).sum(),
        drivers.iter().map(|d| d.missed_deadlines).sum(),
    );
    let (latency_us, no_driver) = (worst_latency(&drivers), drivers.is_empty());
    let rmse_nm = rms_of_rmse(&trainers);
    let summary = Summary {
        session: session.file.session.name.clone(),
        clock: match clock {
            Clock::Realtime => "realtime".into(),
            Clock::Lockstep => "lockstep".into(),
        },
        duration_s,
        cycles,
        missed_deadlines,
        latency_us,
        rmse_nm,
        processes,
        realtime: realtime.summary.clone(),
        trainers,
        incidents,
        ended,
        shm_files_removed,
        groups: costs,
        problems,
        sizing: None,
    };
    if no_driver {
        bail!(
            "{}; no driver report; roles that failed: {}",
            summary.ended,
            failed.join(", ")
        );
    }
    Ok(summary)
}

/// A recorder counts the gaps between the messages it received; what it
/// never received at all (it was stalled until the roles had gone) it cannot
/// count. The roles' own reports say how many there were: every message a
/// role published is recorded or counted as missing.
fn account_for_unrecorded(summary: &mut TrainerSummary) {
    let Some(rec) = summary.recorder.as_mut() else {
        return;
    };
    let published = [
        ("/state", summary.driver.as_ref().map(|d| d.cycles)),
        ("/command", summary.controller.as_ref().map(|c| c.cycles)),
        (
            "/reference",
            summary.behaviour_host.as_ref().map(|h| h.steps),
        ),
    ];
    for (topic, count) in published {
        if let Some(count) = count {
            let seen = rec.messages.get(topic).copied().unwrap_or(0);
            let gaps = rec.gaps.entry(topic.to_string()).or_insert(0);
            *gaps = (*gaps).max(count.saturating_sub(seen));
        }
    }
}

/// Processes the session runs beside its roles, outside every loop's path:
/// The simulated drives ([`SimDriveCommand`]) of the trainers whose session asks for a simulated
/// drive (`[trainer.backend] simulated_drive = true`: the hardware, to the
/// session, so never restarted), and the station (`[session] serve`);
/// stopped on drop.
struct SimulatedDrives(Vec<Child>);

impl Drop for SimulatedDrives {
    fn drop(&mut self) {
        for child in &mut self.0 {
            signal(child, libc::SIGCONT);
            signal(child, libc::SIGTERM);
        }
        for child in &mut self.0 {
            let started = Instant::now();
            while matches!(child.try_wait(), Ok(None)) {
                if started.elapsed() > Duration::from_secs(2) {
                    signal(child, libc::SIGKILL);
                    let _ = child.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
}

/// Starts the session's station ([`StationCommand`]) and waits until it is up (its
/// first line comes once it listens, its Zenoh session open); its lines (the
/// address and the token) go to the session's stderr, so a `--json` summary
/// stays one object. A station that does not come up stops the run.
fn start_station(opts: &RunOptions, session: &Session, addr: &str) -> anyhow::Result<Child> {
    let s = &session.file.session;
    let station = StationCommand {
        namespace: opts.namespace_base.clone(),
        listen: addr.to_string(),
        token_file: s
            .serve_token_file
            .as_ref()
            .map(|f| session.source.resolve(f)),
        zenoh_listen: s.zenoh_listen.clone(),
        zenoh_connect: s.zenoh_connect.clone(),
        zenoh_config: s.zenoh_config.as_ref().map(|f| session.source.resolve(f)),
        host: s.zenoh_host.clone(),
        zenoh_rate_hz: s.zenoh_rate_hz.map(|r| r.get()),
    };
    let mut cmd = Command::new(&opts.exe);
    cmd.args(station.to_args());
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::setpgid(0, 0);
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let mut child = cmd.spawn().context("starting the station")?;
    let out = child.stdout.take();
    let (tx, rx) = std::sync::mpsc::channel();
    // Its lines to our stderr, for as long as it runs.
    std::thread::spawn(move || {
        let Some(out) = out else { return };
        let mut up = Some(tx);
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            eprintln!("{line}");
            if let Some(tx) = up.take() {
                let _ = tx.send(());
            }
        }
    });
    match rx.recv_timeout(STATION_START) {
        Ok(()) => Ok(child),
        Err(e) => {
            let gone = e == std::sync::mpsc::RecvTimeoutError::Disconnected;
            signal(&child, libc::SIGKILL);
            let status = child.wait().ok();
            bail!(
                "the station ([session] serve = {addr:?}) did not start: {}",
                match (gone, status.and_then(|s| s.code())) {
                    (true, Some(c)) => format!("it exited with code {c} (its message is above)"),
                    (true, None) => "it exited".to_string(),
                    (false, _) => format!("not up within {} s", STATION_START.as_secs()),
                }
            )
        }
    }
}

/// How long a station may take to come up (its Zenoh session included).
const STATION_START: Duration = Duration::from_secs(20);

/// Starts trainer `id`'s simulated drive and waits until it is on its bus.
fn start_simulated_drive(
    opts: &RunOptions,
    clock: Clock,
    id: &str,
    kind: &str,
) -> anyhow::Result<Child> {
    let drive = SimDriveCommand {
        kind: kind.to_string(),
        namespace: opts.namespace_base.clone(),
        session: opts.session_path.clone(),
        trainer: id.to_string(),
        lockstep: clock == Clock::Lockstep,
        realtime: opts.realtime.unwrap_or_default(),
    };
    let mut cmd = Command::new(&opts.exe);
    cmd.args(drive.to_args());
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::setpgid(0, 0);
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting the simulated drive of {id}"))?;
    // It prints one line once it is on its bus, at its real-time setting.
    let out = child.stdout.take();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        if let Some(out) = out {
            let _ = std::io::BufRead::read_line(&mut std::io::BufReader::new(out), &mut line);
        }
        let _ = tx.send(line);
    });
    match rx.recv_timeout(Duration::from_secs(10)) {
        Ok(line) if line.starts_with("ready") => Ok(child),
        other => {
            signal(&child, libc::SIGKILL);
            let _ = child.wait();
            bail!(
                "the simulated drive of {id} did not start ({})",
                match other {
                    Ok(l) if l.is_empty() => "it exited".to_string(),
                    Ok(l) => l.trim().to_string(),
                    Err(_) => "not on its bus within 10 s".to_string(),
                }
            )
        }
    }
}

/// The incident of a driver that stopped on a device fault, until its
/// report (read at the end) says which cycle and what.
const DEVICE_FAULT_EXIT: &str = "stopped on a device fault (an impossible state)";

/// The namespaces of a run, cleaned of what they left in /dev/shm on drop.
struct Leftovers(Vec<Namespace>);

impl Drop for Leftovers {
    fn drop(&mut self) {
        for ns in &self.0 {
            ns.remove_leftovers();
        }
    }
}

/// How long a recorder may take to start, and to finish its file.
const RECORDER_START: Duration = Duration::from_secs(10);
const RECORDER_FINISH: Duration = Duration::from_secs(30);

/// Waits until the trainer's recorder (if any) is subscribed and says ready.
fn wait_for_recorder(run: &mut TrainerRun) -> anyhow::Result<()> {
    let Some(r) = run.recorder.as_mut() else {
        return Ok(());
    };
    let started = Instant::now();
    loop {
        if let Ok(Some(h)) = r.heartbeat.latest()
            && h.flags & Heartbeat::FLAG_READY != 0
        {
            return Ok(());
        }
        if let Ok(Some(status)) = r.process.child.try_wait() {
            r.process.status = Some(status);
            bail!(
                "the recorder of {} {} before it was ready (writing {})",
                run.id,
                describe(&status),
                r.path.display()
            );
        }
        if started.elapsed() > RECORDER_START {
            bail!(
                "the recorder of {} was not ready within {RECORDER_START:?}",
                run.id
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Stops the recorder after everything it records has stopped, and lets it
/// finish the file.
fn stop_recorder(run: &mut TrainerRun) {
    if let Some(r) = run.recorder.as_mut()
        && r.process.status.is_none()
    {
        // A stopped (SIGSTOP) recorder cannot act on SIGTERM.
        signal(&r.process.child, libc::SIGCONT);
        signal(&r.process.child, libc::SIGTERM);
        reap(&mut r.process, RECORDER_FINISH);
    }
}

/// The command line of `role` of `group`: its trainers; the driver is told
/// which are recorded (in lockstep it keeps their recorders up); the
/// behaviour host what to re-apply.
fn command_of(
    opts: &RunOptions,
    clock: Clock,
    duration_s: f64,
    group: &Group,
    runs: &[TrainerRun],
    role: Role,
) -> RoleCommand {
    let slot = &group.slots[role];
    let trainers = group.members.iter().map(|&m| runs[m].id.clone()).collect();
    RoleCommand {
        behaviours: slot.behaviour.clone(),
        recorded: if role == Role::Driver {
            group
                .members
                .iter()
                .filter(|&&m| runs[m].recorder.is_some())
                .map(|&m| runs[m].id.clone())
                .collect()
        } else {
            Vec::new()
        },
        ..role_command(opts, clock, duration_s, role, trainers)
    }
}

/// The CPUs this process may run on.
fn allowed_cpus() -> Vec<usize> {
    // SAFETY: sched_getaffinity fills the set we own.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    let rc =
        unsafe { libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: reading a bit of the set we own.
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

/// Tells every member of `group` the pids of its role processes.
fn note_pids(group: &Group, runs: &mut [TrainerRun]) {
    let pids = group.slots.map(RoleSlot::pid);
    for &m in &group.members {
        runs[m].pids = pids;
    }
}

/// One pass of the policies over one execution group.
fn watch(
    group: &mut Group,
    runs: &mut [TrainerRun],
    opts: &RunOptions,
    clock: Clock,
    duration_s: f64,
    session_started: Instant,
    incidents: &mut Vec<Incident>,
) -> anyhow::Result<()> {
    let now = Instant::now();
    note_pids(group, runs);
    for (n, &m) in group.members.iter().enumerate() {
        let run = &mut runs[m];
        hear(&mut group.slots, n, run, now);
        recorder_exit(run, session_started, incidents);
        reenable(group, run, now, session_started, incidents);
    }
    if clock == Clock::Realtime {
        judge_load(group, runs, session_started, incidents);
    }
    for role in ROLES {
        // When it is seen: what is done about it (removing the dead
        // process's nodes) takes tens of ms on a loaded machine.
        let seen = Seen::now(session_started);
        if let Some((what, exit_code)) = failure(group, runs, role, now, session_started, incidents)
        {
            act_on_failure(group, runs, role, what, exit_code, now, seen, incidents);
        }
        // Due restarts.
        if let Some(when) = group.slots[role].restart_at
            && now >= when
        {
            group.slots[role].restart_at = None;
            // What the process it replaces left (a role's node cleans no
            // dead node itself: `Namespace::role_node`).
            for &m in &group.members {
                runs[m].ns.remove_dead_nodes();
            }
            let command = command_of(opts, clock, duration_s, group, runs, role);
            let inc = spawn_role(opts, &command, group.cpu)?;
            let slot = &mut group.slots[role];
            // Not heard since its start until its own heartbeat comes: the
            // start-up grace, not the 500 ms of a running role (a restarted
            // host slow to start beside a build was killed as hung at 506 ms).
            slot.last_hb_change = inc.started;
            slot.sched_at_hb = None;
            if let Some(old) = slot.current.replace(inc) {
                slot.past.push(old);
            }
            for &m in &group.members {
                runs[m].restarts += 1;
                if role == Role::Driver {
                    runs[m].done = false;
                    runs[m].driver_ended_well = false;
                }
            }
            note_pids(group, runs);
        }
    }
    // A role that has lived well past its last restart has earned a fresh backoff.
    for (_, slot) in group.slots.iter_mut() {
        if let Some(c) = slot.current.as_ref().filter(|c| c.status.is_none()) {
            slot.backoff.running_for(now.duration_since(c.started));
        }
    }
    Ok(())
}

/// " (the group of 16, t0 to t15)", or nothing for a trainer alone.
fn group_words(group: &Group, runs: &[TrainerRun]) -> String {
    match group.members.as_slice() {
        [a, .., b] => format!(
            " (the group of {}, {} to {})",
            group.members.len(),
            runs[*a].id,
            runs[*b].id
        ),
        _ => String::new(),
    }
}

/// A group's load, judged once per window of its driver's heartbeats
/// (`load`): an overload, its end, and a group with no margin left are
/// told, with the numbers, once each.
fn judge_load(
    group: &mut Group,
    runs: &[TrainerRun],
    session_started: Instant,
    incidents: &mut Vec<Incident>,
) {
    let first = &runs[group.members[0]].last_hb.driver;
    let running = first.pid != 0
        && first.pid == group.slots.driver.pid()
        && first.cycles > 0
        && first.flags & Heartbeat::FLAG_ENDED == 0;
    if !running {
        group.load.start = None;
        return;
    }
    let missed = || -> Vec<u64> {
        group
            .members
            .iter()
            .map(|&m| runs[m].last_hb.driver.missed_deadlines)
            .collect()
    };
    let cpu = || -> u64 {
        ROLES
            .iter()
            .filter_map(|&r| load::sched_of(group.slots[r].pid()))
            .map(|s| s.run_ns)
            .sum()
    };
    let Some((t0, cycles0, missed0, cpu0)) = &group.load.start else {
        group.load.start = Some((first.publish_mono_ns, first.cycles, missed(), cpu()));
        return;
    };
    let length_ns = first.publish_mono_ns.saturating_sub(*t0);
    if length_ns < load::WINDOW.as_nanos() as u64 {
        return;
    }
    let (missed1, cpu1) = (missed(), cpu());
    let window = load::Window {
        cycles: first.cycles.saturating_sub(*cycles0),
        missed: missed1
            .iter()
            .zip(missed0)
            .map(|(now, then)| now.saturating_sub(*then))
            .max()
            .unwrap_or(0),
        cpu_ns: cpu1.saturating_sub(*cpu0),
        period_ns: group.period_ns,
        length: Duration::from_nanos(length_ns),
    };
    group.load.start = Some((first.publish_mono_ns, first.cycles, missed1, cpu1));
    let m = &mut group.load.measured;
    *m = (
        m.0 + 1,
        m.1 + window.cycles,
        m.2 + window.cpu_ns,
        m.3.max(window.cpu_us_per_cycle()),
    );
    if group.load.quiet {
        return;
    }
    let who = group_words(group, runs);
    let advice = || window.advice(group.members.len());
    let (what, action) = match load::judge(&mut group.load.told, &window, group.load.margin_told) {
        load::Tell::Nothing => return,
        load::Tell::Overloaded => (
            format!("overloaded{who}: {}", window.describe()),
            format!("running on, every output under its watchdog; {}", advice()),
        ),
        load::Tell::Recovered => (
            format!("no longer overloaded{who}: {}", window.describe()),
            "running on".to_string(),
        ),
        load::Tell::NoMargin => {
            group.load.margin_told = true;
            (
                format!("no margin left{who}: {}", window.describe()),
                format!(
                    "running on; a stall of the machine will cost deadlines: {}",
                    advice()
                ),
            )
        }
    };
    let incident = Incident::new(
        Seen::now(session_started),
        &runs[group.members[0]].id,
        Role::Driver.name(),
        what,
        action,
    )
    .of_load();
    tracing::warn!(trainer = %incident.trainer, "{}: {}", incident.what, incident.action);
    incidents.push(incident);
}

/// What member `n` of a group (`run`) has said since the last pass: its
/// behaviour host's status and its roles' heartbeats, noted in the group's
/// `slots`.
fn hear(slots: &mut PerRole<RoleSlot>, n: usize, run: &mut TrainerRun, now: Instant) {
    if let Ok(Some(s)) = run.host_status.latest() {
        run.last_host_status = s;
    }
    for (role, sub) in run.heartbeats.iter() {
        if let Ok(Some(h)) = sub.latest() {
            let slot = &mut slots[role];
            if slot.last_hb_seq[n] != Some(h.seq) {
                slot.last_hb_seq[n] = Some(h.seq);
                if slot.last_hb_change != now {
                    slot.sched_at_hb = load::loop_sched_of(slot.pid());
                }
                slot.last_hb_change = now;
                slot.starved_told = false;
            }
            run.realtime[role] = h.realtime;
            run.last_hb[role] = h;
        }
    }
    // iceoryx2 connects a publisher to a subscriber at its first send:
    // connect to each new driver now, not in the re-enable after a fault.
    let driver_pid = run.last_hb.driver.pid;
    if driver_pid != 0 && driver_pid != run.primed_driver {
        run.primed_driver = driver_pid;
        run.send_driver(DriverRequest::None);
    }
}

/// A recorder that died: the trainer runs on (nothing of its safety depends
/// on it), the recording is incomplete, and the run says so.
fn recorder_exit(run: &mut TrainerRun, session_started: Instant, incidents: &mut Vec<Incident>) {
    let Some(r) = run.recorder.as_mut() else {
        return;
    };
    if r.reported_exit {
        return;
    }
    let Ok(Some(status)) = r.process.child.try_wait() else {
        return;
    };
    r.process.status = Some(status);
    r.reported_exit = true;
    tracing::warn!(
        trainer = run.id,
        "the recorder {}: {} is incomplete",
        describe(&status),
        r.path.display()
    );
    incidents.push(Incident::new(
        Seen::now(session_started),
        &run.id,
        "recorder",
        describe(&status),
        format!("not restarted; {} is incomplete", r.path.display()),
    ));
}

/// The re-enables of `policy`: after a restarted controller is ready, and
/// after a watchdog trip (a stalled controller that commands again), never
/// after an e-stop.
fn reenable(
    group: &Group,
    run: &mut TrainerRun,
    now: Instant,
    session_started: Instant,
    incidents: &mut Vec<Incident>,
) {
    let controller = &run.last_hb.controller;
    if run.enable_after_controller
        && policy::reenable_after_restart(
            run.pids.controller,
            controller.pid,
            controller.flags & Heartbeat::FLAG_READY != 0,
        )
    {
        run.send_driver(DriverRequest::Enable);
        run.enable_after_controller = false;
    }
    let driver = &run.last_hb.driver;
    let latched = DriverState::from_u32(driver.state) == DriverState::FaultLatched
        && driver.flags & Heartbeat::FLAG_ESTOPPED == 0
        && run.pids.driver != 0;
    let overspeed = latched && driver.flags & Heartbeat::FLAG_OVERSPEED != 0;
    const OVERSPEED: &str = "over-speed: a joint moved faster than the profile allows";
    if !overspeed {
        run.overspeed_told = false;
    }
    if overspeed && !run.reenable_overspeed {
        // A person looks at the trainee before the output comes back.
        if !run.overspeed_told {
            run.overspeed_told = true;
            incidents.push(Incident::new(
                Seen::now(session_started),
                &run.id,
                "driver",
                OVERSPEED,
                "output off until a person releases it (tonus estop --release, the station)",
            ));
        }
        run.latched_since = None;
        return;
    }
    match (latched, run.latched_since) {
        (true, None) => run.latched_since = Some(now),
        (false, _) => run.latched_since = None,
        (true, Some(since)) => {
            let controller_quiet = (run.pids.controller != 0)
                .then(|| now.duration_since(group.slots.controller.last_hb_change));
            if policy::reenable_after_watchdog(
                now.duration_since(since),
                controller_quiet,
                run.enable_after_controller,
            ) {
                run.send_driver(DriverRequest::Enable);
                run.latched_since = None;
                let (what, action) = if overspeed {
                    (
                        OVERSPEED,
                        "re-enabled (the profile's reenable_after_overspeed)",
                    )
                } else {
                    (
                        "command watchdog tripped with the controller alive",
                        "re-enabled",
                    )
                };
                incidents.push(Incident::new(
                    Seen::now(session_started),
                    &run.id,
                    "driver",
                    what,
                    action,
                ));
            }
        }
    }
}

/// Has the current process of `role` exited or hung? What, and its exit
/// code. A hung process is killed here. A driver's normal end marks its
/// trainers done, and is no failure.
fn failure(
    group: &mut Group,
    runs: &mut [TrainerRun],
    role: Role,
    now: Instant,
    session_started: Instant,
    incidents: &mut Vec<Incident>,
) -> Option<(String, Option<i32>)> {
    let slot = &mut group.slots[role];
    let inc = slot.current.as_mut().filter(|i| i.status.is_none())?;
    if let Ok(Some(status)) = inc.child.try_wait() {
        inc.status = Some(status);
        if role == Role::Driver && status.code() == Some(0) {
            for &m in &group.members {
                runs[m].done = true;
                runs[m].driver_ended_well = true;
            }
            return None;
        }
        let what = if role == Role::Driver
            && status.code() == Some(i32::from(tonus_roles::EXIT_DEVICE_FAULT))
        {
            DEVICE_FAULT_EXIT.to_string()
        } else {
            describe(&status)
        };
        return Some((what, status.code()));
    }
    let quiet = now.duration_since(slot.last_hb_change);
    let heard = slot.last_hb_change > inc.started;
    // Its loop over and its output off, closing its ports: it is let finish.
    let pid = inc.child.id();
    let ended = group.members.iter().all(|&m| {
        let hb = &runs[m].last_hb[role];
        hb.pid == pid && hb.flags & Heartbeat::FLAG_ENDED != 0
    });
    let alive = now.duration_since(inc.started);
    if !policy::hung(
        heard,
        quiet,
        alive,
        ended.then_some((role, group.members.len())),
    ) {
        return None;
    }
    // Quiet, but runnable and waiting for a CPU all along: its group or the
    // host is overloaded. Killing it would not give it the CPU. A role not
    // yet heard is judged from its start (the kernel counts from a
    // thread's creation): a group's roles open every member's ports first.
    let (baseline, quiet_for) = if heard {
        (slot.sched_at_hb, quiet)
    } else {
        (Some(load::Sched::default()), alive)
    };
    let during = baseline
        .zip(load::loop_sched_of(pid))
        .map(|(at, now)| now.since(at));
    // A role whose loop is over, closing its ports, is judged the same: the
    // lockstep roles of a session beside a CPU taken whole by real time ran
    // 5 ms in the 954 ms after their loop ended, runnable all along, and a
    // driver killed then left no report.
    if let Some(during) = during.filter(|d| load::starved(*d, quiet_for, heard && !ended)) {
        if !slot.starved_told {
            slot.starved_told = true;
            let what = format!(
                "starved of the CPU{}: {} for {} ms, in which its loop ran {} ms and waited {} ms for a CPU (as far as the kernel counted: a wait still queued and the real-time throttling are not)",
                group_words(group, runs),
                if heard {
                    "no heartbeat"
                } else {
                    "not heard since its start"
                },
                quiet_for.as_millis(),
                during.run_ns / 1_000_000,
                during.wait_ns / 1_000_000,
            );
            let incident = Incident::new(
                Seen::now(session_started),
                &runs[group.members[0]].id,
                role.name(),
                what,
                "left running (it is slow, not hung); run fewer trainers per group or on this host",
            )
            .of_load();
            tracing::warn!(trainer = %incident.trainer, role = role.name(), "{}: {}", incident.what, incident.action);
            incidents.push(incident);
        }
        return None;
    }
    // What the kernel showed of its loop, so that a hung role can be told
    // from a starved one after the fact.
    let shown = during.map_or(String::new(), |d| {
        format!(
            "; its loop ran {} ms of it and waited {} ms for a CPU, and is {}",
            d.run_ns / 1_000_000,
            d.wait_ns / 1_000_000,
            if d.runnable {
                "runnable"
            } else {
                "not runnable (blocked or stopped)"
            }
        )
    });
    let inc = slot.current.as_mut()?;
    signal(&inc.child, libc::SIGKILL);
    reap(inc, Duration::from_millis(500));
    Some((
        format!(
            "hung (no heartbeat for {} ms{shown})",
            quiet_for.as_millis()
        ),
        None,
    ))
}

/// What the supervisor does about a failed role: the driver's trainers are
/// done (its output went off with it); a controller is restarted and its
/// driver re-enabled; a behaviour host is restarted with what each trainer
/// ran, or the safe behaviour (`policy::safe_at_restart`).
#[allow(clippy::too_many_arguments)]
fn act_on_failure(
    group: &mut Group,
    runs: &mut [TrainerRun],
    role: Role,
    what: String,
    exit_code: Option<i32>,
    now: Instant,
    seen: Seen,
    incidents: &mut Vec<Incident>,
) {
    let blamed = if group.members.len() == 1 || role != Role::BehaviourHost {
        None
    } else {
        tonus_roles::blamed(exit_code, group.members.len())
    };
    let what = match blamed {
        Some(b) => format!(
            "crashed or hung in the plugin of {} ({what})",
            runs[group.members[b]].id
        ),
        None => what,
    };
    for &m in &group.members {
        let run = &mut runs[m];
        run.faults += 1;
        run.last_fault = format!("{role} {what}");
        // Leave nothing of the dead process in the namespace.
        run.ns.remove_dead_nodes();
    }
    let action = match role {
        Role::Driver => {
            for &m in &group.members {
                runs[m].done = true;
            }
            "output off with the driver; not restarted (tonus restart --trainer ID driver)"
                .to_string()
        }
        Role::Controller => {
            let slot = &mut group.slots.controller;
            let b = slot.backoff.failed();
            slot.restart_at = Some(now + b);
            for &m in &group.members {
                runs[m].enable_after_controller = true;
            }
            format!(
                "driver watchdog turned the output off; restart in {} ms, then re-enable",
                b.as_millis()
            )
        }
        _ => restart_host(group, runs, blamed, now),
    };
    for &m in &group.members {
        let run = &runs[m];
        tracing::warn!(
            trainer = run.id,
            role = role.name(),
            "{}: {action}",
            run.last_fault
        );
        incidents.push(Incident::new(
            seen,
            &run.id,
            role.name(),
            run.last_fault.clone(),
            action.clone(),
        ));
    }
}

/// Schedules the restart of a group's failed behaviour host with what each
/// trainer ran, unless the host dies again soon after a restart; in a
/// group, the trainer whose plugin took the host down (`blamed`) gets the
/// safe behaviour at once. Returns what is done, as the incident says it.
fn restart_host(
    group: &mut Group,
    runs: &[TrainerRun],
    blamed: Option<usize>,
    now: Instant,
) -> String {
    let slot = &mut group.slots.behaviour_host;
    let crash_loop = slot
        .current
        .as_ref()
        .is_some_and(|c| policy::crash_loop(!slot.past.is_empty(), now.duration_since(c.started)));
    let safe = policy::safe_at_restart(group.members.len(), blamed, crash_loop);
    let before = std::mem::take(&mut slot.behaviour);
    slot.behaviour = group
        .members
        .iter()
        .enumerate()
        .filter_map(|(n, &m)| {
            let run = &runs[m];
            // No status heard yet (a host killed in its first tenth of a
            // second, or a supervisor behind on a loaded machine): it ran
            // what it was started with.
            if !safe[n] && run.last_host_status.seq == 0 {
                return before.iter().find(|b| b.trainer == run.id).cloned();
            }
            let (name, entries) = tonus_roles::swap::request_entries(&run.last_host_status.active);
            Some(if safe[n] || name.is_empty() {
                BehaviourOverride {
                    trainer: run.id.clone(),
                    behaviour: "safe".into(),
                    sets: Vec::new(),
                }
            } else {
                BehaviourOverride {
                    trainer: run.id.clone(),
                    behaviour: name,
                    sets: entries
                        .iter()
                        .map(|(k, v)| match v {
                            tonus_plugin::Value::Number(n) => format!("{k}={n}"),
                            tonus_plugin::Value::Text(t) => format!("{k}={t}"),
                        })
                        .collect(),
                }
            })
        })
        .collect();
    let b = slot.backoff.failed();
    slot.restart_at = Some(now + b);
    let solo = group.members.len() == 1;
    let with: Vec<String> = group
        .members
        .iter()
        .map(|&m| {
            let id = &runs[m].id;
            let b = slot.behaviour.iter().find(|b| &b.trainer == id);
            let name = b.map_or("the session's behaviour", |b| &b.behaviour);
            if solo {
                name.to_string()
            } else {
                format!("{id}: {name}")
            }
        })
        .collect();
    format!(
        "controller runs the safe behaviour; restart in {} ms with {}",
        b.as_millis(),
        with.join(", ")
    )
}

fn trainer_status(run: &mut TrainerRun) -> TrainerStatus {
    let mut s = TrainerStatus::default();
    write_str(&mut s.id, &run.id);
    if let Some(r) = &run.recorder {
        write_str(&mut s.recording, &r.path.display().to_string());
    }
    let d = run.last_hb.driver;
    let driver_alive = run.pids.driver != 0;
    let host_alive = run.pids.behaviour_host != 0;
    let fallback = run.last_hb.controller.flags & Heartbeat::FLAG_FALLBACK != 0;
    s.state = if run.done && !driver_alive {
        if run.driver_ended_well {
            TrainerState::Stopped
        } else {
            TrainerState::Fault
        }
    } else {
        match DriverState::from_u32(d.state) {
            DriverState::FaultLatched => TrainerState::Fault,
            DriverState::Disabled | DriverState::Enabling => TrainerState::Enabling,
            DriverState::Stopping => TrainerState::Stopped,
            DriverState::Active if fallback || !host_alive => TrainerState::Fallback,
            DriverState::Active => TrainerState::Active,
        }
    } as u32;
    s.restarts = run.restarts;
    s.pids = run.pids.to_array();
    s.prismatic_joints = run.prismatic_joints;
    // A role that is not running says nothing.
    s.realtime = PerRole::from_fn(|role| {
        if run.pids[role] != 0 {
            run.realtime[role]
        } else {
            tonus_messages::RealtimeState::default()
        }
    })
    .to_array();
    s.behaviour = if fallback || !host_alive {
        let mut b = [0u8; 64];
        write_str(&mut b, "safe (fallback)");
        b
    } else {
        run.last_host_status.behaviour
    };
    // The loop rate from the driver's own heartbeats (cycles and the time it
    // published them), over at least half a second: heartbeats come every
    // 100 cycles, so a rate from when they were seen would jump by 50 %.
    let (cycles0, mono0, rate) = run.rate;
    let span_ns = d.publish_mono_ns.saturating_sub(mono0);
    // The anchor is a heartbeat from the running loop (cycle 0 primes the
    // pipeline before the clock starts).
    run.rate = if d.cycles <= 1 {
        run.rate
    } else if mono0 == 0 || d.cycles < cycles0 {
        (d.cycles, d.publish_mono_ns, rate)
    } else if span_ns >= 500_000_000 {
        let new_rate = (d.cycles - cycles0) as f64 / (span_ns as f64 * 1e-9);
        (d.cycles, d.publish_mono_ns, new_rate)
    } else {
        run.rate
    };
    s.rate_hz = run.rate.2;
    s.cycles = d.cycles;
    s.missed_deadlines = d.missed_deadlines;
    s.latency_p50_us = d.latency_p50_us;
    s.latency_max_us = d.latency_max_us;
    s.faults = run.faults + run.last_host_status.faults + d.faults;
    let c = run.last_hb.controller;
    s.behaviour_energy_j = c.energy_j;
    s.passivity_cycles = c.passivity_cycles;
    let last = if run.last_fault.is_empty() {
        read_str(&run.last_host_status.last_fault)
    } else {
        run.last_fault.clone()
    };
    write_str(&mut s.last_fault, &last);
    s
}
