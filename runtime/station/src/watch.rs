//! The station's one window on the trainers: a plain thread that reads the
//! session's status and each trainer's latest state, command and behaviour
//! through iceoryx2 (latest values only, like `tonus top`: a loop never
//! waits for it), and leaves a snapshot and a decimated trace for the web
//! side to take.

use crate::wire::{StationStatus, TrainerCard, Units};
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tonus_client::report::TrainerReport;
use tonus_client::{Observed, SessionObserver, TrainerObserver};
use tonus_ipc::{Subscriber, topics};
use tonus_messages::{
    DeviceState, DriverState, Heartbeat, HostEvent, MotorCommand, SessionStatus, read_str,
};
use tonus_recorder::{EventRecord, Incidents};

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
#[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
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
    /// The status part of the snapshot (no traces).
    pub status: crate::wire::StationStatus,
    /// The session's status as published.
    pub session: Option<SessionStatus>,
    /// The last samples of each trainer.
    pub traces: BTreeMap<String, VecDeque<Sample>>,
    /// Each trainer's newest state and command.
    pub latest: BTreeMap<String, Latest>,
    /// Each trainer's events (the behaviour host's, and what its heartbeats
    /// tell), as a recording's `/events` messages, numbered from 1; the
    /// newest [`EVENTS_KEPT`].
    pub events: BTreeMap<String, VecDeque<EventRecord>>,
    /// Snapshot number.
    pub seq: u64,
}

/// Shared between the watcher and the web handlers.
pub type Shared = Arc<Mutex<View>>;

/// What the station reads of a trainer beyond its observer's latest
/// values: every event, and the heartbeats' incidents.
struct Events {
    host_events: Subscriber<HostEvent>,
    driver_hb: Subscriber<Heartbeat>,
    controller_hb: Subscriber<Heartbeat>,
    incidents: Incidents,
    /// Events seen, not yet handed to the view.
    new_events: Vec<EventRecord>,
    event_seq: u64,
    /// Plugin versions the host's events have named.
    versions: BTreeMap<String, String>,
}

impl Events {
    fn open(t: &TrainerObserver) -> Option<Self> {
        let (ns, node) = (t.namespace(), t.node());
        Some(Self {
            host_events: ns
                .buffered_subscriber(node, topics::EVENTS_BEHAVIOUR_HOST, tonus_ipc::EVENT_DEPTH)
                .ok()?,
            driver_hb: ns.subscriber(node, topics::HEARTBEAT_DRIVER).ok()?,
            controller_hb: ns.subscriber(node, topics::HEARTBEAT_CONTROLLER).ok()?,
            incidents: Incidents::default(),
            new_events: Vec::new(),
            event_seq: 0,
            versions: BTreeMap::new(),
        })
    }

    fn sample(&mut self, seen: &Observed) {
        let period_s = seen.period_s();
        let now_s = seen.state.map_or(0.0, |s| s.time_ns as f64 * 1e-9);
        let mut host_events = Vec::new();
        let _ = self.host_events.drain(|e| host_events.push(*e));
        for e in host_events {
            self.event_seq += 1;
            let v = EventRecord::of_host(&e, self.event_seq, period_s);
            if let (Some(b), Some(ver)) = (&v.behaviour, &v.version)
                && !ver.is_empty()
            {
                self.versions.insert(b.clone(), ver.clone());
            }
            self.new_events.push(v);
        }
        if let Ok(found) = self.incidents.look(&self.driver_hb, &self.controller_hb) {
            for (kind, detail) in found {
                self.event_seq += 1;
                let v = EventRecord::of_incident(kind, &detail, self.event_seq, now_s);
                self.new_events.push(v);
            }
        }
    }
}

