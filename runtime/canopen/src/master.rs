//! A CiA 402 drive on CANopen behind `tonus-can`'s drive interface.
//!
//! **Start** (every step by SDO, one answer before the next, so a lockstep
//! simulated node is deterministic): NMT pre-operational; read the device
//! type (0x1000) and the identity's vendor (0x1018.1), which shows the node
//! is there; write its heartbeat producer time (0x1017), its mode of
//! operation (0x6060), its RPDO and TPDOs (mapping by SDO, transmission
//! type 1: synchronous); NMT start; then the state machine by controlword
//! (0x6040) until the statusword (0x6041) says operation enabled; then one
//! SYNC, whose TPDOs are the first feedback.
//!
//! **Each period**: one RPDO (controlword and set-point), then SYNC; the
//! node applies the RPDO at the SYNC and answers with its TPDOs, which
//! complete the feedback. A set-point while the drive is not enabled sends
//! the controlword that walks it there ([`cia402::toward`]); `Off` sends
//! disable voltage.
//!
//! **Faults**: an EMCY from the node, a statusword in fault, a heartbeat
//! not heard for its consumer time, an SDO abort at start; each in the
//! drive's words. **Every way out**: an RPDO with disable voltage, then
//! SYNC.

use crate::cia301::{self, Emergency, Mapped, Nmt, Pdo};
use crate::cia402::{self, Command, State};
use canopen_rs::{Address, DataType, NodeId, SdoClient, SdoEvent, Value};
use core::f64::consts::TAU;
use std::collections::{BTreeSet, VecDeque};
use tonus_can::drive::{Drive, Feedback, Setpoint, Taken};
use tonus_can::{Bus, BusError, Frame};

/// Controlword.
pub const CONTROLWORD: u16 = 0x6040;
/// Statusword.
pub const STATUSWORD: u16 = 0x6041;
/// Modes of operation.
pub const MODES_OF_OPERATION: u16 = 0x6060;
/// Position actual value, the position sensor's counts.
pub const POSITION_ACTUAL: u16 = 0x6064;
/// Target torque, per mille of the rated torque (0x6076).
pub const TARGET_TORQUE: u16 = 0x6071;
/// Producer heartbeat time, ms.
pub const HEARTBEAT_TIME: u16 = 0x1017;
/// EPOS2: the position mode's set-point, the position sensor's counts.
pub const EPOS2_POSITION_SETTING: u16 = 0x2062;
/// EPOS2: the current mode's set-point, mA.
pub const EPOS2_CURRENT_SETTING: u16 = 0x2030;

/// How the drive is commanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// EPOS2's position mode (0x6060 = -1, set-point 0x2062 in counts).
    Epos2Position,
    /// EPOS2's current mode (0x6060 = -3, set-point 0x2030 in mA).
    Epos2Current,
    /// CiA 402 cyclic synchronous torque (0x6060 = 0x0A, target torque
    /// 0x6071 in per mille of the rated torque), as an EPOS4 or Elmo takes it.
    CyclicTorque,
}

impl Mode {
    /// Its name in a profile.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Epos2Position => "epos2-position",
            Mode::Epos2Current => "epos2-current",
            Mode::CyclicTorque => "cst",
        }
    }

    /// From a profile's name.
    pub fn parse(name: &str) -> Option<Self> {
        [Mode::Epos2Position, Mode::Epos2Current, Mode::CyclicTorque]
            .into_iter()
            .find(|m| m.name() == name)
    }

    /// The value of 0x6060.
    pub fn code(self) -> i8 {
        match self {
            Mode::Epos2Position => -1,
            Mode::Epos2Current => -3,
            Mode::CyclicTorque => 0x0A,
        }
    }

    /// The object the RPDO carries the set-point in.
    pub fn setpoint_object(self) -> Mapped {
        match self {
            Mode::Epos2Position => obj(EPOS2_POSITION_SETTING, 32, true),
            Mode::Epos2Current => obj(EPOS2_CURRENT_SETTING, 16, true),
            Mode::CyclicTorque => obj(TARGET_TORQUE, 16, true),
        }
    }
}

fn obj(index: u16, bits: u8, signed: bool) -> Mapped {
    Mapped {
        index,
        sub: 0,
        bits,
        signed,
    }
}

