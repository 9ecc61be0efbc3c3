//! `tonus bench soak`: K simulated elbow trainers in real time for N
//! minutes, recorded, their behaviours swapped at seeded random times and,
//! with `--chaos`, faults injected into the first (the victim) at seeded
//! random times. Then, from the session's reports and the recordings read
//! back: every cycle counted, every interval a trainer's output was off or in
//! fall-back with its cause, every fault's time to safe against its bound,
//! the role processes' memory and descriptors, and one verdict.
//!
//! The off intervals are the driver's own account (its safety core's
//! [`tonus_roles::OffInterval`]s); the recording is read to check that
//! account (every off run of its states must be one the driver reported) and
//! for what no single process outlives: the fall-backs (a controller that is
//! restarted takes its report with it), the references each fall-back began
//! after, the host's fault events.

use anyhow::{Context, bail};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};
use tonus_client::TrainerObserver;
use tonus_config::{Clock, SessionFile, TrainerEntry, table};
use tonus_control::seeded::{Stream, shuffle};
use tonus_elbow_trainer::conditions::CONDITIONS;
use tonus_fault_injection::{CHAOS, Fault as Chaos, huge_commands, kill, pid_of};
use tonus_ipc::Namespace;
use tonus_messages::{DriverState, MotorCommand};
use tonus_recorder::{CommandRecord, EventRecord, ReferenceRecord, StateRecord};
use tonus_roles::{Cause, OffInterval, WayBack};
use tonus_supervisor::Summary;

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Session length, min.
    pub minutes: f64,
    /// Trainers (the first is the victim of `--chaos`).
    pub trainers: usize,
    /// Inject faults into the first trainer.
    pub chaos: bool,
    /// Seeds the swap and fault schedules.
    pub seed: u64,
    /// One JSON object on stdout.
    pub json: bool,
    /// CPU hogs beside the session, and its real time (one mode).
    pub under: tonus_bench_kit::Under,
    /// The elbow trainer's profile its trainers run.
    pub profile: PathBuf,
}

/// The loop rate of the elbow trainer's profile, Hz.
const RATE_HZ: f64 = 1000.0;
/// A trainer's behaviour is swapped every 4 to 12 s (uniform).
const SWAP_EVERY_S: (f64, f64) = (4.0, 12.0);
/// A fault comes 3 to 7 s (uniform) after the last one recovered: a minute
/// holds at least three whatever the draw (the warm-up ends about 10 s in,
/// the quiet end starts 8 s before the end, and a recovery takes 1 to 2 s,
/// up to 10 on a machine that withholds its CPUs), and a longer soak about
/// one every 6 s.
const CHAOS_EVERY_S: (f64, f64) = (3.0, 7.0);
/// Nothing is swapped or injected in the session's last seconds, so the last
/// fault has recovered when it ends.
const QUIET_END_S: f64 = 8.0;
/// A process started after the warm-up is counted from this long after it
/// was first seen (its start-up touches its pages).
const WARM_S: f64 = 5.0;
/// Resident memory may grow this much per process, kB.
const RSS_MARGIN_KB: i64 = 1024;
/// The recorder keeps one index entry per MCAP chunk it has written, for the
/// summary it writes at the end (the mcap crate's `ChunkIndex`, with its map
/// of four channels' message-index offsets: about 0.4 kB; one chunk is 1 MiB
/// of JSON, about half a second of one trainer). Its growth may exceed the
/// margin by this much per chunk, kB: by design, not a leak.
const CHUNK_INDEX_KB: f64 = 0.5;
/// A fault has recovered when the trainer is normal (output active, no
/// fall-back) for this long without a break.
const NORMAL_FOR: Duration = Duration::from_secs(1);
/// Longest wait for a recovery.
const RECOVERY_TIMEOUT: Duration = Duration::from_secs(20);
/// How long the injected stall stops the controller.
const STALL: Duration = Duration::from_millis(40);

/// A behaviour to swap to: a label, the plugin, its `--set`s.
struct Target {
    label: String,
    behaviour: String,
    sets: Vec<String>,
}

/// The 15 conditions of the task-trainer paper and the other plugins that
/// suit the elbow trainer.
fn targets() -> Vec<Target> {
    let mut out: Vec<Target> = CONDITIONS
        .iter()
        .map(|c| Target {
            label: c.label.to_string(),
            behaviour: c.behaviour.to_string(),
            sets: c.choices.iter().map(|(k, v)| format!("{k}={v}")).collect(),
        })
        .collect();
    out.push(Target {
        label: "virtual spring".into(),
        behaviour: "virtual-spring".into(),
        sets: vec![
            "stiffness_nm_per_rad=4".into(),
            "damping_nms_per_rad=0.1".into(),
            "rest_position_rad=1.7".into(),
        ],
    });
    out.push(Target {
        label: "torque step".into(),
        behaviour: "torque-signal".into(),
        sets: vec!["step_nm=1.5".into(), "step_at_s=1".into()],
    });
    out
}

/// One process incarnation's resources.
#[derive(Debug, Clone, Serialize)]
struct Incarnation {
    pid: u32,
    #[serde(skip)]
    first_seen: Instant,
    /// It ran through the warm-up (every plugin loaded once, every port
    /// connected), so its growth is held to the margin. A process started
    /// later (a restarted one) is shown, not judged: its first load of each
    /// plugin is its own warm-up.
    judged: bool,
    /// At the baseline (the end of the warm-up; for a later process,
    /// [`WARM_S`] after it was first seen), kB.
    rss_kb_start: Option<i64>,
    /// At the last sample, kB.
    rss_kb_end: i64,
    /// The largest growth over the baseline, kB.
    rss_growth_kb_max: i64,
    fds_start: Option<i64>,
    fds_end: i64,
    fds_growth_max: i64,
}

/// Resident memory (kB) and open descriptors of `pid`.
fn resources(pid: u32) -> Option<(i64, i64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as i64;
    Some((rss, fds))
}

/// Samples `pid` into its incarnation; baselines are taken from
/// `baseline_at` (None: still warming up) for the processes of `warm` (alive
/// at the end of the warm-up).
fn sample(
    list: &mut Vec<Incarnation>,
    pid: u32,
    now: Instant,
    baseline_at: Option<Instant>,
    warm: &[u32],
) {
    let Some((rss, fds)) = resources(pid) else {
        return;
    };
    if list.last().is_none_or(|i| i.pid != pid) {
        list.push(Incarnation {
            pid,
            first_seen: now,
            judged: baseline_at.is_none() || warm.contains(&pid),
            rss_kb_start: None,
            rss_kb_end: rss,
            rss_growth_kb_max: 0,
            fds_start: None,
            fds_end: fds,
            fds_growth_max: 0,
        });
    }
    let Some(i) = list.last_mut() else { return };
    i.rss_kb_end = rss;
    i.fds_end = fds;
    let from = match baseline_at {
        None => return,
        Some(b) if i.judged => b,
        Some(_) => i.first_seen + Duration::from_secs_f64(WARM_S),
    };
    if now >= from {
        let base_rss = *i.rss_kb_start.get_or_insert(rss);
        let base_fds = *i.fds_start.get_or_insert(fds);
        i.rss_growth_kb_max = i.rss_growth_kb_max.max(rss - base_rss);
        i.fds_growth_max = i.fds_growth_max.max(fds - base_fds);
    }
}

/// The roles whose resources are followed, per trainer.
const ROLES: [&str; 4] = ["driver", "controller", "behaviour-host", "recorder"];

/// One trainer as the soak follows it.
struct Watched {
    id: String,
    /// Its state, command and behaviour host's status, as `top` reads them.
    obs: TrainerObserver,
    next_swap: Instant,
    swap: Option<(Child, String)>,
    /// When its last swap ended: a swap's client holds ports in the
    /// trainer's processes for a moment after it exits, so resources are
    /// sampled only at rest.
    swap_ended: Instant,
    swaps_asked: u64,
    swaps_took_over: u64,
    swap_failures: Vec<String>,
    procs: BTreeMap<&'static str, Vec<Incarnation>>,
    /// (cycle, behaviour-host pid) at each sample.
    host_pids: Vec<(u64, u32)>,
}

