//! What each role prints on stdout at exit, one JSON object per trainer it
//! served, and what the supervisor reads back: the roles write these types,
//! the supervisor and the tools read them, and neither needs the other.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
pub use tonus_realtime::{PageFaults, Realtime, Steady};

// ---- the driver

/// Latency of the loop, µs: driver publishes a state → driver holds the command computed from it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LatencyUs {
    /// Median.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub p50: f64,
    /// 99th percentile.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub p99: f64,
    /// 99.9th percentile.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub p999: f64,
    /// Largest.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub max: f64,
}

/// Range a joint covered during the session.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointReport {
    /// Joint name.
    pub name: String,
    /// Revolute (rad, N·m) or prismatic (m, N): the units of the fields below.
    pub kind: tonus_device::JointKind,
    /// Smallest position, rad (or m).
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub position_min: f64,
    /// Largest position, rad (or m).
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub position_max: f64,
    /// Largest |effort| applied, N·m (or N).
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub effort_peak: f64,
    /// The effort limit of the profile.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub effort_limit: f64,
}

/// What the driver prints on stdout at exit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DriverReport {
    /// `"driver"`.
    pub role: String,
    /// The trainer whose device this was.
    #[serde(default)]
    pub trainer: String,
    /// Process id.
    pub pid: u32,
    /// Cycles completed.
    pub cycles: u64,
    /// Cycles whose command (computed from the previous state) had not arrived at the tick.
    pub missed_deadlines: u64,
    /// Ticks that woke more than half a period late.
    pub late_ticks: u64,
    /// Times the command watchdog turned the output off.
    pub watchdog_trips: u64,
    /// Times the joint speed exceeded its limit.
    pub overspeed_trips: u64,
    /// E-stops served.
    pub estops: u64,
    /// Re-enables served.
    pub enables: u64,
    /// Cycles run with the output off (fault latched), e-stops included.
    pub fault_cycles: u64,
    /// Of `fault_cycles`, those an e-stop latched (asked for, not a fault).
    #[serde(default)]
    pub estop_cycles: u64,
    /// State-to-command latency.
    pub latency_us: LatencyUs,
    /// Wall time of the loop, s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub wall_s: f64,
    /// Device time simulated, s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub device_s: f64,
    /// Per joint.
    pub joints: Vec<JointReport>,
    /// Why the loop ended.
    pub ended: String,
    /// CPU time of the driver process, s, divided by `group_size`.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub cpu_s: f64,
    /// How many devices the driver process stepped (its execution group).
    #[serde(default = "one")]
    pub group_size: usize,
    /// Wall time spent stepping and reading the device (the simulation), s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub device_step_s: f64,
    /// A physically impossible device state (the driver's plausibility check) that
    /// turned the output off and stopped the loop, with the cycle it came in.
    #[serde(default)]
    pub device_fault: Option<DeviceFault>,
    /// The longest interval between two consecutive state publishes once
    /// the clock runs (from cycle 1), µs: what a stall of this loop shows.
    #[serde(default, deserialize_with = "tonus_device::lenient::f64")]
    pub max_state_gap_us: f64,
    /// Every e-stop requested on the topic: the cycle it latched in, and
    /// how many cycles had begun after the request was sent before that one
    /// (0: the first cycle that could see it turned the output off).
    #[serde(default)]
    pub estop_latches: Vec<EstopLatch>,
    /// Lockstep with a recorder: how long the loop waited for it, s, and
    /// whether it went on without it (silent for a second: gone).
    #[serde(default, deserialize_with = "tonus_device::lenient::f64")]
    pub recorder_wait_s: f64,
    /// See `recorder_wait_s`.
    #[serde(default)]
    pub recorder_given_up: bool,
    /// Each trip of the command watchdog (the first 256): the cycle it turned
    /// the output off in and the state of the last fresh command before it.
    #[serde(default)]
    pub watchdog_entries: Vec<WatchdogEntry>,
    /// Times the driver ramped the output back on by itself after a stall
    /// (the driver's safety core).
    #[serde(default)]
    pub resumes: u64,
    /// Every interval the output was off or ramping back on after a trip or
    /// an e-stop (the first 1024): when, how long, why,
    /// and how it came back.
    #[serde(default)]
    pub off_intervals: Vec<OffInterval>,
    /// How many there were in all.
    #[serde(default)]
    pub off_intervals_total: u64,
    /// The device's own counters (hardware: frames received, ignored).
    #[serde(default)]
    pub device_counters: std::collections::BTreeMap<String, u64>,
    /// How its loop thread was scheduled (real time or not, and why).
    #[serde(default)]
    pub realtime: Option<Realtime>,
    /// Its loop thread's steady state: allocations and page faults after warm-up.
    #[serde(default)]
    pub steady: Option<Steady>,
}

