//! The behaviour host role.
//!
//! Wakes on each `DeviceState`; every `behaviour_decimation` states it steps
//! the active behaviour and publishes the `BehaviourRef` computed from that
//! state. Until a plugin is named, it runs the built-in safe behaviour.

use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use tonus_device::{Session, Trainer};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, signals, topics};
use tonus_messages::{BehaviourRef, DeviceState, Heartbeat, Role};

/// The name of the built-in behaviour: zero torque on every joint.
pub const SAFE: &str = "safe";

/// What the behaviour host prints on stdout at exit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HostReport {
    /// `"behaviour-host"`.
    pub role: String,
    /// Process id.
    pub pid: u32,
    /// Behaviour steps.
    pub steps: u64,
    /// The behaviour active at the end.
    pub behaviour: String,
}

fn heartbeat(seq: u64, steps: u64, last: u64) -> Heartbeat {
    Heartbeat {
        seq,
        publish_mono_ns: monotonic_ns(),
        role: Role::BehaviourHost as u32,
        pid: std::process::id(),
        state: 0,
        flags: Heartbeat::FLAG_READY,
        cycles: steps,
        missed_deadlines: 0,
        faults: 0,
        last_state_seq: last,
    }
}

/// Runs the behaviour host of `trainer` until a stop signal.
pub fn run(_session: &Session, trainer: &Trainer, ns: &Namespace) -> anyhow::Result<HostReport> {
    if trainer.behaviour.name != SAFE {
        anyhow::bail!(
            "trainer {}: unknown behaviour {:?}; the built-in one is {SAFE:?}",
            trainer.id,
            trainer.behaviour.name
        );
    }
    let device = trainer.profile.device().clone();
    let decimation = device.behaviour_decimation();
    let node = ns.node("behaviour-host")?;
    let state_sub = ns.subscriber::<DeviceState>(&node, topics::STATE)?;
    let reference_pub = ns.publisher::<BehaviourRef>(&node, topics::REFERENCE)?;
    let heartbeat_pub = ns.publisher::<Heartbeat>(&node, topics::HEARTBEAT_BEHAVIOUR_HOST)?;
    let wake_controller = ns.notifier(&node, topics::WAKE_CONTROLLER)?;
    let wake_me = ns.listener(&node, topics::WAKE_BEHAVIOUR_HOST)?;

    let mut last_state: Option<u64> = None;
    let mut steps = 0u64;
    let mut hb_seq = 0u64;
    let mut last_heartbeat = Instant::now();
    let mut reference = BehaviourRef::default();
    while !signals::stop_requested() {
        if hb_seq == 0 || last_heartbeat.elapsed() >= Duration::from_millis(100) {
            heartbeat_pub.publish(&heartbeat(hb_seq, steps, last_state.unwrap_or(0)))?;
            hb_seq += 1;
            last_heartbeat = Instant::now();
        }
        wake_me.wait(Duration::from_millis(100));
        let Some(state) = state_sub.latest()? else {
            continue;
        };
        if last_state.is_some_and(|s| state.seq <= s) || state.seq % decimation != 0 {
            continue;
        }
        last_state = Some(state.seq);
        reference.seq = steps;
        reference.state_seq = state.seq;
        reference.joints = state.joints;
        reference.flags = BehaviourRef::FLAG_SAFE;
        reference.torque_nm = [0.0; tonus_messages::MAX_JOINTS];
        reference.publish_mono_ns = monotonic_ns();
        reference_pub.publish(&reference)?;
        wake_controller.notify()?;
        steps += 1;
    }
    Ok(HostReport {
        role: "behaviour-host".into(),
        pid: std::process::id(),
        steps,
        behaviour: trainer.behaviour.name.clone(),
    })
}
