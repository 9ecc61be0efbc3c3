//! The supervisor: spawns, watches and stops the roles of every trainer of a session.

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tonus_behaviour_host::HostReport;
use tonus_config::Clock;
use tonus_controller::ControllerReport;
use tonus_device::Session;
use tonus_driver::{DriverReport, LatencyUs};
use tonus_ipc::{Namespace, signals};

/// The roles of a trainer, in the order they are stopped.
pub const ROLES: [&str; 3] = ["driver", "controller", "behaviour-host"];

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

/// What one trainer did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainerSummary {
    /// Trainer id.
    pub id: String,
    /// The namespace (iceoryx2 config prefix).
    pub namespace: String,
    /// The driver's report.
    pub driver: Option<DriverReport>,
    /// The controller's report.
    pub controller: Option<ControllerReport>,
    /// The behaviour host's report.
    pub behaviour_host: Option<HostReport>,
}

/// What a run did: per trainer, and aggregated at the top for one-trainer sessions.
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
    /// Why the run ended.
    pub ended: String,
    /// Files removed from /dev/shm at the end.
    pub shm_files_removed: usize,
}

struct RoleProcess {
    role: &'static str,
    child: Child,
    reader: Option<JoinHandle<Option<String>>>,
    status: Option<ExitStatus>,
}

struct TrainerRun {
    id: String,
    ns: Namespace,
    roles: Vec<RoleProcess>,
}

impl TrainerRun {
    fn role_mut(&mut self, role: &str) -> Option<&mut RoleProcess> {
        self.roles.iter_mut().find(|r| r.role == role)
    }
}

fn spawn_role(
    opts: &RunOptions,
    role: &'static str,
    trainer: &str,
    clock: Clock,
    duration_s: f64,
) -> anyhow::Result<RoleProcess> {
    let parent = std::process::id() as libc::pid_t;
    let mut cmd = Command::new(&opts.exe);
    cmd.arg("__role")
        .arg(role)
        .arg("--session")
        .arg(&opts.session_path)
        .arg("--trainer")
        .arg(trainer)
        .arg("--namespace")
        .arg(&opts.namespace_base)
        .arg("--clock")
        .arg(match clock {
            Clock::Realtime => "realtime",
            Clock::Lockstep => "lockstep",
        })
        .arg("--duration")
        .arg(format!("{duration_s}"));
    if role == "controller"
        && let Some(dir) = &opts.trace_dir
    {
        cmd.arg("--trace").arg(dir.join(format!("{trainer}.csv")));
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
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
    let mut child = cmd
        .spawn()
        .with_context(|| format!("spawning the {role} of {trainer} ({})", opts.exe.display()))?;
    let stdout = child.stdout.take().context("role stdout")?;
    let reader = std::thread::spawn(move || {
        let mut last = None;
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.trim_start().starts_with('{') {
                last = Some(line);
            }
        }
        last
    });
    Ok(RoleProcess {
        role,
        child,
        reader: Some(reader),
        status: None,
    })
}

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: kill with a pid we own and a valid signal number.
    unsafe {
        libc::kill(child.id() as libc::pid_t, sig);
    }
}

/// Waits up to `timeout` for `p` to exit; kills it after that.
fn reap(p: &mut RoleProcess, timeout: Duration) {
    let start = Instant::now();
    while p.status.is_none() {
        match p.child.try_wait() {
            Ok(Some(status)) => p.status = Some(status),
            Ok(None) if start.elapsed() < timeout => std::thread::sleep(Duration::from_millis(5)),
            _ => {
                signal(&p.child, libc::SIGKILL);
                p.status = p.child.wait().ok();
                tracing::warn!(role = p.role, "did not stop in time: killed");
            }
        }
    }
}

fn stop_trainer(run: &mut TrainerRun) {
    // Driver first: its output goes off before the controller stops commanding.
    for role in ROLES {
        if let Some(p) = run.role_mut(role) {
            if p.status.is_none() {
                signal(&p.child, libc::SIGTERM);
            }
            reap(p, Duration::from_millis(800));
        }
    }
}

fn parse<T: for<'de> Deserialize<'de>>(line: Option<String>, what: &str) -> Option<T> {
    let line = line?;
    match serde_json::from_str(&line) {
        Ok(v) => Some(v),
        Err(e) => {
            tracing::warn!("unreadable {what} report: {e}");
            None
        }
    }
}

