//! The behaviour host role.
//!
//! Two threads. The loop thread wakes on each `DeviceState`, steps the
//! [`engine::Engine`] every `behaviour_decimation` states and publishes the
//! `BehaviourRef` computed from that state; it never loads, creates or destroys
//! anything. The control thread serves swap requests (`tonus swap`): it finds,
//! loads, checks and creates the new behaviour, hands it to the loop, streams
//! the outcome back, watches for rebuilt plugin files, destroys retired
//! instances and unloads their libraries, and publishes `HostStatus`.

#![warn(missing_docs)]

pub mod engine;
mod mailbox;

pub use tonus_roles::swap::{request_entries, swap_request};
pub use tonus_roles::{EXIT_BLAME, HostReport, blamed};

use engine::{Engine, EngineConfig, Event, Slot};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use tonus_config::Clock;
pub use tonus_device::joint_map;
use tonus_device::{BehaviourSpec, Session, Trainer};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{ActiveRequest, Namespace, respond, signals, topics};
use tonus_messages::{
    BehaviourRef, DeviceState, Heartbeat, HostEvent, HostEventKind, HostStatus, MAX_JOINTS, Role,
    SwapRequest, SwapResponse, SwapStatus, read_str, write_str,
};
use tonus_plugin::{Input, Value};
use tonus_plugin_host::{Found, Library, SearchPath, Sha256, entries_from_toml};

// The joints a message carries are the joints a plugin acts on.
const _: () = assert!(MAX_JOINTS == tonus_plugin::MAX_JOINTS);

/// The name of the built-in behaviour: zero torque on every joint.
pub const SAFE: &str = "safe";

/// Keys of `[trainer.behaviour]` that belong to the host, not the plugin.
pub const HOST_KEYS: [&str; 3] = ["name", "joints", "sha256"];

/// Where a trainer's plugins come from, and the file its session pins.
#[derive(Debug, Clone)]
pub struct Plugins {
    /// The search path: the standard directories and the trainer's declared folders.
    pub path: SearchPath,
    /// `sha256 = "..."` of the session's behaviour: the file it names must
    /// have this digest, whenever it is loaded (at start, swapped to, reloaded).
    pub pin: Option<(Found, Sha256)>,
}

impl Plugins {
    /// The plugins of `trainer`: relative paths resolve against the session
    /// file's folder; the behaviour's `sha256` pins its file.
    pub fn of(trainer: &Trainer, session: &tonus_config::Source) -> Result<Self, String> {
        let path = SearchPath::with(&trainer.plugin_dirs, session.dir());
        let pin = match trainer.behaviour.params.get("sha256") {
            None => None,
            Some(toml::Value::String(text)) => {
                let digest = tonus_plugin_host::parse_sha256(text).ok_or_else(|| {
                    format!(
                        "`sha256` must be 64 hex digits (as sha256sum prints them); got {text:?}"
                    )
                })?;
                if trainer.behaviour.name == SAFE {
                    return Err(format!(
                        "the built-in {SAFE:?} behaviour has no file to pin"
                    ));
                }
                Some((path.find(&trainer.behaviour.name)?, digest))
            }
            Some(other) => {
                return Err(format!(
                    "`sha256` must be a string of 64 hex digits, not {}",
                    other.type_str()
                ));
            }
        };
        Ok(Self { path, pin })
    }

    fn pin_for(&self, found: &Found) -> Option<&Sha256> {
        self.pin
            .as_ref()
            .filter(|(f, _)| f == found)
            .map(|(_, digest)| digest)
    }
}

/// How the behaviour host runs.
#[derive(Debug, Clone)]
pub struct HostOptions {
    /// Real time or lockstep.
    pub clock: Clock,
    /// Cross-fade window of a swap, s.
    pub crossfade_s: f64,
    /// Longest a plugin step may take.
    pub step_budget: Duration,
    /// Reload the active plugin when its file is rebuilt.
    pub reload: bool,
    /// Steps a new behaviour runs in shadow before the cross-fade.
    pub shadow_steps: u32,
    /// Lockstep: device time stops at this cycle until the first swap
    /// request arrives (0: no hold); see `SwapRequest::hold_at_cycle`.
    pub hold_at_cycle: u64,
    /// Start these trainers with these behaviours instead of the session's (a
    /// restart re-applying the last ones).
    pub behaviour_override: Vec<Override>,
    /// Whether the loop asks for real-time scheduling (see `tonus-realtime`).
    pub realtime: tonus_realtime::Mode,
}

/// A trainer's behaviour instead of the session's.
#[derive(Debug, Clone)]
pub struct Override {
    /// The trainer.
    pub trainer: String,
    /// The behaviour (a name or a path).
    pub behaviour: String,
    /// Its parameters.
    pub entries: Vec<(String, Value)>,
}

/// A behaviour ready to run: its library and resolved parameter values.
pub struct Prepared {
    /// Name or path as asked.
    pub name: String,
    /// The library (None: the built-in safe behaviour).
    pub library: Option<Arc<Library>>,
    /// The parameters as written.
    pub entries: Vec<(String, Value)>,
    /// Resolved values for `create`.
    pub values: Vec<f64>,
}

/// Why a behaviour could not be prepared; `key` is the parameter at fault.
#[derive(Debug, Clone)]
pub struct PrepareError {
    /// The offending key, when one is.
    pub key: Option<String>,
    /// What is wrong.
    pub message: String,
}

/// The errors of a [`prepare`] in one sentence.
pub fn explain(errors: &[PrepareError]) -> String {
    errors
        .iter()
        .map(|e| e.message.as_str())
        .collect::<Vec<_>>()
        .join("; ")
}

/// Finds, loads and checks behaviour `name` with `entries` (off the loop's
/// thread). On `linear` joints the entries are written in linear units
/// (`stiffness_n_per_m` for the plugin's `stiffness_nm_per_rad`).
pub fn prepare(
    name: &str,
    entries: Vec<(String, Value)>,
    linear: bool,
    plugins: &Plugins,
) -> Result<Prepared, Vec<PrepareError>> {
    let plain = |message: String| vec![PrepareError { key: None, message }];
    if name == SAFE {
        if let Some((k, _)) = entries.first() {
            return Err(vec![PrepareError {
                key: Some(k.clone()),
                message: format!("the built-in {SAFE:?} behaviour takes no parameters (got `{k}`)"),
            }]);
        }
        return Ok(Prepared {
            name: name.into(),
            library: None,
            entries,
            values: Vec::new(),
        });
    }
    let found = plugins.path.find(name).map_err(plain)?;
    let library =
        Library::open(&found, plugins.pin_for(&found)).map_err(|e| plain(e.to_string()))?;
    let path = found.path();
    // On linear joints the plugin's own (rotational) name is not what the
    // user wrote: point at, and speak of, the key in the file.
    let written = |key: &str| -> String {
        if linear
            && !entries.iter().any(|(k, _)| k == key)
            && let Some(w) = tonus_plugin::linear_name(key)
            && entries.iter().any(|(k, _)| *k == w)
        {
            return w;
        }
        key.to_string()
    };
    let param_errors = |errors: Vec<tonus_plugin::ParamError>| {
        errors
            .iter()
            .map(|e| {
                let key = match e {
                    tonus_plugin::ParamError::Unknown { key, .. }
                    | tonus_plugin::ParamError::WrongUnit { key, .. }
                    | tonus_plugin::ParamError::RotationalName { key, .. }
                    | tonus_plugin::ParamError::OutOfRange { key, .. }
                    | tonus_plugin::ParamError::BadValue { key, .. } => key.clone(),
                };
                let user_key = written(&key);
                let mut message = format!("plugin {}: {e}", path.display());
                if user_key != key {
                    message = format!("{user_key} (the plugin's {key}): {message}");
                }
                PrepareError {
                    key: Some(user_key),
                    message,
                }
            })
            .collect::<Vec<_>>()
    };
    let plugin_entries = if linear {
        library
            .info()
            .linear_entries(&entries)
            .map_err(param_errors)?
    } else {
        entries.clone()
    };
    let values = library
        .info()
        .resolve(&plugin_entries)
        .map_err(param_errors)?;
    Ok(Prepared {
        name: name.into(),
        library: Some(library),
        entries,
        values,
    })
}

