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
use tonus_ipc::signals;
use tonus_messages::{TrainerState, read_str};

/// How many torque samples a trace keeps (sampled at 20 Hz: 6 s).
const TRACE_LEN: usize = 120;
const SAMPLE_EVERY: Duration = Duration::from_millis(50);

use tonus_ipc::session_bases;

/// A session as top shows it: what its observer reads, and each trainer's
/// torque trace.
struct Session {
    observer: tonus_client::SessionObserver,
    traces: BTreeMap<String, Trace>,
}

#[derive(Default)]
struct Trace {
    desired: VecDeque<f64>,
    estimated: VecDeque<f64>,
    /// The joint traced (the observer's busiest).
    joint: usize,
}

impl Session {
    fn open(base: &str) -> Option<Self> {
        Some(Self {
            observer: tonus_client::SessionObserver::open(base, "top")?,
            traces: BTreeMap::new(),
        })
    }

    fn close(self) {
        self.observer.close();
    }

    fn sample(&mut self) {
        self.observer.sample();
        let trainers = self.observer.trainers();
        self.traces.retain(|id, _| trainers.contains_key(id));
        for (id, t) in trainers {
            let seen = t.observed();
            let Some(c) = seen.command else { continue };
            let trace = self.traces.entry(id.clone()).or_default();
            if seen.joint != trace.joint {
                *trace = Trace {
                    joint: seen.joint,
                    ..Trace::default()
                };
            }
            keep(&mut trace.desired, c.desired_effort[trace.joint]);
            keep(&mut trace.estimated, c.estimated_effort[trace.joint]);
        }
    }
}

