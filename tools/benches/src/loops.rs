//! `tonus bench loop`: one trainer in real time beside a bare 1 kHz timer,
//! with real time off and on side by side, and N CPU hogs beside it.

use anyhow::Context;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_bench_kit::progress;
use tonus_bench_kit::{Load, under};
use tonus_config::{Clock, RealtimeMode};
use tonus_driver::DriverReport;
use tonus_ipc::clock::TimerJitter;
use tonus_supervisor::{RunOptions, Summary, TrainerSummary};

/// What `tonus bench loop` was asked.
#[derive(Debug, Clone, clap::Args)]
pub struct LoopArgs {
    /// Seconds to run.
    #[arg(id = "duration", long = "duration", value_name = "DURATION", value_parser = tonus_config::args::seconds, default_value_t = 10.0)]
    pub duration_s: f64,
    /// The session to run (default: the demo).
    #[arg(long)]
    pub session: Option<PathBuf>,
    /// Run it a second time with a recorder, and print both side by side.
    #[arg(long)]
    pub record: bool,
    /// Run it a second time without the passivity observer and controller
    /// (`[session] passivity = "off"`), and print both side by side.
    #[arg(long)]
    pub passivity: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Run this many CPU hogs at normal priority beside the loop.
    #[arg(long, default_value_t = 0)]
    pub load: usize,
    /// Real time of each run, side by side (default: off,on where the
    /// host allows real time, else off).
    #[arg(long, value_name = "MODES")]
    pub realtime: Option<String>,
}

/// One run: the bare timer and the session, both under the same mode and load.
struct Run {
    mode: RealtimeMode,
    timer: TimerJitter,
    trainer: TrainerSummary,
    driver: DriverReport,
}

/// The bare timer for `ticks` periods, on a thread scheduled as `mode`
/// would schedule the driver.
fn timer(mode: RealtimeMode, ticks: u64) -> anyhow::Result<TimerJitter> {
    std::thread::spawn(move || {
        if mode != RealtimeMode::Off {
            let fifo = tonus_realtime::fifo_thread(tonus_roles::priority::DRIVER);
            if let (Err(d), RealtimeMode::On) = (fifo, mode) {
                return Err(anyhow::anyhow!("the bare timer: {d}"));
            }
        }
        Ok(tonus_ipc::clock::measure_timer(1_000_000, ticks))
    })
    .join()
    .map_err(|_| anyhow::anyhow!("the bare timer's thread panicked"))?
}

fn first(s: Summary) -> anyhow::Result<(TrainerSummary, DriverReport)> {
    let t = s.trainers.into_iter().next().context("no trainer report")?;
    let d = t.driver.clone().context("no driver report")?;
    Ok((t, d))
}

fn missed_rate(d: &DriverReport) -> f64 {
    d.missed_deadlines as f64 / d.cycles.max(1) as f64
}

/// The controller process's CPU per cycle, us (its whole loop: ports,
/// control law, passivity observer).
fn controller_cpu_us(t: &TrainerSummary) -> Option<f64> {
    t.controller
        .as_ref()
        .map(|c| c.cpu_s * 1e6 / c.cycles.max(1) as f64)
}

fn step_us(d: &DriverReport) -> f64 {
    d.device_step_s * 1e6 / d.cycles.max(1) as f64
}

impl Run {
    /// The loops' steady states: (minor, major) page faults summed, the
    /// largest allocations per cycle of any role, the ports' allocations
    /// summed.
    fn steady(&self) -> (u64, u64, Option<f64>, u64) {
        let t = &self.trainer;
        let s = [
            t.driver.as_ref().and_then(|r| r.steady),
            t.controller.as_ref().and_then(|r| r.steady),
            t.behaviour_host.as_ref().and_then(|r| r.steady),
        ];
        let minor = s.iter().flatten().map(|s| s.page_faults.minor).sum();
        let major = s.iter().flatten().map(|s| s.page_faults.major).sum();
        let alloc = s
            .iter()
            .flatten()
            .filter_map(|s| s.allocations_per_cycle)
            .fold(None, |m: Option<f64>, a| Some(m.map_or(a, |m| m.max(a))));
        let ports = s.iter().flatten().filter_map(|s| s.port_allocations).sum();
        (minor, major, alloc, ports)
    }