/// The plugin parameters of a session's behaviour (its table without the host's keys).
/// On a bad value, the error names its key.
pub fn spec_entries(spec: &BehaviourSpec) -> Result<Vec<(String, Value)>, (String, String)> {
    let mut table = spec.params.clone();
    for k in HOST_KEYS {
        table.remove(k);
    }
    entries_from_toml(&table)
}

/// Whether the plugin's own `create` takes the prepared values: the refusal
/// it would give at start, given before anything runs (`tonus check`).
pub fn try_create(p: &Prepared) -> Result<(), String> {
    instantiate(p, 0).map(drop)
}

/// The engine's slot of a prepared behaviour, instance `id` (None: the
/// built-in safe behaviour), off the loop's thread.
pub fn instantiate(p: &Prepared, id: u64) -> Result<Option<Slot>, String> {
    match &p.library {
        None => Ok(None),
        Some(lib) => {
            let mut slot = Slot::new(id, Box::new(lib.instantiate(&p.values)?));
            slot.active = lib.info().activity == Some(tonus_plugin::Activity::Active);
            Ok(Some(slot))
        }
    }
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
        ..Heartbeat::default()
    }
}

/// One trainer on the loop's side: its engine, joint map and ports.
struct LoopUnit {
    engine: Engine,
    map: Vec<usize>,
    decimation: u64,
    /// Its slot of the group's newest states, not yet looked at.
    incoming: Option<DeviceState>,
    heartbeat_pub: tonus_ipc::Publisher<Heartbeat>,
    /// Behaviours offered to this trainer; its count is the host's (the
    /// loop looks at its trainers' offers only while one is in flight).
    from_control: mailbox::Receiver<Slot>,
    to_control: mailbox::Sender<Event>,
    cycle: Arc<AtomicU64>,
    /// The control side is preparing a behaviour for this trainer.
    preparing: Arc<AtomicBool>,
    /// Lockstep: the cycle device time stops at until the next swap request
    /// arrives ([`SwapRequest::hold_at_cycle`]; 0: none).
    hold_at: Arc<AtomicU64>,
    last_state: Option<u64>,
    steps: u64,
    /// Wall time in the engine's steps (the behaviours), ns.
    step_ns: u64,
    hb_seq: u64,
    realtime: tonus_messages::RealtimeState,
    reference: BehaviourRef,
    input: Input,
    torque: [f64; MAX_JOINTS],
}

impl LoopUnit {
    /// Takes a behaviour the control side offers; one the engine has no room
    /// for goes back as busy.
    fn take_offer(&mut self) {
        if let Some(slot) = self.from_control.try_recv()
            && let Err(slot) = self.engine.offer(slot)
        {
            let _ = self.to_control.send(Event::Busy(slot));
        }
    }