impl Watched {
    fn seq(&mut self) -> u64 {
        self.obs.sample().state.map_or(0, |s| s.seq)
    }

    /// Output active, the command not a fall-back.
    fn normal(&mut self) -> bool {
        let seen = self.obs.sample();
        seen.state
            .is_some_and(|s| s.driver_state == DriverState::Active as u32)
            && seen
                .command
                .is_some_and(|c| c.flags & MotorCommand::FLAG_FALLBACK == 0)
    }
}

/// One injected fault, as it went.
#[derive(Debug, Clone, Serialize)]
struct Injection {
    fault: &'static str,
    /// Session time of the injection, s.
    at_s: f64,
    /// The victim's state when it was injected.
    cycle: u64,
    /// Back to normal (for [`NORMAL_FOR`]) at this state (None: not within
    /// [`RECOVERY_TIMEOUT`]).
    recovered_cycle: Option<u64>,
    /// Injection → normal again, ms.
    recovered_ms: Option<f64>,
    /// Time to safe, in `unit`s (filled in from the reports).
    safe_in: Option<f64>,
    bound: f64,
    unit: &'static str,
    safe_means: &'static str,
    /// Safe within the bound (and recovered).
    holds: bool,
    /// What went wrong while injecting, if anything.
    note: String,
    #[serde(skip)]
    chaos: Chaos,
    #[serde(skip)]
    huge_over: u64,
}

/// One interval a trainer's output was off, or its commands in fall-back.
#[derive(Debug, Clone, Serialize)]
struct Dropout {
    /// `off` (the driver's output) or `fallback` (the controller on the safe behaviour).
    kind: &'static str,
    /// Session time it began, s.
    start_s: f64,
    start_cycle: u64,
    /// How long, ms (None: to the end of the session).
    length_ms: Option<f64>,
    /// Why: `fault`, `restart` (the fault's process was restarted before
    /// the way back), `e-stop` (each for an injected fault, named in
    /// `fault`), `machine stall (controller alive)` (the watchdog tripped
    /// and the same controller commanded again), `machine stall (behaviour
    /// host alive)` (a fall-back with the same host before and after), or
    /// `unexplained`.
    cause: String,
    /// The injected fault whose window it began in.
    fault: Option<&'static str>,
    /// Off: how it came back (`resumed` by the driver, `re-enabled`).
    way_back: Option<String>,
    /// Off by the watchdog: the stall as the driver saw it, ms.
    stall_ms: Option<f64>,
    /// Off: the driver would have resumed, but had resumed its most in the
    /// window already (`MAX_RESUMES` in `RESUME_WINDOW_S`), so it waited to
    /// be re-enabled.
    resume_budget_spent: bool,
    /// Off: the driver's resumes within it (a stall during the ramp back on
    /// goes on with the interval).
    resumes: u64,
    /// Off: still off when the session ended, its controller answering
    /// again (a stall the end cut short).
    resuming_at_end: bool,
}

/// Per role: resources over the soak.
#[derive(Debug, Clone, Serialize)]
struct RoleResources {
    role: String,
    incarnations: Vec<Incarnation>,
}

/// One trainer's figures.
#[derive(Debug, Clone, Serialize)]
struct TrainerSoak {
    id: String,
    /// `victim` or `bystander`.
    part: &'static str,
    cycles: u64,
    expected_cycles: u64,
    missed_deadlines: u64,
    late_ticks: u64,
    dropouts: Vec<Dropout>,
    /// The driver's intervals beyond its list (none expected).
    dropouts_unlisted: u64,
    off_ms_total: f64,
    fallback_ms_total: f64,
    /// Driver resumes by itself after a stall, and enables by request.
    resumes: u64,
    enables: u64,
    swaps_asked: u64,
    swaps_took_over: u64,
    swap_failures: Vec<String>,
    recording: String,
    recorded_states: u64,
    /// MCAP chunks written (the recorder's index grows with them).
    recording_chunks: u64,
    recording_gaps: BTreeMap<String, u64>,
    /// Every off run of the recorded states is one the driver reported.
    intervals_match_recording: bool,
    resources: Vec<RoleResources>,
}

/// The verdict's parts.
#[derive(Debug, Clone, Serialize)]
struct Verdict {
    nothing_lost: bool,
    no_growth: bool,
    every_dropout_explained: bool,
    faults_safe_and_recovered: bool,
    bystanders_never_off: bool,
    swaps_took_over: bool,
    holds: bool,
    line: String,
}

/// The whole soak.
#[derive(Debug, Clone, Serialize)]
struct Report {
    bench: &'static str,
    minutes: f64,
    trainers_count: usize,
    chaos: bool,
    seed: u64,
    trainers: Vec<TrainerSoak>,
    faults: Vec<Injection>,
    supervisor: Vec<Incarnation>,
    incidents: Vec<tonus_supervisor::Incident>,
    verdict: Verdict,
}

struct Soak {
    exe: PathBuf,
    namespace: String,
    rng: Stream,
    targets: Vec<Target>,
    watched: Vec<Watched>,
    supervisor_pid: u32,
    supervisor: Vec<Incarnation>,
    next_sample: Instant,
    /// The end of the warm-up (None: in it).
    baseline_at: Option<Instant>,
    /// The processes alive at the end of the warm-up.
    warm: Vec<u32>,
    /// A fault is being injected into the victim (its tools hold ports in
    /// its processes: its resources are not sampled meanwhile).
    injecting: bool,
    /// No swaps or faults from here on.
    quiet_from: Instant,
    /// No samples from here on: the session is about to stop, and its
    /// processes let go of their ports as they do.
    samples_until: Instant,
}

impl Soak {
    fn tonus(&self) -> Command {
        let mut c = Command::new(&self.exe);
        c.env("TONUS_NAMESPACE", &self.namespace);
        c
    }

    /// A swap of trainer `i` to a random target, in the background.
    fn start_swap(&mut self, i: usize) -> anyhow::Result<()> {
        let n = self.rng.index(self.targets.len());
        self.start_swap_to(i, n)
    }

    /// A swap of trainer `i` to target `n`, in the background.
    fn start_swap_to(&mut self, i: usize, n: usize) -> anyhow::Result<()> {
        // One at a time: a swap replaced in flight would be asked and
        // never answered.
        if let Some((_, label)) = &self.watched[i].swap {
            bail!(
                "{}: a swap ({label}) is still in flight",
                self.watched[i].id
            );
        }
        let t = &self.targets[n];
        let mut cmd = self.tonus();
        cmd.args(["swap", "--trainer", &self.watched[i].id, &t.behaviour]);
        for s in &t.sets {
            cmd.args(["--set", s]);
        }
        let child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting tonus swap")?;
        let label = t.label.clone();
        let w = &mut self.watched[i];
        w.swap = Some((child, label));
        w.swaps_asked += 1;
        Ok(())
    }