fn trace_sample(seen: &Observed, n: u64, t_s: f64) -> Option<Sample> {
    let (s, c) = (seen.state?, seen.command?);
    let j = seen.joint;
    Some(Sample {
        n,
        t_s,
        angle: s.position[j],
        desired: c.desired_effort[j],
        measured: c.estimated_effort[j],
    })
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
fn station_status(
    base: &str,
    s: Option<&SessionStatus>,
    trainers: &BTreeMap<String, TrainerObserver>,
    events: &BTreeMap<String, Events>,
) -> StationStatus {
    let Some(s) = s else {
        return StationStatus {
            namespace: base.to_string(),
            ..StationStatus::default()
        };
    };
    StationStatus {
        namespace: base.to_string(),
        running: true,
        session: Some(read_str(&s.session)),
        supervisor_pid: Some(s.pid),
        trainers: s
            .listed()
            .iter()
            .map(|t| card(t, trainers.get(&read_str(&t.id)), events))
            .collect(),
    }
}

/// One trainer's card, from its status and what its observer saw.
fn card(
    t: &tonus_messages::TrainerStatus,
    w: Option<&TrainerObserver>,
    events: &BTreeMap<String, Events>,
) -> TrainerCard {
    let report = TrainerReport::of(t);
    let w = w.map(TrainerObserver::observed);
    let host = w.and_then(|w| w.host);
    let driver = w
        .and_then(|w| w.state)
        .map(|s| DriverState::from_u32(s.driver_state));
    let plugin = host.map(|h| read_str(&h.behaviour));
    let joint = w.map_or(0, |w| w.joint);
    // The shown joint's units: its trace and readouts carry them.
    let u = tonus_client::report::joint_kind(t, joint).units();
    TrainerCard {
        driver_state: driver.map(|d| driver_state_name(d).to_string()),
        output_on: matches!(driver, Some(DriverState::Enabling | DriverState::Active)),
        params: host
            .map(|h| tonus_client::swap::entries(&h.active).1)
            .unwrap_or_default()
            .into_iter()
            .map(|(k, v)| (k, crate::value_text(&v)))
            .collect(),
        library_sha256: host.map(|h| tonus_messages::hex(&h.library_sha256)),
        behaviour_version: plugin.as_ref().and_then(|name| {
            events
                .get(&report.id)
                .and_then(|e| e.versions.get(name))
                .cloned()
        }),
        plugin,
        joint,
        units: Units {
            position: u.position.into(),
            effort: u.effort.into(),
        },
        report,
    }
}

/// Watches namespace `base` until `stop` says so: a session that is not
/// there yet, or goes and comes back, is picked up again.
pub fn run(base: String, shared: Shared, stop: Arc<std::sync::atomic::AtomicBool>) {
    let period = Duration::from_secs_f64(1.0 / TRACE_HZ);
    let keep = (TRACE_HZ * TRACE_S) as usize;
    let started = Instant::now();
    let mut n = 0u64;
    let mut session: Option<SessionObserver> = None;
    let mut events: BTreeMap<String, Events> = BTreeMap::new();
    let mut next = Instant::now();
    let mut alive = false;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        // Is the session there? (Looked at twice a second: it lists /dev/shm.)
        if n.is_multiple_of(50) {
            alive = tonus_client::is_running(&base);
        }
        if !alive {
            // The session ended (or never began): let go of everything of
            // it, and leave nothing of ours in its namespaces (the events'
            // ports first: they share the observers' nodes).
            events.clear();
            if let Some(o) = session.take() {
                o.close();
            }
        } else if session.is_none() {
            session = SessionObserver::open(&base, "station");
        }
        if let Some(o) = &mut session {
            o.sample();
            let trainers = o.trainers();
            events.retain(|id, _| trainers.contains_key(id));
            for (id, t) in trainers {
                if !events.contains_key(id)
                    && let Some(e) = Events::open(t)
                {
                    events.insert(id.clone(), e);
                }
                if let Some(e) = events.get_mut(id) {
                    e.sample(t.observed());
                }
            }
        }
        let t_s = started.elapsed().as_secs_f64();
        let empty = BTreeMap::new();
        let trainers = session.as_ref().map_or(&empty, SessionObserver::trainers);
        let last = session.as_ref().and_then(|o| o.status().copied());
        let status = station_status(&base, last.as_ref(), trainers, &events);
        if let Ok(mut v) = shared.lock() {
            v.traces.retain(|id, _| trainers.contains_key(id));
            for (id, t) in trainers {
                if let Some(sample) = trace_sample(t.observed(), n, t_s) {
                    let q = v.traces.entry(id.clone()).or_default();
                    if q.len() == keep {
                        q.pop_front();
                    }
                    q.push_back(sample);
                }
            }
            v.latest.retain(|id, _| trainers.contains_key(id));
            v.events.retain(|id, _| trainers.contains_key(id));
            for (id, t) in trainers {
                let seen = t.observed();
                if let Some(state) = seen.state {
                    v.latest.insert(
                        id.clone(),
                        Latest {
                            state,
                            command: seen.command,
                            period_s: seen.period_s(),
                            active: seen.host.map(|h| h.active),
                        },
                    );
                }
                if let Some(e) = events.get_mut(id) {
                    let q = v.events.entry(id.clone()).or_default();
                    for e in e.new_events.drain(..) {
                        if q.len() == EVENTS_KEPT {
                            q.pop_front();
                        }
                        q.push_back(e);
                    }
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
    events.clear();
    if let Some(o) = session {
        o.close();
    }
}