    /// Lockstep: waits at state `seq` until the hold is lifted (the next
    /// swap request arrived) or the host stops, telling the supervisor it
    /// lives. The driver and the controller wait for this state's reference
    /// meanwhile, as they do while a swap is prepared.
    fn hold(&mut self, seq: u64) -> anyhow::Result<()> {
        let mut beat = Instant::now();
        while held(self.hold_at.load(Ordering::SeqCst), seq) && !signals::stop_requested() {
            if beat.elapsed() >= Duration::from_millis(100) {
                self.beat()?;
                beat = Instant::now();
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        Ok(())
    }

    fn beat(&mut self) -> anyhow::Result<()> {
        let mut hb = heartbeat(self.hb_seq, self.steps, self.last_state.unwrap_or(0));
        hb.realtime = self.realtime;
        self.heartbeat_pub.publish(&hb)?;
        self.hb_seq += 1;
        Ok(())
    }

    /// Takes a behaviour the control side offers, and steps on a new state
    /// (every `decimation` states). `true`: a reference was computed (it
    /// goes out with the group's). In lockstep a state at or past a hold
    /// waits, unstepped, until the next swap is asked.
    /// `offers`: a behaviour is offered to some trainer of the host.
    fn run_once(&mut self, index: usize, lockstep: bool, offers: bool) -> anyhow::Result<bool> {
        if offers {
            self.take_offer();
        }
        let Some(state) = self.incoming.take() else {
            return Ok(false);
        };
        // An older state than the last is a restarted driver's (it counts
        // from 0 again): step on it.
        if self.last_state == Some(state.seq) || state.seq % self.decimation != 0 {
            return Ok(false);
        }
        self.last_state = Some(state.seq);
        self.cycle.store(state.seq, Ordering::SeqCst);
        if lockstep && held(self.hold_at.load(Ordering::SeqCst), state.seq) {
            self.hold(state.seq)?;
            self.take_offer();
        }
        for (j, &d) in self.map.iter().enumerate() {
            self.input.joint[j].position = state.position[d];
            self.input.joint[j].velocity = state.velocity[d];
            self.input.joint[j].acceleration = state.acceleration[d];
            self.input.joint[j].user_torque = state.interaction_effort[d];
        }
        let time_s = state.time_ns as f64 * 1e-9;
        STEPPING.store(index + 1, Ordering::SeqCst);
        let t_step = monotonic_ns();
        let to_control = &self.to_control;
        let mut emit = |ev: Event| {
            // The control thread drains this; if it ever fell 256 events behind,
            // the event (and a retired instance in it) is dropped here.
            let _ = to_control.send(ev);
        };
        let flags = self
            .engine
            .step(&self.input, time_s, state.seq, &mut self.torque, &mut emit);
        self.step_ns += monotonic_ns() - t_step;
        STEPPING.store(0, Ordering::SeqCst);
        let reference = &mut self.reference;
        reference.seq = self.steps;
        reference.state_seq = state.seq;
        reference.joints = state.joints;
        reference.behaviour_instance = self.engine.active_id().unwrap_or(0);
        reference.flags = (if flags & engine::SAFE != 0 {
            BehaviourRef::FLAG_SAFE
        } else {
            0
        }) | (if flags & engine::CROSSFADE != 0 {
            BehaviourRef::FLAG_CROSSFADE
        } else {
            0
        }) | (if flags & engine::ACTIVE != 0 {
            BehaviourRef::FLAG_ACTIVE
        } else {
            0
        });
        reference.effort = [0.0; MAX_JOINTS];
        reference.stiffness = [0.0; MAX_JOINTS];
        reference.damping = [0.0; MAX_JOINTS];
        reference.impedance_mask = 0;
        let imp = self.engine.impedance();
        for (j, &d) in self.map.iter().enumerate() {
            reference.effort[d] = self.torque[j];
            if imp.mask & (1 << j) != 0 {
                reference.stiffness[d] = imp.stiffness[j];
                reference.damping[d] = imp.damping[j];
                reference.impedance_mask |= 1 << d;
            }
        }
        self.steps += 1;
        Ok(true)
    }
}

/// The group's side of the loop: one sample of states in, one of
/// references out, per wake-up.
struct GroupPorts {
    states: tonus_ipc::GroupSubscriber<DeviceState>,
    references: tonus_ipc::GroupPublisher<BehaviourRef>,
    /// The references out, slot i trainer i's (preallocated).
    out: Vec<BehaviourRef>,
    /// Bit i: trainer i has stepped (its slot is written).
    stepped_once: u64,
}

impl GroupPorts {
    fn open(ns: &Namespace, node: &tonus_ipc::Node, n: usize) -> anyhow::Result<Self> {
        Ok(Self {
            states: ns.group_subscriber(node, topics::STATE, n, 1)?,
            references: ns.group_publisher(node, topics::REFERENCE, n)?,
            out: vec![BehaviourRef::default(); n],
            stepped_once: 0,
        })
    }

    /// Steps every trainer with a new state of the group's newest sample and
    /// publishes their references in one: (any stepped, one primed).
    fn step(&mut self, units: &mut [LoopUnit], lockstep: bool) -> anyhow::Result<(bool, bool)> {
        let (mut stepped, mut priming) = (false, false);
        self.states.take(|h, slots| {
            for (i, (u, s)) in units.iter_mut().zip(slots).enumerate() {
                u.incoming = h.has(i).then_some(*s);
            }
        })?;
        let mut stepped_now = 0u64;
        // One look for the whole group at whether any behaviour is offered.
        let offers = units
            .first()
            .is_some_and(|u| u.from_control.anything_sent());
        for (i, (u, r)) in units.iter_mut().zip(self.out.iter_mut()).enumerate() {
            if u.run_once(i, lockstep, offers)? {
                stepped = true;
                priming |= u.last_state == Some(0);
                *r = u.reference;
                stepped_now |= 1 << i;
            }
        }
        if stepped {
            // The references of this wake-up go out in one sample, at one
            // time: a reader tells a new reference from a repeated one by it.
            let published_ns = monotonic_ns();
            for (i, r) in self.out.iter_mut().enumerate() {
                if stepped_now & (1 << i) != 0 {
                    r.publish_mono_ns = published_ns;
                }
            }
            self.stepped_once |= stepped_now;
            self.references.publish(&self.out, self.stepped_once)?;
        }
        Ok((stepped, priming))
    }
}

/// Which trainer of the group the loop is stepping (its index + 1; 0: none).
/// A plugin that crashes the process or hangs in its step is blamed on it.
static STEPPING: AtomicUsize = AtomicUsize::new(0);

/// How long one step may hang before the host of a group blames its trainer
/// and exits (the supervisor restarts it; the controllers fall back long
/// before, in their own reference timeout).
const STUCK_AFTER: Duration = Duration::from_millis(150);

extern "C" fn on_fatal(sig: libc::c_int) {
    let stepping = STEPPING.load(Ordering::SeqCst);
    if stepping > 0 {
        // SAFETY: _exit is async-signal-safe; the process is beyond repair.
        unsafe { libc::_exit(i32::from(EXIT_BLAME) + stepping as i32 - 1) }
    }
    // SAFETY: back to the default action, and the signal again: the crash it was.
    unsafe {
        libc::signal(sig, libc::SIG_DFL);
        libc::raise(sig);
    }
}

/// In a group, a crash inside a plugin's step names the trainer it was for.
fn install_blame() {
    for sig in [
        libc::SIGSEGV,
        libc::SIGBUS,
        libc::SIGILL,
        libc::SIGFPE,
        libc::SIGABRT,
    ] {
        // SAFETY: a handler that only reads an atomic and exits.
        unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = on_fatal as *const () as usize;
            libc::sigemptyset(&mut action.sa_mask);
            action.sa_flags = libc::SA_ONSTACK;
            libc::sigaction(sig, &action, core::ptr::null_mut());
        }
    }
}

/// The control thread's watch on the loop of a group: a step that has not
/// returned for [`STUCK_AFTER`] blames its trainer.
#[derive(Default)]
struct StuckWatch {
    /// What the loop was last seen doing: (trainer + 1, steps), and since when.
    seen: Option<(usize, u64, Instant)>,
}

impl StuckWatch {
    fn check(&mut self) {
        let now = (
            STEPPING.load(Ordering::SeqCst),
            STEPS.load(Ordering::SeqCst),
        );
        match self.seen {
            Some((stepping, steps, since)) if now == (stepping, steps) && stepping > 0 => {
                if since.elapsed() > STUCK_AFTER {
                    eprintln!(
                        "behaviour host: the step of trainer {} of the group has not returned for {} ms; exiting for a restart",
                        stepping - 1,
                        STUCK_AFTER.as_millis()
                    );
                    // SAFETY: ends the process; the loop thread is stuck in foreign code.
                    unsafe { libc::_exit(i32::from(EXIT_BLAME) + stepping as i32 - 1) }
                }
            }
            _ => self.seen = Some((now.0, now.1, Instant::now())),
        }
    }
}

/// How often the stuck-step watch looks: a step is blamed between
/// [`STUCK_AFTER`] and this much later.
const STUCK_WATCH_PERIOD: Duration = Duration::from_millis(20);

/// The stuck-step watch of a group's host, every [`STUCK_WATCH_PERIOD`] until `done`; at
/// SCHED_FIFO above the loop's priority when the loop runs at real time.
fn stuck_watch(done: &AtomicBool, fifo: bool) {
    if fifo && let Err(d) = tonus_realtime::fifo_thread(tonus_roles::priority::HOST_WATCH) {
        eprintln!("behaviour host: the stuck-step watch runs at normal priority: {d}");
    }
    let mut stuck = StuckWatch::default();
    while !done.load(Ordering::SeqCst) {
        stuck.check();
        std::thread::sleep(STUCK_WATCH_PERIOD);
    }
}

/// Steps of the loop, all trainers together (what the stuck-step watch reads).
static STEPS: AtomicU64 = AtomicU64::new(0);

/// Each trainer's report: its loop unit's counts, its control thread's
/// summary, and what the loop says of itself (the process's CPU shared
/// evenly among the trainers it serves).
fn host_reports(
    units: &[LoopUnit],
    summaries: Vec<ControlSummary>,
    trainers: &[&Trainer],
    realtime: &tonus_realtime::Realtime,
    steady: Option<tonus_realtime::Steady>,
    max_step_gap_ns: u64,
) -> Vec<HostReport> {
    let cpu_s = tonus_ipc::clock::process_cpu_s() / units.len() as f64;
    let n = units.len();
    units
        .iter()
        .zip(summaries)
        .zip(trainers)
        .map(|((u, summary), t)| HostReport {
            role: "behaviour-host".into(),
            trainer: t.id.clone(),
            pid: std::process::id(),
            steps: u.steps,
            behaviour: summary.behaviour,
            swaps: summary.swaps,
            faults: summary.faults,
            cpu_s,
            group_size: n,
            step_s: u.step_ns as f64 * 1e-9,
            realtime: Some(realtime.clone()),
            steady,
            max_step_gap_us: max_step_gap_ns as f64 * 1e-3,
        })
        .collect()
}

/// The shortest stall of the host's loop that goes into the events: half
/// the controller's reference timeout at 1 kHz (20 cycles), so every stall
/// that can make a controller fall back is there. A loaded run's host,
/// held 2-5 ms hundreds of times, flooded the events (a remote recording's
/// e-stop event was crowded out).
const STALL_EVENT_MIN_NS: u64 = 10_000_000;

/// Every unit's heartbeat, when the last went out 100 ms ago or more.
fn beat_every_100_ms(units: &mut [LoopUnit], last: &mut Option<Instant>) -> anyhow::Result<()> {
    if last.is_none_or(|t| t.elapsed() >= Duration::from_millis(100)) {
        for u in units.iter_mut() {
            u.beat()?;
        }
        *last = Some(Instant::now());
    }
    Ok(())
}

/// Trainer `trainer`'s part of the host: its loop's unit (its engine with
/// the session's behaviour, or the one a restart re-applies, installed),
/// what its control thread starts from, and its node.
fn open_unit(
    session: &Session,
    trainer: &Trainer,
    base: &str,
    opts: &HostOptions,
    next_id: &Arc<AtomicU64>,
    offered: &Arc<AtomicU64>,
) -> anyhow::Result<(LoopUnit, ControlStart, tonus_ipc::Node)> {
    let device = trainer.profile.device().clone();
    let limits = trainer.profile.limits();
    let decimation = device.behaviour_decimation();
    let behaviour_dt = decimation as f64 * device.period_s();
    let map = joint_map(&trainer.behaviour, &limits)
        .map_err(|e| anyhow::anyhow!("trainer {}: {e}", trainer.id))?;
    // A restart re-applies what the host ran before; otherwise the session's.
    let (name, entries) = match opts
        .behaviour_override
        .iter()
        .find(|o| o.trainer == trainer.id)
    {
        Some(o) => (o.behaviour.clone(), o.entries.clone()),
        None => (
            trainer.behaviour.name.clone(),
            spec_entries(&trainer.behaviour)
                .map_err(|(_, e)| anyhow::anyhow!("trainer {}: {e}", trainer.id))?,
        ),
    };
    // Parameters are written in linear units when every joint the behaviour drives is linear.
    let linear = map
        .iter()
        .all(|&d| limits[d].kind == tonus_device::JointKind::Prismatic);
    let plugins = Plugins::of(trainer, &session.source)
        .map_err(|e| anyhow::anyhow!("trainer {}: {e}", trainer.id))?;
    let initial = prepare(&name, entries, linear, &plugins)
        .map_err(|e| anyhow::anyhow!("trainer {}: {}", trainer.id, explain(&e)))?;
    let mut torque_limit = [0.0; MAX_JOINTS];
    for (j, &d) in map.iter().enumerate() {
        torque_limit[j] = limits[d].effort_max;
    }
    let mut engine = Engine::new(EngineConfig {
        shadow_steps: opts.shadow_steps,
        fade_steps: tonus_device::fade_steps(opts.crossfade_s, behaviour_dt),
        budget_ns: opts.step_budget.as_nanos() as u64,
        torque_limit,
    });
    if let Some(slot) = instantiate(&initial, next_id.fetch_add(1, Ordering::SeqCst))
        .map_err(|e| anyhow::anyhow!("trainer {}: {e}", trainer.id))?
    {
        engine.install(slot);
    }
    let (to_loop, from_control) = mailbox::shared::<Slot>(4, offered);
    let (to_control, from_loop) = mailbox::mailbox::<Event>(256);
    let cycle = Arc::new(AtomicU64::new(0));
    let preparing = Arc::new(AtomicBool::new(false));
    let hold_at = Arc::new(AtomicU64::new(opts.hold_at_cycle));
    let ns = Namespace::trainer(base, &trainer.id)?;
    let start = ControlStart {
        ns: ns.clone(),
        initial,
        initial_id: engine.active_id(),
        to_loop,
        from_loop,
        cycle: Arc::clone(&cycle),
        next_id: Arc::clone(next_id),
        preparing: Arc::clone(&preparing),
        hold_at: Arc::clone(&hold_at),
        options: ControlOptions {
            reload: opts.reload,
            linear,
            plugins,
        },
    };
    let node = ns.role_node("behaviour-host")?;
    let unit = LoopUnit {
        engine,
        decimation,
        incoming: None,
        heartbeat_pub: ns.publisher(&node, topics::HEARTBEAT_BEHAVIOUR_HOST)?,
        from_control,
        to_control,
        cycle,
        preparing,
        hold_at,
        last_state: None,
        steps: 0,
        step_ns: 0,
        hb_seq: 0,
        realtime: Default::default(),
        reference: BehaviourRef::default(),
        input: Input {
            joints: map.len() as u32,
            dt_s: behaviour_dt,
            ..Input::default()
        },
        torque: [0.0; MAX_JOINTS],
        map,
    };
    Ok((unit, start, node))
}

/// Runs the behaviour host of `trainers` (one execution group, each in its
/// own namespace under `base`) until a stop signal. The loop thread steps
/// every trainer's behaviour on one wake-up; the control thread serves every
/// trainer's swaps. Returns one report per trainer, in order.
pub fn run(
    session: &Session,
    trainers: &[&Trainer],
    base: &str,
    opts: &HostOptions,
) -> anyhow::Result<Vec<HostReport>> {
    let Some(first) = trainers.first() else {
        anyhow::bail!("a behaviour host needs at least one trainer");
    };
    let lockstep = opts.clock == Clock::Lockstep;
    let group = trainers.len() > 1;
    if group {
        install_blame();
    }
    let group_ns = Namespace::trainer(base, &first.id)?;
    let next_id = Arc::new(AtomicU64::new(1));
    // The count of behaviours in flight to the loop, shared by its trainers.
    let offered = Arc::new(AtomicU64::new(0));
    let mut units = Vec::with_capacity(trainers.len());
    let mut starts = Vec::with_capacity(trainers.len());
    let mut nodes = Vec::with_capacity(trainers.len());
    // The longest a trainer of the loop waits between two steps, ns.
    let mut step_interval_ns = 0u64;
    for trainer in trainers {
        let (unit, start, node) = open_unit(session, trainer, base, opts, &next_id, &offered)?;
        step_interval_ns = step_interval_ns.max((unit.input.dt_s * 1e9).round() as u64);
        units.push(unit);
        starts.push(start);
        nodes.push(node);
    }
    let done = Arc::new(AtomicBool::new(false));
    let control_tid = Arc::new(std::sync::atomic::AtomicI32::new(0));
    let control = {
        let (done, tid) = (Arc::clone(&done), Arc::clone(&control_tid));
        std::thread::Builder::new()
            .name("control".into())
            .spawn(move || control_thread(starts, done, &tid))?
    };
    let (realtime, rt_state) =
        tonus_realtime::enter_loop(opts.realtime, lockstep, tonus_roles::priority::HOST_LOOP)
            .map_err(|d| anyhow::anyhow!("behaviour host: {d}"))?;
    for u in units.iter_mut() {
        u.realtime = rt_state;
    }
    // In a group, the stuck-step watch: its own thread, above the loop's
    // priority, so that a plugin spinning at real-time priority is caught.
    let watch = group
        .then(|| {
            let done = Arc::clone(&done);
            let fifo = realtime.is_fifo();
            std::thread::Builder::new()
                .name("stuck-watch".into())
                .spawn(move || stuck_watch(&done, fifo))
        })
        .transpose()?;
    let mut meter = tonus_realtime::Meter::default();
    let mut wakeups = 0u64;
    // The longest the loop went between two steps (its own stalls, which
    // a controller sees as a stale reference).
    let (mut last_step_ns, mut max_step_gap_ns) = (None::<u64>, 0u64);

    let wake_controller = group_ns.notifier(topics::WAKE_CONTROLLER)?;
    let wake_me = group_ns.listener(topics::WAKE_BEHAVIOUR_HOST)?;
    let group_node = group_ns.role_node("behaviour-host")?;
    let mut ports = GroupPorts::open(&group_ns, &group_node, units.len())?;
    let mut last_heartbeat: Option<Instant> = None;
    while !signals::stop_requested() {
        beat_every_100_ms(&mut units, &mut last_heartbeat)?;
        wake_me.wait(Duration::from_millis(100));
        if lockstep {
            // Device time waits for a swap being prepared: a swap asked in
            // lockstep takes over a fixed number of steps after the host saw
            // it, however long loading took, and never after the session's end.
            while units.iter().any(|u| u.preparing.load(Ordering::SeqCst))
                && !signals::stop_requested()
            {
                beat_every_100_ms(&mut units, &mut last_heartbeat)?;
                std::thread::sleep(Duration::from_micros(100));
            }
        }
        engine::note_wake();
        let woke_ns = tonus_ipc::clock::monotonic_ns();
        let (stepped, priming) = ports.step(&mut units, lockstep)?;
        if stepped {
            let now = tonus_ipc::clock::monotonic_ns();
            if let Some(last) = last_step_ns {
                let gap_ns = now.saturating_sub(last);
                max_step_gap_ns = max_step_gap_ns.max(gap_ns);
                // A stall of the loop's own, in each trainer's events (the
                // recording tells a held host from a slow plugin with it);
                // only one long enough to matter, so that a busy host's
                // many short ones do not flood the events.
                if gap_ns > (2 * step_interval_ns).max(STALL_EVENT_MIN_NS) {
                    let step_ns = now.saturating_sub(woke_ns);
                    let usage = engine::usage_since_wake();
                    for u in units.iter() {
                        let _ = u.to_control.send(Event::Stalled {
                            cycle: u.last_state.unwrap_or(0),
                            gap_ns,
                            step_ns,
                            usage,
                        });
                    }
                }
            }
            last_step_ns = Some(now);
            meter.cycle(wakeups);
            wakeups += 1;
            STEPS.fetch_add(1, Ordering::SeqCst);
            // In real time the controller takes the newest reference when
            // the next state wakes it: only the priming cycle and lockstep,
            // where it waits for the reference of the very state, need a wake-up.
            if lockstep || priming {
                wake_controller.notify();
            }
        }
    }
    let steady = meter.finish(wakeups);
    done.store(true, Ordering::SeqCst);
    // The loop is over: the control thread's last work (the report waits for
    // it) no longer yields to anything; back to nice 0 where the host may.
    let tid = control_tid.load(Ordering::SeqCst);
    if tid > 0 {
        // SAFETY: a plain syscall on a thread of this process.
        unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 0) };
    }
    if let Some(w) = watch {
        let _ = w.join();
    }
    let summaries = control
        .join()
        .map_err(|_| anyhow::anyhow!("the control thread panicked"))??;
    let reports = host_reports(
        &units,
        summaries,
        trainers,
        &realtime,
        steady,
        max_step_gap_ns,
    );
    drop(units);
    drop(nodes);
    Ok(reports)
}