/// When the command watchdog tripped.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct WatchdogEntry {
    /// The cycle whose output it turned off (ramped down from).
    pub cycle: u64,
    /// The state the last fresh command was computed from (None: none yet).
    pub last_fresh_seq: Option<u64>,
}

/// When an e-stop request took effect.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct EstopLatch {
    /// The request's `seq`.
    pub request_seq: u64,
    /// The cycle whose command was turned off (its state carries no effort).
    pub cycle: u64,
    /// Cycles that began after the request was sent, before `cycle`.
    pub cycles_late: u64,
    /// The largest |effort| applied in `cycle`, N·m (or N): 0 when off.
    pub effort: f64,
}

/// A device state that cannot be real: the output went off in its cycle.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DeviceFault {
    /// The cycle whose state it was.
    pub cycle: u64,
    /// What was impossible.
    pub what: String,
}

/// The exit code of a driver that stopped on a [`DeviceFault`].
pub const EXIT_DEVICE_FAULT: u8 = 3;

/// Why the output went off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Cause {
    /// The command watchdog: no fresh command within the timeout (one
    /// computed from a state a stalled drive of this host had nothing new
    /// for is not fresh: `Device::feedback_stale` of tonus-device).
    Watchdog,
    /// A joint over its speed limit.
    Overspeed,
    /// An e-stop (topic or signal).
    EStop,
}

/// How the output came back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WayBack {
    /// The driver itself, once fresh commands flowed again (see the module).
    Resumed,
    /// An enable request (the supervisor's policy, or `tonus estop --release`).
    ReEnabled,
}

/// One interval with the output off or ramping back on.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct OffInterval {
    /// The cycle it went off in.
    pub start_cycle: u64,
    /// Cycles until the output was active again (None: still off at the end).
    pub cycles: Option<u64>,
    /// Why.
    pub cause: Cause,
    /// Watchdog: did the controller process change (a restart) before the
    /// output came back? None: it did not come back.
    pub controller_restarted: Option<bool>,
    /// Watchdog: from the arrival of the last fresh command before the trip
    /// to the first one after it, ms (what the stall lasted as the driver
    /// saw it); the longest, when it tripped again while ramping back (one
    /// interval). None: none came.
    pub stall_ms: Option<f64>,
    /// How it came back.
    pub way_back: Option<WayBack>,
    /// Watchdog: the driver would have resumed (the same controller's
    /// fresh commands within the resume window) but had resumed
    /// its most times in ten seconds already (the driver's `MAX_RESUMES`), so it
    /// waited for an enable request instead.
    #[serde(default)]
    pub resume_budget_spent: bool,
    /// Watchdog: times the driver resumed by itself within this interval (a
    /// stall during the ramp back on goes on with the interval, so one
    /// interval may hold several; its `way_back` is the last).
    #[serde(default)]
    pub resumes: u32,
    /// Watchdog: still off when the loop ended, but its controller was
    /// answering again (fresh commands from the same process, not yet the
    /// run of them a resume waits for): a stall the end cut short.
    #[serde(default)]
    pub resuming_at_end: bool,
}

impl OffInterval {
    /// The machine's stall, not a failure: a watchdog trip with the same
    /// controller alive, ramped back on by the driver itself once that
    /// controller's commands came again, or, on a machine that stalled more
    /// often than the driver resumes, one it would have resumed, re-enabled
    /// by the supervisor, or one the loop's end cut short while that
    /// controller answered again. (On a kernel without preemption a busy
    /// machine holds a real-time loop a few ms; a failure does not end this
    /// way.)
    pub fn machine_stall(&self) -> bool {
        self.cause == Cause::Watchdog
            && self.controller_restarted == Some(false)
            && match self.way_back {
                Some(WayBack::Resumed) => true,
                Some(WayBack::ReEnabled) => self.resume_budget_spent,
                None => self.resuming_at_end,
            }
    }

