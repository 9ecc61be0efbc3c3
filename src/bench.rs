//! Benchmarks that run the real processes and print their numbers.

use crate::swap;
use anyhow::{Context, bail};
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tonus_config::Clock;
use tonus_elbow_trainer::conditions::CONDITIONS;
use tonus_ipc::{Namespace, signals, topics};
use tonus_messages::{HostStatus, SwapStatus};
use tonus_plugin::Value;
use tonus_supervisor::RunOptions;

fn quantile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

/// `tonus bench swap`: `swaps` swaps through the 15 conditions in real time.
pub fn swap(
    namespace: &str,
    session_path: &Path,
    swaps: usize,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let session = crate::load(session_path)?;
    let trainer = session
        .trainers
        .first()
        .context("the session has no trainer")?
        .id
        .clone();
    let period_s = session.trainers[0].profile.device().period_s();
    signals::install();
    let opts = RunOptions {
        session_path: session_path.to_path_buf(),
        namespace_base: namespace.to_string(),
        clock: Some(Clock::Realtime),
        duration_s: Some(24.0 * 3600.0),
        exe: std::env::current_exe()?,
        trace_dir: None,
    };
    let runner = std::thread::spawn(move || tonus_supervisor::run(&session, &opts));
    // Wait for the behaviour host to publish its status: the trainer is up.
    let ns = Namespace::trainer(namespace, &trainer)?;
    let node = ns.node(&format!("bench-swap-{}", std::process::id()))?;
    let status = ns.subscriber::<HostStatus>(&node, topics::STATUS_BEHAVIOUR_HOST)?;
    let started = Instant::now();
    while status.latest()?.is_none() {
        if started.elapsed() > Duration::from_secs(20) || runner.is_finished() {
            signals::request_stop();
            let _ = runner.join();
            bail!("the trainer did not come up");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(status);
    drop(node);
    std::thread::sleep(Duration::from_millis(300));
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
        let outcome = swap::swap(
            namespace,
            &trainer,
            swap::request(c.behaviour, &entries, false)?,
            Duration::from_secs(10),
        );
        match outcome {
            Ok(o) if o.status() == Some(SwapStatus::TookOver) => {
                let l = o.last;
                let cycles = l.takeover_cycle.saturating_sub(l.requested_cycle);
                latencies.push(cycles);
                swap_cycles += cycles;
                missed += l.missed_deadlines;
                if l.max_step_nm > worst_step {
                    worst_step = l.max_step_nm;
                    bound_at_worst = l.step_bound_nm;
                }
                if l.step_bound_nm > 0.0 {
                    worst_ratio = worst_ratio.max(l.max_step_nm / l.step_bound_nm);
                }
            }
            Ok(o) => {
                failures += 1;
                eprintln!("swap {k} to {}: {}", c.label, swap::describe(&o, period_s));
            }
            Err(e) => {
                failures += 1;
                eprintln!("swap {k} to {}: {e:#}", c.label);
            }
        }
        if !json {
            crate::progress::report(k + 1, swaps, swaps_started, c.label);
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
        quantile(&latencies, 0.5),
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
