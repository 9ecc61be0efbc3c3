//! A running session's status as `tonus status --json`, the station and
//! `top` show it, and what an action did, in a sentence.

use crate::{Estopped, Released};
use tonus_messages::{SessionStatus, TrainerState, TrainerStatus, read_str};

/// One trainer of the session's status as `tonus status --json` prints it.
pub fn trainer_json(t: &TrainerStatus) -> serde_json::Value {
    serde_json::json!({
        "id": read_str(&t.id),
        "state": TrainerState::from_u32(t.state).name(),
        "processes": { "driver": t.pids[0], "controller": t.pids[1], "behaviour_host": t.pids[2] },
        "behaviour": read_str(&t.behaviour),
        "rate_hz": t.rate_hz,
        "cycles": t.cycles,
        "missed_deadlines": t.missed_deadlines,
        "latency_us": { "p50": t.latency_p50_us, "max": t.latency_max_us },
        "faults": t.faults,
        "last_fault": read_str(&t.last_fault),
        "restarts": t.restarts,
        "recording": read_str(&t.recording),
        "realtime": {
            "driver": realtime_json(&t.realtime[0]),
            "controller": realtime_json(&t.realtime[1]),
            "behaviour_host": realtime_json(&t.realtime[2]),
        },
    })
}

/// How one role's loop runs, as `tonus status --json` and the station say it.
pub fn realtime_json(s: &tonus_messages::RealtimeState) -> serde_json::Value {
    serde_json::json!({
        "policy": tonus_realtime::policy_name(s),
        "priority": s.priority,
        "cpu": (s.cpu >= 0).then_some(s.cpu),
        "memory_locked": s.flags & tonus_messages::RealtimeState::FLAG_LOCKED != 0,
        "why_not": tonus_realtime::why_words(s),
    })
}

/// The kind of joint `j` of trainer `t`, as its status says.
pub fn joint_kind(t: &TrainerStatus, j: usize) -> tonus_device::JointKind {
    if t.prismatic(j) {
        tonus_device::JointKind::Prismatic
    } else {
        tonus_device::JointKind::Revolute
    }
}

/// The session's status as `tonus status --json` prints it.
pub fn status_json(s: &SessionStatus) -> serde_json::Value {
    let trainers = s.listed();
    let list: Vec<serde_json::Value> = trainers.iter().map(trainer_json).collect();
    serde_json::json!({ "session": read_str(&s.session), "supervisor_pid": s.pid, "trainers": list })
}

impl Released {
    /// What the release did, in a sentence.
    pub fn words(&self, trainer: &str) -> String {
        match self {
            Released::Released { driver_pid } => {
                format!(
                    "released the driver of {trainer} (pid {driver_pid}): the output ramps back on"
                )
            }
            Released::NotStopped => {
                format!("trainer {trainer} is not stopped (its output is on); nothing to release")
            }
        }
    }
}

impl Estopped {
    /// What the e-stop did, in a sentence.
    pub fn words(&self, trainer: &str) -> String {
        format!(
            "e-stop: the driver of {trainer} (pid {}) turned the output off ({:.1} ms after the request)",
            self.driver_pid,
            self.latency_s * 1e3
        )
    }
}