/// What the control thread knows at the end.
struct ControlSummary {
    behaviour: String,
    swaps: u64,
    faults: u64,
}

/// How the control thread prepares behaviours.
#[derive(Debug, Clone)]
struct ControlOptions {
    /// Reload the active plugin when its file changes.
    reload: bool,
    /// The behaviour's joints are linear (parameters in linear units).
    linear: bool,
    /// Where plugins load from.
    plugins: Plugins,
}

/// A behaviour the control thread is tracking (active, or in a swap).
struct Tracked {
    name: String,
    library: Option<Arc<Library>>,
    entries: Vec<(String, Value)>,
}

struct Pending {
    id: u64,
    request: Option<ActiveRequest<SwapRequest, SwapResponse>>,
    missed_at_request: u64,
    tracked: Tracked,
}

fn file_stamp(path: &std::path::Path) -> Option<(u64, i64, u64)> {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(path).ok()?;
    Some((m.ino(), m.mtime_nsec() + m.mtime() * 1_000_000_000, m.len()))
}

/// Publishes one `HostEvent` per event, for the recorder.
struct Events {
    publisher: tonus_ipc::Publisher<HostEvent>,
    seq: u64,
}

impl Events {
    fn emit(
        &mut self,
        kind: HostEventKind,
        cycle: u64,
        instance: u64,
        behaviour: &Tracked,
        detail: &str,
    ) {
        self.emit_from(kind, cycle, cycle, instance, behaviour, detail);
    }

