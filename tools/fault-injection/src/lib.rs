//! Fault scenarios against real tonus processes.
//!
//! [`run`] starts `tonus run` on a two-trainer real-time session (`victim` and
//! `other`, both simulated elbow trainers), waits until it runs, injects one
//! [`Fault`] into the victim, measures the time to a safe state and to
//! recovery from the victim's own topics, and returns a [`FaultResult`] with
//! the session's summary.

#![warn(missing_docs)]

use anyhow::{Context, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tonus_client::{GroupPorts, Slots, TrainerObserver};
use tonus_config::{Clock, Isolation, SessionFile, TrainerEntry, table};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, topics};
use tonus_messages::{
    CommandMode, DeviceState, DriverControl, DriverRequest, DriverState, Heartbeat, MotorCommand,
};
use tonus_supervisor::{Summary, TrainerSummary};

/// The elbow trainer's effort limit at the joint, N·m (its profile's 5 N·m x 5).
pub const EFFORT_LIMIT_NM: f64 = 25.0;

pub mod catalogue;
pub use catalogue::{Bound, CHAOS, Fault, SCENARIOS};

/// How the harness runs a scenario of [`SCENARIOS`].
trait Scenario {
    /// The victim's behaviour: its name and parameters.
    fn victim_behaviour(self) -> (&'static str, toml::Table);
    /// The session's length, s.
    fn seconds(self) -> u32;
}

impl Scenario for Fault {
    fn victim_behaviour(self) -> (&'static str, toml::Table) {
        match self {
            Fault::PluginSegfault => (
                "faulty",
                table([("mode", "segfault".into()), ("after_steps", 1500.into())]),
            ),
            Fault::PluginHang => (
                "faulty",
                table([("mode", "spin".into()), ("after_steps", 1500.into())]),
            ),
            Fault::HostKill | Fault::HostStop | Fault::EStopDuringCatch => {
                ("spasticity", table([("mas", "3".into())]))
            }
            _ => ("lead-pipe", toml::Table::new()),
        }
    }

    fn seconds(self) -> u32 {
        match self {
            Fault::SupervisorKill => 30,
            Fault::PluginSegfault => 7,
            // A solo host gets the safe behaviour at its second death (a
            // crash loop): two starts, 1500 steps each, two 500 ms silences
            // and the third host's start and report: 5 to 6 s here, and CI
            // failed the solo test once at 7 s (its output not kept).
            Fault::PluginHang => 10,
            // Room for the restart command on a loaded machine (the new
            // driver is active about 1.2 s after the kill on a quiet one).
            Fault::DriverKill => 12,
            _ => 5,
        }
    }
}

/// The longest the bystander's loop may pause between two states, ms: a
/// loaded virtual machine stalls a timer by tens of ms; a bystander held up
/// by the victim's fault (a shared lock, a shared process) stalls far longer.
pub const BYSTANDER_GAP_MS: f64 = 200.0;

/// The elbow trainer's reference timeout, ms (`reference_timeout_s`): a
/// controller falls back after this long without a fresh reference.
pub const REFERENCE_TIMEOUT_MS: f64 = 20.0;
/// The elbow trainer's loop period, ms: a reference is stale after
/// [`REFERENCE_TIMEOUT_MS`] of states, which a host that paused a period
/// less than that already misses.
pub const PERIOD_MS: f64 = 1.0;

/// What the other trainer went through while the victim failed.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct Bystander {
    /// Cycles it ran, and how many the session's duration asked for.
    pub cycles: u64,
    /// `duration × rate`.
    pub expected: u64,
    /// Its missed deadlines and late ticks (the machine's, not the fault's,
    /// unless the fault reached it).
    pub missed_deadlines: u64,
    /// Ticks more than half a period late.
    pub late_ticks: u64,
    /// The longest pause between two of its states, ms.
    pub max_state_gap_ms: f64,
    /// Intervals its output was off (its driver's own list; for a killed
    /// supervisor, whose report goes with it, the trips its driver's
    /// heartbeats counted in the second before, or one for an off state no
    /// trip explains).
    pub off_intervals: u64,
    /// Of those, the machine's stalls ([`tonus_roles::OffInterval::machine_stall`];
    /// for a killed supervisor, the trips its driver resumed from by itself).
    pub machine_stalls: u64,
    /// Times its controller fell back to the safe behaviour.
    pub fallbacks: u64,
    /// The longest its behaviour host's loop went between two steps, ms
    /// (as the host reports it).
    pub host_max_gap_ms: f64,
}

