//! A running session's status as `tonus status --json`, the station and
//! `top` show it, and what an action did, in a sentence.

use crate::{Estopped, Released};
use serde::{Deserialize, Serialize};
use tonus_messages::{SessionStatus, TrainerState, TrainerStatus, read_str};

/// `tonus status --json`: a running session, as its supervisor publishes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionReport {
    /// The session's name.
    pub session: String,
    /// The supervisor's process.
    pub supervisor_pid: u32,
    /// Every trainer of the session.
    pub trainers: Vec<TrainerReport>,
}

impl SessionReport {
    /// The report of a published status.
    pub fn of(s: &SessionStatus) -> Self {
        Self {
            session: read_str(&s.session),
            supervisor_pid: s.pid,
            trainers: s.listed().iter().map(TrainerReport::of).collect(),
        }
    }
}

/// One value per role of a trainer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PerRole<T> {
    /// The device driver's.
    pub driver: T,
    /// The controller's.
    pub controller: T,
    /// The behaviour host's.
    pub behaviour_host: T,
}

impl<T> PerRole<T> {
    fn of<U>(v: &[U; 3], f: impl Fn(&U) -> T) -> Self {
        Self {
            driver: f(&v[0]),
            controller: f(&v[1]),
            behaviour_host: f(&v[2]),
        }
    }
}

/// The controller's loop latency, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    /// Median (`tonus_stats` quantile 0.5).
    pub p50: f64,
    /// Largest.
    pub max: f64,
}

/// One trainer of a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerReport {
    /// Its id in the session.
    pub id: String,
    /// `starting`, `running`, `degraded`, `failed` or `stopped`.
    pub state: String,
    /// Each role's process (0: none).
    pub processes: PerRole<u32>,
    /// The behaviour it runs.
    pub behaviour: String,
    /// The loop's measured rate, Hz.
    pub rate_hz: f64,
    /// Loop cycles.
    pub cycles: u64,
    /// Cycles that missed their deadline.
    pub missed_deadlines: u64,
    /// The controller's loop latency.
    pub latency_us: Latency,
    /// Faults seen.
    pub faults: u64,
    /// The last of them, in words.
    pub last_fault: String,
    /// Roles restarted.
    pub restarts: u32,
    /// Where it is recorded ("" when it is not).
    pub recording: String,
    /// How each role's loop runs.
    pub realtime: PerRole<RealtimeReport>,
    /// The passivity observer and controller, now.
    pub passivity: PassivityNow,
}

/// What the passivity observer sees now.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PassivityNow {
    /// What the behaviour has given the person since it took over, summed
    /// over the joints, J (negative: it took energy).
    pub behaviour_energy_j: f64,
    /// Periods the passivity controller added damping in.
    pub damping_cycles: u64,
}

impl TrainerReport {
    /// The report of one trainer's published status.
    pub fn of(t: &TrainerStatus) -> Self {
        Self {
            id: read_str(&t.id),
            state: TrainerState::from_u32(t.state).name().into(),
            processes: PerRole::of(&t.pids, |p| *p),
            behaviour: read_str(&t.behaviour),
            rate_hz: t.rate_hz,
            cycles: t.cycles,
            missed_deadlines: t.missed_deadlines,
            latency_us: Latency {
                p50: t.latency_p50_us,
                max: t.latency_max_us,
            },
            faults: t.faults,
            last_fault: read_str(&t.last_fault),
            restarts: t.restarts,
            recording: read_str(&t.recording),
            realtime: PerRole::of(&t.realtime, RealtimeReport::of),
            passivity: PassivityNow {
                behaviour_energy_j: t.behaviour_energy_j,
                damping_cycles: t.passivity_cycles,
            },
        }
    }
}

/// How one role's loop runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealtimeReport {
    /// `fifo`, `other`, or `unknown` before the role has said.
    pub policy: String,
    /// The real-time priority (0 at normal priority).
    pub priority: u32,
    /// The CPU its loop thread last ran on.
    pub cpu: Option<i32>,
    /// Its memory is locked.
    pub memory_locked: bool,
    /// Why it runs at normal priority, in words (None: it does not, or
    /// real time was not asked for).
    pub why_not: Option<String>,
}

impl RealtimeReport {
    /// The report of a role's published state.
    pub fn of(s: &tonus_messages::RealtimeState) -> Self {
        Self {
            policy: tonus_realtime::policy_name(s).into(),
            priority: s.priority,
            cpu: (s.cpu >= 0).then_some(s.cpu),
            memory_locked: s.flags & tonus_messages::RealtimeState::FLAG_LOCKED != 0,
            why_not: tonus_realtime::why_words(s).map(String::from),
        }
    }
}

/// The kind of joint `j` of trainer `t`, as its status says.
pub fn joint_kind(t: &TrainerStatus, j: usize) -> tonus_device::JointKind {
    if t.prismatic(j) {
        tonus_device::JointKind::Prismatic
    } else {
        tonus_device::JointKind::Revolute
    }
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