    /// An event whose behaviour stepped first at `first_cycle`: with its
    /// parameters, so that a replay can create it again.
    fn emit_from(
        &mut self,
        kind: HostEventKind,
        cycle: u64,
        first_cycle: u64,
        instance: u64,
        behaviour: &Tracked,
        detail: &str,
    ) {
        self.seq += 1;
        let mut e = HostEvent {
            seq: self.seq,
            kind: kind as u32,
            cycle,
            first_cycle,
            instance,
            library_sha256: behaviour.library.as_ref().map_or([0; 32], |l| *l.sha256()),
            ..HostEvent::default()
        };
        write_str(&mut e.behaviour, &behaviour.name);
        if let Some(l) = &behaviour.library {
            write_str(&mut e.version, &l.info().version);
        }
        write_str(&mut e.detail, detail);
        // Entries that were accepted fit (a swap request carried them).
        e.parameter_count =
            tonus_roles::swap::write_entries(&mut e.parameters, &behaviour.entries).unwrap_or(0);
        // A lost event must not stop the host; the status still tells.
        let _ = self.publisher.publish(&e);
    }
}

/// The detail of a `stalled` event: `held` when the host waited for most of
/// the gap (woken late or not scheduled: the machine's, or no state came),
/// `slow` when its own steps took most of it.
fn stall_detail(gap_ns: u64, step_ns: u64, usage: engine::Usage) -> String {
    let word = if engine::held(gap_ns, step_ns, usage) {
        "held"
    } else {
        "slow"
    };
    format!(
        "{word}: {:.3} ms between two steps, {:.3} ms of it stepping, {:.3} ms of that on the CPU, {} times blocked",
        gap_ns as f64 * 1e-6,
        step_ns as f64 * 1e-6,
        usage.cpu_ns as f64 * 1e-6,
        usage.blocked
    )
}