    /// [`OffInterval::machine_stall`] of an interval as a report's JSON
    /// holds it (false for anything that is not one).
    pub fn machine_stall_json(value: &serde_json::Value) -> bool {
        serde_json::from_value::<OffInterval>(value.clone()).is_ok_and(|x| x.machine_stall())
    }
}

// ---- the controller

/// What the controller prints on stdout at exit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ControllerReport {
    /// `"controller"`.
    pub role: String,
    /// The trainer it controlled.
    #[serde(default)]
    pub trainer: String,
    /// Process id.
    pub pid: u32,
    /// Commands computed.
    pub cycles: u64,
    /// Commands computed with the safe behaviour because the reference was stale.
    pub fallback_cycles: u64,
    /// Times the controller fell back.
    pub fallbacks: u64,
    /// Each fall-back to the safe behaviour (the first 256): the state it
    /// began on and the state of the last fresh reference before it, so the
    /// cycles a stale reference lasted are the loop's own count.
    #[serde(default)]
    pub fallback_entries: Vec<FallbackEntry>,
    /// RMS of desired minus estimated interaction torque while the joints move
    /// inside their range of motion (the paper's "throughout the ROM"), per joint.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub rmse_nm: Vec<f64>,
    /// The same over every cycle, contact with the stops and rest included.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub rmse_all_nm: Vec<f64>,
    /// Cycles that counted for `rmse_nm`.
    pub rmse_cycles: u64,
    /// `rmse_nm` restricted to positive velocity (extension on the task trainer), per joint.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub rmse_positive_nm: Vec<f64>,
    /// `rmse_nm` restricted to negative velocity (flexion), per joint.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub rmse_negative_nm: Vec<f64>,
    /// Largest |desired| interaction torque, per joint.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub peak_desired_nm: Vec<f64>,
    /// Largest |desired| while `rmse_positive_nm` counts, per joint.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub peak_desired_positive_nm: Vec<f64>,
    /// Largest |desired| while `rmse_negative_nm` counts, per joint.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub peak_desired_negative_nm: Vec<f64>,
    /// Mean |behaviour torque| of the references used, per joint.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub mean_behaviour_nm: Vec<f64>,
    /// Largest |behaviour torque| of the references used, per joint.
    #[serde(deserialize_with = "tonus_device::lenient::vec_f64")]
    pub peak_behaviour_nm: Vec<f64>,
    /// CPU time of the controller process, s, divided by `group_size`.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub cpu_s: f64,
    /// How many trainers the controller process computed.
    #[serde(default = "one")]
    pub group_size: usize,
    /// Wall time spent in the device's control law, s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub update_s: f64,
    /// How its loop thread was scheduled (real time or not, and why).
    #[serde(default)]
    pub realtime: Option<Realtime>,
    /// Its loop thread's steady state: allocations and page faults after warm-up.
    #[serde(default)]
    pub steady: Option<Steady>,
    /// The passivity observer and controller.
    #[serde(default)]
    pub passivity: PassivityReport,
}

/// A stretch of periods in which the controller added damping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PassivityEvent {
    /// The joint.
    pub joint: usize,
    /// The first period (the state's cycle) it acted in.
    pub start_cycle: u64,
    /// Periods it acted in (`None`: still acting at the end).
    pub cycles: Option<u64>,
    /// The behaviour's energy to the person when it began, J.
    pub energy_j: f64,
    /// The largest damping it added, N·m·s/rad (N·s/m).
    pub max_damping: f64,
    /// The energy its damping took out, J.
    pub dissipated_j: f64,
}

/// What the passivity observer and controller did over a run, per joint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PassivityReport {
    /// `off`, `observe` or `enforce`.
    pub mode: String,
    /// The energy the behaviour gave the person since it took over, at the
    /// end, J.
    pub energy_j: Vec<f64>,
    /// The largest energy a passive behaviour gave the person, J.
    pub max_passive_energy_j: Vec<f64>,
    /// Periods in which the controller added damping.
    pub acted_cycles: u64,
    /// The stretches it acted in (the first 64).
    pub events: Vec<PassivityEvent>,
    /// How many there were.
    pub event_count: u64,
}

