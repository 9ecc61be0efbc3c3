//! The station's one window on the trainers: a plain thread that reads the
//! session's status and each trainer's latest state, command and behaviour
//! through iceoryx2 (latest values only, like `tonus top`: a loop never
//! waits for it), and leaves a snapshot and a decimated trace for the web
//! side to take.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tonus_ipc::{Namespace, Node, Subscriber, topics};
use tonus_messages::{
    DeviceState, DriverState, Heartbeat, HostEvent, HostStatus, MotorCommand, SessionStatus,
    read_str,
};
use tonus_recorder::Incidents;

/// Samples per second of the traces the page draws.
pub const TRACE_HZ: f64 = 100.0;
/// Seconds of trace kept per trainer (a page that connects sees this much).
const TRACE_S: f64 = 10.0;

/// One trace sample of a trainer.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Sample {
    /// Sample number since the station started (orders samples across frames).
    pub n: u64,
    /// Station time, s.
    pub t_s: f64,
    /// Joint angle (or position), SI.
    pub angle: f64,
    /// Desired torque on the person, N·m (or N).
    pub desired: f64,
    /// Measured (estimated) torque, N·m (or N).
    pub measured: f64,
}

/// Events kept per trainer for the bridge to pass on.
const EVENTS_KEPT: usize = 256;

/// A trainer's newest state and command, for the bridge.
#[derive(Debug, Clone, Copy)]
pub struct Latest {
    /// The newest state.
    pub state: DeviceState,
    /// The newest command.
    pub command: Option<MotorCommand>,
    /// The loop period, s (from the state's device time).
    pub period_s: f64,
    /// The running behaviour as its host reports it.
    pub active: Option<tonus_messages::SwapRequest>,
}

/// What the web side reads: replaced whole at every sample.
#[derive(Debug, Default)]
pub struct View {
    /// The status part of the snapshot (no traces), JSON.
    pub status: serde_json::Value,
    /// The session's status as published.
    pub session: Option<SessionStatus>,
    /// The last samples of each trainer.
    pub traces: BTreeMap<String, VecDeque<Sample>>,
    /// Each trainer's newest state and command.
    pub latest: BTreeMap<String, Latest>,
    /// Each trainer's events (the behaviour host's, and what its heartbeats
    /// tell), as a recording's `/events` messages, numbered from 1; the
    /// newest [`EVENTS_KEPT`].
    pub events: BTreeMap<String, VecDeque<serde_json::Value>>,
    /// Snapshot number.
    pub seq: u64,
}

/// Shared between the watcher and the web handlers.
pub type Shared = Arc<Mutex<View>>;

struct TrainerWatch {
    ns: Namespace,
    _node: Node,
    state: Subscriber<DeviceState>,
    command: Subscriber<MotorCommand>,
    host: Subscriber<HostStatus>,
    host_events: Subscriber<HostEvent>,
    driver_hb: Subscriber<Heartbeat>,
    controller_hb: Subscriber<Heartbeat>,
    incidents: Incidents,
    /// Events seen, not yet handed to the view.
    new_events: Vec<serde_json::Value>,
    event_seq: u64,
    period_s: f64,
    /// Plugin versions the host's events have named.
    versions: BTreeMap<String, String>,
    last_state: Option<DeviceState>,
    last_command: Option<MotorCommand>,
    last_host: Option<HostStatus>,
    /// The joint shown: the one with the largest torque so far.
    joint: usize,
    peak: Vec<f64>,
}

impl TrainerWatch {
    fn open(base: &str, id: &str) -> Option<Self> {
        let ns = Namespace::trainer(base, id).ok()?;
        let node = ns.node(&format!("station-{}", std::process::id())).ok()?;
        Some(Self {
            state: ns.subscriber(&node, topics::STATE).ok()?,
            command: ns.subscriber(&node, topics::COMMAND).ok()?,
            host: ns.subscriber(&node, topics::STATUS_BEHAVIOUR_HOST).ok()?,
            host_events: ns
                .buffered_subscriber(
                    &node,
                    topics::EVENTS_BEHAVIOUR_HOST,
                    tonus_ipc::RECORD_DEPTH,
                )
                .ok()?,
            driver_hb: ns.subscriber(&node, topics::HEARTBEAT_DRIVER).ok()?,
            controller_hb: ns.subscriber(&node, topics::HEARTBEAT_CONTROLLER).ok()?,
            incidents: Incidents::default(),
            new_events: Vec::new(),
            event_seq: 0,
            period_s: 1e-3,
            versions: BTreeMap::new(),
            ns,
            _node: node,
            last_state: None,
            last_command: None,
            last_host: None,
            joint: 0,
            peak: vec![0.0; tonus_messages::MAX_JOINTS],
        })
    }