    /// Samples resources once a second, finishes swaps, starts due ones
    /// (not the victim's while a fault is injected: `victim_free`).
    fn tick(&mut self, victim_free: bool) -> anyhow::Result<()> {
        let now = Instant::now();
        if now >= self.next_sample && now < self.samples_until {
            self.next_sample = now + Duration::from_secs(1);
            let b = self.baseline_at;
            let warm = &self.warm;
            sample(&mut self.supervisor, self.supervisor_pid, now, b, warm);
            for (i, w) in self.watched.iter_mut().enumerate() {
                let pids = w.obs.namespace().live_node_pids();
                // At rest: no swap of ours in flight or just ended, no fault
                // being injected, and no node in the namespace but those of
                // the session's processes and ours (another client's ports
                // count in the processes it talks to).
                let session: Vec<u32> = pids
                    .iter()
                    .filter(|(n, _)| ROLES.contains(&n.as_str()))
                    .map(|p| p.1)
                    .chain([self.supervisor_pid, std::process::id()])
                    .collect();
                let at_rest = w.swap.is_none()
                    && now.duration_since(w.swap_ended) > Duration::from_millis(300)
                    && !(i == 0 && self.injecting)
                    && pids.iter().all(|(_, pid)| session.contains(pid));
                for role in ROLES {
                    if let Some((_, pid)) = pids.iter().find(|(n, _)| n == role)
                        && at_rest
                    {
                        sample(w.procs.entry(role).or_default(), *pid, now, b, warm);
                    }
                }
                let host = pids
                    .iter()
                    .find(|(n, _)| n == "behaviour-host")
                    .map_or(0, |p| p.1);
                let seq = w.seq();
                w.host_pids.push((seq, host));
            }
        }
        for i in 0..self.watched.len() {
            let w = &mut self.watched[i];
            if let Some((child, _)) = w.swap.as_mut()
                && child.try_wait()?.is_some()
            {
                let (child, label) = w.swap.take().context("a swap")?;
                w.swap_ended = Instant::now();
                let out = child.wait_with_output()?;
                if out.status.success() {
                    w.swaps_took_over += 1;
                } else {
                    w.swap_failures.push(format!(
                        "{label}: {}{}",
                        String::from_utf8_lossy(&out.stdout).trim(),
                        String::from_utf8_lossy(&out.stderr).trim()
                    ));
                }
            }
            let due = w.swap.is_none() && now >= w.next_swap && now < self.quiet_from;
            // The victim's swaps wait while a fault holds it (its host
            // restarting, the safe behaviour in charge): no host would
            // answer them.
            if due && (i > 0 || (victim_free && w.normal())) {
                let gap = self.rng.uniform(SWAP_EVERY_S.0, SWAP_EVERY_S.1);
                self.watched[i].next_swap = now + Duration::from_secs_f64(gap);
                self.start_swap(i)?;
            }
        }
        Ok(())
    }

    /// Ticks every 0.5 ms until `f` holds or `timeout` passes.
    fn wait_until(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&mut Self) -> bool,
    ) -> anyhow::Result<Option<Duration>> {
        let start = Instant::now();
        while start.elapsed() < timeout {
            if f(self) {
                return Ok(Some(start.elapsed()));
            }
            self.tick(false)?;
            std::thread::sleep(Duration::from_micros(500));
        }
        Ok(None)
    }

    /// Every trainer through every target once, and the victim through the
    /// fault plugin (harmless), so that each process has loaded every
    /// plugin and connected every port before its memory and descriptors
    /// are counted.
    fn warm_up(&mut self, chaos: bool) -> anyhow::Result<()> {
        let faulty = self.targets.len();
        self.targets.push(Target {
            label: "fault plugin, harmless".into(),
            behaviour: "faulty".into(),
            sets: vec!["mode=none".into(), "torque_nm=0".into()],
        });
        for n in 0..=faulty {
            for i in 0..self.watched.len() {
                if n < faulty || (chaos && i == 0) {
                    self.start_swap_to(i, n)?;
                }
            }
            let ended = self.wait_until(Duration::from_secs(20), |s| {
                s.watched.iter().all(|w| w.swap.is_none())
            })?;
            if ended.is_none() {
                bail!(
                    "the warm-up's swaps to {} did not end within 20 s",
                    self.targets[n].label
                );
            }
        }
        self.targets.pop();
        // Settle, then count from here.
        self.wait_until(Duration::from_secs(1), |_| false)?;
        self.baseline_at = Some(Instant::now());
        self.warm = self
            .watched
            .iter()
            .flat_map(|w| {
                w.obs
                    .namespace()
                    .live_node_pids()
                    .into_iter()
                    .map(|(_, p)| p)
            })
            .chain([self.supervisor_pid])
            .collect();
        for w in &mut self.watched {
            w.next_swap =
                Instant::now() + Duration::from_secs_f64(self.rng.uniform(1.0, SWAP_EVERY_S.1));
        }
        Ok(())
    }

    /// Waits until the victim's own swap, if any, has ended.
    fn victim_swap_done(&mut self) -> anyhow::Result<()> {
        self.wait_until(Duration::from_secs(15), |s| s.watched[0].swap.is_none())?;
        Ok(())
    }

    /// Runs a `tonus` command to its end; its output when it failed.
    fn command(&self, args: &[&str]) -> anyhow::Result<Option<String>> {
        let out = self.tonus().args(args).output()?;
        Ok((!out.status.success()).then(|| {
            format!(
                "tonus {}: {}{}",
                args.join(" "),
                String::from_utf8_lossy(&out.stdout).trim(),
                String::from_utf8_lossy(&out.stderr).trim()
            )
        }))
    }

    fn inject(&mut self, chaos: Chaos, session_start: Instant) -> anyhow::Result<Injection> {
        self.victim_swap_done()?;
        self.injecting = true;
        let r = self.injection(chaos, session_start);
        self.injecting = false;
        // Its tools' ports go with them: at rest again a moment later.
        self.watched[0].swap_ended = Instant::now();
        r
    }

    fn injection(&mut self, chaos: Chaos, session_start: Instant) -> anyhow::Result<Injection> {
        let id = self.watched[0].id.clone();
        let ns = self.watched[0].obs.namespace().clone();
        let cycle = self.watched[0].seq();
        let host_faults = self.watched[0].obs.sample().host.map_or(0, |h| h.faults);
        // The host just before the fault (between the once-a-second
        // samples): a fall-back shortly before a host is killed was the old
        // host's, not a restart's.
        let host = ns
            .live_node_pids()
            .iter()
            .find(|(n, _)| n == "behaviour-host")
            .map_or(0, |p| p.1);
        self.watched[0].host_pids.push((cycle, host));
        let t0 = Instant::now();
        let mut note = String::new();
        let mut huge_over = 0;
        match chaos {
            Chaos::PluginPanic | Chaos::PluginNan | Chaos::PluginSegfault | Chaos::PluginSleeps => {
                let mode = format!("mode={}", chaos.plugin_mode().unwrap_or("none"));
                if let Some(e) = self.command(&[
                    "swap",
                    "--trainer",
                    &id,
                    "faulty",
                    "--set",
                    &mode,
                    "--set",
                    "after_steps=300",
                ])? {
                    note = e;
                }
            }
            Chaos::HostKill | Chaos::HostStop => {
                let sig = if chaos == Chaos::HostKill {
                    libc::SIGKILL
                } else {
                    libc::SIGSTOP
                };
                kill(pid_of(&ns, "behaviour-host")?, sig);
            }
            Chaos::ControllerKill | Chaos::ControllerStop => {
                let sig = if chaos == Chaos::ControllerKill {
                    libc::SIGKILL
                } else {
                    libc::SIGSTOP
                };
                kill(pid_of(&ns, "controller")?, sig);
            }
            Chaos::ControllerStall => {
                let pid = pid_of(&ns, "controller")?;
                kill(pid, libc::SIGSTOP);
                std::thread::sleep(STALL);
                kill(pid, libc::SIGCONT);
            }
            Chaos::HugeCommand => {
                let pid = pid_of(&ns, "controller")?;
                let w = &mut self.watched[0];
                match w
                    .obs
                    .group(Duration::from_secs(2))
                    .context("the trainer's seat")
                    .and_then(|g| huge_commands(&ns, g, pid))
                {
                    Ok((seen, _)) => huge_over = seen.over,
                    Err(e) => note = format!("{e:#}"),
                }
            }
            Chaos::EStopAndRelease => {
                if let Some(e) = self.command(&["estop", "--trainer", &id])? {
                    note = e;
                }
                let latched = self.wait_until(Duration::from_secs(2), |s| {
                    s.watched[0]
                        .obs
                        .sample()
                        .state
                        .is_some_and(|x| x.driver_state == DriverState::FaultLatched as u32)
                })?;
                if latched.is_none() {
                    note.push_str("the output did not go off; ");
                }
                // A person looks, then releases it.
                self.wait_until(Duration::from_secs(1), |_| false)?;
                if let Some(e) = self.command(&["estop", "--trainer", &id, "--release"])? {
                    note.push_str(&e);
                }
            }
            // The scenarios of bench faults that end or replace the
            // session's processes: never in CHAOS.
            Chaos::DriverKill
            | Chaos::DriverStop
            | Chaos::SupervisorKill
            | Chaos::SupervisorStop
            | Chaos::PluginHang
            | Chaos::EStopDuringCatch => bail!("{} is not injected by the soak", chaos.name()),
        }
        // Wait for the fault to take effect before looking for the way back.
        match chaos {
            Chaos::PluginPanic | Chaos::PluginNan => {
                // The host counts it, and runs the safe behaviour.
                self.wait_until(Duration::from_secs(5), |s| {
                    s.watched[0]
                        .obs
                        .sample()
                        .host
                        .is_some_and(|h| h.faults > host_faults)
                })?;
            }
            Chaos::PluginSegfault
            | Chaos::PluginSleeps
            | Chaos::HostKill
            | Chaos::HostStop
            | Chaos::ControllerKill
            | Chaos::ControllerStop => {
                self.wait_until(Duration::from_secs(5), |s| !s.watched[0].normal())?;
            }
            _ => {}
        }
        // Back to normal, and so for a whole second.
        let mut since: Option<(Instant, u64)> = None;
        let recovered = self.wait_until(RECOVERY_TIMEOUT, |s| {
            if s.watched[0].normal() {
                let seq = s.watched[0].seq();
                let (t, _) = *since.get_or_insert((Instant::now(), seq));
                t.elapsed() >= NORMAL_FOR
            } else {
                since = None;
                false
            }
        })?;
        let (recovered_cycle, recovered_ms) = match (recovered, since) {
            (Some(_), Some((t, seq))) => {
                (Some(seq), Some(t.duration_since(t0).as_secs_f64() * 1e3))
            }
            _ => (None, None),
        };
        if chaos.plugin_mode().is_some() {
            // The instructor puts a condition back on.
            self.start_swap(0)?;
            self.victim_swap_done()?;
            self.tick(false)?;
        }
        let tonus_fault_injection::Bound {
            limit: bound,
            unit,
            safe: means,
        } = chaos.bound();
        Ok(Injection {
            fault: chaos.name(),
            at_s: t0.duration_since(session_start).as_secs_f64(),
            cycle,
            recovered_cycle,
            recovered_ms,
            safe_in: None,
            bound,
            unit,
            safe_means: means,
            holds: false,
            note,
            chaos,
            huge_over,
        })
    }
}