    fn json(&self, load: usize) -> serde_json::Value {
        let d = &self.driver;
        let (minor, major, alloc, ports) = self.steady();
        let t = &self.trainer;
        serde_json::json!({
            "realtime": self.mode.name(),
            "load": load,
            "cycles": d.cycles,
            "ended": d.ended,
            "device_fault": d.device_fault.as_ref().map(|f| &f.what),
            "missed_deadlines": d.missed_deadlines,
            "missed_rate": missed_rate(d),
            "late_ticks": d.late_ticks,
            "latency_us": d.latency_us,
            "watchdog_trips": d.watchdog_trips,
            "off_intervals": d.off_intervals_total,
            "page_faults": { "minor": minor, "major": major },
            "allocations_per_cycle": alloc,
            "port_allocations": ports,
            "controller_cpu_us_per_cycle": controller_cpu_us(t),
            "bare_timer": timer_json(&self.timer),
            "roles": {
                "driver": d.realtime,
                "controller": t.controller.as_ref().and_then(|r| r.realtime.clone()),
                "behaviour_host": t.behaviour_host.as_ref().and_then(|r| r.realtime.clone()),
            },
        })
    }
}

fn timer_json(t: &TimerJitter) -> serde_json::Value {
    serde_json::json!({
        "ticks": t.ticks,
        "late_ticks": t.late_ticks,
        "late_p50_us": t.p50_us,
        "late_p99_us": t.p99_us,
        "late_max_us": t.max_us,
    })
}

/// A run of the session `path` on the real-time clock for `duration_s`,
/// scheduled as `mode`.
fn realtime(
    ctx: &tonus_bench_kit::Context,
    path: &Path,
    duration_s: f64,
    mode: RealtimeMode,
    record: Option<PathBuf>,
) -> anyhow::Result<Summary> {
    let session = ctx.load(path)?;
    let opts = RunOptions {
        clock: Some(Clock::Realtime),
        duration_s: Some(duration_s),
        record,
        realtime: Some(mode),
        ..ctx.run_options(path)?
    };
    tonus_ipc::signals::install();
    tonus_supervisor::run(&session, &opts)
}