/// Appends `v` to a trace, dropping its oldest beyond [`TRACE_LEN`].
fn keep(q: &mut VecDeque<f64>, v: f64) {
    if q.len() == TRACE_LEN {
        q.pop_front();
    }
    q.push_back(v);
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

/// One column of the table: its header, width, alignment, and how much it
/// matters (columns that matter less go first when the terminal is narrow).
struct Column {
    header: &'static str,
    width: usize,
    right: bool,
    rank: u8,
}

const COLUMNS: [Column; 12] = [
    Column {
        header: "namespace",
        width: 16,
        right: false,
        rank: 8,
    },
    Column {
        header: "trainer",
        width: 10,
        right: false,
        rank: 0,
    },
    Column {
        header: "state",
        width: 8,
        right: false,
        rank: 1,
    },
    Column {
        header: "behaviour",
        width: 28,
        right: false,
        rank: 2,
    },
    Column {
        header: "rate Hz",
        width: 7,
        right: true,
        rank: 4,
    },
    Column {
        header: "cycles",
        width: 9,
        right: true,
        rank: 9,
    },
    Column {
        header: "missed",
        width: 7,
        right: true,
        rank: 6,
    },
    Column {
        header: "lat p50",
        width: 8,
        right: true,
        rank: 7,
    },
    Column {
        header: "lat max",
        width: 8,
        right: true,
        rank: 10,
    },
    Column {
        header: "faults",
        width: 6,
        right: true,
        rank: 5,
    },
    Column {
        header: "des/est effort",
        width: 15,
        right: true,
        rank: 3,
    },
    // The passivity observer: what the behaviour gave the person, J (a
    // `d` once the controller has added damping).
    Column {
        header: "energy J",
        width: 9,
        right: true,
        rank: 11,
    },
];

/// The narrowest trace worth drawing.
const MIN_TRACE: usize = 12;

/// Which columns fit in `width` (each takes its width and a space), most
/// important first; what is left goes to the trace (0: none).
fn layout(width: usize) -> ([bool; COLUMNS.len()], usize) {
    let mut shown = [true; COLUMNS.len()];
    let used = |shown: &[bool; COLUMNS.len()]| -> usize {
        COLUMNS
            .iter()
            .zip(shown)
            .filter(|(_, s)| **s)
            .map(|(c, _)| c.width + 1)
            .sum()
    };
    let mut by_rank: Vec<usize> = (0..COLUMNS.len()).collect();
    by_rank.sort_by_key(|&i| std::cmp::Reverse(COLUMNS[i].rank));
    for i in by_rank {
        if used(&shown) < width || COLUMNS[i].rank == 0 {
            break;
        }
        shown[i] = false;
    }
    let left = width.saturating_sub(used(&shown) + 1);
    (
        shown,
        if left >= MIN_TRACE {
            left.min(TRACE_LEN)
        } else {
            0
        },
    )
}

/// `text` cut to `width` characters (with … when cut), padded to it.
fn cell(text: &str, width: usize, right: bool) -> String {
    let n = text.chars().count();
    let text: String = if n > width {
        text.chars()
            .take(width.saturating_sub(1))
            .chain(['…'])
            .collect()
    } else {
        text.to_string()
    };
    if right {
        format!("{text:>width$}")
    } else {
        format!("{text:<width$}")
    }
}

fn row(cells: &[String; COLUMNS.len()], shown: &[bool; COLUMNS.len()], trace: &str) -> String {
    let mut line: Vec<String> = COLUMNS
        .iter()
        .zip(cells)
        .zip(shown)
        .filter(|(_, s)| **s)
        .map(|((c, text), _)| cell(text, c.width, c.right))
        .collect();
    if !trace.is_empty() {
        line.push(trace.to_string());
    }
    line.join(" ").trim_end().to_string() + "\n"
}

/// One trainer's line of the table, wherever it runs.
pub struct Line {
    /// The cells, in [`COLUMNS`] order.
    cells: [String; COLUMNS.len()],
    /// The last fault ("" for none).
    fault: String,
    /// The trace: the estimated torque on the person, oldest first, and the
    /// scale (desired and estimated together).
    trace: Option<(VecDeque<f64>, f64, f64)>,
}

/// The lines of a session on this host, or of another host; None while its
/// first status has not come.
type Group = (String, Option<Vec<Line>>);

/// The table: a title, a first column named `first` (namespace or host),
/// and the groups' lines, fitted to `width`.
fn frame(title: &str, first: &str, groups: &[Group], width: usize) -> String {
    let mut out = format!("{title}; Ctrl-C to quit\n\n");
    if groups.is_empty() {
        out.push_str(if first == "host" {
            "no host's bridge has been heard from\n"
        } else {
            "no session is running on this host\n"
        });
        return out;
    }
    let (shown, trace_w) = layout(width);
    let mut headers = COLUMNS.map(|c| c.header.to_string());
    headers[0] = first.to_string();
    let trace_header = if trace_w > 0 {
        cell("effort on the person, estimated (last 6 s)", trace_w, false)
    } else {
        String::new()
    };
    out.push_str(&row(&headers, &shown, &trace_header));
    for (label, lines) in groups {
        let Some(lines) = lines else {
            out.push_str(&format!(
                "{}\n",
                cell(&format!("{label} (waiting for its status)"), width, false)
            ));
            continue;
        };
        for l in lines {
            let spark = match &l.trace {
                Some((values, lo, hi)) if trace_w > 0 => sparkline(values, *lo, *hi, trace_w),
                _ => String::new(),
            };
            out.push_str(&row(&l.cells, &shown, &spark));
            if !l.fault.is_empty() {
                out.push_str(&format!(
                    "{}\n",
                    cell(&format!("{:<11}last fault: {}", "", l.fault), width, false).trim_end()
                ));
            }
        }
    }
    out
}

/// The scale of a trace: the range of `a` and `b` together.
fn scale(a: &VecDeque<f64>, b: &VecDeque<f64>) -> (f64, f64) {
    a.iter()
        .chain(b)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        })
}

fn local_frame(sessions: &BTreeMap<String, Session>, width: usize) -> String {
    let title = format!("tonus top — {} session(s)", sessions.len());
    frame(&title, "namespace", &local_groups(sessions), width)
}

/// This host's sessions as table groups.
fn local_groups(sessions: &BTreeMap<String, Session>) -> Vec<Group> {
    sessions
        .iter()
        .map(|(base, s)| {
            let lines = s.observer.status().map(|status| {
                status
                    .listed()
                    .iter()
                    .map(|t| {
                        let id = read_str(&t.id);
                        let trace = s.traces.get(&id);
                        let command = s
                            .observer
                            .trainers()
                            .get(&id)
                            .and_then(|o| o.observed().command);
                        let now = trace.zip(command).map(|(tr, c)| (tr.joint, c)).map_or(
                            "-".to_string(),
                            |(j, c)| {
                                format!(
                                    "{}{:+.2}/{:+.2} {}",
                                    if c.joints > 1 {
                                        format!("j{j} ")
                                    } else {
                                        String::new()
                                    },
                                    c.desired_effort[j],
                                    c.estimated_effort[j],
                                    tonus_client::report::joint_kind(t, j).units().effort
                                )
                            },
                        );
                        Line {
                            cells: [
                                base.clone(),
                                id,
                                TrainerState::from_u32(t.state).name().to_string(),
                                read_str(&t.behaviour),
                                format!("{:.0}", t.rate_hz),
                                t.cycles.to_string(),
                                t.missed_deadlines.to_string(),
                                format!("{:.0}us", t.latency_p50_us),
                                format!("{:.0}us", t.latency_max_us),
                                t.faults.to_string(),
                                now,
                                energy(t.behaviour_energy_j, t.passivity_cycles),
                            ],
                            fault: read_str(&t.last_fault),
                            trace: trace.map(|tr| {
                                let (lo, hi) = scale(&tr.desired, &tr.estimated);
                                (tr.estimated.clone(), lo, hi)
                            }),
                        }
                    })
                    .collect()
            });
            (base.clone(), lines)
        })
        .collect()
}