    fn sample(&mut self) {
        if let Ok(Some(s)) = self.state.latest() {
            if s.seq > 0 {
                self.period_s = s.time_ns as f64 * 1e-9 / s.seq as f64;
            }
            self.last_state = Some(s);
        }
        let now_s = self.last_state.map_or(0.0, |s| s.time_ns as f64 * 1e-9);
        let mut host_events = Vec::new();
        let _ = self.host_events.drain(|e| host_events.push(*e));
        for e in host_events {
            self.event_seq += 1;
            let v = tonus_recorder::host_event_json(&e, self.event_seq, self.period_s);
            if let (Some(b), Some(ver)) = (v["behaviour"].as_str(), v["version"].as_str())
                && !ver.is_empty()
            {
                self.versions.insert(b.to_string(), ver.to_string());
            }
            self.new_events.push(v);
        }
        if let Ok(found) = self.incidents.look(&self.driver_hb, &self.controller_hb) {
            for (kind, detail) in found {
                self.event_seq += 1;
                let v = tonus_recorder::incident_json(kind, &detail, self.event_seq, now_s);
                self.new_events.push(v);
            }
        }
        if let Ok(Some(c)) = self.command.latest() {
            let n = (c.joints as usize).clamp(1, tonus_messages::MAX_JOINTS);
            for (p, e) in self.peak.iter_mut().zip(&c.estimated_effort).take(n) {
                *p = p.max(e.abs());
            }
            self.joint = (0..n)
                .max_by(|a, b| self.peak[*a].total_cmp(&self.peak[*b]))
                .unwrap_or(0);
            self.last_command = Some(c);
        }
        if let Ok(Some(h)) = self.host.latest() {
            self.last_host = Some(h);
        }
    }

    fn trace_sample(&self, n: u64, t_s: f64) -> Option<Sample> {
        let (s, c) = (self.last_state?, self.last_command?);
        let j = self.joint;
        Some(Sample {
            n,
            t_s,
            angle: s.position[j],
            desired: c.desired_effort[j],
            measured: c.estimated_effort[j],
        })
    }
}

fn driver_state_name(s: DriverState) -> &'static str {
    match s {
        DriverState::Disabled => "disabled",
        DriverState::Enabling => "enabling",
        DriverState::Active => "active",
        DriverState::FaultLatched => "latched",
        DriverState::Stopping => "stopping",
    }
}

/// The session's status as the page shows it.
fn status_json(
    base: &str,
    s: Option<&SessionStatus>,
    trainers: &BTreeMap<String, TrainerWatch>,
) -> serde_json::Value {
    let Some(s) = s else {
        return serde_json::json!({ "namespace": base, "running": false, "trainers": [] });
    };
    let list: Vec<serde_json::Value> = s.trainers[..(s.count as usize).min(s.trainers.len())]
        .iter()
        .map(|t| {
            let id = read_str(&t.id);
            let w = trainers.get(&id);
            let host = w.and_then(|w| w.last_host);
            let params: Vec<serde_json::Value> = host
                .map(|h| tonus_behaviour_host::request_entries(&h.active).1)
                .unwrap_or_default()
                .into_iter()
                .map(|(k, v)| serde_json::json!([k, crate::station::value_text(&v)]))
                .collect();
            let driver = w
                .and_then(|w| w.last_state)
                .map(|s| DriverState::from_u32(s.driver_state));
            let mut v = crate::control::trainer_json(t);
            if let Some(o) = v.as_object_mut() {
                o.insert("driver_state".into(), driver.map(driver_state_name).into());
                o.insert(
                    "output_on".into(),
                    matches!(driver, Some(DriverState::Enabling | DriverState::Active)).into(),
                );
                o.insert("params".into(), params.into());
                if let Some(h) = host {
                    let name = read_str(&h.behaviour);
                    o.insert("plugin".into(), name.clone().into());
                    o.insert(
                        "library_sha256".into(),
                        tonus_messages::hex(&h.library_sha256).into(),
                    );
                    o.insert(
                        "behaviour_version".into(),
                        w.and_then(|w| w.versions.get(&name)).cloned().into(),
                    );
                }
                let joint = w.map_or(0, |w| w.joint);
                o.insert("joint".into(), joint.into());
                // The shown joint's units: its trace and readouts carry them.
                let u = crate::control::joint_kind(t, joint).units();
                o.insert(
                    "units".into(),
                    serde_json::json!({ "position": u.position, "effort": u.effort }),
                );
            }
            v
        })
        .collect();
    serde_json::json!({
        "namespace": base,
        "running": true,
        "session": read_str(&s.session),
        "supervisor_pid": s.pid,
        "trainers": list,
    })
}

