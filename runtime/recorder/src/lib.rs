//! The recorder role: one per trainer, it writes the trainer's topics and
//! events into an MCAP file that Foxglove, PlotJuggler or the `mcap` readers
//! open as they are.
//!
//! - Channels `/state`, `/command`, `/reference` (JSON, with a JSON Schema
//!   each), one message per loop cycle, read through buffered subscribers
//!   ([`tonus_ipc::RECORD_DEPTH`] deep) so that none is lost; `/events`:
//!   the behaviour host's events (started, swap asked, took over, swap failed,
//!   fault) and what the heartbeats tell (controller fallback, driver fault,
//!   e-stop).
//! - Log time is device time (cycle × period), publish time the monotonic
//!   clock of the publisher; the MCAP sequence is the topic's own sequence
//!   number (low 32 bits), and each message carries the full one as `seq`.
//! - Metadata: the identities the supervisor hands over (session, profile,
//!   trainer) and, at the end, every plugin that ran (name, version, file
//!   hash) and what was written.
//!
//! The recorder publishes a heartbeat whose `last_state_seq` is the newest
//! state it wrote; in lockstep the driver waits for it, so a recording is
//! whole however fast the loop runs.

use anyhow::Context;
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, RECORD_DEPTH, signals, topics};
use tonus_messages::{
    BehaviourRef, DeviceState, Heartbeat, HostEvent, HostEventKind, MotorCommand, Role, hex,
    read_str,
};

/// What to record and where.
#[derive(Debug, Clone)]
pub struct Options {
    /// The MCAP file to write (replaced if it exists).
    pub out: PathBuf,
    /// Loop period, ns (for the log time of each cycle).
    pub period_ns: u64,
    /// Joints recorded per message.
    pub joints: usize,
    /// Metadata records written at the start: (record name, key-values).
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
}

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
}

const STATE_SCHEMA: &str = r#"{"title":"tonus DeviceState","type":"object","properties":{
"seq":{"type":"integer","description":"loop cycle"},
"time_s":{"type":"number","description":"device time"},
"driver_state":{"type":"integer","description":"0 disabled, 1 enabling, 2 active, 3 fault latched, 4 stopping"},
"position_rad":{"type":"array","items":{"type":"number"}},
"velocity_rad_s":{"type":"array","items":{"type":"number"}},
"acceleration_rad_s2":{"type":"array","items":{"type":"number"}},
"motor_position_rad":{"type":"array","items":{"type":"number"}},
"motor_velocity_rad_s":{"type":"array","items":{"type":"number"}},
"spring_torque_nm":{"type":"array","items":{"type":"number"}},
"interaction_torque_nm":{"type":"array","items":{"type":"number"}},
"applied_effort":{"type":"array","items":{"type":"number"}}}}"#;

const COMMAND_SCHEMA: &str = r#"{"title":"tonus MotorCommand","type":"object","properties":{
"seq":{"type":"integer","description":"controller cycle"},
"state_seq":{"type":"integer","description":"the state it was computed from"},
"ref_seq":{"type":"integer","description":"the behaviour reference it used"},
"time_s":{"type":"number","description":"device time of that state"},
"fallback":{"type":"boolean","description":"the safe behaviour was rendered"},
"mode":{"type":"array","items":{"type":"integer"}},
"effort":{"type":"array","items":{"type":"number"}},
"desired_torque_nm":{"type":"array","items":{"type":"number"}},
"estimated_torque_nm":{"type":"array","items":{"type":"number"}}}}"#;

const REFERENCE_SCHEMA: &str = r#"{"title":"tonus BehaviourRef","type":"object","properties":{
"seq":{"type":"integer","description":"behaviour step"},
"state_seq":{"type":"integer","description":"the state it was computed from"},
"time_s":{"type":"number","description":"device time of that state"},
"behaviour_instance":{"type":"integer"},
"torque_nm":{"type":"array","items":{"type":"number"},"description":"torque on the person"},
"stiffness_nm_per_rad":{"type":"array","items":{"type":"number"}},
"damping_nms_per_rad":{"type":"array","items":{"type":"number"}}}}"#;

const EVENT_SCHEMA: &str = r#"{"title":"tonus event","type":"object","properties":{
"seq":{"type":"integer"},
"time_s":{"type":"number","description":"device time"},
"kind":{"type":"string","enum":["started","swap_asked","took_over","swap_failed","fault","fallback","fallback_end","estop","estop_released"]},
"source":{"type":"string","description":"the role that reported it"},
"behaviour":{"type":"string"},
"version":{"type":"string"},
"library_sha256":{"type":"string","description":"SHA-256 of the plugin file, hex"},
"instance":{"type":"integer"},
"cycle":{"type":"integer"},
"detail":{"type":"string"}}}"#;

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

struct Channels {
    state: u16,
    command: u16,
    reference: u16,
    events: u16,
}

