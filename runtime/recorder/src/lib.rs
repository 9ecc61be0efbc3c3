//! The recorder role: one per trainer, it writes the trainer's topics and
//! events into an MCAP file that Foxglove, PlotJuggler or the `mcap` readers
//! open as they are.
//!
//! - Channels `/state`, `/command`, `/reference` (JSON, with a JSON Schema
//!   each), one message per loop cycle, read through buffered subscribers
//!   ([`tonus_ipc::group_depth`] deep) by a thread that only copies them
//!   out, and written by another (see [`run`]), so that none is lost; `/events`:
//!   the behaviour host's events (started, swap asked, took over, swap failed,
//!   fault) and what the heartbeats tell (controller fallback, driver fault,
//!   e-stop).
//! - Log time is device time (cycle × period), publish time the monotonic
//!   clock of the publisher; the MCAP sequence is the topic's own sequence
//!   number (low 32 bits), and each message carries the full one as `seq`.
//! - Metadata: `format` (the message format's [`FORMAT_VERSION`], and where
//!   each joint's units come from: its kind, in the `profile` record), the
//!   identities the supervisor hands over (session, profile, trainer) and, at
//!   the end, every plugin that ran (name, version, file hash), how each
//!   loop was scheduled (`realtime`: `driver.policy`, `driver.priority`,
//!   `driver.cpu`, `driver.memory_locked`, `driver.why_not`, and the same
//!   for `controller`, `behaviour_host` and `recorder`) and what was
//!   written.
//! - Joint fields are named for their quantity (`position`, `velocity`,
//!   `effort`): rad, rad/s, N·m on a revolute joint, m, m/s, N on a
//!   prismatic one.
//!
//! The recorder publishes a heartbeat whose `last_state_seq` is the newest
//! state it wrote; in lockstep the driver waits for it, so a recording is
//! whole however fast the loop runs.

#![warn(missing_docs)]

pub mod provenance;
pub mod reader;
pub mod schema;

pub use schema::{CommandRecord, EventRecord, Record, ReferenceRecord, StateRecord};
pub use tonus_roles::RecorderReport;

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, RECORD_DEPTH, signals, topics};
use tonus_messages::{
    BehaviourRef, DeviceState, GroupHeader, Heartbeat, HostEvent, MotorCommand, Role,
};

/// What to record and where.
#[derive(Debug, Clone)]
pub struct Options {
    /// The MCAP file to write: a new one, or with `overwrite` one that
    /// is an earlier recording.
    pub out: PathBuf,
    /// Replace `out` if it is a recording.
    pub overwrite: bool,
    /// Loop period, ns (for the log time of each cycle).
    pub period_ns: u64,
    /// Joints recorded per message.
    pub joints: usize,
    /// Metadata records written at the start: (record name, key-values).
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
}

/// The version of the recording's message format, in its `format`
/// metadata record. 2: the joint fields are named for their quantity
/// (`position`, `effort`), the unit given by the joint's kind (1 named them
/// for a revolute joint, `position_rad`, whatever the joint).
pub const FORMAT_VERSION: u32 = 2;

/// What the `format` metadata record says of the joint fields' units.
pub const JOINT_UNITS: &str = "per joint, by the profile record's joint_kinds: \
revolute rad, rad/s, rad/s^2, N·m, N·m/rad, N·m·s/rad; prismatic m, m/s, m/s^2, N, N/m, N·s/m";

/// Sequence bookkeeping of one channel.
#[derive(Default)]
struct Seq {
    last: Option<u64>,
    count: u64,
    gaps: u64,
    restarts: u64,
}

impl Seq {
    /// Every topic's sequence starts at 0 (the recorder starts before its
    /// publishers), so values missing before the first one count too.
    fn see(&mut self, seq: u64) {
        match self.last {
            None => self.gaps += seq,
            Some(l) if seq > l + 1 => self.gaps += seq - l - 1,
            Some(l) if seq <= l => self.restarts += 1,
            _ => {}
        }
        self.last = Some(seq);
        self.count += 1;
    }
}

/// The four channels of a tonus recording.
#[derive(Debug, Clone, Copy)]
pub enum Channel {
    /// `/state`: [`StateRecord`].
    State,
    /// `/command`: [`CommandRecord`].
    Command,
    /// `/reference`: [`ReferenceRecord`].
    Reference,
    /// `/events`: [`EventRecord`].
    Events,
}