fn response(status: SwapStatus, message: &str) -> SwapResponse {
    let mut r = SwapResponse {
        status: status as u32,
        ..SwapResponse::default()
    };
    write_str(&mut r.message, message);
    r
}

/// The control side of one trainer of the host: serves its swap requests,
/// loads and checks behaviours off the loop's thread, destroys retired
/// instances, watches for rebuilt plugin files, publishes its `HostStatus`.
struct Control {
    _node: tonus_ipc::Node,
    server: tonus_ipc::Server<SwapRequest, SwapResponse>,
    status_pub: tonus_ipc::Publisher<HostStatus>,
    events: Events,
    driver_hb: tonus_ipc::Subscriber<Heartbeat>,
    /// The driver's missed deadlines as its newest heartbeat read said
    /// (read only when a swap is asked for or takes over: a read per poll,
    /// 500 a second per trainer, was most of this thread's CPU in a group).
    driver_missed: u64,
    active: Tracked,
    active_id: Option<u64>,
    pending: Option<Pending>,
    swaps: u64,
    faults: u64,
    last_fault: String,
    status: HostStatus,
    /// The instance the status's behaviour texts describe (they are made
    /// anew only when the active behaviour changes).
    status_of: Option<Option<u64>>,
    last_status: Instant,
    last_reload_check: Instant,
    stamp: Option<(u64, i64, u64)>,
    changed_stamp: Option<(u64, i64, u64)>,
    to_loop: mailbox::Sender<Slot>,
    from_loop: mailbox::Receiver<Event>,
    cycle: Arc<AtomicU64>,
    next_id: Arc<AtomicU64>,
    preparing: Arc<AtomicBool>,
    hold_at: Arc<AtomicU64>,
    reload: bool,
    linear: bool,
    plugins: Plugins,
}

/// Answers a swap request; an answer that cannot be sent is said on the
/// host's standard error (the supervisor's log), since its asker will wait
/// in vain: the host serves on.
fn answer(request: &ActiveRequest<SwapRequest, SwapResponse>, response: SwapResponse) {
    if let Err(e) = respond(request, response) {
        let status = SwapStatus::from_u32(response.status).map_or("unknown", SwapStatus::name);
        eprintln!(
            "behaviour host: the answer \"{status}: {}\" to a swap request for \"{}\" could not be sent: {e}",
            read_str(&response.message),
            read_str(&request.payload().behaviour)
        );
    }
}

/// What the control side of a trainer starts from.
struct ControlStart {
    ns: Namespace,
    initial: Prepared,
    initial_id: Option<u64>,
    to_loop: mailbox::Sender<Slot>,
    from_loop: mailbox::Receiver<Event>,
    cycle: Arc<AtomicU64>,
    next_id: Arc<AtomicU64>,
    preparing: Arc<AtomicBool>,
    hold_at: Arc<AtomicU64>,
    options: ControlOptions,
}

impl Control {
    fn new(start: ControlStart) -> anyhow::Result<Self> {
        let ControlStart {
            ns,
            initial,
            initial_id,
            to_loop,
            from_loop,
            cycle,
            next_id,
            preparing,
            hold_at,
            options,
        } = start;
        let node = ns.role_node("behaviour-host-control")?;
        let server = ns.server(&node, topics::CONTROL_BEHAVIOUR)?;
        let status_pub = ns.publisher(&node, topics::STATUS_BEHAVIOUR_HOST)?;
        let mut events = Events {
            publisher: ns.publisher(&node, topics::EVENTS_BEHAVIOUR_HOST)?,
            seq: 0,
        };
        let driver_hb = ns.subscriber(&node, topics::HEARTBEAT_DRIVER)?;
        let active = Tracked {
            name: initial.name,
            library: initial.library,
            entries: initial.entries,
        };
        events.emit(
            HostEventKind::Started,
            cycle.load(Ordering::SeqCst),
            initial_id.unwrap_or(0),
            &active,
            "",
        );
        let stamp = active.library.as_ref().and_then(|l| file_stamp(l.path()));
        Ok(Self {
            _node: node,
            server,
            status_pub,
            events,
            driver_hb,
            driver_missed: 0,
            active,
            active_id: initial_id,
            pending: None,
            swaps: 0,
            faults: 0,
            last_fault: String::new(),
            status: HostStatus::default(),
            status_of: None,
            last_status: Instant::now() - Duration::from_secs(1),
            last_reload_check: Instant::now(),
            stamp,
            changed_stamp: None,
            to_loop,
            from_loop,
            cycle,
            next_id,
            preparing,
            hold_at,
            reload: options.reload,
            linear: options.linear,
            plugins: options.plugins,
        })
    }

    /// The driver's missed deadlines, from its newest heartbeat (the value
    /// read before when none came since, or the topic cannot be read: a
    /// swap's report is no reason to stop serving swaps).
    fn driver_missed(&mut self) -> u64 {
        if let Ok(Some(h)) = self.driver_hb.latest() {
            self.driver_missed = h.missed_deadlines;
        }
        self.driver_missed
    }

    /// One pass: events from the loop, requests, a rebuilt file, the status.
    fn poll(&mut self, anyway: bool) -> anyhow::Result<()> {
        // Events from the loop.
        while let Some(event) = self.from_loop.try_recv() {
            self.on_event(event);
        }
        // Requests from `tonus swap` and the station, which ring; another
        // program's are seen at the looks `anyway`.
        if self.server.rang() || anyway {
            while let Some(request) = self.server.receive()? {
                self.answer_swap(request);
            }
        }
        self.check_reload();
        self.publish_status()
    }