/// A CANopen drive's settings, from its profile.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveConfig {
    /// What it is, for messages (`EPOS2`).
    pub model: String,
    /// Its node id, 1-127.
    pub node: u8,
    /// How it is commanded.
    pub mode: Mode,
    /// Counts of its position sensor per turn of that sensor's shaft.
    pub counts_per_rev: f64,
    /// A second encoder the drive reads (index, sub-index, counts per turn).
    pub aux_encoder: Option<(u16, u8, f64)>,
    /// The largest current the set-point may ask, A (current mode).
    pub current_limit_a: f64,
    /// The rated torque (0x6076) target torque is a fraction of, N·m.
    pub rated_torque_nm: f64,
    /// The node's heartbeat producer time, ms (written to 0x1017).
    pub heartbeat_ms: u16,
    /// Periods without its heartbeat that latch a fault.
    pub heartbeat_timeout_periods: u64,
}

impl DriveConfig {
    /// The RPDO: controlword and the mode's set-point.
    pub fn rpdo(&self) -> Pdo {
        Pdo {
            number: 1,
            transmit: false,
            objects: vec![obj(CONTROLWORD, 16, false), self.mode.setpoint_object()],
        }
    }

    /// The TPDOs: statusword and position actual value; the auxiliary
    /// encoder in a second when there is one (six and four bytes).
    pub fn tpdos(&self) -> Vec<Pdo> {
        let mut t = vec![Pdo {
            number: 1,
            transmit: true,
            objects: vec![obj(STATUSWORD, 16, false), obj(POSITION_ACTUAL, 32, true)],
        }];
        if let Some((index, sub, _)) = self.aux_encoder {
            t.push(Pdo {
                number: 2,
                transmit: true,
                objects: vec![Mapped {
                    index,
                    sub,
                    bits: 32,
                    signed: true,
                }],
            });
        }
        t
    }
}

/// One step of the start.
#[derive(Debug, Clone)]
enum Step {
    Nmt(Nmt),
    Read(u16, u8, DataType),
    Write(u16, u8, Value),
    /// Write the controlword, then read the statusword until `State`.
    Walk(State),
    /// One SYNC; its TPDOs end the start.
    FirstSync,
}

/// A CiA 402 drive (see the module).
pub struct Cia402Drive {
    cfg: DriveConfig,
    sdo: SdoClient,
    steps: VecDeque<Step>,
    /// What the step in flight is, for messages.
    doing: String,
    rpdo: Pdo,
    tpdos: Vec<Pdo>,
    /// TPDOs in since the last SYNC, a bit each.
    got: u8,
    state: Option<State>,
    statusword: u16,
    position_counts: Option<i64>,
    aux_counts: Option<i64>,
    feedback: Option<Feedback>,
    /// The last set-point sent, in the drive's units (held while off).
    held: i64,
    /// Up: configured, enabled, first feedback in.
    up: bool,
    /// The walk's last request was a controlword (its statusword next).
    walk_wrote: bool,
    vendor: Option<u32>,
    periods_since_heartbeat: u64,
    /// Nodes heard that are not this one (for a wrong node id).
    others: BTreeSet<u8>,
}

impl Cia402Drive {
    /// The drive of `cfg` (not started: [`Drive::begin`]).
    pub fn new(cfg: DriveConfig) -> Result<Self, String> {
        let node = NodeId::new(cfg.node)
            .map_err(|_| format!("a CANopen node id is 1 to 127 (got {})", cfg.node))?;
        let (rpdo, tpdos) = (cfg.rpdo(), cfg.tpdos());
        let mut steps = VecDeque::from([
            Step::Nmt(Nmt::PreOperational),
            Step::Read(0x1000, 0, DataType::Unsigned32),
            Step::Read(0x1018, 1, DataType::Unsigned32),
            Step::Write(HEARTBEAT_TIME, 0, Value::Unsigned16(cfg.heartbeat_ms)),
            Step::Write(MODES_OF_OPERATION, 0, Value::Integer8(cfg.mode.code())),
        ]);
        for p in std::iter::once(&rpdo).chain(&tpdos) {
            for (i, s, v) in p.configuration(cfg.node) {
                steps.push_back(Step::Write(i, s, v));
            }
        }
        steps.extend([
            Step::Nmt(Nmt::Start),
            Step::Walk(State::OperationEnabled),
            Step::FirstSync,
        ]);
        Ok(Self {
            sdo: SdoClient::new(node),
            steps,
            doing: String::new(),
            rpdo,
            tpdos,
            got: 0,
            state: None,
            statusword: 0,
            position_counts: None,
            aux_counts: None,
            feedback: None,
            held: 0,
            up: false,
            walk_wrote: false,
            vendor: None,
            periods_since_heartbeat: 0,
            others: BTreeSet::new(),
            cfg,
        })
    }