/// An MCAP file with the channels, schemas and metadata of a tonus
/// recording; the local recorder and `tonus record --remote` both write
/// through it, so their files read alike.
pub struct Mcap {
    out: Writer<BufWriter<File>>,
    ids: [u16; 4],
    /// name → (version, file hash) of every plugin seen running.
    plugins: BTreeMap<String, (String, String)>,
    buf: Vec<u8>,
}

impl Mcap {
    /// Creates `path` (replacing it) with the channels and the metadata
    /// records `metadata` (record name, key-values).
    /// A new recording at `path`, which must not exist; with `overwrite`
    /// it may be an earlier recording (an MCAP file), never anything else.
    pub fn create(
        path: &std::path::Path,
        metadata: &[(String, BTreeMap<String, String>)],
        overwrite: bool,
    ) -> anyhow::Result<Self> {
        let mut open = std::fs::OpenOptions::new();
        open.write(true);
        if overwrite && let Ok(meta) = std::fs::symlink_metadata(path) {
            let is_recording = meta.is_file() && reader::is_mcap(path);
            anyhow::ensure!(
                is_recording,
                "{} exists and is not an MCAP recording; a recording never replaces it",
                path.display()
            );
            open.truncate(true);
        } else {
            // Atomically: a file that appeared meanwhile is not replaced.
            open.create_new(true);
        }
        let file = open.open(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                anyhow::anyhow!(
                    "{} exists; give --overwrite to replace a recording, or choose another name",
                    path.display()
                )
            } else {
                anyhow::anyhow!("cannot create the recording {}: {e}", path.display())
            }
        })?;
        let mut out = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .profile("tonus")
            .library(format!("tonus {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))?;
        let mut channel = |topic: &str, name: &str, title: &str, fields| -> anyhow::Result<u16> {
            let schema = schema::json_schema(title, fields);
            let id = out.add_schema(name, "jsonschema", schema.as_bytes())?;
            Ok(out.add_channel(id, topic, "json", &BTreeMap::new())?)
        };
        let ids = [
            channel(
                "/state",
                "tonus.DeviceState",
                "tonus DeviceState",
                StateRecord::FIELDS,
            )?,
            channel(
                "/command",
                "tonus.MotorCommand",
                "tonus MotorCommand",
                CommandRecord::FIELDS,
            )?,
            channel(
                "/reference",
                "tonus.BehaviourRef",
                "tonus BehaviourRef",
                ReferenceRecord::FIELDS,
            )?,
            channel("/events", "tonus.Event", "tonus event", EventRecord::FIELDS)?,
        ];
        out.write_metadata(&Metadata {
            name: "format".into(),
            metadata: BTreeMap::from([
                ("version".to_string(), FORMAT_VERSION.to_string()),
                ("joint_units".to_string(), JOINT_UNITS.to_string()),
            ]),
        })?;
        for (name, map) in metadata {
            out.write_metadata(&Metadata {
                name: name.clone(),
                metadata: map.clone(),
            })?;
        }
        Ok(Self {
            out,
            ids,
            plugins: BTreeMap::new(),
            buf: Vec::with_capacity(2048),
        })
    }

    /// Writes `record` as one message of its channel: log time `time_s`
    /// (device time), publish time `published_ns`, MCAP sequence `seq` (low
    /// 32 bits). An event that says a plugin started or took over is
    /// remembered for the plugin metadata written at the end.
    pub fn put(
        &mut self,
        seq: u64,
        time_s: f64,
        published_ns: u64,
        record: &Record,
    ) -> anyhow::Result<()> {
        self.buf.clear();
        let channel = match record {
            Record::State(r) => {
                serde_json::to_writer(&mut self.buf, r)?;
                Channel::State
            }
            Record::Command(r) => {
                serde_json::to_writer(&mut self.buf, r)?;
                Channel::Command
            }
            Record::Reference(r) => {
                serde_json::to_writer(&mut self.buf, r)?;
                Channel::Reference
            }
            Record::Event(e) => {
                if matches!(e.kind.as_str(), "started" | "took_over")
                    && let Some(name) = &e.behaviour
                {
                    let text = |v: &Option<String>| v.clone().unwrap_or_default();
                    self.plugins
                        .insert(name.clone(), (text(&e.version), text(&e.library_sha256)));
                }
                serde_json::to_writer(&mut self.buf, e)?;
                Channel::Events
            }
        };

        self.out.write_to_known_channel(
            &MessageHeader {
                channel_id: self.ids[channel as usize],
                sequence: seq as u32,
                log_time: (time_s.max(0.0) * 1e9).round() as u64,
                publish_time: published_ns,
            },
            &self.buf,
        )?;
        Ok(())
    }

    /// A plugin known to run although no event of it was written (a
    /// recording that began after it started).
    pub fn note_plugin(&mut self, name: &str, version: &str, file_sha256: &str) {
        self.plugins
            .entry(name.to_string())
            .or_insert_with(|| (version.to_string(), file_sha256.to_string()));
    }

    /// Writes a metadata record `name`.
    pub fn metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> anyhow::Result<()> {
        self.out.write_metadata(&Metadata {
            name: name.into(),
            metadata,
        })?;
        Ok(())
    }

    /// Writes the plugin metadata (`plugin:NAME`: name, version,
    /// file_sha256), a `recording` record with `summary`, and closes the
    /// file.
    pub fn finish(mut self, summary: BTreeMap<String, String>) -> anyhow::Result<()> {
        for (name, (version, hash)) in &self.plugins {
            let mut m = BTreeMap::new();
            m.insert("name".to_string(), name.clone());
            m.insert("version".to_string(), version.clone());
            m.insert("file_sha256".to_string(), hash.clone());
            self.out.write_metadata(&Metadata {
                name: format!("plugin:{name}"),
                metadata: m,
            })?;
        }
        self.out.write_metadata(&Metadata {
            name: "recording".into(),
            metadata: summary,
        })?;
        self.out.finish()?;
        Ok(())
    }
}

