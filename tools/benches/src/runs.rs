//! Benchmarks that run the real processes and print their numbers.

use anyhow::Context;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tonus_config::{Clock, Isolation};
use tonus_elbow_trainer::conditions::CONDITIONS;
use tonus_ipc::floor::{self, Mechanism};
use tonus_ipc::{Namespace, signals, topics};
use tonus_messages::SwapStatus;
use tonus_plugin::Value;
use tonus_supervisor::RunOptions;

/// `tonus bench swap`: `swaps` swaps through the 15 conditions in real time.
pub fn swap(
    ctx: &tonus_bench_kit::Context,
    session_path: &Path,
    swaps: usize,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let namespace = ctx.namespace.as_str();
    let session = ctx.load(session_path)?;
    let trainer = session
        .trainers
        .first()
        .context("the session has no trainer")?
        .id
        .clone();
    let period_s = session.trainers[0].profile.device().period_s();
    signals::install();
    let opts = RunOptions {
        clock: Some(Clock::Realtime),
        duration_s: Some(24.0 * 3600.0),
        ..ctx.run_options(session_path)?
    };
    let runner = std::thread::spawn(move || tonus_supervisor::run(&session, &opts));
    let ns = Namespace::trainer(namespace, &trainer)?;
    let started = Instant::now();
    // Why the trainer is not up: the supervisor's own error, if it ended.
    let not_up = |runner: std::thread::JoinHandle<anyhow::Result<tonus_supervisor::Summary>>,
                  waited: &str| {
        signals::request_stop();
        let cause = match runner.join() {
            Ok(Err(e)) => format!("{e:#}"),
            Ok(Ok(s)) => format!("the session ended at once ({})", s.ended),
            Err(_) => "the supervisor thread panicked".into(),
        };
        anyhow::anyhow!("bench swap: the trainer did not come up ({waited}): {cause}")
    };
    // Join the trainer's namespace only once the supervisor has claimed it
    // (it refuses a namespace in which any node lives).
    while !ns
        .live_node_pids()
        .iter()
        .any(|(name, pid)| name == "supervisor" && *pid == std::process::id())
    {
        if started.elapsed() > Duration::from_secs(20) || runner.is_finished() {
            return Err(not_up(runner, "no supervisor in its namespace"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // Wait for the behaviour host to publish its status: the trainer is up.
    let node = ns.node(&format!("bench-swap-{}", std::process::id()))?;
    let status = ns.subscriber(&node, topics::STATUS_BEHAVIOUR_HOST)?;
    while status.latest()?.is_none() {
        if started.elapsed() > Duration::from_secs(20) || runner.is_finished() {
            drop(status);
            drop(node);
            let e = not_up(runner, "no behaviour host status within 20 s");
            ns.remove_leftovers();
            return Err(e);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(status);
    drop(node);
    std::thread::sleep(Duration::from_millis(300));
    let mut client = tonus_client::Session::connect(namespace)?;
    let swaps_started = Instant::now();
    let mut latencies = Vec::with_capacity(swaps);
    let (mut missed, mut failures, mut swap_cycles) = (0u64, 0usize, 0u64);
    let (mut worst_step, mut worst_ratio, mut bound_at_worst) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..swaps {
        if signals::stop_requested() {
            break;
        }
        let c = &CONDITIONS[k % CONDITIONS.len()];
        let entries: Vec<(String, Value)> = c
            .choices
            .iter()
            .map(|(key, v)| (key.to_string(), Value::Text(v.to_string())))
            .collect();
        let outcome = client.swap(
            &trainer,
            tonus_client::swap::request(c.behaviour, &entries, false)?,
            Duration::from_secs(10),
        );
        match outcome {
            Ok(o) if o.status() == Some(SwapStatus::TookOver) => {
                let l = o.last;
                let cycles = l.takeover_cycle.saturating_sub(l.requested_cycle);
                latencies.push(cycles);
                swap_cycles += cycles;
                missed += l.missed_deadlines;
                if l.max_effort_step > worst_step {
                    worst_step = l.max_effort_step;
                    bound_at_worst = l.effort_step_bound;
                }
                if l.effort_step_bound > 0.0 {
                    worst_ratio = worst_ratio.max(l.max_effort_step / l.effort_step_bound);
                }
            }
            Ok(o) => {
                failures += 1;
                eprintln!("swap {k} to {}: {}", c.label, o.describe(period_s));
            }
            Err(e) => {
                failures += 1;
                eprintln!("swap {k} to {}: {e:#}", c.label);
            }
        }
        if !json {
            tonus_bench_kit::progress::report(k + 1, swaps, swaps_started, c.label);
        }
    }
    signals::request_stop();
    let summary = runner
        .join()
        .map_err(|_| anyhow::anyhow!("supervisor thread panicked"))??;
    let driver = summary
        .trainers
        .first()
        .and_then(|t| t.driver.clone())
        .context("no driver report")?;
    ns.remove_leftovers();
    latencies.sort_unstable();
    let outside_cycles = driver.cycles.saturating_sub(swap_cycles);
    let outside_missed = driver.missed_deadlines.saturating_sub(missed);
    let rate = |m: u64, c: u64| if c == 0 { 0.0 } else { m as f64 / c as f64 };
    let (p50, max) = (
        tonus_stats::quantile(&latencies, 0.5).unwrap_or(0),
        latencies.last().copied().unwrap_or(0),
    );
    if json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "swap",
                "swaps": latencies.len(),
                "failed": failures,
                "missed_deadlines": missed,
                "missed_deadlines_whole_run": driver.missed_deadlines,
                "cycles": driver.cycles,
                "missed_rate_during_swaps": rate(missed, swap_cycles),
                "missed_rate_outside_swaps": rate(outside_missed, outside_cycles),
                "takeover_cycles": { "p50": p50, "max": max },
                "max_crossfade_step_nm": worst_step,
                "crossfade_bound_nm": bound_at_worst,
                "worst_step_to_bound": worst_ratio,
            })
        );
    } else {
        println!(
            "bench swap: {} swaps through the 15 conditions, real time, one trainer",
            latencies.len()
        );
        println!("  failed swaps                  {failures}");
        println!(
            "  missed deadlines during swaps {missed} in {swap_cycles} cycles ({:.1e}); outside swaps {outside_missed} in {outside_cycles} cycles ({:.1e})",
            rate(missed, swap_cycles),
            rate(outside_missed, outside_cycles)
        );
        println!(
            "  takeover latency (cycles)     p50 {p50}   max {max}   (5 shadow + the cross-fade window + loading)"
        );
        println!(
            "  largest torque step in a fade {worst_step:.4} N·m (its window's bound {bound_at_worst:.4} N·m); worst step/bound {worst_ratio:.3}"
        );
    }
    Ok(if failures == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `tonus bench faults`: every fault scenario, time to safe and to recovery.
pub fn faults(
    ctx: &tonus_bench_kit::Context,
    isolation: &[Isolation],
    only: &[String],
    json: bool,
) -> anyhow::Result<ExitCode> {
    use tonus_fault_injection::{Fault, SCENARIOS};
    let namespace = ctx.namespace.as_str();
    let mut chosen = Vec::new();
    for name in only {
        let Some(f) = Fault::scenario(name) else {
            let names: Vec<&str> = SCENARIOS.iter().map(|f| f.slug()).collect();
            anyhow::bail!(
                "--only: no fault scenario is called {name:?}; they are: {}",
                names.join(", ")
            );
        };
        chosen.push(f);
    }
    if chosen.is_empty() {
        chosen = SCENARIOS.to_vec();
    }
    let profile = ctx.profile("elbow-trainer.toml")?;
    let exe = std::env::current_exe()?;
    let mut results = Vec::new();
    let started = Instant::now();
    let all: Vec<(Isolation, Fault)> = isolation
        .iter()
        .flat_map(|&m| chosen.iter().map(move |&f| (m, f)))
        .collect();
    for (i, &(mode, fault)) in all.iter().enumerate() {
        let dir = std::env::temp_dir().join(format!("tonus-faults-{}-{i}", std::process::id()));
        let setup = tonus_fault_injection::Setup {
            exe: exe.clone(),
            profile: profile.clone(),
            dir: dir.clone(),
            namespace: format!("{namespace}-flt{i}"),
            group: mode == Isolation::Group,
        };
        let r = tonus_fault_injection::run(&setup, fault);
        let _ = std::fs::remove_dir_all(&dir);
        // Whatever a scenario left (a killed supervisor's files) goes too.
        tonus_ipc::remove_dead_namespaces(|base| base == setup.namespace);
        if !json {
            tonus_bench_kit::progress::report(
                i + 1,
                all.len(),
                started,
                &format!("{}, {} isolation", fault.name(), mode.name()),
            );
        }
        results.push(r.with_context(|| format!("{}, {} isolation", fault.name(), mode.name()))?);
    }
    if !json {
        tonus_bench_kit::progress::finish();
    }
    let all_hold = results.iter().all(|r| r.holds());
    if json {
        println!(
            "{}",
            serde_json::json!({ "bench": "faults", "faults": results, "all_within_bounds": all_hold })
        );
    } else {
        println!(
            "bench faults: simulated trainers in real time, one the victim, one a bystander in other processes; with group isolation the victim shares its processes with a group-mate, and both must be safe within the bound"
        );
        println!(
            "{:<30} {:>9} {:>16} {:>10} {:>13} {:>14} {:>11} {:>15}  safe means",
            "fault",
            "isolation",
            "to safe",
            "bound",
            "observed (ms)",
            "recovered (ms)",
            "max effort",
            "bystander gap"
        );
        for r in &results {
            println!(
                "{:<30} {:>9} {:>9.1} {:<6} {:>10} {:>13} {:>14} {:>7.2} N·m {:>12.1} ms  {}{}",
                r.name,
                r.isolation,
                r.time_to_safe_ms,
                r.unit,
                r.bound_ms,
                r.observed_ms
                    .map(|v| format!("{v:.1}"))
                    .unwrap_or_else(|| "-".into()),
                r.recovered_ms
                    .map(|v| format!("{v:.0}"))
                    .unwrap_or_else(|| "-".into()),
                r.max_effort_nm,
                r.bystander.max_state_gap_ms,
                r.safe_means,
                if r.holds() { "" } else { "  (BOUND MISSED)" }
            );
        }
        println!(
            "all within bounds, effort within the limit, bystander whole: {}",
            if all_hold { "yes" } else { "no" }
        );
    }
    Ok(if all_hold {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `tonus bench scale`: 1 to 32 simulated elbow trainers in real time.
pub fn scale(
    ctx: &tonus_bench_kit::Context,
    duration: f64,
    counts: &[usize],
    isolation: &[Isolation],
    under: &tonus_bench_kit::Under,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let namespace = ctx.namespace.as_str();
    if let Some(&n) = counts
        .iter()
        .find(|&&n| n == 0 || n > tonus_messages::MAX_TRAINERS)
    {
        anyhow::bail!(
            "--counts: {n} trainers; a session runs 1 to {}",
            tonus_messages::MAX_TRAINERS
        );
    }
    if !(duration.is_finite() && duration > 0.0) {
        anyhow::bail!("--duration must be a positive number of seconds (got {duration})");
    }
    // The floors first (they fork): what three processes that only wake
    // each other cost this machine, at 1 kHz (unpinned and on one CPU) and
    // in series (lockstep), with the loops' futex and with iceoryx2's
    // socket events beside it. The top-level figures are the futex's.
    let floor_cycles = ((duration * 1000.0) as u32).clamp(500, 5000);
    let mut floor = serde_json::json!({ "mechanism": Mechanism::Futex.name() });
    for m in [Mechanism::Futex, Mechanism::Socket] {
        // In series on one CPU, as the lockstep run below pins its roles.
        let serial = floor::serial_us(floor_cycles, Some(0), m)?;
        let unpinned = floor::serial_us(floor_cycles, None, m)?;
        floor[m.name()] = serde_json::json!({
            "unpinned_us_per_cycle": floor::periodic_us(1_000_000, floor_cycles, None, None, m)?,
            "pinned_us_per_cycle": floor::periodic_us(1_000_000, floor_cycles, Some(0), None, m)?,
            "serial_wall_us_per_round": serial.wall_us,
            "serial_cpu_us_per_round": serial.cpu_us,
            "serial_lost_rounds": serial.lost + unpinned.lost,
            "serial_unpinned_wall_us_per_round": unpinned.wall_us,
        });
    }
    // Loops in real time are placed by the kernel as SCHED_FIFO processes
    // (a woken one goes where nothing of its priority runs), which costs
    // their wake-ups more than at normal priority: their floor runs at the
    // roles' priorities, measured when a run below may be real time.
    let fifo_floor = under
        .realtime
        .iter()
        .any(|&m| m != tonus_config::RealtimeMode::Off)
        && tonus_realtime::permission().is_ok();
    if fifo_floor {
        let roles = Some(floor::Fifo {
            driver: tonus_roles::priority::DRIVER,
            controller: tonus_roles::priority::CONTROLLER,
            host: tonus_roles::priority::HOST_LOOP,
        });
        let m = Mechanism::Futex;
        floor["futex"]["fifo"] = serde_json::json!({
            "unpinned_us_per_cycle": floor::periodic_us(1_000_000, floor_cycles, None, roles, m)?,
            "pinned_us_per_cycle": floor::periodic_us(1_000_000, floor_cycles, Some(0), roles, m)?,
        });
    }
    for key in ["unpinned_us_per_cycle", "pinned_us_per_cycle"] {
        floor[key] = floor["futex"][key].clone();
    }
    let profile = ctx.profile("elbow-trainer.toml")?;
    let dir = std::env::temp_dir().join(format!("tonus-scale-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    signals::install();
    let mut runs = Vec::new();
    let started = Instant::now();
    let total = counts.len() * isolation.len() * under.realtime.len();
    // The load lasts through every run (the hogs are reaped after the last,
    // so no run's CPU counts theirs).
    let hogs = tonus_bench_kit::Load::start(under.load)?;
    for &rt in &under.realtime {
        for &mode in isolation {
            for &n in counts {
                let mut room = tonus_bench_kit::room("scale", &profile, n);
                if mode == Isolation::Group {
                    room.session.isolation_written = Some(tonus_config::Isolation::Group);
                    room.session.group_size = Some(tonus_config::MAX_GROUP_SIZE);
                } else {
                    room.session.isolation_written = Some(tonus_config::Isolation::Trainer);
                }
                let tag = format!("{}{n}{}", &mode.name()[..1], &rt.name()[..2]);
                let (session, opts) = ctx.generated_session(
                    &dir.join(format!("scale-{tag}.toml")),
                    &room,
                    format!("{namespace}-sc{tag}"),
                )?;
                let opts = RunOptions {
                    clock: Some(Clock::Realtime),
                    duration_s: Some(duration),
                    realtime: Some(rt),
                    ..opts
                };
                // The bare timer, in the same run: what the machine gives a
                // 1 kHz loop that does nothing while the trainers run.
                let ticks = (duration * 1000.0) as u64;
                let bare = std::thread::spawn(move || {
                    std::thread::sleep(Duration::from_millis(300));
                    tonus_ipc::clock::measure_timer(1_000_000, ticks.saturating_sub(600).max(1))
                });
                let cpu0 = tonus_ipc::clock::children_cpu_s();
                let wall0 = Instant::now();
                let summary = tonus_supervisor::run(&session, &opts);
                let wall = wall0.elapsed().as_secs_f64();
                let cpu = tonus_ipc::clock::children_cpu_s() - cpu0;
                let bare = bare
                    .join()
                    .map_err(|_| anyhow::anyhow!("the bare timer thread panicked"))?;
                let summary = summary?;
                let drivers: Vec<_> = summary
                    .trainers
                    .iter()
                    .filter_map(|t| t.driver.clone())
                    .collect();
                let ctls: Vec<_> = summary
                    .trainers
                    .iter()
                    .filter_map(|t| t.controller.clone())
                    .collect();
                let hosts: Vec<_> = summary
                    .trainers
                    .iter()
                    .filter_map(|t| t.behaviour_host.clone())
                    .collect();
                let cycles: u64 = drivers.iter().map(|d| d.cycles).sum();
                let missed: u64 = drivers.iter().map(|d| d.missed_deadlines).sum();
                let sim: f64 = drivers.iter().map(|d| d.device_step_s).sum();
                let law: f64 = ctls.iter().map(|c| c.update_s).sum();
                let steps: f64 = hosts.iter().map(|h| h.step_s).sum();
                let per_cycle_us = |s: f64| {
                    if cycles > 0 {
                        s * 1e6 / cycles as f64
                    } else {
                        0.0
                    }
                };
                let fifo = drivers
                    .iter()
                    .all(|d| d.realtime.as_ref().is_some_and(|r| r.is_fifo()));
                // While the loops ran (the supervisor's load windows, without
                // the start and the end): every group's CPU per cycle of the
                // clock, beside the floor of the same pinning and scheduling.
                let pinned = session.file.session.pin(n, Clock::Realtime);
                let loop_us: f64 = summary.groups.iter().map(|g| g.cpu_us_per_cycle).sum();
                let scheduled = if fifo {
                    &floor["futex"]["fifo"]
                } else {
                    &floor["futex"]
                };
                let floor_us = scheduled[if pinned {
                    "pinned_us_per_cycle"
                } else {
                    "unpinned_us_per_cycle"
                }]
                .as_f64()
                .unwrap_or(f64::NAN);
                runs.push(serde_json::json!({
                "trainers": n,
                "isolation": mode.name(),
                "realtime": rt.name(),
                "fifo": fifo,
                "load": under.load,
                "watchdog_trips": drivers.iter().map(|d| d.watchdog_trips).sum::<u64>(),
                "pinned": pinned,
                "loop_cpu_us_per_cycle": loop_us,
                "loop_windows": summary.groups.iter().map(|g| g.windows).min().unwrap_or(0),
                "floor_us_per_cycle": floor_us,
                "loop_vs_floor": loop_us / floor_us,
                "processes": summary.processes.iter().map(|p| p.pid).collect::<std::collections::BTreeSet<_>>().len(),
                "cycles": cycles,
                "missed_deadlines": missed,
                "missed_rate": if cycles > 0 { missed as f64 / cycles as f64 } else { 0.0 },
                "bare_timer_late_rate": bare.late_ticks as f64 / bare.ticks.max(1) as f64,
                "latency_us": summary.latency_us,
                "cpu_pct": 100.0 * cpu / wall,
                "cpu_us_per_trainer_cycle": per_cycle_us(cpu),
                "split_us_per_trainer_cycle": {
                    "simulation": per_cycle_us(sim),
                    "control_law": per_cycle_us(law),
                    "behaviour_steps": per_cycle_us(steps),
                    "rest": per_cycle_us(cpu - sim - law - steps),
                },
            }));
                if !json {
                    tonus_bench_kit::progress::report(
                        runs.len(),
                        total,
                        started,
                        &format!(
                            "{n} trainers, {} isolation, real time {}",
                            mode.name(),
                            rt.name()
                        ),
                    );
                }
            }
        }
    }
    // One trainer in lockstep, under the same load: a cycle is the three
    // wake-ups in series and the work, read against the serial floor
    // measured just before and just after it (this machine's speed drifts
    // over the minutes of the runs above; the floor of the start can be of
    // another hour).
    let serial_before = floor::serial_us(floor_cycles, Some(0), Mechanism::Futex)?;
    let lockstep = {
        let mut room = tonus_bench_kit::room("scale", &profile, 1);
        room.session.isolation_written = Some(tonus_config::Isolation::Trainer);
        let (session, opts) = ctx.generated_session(
            &dir.join("scale-lockstep.toml"),
            &room,
            format!("{namespace}-scls"),
        )?;
        let opts = RunOptions {
            clock: Some(Clock::Lockstep),
            duration_s: Some(duration),
            ..opts
        };
        let summary = tonus_supervisor::run(&session, &opts)?;
        let d = summary
            .trainers
            .first()
            .and_then(|t| t.driver.clone())
            .context("the lockstep run left no driver report")?;
        let serial_after = floor::serial_us(floor_cycles, Some(0), Mechanism::Futex)?;
        let wall_us = d.wall_s * 1e6 / d.cycles.max(1) as f64;
        let serial_us = (serial_before.wall_us + serial_after.wall_us) / 2.0;
        serde_json::json!({
            "cycles": d.cycles,
            "wall_us_per_cycle": wall_us,
            "serial_floor_us_per_round": serial_us,
            "serial_floor_lost_rounds": serial_before.lost + serial_after.lost,
            "vs_serial_floor": wall_us / serial_us,
        })
    };
    drop(hogs);
    let _ = std::fs::remove_dir_all(&dir);
    if json {
        println!(
            "{}",
            serde_json::json!({ "bench": "scale", "duration_s": duration, "wake_floor": floor, "lockstep": lockstep, "runs": runs })
        );
        return Ok(ExitCode::SUCCESS);
    }
    tonus_bench_kit::progress::finish();
    println!(
        "bench scale: simulated elbow trainers at 1 kHz in real time, {duration} s each, this machine ({} cores), {} CPU hog(s) beside them",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        under.load
    );
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    for m in [Mechanism::Futex, Mechanism::Socket] {
        let fl = &floor[m.name()];
        println!(
            "the floor ({}{}): three processes that only wake each other at 1 kHz use {:.1} us per cycle ({:.1} % of a core), {:.1} us ({:.1} %) on one CPU; three wake-ups in series take {:.1} us on one CPU ({:.1} us of CPU), {:.1} us unpinned",
            m.name(),
            if m == Mechanism::Futex {
                ", the loops'"
            } else {
                ", iceoryx2's events"
            },
            f(&fl["unpinned_us_per_cycle"]),
            f(&fl["unpinned_us_per_cycle"]) / 10.0,
            f(&fl["pinned_us_per_cycle"]),
            f(&fl["pinned_us_per_cycle"]) / 10.0,
            f(&fl["serial_wall_us_per_round"]),
            f(&fl["serial_cpu_us_per_round"]),
            f(&fl["serial_unpinned_wall_us_per_round"]),
        );
    }
    let fl = &floor["futex"]["fifo"];
    if fl.is_object() {
        println!(
            "the floor (futex) at the loops' real-time priorities (SCHED_FIFO {}, {}, {}): {:.1} us per cycle ({:.1} % of a core), {:.1} us ({:.1} %) on one CPU; a run in real time is compared with it",
            tonus_roles::priority::DRIVER,
            tonus_roles::priority::CONTROLLER,
            tonus_roles::priority::HOST_LOOP,
            f(&fl["unpinned_us_per_cycle"]),
            f(&fl["unpinned_us_per_cycle"]) / 10.0,
            f(&fl["pinned_us_per_cycle"]),
            f(&fl["pinned_us_per_cycle"]) / 10.0,
        );
    }
    println!(
        "lockstep: one trainer's cycle takes {:.1} us ({} cycles), {:.2}x the three serial wake-ups' {:.1} us (on one CPU, measured just before and after it)",
        f(&lockstep["wall_us_per_cycle"]),
        lockstep["cycles"],
        f(&lockstep["vs_serial_floor"]),
        f(&lockstep["serial_floor_us_per_round"]),
    );
    println!(
        "{:>8} {:>9} {:>9} {:>5} {:>10} {:>10} {:>5} {:>7} {:>7} {:>8} {:>8} {:>6} {:>8} {:>8} {:>7}   us per trainer-cycle: sim / law / behaviour / rest",
        "trainers",
        "isolation",
        "real time",
        "procs",
        "missed",
        "bare late",
        "trips",
        "p50 us",
        "p99 us",
        "p99.9 us",
        "max us",
        "CPU %",
        "us/cycle",
        "loop us",
        "x floor"
    );
    // Both modes side by side: by count, then mode.
    let mut order: Vec<&serde_json::Value> = runs.iter().collect();
    order.sort_by_key(|r| r["trainers"].as_u64().unwrap_or(0));
    for r in order {
        let l = &r["latency_us"];
        let c = &r["split_us_per_trainer_cycle"];
        println!(
            "{:>8} {:>9} {:>9} {:>5} {:>10.2e} {:>10.2e} {:>5} {:>7.0} {:>7.0} {:>8.0} {:>8.0} {:>6.1} {:>8.1} {:>8.1} {:>7.2}   {:.2} / {:.2} / {:.2} / {:.1}",
            r["trainers"],
            r["isolation"].as_str().unwrap_or(""),
            format!(
                "{}{}",
                r["realtime"].as_str().unwrap_or(""),
                if r["fifo"] == true { " (fifo)" } else { "" }
            ),
            r["processes"],
            f(&r["missed_rate"]),
            f(&r["bare_timer_late_rate"]),
            r["watchdog_trips"],
            f(&l["p50"]),
            f(&l["p99"]),
            f(&l["p999"]),
            f(&l["max"]),
            f(&r["cpu_pct"]),
            f(&r["cpu_us_per_trainer_cycle"]),
            f(&r["loop_cpu_us_per_cycle"]),
            f(&r["loop_vs_floor"]),
            f(&c["simulation"]),
            f(&c["control_law"]),
            f(&c["behaviour_steps"]),
            f(&c["rest"]),
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// A session rewritten with every trainer simulated (for `bench loop`
/// beside a session on hardware); the file is removed on drop.
pub struct SimulatedCopy(std::path::PathBuf);

impl SimulatedCopy {
    /// The rewritten session.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for SimulatedCopy {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// `session` with every `[trainer.backend]` removed and its profile paths
/// made absolute, if any trainer had a backend table (None: nothing to compare).
pub fn simulated_copy(session: &Path) -> anyhow::Result<Option<SimulatedCopy>> {
    copy_with(session, "direct", |doc| {
        let mut any = false;
        if let Some(toml::Value::Array(trainers)) = doc.get_mut("trainer") {
            for t in trainers.iter_mut().filter_map(toml::Value::as_table_mut) {
                any |= t.remove("backend").is_some();
            }
        }
        any
    })
}

/// `session` with `[session] passivity = "off"`: the loop without the
/// passivity observer and controller.
pub fn passivity_off_copy(session: &Path) -> anyhow::Result<SimulatedCopy> {
    let copy = copy_with(session, "passivity-off", |doc| {
        if let Some(s) = doc
            .entry("session")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
        {
            s.insert("passivity".into(), toml::Value::String("off".into()));
        }
        true
    })?;
    copy.context("no copy of the session")
}

/// A temporary copy of `session` as `edit` changes it (None when `edit`
/// says nothing changed), its trainers' profile paths made absolute.
fn copy_with(
    session: &Path,
    tag: &str,
    edit: impl FnOnce(&mut toml::Table) -> bool,
) -> anyhow::Result<Option<SimulatedCopy>> {
    let text = std::fs::read_to_string(session)
        .with_context(|| format!("reading {}", session.display()))?;
    let mut doc: toml::Table =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", session.display()))?;
    if !edit(&mut doc) {
        return Ok(None);
    }
    let dir = session.parent().unwrap_or(Path::new("."));
    if let Some(toml::Value::Array(trainers)) = doc.get_mut("trainer") {
        for t in trainers.iter_mut().filter_map(toml::Value::as_table_mut) {
            if let Some(toml::Value::String(p)) = t.get_mut("profile") {
                let abs = std::path::absolute(dir.join(&*p))?;
                *p = abs.to_string_lossy().into_owned();
            }
        }
    }
    let path = std::env::temp_dir().join(format!("tonus-bench-{tag}-{}.toml", std::process::id()));
    std::fs::write(&path, toml::to_string(&doc)?)?;
    Ok(Some(SimulatedCopy(path)))
}
