//! The controller role.
//!
//! Wakes on each `DeviceState`, takes the newest `BehaviourRef` (in lockstep:
//! the one computed from the same state), runs the device's controller and
//! publishes the `MotorCommand`. A stale reference means the built-in safe
//! behaviour, flagged in the command and the heartbeat, until a fresh one arrives.

use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use tonus_config::Clock;
use tonus_device::{Controller, Session, Trainer};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, signals, topics};
use tonus_messages::{BehaviourRef, DeviceState, Heartbeat, MotorCommand, Role};

/// How the controller runs.
#[derive(Debug, Clone)]
pub struct ControllerOptions {
    /// Real time or lockstep.
    pub clock: Clock,
    /// Lockstep only: how long to wait for the reference of a state before falling back.
    pub lockstep_reference_wait: Duration,
    /// Write every cycle's figures to this CSV file at exit (preallocated, not in the loop).
    pub trace: Option<std::path::PathBuf>,
    /// Cycles to preallocate the trace for.
    pub trace_cycles: usize,
}

/// One cycle of the controller's trace.
#[derive(Debug, Clone, Copy, Default)]
struct TraceRow {
    seq: u64,
    position: f64,
    velocity: f64,
    desired: f64,
    estimated: f64,
    behaviour: f64,
    effort: f64,
    interaction: f64,
}

/// What the controller prints on stdout at exit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ControllerReport {
    /// `"controller"`.
    pub role: String,
    /// Process id.
    pub pid: u32,
    /// Commands computed.
    pub cycles: u64,
    /// Commands computed with the safe behaviour because the reference was stale.
    pub fallback_cycles: u64,
    /// Times the controller fell back.
    pub fallbacks: u64,
    /// Each fall-back to the safe behaviour (the first 16): the state it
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
    /// CPU time of the controller process, s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub cpu_s: f64,
    /// Wall time spent in the device's control law, s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub update_s: f64,
}

fn rms(sum_sq: f64, n: u64) -> f64 {
    if n > 0 {
        (sum_sq / n as f64).sqrt()
    } else {
        0.0
    }
}

/// The built-in safe behaviour: no behaviour torque on any joint.
pub fn safe_reference(state: &DeviceState) -> BehaviourRef {
    BehaviourRef {
        state_seq: state.seq,
        joints: state.joints,
        flags: BehaviourRef::FLAG_SAFE,
        ..BehaviourRef::default()
    }
}

/// Is `reference` too old to use for `state`?
pub fn is_stale(
    reference: Option<&BehaviourRef>,
    state: &DeviceState,
    timeout_cycles: u64,
) -> bool {
    match reference {
        None => true,
        Some(r) => state.seq.saturating_sub(r.state_seq) > timeout_cycles,
    }
}

/// When the controller fell back to the safe behaviour.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct FallbackEntry {
    /// The state (driver cycle) it fell back on.
    pub cycle: u64,
    /// The state the last fresh reference was computed from (None: there
    /// was none yet).
    pub reference_state_seq: Option<u64>,
}

/// How many fall-backs a report lists.
const MAX_FALLBACK_ENTRIES: usize = 16;

/// The controller's heartbeat, at ~10 Hz by time: from the loop and from
/// every wait inside it.
struct Liveness {
    publisher: tonus_ipc::Publisher<Heartbeat>,
    seq: u64,
    last: Instant,
}

impl Liveness {
    fn beat(
        &mut self,
        in_fallback: bool,
        cycles: u64,
        fallbacks: u64,
        last_state: Option<u64>,
    ) -> anyhow::Result<()> {
        if self.seq == 0 || self.last.elapsed() >= Duration::from_millis(100) {
            let flags = Heartbeat::FLAG_READY
                | if in_fallback {
                    Heartbeat::FLAG_FALLBACK
                } else {
                    0
                };
            let hb = heartbeat(self.seq, flags, cycles, fallbacks, last_state.unwrap_or(0));
            self.publisher.publish(&hb)?;
            self.seq += 1;
            self.last = Instant::now();
        }
        Ok(())
    }
}

fn heartbeat(seq: u64, flags: u32, cycles: u64, fallbacks: u64, last: u64) -> Heartbeat {
    Heartbeat {
        seq,
        publish_mono_ns: monotonic_ns(),
        role: Role::Controller as u32,
        pid: std::process::id(),
        state: 0,
        flags,
        cycles,
        missed_deadlines: 0,
        faults: fallbacks,
        last_state_seq: last,
        ..Heartbeat::default()
    }
}