    /// Runs start steps until one waits for an answer.
    fn advance(&mut self, bus: &mut dyn Bus) -> Result<(), BusError> {
        while let Some(step) = self.steps.front().cloned() {
            match step {
                Step::Nmt(c) => {
                    bus.send(&cia301::nmt(c, self.cfg.node))?;
                    self.steps.pop_front();
                }
                Step::Read(i, s, t) => {
                    self.doing = format!("reading {i:04X}.{s:02X}");
                    let p = self.sdo.read(Address::new(i, s), t);
                    return bus.send(&cia301::sdo_request(self.cfg.node, &p));
                }
                Step::Write(i, s, v) => {
                    self.doing = format!("writing {i:04X}.{s:02X} = {v:?}");
                    let p = self.sdo.write(Address::new(i, s), v);
                    return bus.send(&cia301::sdo_request(self.cfg.node, &p));
                }
                Step::Walk(want) => {
                    let now = self.state;
                    if now == Some(want) {
                        self.steps.pop_front();
                        continue;
                    }
                    let command = now.and_then(|n| cia402::toward(n, want));
                    let p = match command {
                        // A command, then the statusword it led to.
                        Some(c) if !self.walk_wrote => {
                            self.doing = format!("commanding {c:?} (in {now:?})");
                            self.walk_wrote = true;
                            self.sdo.write(
                                Address::new(CONTROLWORD, 0),
                                Value::Unsigned16(c.controlword()),
                            )
                        }
                        _ => {
                            self.doing = format!("reading the statusword (in {now:?})");
                            self.walk_wrote = false;
                            self.sdo
                                .read(Address::new(STATUSWORD, 0), DataType::Unsigned16)
                        }
                    };
                    return bus.send(&cia301::sdo_request(self.cfg.node, &p));
                }
                Step::FirstSync => {
                    self.doing = "waiting for the first TPDOs".into();
                    self.got = 0;
                    return bus.send(&cia301::sync());
                }
            }
        }
        Ok(())
    }

    /// An SDO answer during the start.
    fn on_sdo(&mut self, frame: &Frame, bus: &mut dyn Bus) -> Taken {
        let mut payload = [0u8; 8];
        payload[..frame.bytes().len()].copy_from_slice(frame.bytes());
        let step = self.steps.front().cloned();
        match self.sdo.on_response(&payload) {
            SdoEvent::Send(p) => {
                let _ = bus.send(&cia301::sdo_request(self.cfg.node, &p));
                return Taken::Own;
            }
            SdoEvent::Aborted(code) => {
                return Taken::Fault(format!(
                    "node {} refused {}: SDO abort code {code:#010x} ({})",
                    self.cfg.node,
                    self.doing,
                    abort_text(code)
                ));
            }
            SdoEvent::Complete(value) => match (step, value) {
                (Some(Step::Read(0x1018, 1, _)), Some(Value::Unsigned32(v))) => {
                    self.vendor = Some(v);
                    self.steps.pop_front();
                }
                (Some(Step::Read(..) | Step::Write(..)), _) => {
                    self.steps.pop_front();
                }
                // The walk's statusword read (its controlword write answers
                // with no value).
                (Some(Step::Walk(_)), Some(Value::Unsigned16(w))) => self.set_statusword(w),
                _ => {}
            },
        }
        if let Err(e) = self.advance(bus) {
            return Taken::Fault(e.to_string());
        }
        Taken::Own
    }

    fn set_statusword(&mut self, w: u16) {
        self.statusword = w;
        self.state = State::from_statusword(w);
    }

    fn on_tpdo(&mut self, i: usize, frame: &Frame) -> Taken {
        let Some(v) = self.tpdos[i].unpack(frame) else {
            return Taken::Own;
        };
        if i == 0 {
            self.set_statusword(v[0] as u16);
            self.position_counts = Some(v[1]);
        } else {
            self.aux_counts = Some(v[0]);
        }
        self.got |= 1 << i;
        if self.got.count_ones() as usize != self.tpdos.len() {
            return Taken::Own;
        }
        let per = TAU / self.cfg.counts_per_rev;
        self.feedback = Some(Feedback {
            position_rad: self.position_counts.unwrap_or(0) as f64 * per,
            aux_position_rad: self
                .cfg
                .aux_encoder
                .zip(self.aux_counts)
                .map(|((_, _, cpr), c)| c as f64 * TAU / cpr),
            ..Feedback::default()
        });
        if !self.up {
            self.held = self.position_counts.unwrap_or(0);
            self.up = true;
            self.steps.clear();
        }
        if self.state == Some(State::Fault) || self.state == Some(State::FaultReactionActive) {
            return Taken::Fault(format!(
                "node {} is in fault (statusword {:#06x})",
                self.cfg.node, self.statusword
            ));
        }
        Taken::Feedback
    }