    /// What the loop told this thread: a behaviour to drop, a stall, a
    /// swap that took over or failed, a fault.
    fn on_event(&mut self, event: Event) {
        match event {
            Event::Retire(slot) => drop(slot),
            Event::Stalled {
                cycle,
                gap_ns,
                step_ns,
                usage,
            } => {
                let detail = stall_detail(gap_ns, step_ns, usage);
                let id = self.active_id.unwrap_or(0);
                self.events
                    .emit(HostEventKind::Stalled, cycle, id, &self.active, &detail);
            }
            Event::Busy(slot) => {
                if let Some(p) = self.pending.take_if(|p| p.id == slot.id)
                    && let Some(req) = &p.request
                {
                    answer(
                        req,
                        response(SwapStatus::Refused, "a swap is already in progress"),
                    );
                }
                drop(slot);
            }
            Event::TookOver {
                id,
                cycle: at,
                first_cycle,
                max_effort_step,
                effort_step_bound,
            } => {
                self.swaps += 1;
                self.active_id = Some(id);
                if let Some(p) = self.pending.take_if(|p| p.id == id) {
                    self.events.emit_from(
                        HostEventKind::TookOver,
                        at,
                        first_cycle,
                        id,
                        &p.tracked,
                        "",
                    );
                    if let Some(req) = &p.request {
                        let mut r = response(
                            SwapStatus::TookOver,
                            &format!("{} took over", p.tracked.name),
                        );
                        // From the last cycle before the loop had it
                        // (this thread's own count, taken before it
                        // handed the behaviour on, may be cycles early
                        // on a busy machine).
                        r.requested_cycle = first_cycle.saturating_sub(1);
                        r.takeover_cycle = at;
                        r.missed_deadlines =
                            self.driver_missed().saturating_sub(p.missed_at_request);
                        r.max_effort_step = max_effort_step;
                        r.effort_step_bound = effort_step_bound;
                        r.instance = id;
                        answer(req, r);
                    }
                    self.stamp = p
                        .tracked
                        .library
                        .as_ref()
                        .and_then(|l| file_stamp(l.path()));
                    self.active = p.tracked;
                }
            }
            Event::Rejected { id, fault, .. } => {
                self.faults += 1;
                self.last_fault = format!("candidate {id}: {}", fault.describe());
                if let Some(p) = self.pending.take_if(|p| p.id == id) {
                    let message = format!(
                        "{} {}; the previous behaviour stays",
                        p.tracked.name,
                        fault.describe()
                    );
                    self.events.emit(
                        HostEventKind::SwapFailed,
                        self.cycle.load(Ordering::SeqCst),
                        id,
                        &p.tracked,
                        &message,
                    );
                    if let Some(req) = &p.request {
                        answer(req, response(SwapStatus::Failed, &message));
                    }
                }
            }
            Event::Faulted {
                id,
                fault,
                cycle: at,
            } => {
                self.faults += 1;
                self.last_fault = format!(
                    "{} {} at cycle {at}; the safe behaviour runs",
                    self.active.name,
                    fault.describe()
                );
                self.events.emit(
                    HostEventKind::Faulted,
                    at,
                    id,
                    &self.active,
                    &self.last_fault,
                );
                if self.active_id == Some(id) {
                    self.active = Tracked {
                        name: SAFE.into(),
                        library: None,
                        entries: Vec::new(),
                    };
                    self.active_id = None;
                    self.stamp = None;
                }
            }
        }
    }

    /// A `tonus swap` request: refused while another is in progress, or
    /// its behaviour offered to the loop (in shadow until it takes over).
    fn answer_swap(&mut self, request: ActiveRequest<SwapRequest, SwapResponse>) {
        let asked = *request.payload();
        let name = read_str(&asked.behaviour);
        // The next request has arrived: a hold ends (refused at once;
        // accepted once its behaviour is with the loop, whose own hold
        // follows).
        if self.pending.is_some() {
            self.hold_at.store(0, Ordering::SeqCst);
            answer(
                &request,
                response(SwapStatus::Refused, "a swap is already in progress"),
            );
            return;
        }
        let (name, entries) = if asked.reload != 0 {
            match &self.active.library {
                Some(l) => (l.path().display().to_string(), self.active.entries.clone()),
                None => {
                    self.hold_at.store(0, Ordering::SeqCst);
                    answer(
                        &request,
                        response(
                            SwapStatus::Refused,
                            "the safe behaviour has no library to reload",
                        ),
                    );
                    return;
                }
            }
        } else {
            (name, tonus_roles::swap::entries_of(&asked))
        };
        match self.offer(&name, entries, asked.start_cycle) {
            Ok((id, tracked, before)) => {
                let mut r = response(SwapStatus::Accepted, &format!("{name} loaded; in shadow"));
                r.requested_cycle = before;
                r.instance = id;
                answer(&request, r);
                // After the behaviour went to the loop: a held loop
                // takes it before it steps on.
                self.hold_at.store(asked.hold_at_cycle, Ordering::SeqCst);
                self.events
                    .emit(HostEventKind::SwapAsked, before, id, &tracked, "");
                self.pending = Some(Pending {
                    id,
                    request: Some(request),
                    missed_at_request: self.driver_missed(),
                    tracked,
                });
            }
            Err(message) => {
                self.hold_at.store(0, Ordering::SeqCst);
                let asked = Tracked {
                    name,
                    library: None,
                    entries: Vec::new(),
                };
                let at = self.cycle.load(Ordering::SeqCst);
                self.events
                    .emit(HostEventKind::SwapFailed, at, 0, &asked, &message);
                answer(&request, response(SwapStatus::Refused, &message));
            }
        }
    }

    /// A rebuilt plugin file: reload it the same way, with the same
    /// parameters (once it has settled for one more check).
    fn check_reload(&mut self) {
        if self.reload
            && self.pending.is_none()
            && self.last_reload_check.elapsed() >= Duration::from_millis(200)
        {
            self.last_reload_check = Instant::now();
            if let Some(lib) = &self.active.library {
                let now = file_stamp(lib.path());
                if now.is_some() && now != self.stamp {
                    // Wait one more check for the file to settle (a build writes in steps).
                    if self.changed_stamp == now {
                        let path = lib.path().display().to_string();
                        match self.offer(&path, self.active.entries.clone(), 0) {
                            Ok((id, tracked, before)) => {
                                self.events.emit(
                                    HostEventKind::SwapAsked,
                                    before,
                                    id,
                                    &tracked,
                                    "the plugin file changed",
                                );
                                self.pending = Some(Pending {
                                    id,
                                    request: None,
                                    missed_at_request: self.driver_missed(),
                                    tracked,
                                });
                            }
                            Err(message) => {
                                self.last_fault = format!("reload of {path} refused: {message}")
                            }
                        }
                        self.stamp = now;
                        self.changed_stamp = None;
                    } else {
                        self.changed_stamp = now;
                    }
                }
            }
        }
    }

    /// The host's status, ten times a second.
    fn publish_status(&mut self) -> anyhow::Result<()> {
        if self.last_status.elapsed() >= Duration::from_millis(100) {
            self.status.seq += 1;
            if self.status_of != Some(self.active_id) {
                self.status_of = Some(self.active_id);
                write_str(&mut self.status.behaviour, &display_name(&self.active));
                self.status.library_sha256 = self
                    .active
                    .library
                    .as_ref()
                    .map_or([0; 32], |l| *l.sha256());
                let path = self
                    .active
                    .library
                    .as_ref()
                    .map(|l| l.path().display().to_string());
                self.status.active = swap_request(
                    path.as_deref().unwrap_or(&self.active.name),
                    &self.active.entries,
                    false,
                )
                .unwrap_or_default();
            }
            self.status.instance = self.active_id.unwrap_or(0);
            self.status.swaps = self.swaps;
            self.status.faults = self.faults;
            write_str(&mut self.status.last_fault, &self.last_fault);
            self.status_pub.publish(&self.status)?;
            self.last_status = Instant::now();
        }
        Ok(())
    }

    /// The host stops: a swap still in progress will not take over.
    fn abandon(&mut self) {
        if let Some(p) = self.pending.take()
            && let Some(req) = &p.request
        {
            answer(
                req,
                response(
                    SwapStatus::Failed,
                    &format!(
                        "the behaviour host stopped before {} took over",
                        p.tracked.name
                    ),
                ),
            );
        }
    }

    fn summary(self) -> ControlSummary {
        ControlSummary {
            behaviour: self.active.name,
            swaps: self.swaps,
            faults: self.faults,
        }
    }
}

/// How often the control thread looks at its trainers: swap requests, the
/// loop's events, the status. A swap's answer waits at most this long; the
/// loop never waits for it (a lockstep hold is lifted at the next look).
const CONTROL_PERIOD: Duration = Duration::from_millis(10);