/// `tonus bench loop`.
pub fn run(ctx: &tonus_bench_kit::Context, a: LoopArgs) -> anyhow::Result<ExitCode> {
    let path = match a.session {
        Some(p) => p,
        None => ctx.profile("sessions/demo.toml")?,
    };
    let duration = a.duration_s;
    let modes = under::modes(a.realtime.as_deref(), under::off_and_on)?;
    // A session on hardware runs once more with every device simulated, in
    // the same invocation, so the wire's cost reads beside the direct loop.
    let direct = crate::runs::simulated_copy(&path)?;
    let steps = 2 * modes.len()
        + usize::from(a.record)
        + usize::from(a.passivity)
        + usize::from(direct.is_some());
    let started = std::time::Instant::now();
    let ticks = (duration * 1000.0).round() as u64;
    // The load lasts through every run, so the runs compare under the same.
    let hogs = Load::start(a.load)?;
    let mut runs = Vec::new();
    for (i, &mode) in modes.iter().enumerate() {
        let what = format!("real time {}", mode.name());
        progress::report(
            2 * i,
            steps,
            started,
            &format!("a bare 1 kHz timer, {what}"),
        );
        let timer = timer(mode, ticks)?;
        progress::report(2 * i + 1, steps, started, &format!("the loop, {what}"));
        let s = realtime(ctx, &path, duration, mode, None)?;
        let (trainer, driver) = first(s)?;
        runs.push(Run {
            mode,
            timer,
            trainer,
            driver,
        });
    }
    let last = modes.last().copied().unwrap_or_default();
    let mut step = 2 * modes.len();
    // With --record, the same run again with a recorder, in the same invocation.
    let recorded = if a.record {
        progress::report(step, steps, started, "the loop, recorded");
        step += 1;
        let file =
            std::env::temp_dir().join(format!("tonus-bench-loop-{}.mcap", std::process::id()));
        let s = realtime(ctx, &path, duration, last, Some(file.clone()));
        let _ = std::fs::remove_file(&file);
        let (t, d) = first(s?)?;
        let rec = t.recorder.clone().context("no recorder report")?;
        Some((d, rec, t))
    } else {
        None
    };
    // With --passivity, the same run without the observer.
    let unobserved = if a.passivity {
        progress::report(step, steps, started, "the loop, passivity off");
        step += 1;
        let copy = crate::runs::passivity_off_copy(&path)?;
        Some(first(realtime(ctx, copy.path(), duration, last, None)?)?)
    } else {
        None
    };
    let direct = match direct {
        Some(copy) => {
            progress::report(step, steps, started, "the loop, simulated directly");
            let s = realtime(ctx, copy.path(), duration, last, None)?;
            let (t, d) = first(s)?;
            Some((d, t.controller.clone(), t))
        }
        None => None,
    };
    drop(hogs);
    progress::report(steps, steps, started, "done");
    progress::finish();
    let Some(main) = runs.last() else {
        anyhow::bail!("no run");
    };
    let d = &main.driver;
    let rmse = main
        .trainer
        .controller
        .as_ref()
        .and_then(|c| c.rmse_nm.first().copied());
    if a.json {
        // The top level is the last run's (with the default, real time on).
        let mut out = serde_json::json!({
            "bench": "loop",
            "duration_s": duration,
            "load": a.load,
            "cycles": d.cycles,
            "missed_deadlines": d.missed_deadlines,
            "late_ticks": d.late_ticks,
            "missed_rate": missed_rate(d),
            "latency_us": d.latency_us,
            "bare_timer": timer_json(&main.timer),
            "runs": runs.iter().map(|r| r.json(a.load)).collect::<Vec<_>>(),
        });
        out["device_step_us_per_cycle"] = serde_json::json!(step_us(d));
        out["rmse_nm"] = serde_json::json!(rmse);
        out["device_counters"] = serde_json::json!(d.device_counters);
        if let Some((dd, dc, _)) = &direct {
            out["direct"] = serde_json::json!({
                "cycles": dd.cycles,
                "missed_deadlines": dd.missed_deadlines,
                "late_ticks": dd.late_ticks,
                "latency_us": dd.latency_us,
                "device_step_us_per_cycle": step_us(dd),
                "rmse_nm": dc.as_ref().and_then(|c| c.rmse_nm.first().copied()),
            });
        }
        if let Some((t, od)) = &unobserved {
            out["passivity_off"] = serde_json::json!({
                "cycles": od.cycles,
                "missed_deadlines": od.missed_deadlines,
                "late_ticks": od.late_ticks,
                "latency_us": od.latency_us,
                "controller_cpu_us_per_cycle": controller_cpu_us(t),
            });
        }
        if let Some((rd, rec, _)) = &recorded {
            out["recorded"] = serde_json::json!({
                "cycles": rd.cycles,
                "missed_deadlines": rd.missed_deadlines,
                "late_ticks": rd.late_ticks,
                "missed_rate": missed_rate(rd),
                "latency_us": rd.latency_us,
                "recorder": rec,
            });
        }
        println!("{out}");
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "bench loop: one trainer, real time, {duration} s a run, {} CPU hog(s) beside it",
        a.load
    );
    let column = |r: &Run| {
        let d = &r.driver;
        let (minor, major, alloc, ports) = r.steady();
        vec![
            d.cycles.to_string(),
            format!("{} ({:.2e})", d.missed_deadlines, missed_rate(d)),
            d.late_ticks.to_string(),
            format!("{:.1}", d.latency_us.p50),
            format!("{:.1}", d.latency_us.p99),
            format!("{:.1}", d.latency_us.p999),
            format!("{:.1}", d.latency_us.max),
            controller_cpu_us(&r.trainer).map_or("-".into(), |c| format!("{c:.2}")),
            d.watchdog_trips.to_string(),
            d.off_intervals_total.to_string(),
            format!("{minor} / {major}"),
            alloc.map_or("uncounted".into(), |a| format!("{a:.3}")),
            ports.to_string(),
            format!("{:.0} / {:.0}", r.timer.p50_us, r.timer.p99_us),
            format!("{:.0}", r.timer.max_us),
        ]
    };
    let rows = [
        "cycles",
        "missed deadlines",
        "late ticks",
        "latency p50 (us)",
        "latency p99 (us)",
        "latency p99.9 (us)",
        "latency max (us)",
        "controller CPU/cycle (us)",
        "watchdog trips",
        "off intervals",
        "page faults min / maj",
        "allocations per cycle",
        "port allocations",
        "bare timer late p50/p99",
        "bare timer late max (us)",
    ];
    let mut columns: Vec<(String, Vec<String>)> = runs
        .iter()
        .map(|r| (format!("real time {}", r.mode.name()), column(r)))
        .collect();
    // Those runs' own figures, beside the same bare timer.
    let beside = |t: &TrainerSummary, d: &DriverReport| {
        column(&Run {
            mode: last,
            timer: main.timer,
            trainer: t.clone(),
            driver: d.clone(),
        })
    };
    if let Some((rd, _, t)) = &recorded {
        columns.push(("recording".into(), beside(t, rd)));
    }
    if let Some((t, od)) = &unobserved {
        columns.push(("passivity off".into(), beside(t, od)));
    }
    if let Some((dd, _, t)) = &direct {
        columns.push(("simulated directly".into(), beside(t, dd)));
    }
    let heads: Vec<String> = columns.iter().map(|(h, _)| format!("{h:>20}")).collect();
    println!("  {:24} {}", "", heads.join(" "));
    for (i, row) in rows.iter().enumerate() {
        let cells: Vec<String> = columns
            .iter()
            .map(|(_, c)| format!("{:>20}", c[i]))
            .collect();
        println!("  {row:24} {}", cells.join(" "));
    }
    for r in &runs {
        println!(
            "  real time {}: {}",
            r.mode.name(),
            r.driver
                .realtime
                .as_ref()
                .map_or("-".to_string(), |rt| format!("driver {}", rt.line()))
        );
    }
    if let Some((dd, dc, _)) = &direct {
        let r = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        println!(
            "  {:24} {:>20.1} {:>20.1}",
            "device step+read (us)",
            step_us(d),
            step_us(dd)
        );
        println!(
            "  {:24} {:>20} {:>20}",
            "torque RMSE (N·m)",
            r(rmse),
            r(dc.as_ref().and_then(|c| c.rmse_nm.first().copied()))
        );
        let frames: Vec<String> = d
            .device_counters
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        println!("  on the bus: {}", frames.join(", "));
    }
    println!(
        "  a bare 1 kHz timer on this machine, same run: {} of {} ticks late (> 0.5 ms); lateness p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        main.timer.late_ticks,
        main.timer.ticks,
        main.timer.p50_us,
        main.timer.p99_us,
        main.timer.max_us
    );
    if let Some((_, rec, _)) = &recorded {
        let gaps: u64 = rec.gaps.values().sum();
        println!(
            "  recorder: {} states, {} commands, {} references, {} missing; {} kB; {:.2} s CPU",
            rec.messages.get("/state").unwrap_or(&0),
            rec.messages.get("/command").unwrap_or(&0),
            rec.messages.get("/reference").unwrap_or(&0),
            gaps,
            rec.bytes / 1000,
            rec.cpu_s
        );
    }
    Ok(ExitCode::SUCCESS)
}