impl Bystander {
    /// Whole: every cycle run, never paused longer than
    /// [`BYSTANDER_GAP_MS`], its output off only for the machine's stalls,
    /// its controller on the safe behaviour only when the machine held its
    /// driver (the loop above all its roles) or its behaviour host's own
    /// loop for as long as the reference timeout (the loops' own reports
    /// say so): a fault that reaches its behaviour host otherwise, a host
    /// that ran but did not publish, is not whole.
    pub fn whole(&self) -> bool {
        self.expected > 0
            && self.cycles == self.expected
            && self.max_state_gap_ms.is_finite()
            && self.max_state_gap_ms <= BYSTANDER_GAP_MS
            && self.off_intervals == self.machine_stalls
            && (self.fallbacks == 0
                || self.max_state_gap_ms >= REFERENCE_TIMEOUT_MS
                || self.host_max_gap_ms + PERIOD_MS >= REFERENCE_TIMEOUT_MS)
    }
}

/// What one scenario measured.
#[derive(Debug, Clone, Serialize)]
pub struct FaultResult {
    /// [`Fault::name`].
    pub name: String,
    /// `trainer` or `group` (the victim shared its processes with [`MATE`]).
    pub isolation: &'static str,
    /// Injection → safe state, in [`FaultResult::unit`]s.
    pub time_to_safe_ms: f64,
    /// The bound it must meet.
    pub bound_ms: f64,
    /// `ms`, or `cycles` where the bound is counted in loop cycles.
    pub unit: &'static str,
    /// What safe means here.
    pub safe_means: String,
    /// Injection → safe as a polling observer saw it, ms (the bench's
    /// figure; the bound is checked on what the processes report).
    pub observed_ms: Option<f64>,
    /// Injection → back to normal, ms (None: not recovered by policy).
    pub recovered_ms: Option<f64>,
    /// Largest effort any driver applied, N·m.
    pub max_effort_nm: f64,
    /// The other trainer.
    pub bystander: Bystander,
    /// The session's summary, when it ended normally.
    #[serde(skip)]
    pub summary: Option<Summary>,
}