/// Records until stopped (SIGTERM or SIGINT), then finishes the file.
pub fn run(ns: &Namespace, opts: &Options) -> anyhow::Result<RecorderReport> {
    let node = ns.node("recorder")?;
    let state_sub = ns.buffered_subscriber::<DeviceState>(&node, topics::STATE, RECORD_DEPTH)?;
    let command_sub =
        ns.buffered_subscriber::<MotorCommand>(&node, topics::COMMAND, RECORD_DEPTH)?;
    let reference_sub =
        ns.buffered_subscriber::<BehaviourRef>(&node, topics::REFERENCE, RECORD_DEPTH)?;
    let events_sub =
        ns.buffered_subscriber::<HostEvent>(&node, topics::EVENTS_BEHAVIOUR_HOST, RECORD_DEPTH)?;
    let driver_hb = ns.subscriber::<Heartbeat>(&node, topics::HEARTBEAT_DRIVER)?;
    let controller_hb = ns.subscriber::<Heartbeat>(&node, topics::HEARTBEAT_CONTROLLER)?;
    let hb_pub = ns.publisher::<Heartbeat>(&node, topics::HEARTBEAT_RECORDER)?;

    let file = File::create(&opts.out)
        .with_context(|| format!("cannot create the recording {}", opts.out.display()))?;
    let mut out = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .profile("tonus")
        .library(format!("tonus {}", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))?;
    let channel = |w: &mut Writer<BufWriter<File>>, topic: &str, name: &str, schema: &str| {
        let id = w.add_schema(name, "jsonschema", schema.as_bytes())?;
        w.add_channel(id, topic, "json", &BTreeMap::new())
    };
    let ch = Channels {
        state: channel(&mut out, "/state", "tonus.DeviceState", STATE_SCHEMA)?,
        command: channel(&mut out, "/command", "tonus.MotorCommand", COMMAND_SCHEMA)?,
        reference: channel(
            &mut out,
            "/reference",
            "tonus.BehaviourRef",
            REFERENCE_SCHEMA,
        )?,
        events: channel(&mut out, "/events", "tonus.Event", EVENT_SCHEMA)?,
    };
    for (name, map) in &opts.metadata {
        out.write_metadata(&Metadata {
            name: name.clone(),
            metadata: map.clone(),
        })?;
    }

    let mut rec = Recording {
        out,
        ch,
        period_s: opts.period_ns as f64 * 1e-9,
        joints: opts.joints,
        state: Seq::default(),
        command: Seq::default(),
        reference: Seq::default(),
        event_seq: 0,
        now_s: 0.0,
        plugins: BTreeMap::new(),
        buf: Vec::with_capacity(2048),
    };
    let mut hb = Heartbeat {
        role: Role::Recorder as u32,
        pid: std::process::id(),
        flags: Heartbeat::FLAG_READY,
        ..Heartbeat::default()
    };
    let mut watch = Watch::default();
    let mut last_hb = Instant::now() - Duration::from_secs(1);
    loop {
        let stopping = signals::stop_requested();
        let n = rec.drain(&state_sub, &command_sub, &reference_sub, &events_sub)?;
        for (kind, detail) in watch.look(&driver_hb, &controller_hb)? {
            rec.event(kind, "heartbeat", None, &detail)?;
        }
        if n > 0 || last_hb.elapsed() >= Duration::from_millis(100) {
            hb.seq += 1;
            hb.cycles = rec.state.count;
            hb.last_state_seq = rec.state.last.unwrap_or(0);
            hb.missed_deadlines = rec.state.gaps + rec.command.gaps + rec.reference.gaps;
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
    rec.finish(opts)
}

/// Edges of the heartbeats' flags and counters, as events.
#[derive(Default)]
struct Watch {
    driver: Option<Heartbeat>,
    controller: Option<Heartbeat>,
}

impl Watch {
    fn look(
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
    out: Writer<BufWriter<File>>,
    ch: Channels,
    period_s: f64,
    joints: usize,
    state: Seq,
    command: Seq,
    reference: Seq,
    event_seq: u64,
    now_s: f64,
    /// name → (version, file hash) of every plugin that ran.
    plugins: BTreeMap<String, (String, [u8; 32])>,
    buf: Vec<u8>,
}

impl Recording {
    /// Writes `v` as one message of `channel`.
    fn put(
        &mut self,
        channel: u16,
        seq: u64,
        time_s: f64,
        published_ns: u64,
        v: &serde_json::Value,
    ) -> anyhow::Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, v)?;
        self.out.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: seq as u32,
                log_time: (time_s.max(0.0) * 1e9).round() as u64,
                publish_time: published_ns,
            },
            &self.buf,
        )?;
        Ok(())
    }

    fn drain(
        &mut self,
        state: &tonus_ipc::Subscriber<DeviceState>,
        command: &tonus_ipc::Subscriber<MotorCommand>,
        reference: &tonus_ipc::Subscriber<BehaviourRef>,
        events: &tonus_ipc::Subscriber<HostEvent>,
    ) -> anyhow::Result<usize> {
        let j = self.joints;
        let mut n = 0;
        let mut failed = None;
        // States first: the commands and references that follow refer to them.
        n += state.drain(|s| {
            let time_s = s.seq as f64 * self.period_s;
            self.now_s = time_s;
            self.state.see(s.seq);
            let v = json!({
                "seq": s.seq,
                "time_s": time_s,
                "driver_state": s.driver_state,
                "position_rad": &s.position_rad[..j],
                "velocity_rad_s": &s.velocity_rad_s[..j],
                "acceleration_rad_s2": &s.acceleration_rad_s2[..j],
                "motor_position_rad": &s.motor_position_rad[..j],
                "motor_velocity_rad_s": &s.motor_velocity_rad_s[..j],
                "spring_torque_nm": &s.spring_torque_nm[..j],
                "interaction_torque_nm": &s.interaction_torque_nm[..j],
                "applied_effort": &s.applied_effort[..j],
            });
            let r = self.put(self.ch.state, s.seq, time_s, s.publish_mono_ns, &v);
            failed = failed.take().or(r.err());
        })?;
        n += command.drain(|c| {
            let time_s = c.state_seq as f64 * self.period_s;
            self.command.see(c.seq);
            let v = json!({
                "seq": c.seq,
                "state_seq": c.state_seq,
                "ref_seq": c.ref_seq,
                "time_s": time_s,
                "fallback": c.flags & MotorCommand::FLAG_FALLBACK != 0,
                "mode": &c.mode[..j],
                "effort": &c.effort[..j],
                "desired_torque_nm": &c.desired_torque_nm[..j],
                "estimated_torque_nm": &c.estimated_torque_nm[..j],
            });
            let r = self.put(self.ch.command, c.seq, time_s, c.publish_mono_ns, &v);
            failed = failed.take().or(r.err());
        })?;
        n += reference.drain(|r| {
            let time_s = r.state_seq as f64 * self.period_s;
            self.reference.see(r.seq);
            let v = json!({
                "seq": r.seq,
                "state_seq": r.state_seq,
                "time_s": time_s,
                "behaviour_instance": r.behaviour_instance,
                "torque_nm": &r.torque_nm[..j],
                "stiffness_nm_per_rad": &r.stiffness_nm_per_rad[..j],
                "damping_nms_per_rad": &r.damping_nms_per_rad[..j],
            });
            let res = self.put(self.ch.reference, r.seq, time_s, r.publish_mono_ns, &v);
            failed = failed.take().or(res.err());
        })?;
        let mut host_events = Vec::new();
        n += events.drain(|e| host_events.push(*e))?;
        if let Some(e) = failed {
            return Err(e);
        }
        for e in host_events {
            let kind = HostEventKind::from_u32(e.kind).map_or("unknown", HostEventKind::name);
            let detail = read_str(&e.detail);
            self.event(kind, "behaviour-host", Some(&e), &detail)?;
        }
        Ok(n)
    }

    fn event(
        &mut self,
        kind: &str,
        source: &str,
        host: Option<&HostEvent>,
        detail: &str,
    ) -> anyhow::Result<()> {
        self.event_seq += 1;
        let mut v = json!({
            "seq": self.event_seq,
            "time_s": self.now_s,
            "kind": kind,
            "source": source,
            "detail": detail,
        });
        if let Some(e) = host {
            let behaviour = read_str(&e.behaviour);
            let version = read_str(&e.version);
            if matches!(
                HostEventKind::from_u32(e.kind),
                Some(HostEventKind::Started | HostEventKind::TookOver)
            ) {
                self.plugins
                    .insert(behaviour.clone(), (version.clone(), e.library_sha256));
            }
            v["behaviour"] = json!(behaviour);
            v["version"] = json!(version);
            v["library_sha256"] = json!(hex(&e.library_sha256));
            v["instance"] = json!(e.instance);
            v["cycle"] = json!(e.cycle);
            v["time_s"] = json!(e.cycle as f64 * self.period_s);
        }
        let time_s = v["time_s"].as_f64().unwrap_or(self.now_s);
        self.put(self.ch.events, self.event_seq, time_s, monotonic_ns(), &v)
    }

    fn finish(mut self, opts: &Options) -> anyhow::Result<RecorderReport> {
        for (name, (version, hash)) in &self.plugins {
            let mut m = BTreeMap::new();
            m.insert("name".to_string(), name.clone());
            m.insert("version".to_string(), version.clone());
            m.insert("file_sha256".to_string(), hex(hash));
            self.out.write_metadata(&Metadata {
                name: format!("plugin:{name}"),
                metadata: m,
            })?;
        }
        let channels = [
            ("/state", &self.state),
            ("/command", &self.command),
            ("/reference", &self.reference),
        ];
        let mut report = RecorderReport {
            role: "recorder".into(),
            pid: std::process::id(),
            path: opts.out.display().to_string(),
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
        self.out.write_metadata(&Metadata {
            name: "recording".into(),
            metadata: m,
        })?;
        self.out.finish()?;
        drop(self.out);
        report.bytes = std::fs::metadata(&opts.out).map_or(0, |m| m.len());
        report.cpu_s = tonus_ipc::clock::process_cpu_s();
        Ok(report)
    }
}
