//! `tonus top`: every trainer of every session on this host, refreshed a few
//! times a second: state, behaviour, loop rate, latency, missed deadlines,
//! faults, and a live trace of the torque on the person (on a multi-joint
//! trainer, of its busiest joint, `jN`).
//!
//! It only reads latest values (the supervisors' `SessionStatus`, each
//! trainer's newest `MotorCommand`); a latest-value publisher never waits for
//! a reader, so no loop can be slowed by it.

use std::collections::{BTreeMap, VecDeque};
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tonus_ipc::{Namespace, Node, Subscriber, signals, topics};
use tonus_messages::{MAX_JOINTS, MotorCommand, SessionStatus, TrainerState, read_str};

/// How many torque samples a trace keeps (sampled at 20 Hz: 6 s).
const TRACE_LEN: usize = 120;
const SAMPLE_EVERY: Duration = Duration::from_millis(50);

pub use tonus_ipc::session_bases;

struct Session {
    ns: Namespace,
    node: Node,
    status: Subscriber<SessionStatus>,
    last: Option<SessionStatus>,
    trainers: BTreeMap<String, Trace>,
}

struct Trace {
    ns: Namespace,
    _node: Node,
    command: Subscriber<MotorCommand>,
    desired: VecDeque<f64>,
    estimated: VecDeque<f64>,
    last: Option<MotorCommand>,
    /// The joint traced: the one whose estimated torque has been largest.
    joint: usize,
    peak: [f64; MAX_JOINTS],
}

impl Session {
    /// Lets go of the session's namespaces; when nothing else lives in them
    /// (the session ended while we watched, so its supervisor could not
    /// clean them), removes what is left in /dev/shm.
    fn close(self) {
        let Self {
            ns,
            node,
            status,
            trainers,
            ..
        } = self;
        drop(status);
        drop(node);
        for (_, t) in trainers {
            let Trace {
                ns, _node, command, ..
            } = t;
            drop(command);
            drop(_node);
            ns.remove_leftovers();
        }
        ns.remove_leftovers();
    }

    fn open(base: &str) -> Option<Self> {
        let ns = Namespace::host(base).ok()?;
        if !ns.live_node_pids().iter().any(|(n, _)| n == "supervisor") {
            return None;
        }
        let node = ns.node(&format!("top-{}", std::process::id())).ok()?;
        let status = ns
            .subscriber::<SessionStatus>(&node, topics::SESSION_STATUS)
            .ok()?;
        Some(Self {
            ns,
            node,
            status,
            last: None,
            trainers: BTreeMap::new(),
        })
    }

    fn sample(&mut self, base: &str) {
        if let Ok(Some(s)) = self.status.latest() {
            self.last = Some(s);
        }
        let Some(s) = &self.last else { return };
        for t in &s.trainers[..(s.count as usize).min(s.trainers.len())] {
            let id = read_str(&t.id);
            if !self.trainers.contains_key(&id)
                && let Some(trace) = Trace::open(base, &id)
            {
                self.trainers.insert(id.clone(), trace);
            }
            if let Some(trace) = self.trainers.get_mut(&id) {
                trace.sample();
            }
        }
    }
}

impl Trace {
    fn open(base: &str, id: &str) -> Option<Self> {
        let ns = Namespace::trainer(base, id).ok()?;
        let node = ns.node(&format!("top-{}", std::process::id())).ok()?;
        let command = ns.subscriber::<MotorCommand>(&node, topics::COMMAND).ok()?;
        Some(Self {
            ns,
            _node: node,
            command,
            desired: VecDeque::with_capacity(TRACE_LEN),
            estimated: VecDeque::with_capacity(TRACE_LEN),
            last: None,
            joint: 0,
            peak: [0.0; MAX_JOINTS],
        })
    }

    fn sample(&mut self) {
        if let Ok(Some(c)) = self.command.latest() {
            self.last = Some(c);
        }
        if let Some(c) = &self.last {
            let n = (c.joints as usize).clamp(1, MAX_JOINTS);
            for (p, e) in self.peak.iter_mut().zip(&c.estimated_torque_nm).take(n) {
                *p = p.max(e.abs());
            }
            let busiest = (0..n)
                .max_by(|a, b| self.peak[*a].total_cmp(&self.peak[*b]))
                .unwrap_or(0);
            if busiest != self.joint {
                self.joint = busiest;
                self.desired.clear();
                self.estimated.clear();
            }
            let j = self.joint;
            for (q, v) in [
                (&mut self.desired, c.desired_torque_nm[j]),
                (&mut self.estimated, c.estimated_torque_nm[j]),
            ] {
                if q.len() == TRACE_LEN {
                    q.pop_front();
                }
                q.push_back(v);
            }
        }
    }
}

/// A sparkline of `values` on a common scale `lo..hi`, `width` characters.
pub fn sparkline(values: &VecDeque<f64>, lo: f64, hi: f64, width: usize) -> String {
    const BARS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];
    let skip = values.len().saturating_sub(width);
    let mut s: String = values
        .iter()
        .skip(skip)
        .map(|v| {
            let x = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
            BARS[((x * 7.0).round().clamp(0.0, 7.0)) as usize]
        })
        .collect();
    while s.chars().count() < width {
        s.insert(0, ' ');
    }
    s
}