/// What the reading thread hands the writing one, in the order it read it.
enum Read {
    State(DeviceState),
    Command(MotorCommand),
    Reference(BehaviourRef),
    // Boxed: an event (with its parameters) is four times a state, and rare.
    HostEvent(Box<HostEvent>),
    /// What a heartbeat told ([`Incidents`]), at device time `time_s`.
    Incident {
        kind: &'static str,
        detail: String,
        time_s: f64,
    },
}

/// How far the writing thread has come, for the reading thread's heartbeat.
#[derive(Default)]
struct Written {
    /// States written.
    states: AtomicU64,
    /// The newest state written (0: none yet).
    last_state_seq: AtomicU64,
    /// Values missing so far on the three loop topics.
    gaps: AtomicU64,
    /// Read but not yet written.
    backlog: AtomicUsize,
    /// The writer stopped (it failed): the reader stops too.
    stopped: AtomicBool,
}

/// The most values read ahead of the writer: 30 s of the loop's four
/// topics. Beyond it the reader lets the subscribers' own buffers fill (and
/// overflow, which the recording counts as gaps) rather than grow without end.
const MAX_BACKLOG: usize = 120_000;

/// Where the recorded trainer's values are: its group's samples (in the
/// namespace of the group's first trainer) and its slot in them.
#[derive(Clone)]
pub struct Group {
    /// The group leader's namespace.
    pub ns: Namespace,
    /// The trainer's slot.
    pub slot: usize,
    /// Trainers in the group.
    pub size: usize,
}

impl Group {
    /// The group of trainers `ids` (in order) under namespace `base`, for
    /// the one trainer of them `recorded` names.
    pub fn of(base: &str, ids: &[&str], recorded: &[String]) -> anyhow::Result<Self> {
        let [recorded] = recorded else {
            anyhow::bail!("a recorder records one trainer (--recorded ID)");
        };
        let (Some(slot), Some(leader)) = (ids.iter().position(|t| t == recorded), ids.first())
        else {
            anyhow::bail!("the recorded trainer {recorded} is not one of its group's");
        };
        Ok(Self {
            ns: Namespace::trainer(base, leader)?,
            slot,
            size: ids.len(),
        })
    }
}

/// A value of the trainer's slot that the last sample did not already
/// hold: a group's sample repeats the slots of the trainers it did not
/// advance (a state of a trainer whose loop ended, a command of one not
/// answered in that wake-up), which are recorded once.
fn fresh<T: Copy>(
    h: &GroupHeader,
    values: &[T],
    slot: usize,
    seq: fn(&T) -> u64,
    last: &mut Option<u64>,
) -> Option<T> {
    let v = *values.get(slot).filter(|_| h.has(slot))?;
    let s = seq(&v);
    if *last == Some(s) {
        return None;
    }
    *last = Some(s);
    Some(v)
}