    fn rpdo_frame(&self, controlword: u16, value: i64) -> Frame {
        self.rpdo
            .pack(self.cfg.node, &[i64::from(controlword), value])
    }
}

/// An SDO abort code in words (CiA 301 §7.2.4.3.17), the common ones.
pub fn abort_text(code: u32) -> &'static str {
    match code {
        0x0503_0000 => "toggle bit not alternated",
        0x0504_0000 => "SDO protocol timed out",
        0x0601_0000 => "unsupported access to an object",
        0x0601_0001 => "attempt to read a write-only object",
        0x0601_0002 => "attempt to write a read-only object",
        0x0602_0000 => "object does not exist in the object dictionary",
        0x0604_0041 => "object cannot be mapped to the PDO",
        0x0604_0042 => "the mapped objects exceed the PDO length",
        0x0607_0010 => "data type does not match",
        0x0609_0011 => "sub-index does not exist",
        0x0609_0030 => "value range of parameter exceeded",
        0x0800_0000 => "general error",
        0x0800_0020 => "data cannot be transferred or stored",
        0x0800_0022 => "data cannot be transferred because of the device state",
        _ => "see the drive's manual",
    }
}

impl Drive for Cia402Drive {
    fn describe(&self) -> String {
        format!("{} node {}", self.cfg.model, self.cfg.node)
    }

    fn begin(&mut self, bus: &mut dyn Bus) -> Result<(), BusError> {
        self.advance(bus)
    }

    fn ready(&self) -> bool {
        self.up
    }

    fn waiting_for(&self, bus: &str, within_s: f64) -> String {
        let node = self.cfg.node;
        let heard = if self.others.is_empty() {
            "no other node was heard either".to_string()
        } else {
            let ids: Vec<String> = self.others.iter().map(u8::to_string).collect();
            format!("heard instead: node {}", ids.join(", node "))
        };
        if self.vendor.is_none() {
            format!(
                "no CANopen node {node} answers on {bus} (no SDO answer to {} within {within_s} s; \
                 {heard}): is the {} powered, on this bus, at node id {node}? \
                 (`tonus can probe --bus {bus}` lists the nodes that answer)",
                self.doing, self.cfg.model
            )
        } else {
            format!(
                "{} node {node} on {bus} stopped answering while {} (within {within_s} s)",
                self.cfg.model, self.doing
            )
        }
    }

    fn send(&mut self, bus: &mut dyn Bus, setpoint: Setpoint) -> Result<(), BusError> {
        let per = self.cfg.counts_per_rev / TAU;
        let (value, on) = match (self.cfg.mode, setpoint) {
            (Mode::Epos2Position, Setpoint::Position(rad)) => ((rad * per).round() as i64, true),
            (Mode::Epos2Current, Setpoint::Current(a)) => {
                let a = a.clamp(-self.cfg.current_limit_a, self.cfg.current_limit_a);
                ((a * 1000.0).round() as i64, true)
            }
            (Mode::CyclicTorque, Setpoint::Torque(nm)) => {
                let pm = (nm / self.cfg.rated_torque_nm * 1000.0).round();
                (pm.clamp(-32768.0, 32767.0) as i64, true)
            }
            // Off, or what this mode cannot do: disabled.
            _ => (
                if self.cfg.mode == Mode::Epos2Position {
                    self.held
                } else {
                    0
                },
                false,
            ),
        };
        let word = match (on, self.state) {
            (true, Some(State::OperationEnabled)) => Command::EnableOperation.controlword(),
            (true, Some(s)) => cia402::toward(s, State::OperationEnabled)
                .map_or(Command::EnableOperation.controlword(), Command::controlword),
            (true, None) => Command::Shutdown.controlword(),
            // Transition 11, from where the drive stops on its own.
            (false, Some(State::OperationEnabled | State::QuickStopActive))
                if setpoint == Setpoint::QuickStop =>
            {
                Command::QuickStop.controlword()
            }
            (false, _) => Command::DisableVoltage.controlword(),
        };
        if on {
            self.held = value;
        }
        self.got = 0;
        self.periods_since_heartbeat += 1;
        bus.send(&self.rpdo_frame(word, value))?;
        bus.send(&cia301::sync())
    }