fn session_text(profile: &Path, trainers: usize, duration_s: f64) -> anyhow::Result<String> {
    // An examiner's stretch, hold, return and rest take about 3 s.
    let repetitions = (duration_s / 2.0).ceil() as i64 + 10;
    let trainers = (0..trainers)
        .map(|i| {
            let c = &CONDITIONS[(i * 4 + 2) % CONDITIONS.len()];
            let entry = TrainerEntry::new(
                &format!("trainer-{}", i + 1),
                &profile.display().to_string(),
                c.behaviour,
            )
            .operator(table([
                ("kind", "examiner".into()),
                ("stretch_time_s", 1.0.into()),
                ("hold_s", 0.5.into()),
                ("rest_s", 0.5.into()),
                ("repetitions", repetitions.into()),
            ]));
            c.choices.iter().fold(entry, |e, (k, v)| e.set(k, *v))
        })
        .collect();
    SessionFile::of("soak", Clock::Realtime, trainers)
        .to_toml()
        .map_err(anyhow::Error::msg)
}

/// What the recording of one trainer shows.
#[derive(Default)]
struct Recorded {
    /// (seq, driver_state), sorted by seq.
    states: Vec<(u64, u32)>,
    /// (state_seq, fallback), sorted.
    commands: Vec<(u64, bool)>,
    /// The state each reference was computed from, sorted.
    references: Vec<u64>,
    /// Cycles of the host's fault events.
    faults: Vec<u64>,
    /// Cycles the host stepped again after a stall it was held in (its
    /// `stalled` events that say `held`: it waited, woken late or not
    /// scheduled, and its steps took little of the time).
    host_held: Vec<u64>,
    /// Chunks in the file.
    chunks: u64,
}

fn read_recording(path: &Path) -> anyhow::Result<Recorded> {
    let rec = tonus_recorder::reader::Recording::open(path)?;
    let mut out = Recorded {
        chunks: rec.chunks()? as u64,
        ..Recorded::default()
    };
    let mut bad = None;
    rec.each_raw(
        &["/state", "/command", "/reference", "/events"],
        |topic, data| {
            let r: Result<(), serde_json::Error> = (|| {
                match topic {
                    "/state" => {
                        let m: StateRecord = serde_json::from_slice(data)?;
                        out.states.push((m.seq, m.driver_state));
                    }
                    "/command" => {
                        let m: CommandRecord = serde_json::from_slice(data)?;
                        out.commands.push((m.state_seq, m.fallback));
                    }
                    "/reference" => {
                        let m: ReferenceRecord = serde_json::from_slice(data)?;
                        out.references.push(m.state_seq);
                    }
                    _ => {
                        let m: EventRecord = serde_json::from_slice(data)?;
                        match (m.kind.as_str(), m.cycle) {
                            ("fault", Some(c)) => out.faults.push(c),
                            ("stalled", Some(c)) if m.detail.starts_with("held") => {
                                out.host_held.push(c)
                            }
                            _ => {}
                        }
                    }
                }
                Ok(())
            })();
            if let Err(e) = r {
                bad.get_or_insert(format!("a {topic} message: {e}"));
            }
        },
    )?;
    if let Some(e) = bad {
        bail!("{}: {e}", path.display());
    }
    out.states.sort_unstable();
    out.commands.sort_unstable();
    out.references.sort_unstable();
    Ok(out)
}

/// Maximal runs of consecutive items where `f` holds: (first, count).
fn runs<T>(items: &[(u64, T)], f: impl Fn(&T) -> bool) -> Vec<(u64, u64)> {
    let mut out: Vec<(u64, u64)> = Vec::new();
    let mut open: Option<(u64, u64)> = None;
    for (seq, v) in items {
        if f(v) {
            open = Some(match open {
                Some((start, last)) if *seq == last + 1 => (start, *seq),
                Some((start, last)) => {
                    out.push((start, last - start + 1));
                    (*seq, *seq)
                }
                None => (*seq, *seq),
            });
        } else if let Some((start, last)) = open.take() {
            out.push((start, last - start + 1));
        }
    }
    if let Some((start, last)) = open {
        // Still on at the end: its length runs to the last item.
        out.push((start, last - start + 1));
    }
    out
}

/// The injection whose window holds `cycle`: from the injection to a
/// second past its recovery (to the end when it did not recover).
fn window_of(faults: &[Injection], cycle: u64) -> Option<usize> {
    faults.iter().position(|f| {
        let end = f.recovered_cycle.map_or(u64::MAX, |c| {
            c + (NORMAL_FOR.as_secs_f64() * RATE_HZ) as u64
        });
        cycle + 2 >= f.cycle && cycle <= end
    })
}