/// Runs a loaded session to its end (or Ctrl-C) and returns what it did.
pub fn run(session: &Session, opts: &RunOptions) -> anyhow::Result<Summary> {
    let clock = opts.clock.unwrap_or(session.file.session.clock);
    let duration_s = opts.duration_s.unwrap_or_else(|| session.duration_s());
    if !(duration_s.is_finite() && duration_s > 0.0) {
        bail!("the duration must be a positive number of seconds (got {duration_s})");
    }
    // Namespaces: refuse one that is in use, clean one a crashed run left behind.
    let mut runs = Vec::new();
    for t in &session.trainers {
        let ns = Namespace::trainer(&opts.namespace_base, &t.id)?;
        let alive = ns.live_node_pids();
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
        runs.push(TrainerRun {
            id: t.id.clone(),
            ns,
            roles: Vec::new(),
        });
    }
    for run in runs.iter_mut() {
        // Controller and behaviour host first; the driver waits for them to be ready.
        for role in ["controller", "behaviour-host", "driver"] {
            match spawn_role(opts, role, &run.id, clock, duration_s) {
                Ok(p) => run.roles.push(p),
                Err(e) => {
                    stop_trainer(run);
                    return Err(e);
                }
            }
        }
    }
    let mut ended = String::from("session complete");
    'watch: loop {
        if signals::stop_requested() {
            ended = format!("stopped by signal {}", signals::last_signal());
            break;
        }
        let mut drivers_done = 0;
        for run in runs.iter_mut() {
            for p in run.roles.iter_mut() {
                if p.status.is_none()
                    && let Ok(Some(status)) = p.child.try_wait()
                {
                    p.status = Some(status);
                    if p.role != "driver" {
                        ended = format!(
                            "the {} of trainer {} exited ({status}) while the session ran",
                            p.role, run.id
                        );
                        break 'watch;
                    }
                }
            }
            if run.role_mut("driver").is_some_and(|d| d.status.is_some()) {
                drivers_done += 1;
            }
        }
        if drivers_done == runs.len() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    for run in runs.iter_mut() {
        stop_trainer(run);
    }
    let mut processes = Vec::new();
    let mut trainers = Vec::new();
    let mut shm_files_removed = 0;
    let mut failed = Vec::new();
    for mut run in runs {
        let mut summary = TrainerSummary {
            id: run.id.clone(),
            namespace: run.ns.prefix().to_string(),
            driver: None,
            controller: None,
            behaviour_host: None,
        };
        for p in run.roles.iter_mut() {
            let line = p.reader.take().and_then(|h| h.join().ok()).flatten();
            let code = p.status.and_then(|s| s.code());
            if code != Some(0) {
                failed.push(format!("{} of {} ({:?})", p.role, run.id, p.status));
            }
            processes.push(ProcessInfo {
                trainer: run.id.clone(),
                role: p.role.to_string(),
                pid: p.child.id(),
                exit_code: code,
            });
            match p.role {
                "driver" => summary.driver = parse(line, "driver"),
                "controller" => summary.controller = parse(line, "controller"),
                _ => summary.behaviour_host = parse(line, "behaviour host"),
            }
        }
        shm_files_removed += run.ns.remove_leftovers();
        trainers.push(summary);
    }
    let drivers: Vec<DriverReport> = trainers.iter().filter_map(|t| t.driver.clone()).collect();
    let worst =
        |f: fn(&LatencyUs) -> f64| drivers.iter().map(|d| f(&d.latency_us)).fold(0.0, f64::max);
    let rmse: Vec<f64> = trainers
        .iter()
        .filter_map(|t| {
            t.controller
                .as_ref()
                .and_then(|c| c.rmse_nm.first().copied())
        })
        .collect();
    let summary = Summary {
        session: session.file.session.name.clone(),
        clock: match clock {
            Clock::Realtime => "realtime".into(),
            Clock::Lockstep => "lockstep".into(),
        },
        duration_s,
        cycles: drivers.iter().map(|d| d.cycles).sum(),
        missed_deadlines: drivers.iter().map(|d| d.missed_deadlines).sum(),
        latency_us: LatencyUs {
            p50: worst(|l| l.p50),
            p99: worst(|l| l.p99),
            p999: worst(|l| l.p999),
            max: worst(|l| l.max),
        },
        rmse_nm: if rmse.is_empty() {
            0.0
        } else {
            (rmse.iter().map(|r| r * r).sum::<f64>() / rmse.len() as f64).sqrt()
        },
        processes,
        trainers,
        ended,
        shm_files_removed,
    };
    if drivers.len() != session.trainers.len() {
        bail!(
            "{}; roles that failed: {}",
            summary.ended,
            if failed.is_empty() {
                "none".into()
            } else {
                failed.join(", ")
            }
        );
    }
    Ok(summary)
}

/// The default session of a fresh checkout.
pub fn default_session(root: &Path) -> PathBuf {
    root.join("profiles/sessions/demo.toml")
}
