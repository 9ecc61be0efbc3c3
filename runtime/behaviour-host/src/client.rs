//! The behaviour host's client: asks a trainer's behaviour host to swap
//! behaviours and follows the swap to its end (`tonus swap`, the station,
//! the benches).

use anyhow::{Context, bail};
use std::time::{Duration, Instant};
use tonus_ipc::{Namespace, next_response, topics};
use tonus_messages::{SwapRequest, SwapResponse, SwapStatus, read_str};
use tonus_plugin::Value;

/// How a swap went.
pub struct Outcome {
    /// The last answer (took over, failed or refused).
    pub last: SwapResponse,
    /// Wall time from request to the last answer.
    pub wall: Duration,
}

impl Outcome {
    /// The final status.
    pub fn status(&self) -> Option<SwapStatus> {
        SwapStatus::from_u32(self.last.status)
    }
}

/// The outcome as `tonus swap --json` prints it.
pub fn outcome_json(outcome: &Outcome) -> serde_json::Value {
    let l = &outcome.last;
    serde_json::json!({
        "status": match outcome.status() {
            Some(SwapStatus::TookOver) => "took-over",
            Some(SwapStatus::Refused) => "refused",
            Some(SwapStatus::Failed) => "failed",
            _ => "unknown",
        },
        "message": read_str(&l.message),
        "requested_cycle": l.requested_cycle,
        "takeover_cycle": l.takeover_cycle,
        "takeover_cycles": l.takeover_cycle.saturating_sub(l.requested_cycle),
        "missed_deadlines": l.missed_deadlines,
        "max_effort_step": l.max_effort_step,
        "effort_step_bound": l.effort_step_bound,
        "wall_ms": outcome.wall.as_secs_f64() * 1e3,
    })
}

/// Encodes a swap request.
pub fn request(
    behaviour: &str,
    entries: &[(String, Value)],
    reload: bool,
) -> anyhow::Result<SwapRequest> {
    crate::swap_request(behaviour, entries, reload).map_err(|e| anyhow::anyhow!(e))
}

/// Sends `req` to trainer `trainer` and waits up to `timeout` for its end.
pub fn swap(
    namespace: &str,
    trainer: &str,
    req: SwapRequest,
    timeout: Duration,
) -> anyhow::Result<Outcome> {
    let ns = Namespace::trainer(namespace, trainer)?;
    if ns.live_node_pids().is_empty() {
        bail!(
            "trainer {trainer} is not running (no nodes in namespace {})",
            ns.prefix()
        );
    }
    let outcome = exchange(&ns, trainer, req, timeout);
    // Our ports are gone: if the trainer ended meanwhile, however the
    // exchange ended, leave nothing of its namespace behind (a live one is
    // never touched).
    ns.remove_leftovers();
    outcome
}

/// Sends `req` and collects the responses until the swap's end.
fn exchange(
    ns: &Namespace,
    trainer: &str,
    req: SwapRequest,
    timeout: Duration,
) -> anyhow::Result<Outcome> {
    let node = ns.node(&format!("swap-{}", std::process::id()))?;
    let client = ns.client(&node, topics::CONTROL_BEHAVIOUR)?;
    let started = Instant::now();
    let pending = client.send(req).context("sending the swap request")?;
    let mut first = None;
    loop {
        if tonus_ipc::signals::stop_requested() {
            bail!("stopped by a signal before the swap ended");
        }
        if started.elapsed() > timeout {
            bail!(
                "no {} from trainer {trainer} within {timeout:?}",
                if first.is_some() {
                    "takeover"
                } else {
                    "answer"
                }
            );
        }
        match next_response(&pending)? {
            Some(r) => {
                if first.is_none() {
                    first = Some(r);
                }
                if SwapStatus::from_u32(r.status) != Some(SwapStatus::Accepted) {
                    return Ok(Outcome {
                        last: r,
                        wall: started.elapsed(),
                    });
                }
            }
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
}

/// One line per answer, for people.
pub fn describe(o: &Outcome, period_s: f64) -> String {
    let l = &o.last;
    match o.status() {
        Some(SwapStatus::TookOver) => {
            let cycles = l.takeover_cycle.saturating_sub(l.requested_cycle);
            format!(
                "swap in the loop after cycle {}; took over at cycle {} ({} cycles, {:.1} ms); missed deadlines during the swap: {}; largest effort step in the cross-fade {:.4} (window bound {:.4}; N·m, or N on a linear joint)",
                l.requested_cycle,
                l.takeover_cycle,
                cycles,
                cycles as f64 * period_s * 1e3,
                l.missed_deadlines,
                l.max_effort_step,
                l.effort_step_bound
            )
        }
        _ => format!("swap {}: {}", status_word(o.status()), read_str(&l.message)),
    }
}

fn status_word(s: Option<SwapStatus>) -> &'static str {
    match s {
        Some(SwapStatus::Refused) => "refused",
        Some(SwapStatus::Failed) => "failed",
        Some(SwapStatus::TookOver) => "done",
        Some(SwapStatus::Accepted) => "accepted",
        None => "answered oddly",
    }
}
