//! The station's one window on the trainers: a plain thread that reads the
//! session's status and each trainer's latest state, command and behaviour
//! through iceoryx2 (latest values only, like `tonus top`: a loop never
//! waits for it), and leaves a snapshot and a decimated trace for the web
//! side to take.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tonus_ipc::{Namespace, Node, Subscriber, topics};
use tonus_messages::{DeviceState, DriverState, HostStatus, MotorCommand, SessionStatus, read_str};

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

/// What the web side reads: replaced whole at every sample.
#[derive(Debug, Default)]
pub struct View {
    /// The status part of the snapshot (no traces), JSON.
    pub status: serde_json::Value,
    /// The last samples of each trainer.
    pub traces: BTreeMap<String, VecDeque<Sample>>,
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
            state: ns.subscriber::<DeviceState>(&node, topics::STATE).ok()?,
            command: ns.subscriber::<MotorCommand>(&node, topics::COMMAND).ok()?,
            host: ns
                .subscriber::<HostStatus>(&node, topics::STATUS_BEHAVIOUR_HOST)
                .ok()?,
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
            self.last_state = Some(s);
        }
        if let Ok(Some(c)) = self.command.latest() {
            let n = (c.joints as usize).clamp(1, tonus_messages::MAX_JOINTS);
            for (p, e) in self.peak.iter_mut().zip(&c.estimated_torque_nm).take(n) {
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
            angle: s.position_rad[j],
            desired: c.desired_torque_nm[j],
            measured: c.estimated_torque_nm[j],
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
                o.insert("joint".into(), w.map_or(0, |w| w.joint).into());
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
            && let Ok(sub) = ns.subscriber::<SessionStatus>(&node, topics::SESSION_STATUS)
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
            v.status = status;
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