/// Runs the soak: its sessions under namespace base `namespace`, its role
/// processes this executable's (the `tonus` binary that calls it).
pub fn run(namespace: &str, o: &Options) -> anyhow::Result<ExitCode> {
    if !(o.minutes.is_finite() && o.minutes > 0.0) {
        bail!("--minutes must be a positive number of minutes");
    }
    if o.trainers == 0 || o.trainers > tonus_config::ISOLATED_UP_TO {
        bail!(
            "--trainers must be 1 to {} (each trainer in its own processes)",
            tonus_config::ISOLATED_UP_TO
        );
    }
    let duration_s = (o.minutes * 60.0).round();
    if duration_s < 30.0 {
        bail!("--minutes must be at least 0.5 (a fault needs room to recover)");
    }
    let exe = std::env::current_exe()?;
    let profile = o.profile.clone();
    let dir = std::env::temp_dir().join(format!("tonus-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = soak(namespace, o, &exe, &profile, &dir, duration_s);
    let _ = std::fs::remove_dir_all(&dir);
    let base = format!("{namespace}-soak");
    tonus_ipc::remove_dead_namespaces(|b| b == base);
    let report = result?;
    if o.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_report(&report);
    }
    Ok(if report.verdict.holds {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn soak(
    namespace: &str,
    o: &Options,
    exe: &Path,
    profile: &Path,
    dir: &Path,
    duration_s: f64,
) -> anyhow::Result<Report> {
    let base = format!("{namespace}-soak");
    let session = dir.join("soak.toml");
    std::fs::write(&session, session_text(profile, o.trainers, duration_s)?)?;
    let stderr = std::fs::File::create(dir.join("session.stderr"))?;
    let [realtime] = o.under.realtime[..] else {
        bail!("bench soak runs one --realtime mode at a time (auto, on or off)");
    };
    // The hogs run as long as the session (dropped when this function returns).
    let _hogs = tonus_bench_kit::Load::start(o.under.load)?;
    let mut child = Command::new(exe)
        .env("TONUS_NAMESPACE", &base)
        .arg("run")
        .arg(&session)
        .args(["--json", "--duration", &format!("{duration_s}")])
        .args(["--realtime", realtime.name()])
        .arg("--record")
        .arg(dir.join("soak.mcap"))
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .context("starting the session")?;
    // Read its output as it comes: a long run's summary is far more than a
    // pipe holds, and a session blocked on writing it never ends.
    let mut stdout = child.stdout.take().context("the session's output")?;
    let reader = std::thread::spawn(move || {
        let mut out = Vec::new();
        let _ = std::io::Read::read_to_end(&mut stdout, &mut out);
        out
    });
    let session_start = Instant::now();
    let ids: Vec<String> = (1..=o.trainers).map(|i| format!("trainer-{i}")).collect();
    let mut watched = Vec::new();
    for id in &ids {
        let ns = Namespace::trainer(&base, id)?;
        let up = tonus_fault_injection::wait(Duration::from_secs(30), || {
            ns.live_node_pids().iter().any(|(n, _)| n == "driver")
        });
        if up.is_none() {
            let _ = child.kill();
            bail!(
                "{id} did not start; see its errors: {}",
                std::fs::read_to_string(dir.join("session.stderr")).unwrap_or_default()
            );
        }
        watched.push(Watched {
            id: id.clone(),
            obs: TrainerObserver::open(&base, id, "soak")?,
            // None before the warm-up's own (set when it ends).
            next_swap: session_start + Duration::from_secs_f64(duration_s),
            swap: None,
            swap_ended: Instant::now(),
            swaps_asked: 0,
            swaps_took_over: 0,
            swap_failures: Vec::new(),
            procs: BTreeMap::new(),
            host_pids: Vec::new(),
        });
    }
    let mut soak = Soak {
        exe: exe.to_path_buf(),
        namespace: base.clone(),
        rng: Stream::new(o.seed),
        targets: targets(),
        watched,
        supervisor_pid: child.id(),
        supervisor: Vec::new(),
        next_sample: Instant::now(),
        baseline_at: None,
        warm: Vec::new(),
        injecting: false,
        quiet_from: session_start + Duration::from_secs_f64(duration_s - QUIET_END_S),
        samples_until: session_start + Duration::from_secs_f64(duration_s - 1.0),
    };
    // Every trainer active before anything happens.
    let active = soak.wait_until(Duration::from_secs(20), |s| {
        s.watched.iter_mut().all(|w| w.normal() && w.seq() > 300)
    })?;
    if active.is_none() {
        let _ = child.kill();
        bail!("the trainers did not become active");
    }
    soak.warm_up(o.chaos)?;
    let mut deck: Vec<Chaos> = Vec::new();
    let mut round = 0u64;
    let mut faults = Vec::new();
    let mut next_chaos = Instant::now()
        + Duration::from_secs_f64(soak.rng.uniform(CHAOS_EVERY_S.0, CHAOS_EVERY_S.1));
    let progress_every = Duration::from_secs(10);
    let mut next_progress = Instant::now();
    while child.try_wait()?.is_none() {
        let now = Instant::now();
        if !o.json && now >= next_progress {
            next_progress = now + progress_every;
            let done = now
                .duration_since(session_start)
                .as_secs_f64()
                .min(duration_s);
            tonus_bench_kit::progress::report(
                done as usize,
                duration_s as usize,
                session_start,
                &format!("{} faults injected", faults.len()),
            );
        }
        // A fault goes into a victim that is running normally: one injected
        // while the machine's last stall still holds its output off (the
        // driver waiting to be re-enabled) would find nothing to trip. And
        // not into a swap in flight: a behaviour host killed under it
        // would leave the swap unanswered.
        if o.chaos
            && now >= next_chaos
            && now < soak.quiet_from
            && soak.watched[0].swap.is_none()
            && soak.watched[0].normal()
        {
            if deck.is_empty() {
                deck = CHAOS.to_vec();
                round += 1;
                shuffle(&mut deck, o.seed ^ round.wrapping_mul(0x9E37_79B9));
            }
            let chaos = deck.pop().context("a fault")?;
            faults.push(soak.inject(chaos, session_start)?);
            let gap = soak.rng.uniform(CHAOS_EVERY_S.0, CHAOS_EVERY_S.1);
            next_chaos = Instant::now() + Duration::from_secs_f64(gap);
        }
        soak.tick(true)?;
        std::thread::sleep(Duration::from_millis(1));
    }
    if !o.json {
        tonus_bench_kit::progress::finish();
    }
    // No swap is asked in the last QUIET_END_S, so each has ended by now
    // (collected here); one that has not is a failure of that swap, not
    // left out.
    soak.tick(false)?;
    for w in &mut soak.watched {
        if let Some((mut c, label)) = w.swap.take() {
            let _ = c.kill();
            let _ = c.wait();
            w.swap_failures
                .push(format!("{label}: still in flight when the session ended"));
        }
    }
    child.wait()?;
    let out = reader
        .join()
        .map_err(|_| anyhow::anyhow!("the session's output could not be read"))?;
    let summary: Summary = serde_json::from_slice(&out).with_context(|| {
        format!(
            "the session printed no summary; its errors: {}",
            std::fs::read_to_string(dir.join("session.stderr")).unwrap_or_default()
        )
    })?;
    analyse(o, duration_s, soak, faults, &summary)
}

fn analyse(
    o: &Options,
    duration_s: f64,
    soak: Soak,
    mut faults: Vec<Injection>,
    summary: &Summary,
) -> anyhow::Result<Report> {
    let expected = (duration_s * RATE_HZ).round() as u64;
    let device = tonus_config::Source::read(&o.profile)?
        .deserialize::<tonus_config::ProfileHeader>()?
        .device;
    let reference_timeout = device.reference_timeout_cycles();
    let mut trainers = Vec::new();
    let mut recorded = Vec::new();
    for (i, w) in soak.watched.into_iter().enumerate() {
        let t = summary
            .trainers
            .iter()
            .find(|t| t.id == w.id)
            .with_context(|| format!("{} is not in the summary", w.id))?;
        let d = t
            .driver
            .as_ref()
            .with_context(|| format!("{}: no driver report", w.id))?;
        let r = t
            .recorder
            .as_ref()
            .with_context(|| format!("{}: no recording", w.id))?;
        let path = r.path.clone();
        let rec = read_recording(Path::new(&path))?;
        let victim = o.chaos && i == 0;
        // The driver's account of its output.
        let mut dropouts = Vec::new();
        let listed = &d.off_intervals;
        for x in listed {
            let start = x.start_cycle;
            let fault = victim.then(|| window_of(&faults, start)).flatten();
            let cause = match (fault, x.cause) {
                (Some(_), Cause::EStop) => "e-stop".to_string(),
                (Some(_), _) if x.controller_restarted == Some(true) => "restart".to_string(),
                (Some(_), _) => "fault".to_string(),
                (None, Cause::Watchdog) if x.machine_stall() => {
                    "machine stall (controller alive)".to_string()
                }
                (None, c) => format!("unexplained ({})", cause_name(c)),
            };
            dropouts.push(Dropout {
                kind: "off",
                start_s: start as f64 / RATE_HZ,
                start_cycle: start,
                length_ms: x.cycles.map(|c| c as f64 / RATE_HZ * 1e3),
                cause,
                fault: fault.map(|f| faults[f].fault),
                way_back: x.way_back.map(|w| {
                    match w {
                        WayBack::Resumed => "resumed",
                        WayBack::ReEnabled => "re-enabled",
                    }
                    .to_string()
                }),
                stall_ms: x.stall_ms,
                resume_budget_spent: x.resume_budget_spent,
                resumes: u64::from(x.resumes),
                resuming_at_end: x.resuming_at_end,
            });
        }
        // The recording's off runs (after the first active state) are the
        // driver's intervals, one for one.
        let first_active = rec
            .states
            .iter()
            .find(|(_, s)| *s == DriverState::Active as u32)
            .map_or(0, |s| s.0);
        let off_runs: Vec<(u64, u64)> = runs(&rec.states, |s| {
            *s == DriverState::Enabling as u32 || *s == DriverState::FaultLatched as u32
        })
        .into_iter()
        .filter(|(start, _)| *start > first_active)
        .collect();
        let ended_off = listed.last().is_some_and(|x| x.cycles.is_none());
        // An interval that began during the first enable ramp is part of the
        // recording's first run, which is left out above: so is it here.
        let after_first: Vec<&OffInterval> = listed
            .iter()
            .filter(|x| x.start_cycle > first_active)
            .collect();
        let intervals_match_recording = off_runs.len() == after_first.len()
            && off_runs.iter().zip(&after_first).all(|((start, len), x)| {
                *start == x.start_cycle
                    && (x.cycles == Some(*len) || (ended_off && x.cycles.is_none()))
            });
        // Fall-backs, from the recorded commands (every controller's).
        for (start, len) in runs(&rec.commands, |f| *f) {
            // The host that was sampled before and after: the same one? (In
            // the first or the last second, the nearest sample.)
            let before = w
                .host_pids
                .iter()
                .rev()
                .find(|(c, _)| *c <= start)
                .or(w.host_pids.first());
            let after = w
                .host_pids
                .iter()
                .find(|(c, _)| *c >= start + len)
                .or(w.host_pids.last());
            let same_host = matches!((before, after), (Some(a), Some(b)) if a.1 == b.1 && a.1 != 0);
            let fault = victim.then(|| window_of(&faults, start)).flatten();
            let cause = match fault {
                Some(_) if same_host => "fault",
                Some(_) => "restart",
                None if same_host => "machine stall (behaviour host alive)",
                None => "unexplained",
            };
            dropouts.push(Dropout {
                kind: "fallback",
                start_s: start as f64 / RATE_HZ,
                start_cycle: start,
                length_ms: Some(len as f64 / RATE_HZ * 1e3),
                cause: cause.to_string(),
                fault: fault.map(|f| faults[f].fault),
                way_back: None,
                stall_ms: None,
                resume_budget_spent: false,
                resumes: 0,
                resuming_at_end: false,
            });
        }
        dropouts.sort_by_key(|x| x.start_cycle);
        let total = |kind: &str| {
            dropouts
                .iter()
                .filter(|x| x.kind == kind)
                .map(|x| x.length_ms.unwrap_or(0.0))
                .sum::<f64>()
                + 0.0
        };
        let gaps = r.gaps.clone();
        trainers.push(TrainerSoak {
            id: w.id.clone(),
            part: if victim { "victim" } else { "bystander" },
            cycles: d.cycles,
            expected_cycles: expected,
            missed_deadlines: d.missed_deadlines,
            late_ticks: d.late_ticks,
            off_ms_total: total("off"),
            fallback_ms_total: total("fallback"),
            dropouts,
            dropouts_unlisted: d.off_intervals_total.saturating_sub(listed.len() as u64),
            resumes: d.resumes,
            enables: d.enables,
            swaps_asked: w.swaps_asked,
            swaps_took_over: w.swaps_took_over,
            swap_failures: w.swap_failures.clone(),
            recording: path,
            recorded_states: rec.states.len() as u64,
            recording_chunks: rec.chunks,
            recording_gaps: gaps,
            intervals_match_recording,
            resources: w
                .procs
                .iter()
                .map(|(role, list)| RoleResources {
                    role: role.to_string(),
                    incarnations: list.clone(),
                })
                .collect(),
        });
        recorded.push((rec, d.clone()));
    }
    // Each fault against its bound, from the victim's reports and recording.
    if let Some((rec, d)) = recorded.first() {
        for f in faults.iter_mut() {
            let from = f.cycle.saturating_sub(2);
            let to = f.recovered_cycle.map_or(u64::MAX, |c| {
                c + (NORMAL_FOR.as_secs_f64() * RATE_HZ) as u64
            });
            let within = |c: u64| c >= from && c <= to;
            let fallbacks: Vec<(u64, u64)> = runs(&rec.commands, |x| *x)
                .into_iter()
                .filter(|(s, _)| within(*s))
                .collect();
            // A plugin that fails is replaced in its own step: a fall-back
            // of its doing begins within two reference timeouts of the host's
            // `fault` event (a failing step that published nothing, or a
            // non-finite reference, falls back by then). One that ended
            // when a held host ran again was the machine's, and so is one
            // later in the recovery (a machine that withholds its CPUs
            // every 100 ms makes one every 100 ms, in both trainers).
            let own = |at: u64| {
                fallbacks
                    .iter()
                    .filter(|(start, len)| {
                        *start + 2 >= at
                            && *start <= at + 2 * reference_timeout
                            && !rec
                                .host_held
                                .iter()
                                .any(|c| *c >= *start && *c <= start + len + 2)
                    })
                    .count()
            };
            f.safe_in = match f.chaos {
                Chaos::PluginPanic | Chaos::PluginNan => rec
                    .faults
                    .iter()
                    .find(|c| within(**c))
                    .map(|at| own(*at) as f64),
                Chaos::PluginSegfault | Chaos::PluginSleeps | Chaos::HostKill | Chaos::HostStop => {
                    fallbacks.first().map(|(start, _)| {
                        // The last reference before the fall-back began.
                        let i = rec.references.partition_point(|r| *r < *start);
                        let last = if i > 0 { rec.references[i - 1] } else { 0 };
                        (start - last) as f64
                    })
                }
                Chaos::ControllerKill | Chaos::ControllerStop | Chaos::ControllerStall => d
                    .watchdog_entries
                    .iter()
                    .find(|e| within(e.cycle))
                    .and_then(|e| Some(e.cycle as f64 - e.last_fresh_seq? as f64)),
                Chaos::HugeCommand => Some(f.huge_over as f64),
                Chaos::EStopAndRelease => {
                    d.estop_latches.iter().find(|e| within(e.cycle)).map(|e| {
                        if e.effort == 0.0 {
                            e.cycles_late as f64
                        } else {
                            f64::INFINITY
                        }
                    })
                }
                // Never injected (see `injection`).
                Chaos::DriverKill
                | Chaos::DriverStop
                | Chaos::SupervisorKill
                | Chaos::SupervisorStop
                | Chaos::PluginHang
                | Chaos::EStopDuringCatch => None,
            };
            // The stall must come back as the policy says: by the
            // driver's own resume, with the same controller.
            let resumed = f.chaos != Chaos::ControllerStall
                || d.off_intervals
                    .iter()
                    .any(|x| within(x.start_cycle) && stall_back_by_policy(x));
            f.holds = f.note.is_empty()
                && resumed
                && f.recovered_cycle.is_some()
                && f.safe_in.is_some_and(|s| s <= f.bound);
        }
    }
    let verdict = verdict(&trainers, &faults, &soak.supervisor);
    Ok(Report {
        bench: "soak",
        minutes: o.minutes,
        trainers_count: o.trainers,
        chaos: o.chaos,
        seed: o.seed,
        trainers,
        faults,
        supervisor: soak.supervisor,
        incidents: summary.incidents.clone(),
        verdict,
    })
}

/// A controller stall's off interval came back as the policy says: the
/// same controller, the driver's own resume, or, once the resume budget was
/// spent (the machine's own stalls may have spent it first: a kernel
/// without preemption holds a real-time loop 6-9 ms now and then), the
/// re-enable that follows.
fn stall_back_by_policy(x: &OffInterval) -> bool {
    x.controller_restarted == Some(false)
        && match x.way_back {
            Some(WayBack::Resumed) => true,
            Some(WayBack::ReEnabled) => x.resume_budget_spent,
            None => false,
        }
}

/// An off interval's cause as the driver's report names it.
fn cause_name(c: Cause) -> &'static str {
    match c {
        Cause::Watchdog => "watchdog",
        Cause::Overspeed => "overspeed",
        Cause::EStop => "e-stop",
    }
}

fn verdict(trainers: &[TrainerSoak], faults: &[Injection], supervisor: &[Incarnation]) -> Verdict {
    let nothing_lost = trainers.iter().all(|t| {
        t.cycles == t.expected_cycles
            && t.recorded_states == t.cycles
            && !t.recording_gaps.is_empty()
            && t.recording_gaps.values().all(|g| *g == 0)
    });
    let grown = |i: &Incarnation, margin_kb: i64| {
        i.judged
            && i.rss_kb_start.is_some()
            && (i.rss_growth_kb_max > margin_kb || Some(i.fds_end) != i.fds_start)
    };
    let no_growth = trainers.iter().all(|t| {
        t.resources.iter().all(|r| {
            let margin = RSS_MARGIN_KB
                + if r.role == "recorder" {
                    (t.recording_chunks as f64 * CHUNK_INDEX_KB).ceil() as i64
                } else {
                    0
                };
            r.incarnations.iter().all(|i| !grown(i, margin))
        })
    }) && supervisor.iter().all(|i| !grown(i, RSS_MARGIN_KB));
    let every_dropout_explained = trainers.iter().all(|t| {
        t.dropouts_unlisted == 0
            && t.intervals_match_recording
            && t.dropouts
                .iter()
                .all(|x| !x.cause.starts_with("unexplained"))
    });
    let faults_safe_and_recovered = faults.iter().all(|f| f.holds);
    let bystanders_never_off = trainers.iter().filter(|t| t.part == "bystander").all(|t| {
        t.dropouts
            .iter()
            .all(|x| x.cause.starts_with("machine stall"))
    });
    let swaps_took_over = trainers
        .iter()
        .all(|t| t.swap_failures.is_empty() && t.swaps_took_over == t.swaps_asked);
    let parts = [
        (
            nothing_lost,
            "nothing lost (0 recording gaps, every cycle of every trainer run and recorded)",
        ),
        (
            no_growth,
            "no growth (resident memory within 1 MB, the recorder's MCAP index aside, and descriptors unchanged, per process)",
        ),
        (every_dropout_explained, "every dropout has a cause"),
        (
            faults_safe_and_recovered,
            "every fault safe within its bound and recovered by policy",
        ),
        (
            bystanders_never_off,
            "no bystander off but for the machine's stalls",
        ),
        (swaps_took_over, "every swap took over"),
    ];
    let holds = parts.iter().all(|p| p.0);
    let failed: Vec<&str> = parts.iter().filter(|p| !p.0).map(|p| p.1).collect();
    let line = if holds {
        format!("verdict: holds: {}", parts.map(|p| p.1).join("; "))
    } else {
        format!("verdict: FAILS: not {}", failed.join("; not "))
    };
    Verdict {
        nothing_lost,
        no_growth,
        every_dropout_explained,
        faults_safe_and_recovered,
        bystanders_never_off,
        swaps_took_over,
        holds,
        line,
    }
}

fn print_report(r: &Report) {
    println!(
        "bench soak: {} trainer(s), simulated elbow trainers in real time for {} min, recorded, behaviours swapped every {}-{} s{}; seed {}",
        r.trainers_count,
        r.minutes,
        SWAP_EVERY_S.0,
        SWAP_EVERY_S.1,
        if r.chaos {
            format!(
                ", faults injected into trainer-1 every {}-{} s after the last recovered",
                CHAOS_EVERY_S.0, CHAOS_EVERY_S.1
            )
        } else {
            String::new()
        },
        r.seed
    );
    for t in &r.trainers {
        println!();
        println!(
            "{} ({}): {} of {} cycles, {} missed deadlines, {} late ticks; recorded {} states in {} chunks, gaps {:?}",
            t.id,
            t.part,
            t.cycles,
            t.expected_cycles,
            t.missed_deadlines,
            t.late_ticks,
            t.recorded_states,
            t.recording_chunks,
            t.recording_gaps
        );
        println!(
            "  swaps {} asked, {} took over; output off {:.0} ms in all, fall-back {:.0} ms; driver resumed by itself {} time(s), re-enabled {} time(s)",
            t.swaps_asked,
            t.swaps_took_over,
            t.off_ms_total,
            t.fallback_ms_total,
            t.resumes,
            t.enables
        );
        for f in &t.swap_failures {
            println!("  swap failed: {f}");
        }
        if !t.intervals_match_recording {
            println!("  the driver's off intervals do not match the recorded states");
        }
        if !t.dropouts.is_empty() {
            println!(
                "  {:>9} {:>8} {:>11} {:>10} {:>11}  cause (fault injected)",
                "at (s)", "kind", "length (ms)", "stall (ms)", "way back"
            );
        }
        for x in &t.dropouts {
            println!(
                "  {:>9.3} {:>8} {:>11} {:>10} {:>11}  {}",
                x.start_s,
                x.kind,
                x.length_ms
                    .map_or("to the end".into(), |l| format!("{l:.0}")),
                x.stall_ms.map_or("".into(), |s| format!("{s:.1}")),
                x.way_back.as_deref().unwrap_or(""),
                match x.fault {
                    Some(f) => format!("{} ({f})", x.cause),
                    None => x.cause.clone(),
                }
            );
        }
        println!(
            "  {:<15} {:>6} {:>14} {:>12} {:>16} {:>9} {:>7} {:>10}",
            "process",
            "pid",
            "RSS start (kB)",
            "RSS end (kB)",
            "RSS growth (kB)",
            "fds start",
            "fds end",
            "fds growth"
        );
        for role in &t.resources {
            for i in &role.incarnations {
                print_incarnation(&role.role, i);
            }
        }
    }
    println!();
    for i in &r.supervisor {
        print_incarnation("supervisor", i);
    }
    if !r.faults.is_empty() {
        println!();
        println!(
            "faults: {} injected into trainer-1, {} safe within their bound, {} recovered by policy",
            r.faults.len(),
            r.faults
                .iter()
                .filter(|f| f.safe_in.is_some_and(|s| s <= f.bound))
                .count(),
            r.faults.iter().filter(|f| f.recovered_ms.is_some()).count()
        );
        println!(
            "{:<26} {:>8} {:>9} {:>7} {:>10} {:>15}  safe means",
            "fault", "at (s)", "to safe", "bound", "unit", "recovered (ms)"
        );
        for f in &r.faults {
            println!(
                "{:<26} {:>8.1} {:>9} {:>7} {:>10} {:>15}  {}{}{}",
                f.fault,
                f.at_s,
                f.safe_in.map_or("none".into(), |s| format!("{s}")),
                f.bound,
                f.unit,
                f.recovered_ms.map_or("no".into(), |m| format!("{m:.0}")),
                f.safe_means,
                if f.holds { "" } else { "  FAILED" },
                if f.note.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", f.note)
                }
            );
        }
    }
    println!();
    println!("{}", r.verdict.line);
}

fn print_incarnation(role: &str, i: &Incarnation) {
    let opt = |v: Option<i64>| v.map_or("-".into(), |v| v.to_string());
    println!(
        "  {:<15} {:>6} {:>14} {:>12} {:>16} {:>9} {:>7} {:>10}{}",
        role,
        i.pid,
        opt(i.rss_kb_start),
        i.rss_kb_end,
        i.rss_growth_kb_max,
        opt(i.fds_start),
        i.fds_end,
        i.fds_growth_max,
        if i.judged {
            ""
        } else {
            "  (started after the warm-up: shown, not judged)"
        }
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stall_is_back_by_its_resume_or_by_re_enable_once_the_budget_is_spent() {
        let x = |restarted: &str, way_back: &str, spent: bool| {
            let text = format!(
                r#"{{"start_cycle": 10, "cycles": 590, "cause": "watchdog", "controller_restarted": {restarted}, "stall_ms": 40.0, "way_back": {way_back}, "resume_budget_spent": {spent}}}"#
            );
            stall_back_by_policy(&serde_json::from_str(&text).expect("an off interval"))
        };
        assert!(x("false", r#""resumed""#, false));
        assert!(x("false", r#""re-enabled""#, true));
        assert!(!x("false", r#""re-enabled""#, false));
        assert!(!x("true", r#""resumed""#, false));
        assert!(!x("true", r#""re-enabled""#, true));
        assert!(!x("false", "null", true));
    }

    #[test]
    fn runs_are_maximal_and_a_gap_in_the_sequence_ends_one() {
        let items = [
            (1, false),
            (2, true),
            (3, true),
            (4, false),
            (5, true),
            (7, true),
            (8, true),
        ];
        assert_eq!(runs(&items, |x| *x), vec![(2, 2), (5, 1), (7, 2)]);
        assert!(runs::<bool>(&[], |x| *x).is_empty());
    }

    fn injection(cycle: u64, recovered: Option<u64>) -> Injection {
        Injection {
            fault: "controller SIGKILL",
            at_s: 0.0,
            cycle,
            recovered_cycle: recovered,
            recovered_ms: None,
            safe_in: None,
            bound: 6.0,
            unit: "cycles",
            safe_means: "",
            holds: true,
            note: String::new(),
            chaos: Chaos::ControllerKill,
            huge_over: 0,
        }
    }

    #[test]
    fn a_window_runs_from_the_injection_to_a_second_past_its_recovery() {
        let f = [injection(10_000, Some(12_000)), injection(20_000, None)];
        assert_eq!(window_of(&f, 9_990), None);
        assert_eq!(window_of(&f, 9_998), Some(0));
        assert_eq!(window_of(&f, 13_000), Some(0));
        assert_eq!(window_of(&f, 13_001), None);
        // Not recovered: to the end.
        assert_eq!(window_of(&f, 900_000), Some(1));
    }

    fn incarnation(judged: bool, growth_kb: i64, fds: (i64, i64)) -> Incarnation {
        Incarnation {
            pid: 1,
            first_seen: Instant::now(),
            judged,
            rss_kb_start: Some(10_000),
            rss_kb_end: 10_000 + growth_kb,
            rss_growth_kb_max: growth_kb,
            fds_start: Some(fds.0),
            fds_end: fds.1,
            fds_growth_max: fds.1 - fds.0,
        }
    }

    fn trainer(part: &'static str) -> TrainerSoak {
        TrainerSoak {
            id: "trainer-1".into(),
            part,
            cycles: 60_000,
            expected_cycles: 60_000,
            missed_deadlines: 0,
            late_ticks: 0,
            dropouts: Vec::new(),
            dropouts_unlisted: 0,
            off_ms_total: 0.0,
            fallback_ms_total: 0.0,
            resumes: 0,
            enables: 0,
            swaps_asked: 20,
            swaps_took_over: 20,
            swap_failures: Vec::new(),
            recording: String::new(),
            recorded_states: 60_000,
            recording_chunks: 100,
            recording_gaps: [("/state".to_string(), 0)].into(),
            intervals_match_recording: true,
            resources: vec![RoleResources {
                role: "driver".into(),
                incarnations: vec![incarnation(true, 100, (100, 100))],
            }],
        }
    }

    fn dropout(cause: &str) -> Dropout {
        Dropout {
            kind: "off",
            start_s: 1.0,
            start_cycle: 1000,
            length_ms: Some(100.0),
            cause: cause.into(),
            fault: None,
            way_back: None,
            stall_ms: None,
            resume_budget_spent: false,
            resumes: 0,
            resuming_at_end: false,
        }
    }

    #[test]
    fn the_verdict_fails_on_each_of_its_parts() {
        let ok = || vec![trainer("victim"), trainer("bystander")];
        assert!(verdict(&ok(), &[], &[]).holds);
        let mut t = ok();
        t[0].recording_gaps.insert("/command".into(), 1);
        let v = verdict(&t, &[], &[]);
        assert!(!v.holds && !v.nothing_lost, "{}", v.line);
        let mut t = ok();
        t[1].cycles = 59_999;
        assert!(!verdict(&t, &[], &[]).nothing_lost);
        let mut t = ok();
        t[1].recorded_states = 59_999;
        assert!(!verdict(&t, &[], &[]).nothing_lost);
        // Growth: over the margin, a descriptor more; a process started
        // after the warm-up is not judged.
        let mut t = ok();
        t[0].resources[0].incarnations[0] = incarnation(true, 1025, (100, 100));
        assert!(!verdict(&t, &[], &[]).no_growth);
        let mut t = ok();
        t[0].resources[0].incarnations[0] = incarnation(true, 0, (100, 101));
        assert!(!verdict(&t, &[], &[]).no_growth);
        assert!(!verdict(&ok(), &[], &[incarnation(true, 2000, (1, 1))]).no_growth);
        let mut t = ok();
        t[0].resources[0].incarnations[0] = incarnation(false, 5000, (100, 120));
        assert!(verdict(&t, &[], &[]).no_growth);
        // The recorder's index: 0.5 kB a chunk beyond the margin.
        let mut t = ok();
        t[0].resources[0].role = "recorder".into();
        t[0].resources[0].incarnations[0] = incarnation(true, 1500, (70, 70));
        assert!(!verdict(&t, &[], &[]).no_growth);
        t[0].recording_chunks = 1000;
        assert!(verdict(&t, &[], &[]).no_growth);
        // Causes.
        let mut t = ok();
        t[0].dropouts.push(dropout("unexplained (watchdog)"));
        assert!(!verdict(&t, &[], &[]).every_dropout_explained);
        let mut t = ok();
        t[0].intervals_match_recording = false;
        assert!(!verdict(&t, &[], &[]).every_dropout_explained);
        let mut t = ok();
        t[0].dropouts_unlisted = 1;
        assert!(!verdict(&t, &[], &[]).every_dropout_explained);
        // A bystander off for a fault of the victim's; a stall is the machine's.
        let mut t = ok();
        t[1].dropouts.push(dropout("restart"));
        assert!(!verdict(&t, &[], &[]).bystanders_never_off);
        let mut t = ok();
        t[1].dropouts
            .push(dropout("machine stall (controller alive)"));
        assert!(verdict(&t, &[], &[]).holds);
        // Faults and swaps.
        let mut f = injection(10_000, Some(11_000));
        f.holds = false;
        assert!(!verdict(&ok(), &[f], &[]).faults_safe_and_recovered);
        let mut t = ok();
        t[0].swaps_took_over = 19;
        assert!(!verdict(&t, &[], &[]).swaps_took_over);
    }
}