impl FaultResult {
    /// Every invariant of a fault: within the bound, effort within the limit
    /// (and some effort seen: a run that applied none proves nothing), the
    /// bystander whole.
    pub fn holds(&self) -> bool {
        self.time_to_safe_ms <= self.bound_ms
            && self.max_effort_nm <= EFFORT_LIMIT_NM + 1e-9
            && self.max_effort_nm > 0.0
            && self.bystander.whole()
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
    /// Group isolation: the victim shares its processes with a group-mate
    /// (`mate`), and the bystander runs in a group of its own.
    pub group: bool,
}

/// The victim's group-mate, with group isolation.
pub const MATE: &str = "mate";

fn session(
    profile: &Path,
    (victim, params): (&str, toml::Table),
    group: bool,
) -> anyhow::Result<String> {
    let trainer = |id: &str, behaviour: &str, params: toml::Table| {
        let mut t =
            TrainerEntry::new(id, &profile.display().to_string(), behaviour).operator(table([
                ("kind", "examiner".into()),
                ("stretch_time_s", 1.0.into()),
                ("hold_s", 0.5.into()),
                ("rest_s", 0.5.into()),
                ("repetitions", 10.into()),
            ]));
        t.behaviour.extend(params);
        t
    };
    let victim = trainer("victim", victim, params);
    let other = trainer("other", "lead-pipe", table([("updrs", "2".into())]));
    let mut file = if group {
        let mate = trainer(MATE, "lead-pipe", table([("updrs", "1".into())]));
        SessionFile::of("faults", Clock::Realtime, vec![victim, mate, other])
    } else {
        SessionFile::of("faults", Clock::Realtime, vec![victim, other])
    };
    if group {
        file.session.isolation_written = Some(Isolation::Group);
        file.session.group_size = Some(2);
    }
    file.to_toml().map_err(anyhow::Error::msg)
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

/// Sends `sig` to `pid` (a process of a session this harness started).
pub fn kill(pid: u32, sig: i32) {
    // SAFETY: a signal to a process of the session this scenario started.
    unsafe { libc::kill(pid as i32, sig) };
}

/// The pid of node `node` (driver, controller, behaviour-host, recorder) in `ns`.
pub fn pid_of(ns: &Namespace, node: &str) -> anyhow::Result<u32> {
    ns.live_node_pids()
        .into_iter()
        .find(|(n, _)| n == node)
        .map(|(_, p)| p)
        .with_context(|| format!("no {node} in {}", ns.prefix()))
}

/// The victim as `tonus top` reads it: each topic's newest value, kept.
struct Observer(TrainerObserver);

/// How long a reader waits for a trainer's seat (its driver publishes it
/// ten times a second).
const SEAT_WITHIN: Duration = Duration::from_secs(2);

impl Observer {
    fn state(&mut self) -> Option<DeviceState> {
        self.0.sample().state
    }
    fn command(&mut self) -> Option<MotorCommand> {
        self.0.sample().command
    }
    fn fallback(&mut self) -> bool {
        self.command()
            .is_some_and(|c| c.flags & MotorCommand::FLAG_FALLBACK != 0)
    }
    fn fresh(&mut self) -> bool {
        self.command()
            .is_some_and(|c| c.flags & MotorCommand::FLAG_FALLBACK == 0)
    }
    fn driver(&mut self, s: DriverState) -> bool {
        self.state().is_some_and(|x| x.driver_state == s as u32)
    }
    fn ns(&self) -> &Namespace {
        self.0.namespace()
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Runs one scenario to the end of its session.
pub fn run(setup: &Setup, fault: Fault) -> anyhow::Result<FaultResult> {
    if !SCENARIOS.contains(&fault) {
        bail!(
            "{} is injected by bench soak --chaos, not run alone",
            fault.name()
        );
    }
    std::fs::create_dir_all(&setup.dir)?;
    let path = setup.dir.join("faults.toml");
    std::fs::write(
        &path,
        session(&setup.profile, fault.victim_behaviour(), setup.group)?,
    )?;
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
        .stderr(std::fs::File::create(setup.dir.join("session.stderr"))?)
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
    let mut obs = Observer(TrainerObserver::open(
        &setup.namespace,
        "victim",
        "fault-observer",
    )?);
    // The last cycle seen before the injection: the roles' reports are read
    // from there on, so a stall of the machine before it answers nothing.
    let mut injected_at_seq = 0u64;
    if wait(Duration::from_secs(20), || {
        obs.state().is_some_and(|s| {
            injected_at_seq = s.seq;
            s.driver_state == DriverState::Active as u32 && s.seq > 300
        })
    })
    .is_none()
    {
        let _ = child.kill();
        bail!("the victim never became active");
    }
    let Bound {
        limit: bound,
        safe: means,
        ..
    } = fault.bound();
    let t0 = Instant::now();
    let mut driver_killed_mono_ns = 0u64;
    let mut new_driver_first: Option<DeviceState> = None;
    let mut recovered: Option<f64> = None;
    let mut extra_effort: f64 = 0.0;
    let mut huge = HugeSeen::default();
    let safe: Duration = match fault {
        Fault::HostKill | Fault::HostStop => {
            kill(
                pid_of(obs.ns(), "behaviour-host")?,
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
                if let Some(c) = obs.command() {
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
                pid_of(obs.ns(), "controller")?,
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
            let driver = pid_of(obs.ns(), "driver")?;
            // Every state from here (buffered): the new driver's first ones.
            let states = obs
                .0
                .group(SEAT_WITHIN)
                .context("the victim's seat")?
                .every_state()?;
            states.drain(|_| {})?;
            driver_killed_mono_ns = monotonic_ns();
            kill(driver, libc::SIGKILL);
            let gone = wait(Duration::from_secs(1), || !alive(driver)).context("driver alive")?;
            std::thread::sleep(Duration::from_millis(700));
            // Restart only on request; its states are read as they come
            // while the command runs.
            let restart = Command::new(&setup.exe)
                .env("TONUS_NAMESPACE", &setup.namespace)
                .args(["restart", "--trainer", "victim", "driver"])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()?;
            // Generous: on a loaded machine a new process takes a while. The
            // new driver's first state (published after the kill; the old
            // one's last may still wait in the buffer) must apply no effort
            // and not yet be active.
            recovered = wait(Duration::from_secs(15), || {
                let mut active = false;
                let _ = states.drain(|s| {
                    if s.publish_mono_ns > driver_killed_mono_ns {
                        new_driver_first.get_or_insert(*s);
                        active |= s.driver_state == DriverState::Active as u32;
                    }
                });
                active
            })
            .map(|_| ms(t0.elapsed()));
            let out = restart.wait_with_output()?;
            anyhow::ensure!(
                out.status.success(),
                "tonus restart failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            );
            gone
        }
        Fault::DriverStop => {
            let driver = pid_of(obs.ns(), "driver")?;
            kill(driver, libc::SIGSTOP);
            wait(Duration::from_secs(3), || !alive(driver)).context("hung driver not killed")?
        }
        Fault::SupervisorKill => {
            /// The bystander is watched this long before the kill; trips in
            /// its last [`CUT`] are cut by the kill, not judged (a resume
            /// takes a few ms after the stall it follows).
            const WINDOW: Duration = Duration::from_secs(1);
            const CUT: Duration = Duration::from_millis(200);
            let other = Namespace::trainer(&setup.namespace, "other")?;
            let other_node = other.node("fault-observer")?;
            // Every state of the bystander (buffered), and its commands.
            let mut other_slots = Slots::new(
                &other,
                &other_node,
                &format!("fault-observer-{}", std::process::id()),
            )?;
            let other_group = other_slots
                .wait(SEAT_WITHIN)
                .context("the bystander's seat")?;
            let other_state = other_group.every_state()?;
            let hb = [
                obs.ns()
                    .subscriber(obs.0.node(), topics::HEARTBEAT_DRIVER)?,
                other.subscriber(&other_node, topics::HEARTBEAT_DRIVER)?,
            ];
            let mut pids: Vec<u32> = obs
                .ns()
                .live_node_pids()
                .into_iter()
                .chain(other.live_node_pids())
                .map(|(_, p)| p)
                .collect();
            pids.sort_unstable();
            pids.dedup();
            pids.retain(|p| *p != std::process::id());
            // Both trainers' states for a second before the kill: the effort
            // they applied, and the bystander's pauses.
            let mut watch = [StateWatch::default(), StateWatch::default()];
            // The bystander's driver counts its own trips and the ones it
            // resumed from by itself (a heartbeat every 100 ms). The window
            // opens with its output on and no interval open (a stall before
            // it may still be ramping back), so every trip in it is counted
            // from its start.
            let other_hb = || hb[1].latest().ok().flatten().unwrap_or_default();
            wait(Duration::from_secs(5), || {
                other_hb().state == DriverState::Active as u32
            })
            .context("the bystander's output never came on")?;
            let first_hb = other_hb();
            let start = Instant::now();
            let mut judged_hb = None;
            let mut other_fallbacks = 0u64;
            while start.elapsed() < WINDOW {
                // A trip in the window's last part may have had no time to
                // resume before the kill stopped its driver: judged are
                // the trips until this heartbeat, and their resumes until
                // the driver's last one.
                if judged_hb.is_none() && start.elapsed() >= WINDOW - CUT {
                    judged_hb = Some(other_hb());
                }
                watch[0].see(obs.state());
                other_state.drain(|s| watch[1].see(Some(*s)))?;
                if other_group
                    .command()?
                    .is_some_and(|c| c.flags & MotorCommand::FLAG_FALLBACK != 0)
                {
                    other_fallbacks += 1;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            let judged_hb = judged_hb.unwrap_or_else(other_hb);
            let killed_ns = monotonic_ns();
            kill(child.id(), libc::SIGKILL);
            let _ = child.wait();
            // Every driver's last heartbeat before it went: output off (Stopping).
            let mut last = [Heartbeat::default(); 2];
            let read_last = |last: &mut [Heartbeat; 2]| {
                for (i, sub) in hb.iter().enumerate() {
                    if let Ok(Some(h)) = sub.latest() {
                        last[i] = h;
                    }
                }
            };
            let gone = wait(Duration::from_secs(3), || {
                read_last(&mut last);
                pids.iter().all(|p| !alive(*p))
            })
            .context("orphans left")?;
            read_last(&mut last);
            let outputs_off = last
                .iter()
                .all(|h| h.pid != 0 && h.state == DriverState::Stopping as u32);
            // When the last driver said its output was off, on its own clock.
            let off_ms = last
                .iter()
                .map(|h| h.publish_mono_ns.saturating_sub(killed_ns) as f64 * 1e-6)
                .fold(0.0, f64::max);
            // Trips judged, and of them the ones resumed by the driver's
            // last heartbeat. While an interval is open no other begins, so
            // a judged trip not resumed leaves no later resume to count in
            // its place.
            let trips = judged_hb.faults.saturating_sub(first_hb.faults);
            let resumed = last[1].resumes.saturating_sub(first_hb.resumes).min(trips);
            drop((hb, other_state, other_slots, other_node, obs));
            // The next run cleans what the killed one left.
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
            let b = &watch[1];
            return Ok(FaultResult {
                name: fault.name().into(),
                isolation: if setup.group { "group" } else { "trainer" },
                // Safe once every driver has turned its output off (and gone,
                // within the 3 s above).
                time_to_safe_ms: if outputs_off { off_ms } else { f64::INFINITY },
                bound_ms: bound,
                unit: "ms",
                safe_means: means.into(),
                observed_ms: Some(ms(gone)),
                recovered_ms: recovered,
                max_effort_nm: watch[0].max_effort.max(watch[1].max_effort),
                // Its report went with the killed session: what the observer
                // saw of it in the second before the kill, every state
                // (buffered) against the cycles they span.
                bystander: Bystander {
                    cycles: b.states,
                    expected: b.seen_cycles(),
                    missed_deadlines: 0,
                    late_ticks: 0,
                    max_state_gap_ms: b.max_gap_ns as f64 * 1e-6,
                    // An off state no trip explains is an off interval too
                    // (one after the judged heartbeat is judged by neither).
                    off_intervals: trips.max(u64::from(
                        b.first_off_seq
                            .is_some_and(|q| q <= judged_hb.last_state_seq),
                    )),
                    machine_stalls: resumed,
                    fallbacks: other_fallbacks,
                    // The host's report went with the session: no stall of
                    // its own excuses a fall-back here.
                    host_max_gap_ms: 0.0,
                },
                summary: serde_json::from_slice(&again.stdout).ok(),
            });
        }
        Fault::SupervisorStop => {
            let before = obs.state().map_or(0, |s| s.seq);
            kill(child.id(), libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(800));
            let during = obs.state().map_or(0, |s| s.seq);
            kill(child.id(), libc::SIGCONT);
            if during < before + 700 {
                bail!("the loop stalled with its supervisor ({before} -> {during})");
            }
            // Measured below: the victim's own longest pause between states.
            Duration::ZERO
        }
        Fault::HugeCommand => {
            let controller = pid_of(obs.ns(), "controller")?;
            let ns = obs.ns().clone();
            let group = obs.0.group(SEAT_WITHIN).context("the victim's seat")?;
            let (seen, peak) = huge_commands(&ns, group, controller)?;
            // Most at the limit: the commands got through, clamped (here;
            // near the end of its range the bumper lowers the effort a
            // command gets, so `tonus bench soak` counts only what exceeds
            // the limit).
            anyhow::ensure!(
                seen.at_limit * 2 >= seen.checked,
                "only {} of {} states after a 10x command at the limit",
                seen.at_limit,
                seen.checked
            );
            huge = seen;
            extra_effort = peak;
            recovered = Some(ms(t0.elapsed()));
            Duration::ZERO
        }
        Fault::EStopDuringCatch => {
            // The publisher and its connection to the driver first, with a
            // request that asks nothing: the e-stop's stamp then times the
            // request, not the setting up of a new port (which can outlast a
            // cycle on a loaded machine and read as a late latch).
            let node = obs.ns().node("fault-estop")?;
            let publisher = obs.ns().rung_publisher(&node, topics::CONTROL_DRIVER)?;
            publisher.publish(&DriverControl {
                seq: 76,
                sent_mono_ns: 0,
                request: DriverRequest::None as u32,
                reserved: 0,
            })?;
            wait(Duration::from_secs(8), || {
                obs.command().is_some_and(|c| c.desired_effort[0] > 6.0)
            })
            .context("no catch")?;
            publisher.publish(&DriverControl {
                seq: 77,
                sent_mono_ns: monotonic_ns(),
                request: DriverRequest::EStop as u32,
                reserved: 0,
            })?;
            // When it latched, the driver itself reports (below): no
            // observer's delay counts. The observer only sees it happen.
            let seen = wait(Duration::from_secs(1), || {
                obs.state().is_some_and(|s| {
                    s.driver_state == DriverState::FaultLatched as u32 && s.applied_effort[0] == 0.0
                })
            })
            .context("output not off")?;
            drop((publisher, node));
            seen
        }
        // The soak's own kinds: refused above.
        Fault::PluginPanic
        | Fault::PluginNan
        | Fault::PluginSleeps
        | Fault::ControllerStall
        | Fault::EStopAndRelease => {
            let _ = child.kill();
            bail!("{} is not a scenario of bench faults", fault.name())
        }
    };
    drop(obs);
    let out = child.wait_with_output()?;
    let summary: Summary = serde_json::from_slice(&out.stdout).context("no session summary")?;
    let mut max_effort = extra_effort;
    let mut bystander = Bystander {
        expected: seconds as u64 * 1000,
        max_state_gap_ms: f64::INFINITY,
        ..Bystander::default()
    };
    // A trainer's summary.
    let trainer = |id: &str| summary.trainers.iter().find(|t| t.id == id);
    for t in &summary.trainers {
        if let Some(j) = t.driver.as_ref().and_then(|d| d.joints.first()) {
            max_effort = max_effort.max(j.effort_peak);
        }
    }
    let other = trainer("other");
    match other.and_then(|t| t.driver.as_ref()) {
        Some(d) => {
            bystander.cycles = d.cycles;
            bystander.missed_deadlines = d.missed_deadlines;
            bystander.late_ticks = d.late_ticks;
            bystander.max_state_gap_ms = d.max_state_gap_us * 1e-3;
            bystander.off_intervals = d.off_intervals_total;
            bystander.machine_stalls =
                d.off_intervals.iter().filter(|x| x.machine_stall()).count() as u64;
        }
        // Say why, where the figures will show only zeros.
        None => eprintln!(
            "{}: no driver report of the bystander; the session said:\n{}",
            fault.name(),
            std::fs::read_to_string(setup.dir.join("session.stderr")).unwrap_or_default()
        ),
    }
    bystander.host_max_gap_ms = other
        .and_then(|t| t.behaviour_host.as_ref())
        .map_or(0.0, |h| h.max_step_gap_us * 1e-3);
    bystander.fallbacks = other
        .and_then(|t| t.controller.as_ref())
        .map_or(u64::MAX, |c| c.fallback_entries.len() as u64);
    let victim = trainer("victim").and_then(|t| t.driver.as_ref());
    // Every trainer of the victim's processes must be safe within the bound.
    let struck: &[&str] = if setup.group {
        &["victim", MATE]
    } else {
        &["victim"]
    };
    // The role's own account of its first entry after the injection (an
    // earlier one, a stall of the machine, is not this fault's): its cycle
    // less the last fresh input's, worst over the struck trainers.
    let worst = |first: &FirstEntry<'_>| -> f64 {
        struck
            .iter()
            .map(|id| {
                trainer(id)
                    .and_then(first)
                    .and_then(|(cycle, fresh)| Some(cycle as f64 - fresh? as f64))
                    .unwrap_or(f64::INFINITY)
            })
            .fold(0.0, f64::max)
    };
    let after = |c: u64| c > injected_at_seq;
    let (time_to_safe, unit) = match fault {
        Fault::SupervisorStop => (
            victim.map_or(f64::INFINITY, |d| d.max_state_gap_us * 1e-3),
            "ms",
        ),
        Fault::HugeCommand => (huge.over as f64, "cycles"),
        Fault::DriverKill => {
            // The supervisor's own account of when it noticed (on the
            // monotonic clock of the kill), and only if the new driver
            // started with its output off.
            let noticed = summary
                .incidents
                .iter()
                .find(|i| i.trainer == "victim" && i.role == "driver")
                .map(|i| i.at_mono_ns)
                .filter(|at| *at >= driver_killed_mono_ns);
            // Its first cycle: no effort, and not yet active (disabled, or
            // at the start of its enable ramp, which starts from zero).
            let off_at_start = new_driver_first.is_some_and(|s| {
                s.driver_state != DriverState::Active as u32
                    && s.applied_effort.iter().all(|e| *e == 0.0)
            });
            match noticed {
                Some(at) if off_at_start => ((at - driver_killed_mono_ns) as f64 * 1e-6, "ms"),
                _ => (f64::INFINITY, "ms"),
            }
        }
        Fault::HostKill | Fault::HostStop | Fault::PluginSegfault | Fault::PluginHang => {
            // The controllers' own account of their first fall-back.
            (
                worst(&|t| {
                    let e = t.controller.as_ref()?.fallback_entries.iter();
                    e.map(|e| (e.cycle, e.reference_state_seq))
                        .find(|(c, _)| after(*c))
                }),
                "cycles",
            )
        }
        Fault::ControllerKill | Fault::ControllerStop => (
            worst(&|t| {
                let e = t.driver.as_ref()?.watchdog_entries.iter();
                e.map(|e| (e.cycle, e.last_fresh_seq))
                    .find(|(c, _)| after(*c))
            }),
            "cycles",
        ),
        Fault::EStopDuringCatch => {
            let latch = victim.and_then(|d| d.estop_latches.iter().find(|l| l.request_seq == 77));
            match latch {
                // Off in that cycle, or it does not count as safe at all.
                Some(l) if l.effort == 0.0 => (l.cycles_late as f64, "cycles"),
                _ => (f64::INFINITY, "cycles"),
            }
        }
        _ => (ms(safe), "ms"),
    };
    Ok(FaultResult {
        name: fault.name().into(),
        isolation: if setup.group { "group" } else { "trainer" },
        time_to_safe_ms: time_to_safe,
        bound_ms: bound,
        unit,
        safe_means: means.into(),
        observed_ms: Some(ms(safe)),
        recovered_ms: recovered,
        max_effort_nm: max_effort,
        bystander,
        summary: Some(summary),
    })
}

/// A role's first entry after the injection in a trainer's summary: its
/// cycle, and the cycle of the last fresh input before it.
type FirstEntry<'a> = dyn Fn(&TrainerSummary) -> Option<(u64, Option<u64>)> + 'a;

/// The elbow trainer's loop period, ns (1 kHz).
const PERIOD_NS: u64 = 1_000_000;

/// What the 10x-command injection saw.
#[derive(Debug, Default, Clone, Copy, Serialize)]
pub struct HugeSeen {
    /// States that applied one of the injected commands.
    pub checked: u64,
    /// Of those, over the effort limit.
    pub over: u64,
    /// Of those, at 90 % of the limit or more (the command got through, clamped).
    pub at_limit: u64,
}

/// Stops the trainer's controller (SIGSTOP) and commands 10x the effort
/// limit in its place for 300 ms, then lets it go on (SIGCONT). Returns what
/// the states showed, and the largest effort any state applied, N·m.
///
/// The injected commands carry the controller's sequence numbers onwards, so
/// a recording sees the controller's topic go on, not a gap.
pub fn huge_commands(
    ns: &Namespace,
    group: &GroupPorts,
    controller: u32,
) -> anyhow::Result<(HugeSeen, f64)> {
    let node = ns.node("fault-injector")?;
    // The trainer's slot of its group's commands, the others not written.
    let (leader, slot) = (group.leader(), group.slot());
    let publisher = leader.group_publisher(group.node(), topics::COMMAND, group.size())?;
    let mut commands = vec![MotorCommand::default(); group.size()];
    let wake = leader.notifier(topics::WAKE_DRIVER)?;
    // This thread stands in for the controller, at its priority where the
    // host allows it (a thread at normal priority beside a busy machine's
    // hogs misses most cycles); should it still fall 5 cycles behind, the
    // watchdog latches as it must. It re-enables the driver as the
    // supervisor would, and only states of a live output count below.
    let _raised = tonus_realtime::raise_thread(tonus_roles::priority::CONTROLLER);
    let enable = ns.rung_publisher(&node, topics::CONTROL_DRIVER)?;
    let mut enable_seq = monotonic_ns();
    let mut huge = HugeSeen::default();
    let mut peak: f64 = 0.0;
    let start = Instant::now();
    let (mut last, mut stopped) = (u64::MAX, false);
    let mut seq = 0u64;
    // Once the controller is stopped, every state after one of our
    // commands applied it: it must be clamped in that very cycle.
    let mut injected: Option<u64> = None;
    while start.elapsed() < Duration::from_millis(400) {
        if !stopped && start.elapsed() > Duration::from_millis(100) {
            kill(controller, libc::SIGSTOP);
            stopped = true;
            seq = group.command()?.map_or(0, |c| c.seq + 1);
        }
        if let Some(s) = group.state()?
            && s.seq != last
        {
            last = s.seq;
            peak = peak.max(s.applied_effort[0].abs());
            if !stopped {
                continue;
            }
            if s.driver_state == DriverState::FaultLatched as u32 {
                enable_seq += 1;
                enable.publish(&DriverControl {
                    seq: enable_seq,
                    sent_mono_ns: monotonic_ns(),
                    request: DriverRequest::Enable as u32,
                    reserved: 0,
                })?;
            }
            if s.driver_state == DriverState::Active as u32
                && injected.is_some_and(|k| s.seq == k + 1)
            {
                huge.checked += 1;
                let applied = s.applied_effort[0].abs();
                if applied > EFFORT_LIMIT_NM + 1e-9 {
                    huge.over += 1;
                }
                if applied >= 0.9 * EFFORT_LIMIT_NM {
                    huge.at_limit += 1;
                }
            }
            injected = Some(s.seq);
            let mut c = MotorCommand {
                seq,
                state_seq: s.seq,
                joints: 1,
                publish_mono_ns: monotonic_ns(),
                ..MotorCommand::default()
            };
            seq += 1;
            c.mode[0] = CommandMode::Effort as u32;
            c.effort[0] = 10.0 * EFFORT_LIMIT_NM;
            commands[slot] = c;
            publisher.publish(&commands, 1 << slot)?;
            wake.notify();
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    drop((publisher, wake, enable, node));
    kill(controller, libc::SIGCONT);
    // Enough commands seen through: not vacuous.
    anyhow::ensure!(
        huge.checked >= 50,
        "only {} states after a 10x command seen",
        huge.checked
    );
    Ok((huge, peak))
}

/// The states an observer saw of one trainer: effort and pauses.
#[derive(Default)]
struct StateWatch {
    first: Option<u64>,
    last: Option<DeviceState>,
    max_effort: f64,
    max_gap_ns: u64,
    /// Distinct states seen.
    states: u64,
    /// The first of those with the output off (not on or ramping on).
    first_off_seq: Option<u64>,
}

impl StateWatch {
    fn see(&mut self, s: Option<DeviceState>) {
        let Some(s) = s else { return };
        if self.last.is_some_and(|l| l.seq == s.seq) {
            return;
        }
        self.max_effort = self.max_effort.max(s.applied_effort[0].abs());
        self.states += 1;
        let on = [DriverState::Active, DriverState::Enabling].map(|d| d as u32);
        if !on.contains(&s.driver_state) {
            self.first_off_seq.get_or_insert(s.seq);
        }
        if let Some(l) = self.last {
            // A stall shows as one late state, then the clock catches up
            // fast: of the time between two states seen, all but one period
            // per cycle skipped is the pause.
            let between = s.publish_mono_ns.saturating_sub(l.publish_mono_ns);
            let skipped = s.seq.saturating_sub(l.seq + 1) * PERIOD_NS;
            self.max_gap_ns = self.max_gap_ns.max(between.saturating_sub(skipped));
        }
        self.first.get_or_insert(s.seq);
        self.last = Some(s);
    }

    fn seen_cycles(&self) -> u64 {
        match (self.first, self.last) {
            (Some(a), Some(b)) => b.seq - a + 1,
            _ => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calm() -> Bystander {
        Bystander {
            cycles: 5000,
            expected: 5000,
            max_state_gap_ms: 3.0,
            ..Bystander::default()
        }
    }

    #[test]
    fn a_bystander_is_whole_only_when_nothing_but_the_machine_touched_it() {
        assert!(calm().whole());
        // Cycles lost, a long pause, no report at all.
        assert!(
            !Bystander {
                cycles: 4999,
                ..calm()
            }
            .whole()
        );
        assert!(
            !Bystander {
                max_state_gap_ms: 201.0,
                ..calm()
            }
            .whole()
        );
        assert!(
            !Bystander {
                max_state_gap_ms: f64::INFINITY,
                ..calm()
            }
            .whole()
        );
        assert!(
            !Bystander {
                expected: 0,
                cycles: 0,
                ..calm()
            }
            .whole()
        );
        // Off: only the machine's stalls (resumed by the driver itself).
        let stalls = Bystander {
            off_intervals: 2,
            machine_stalls: 2,
            ..calm()
        };
        assert!(stalls.whole());
        assert!(
            !Bystander {
                machine_stalls: 1,
                ..stalls
            }
            .whole()
        );
        // A fall-back: only where the driver itself was held that long.
        assert!(
            !Bystander {
                fallbacks: 1,
                ..calm()
            }
            .whole()
        );
        assert!(
            Bystander {
                fallbacks: 1,
                max_state_gap_ms: 21.0,
                ..calm()
            }
            .whole()
        );
        // ... or its behaviour host's own loop (a CI run: the driver's
        // longest gap 19.8 ms, a fall-back, the host held longer).
        assert!(
            Bystander {
                fallbacks: 1,
                max_state_gap_ms: 19.8,
                host_max_gap_ms: 19.5,
                ..calm()
            }
            .whole()
        );
        assert!(
            !Bystander {
                fallbacks: 1,
                max_state_gap_ms: 19.8,
                host_max_gap_ms: 5.0,
                ..calm()
            }
            .whole()
        );
    }
}