/// The energy column: J, and `d` once damping was added.
fn energy(joules: f64, damping_cycles: u64) -> String {
    format!("{joules:+.2}{}", if damping_cycles > 0 { " d" } else { "" })
}

fn terminal_width() -> usize {
    // SAFETY: TIOCGWINSZ fills a winsize on a terminal descriptor.
    let mut ws: libc::winsize = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::ioctl(libc::STDOUT_FILENO, libc::TIOCGWINSZ, &mut ws) } == 0;
    if ok && ws.ws_col > 0 {
        ws.ws_col as usize
    } else {
        // Not a terminal (`top --once | less`): the shell's COLUMNS, else 160.
        std::env::var("COLUMNS")
            .ok()
            .and_then(|c| c.parse().ok())
            .filter(|&c: &usize| c >= 40)
            .unwrap_or(160)
    }
}

/// `tonus top [--once] [--interval S] [--only PREFIX]`.
pub fn run(once: bool, interval_s: f64, only: Option<&str>) -> anyhow::Result<ExitCode> {
    if !(interval_s.is_finite() && (0.05..=1e6).contains(&interval_s)) {
        anyhow::bail!(
            "--interval must be at least 0.05 s and at most 1000000 s (got {interval_s})"
        );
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
                .filter(|(b, _)| !bases.contains(*b) || !tonus_client::is_running(b))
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
        for s in sessions.values_mut() {
            s.sample();
        }
        if signals::stop_requested() {
            break Ok(());
        }
        // --once: one frame, once every session had time to publish a status.
        if once && started.elapsed() >= Duration::from_millis(600) {
            print!("{}", local_frame(&sessions, terminal_width()));
            break Ok(());
        }
        if tty && last_draw.elapsed() >= interval {
            last_draw = Instant::now();
            let text = local_frame(&sessions, terminal_width());
            let mut stdout = std::io::stdout();
            let _ = write!(stdout, "\x1b[H\x1b[2J{text}");
            let _ = stdout.flush();
        } else if !tty && !once && last_draw.elapsed() >= interval {
            last_draw = Instant::now();
            println!("{}", local_frame(&sessions, 160));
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

/// Other hosts' trainers as table groups, from what the station's Zenoh
/// view holds ([`crate::hosts::Hosts::view`]) and the traces kept here (by
/// `host/trainer`).
#[cfg(feature = "zenoh")]
fn remote_groups(
    hosts: &[crate::wire::RemoteHost],
    traces: &BTreeMap<String, (VecDeque<f64>, VecDeque<f64>)>,
) -> Vec<Group> {
    hosts
        .iter()
        .map(|h| {
            let lines = h.session.is_some().then(|| {
                h.trainers
                    .iter()
                    .map(|t| {
                        let r = &t.card.report;
                        let now = t.sample.map_or("-".to_string(), |s| {
                            format!(
                                "{:+.2}/{:+.2} {}",
                                s.desired, s.measured, t.card.units.effort
                            )
                        });
                        let trace = traces.get(&format!("{}/{}", h.host, r.id)).map(|(d, e)| {
                            let (lo, hi) = scale(d, e);
                            (e.clone(), lo, hi)
                        });
                        Line {
                            cells: [
                                h.host.clone(),
                                r.id.clone(),
                                if h.gone {
                                    "gone".into()
                                } else {
                                    r.state.clone()
                                },
                                r.behaviour.clone(),
                                format!("{:.0}", r.rate_hz),
                                r.cycles.to_string(),
                                r.missed_deadlines.to_string(),
                                format!("{:.0}us", r.latency_us.p50),
                                format!("{:.0}us", r.latency_us.max),
                                r.faults.to_string(),
                                now,
                                energy(r.passivity.behaviour_energy_j, r.passivity.damping_cycles),
                            ],
                            fault: r.last_fault.clone(),
                            trace,
                        }
                    })
                    .collect()
            });
            (h.host.clone(), lines)
        })
        .collect()
}

/// `tonus top --remote ENDPOINT...`: the trainers of every host whose bridge
/// these endpoints reach, as `tonus top` shows this host's.
#[cfg(feature = "zenoh")]
pub fn run_remote(
    connect: &[String],
    config: Option<&std::path::Path>,
    once: bool,
    interval_s: f64,
) -> anyhow::Result<ExitCode> {
    use crate::remote;
    if !(interval_s.is_finite() && (0.05..=1e6).contains(&interval_s)) {
        anyhow::bail!(
            "--interval must be at least 0.05 s and at most 1000000 s (got {interval_s})"
        );
    }
    signals::install();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let hosts = crate::hosts::SharedHosts::default();
    let session = runtime.block_on(remote::open(&crate::hosts::ZenohOptions {
        connect: connect.to_vec(),
        config: config.map(std::path::Path::to_path_buf),
        ..crate::hosts::ZenohOptions::default()
    }))?;
    runtime.spawn(remote::watch_hosts(session.clone(), hosts.clone(), None));
    let tty = std::io::stdout().is_terminal() && !once;
    if tty {
        print!("\x1b[?1049h\x1b[?25l");
    }
    let mut traces: BTreeMap<String, (VecDeque<f64>, VecDeque<f64>)> = BTreeMap::new();
    let (started, interval) = (Instant::now(), Duration::from_secs_f64(interval_s));
    let mut last_draw = Instant::now();
    let title = || format!("tonus top — the hosts at {}", connect.join(", "));
    loop {
        let view = hosts.lock().map(|h| h.view()).unwrap_or_default();
        for h in &view {
            for t in &h.trainers {
                let key = format!("{}/{}", h.host, t.card.report.id);
                let (d, e) = traces.entry(key).or_default();
                if let Some(s) = t.sample {
                    keep(d, s.desired);
                    keep(e, s.measured);
                }
            }
        }
        if signals::stop_requested() {
            break;
        }
        // --once: one frame, when every host heard has its status and a
        // sample of each trainer (or after 5 s).
        let ready = !view.is_empty()
            && view
                .iter()
                .all(|h| h.session.is_some() && h.trainers.iter().all(|t| t.sample.is_some()));
        if once
            && ((ready && started.elapsed() >= Duration::from_millis(600))
                || started.elapsed() >= Duration::from_secs(5))
        {
            print!(
                "{}",
                frame(
                    &title(),
                    "host",
                    &remote_groups(&view, &traces),
                    terminal_width()
                )
            );
            break;
        }
        if !once && last_draw.elapsed() >= interval {
            last_draw = Instant::now();
            let width = if tty { terminal_width() } else { 160 };
            let text = frame(&title(), "host", &remote_groups(&view, &traces), width);
            let mut stdout = std::io::stdout();
            let _ = if tty {
                write!(stdout, "\x1b[H\x1b[2J{text}")
            } else {
                writeln!(stdout, "{text}")
            };
            let _ = stdout.flush();
        }
        std::thread::sleep(SAMPLE_EVERY);
    }
    if tty {
        print!("\x1b[?25h\x1b[?1049l");
        let _ = std::io::stdout().flush();
    }
    let _ = runtime
        .block_on(async { tokio::time::timeout(Duration::from_secs(2), session.close()).await });
    runtime.shutdown_timeout(Duration::from_secs(1));
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_fits_the_terminal() {
        for width in [80, 100, 120, 160, 240] {
            let (shown, trace) = layout(width);
            let cells = COLUMNS.map(|c| "x".repeat(c.width + 5));
            let line = row(&cells, &shown, &"▁".repeat(trace));
            let n = line.trim_end().chars().count();
            assert!(n <= width, "{width} columns: a row of {n}: {line}");
            // The trainer, its state and its behaviour are always there.
            assert!(shown[1] && shown[2] && shown[3], "{width}");
        }
        // Wide enough: every column and a trace.
        let (shown, trace) = layout(240);
        assert!(shown.iter().all(|s| *s) && trace >= MIN_TRACE);
        // 120 columns: no trace, the least useful columns gone.
        let (shown, trace) = layout(120);
        assert_eq!(trace, 0);
        assert!(!shown[8] && !shown[5], "lat max and cycles go first");
    }

    #[test]
    fn a_cut_cell_says_so() {
        assert_eq!(
            cell("spasticity (biceps, MAS 1+)", 12, false),
            "spasticity …"
        );
        assert_eq!(cell("42", 5, true), "   42");
    }
}