/// Records until stopped (SIGTERM or SIGINT), then finishes the file.
///
/// Two threads: one reads the topics and heartbeats, copies each value out
/// and publishes the recorder's heartbeat; the other turns them into JSON,
/// compresses and writes. A writer held up (by the disk, or by a busy
/// machine) is caught up on later, and the reader, which needs little CPU,
/// is soon scheduled again, so its subscribers' buffers
/// ([`tonus_ipc::group_depth`]: 256 ms alone, 131 ms in a group of 16) need only cover how long the reader is held.
pub fn run(ns: &Namespace, group: &Group, opts: &Options) -> anyhow::Result<RecorderReport> {
    let mut rec = Recording {
        out: Mcap::create(&opts.out, &opts.metadata, opts.overwrite)?,
        period_s: opts.period_ns as f64 * 1e-9,
        joints: opts.joints,
        state: Seq::default(),
        command: Seq::default(),
        reference: Seq::default(),
        event_seq: 0,
    };
    let written = std::sync::Arc::new(Written::default());
    let (to_writer, from_reader) = std::sync::mpsc::channel();
    let reader = {
        let (ns, written, period_s) = (ns.clone(), written.clone(), rec.period_s);
        let group = group.clone();
        std::thread::Builder::new()
            .name("recorder-read".into())
            .spawn(move || read(&ns, &group, period_s, &written, &to_writer))?
    };
    let mut result = Ok(());
    for m in from_reader {
        written.backlog.fetch_sub(1, Ordering::SeqCst);
        if let Err(e) = rec.write(m) {
            result = Err(e);
            break;
        }
        written.states.store(rec.state.count, Ordering::SeqCst);
        written
            .last_state_seq
            .store(rec.state.last.unwrap_or(0), Ordering::SeqCst);
        written.gaps.store(
            rec.state.gaps + rec.command.gaps + rec.reference.gaps,
            Ordering::SeqCst,
        );
    }
    written.stopped.store(true, Ordering::SeqCst);
    let realtime = reader
        .join()
        .map_err(|_| anyhow::anyhow!("the recorder's reading thread panicked"))??;
    result?;
    rec.out.metadata("realtime", realtime_record(&realtime))?;
    rec.finish(opts)
}