    fn take(&mut self, frame: &Frame, bus: &mut dyn Bus) -> Taken {
        let id = frame.raw_id();
        let node = self.cfg.node;
        if frame.id & tonus_can::EFF_FLAG != 0 {
            return Taken::Other;
        }
        if let Some((n, state)) = cia301::heartbeat_of(frame) {
            if n != node {
                self.others.insert(n);
                return Taken::Other;
            }
            self.periods_since_heartbeat = 0;
            if self.up && state != cia301::NmtState::Operational {
                return Taken::Fault(format!(
                    "node {node} left operational (its heartbeat says {state:?})"
                ));
            }
            return Taken::Own;
        }
        if let Some(e) = Emergency::decode(frame).filter(|e| e.node == node) {
            if e.code == 0 {
                return Taken::Own;
            }
            return Taken::Fault(e.describe());
        }
        if id == cia301::sdo_tx_id(node) {
            if self.up {
                return Taken::Own;
            }
            return self.on_sdo(frame, bus);
        }
        if let Some(i) = self.tpdos.iter().position(|p| p.id(node) == id) {
            if !self.up && !matches!(self.steps.front(), Some(Step::FirstSync)) {
                return Taken::Own;
            }
            return self.on_tpdo(i, frame);
        }
        if (0x581..=0x5FF).contains(&id) || (0x701..=0x77F).contains(&id) {
            self.others.insert((id & 0x7F) as u8);
        }
        Taken::Other
    }

    fn feedback(&self) -> Option<Feedback> {
        self.feedback
    }

    fn check(&mut self) -> Option<String> {
        let limit = self.cfg.heartbeat_timeout_periods;
        (self.up && self.periods_since_heartbeat > limit).then(|| {
            format!(
                "no heartbeat from node {} for {} periods (its producer time is {} ms; \
                 the consumer's limit {limit} periods): the drive or its wire is lost",
                self.cfg.node, self.periods_since_heartbeat, self.cfg.heartbeat_ms
            )
        })
    }

    /// Disable voltage, applied at the SYNC after it.
    fn stop(&mut self, bus: &mut dyn Bus) {
        let frame = self.rpdo_frame(Command::DisableVoltage.controlword(), self.held);
        let _ = bus.send(&frame);
        let _ = bus.send(&cia301::sync());
    }
}

/// Reads object `index`.`sub` of `node` by SDO, waiting up to `within_ns`
/// for each answer (`tonus can probe`; not for a loop). Ok(None): no
/// answer; Err: the node refused.
pub fn sdo_read(
    bus: &mut dyn Bus,
    node: u8,
    index: u16,
    sub: u8,
    kind: DataType,
    within_ns: u64,
) -> Result<Option<Value>, String> {
    let id = NodeId::new(node).map_err(|_| format!("node id {node} (1 to 127)"))?;
    let mut sdo = SdoClient::new(id);
    let mut p = sdo.read(Address::new(index, sub), kind);
    loop {
        bus.send(&cia301::sdo_request(node, &p))
            .map_err(|e| e.to_string())?;
        let deadline = tonus_ipc::clock::monotonic_ns() + within_ns;
        let answer = loop {
            match bus.recv(deadline).map_err(|e| e.to_string())? {
                None => return Ok(None),
                Some(f) if f.raw_id() == cia301::sdo_tx_id(node) && f.len == 8 => break f,
                Some(_) => {}
            }
        };
        match sdo.on_response(&answer.data) {
            SdoEvent::Send(next) => p = next,
            SdoEvent::Complete(v) => return Ok(v),
            SdoEvent::Aborted(code) => {
                return Err(format!("SDO abort {code:#010x} ({})", abort_text(code)));
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The pendulum's EPOS2 at `node`, for the tests of this crate.
    pub(crate) fn epos2(node: u8) -> DriveConfig {
        DriveConfig {
            model: "EPOS2".into(),
            node,
            mode: Mode::Epos2Position,
            counts_per_rev: 20000.0,
            aux_encoder: Some((0x2020, 0, 20000.0)),
            current_limit_a: 2.63,
            rated_torque_nm: 1.0,
            heartbeat_ms: 100,
            heartbeat_timeout_periods: 300,
        }
    }

    #[test]
    fn the_epos2_pdos_fit_their_frames() {
        let c = epos2(1);
        assert_eq!(c.rpdo().bytes(), 6);
        let t = c.tpdos();
        assert_eq!((t.len(), t[0].bytes(), t[1].bytes()), (2, 6, 4));
        assert_eq!(t[1].id(1), 0x281);
        assert_eq!(Mode::parse("cst"), Some(Mode::CyclicTorque));
        assert_eq!(Mode::CyclicTorque.code(), 0x0A);
        assert_eq!(Mode::Epos2Position.code() as u8, 0xFF);
    }
}