/// Runs the controller of `trainer` until a stop signal.
pub fn run(
    session: &Session,
    trainer: &Trainer,
    ns: &Namespace,
    opts: &ControllerOptions,
) -> anyhow::Result<ControllerReport> {
    let device = trainer.profile.device().clone();
    let mut controller: Box<dyn Controller> = trainer
        .profile
        .controller(&session.source, &trainer.controller_path())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let limits = trainer.profile.limits();
    let joints = limits.len();
    let timeout_cycles = device.reference_timeout_cycles();
    let decimation = device.behaviour_decimation();
    let lockstep = opts.clock == Clock::Lockstep;

    let node = ns.node("controller")?;
    let state_sub = ns.subscriber::<DeviceState>(&node, topics::STATE)?;
    let reference_sub = ns.subscriber::<BehaviourRef>(&node, topics::REFERENCE)?;
    let command_pub = ns.publisher::<MotorCommand>(&node, topics::COMMAND)?;
    let mut liveness = Liveness {
        publisher: ns.publisher::<Heartbeat>(&node, topics::HEARTBEAT_CONTROLLER)?,
        seq: 0,
        last: Instant::now(),
    };
    let wake_driver = ns.notifier(&node, topics::WAKE_DRIVER)?;
    let wake_me = ns.listener(&node, topics::WAKE_CONTROLLER)?;

    let mut last_state: Option<u64> = None;
    let mut reference: Option<BehaviourRef> = None;
    let mut command = MotorCommand::default();
    let mut in_fallback = false;
    let (mut cycles, mut fallback_cycles, mut fallbacks) = (0u64, 0u64, 0u64);
    // Preallocated: the loop allocates nothing.
    let mut entries: Vec<FallbackEntry> = Vec::with_capacity(MAX_FALLBACK_ENTRIES);
    let mut sq = vec![0.0f64; joints];
    let mut sq_all = vec![0.0f64; joints];
    let mut rmse_cycles = 0u64;
    let mut sq_dir = vec![[0.0f64; 2]; joints];
    let mut peak_dir = vec![[0.0f64; 2]; joints];
    let mut n_dir = vec![[0u64; 2]; joints];
    let mut trace: Vec<TraceRow> = Vec::with_capacity(if opts.trace.is_some() {
        opts.trace_cycles
    } else {
        0
    });
    let mut peak = vec![0.0f64; joints];
    let mut behaviour_abs = vec![0.0f64; joints];
    let mut behaviour_peak = vec![0.0f64; joints];
    let mut update_ns = 0u64;

    while !signals::stop_requested() {
        liveness.beat(in_fallback, cycles, fallbacks, last_state)?;
        wake_me.wait(Duration::from_millis(100));
        if let Some(r) = reference_sub.latest()? {
            reference = Some(r);
        }
        let Some(state) = state_sub.latest()? else {
            continue;
        };
        if last_state == Some(state.seq) {
            continue;
        }
        // A latest-value topic never goes back: an older state is a new
        // driver's (a restarted one counts from 0 again). Start afresh with it.
        if last_state.is_some_and(|s| state.seq < s) {
            controller.reset();
            reference = None;
        }
        // Lockstep, and the priming cycle 0 in real time: wait for the
        // reference computed from this very state.
        if (lockstep || state.seq == 0) && state.seq % decimation == 0 {
            // Deterministic: wait for the reference computed from this very state.
            let started = Instant::now();
            while reference.is_none_or(|r| r.state_seq < state.seq)
                && started.elapsed() < opts.lockstep_reference_wait
                && !signals::stop_requested()
            {
                // Alive while waiting, not hung.
                liveness.beat(in_fallback, cycles, fallbacks, last_state)?;
                wake_me.wait(Duration::from_millis(20));
                if let Some(r) = reference_sub.latest()? {
                    reference = Some(r);
                }
            }
        }
        last_state = Some(state.seq);
        let stale = is_stale(reference.as_ref(), &state, timeout_cycles);
        // Transitions are reported through the heartbeat's fallback flag and
        // counter; nothing is logged from the loop.
        if stale && !in_fallback {
            fallbacks += 1;
            if entries.len() < MAX_FALLBACK_ENTRIES {
                entries.push(FallbackEntry {
                    cycle: state.seq,
                    reference_state_seq: reference.map(|r| r.state_seq),
                });
            }
        }
        in_fallback = stale;
        let used = match (&reference, stale) {
            (Some(r), false) => *r,
            _ => safe_reference(&state),
        };
        let t_update = monotonic_ns();
        controller.update(&state, &used, &mut command);
        update_ns += monotonic_ns() - t_update;
        command.seq = cycles;
        command.state_seq = state.seq;
        command.ref_seq = used.seq;
        command.flags = if stale {
            MotorCommand::FLAG_FALLBACK
        } else {
            0
        };
        command.publish_mono_ns = monotonic_ns();
        command_pub.publish(&command)?;
        wake_driver.notify()?;
        cycles += 1;
        if stale {
            fallback_cycles += 1;
        }
        // Preallocated: a full trace stops growing instead of allocating.
        if opts.trace.is_some() && trace.len() < trace.capacity() {
            trace.push(TraceRow {
                seq: state.seq,
                position: state.position_rad[0],
                velocity: state.velocity_rad_s[0],
                desired: command.desired_torque_nm[0],
                estimated: command.estimated_torque_nm[0],
                behaviour: used.torque_nm[0],
                effort: command.effort[0],
                interaction: state.interaction_torque_nm[0],
            });
        }
        let in_motion = limits
            .iter()
            .enumerate()
            .all(|(i, l)| l.in_motion(state.position_rad[i], state.velocity_rad_s[i]));
        if in_motion {
            rmse_cycles += 1;
        }
        for i in 0..joints {
            let e = command.desired_torque_nm[i] - command.estimated_torque_nm[i];
            sq_all[i] += e * e;
            if in_motion {
                sq[i] += e * e;
                let d = usize::from(state.velocity_rad_s[i] < 0.0);
                sq_dir[i][d] += e * e;
                peak_dir[i][d] = peak_dir[i][d].max(command.desired_torque_nm[i].abs());
                n_dir[i][d] += 1;
            }
            peak[i] = peak[i].max(command.desired_torque_nm[i].abs());
            behaviour_abs[i] += used.torque_nm[i].abs();
            behaviour_peak[i] = behaviour_peak[i].max(used.torque_nm[i].abs());
        }
    }
    if let Some(path) = &opts.trace {
        write_trace(path, &trace, device.period_s())?;
    }
    Ok(ControllerReport {
        role: "controller".into(),
        pid: std::process::id(),
        cycles,
        fallback_cycles,
        fallbacks,
        fallback_entries: entries,
        rmse_nm: sq.iter().map(|s| rms(*s, rmse_cycles)).collect(),
        rmse_all_nm: sq_all.iter().map(|s| rms(*s, cycles)).collect(),
        rmse_cycles,
        rmse_positive_nm: sq_dir
            .iter()
            .zip(&n_dir)
            .map(|(s, n)| rms(s[0], n[0]))
            .collect(),
        rmse_negative_nm: sq_dir
            .iter()
            .zip(&n_dir)
            .map(|(s, n)| rms(s[1], n[1]))
            .collect(),
        peak_desired_nm: peak,
        peak_desired_positive_nm: peak_dir.iter().map(|p| p[0]).collect(),
        peak_desired_negative_nm: peak_dir.iter().map(|p| p[1]).collect(),
        mean_behaviour_nm: behaviour_abs
            .iter()
            .map(|s| if cycles > 0 { s / cycles as f64 } else { 0.0 })
            .collect(),
        peak_behaviour_nm: behaviour_peak,
        cpu_s: tonus_ipc::clock::process_cpu_s(),
        update_s: update_ns as f64 * 1e-9,
    })
}

fn write_trace(path: &std::path::Path, rows: &[TraceRow], period_s: f64) -> anyhow::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        f,
        "time_s,position_rad,velocity_rad_s,desired_torque_nm,estimated_torque_nm,behaviour_torque_nm,effort,interaction_torque_nm"
    )?;
    for r in rows {
        writeln!(
            f,
            "{:.4},{:.7},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            r.seq as f64 * period_s,
            r.position,
            r.velocity,
            r.desired,
            r.estimated,
            r.behaviour,
            r.effort,
            r.interaction
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn staleness_counts_states_since_the_reference() {
        let state = DeviceState {
            seq: 100,
            ..DeviceState::default()
        };
        let fresh = BehaviourRef {
            state_seq: 90,
            ..BehaviourRef::default()
        };
        assert!(!is_stale(Some(&fresh), &state, 20));
        assert!(is_stale(Some(&fresh), &state, 5));
        assert!(is_stale(None, &state, 20));
        let safe = safe_reference(&state);
        assert_eq!(safe.flags, BehaviourRef::FLAG_SAFE);
        assert!(safe.torque_nm.iter().all(|&t| t == 0.0));
    }
}