/// When the controller fell back to the safe behaviour.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct FallbackEntry {
    /// The state (driver cycle) it fell back on.
    pub cycle: u64,
    /// The state the last fresh reference was computed from (None: there
    /// was none yet).
    pub reference_state_seq: Option<u64>,
    /// Commands computed on the safe behaviour before a fresh reference
    /// came back (None: still falling back at the end).
    #[serde(default)]
    pub cycles: Option<u64>,
}

// ---- the behaviour host

/// What the behaviour host prints on stdout at exit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HostReport {
    /// `"behaviour-host"`.
    pub role: String,
    /// The trainer whose behaviour it stepped.
    #[serde(default)]
    pub trainer: String,
    /// Process id.
    pub pid: u32,
    /// Behaviour steps.
    pub steps: u64,
    /// The behaviour active at the end.
    pub behaviour: String,
    /// Swaps completed.
    pub swaps: u64,
    /// Plugin faults.
    pub faults: u64,
    /// CPU time of the behaviour host process, s, divided by `group_size`.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub cpu_s: f64,
    /// How many trainers the behaviour host process stepped.
    #[serde(default = "one")]
    pub group_size: usize,
    /// Wall time spent in this trainer's behaviour steps (the plugins,
    /// shadow and cross-fade included), s.
    #[serde(default, deserialize_with = "tonus_device::lenient::f64")]
    pub step_s: f64,
    /// How its loop thread was scheduled (real time or not, and why).
    #[serde(default)]
    pub realtime: Option<Realtime>,
    /// Its loop thread's steady state: allocations and page faults after warm-up.
    #[serde(default)]
    pub steady: Option<Steady>,
    /// The longest its loop went between two steps, µs, on the host's
    /// monotonic clock (a stall of its own; the controller sees one longer
    /// than the reference timeout as a stale reference).
    #[serde(default, deserialize_with = "tonus_device::lenient::f64")]
    pub max_step_gap_us: f64,
}

/// The exit code of a group's behaviour host whose plugin crashed or hung
/// while stepping trainer `i` of the group: `EXIT_BLAME + i`.
pub const EXIT_BLAME: u8 = 64;

/// The trainer of the group whose plugin crashed or hung the host, from the
/// host's exit code.
pub fn blamed(exit_code: Option<i32>, group_size: usize) -> Option<usize> {
    let i = exit_code? - i32::from(EXIT_BLAME);
    (0..group_size as i32).contains(&i).then_some(i as usize)
}

// ---- the recorder

/// What the recorder wrote, printed as its final report.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct RecorderReport {
    /// Always `recorder`.
    pub role: String,
    /// Process id.
    pub pid: u32,
    /// The file written.
    pub path: String,
    /// Messages per channel.
    pub messages: BTreeMap<String, u64>,
    /// Sequence numbers missing per channel (0: lossless).
    pub gaps: BTreeMap<String, u64>,
    /// Times a publisher's sequence restarted (a role restarted).
    pub restarts: BTreeMap<String, u64>,
    /// File size, bytes.
    pub bytes: u64,
    /// CPU time used, s.
    pub cpu_s: f64,
    /// How it was scheduled (normal priority: it is not a loop).
    #[serde(default)]
    pub realtime: Option<Realtime>,
}

fn one() -> usize {
    1
}

#[cfg(test)]
mod tests {
    use super::OffInterval;

    #[test]
    fn only_a_resumed_trip_of_the_same_controller_is_the_machines_stall() {
        let x = |cause: &str, restarted: &str, way_back: &str| {
            let text = format!(
                r#"{{"start_cycle": 10, "cycles": 120, "cause": "{cause}", "controller_restarted": {restarted}, "stall_ms": 7.0, "way_back": {way_back}}}"#
            );
            OffInterval::machine_stall_json(&serde_json::from_str(&text).unwrap())
        };
        assert!(x("watchdog", "false", r#""resumed""#));
        assert!(!x("watchdog", "true", r#""resumed""#));
        assert!(!x("watchdog", "false", r#""re-enabled""#));
        assert!(!x("watchdog", "false", "null"));
        assert!(!x("e-stop", "false", r#""resumed""#));
        assert!(!OffInterval::machine_stall_json(
            &serde_json::json!({"cause": "watchdog"})
        ));
    }
}