fn frame(sessions: &BTreeMap<String, Session>, width: usize) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "tonus top — {} session(s); Ctrl-C to quit\n\n",
        sessions.len()
    ));
    if sessions.is_empty() {
        out.push_str("no session is running on this host\n");
        return out;
    }
    // The columns before the trace take 124 characters.
    let trace_w = width.saturating_sub(125).clamp(10, TRACE_LEN);
    out.push_str(&format!(
        "{:<10} {:<10} {:<8} {:<22} {:>7} {:>9} {:>7} {:>8} {:>9} {:>6} {:>15}  {}\n",
        "namespace",
        "trainer",
        "state",
        "behaviour",
        "rate Hz",
        "cycles",
        "missed",
        "lat p50",
        "lat max",
        "faults",
        "τ des/est N·m",
        "torque on the person, estimated (last 6 s)"
    ));
    for (base, s) in sessions {
        let Some(status) = &s.last else {
            out.push_str(&format!(
                "{base:<10} (waiting for the supervisor's status)\n"
            ));
            continue;
        };
        for t in &status.trainers[..(status.count as usize).min(status.trainers.len())] {
            let id = read_str(&t.id);
            let trace = s.trainers.get(&id);
            let (spark, now) = match trace {
                Some(tr) => {
                    let (lo, hi) = tr
                        .desired
                        .iter()
                        .chain(&tr.estimated)
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                            (a.min(v), b.max(v))
                        });
                    let j = tr.joint;
                    let now = tr.last.map_or("-".to_string(), |c| {
                        format!(
                            "{}{:+.2}/{:+.2}",
                            if c.joints > 1 {
                                format!("j{j} ")
                            } else {
                                String::new()
                            },
                            c.desired_torque_nm[j],
                            c.estimated_torque_nm[j]
                        )
                    });
                    (sparkline(&tr.estimated, lo, hi, trace_w), now)
                }
                None => (String::new(), "-".into()),
            };
            out.push_str(&format!(
                "{:<10} {:<10} {:<8} {:<22} {:>7.0} {:>9} {:>7} {:>6.0}us {:>7.0}us {:>6} {:>15}  {}\n",
                base,
                id,
                TrainerState::from_u32(t.state).name(),
                read_str(&t.behaviour),
                t.rate_hz,
                t.cycles,
                t.missed_deadlines,
                t.latency_p50_us,
                t.latency_max_us,
                t.faults,
                now,
                spark
            ));
            let fault = read_str(&t.last_fault);
            if !fault.is_empty() {
                out.push_str(&format!("{:<21} last fault: {fault}\n", ""));
            }
        }
    }
    out
}

fn terminal_width() -> usize {
    // SAFETY: TIOCGWINSZ fills a winsize on a terminal descriptor.
    let mut ws: libc::winsize = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::ioctl(libc::STDOUT_FILENO, libc::TIOCGWINSZ, &mut ws) } == 0;
    if ok && ws.ws_col > 0 {
        ws.ws_col as usize
    } else {
        160
    }
}

/// `tonus top [--once] [--interval S] [--only PREFIX]`.
pub fn run(once: bool, interval_s: f64, only: Option<&str>) -> anyhow::Result<ExitCode> {
    if !(interval_s.is_finite() && interval_s >= 0.05) {
        anyhow::bail!("--interval must be at least 0.05 s (got {interval_s})");
    }
    signals::install();
    let tty = std::io::stdout().is_terminal() && !once;
    let mut sessions: BTreeMap<String, Session> = BTreeMap::new();
    let mut last_scan = Instant::now() - Duration::from_secs(10);
    let mut last_draw = Instant::now();
    let started = Instant::now();
    let interval = Duration::from_secs_f64(interval_s);
    if tty {
        // Alternate screen, cursor hidden.
        print!("\x1b[?1049h\x1b[?25l");
    }
    let result = loop {
        if last_scan.elapsed() >= Duration::from_secs(1) {
            last_scan = Instant::now();
            let mut bases = session_bases();
            if let Some(prefix) = only {
                bases.retain(|b| b.starts_with(prefix));
            }
            let ended: Vec<String> = sessions
                .iter()
                .filter(|(b, s)| {
                    !bases.contains(*b)
                        || !s.ns.live_node_pids().iter().any(|(n, _)| n == "supervisor")
                })
                .map(|(b, _)| b.clone())
                .collect();
            for b in ended {
                if let Some(s) = sessions.remove(&b) {
                    s.close();
                }
            }
            for b in bases {
                if !sessions.contains_key(&b)
                    && let Some(s) = Session::open(&b)
                {
                    sessions.insert(b, s);
                }
            }
        }
        for (b, s) in sessions.iter_mut() {
            s.sample(b);
        }
        if signals::stop_requested() {
            break Ok(());
        }
        // --once: one frame, once every session had time to publish a status.
        if once && started.elapsed() >= Duration::from_millis(600) {
            print!("{}", frame(&sessions, terminal_width()));
            break Ok(());
        }
        if tty && last_draw.elapsed() >= interval {
            last_draw = Instant::now();
            let text = frame(&sessions, terminal_width());
            let mut stdout = std::io::stdout();
            let _ = write!(stdout, "\x1b[H\x1b[2J{text}");
            let _ = stdout.flush();
        } else if !tty && !once && last_draw.elapsed() >= interval {
            last_draw = Instant::now();
            println!("{}", frame(&sessions, 160));
        }
        std::thread::sleep(SAMPLE_EVERY);
    };
    if tty {
        print!("\x1b[?25h\x1b[?1049l");
        let _ = std::io::stdout().flush();
    }
    for (_, s) in std::mem::take(&mut sessions) {
        s.close();
    }
    result.map(|_| ExitCode::SUCCESS)
}