/// The control thread reads a trainer's swap requests when a client rang,
/// and anyway every this many looks (100 ms), each trainer in a look of
/// its own: an empty receive of a request-response server checks every
/// client's connection (3 us a trainer, 17 us of CPU per 1 ms cycle for a
/// group of 64 when every look asked).
const LOOK_ANYWAY_EVERY: u64 = 10;

/// The control thread of the host: every trainer's [`Control`], in turn,
/// every [`CONTROL_PERIOD`], at a lower priority than the loop.
fn control_thread(
    starts: Vec<ControlStart>,
    done: Arc<AtomicBool>,
    own_tid: &std::sync::atomic::AtomicI32,
) -> anyhow::Result<Vec<ControlSummary>> {
    // Loading and unloading libraries must never take the CPU from a loop:
    // this thread runs at a lower priority than the roles' loops.
    // SAFETY: plain syscalls on this thread's own id.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        own_tid.store(tid as i32, Ordering::SeqCst);
        libc::setpriority(libc::PRIO_PROCESS, tid, 10);
    }
    let mut controls = starts
        .into_iter()
        .map(Control::new)
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut looks = 0u64;
    while !done.load(Ordering::SeqCst) {
        for (i, c) in controls.iter_mut().enumerate() {
            c.poll(looks % LOOK_ANYWAY_EVERY == i as u64 % LOOK_ANYWAY_EVERY)?;
        }
        looks += 1;
        std::thread::sleep(CONTROL_PERIOD);
    }
    // The last events of the loop.
    for c in controls.iter_mut() {
        c.poll(true)?;
        c.abandon();
    }
    Ok(controls.into_iter().map(Control::summary).collect())
}

/// How people read a behaviour: the plugin's own name and what was chosen,
/// `spasticity (biceps, MAS 1+)`, `virtual-spring (stiffness_nm_per_rad 20)`.
fn display_name(t: &Tracked) -> String {
    let name = t
        .library
        .as_ref()
        .map_or(t.name.clone(), |l| l.info().name.clone());
    // Words first (a muscle), then the clinical scales, then numbers.
    let mut entries: Vec<&(String, Value)> = t.entries.iter().collect();
    entries.sort_by_key(|(k, v)| match (k.as_str(), v) {
        ("mas" | "updrs", _) => 1,
        (_, Value::Text(_)) => 0,
        (_, Value::Number(_)) => 2,
    });
    let chosen: Vec<String> = entries
        .into_iter()
        .map(|(k, v)| {
            let value = match v {
                Value::Text(text) => text.clone(),
                Value::Number(n) => tonus_config::sig6(*n),
            };
            match (k.as_str(), v) {
                // The clinical scales read as clinicians write them.
                ("mas" | "updrs", _) => format!("{} {value}", k.to_uppercase()),
                (_, Value::Text(_)) => value,
                (_, Value::Number(_)) => format!("{k} {value}"),
            }
        })
        .collect();
    if chosen.is_empty() {
        name
    } else {
        format!("{name} ({})", chosen.join(", "))
    }
}

impl Control {
    /// Prepares `name` and hands a new instance to the loop; also returns
    /// the loop's last cycle before the hand-over (what a swap's timing
    /// counts from). While it prepares, a lockstep loop waits.
    fn offer(
        &self,
        name: &str,
        entries: Vec<(String, Value)>,
        start_cycle: u64,
    ) -> Result<(u64, Tracked, u64), String> {
        /// Clears `preparing` however the offer ends.
        struct Preparing<'a>(&'a AtomicBool);
        impl Drop for Preparing<'_> {
            fn drop(&mut self) {
                self.0.store(false, Ordering::SeqCst);
            }
        }
        self.preparing.store(true, Ordering::SeqCst);
        let _done = Preparing(&self.preparing);
        let prepared =
            prepare(name, entries, self.linear, &self.plugins).map_err(|e| explain(&e))?;
        let id = self.next_id.fetch_add(1, Ordering::SeqCst);
        let mut slot = match instantiate(&prepared, id)? {
            Some(slot) => slot,
            None => Slot::new(id, Box::new(Zero)),
        };
        slot.start_cycle = start_cycle;
        let before = self.cycle.load(Ordering::SeqCst);
        self.to_loop
            .send(slot)
            .map_err(|_| "the loop is not taking new behaviours".to_string())?;
        Ok((
            id,
            Tracked {
                name: prepared.name,
                library: prepared.library,
                entries: prepared.entries,
            },
            before,
        ))
    }
}

/// Whether a loop at state `seq` waits for a hold at `hold_at` (0: none).
fn held(hold_at: u64, seq: u64) -> bool {
    hold_at != 0 && seq >= hold_at
}

/// The built-in safe behaviour as a swappable instance.
pub struct Zero;

impl engine::Stepper for Zero {
    fn step(&mut self, _: &Input, output: &mut tonus_plugin::Output) -> i32 {
        output.torque = [0.0; MAX_JOINTS];
        0
    }
}

/// Checks every trainer's behaviour of `session` against its plugin's
/// declaration, as the host would at start (its joints, its parameters, the
/// plugin's own rules): each problem at its place in the session file.
pub fn check_session(session: &tonus_device::Session) -> Result<(), tonus_config::ConfigErrors> {
    let mut errors = Vec::new();
    for t in &session.trainers {
        let at = |k: &str| -> Vec<tonus_config::Key> {
            vec![
                "trainer".into(),
                t.index.into(),
                "behaviour".into(),
                k.into(),
            ]
        };
        let limits = t.profile.limits();
        let map = match crate::joint_map(&t.behaviour, &limits) {
            Ok(m) => m,
            Err(e) => {
                errors.push(session.source.error_at(&at("joints"), e));
                continue;
            }
        };
        let linear = map
            .iter()
            .all(|&d| limits[d].kind == tonus_device::JointKind::Prismatic);
        let entries = match crate::spec_entries(&t.behaviour) {
            Ok(e) => e,
            Err((key, e)) => {
                errors.push(session.source.error_at(&at(&key), e));
                continue;
            }
        };
        let plugins = match crate::Plugins::of(t, &session.source) {
            Ok(p) => p,
            Err(e) => {
                let key = if t.behaviour.params.contains_key("sha256") {
                    "sha256"
                } else {
                    "name"
                };
                errors.push(session.source.error_at(&at(key), e));
                continue;
            }
        };
        match crate::prepare(&t.behaviour.name, entries, linear, &plugins) {
            Err(problems) => {
                for p in problems {
                    let key = p.key.clone().unwrap_or_else(|| "name".into());
                    errors.push(session.source.error_at(&at(&key), p.message));
                }
            }
            // The plugin's own rules, as it applies them at start.
            Ok(prepared) => {
                if let Err(message) = crate::try_create(&prepared) {
                    let key = prepared
                        .entries
                        .iter()
                        .map(|(k, _)| k.as_str())
                        .find(|k| message.contains(k))
                        .unwrap_or("name");
                    errors.push(session.source.error_at(&at(key), message));
                }
            }
        }
    }
    if errors.is_empty() {
        Ok(())
    } else {
        Err(tonus_config::ConfigErrors(errors))
    }
}