/// Watches namespace `base` until `stop` says so: a session that is not
/// there yet, or goes and comes back, is picked up again.
pub fn run(base: String, shared: Shared, stop: Arc<std::sync::atomic::AtomicBool>) {
    let period = Duration::from_secs_f64(1.0 / TRACE_HZ);
    let keep = (TRACE_HZ * TRACE_S) as usize;
    let started = Instant::now();
    let mut n = 0u64;
    let mut host: Option<(Namespace, Node, Subscriber<SessionStatus>)> = None;
    let mut last: Option<SessionStatus> = None;
    let mut trainers: BTreeMap<String, TrainerWatch> = BTreeMap::new();
    let mut next = Instant::now();
    let mut alive = false;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        // Is the session there? (Looked at twice a second: it lists /dev/shm.)
        if n.is_multiple_of(50) {
            alive = Namespace::host(&base).is_ok_and(|h| {
                h.live_node_pids()
                    .iter()
                    .any(|(name, _)| name == "supervisor")
            });
        }
        if !alive {
            // The session ended (or never began): let go of everything of
            // it, and leave nothing of ours in its namespaces.
            if let Some((ns, node, sub)) = host.take() {
                drop(sub);
                drop(node);
                ns.remove_leftovers();
            }
            last = None;
            for (_, t) in std::mem::take(&mut trainers) {
                let ns = t.ns.clone();
                drop(t);
                ns.remove_leftovers();
            }
        } else if host.is_none()
            && let Ok(ns) = Namespace::host(&base)
            && let Ok(node) = ns.node(&format!("station-{}", std::process::id()))
            && let Ok(sub) = ns.subscriber(&node, topics::SESSION_STATUS)
        {
            host = Some((ns, node, sub));
        }
        if let Some((_, _, sub)) = &host
            && let Ok(Some(s)) = sub.latest()
        {
            last = Some(s);
        }
        if let Some(s) = &last {
            let ids: Vec<String> = s.trainers[..(s.count as usize).min(s.trainers.len())]
                .iter()
                .map(|t| read_str(&t.id))
                .collect();
            trainers.retain(|id, _| ids.contains(id));
            for id in &ids {
                if !trainers.contains_key(id)
                    && let Some(w) = TrainerWatch::open(&base, id)
                {
                    trainers.insert(id.clone(), w);
                }
            }
        }
        for t in trainers.values_mut() {
            t.sample();
        }
        let t_s = started.elapsed().as_secs_f64();
        let status = status_json(&base, last.as_ref(), &trainers);
        if let Ok(mut v) = shared.lock() {
            v.traces.retain(|id, _| trainers.contains_key(id));
            for (id, w) in &trainers {
                if let Some(sample) = w.trace_sample(n, t_s) {
                    let q = v.traces.entry(id.clone()).or_default();
                    if q.len() == keep {
                        q.pop_front();
                    }
                    q.push_back(sample);
                }
            }
            v.latest.retain(|id, _| trainers.contains_key(id));
            v.events.retain(|id, _| trainers.contains_key(id));
            for (id, w) in trainers.iter_mut() {
                if let Some(state) = w.last_state {
                    v.latest.insert(
                        id.clone(),
                        Latest {
                            state,
                            command: w.last_command,
                            period_s: w.period_s,
                            active: w.last_host.map(|h| h.active),
                        },
                    );
                }
                let q = v.events.entry(id.clone()).or_default();
                for e in w.new_events.drain(..) {
                    if q.len() == EVENTS_KEPT {
                        q.pop_front();
                    }
                    q.push_back(e);
                }
            }
            v.status = status;
            v.session = last;
            v.seq = n;
        }
        n += 1;
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    // Leave nothing of ours in the session's namespaces, even when the
    // session ended first (its own cleanup spared our live nodes then).
    let mut spaces: Vec<Namespace> = trainers.values().map(|t| t.ns.clone()).collect();
    drop(trainers);
    if let Some((ns, node, sub)) = host {
        drop(sub);
        drop(node);
        spaces.push(ns);
    }
    for ns in spaces {
        ns.remove_leftovers();
    }
}
