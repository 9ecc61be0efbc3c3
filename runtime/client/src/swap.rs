//! A swap's request and outcome, as `tonus swap`, the station and the
//! benches say them.

use std::time::Duration;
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

    /// The outcome as `tonus swap --json` prints it.
    pub fn json(&self) -> serde_json::Value {
        let l = &self.last;
        serde_json::json!({
            "status": self.status().map_or("unknown", SwapStatus::name),
            "message": read_str(&l.message),
            "requested_cycle": l.requested_cycle,
            "takeover_cycle": l.takeover_cycle,
            "takeover_cycles": l.takeover_cycle.saturating_sub(l.requested_cycle),
            "missed_deadlines": l.missed_deadlines,
            "max_effort_step": l.max_effort_step,
            "effort_step_bound": l.effort_step_bound,
            "wall_ms": self.wall.as_secs_f64() * 1e3,
        })
    }

    /// One line, for people; `period_s` is the trainer's loop period.
    pub fn describe(&self, period_s: f64) -> String {
        let l = &self.last;
        match self.status() {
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
            _ => format!(
                "swap {}: {}",
                status_word(self.status()),
                read_str(&l.message)
            ),
        }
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

/// Encodes a swap request: `behaviour` (a name on the plugin path, or a
/// path) with its parameters; `reload` loads its library anew.
pub fn request(
    behaviour: &str,
    entries: &[(String, Value)],
    reload: bool,
) -> anyhow::Result<SwapRequest> {
    tonus_roles::swap::swap_request(behaviour, entries, reload).map_err(|e| anyhow::anyhow!(e))
}

/// A request's behaviour and parameters (what a host says it runs).
pub fn entries(request: &SwapRequest) -> (String, Vec<(String, Value)>) {
    tonus_roles::swap::request_entries(request)
}