/// The reading thread: every value of the recorded topics to `to_writer`,
/// the heartbeats' incidents too, the recorder's heartbeat out, until the
/// session stops (and the subscribers are empty) or the writer has. Returns
/// how each loop ran, as its heartbeats said.
fn read(
    ns: &Namespace,
    group: &Group,
    period_s: f64,
    written: &Written,
    to_writer: &std::sync::mpsc::Sender<Read>,
) -> anyhow::Result<[tonus_messages::RealtimeState; 3]> {
    let node = ns.role_node("recorder")?;
    // The trainer's slot of its group's samples: every sample kept (as
    // many as the group's topics allow), each new value recorded once.
    let (g, slot, size) = (&group.ns, group.slot, group.size);
    let group_node = g.role_node("recorder")?;
    let state_sub = g.group_subscriber(&group_node, topics::STATE, size, RECORD_DEPTH)?;
    let command_sub = g.group_subscriber(&group_node, topics::COMMAND, size, RECORD_DEPTH)?;
    let reference_sub = g.group_subscriber(&group_node, topics::REFERENCE, size, RECORD_DEPTH)?;
    let (mut last_state, mut last_command, mut last_reference) = (None, None, None);
    let events_sub =
        ns.buffered_subscriber(&node, topics::EVENTS_BEHAVIOUR_HOST, tonus_ipc::EVENT_DEPTH)?;
    let driver_hb = ns.subscriber(&node, topics::HEARTBEAT_DRIVER)?;
    let controller_hb = ns.subscriber(&node, topics::HEARTBEAT_CONTROLLER)?;
    let host_hb = ns.subscriber(&node, topics::HEARTBEAT_BEHAVIOUR_HOST)?;
    let hb_pub = ns.publisher(&node, topics::HEARTBEAT_RECORDER)?;
    let mut realtime = [tonus_messages::RealtimeState::default(); 3];
    let mut hb = Heartbeat {
        role: Role::Recorder as u32,
        pid: std::process::id(),
        flags: Heartbeat::FLAG_READY,
        ..Heartbeat::default()
    };
    let mut incidents = Incidents::default();
    let mut last_hb = Instant::now() - Duration::from_secs(1);
    let mut now_s = 0.0;
    while !written.stopped.load(Ordering::SeqCst) {
        let stopping = signals::stop_requested();
        let mut n = 0;
        if written.backlog.load(Ordering::SeqCst) < MAX_BACKLOG {
            let send = |m: Read| {
                written.backlog.fetch_add(1, Ordering::SeqCst);
                // A writer that is gone has failed; it says why.
                let _ = to_writer.send(m);
            };
            // States first: the commands and references that follow refer to them.
            state_sub.drain(|h, v| {
                if let Some(s) = fresh(h, v, slot, |s| s.seq, &mut last_state) {
                    now_s = s.seq as f64 * period_s;
                    send(Read::State(s));
                    n += 1;
                }
            })?;
            command_sub.drain(|h, v| {
                if let Some(c) = fresh(h, v, slot, |c| c.seq, &mut last_command) {
                    send(Read::Command(c));
                    n += 1;
                }
            })?;
            reference_sub.drain(|h, v| {
                if let Some(r) = fresh(h, v, slot, |r| r.seq, &mut last_reference) {
                    send(Read::Reference(r));
                    n += 1;
                }
            })?;
            n += events_sub.drain(|e| send(Read::HostEvent(Box::new(*e))))?;
            for (kind, detail) in incidents.look(&driver_hb, &controller_hb)? {
                send(Read::Incident {
                    kind,
                    detail,
                    time_s: now_s,
                });
            }
        }
        for (i, h) in [incidents.driver, incidents.controller, host_hb.latest()?]
            .into_iter()
            .enumerate()
        {
            if let Some(h) = h.filter(|h| h.realtime.policy != 0) {
                realtime[i] = h.realtime;
            }
        }
        if n > 0 || last_hb.elapsed() >= Duration::from_millis(100) {
            hb.seq += 1;
            hb.cycles = written.states.load(Ordering::SeqCst);
            hb.last_state_seq = written.last_state_seq.load(Ordering::SeqCst);
            hb.missed_deadlines = written.gaps.load(Ordering::SeqCst);
            hb.publish_mono_ns = monotonic_ns();
            hb_pub.publish(&hb)?;
            last_hb = Instant::now();
        }
        if stopping && n == 0 {
            break;
        }
        if n == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(realtime)
}

/// The `realtime` record: per role (`driver`, `controller`,
/// `behaviour_host`, `recorder`) its `policy`, `priority`, `cpu`,
/// `memory_locked` and `why_not`, as `ROLE.KEY`.
fn realtime_record(loops: &[tonus_messages::RealtimeState; 3]) -> BTreeMap<String, String> {
    use tonus_messages::RealtimeState as R;
    let mut m = BTreeMap::new();
    let recorder = tonus_realtime::outside_loop();
    let recorder = recorder.state(tonus_realtime::WhyNot::NotALoop);
    for (role, s) in ["driver", "controller", "behaviour_host", "recorder"]
        .into_iter()
        .zip(loops.iter().chain([&recorder]))
    {
        m.insert(
            format!("{role}.policy"),
            tonus_realtime::policy_name(s).to_string(),
        );
        m.insert(format!("{role}.priority"), s.priority.to_string());
        m.insert(
            format!("{role}.cpu"),
            if s.cpu >= 0 {
                s.cpu.to_string()
            } else {
                String::new()
            },
        );
        m.insert(
            format!("{role}.memory_locked"),
            (s.flags & R::FLAG_LOCKED != 0).to_string(),
        );
        let why = tonus_realtime::why_words(s).unwrap_or("");
        m.insert(format!("{role}.why_not"), why.to_string());
    }
    m
}

/// Edges of a trainer's driver and controller heartbeats, as events: e-stop
/// latched and released, driver faults, controller fallback and its end.
#[derive(Default)]
pub struct Incidents {
    /// The driver's last heartbeat.
    pub driver: Option<Heartbeat>,
    /// The controller's last heartbeat.
    pub controller: Option<Heartbeat>,
}

impl Incidents {
    /// What changed since the last look: (event kind, detail).
    pub fn look(
        &mut self,
        driver: &tonus_ipc::Subscriber<Heartbeat>,
        controller: &tonus_ipc::Subscriber<Heartbeat>,
    ) -> anyhow::Result<Vec<(&'static str, String)>> {
        let mut found = Vec::new();
        if let Some(h) = driver.latest()? {
            let before = self.driver.unwrap_or_default();
            let was = before.flags & Heartbeat::FLAG_ESTOPPED != 0;
            let is = h.flags & Heartbeat::FLAG_ESTOPPED != 0;
            let estopped_now = is && !was;
            if estopped_now {
                found.push(("estop", "the driver latched its output off".to_string()));
            } else if was && !is {
                found.push(("estop_released", "the driver was re-enabled".to_string()));
            }
            // An e-stop counts as a fault too; it has its own event.
            if h.faults > before.faults && !estopped_now {
                found.push(("fault", format!("driver: {} fault(s) so far", h.faults)));
            }
            self.driver = Some(h);
        }
        if let Some(h) = controller.latest()? {
            let before = self.controller.unwrap_or_default();
            let was = before.flags & Heartbeat::FLAG_FALLBACK != 0;
            let is = h.flags & Heartbeat::FLAG_FALLBACK != 0;
            if h.faults > before.faults || (is && !was) {
                found.push((
                    "fallback",
                    "controller: no fresh behaviour reference; the safe behaviour renders"
                        .to_string(),
                ));
            } else if was && !is {
                found.push((
                    "fallback_end",
                    "controller: the behaviour is back".to_string(),
                ));
            }
            self.controller = Some(h);
        }
        Ok(found)
    }
}

struct Recording {
    out: Mcap,
    period_s: f64,
    joints: usize,
    state: Seq,
    command: Seq,
    reference: Seq,
    event_seq: u64,
}

impl Recording {
    /// Writes one value the reader read.
    fn write(&mut self, m: Read) -> anyhow::Result<()> {
        let (j, period_s) = (self.joints, self.period_s);
        let at = |cycle: u64| cycle as f64 * period_s;
        let (seq, time_s, published_ns, record) = match m {
            Read::State(s) => {
                self.state.see(s.seq);
                let r = Record::State(StateRecord::of(&s, j, period_s));
                (s.seq, at(s.seq), s.publish_mono_ns, r)
            }
            Read::Command(c) => {
                self.command.see(c.seq);
                let r = Record::Command(CommandRecord::of(&c, j, period_s));
                (c.seq, at(c.state_seq), c.publish_mono_ns, r)
            }
            Read::Reference(r) => {
                self.reference.see(r.seq);
                let rec = Record::Reference(ReferenceRecord::of(&r, j, period_s));
                (r.seq, at(r.state_seq), r.publish_mono_ns, rec)
            }
            Read::HostEvent(e) => {
                self.event_seq += 1;
                let r = Record::Event(EventRecord::of_host(&e, self.event_seq, period_s));
                (self.event_seq, at(e.cycle), monotonic_ns(), r)
            }
            Read::Incident {
                kind,
                detail,
                time_s,
            } => {
                self.event_seq += 1;
                let r = EventRecord::of_incident(kind, &detail, self.event_seq, time_s);
                (self.event_seq, time_s, monotonic_ns(), Record::Event(r))
            }
        };
        self.out.put(seq, time_s, published_ns, &record)
    }

    fn finish(self, opts: &Options) -> anyhow::Result<RecorderReport> {
        let channels = [
            ("/state", &self.state),
            ("/command", &self.command),
            ("/reference", &self.reference),
        ];
        let mut report = RecorderReport {
            role: "recorder".into(),
            pid: std::process::id(),
            path: opts.out.display().to_string(),
            realtime: Some(tonus_realtime::outside_loop()),
            ..RecorderReport::default()
        };
        let mut m = BTreeMap::new();
        for (name, s) in channels {
            report.messages.insert(name.into(), s.count);
            report.gaps.insert(name.into(), s.gaps);
            report.restarts.insert(name.into(), s.restarts);
            m.insert(format!("{name} messages"), s.count.to_string());
            m.insert(format!("{name} gaps"), s.gaps.to_string());
        }
        report.messages.insert("/events".into(), self.event_seq);
        self.out.finish(m)?;
        report.bytes = std::fs::metadata(&opts.out).map_or(0, |m| m.len());
        report.cpu_s = tonus_ipc::clock::process_cpu_s();
        Ok(report)
    }
}
