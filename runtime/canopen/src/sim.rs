//! A simulated CiA 402 node: `canopen-rs`'s node (object dictionary, SDO
//! server, NMT, PDOs configured by the master's SDO writes) with the drive
//! profile's state machine ([`crate::cia402`]) over it. A device's simulated
//! drive attaches its plant: it asks [`SimNode::demand`] what the stage
//! applies, and reports its encoders with [`SimNode::report`].
//!
//! Objects: 0x1000 device type, 0x1001 error register, 0x1017 heartbeat
//! time, 0x1018 identity, the PDO parameters of RPDO1-2 and TPDO1-2, 0x6040
//! controlword, 0x6041 statusword, 0x6060/0x6061 modes of operation (and
//! display), 0x6064 position actual value, 0x6071 target torque, 0x6076
//! rated torque, EPOS2's 0x2030 current and 0x2062 position set-points, and
//! an auxiliary encoder's counter where the drive has one.
//!
//! A controlword written by SDO acts at once; one in an RPDO acts at the
//! next SYNC (synchronous RPDOs). A quick stop brakes for one period, then
//! the stage is off (quick-stop option 2).

use crate::cia301;
use crate::cia402::{Command, State};
use crate::master::{
    CONTROLWORD, EPOS2_CURRENT_SETTING, EPOS2_POSITION_SETTING, HEARTBEAT_TIME, MODES_OF_OPERATION,
    POSITION_ACTUAL, STATUSWORD, TARGET_TORQUE,
};
use canopen_rs::node::Node;
use canopen_rs::{Address, Entry, NodeId, ObjectDictionary, Value};
use tonus_can::Frame;

/// Room for the dictionary's objects.
const OBJECTS: usize = 80;

/// What the stage applies this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Demand {
    /// The stage off (the motor free, or its gearbox holding it).
    Off,
    /// Position mode: the target, counts of the position sensor.
    Position(i32),
    /// Current mode: mA.
    Current(i16),
    /// Cyclic synchronous torque: per mille of the rated torque.
    Torque(i16),
}

/// What a frame did.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Nothing to do (not this node's, or taken silently).
    None,
    /// An answer to send.
    Reply(Frame),
    /// A SYNC: step the plant, then send [`SimNode::tpdos`].
    Sync,
}

/// Who the node is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Identity {
    /// Its node id.
    pub node: u8,
    /// 0x1000: the profile (402) in the low 16 bits.
    pub device_type: u32,
    /// 0x1018.1.
    pub vendor: u32,
    /// 0x1018.2.
    pub product: u32,
    /// The auxiliary encoder's object, if the drive reads one.
    pub aux: Option<(u16, u8)>,
}

/// The node (see the module).
pub struct SimNode {
    node: Node<OBJECTS>,
    id: Identity,
    state: State,
    last_controlword: u16,
    /// Transitions taken, by number, in order (for tests and the log).
    pub transitions: Vec<u8>,
}

fn od(id: &Identity) -> Result<ObjectDictionary<OBJECTS>, canopen_rs::Error> {
    let mut od = ObjectDictionary::<OBJECTS>::new();
    let mut put = |i: u16, s: u8, e: Entry| od.insert(Address::new(i, s), e);
    put(
        0x1000,
        0,
        Entry::constant(Value::Unsigned32(id.device_type)),
    )?;
    put(0x1001, 0, Entry::ro(Value::Unsigned8(0)))?;
    put(0x1003, 0, Entry::ro(Value::Unsigned8(0)))?;
    put(0x1003, 1, Entry::ro(Value::Unsigned32(0)))?;
    put(HEARTBEAT_TIME, 0, Entry::rw(Value::Unsigned16(0)))?;
    put(0x1018, 0, Entry::constant(Value::Unsigned8(4)))?;
    put(0x1018, 1, Entry::constant(Value::Unsigned32(id.vendor)))?;
    put(0x1018, 2, Entry::constant(Value::Unsigned32(id.product)))?;
    put(0x1018, 3, Entry::constant(Value::Unsigned32(0)))?;
    put(0x1018, 4, Entry::constant(Value::Unsigned32(0)))?;
    for n in 0..2u16 {
        let node = u32::from(id.node);
        for (comm, map, base) in [(0x1400, 0x1600, 0x200), (0x1800, 0x1A00, 0x180)] {
            let cob = 0x8000_0000 | (base + 0x100 * u32::from(n) + node);
            put(comm + n, 1, Entry::rw(Value::Unsigned32(cob)))?;
            put(comm + n, 2, Entry::rw(Value::Unsigned8(0xFF)))?;
            put(map + n, 0, Entry::rw(Value::Unsigned8(0)))?;
            for s in 1..=4 {
                put(map + n, s, Entry::rw(Value::Unsigned32(0)))?;
            }
        }
    }
    put(CONTROLWORD, 0, Entry::rw(Value::Unsigned16(0)))?;
    put(STATUSWORD, 0, Entry::ro(Value::Unsigned16(0)))?;
    put(MODES_OF_OPERATION, 0, Entry::rw(Value::Integer8(0)))?;
    put(0x6061, 0, Entry::ro(Value::Integer8(0)))?;
    put(POSITION_ACTUAL, 0, Entry::ro(Value::Integer32(0)))?;
    put(TARGET_TORQUE, 0, Entry::rw(Value::Integer16(0)))?;
    put(0x6076, 0, Entry::rw(Value::Unsigned32(1000)))?;
    put(EPOS2_CURRENT_SETTING, 0, Entry::rw(Value::Integer16(0)))?;
    put(EPOS2_POSITION_SETTING, 0, Entry::rw(Value::Integer32(0)))?;
    if let Some((i, s)) = id.aux {
        put(i, s, Entry::ro(Value::Integer32(0)))?;
    }
    Ok(od)
}

impl SimNode {
    /// The node, booted (pre-operational, switch on disabled); the boot-up
    /// frame to announce it is [`SimNode::boot`]'s.
    pub fn new(id: Identity) -> Result<Self, String> {
        let node_id =
            NodeId::new(id.node).map_err(|_| format!("node id {} (1 to 127)", id.node))?;
        let dictionary = od(&id).map_err(|e| format!("the node's dictionary: {e:?}"))?;
        let mut s = Self {
            node: Node::new(node_id, dictionary),
            id,
            state: State::NotReadyToSwitchOn,
            last_controlword: 0,
            transitions: Vec::new(),
        };
        s.node.boot();
        s.settle();
        Ok(s)
    }

    /// The boot-up frame.
    pub fn boot(&self) -> Frame {
        cia301::heartbeat(self.id.node, cia301::NmtState::BootUp)
    }

    /// The heartbeat for its NMT state.
    pub fn heartbeat(&self) -> Frame {
        let f = self.node.heartbeat();
        Frame::new(u32::from(f.cob_id), f.data())
    }

    /// The heartbeat period the master asked for (0x1017), ms; 0: none.
    pub fn heartbeat_ms(&self) -> u16 {
        match self.node.od().read(Address::new(HEARTBEAT_TIME, 0)) {
            Ok(Value::Unsigned16(ms)) => ms,
            _ => 0,
        }
    }

    /// The state machine's state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Whether NMT has it operational.
    pub fn operational(&self) -> bool {
        self.node.state() == canopen_rs::NmtState::Operational
    }

    /// Takes one frame off the bus.
    pub fn on_frame(&mut self, frame: &Frame) -> Event {
        if frame.is_error() || frame.id & tonus_can::EFF_FLAG != 0 {
            return Event::None;
        }
        let id = frame.raw_id();
        if id == cia301::SYNC_ID {
            if self.operational() {
                self.apply_controlword();
            }
            self.settle();
            return Event::Sync;
        }
        let reply = self.node.on_frame(id as u16, frame.bytes());
        if let Some(addr) = self.node.take_written_object() {
            if (0x1400..=0x1BFF).contains(&addr.index) {
                self.node.configure_pdos_from_od();
            }
            if addr.index == CONTROLWORD {
                self.apply_controlword();
            }
        }
        match reply {
            Some(f) => Event::Reply(Frame::new(u32::from(f.cob_id), f.data())),
            None => Event::None,
        }
    }

    fn read_i(&self, index: u16) -> i64 {
        match self.node.od().read(Address::new(index, 0)) {
            Ok(Value::Unsigned16(v)) => i64::from(v),
            Ok(Value::Integer8(v)) => i64::from(v),
            Ok(Value::Integer16(v)) => i64::from(v),
            Ok(Value::Integer32(v)) => i64::from(v),
            _ => 0,
        }
    }

    fn apply_controlword(&mut self) {
        let word = self.read_i(CONTROLWORD) as u16;
        if let Some(c) = Command::from_controlword(word, self.last_controlword)
            && let Some((next, n)) = self.state.next(c)
        {
            self.state = next;
            self.transitions.push(n);
        }
        self.last_controlword = word;
        self.publish_status();
    }

    /// Transitions the drive makes by itself (1, 12, 14).
    fn settle(&mut self) {
        if let Some((next, n)) = self.state.settle() {
            self.state = next;
            self.transitions.push(n);
        }
        self.publish_status();
    }

    fn publish_status(&mut self) {
        let mode = self.read_i(MODES_OF_OPERATION) as i8;
        let od = self.node.od_mut();
        // Bit 9: remote (the controlword is obeyed).
        let _ = od.set(
            Address::new(STATUSWORD, 0),
            Value::Unsigned16(self.state.statusword() | 0x0200),
        );
        let _ = od.set(Address::new(0x6061, 0), Value::Integer8(mode));
    }

    /// What the stage applies: the mode's set-point while energised.
    pub fn demand(&self) -> Demand {
        if self.state != State::OperationEnabled {
            return Demand::Off;
        }
        match self.read_i(MODES_OF_OPERATION) {
            -1 => Demand::Position(self.read_i(EPOS2_POSITION_SETTING) as i32),
            -3 => Demand::Current(self.read_i(EPOS2_CURRENT_SETTING) as i16),
            0x0A => Demand::Torque(self.read_i(TARGET_TORQUE) as i16),
            _ => Demand::Off,
        }
    }

    /// The encoders now: the position sensor and the auxiliary one, counts.
    pub fn report(&mut self, position_counts: i32, aux_counts: i32) {
        let aux = self.id.aux;
        let od = self.node.od_mut();
        let _ = od.set(
            Address::new(POSITION_ACTUAL, 0),
            Value::Integer32(position_counts),
        );
        if let Some((i, s)) = aux {
            let _ = od.set(Address::new(i, s), Value::Integer32(aux_counts));
        }
    }

    /// The synchronous TPDOs to send after a SYNC (none unless operational).
    pub fn tpdos(&self) -> Vec<Frame> {
        self.node
            .sync_tpdos()
            .iter()
            .map(|f| Frame::new(u32::from(f.cob_id), f.data()))
            .collect()
    }

    /// A fault: its EMCY (code, and the error register's generic bit and
    /// `register`), the stage through fault reaction to fault.
    pub fn emergency(&mut self, code: u16, register: u8) -> Frame {
        let (next, n) = self.state.fault();
        self.state = next;
        self.transitions.push(n);
        self.settle();
        let f = self
            .node
            .raise_emergency(code, canopen_rs::ErrorRegister(register), [0; 5]);
        Frame::new(u32::from(f.cob_id), f.data())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::master::Cia402Drive;
    use crate::master::tests::epos2;
    use std::collections::VecDeque;
    use tonus_can::drive::{Drive, Setpoint, Taken};
    use tonus_can::{Bus, BusError};

    /// A wire between the master and one simulated node, answered at once.
    struct Wire {
        node: SimNode,
        to_master: VecDeque<Frame>,
        log: Vec<Frame>,
        position: i32,
    }

    impl Bus for Wire {
        fn name(&self) -> &str {
            "test"
        }
        fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
            self.log.push(*frame);
            match self.node.on_frame(frame) {
                Event::Reply(f) => self.to_master.push_back(f),
                Event::Sync => {
                    if let Demand::Position(p) = self.node.demand() {
                        self.position = p;
                    }
                    self.node.report(self.position, -self.position);
                    self.to_master.extend(self.node.tpdos());
                }
                Event::None => {}
            }
            Ok(())
        }
        fn recv(&mut self, _: u64) -> Result<Option<Frame>, BusError> {
            Ok(self.to_master.pop_front())
        }
    }

    fn pump(d: &mut Cia402Drive, w: &mut Wire) -> Vec<Taken> {
        let mut out = Vec::new();
        while let Some(f) = w.to_master.pop_front() {
            out.push(d.take(&f, w));
        }
        out
    }

    fn wire(node: u8) -> Wire {
        let node = SimNode::new(Identity {
            node,
            device_type: 0x0002_0192,
            vendor: 0x0000_00FB,
            product: 0x2,
            aux: Some((0x2020, 0)),
        })
        .unwrap();
        Wire {
            node,
            to_master: VecDeque::new(),
            log: Vec::new(),
            position: 0,
        }
    }

    /// The master brings the node up through the standard's transitions 2
    /// and 4 (one word: switch on and enable), configures its PDOs by SDO,
    /// and then every period's RPDO and SYNC move it.
    #[test]
    fn the_master_brings_a_simulated_node_up_and_drives_it() {
        let mut w = wire(3);
        let mut d = Cia402Drive::new(epos2(3)).unwrap();
        d.begin(&mut w).unwrap();
        for _ in 0..100 {
            pump(&mut d, &mut w);
            if d.ready() {
                break;
            }
        }
        assert!(d.ready(), "{}", d.waiting_for("test", 0.0));
        assert_eq!(w.node.state(), State::OperationEnabled);
        assert_eq!(w.node.transitions, [1, 2, 4]);
        assert_eq!(w.node.heartbeat_ms(), 100);
        assert!(w.node.operational());
        // A position set-point: 90 degrees is a quarter of 20000 counts.
        d.send(&mut w, Setpoint::Position(core::f64::consts::FRAC_PI_2))
            .unwrap();
        let taken = pump(&mut d, &mut w);
        assert_eq!(taken.last(), Some(&Taken::Feedback), "{taken:?}");
        assert_eq!(w.position, 5000);
        let fb = d.feedback().unwrap();
        assert!((fb.position_rad - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((fb.aux_position_rad.unwrap() + core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // The RPDO: controlword 0x000F, then 5000 = 0x1388 little-endian.
        let rpdo = w.log[w.log.len() - 2];
        assert_eq!(rpdo.to_string(), "203#0F0088130000");
        assert_eq!(w.log.last().unwrap().to_string(), "080#");
        // Off: disable voltage (transition 9), the position held.
        d.send(&mut w, Setpoint::Off).unwrap();
        pump(&mut d, &mut w);
        assert_eq!(w.node.state(), State::SwitchOnDisabled);
        assert_eq!(w.node.transitions.last(), Some(&9));
        // On again: shutdown (2), then enable (4), one period each.
        d.send(&mut w, Setpoint::Position(0.0)).unwrap();
        pump(&mut d, &mut w);
        d.send(&mut w, Setpoint::Position(0.0)).unwrap();
        pump(&mut d, &mut w);
        assert_eq!(w.node.state(), State::OperationEnabled);
        // A quick stop: controlword 0x0002 (transition 11); the simulated
        // drive brakes at once and disables itself (12, option code 2).
        d.send(&mut w, Setpoint::QuickStop).unwrap();
        pump(&mut d, &mut w);
        assert_eq!(w.log[w.log.len() - 2].bytes()[..2], [0x02, 0]);
        assert_eq!(w.node.transitions[w.node.transitions.len() - 2..], [11, 12]);
        assert_eq!(w.node.state(), State::SwitchOnDisabled);
        // A quick stop of a drive that is not enabled: disable voltage.
        d.send(&mut w, Setpoint::QuickStop).unwrap();
        pump(&mut d, &mut w);
        assert_eq!(w.log[w.log.len() - 2].bytes()[..2], [0, 0]);
        for _ in 0..2 {
            d.send(&mut w, Setpoint::Position(0.0)).unwrap();
            pump(&mut d, &mut w);
        }
        assert_eq!(w.node.state(), State::OperationEnabled);
        // The way out: disable voltage, then SYNC.
        d.stop(&mut w);
        assert_eq!(w.log[w.log.len() - 2].bytes()[..2], [0, 0]);
        assert_eq!(w.node.state(), State::SwitchOnDisabled);
    }

    #[test]
    fn an_emergency_is_a_fault_in_the_drives_words() {
        let mut w = wire(3);
        let mut d = Cia402Drive::new(epos2(3)).unwrap();
        d.begin(&mut w).unwrap();
        for _ in 0..100 {
            pump(&mut d, &mut w);
        }
        assert!(d.ready(), "{}", d.waiting_for("test", 0.0));
        let e = w.node.emergency(0x2310, 0x02);
        assert_eq!(w.node.state(), State::Fault);
        assert_eq!(w.node.transitions[w.node.transitions.len() - 2..], [13, 14]);
        assert_eq!(
            d.take(&e, &mut w),
            Taken::Fault("EMCY 0x2310 (continuous over-current), error register 0x03".into())
        );
    }

    #[test]
    fn a_wrong_node_id_is_told_with_the_nodes_heard() {
        let mut w = wire(5);
        let hb = w.node.boot();
        let mut d = Cia402Drive::new(epos2(3)).unwrap();
        d.begin(&mut w).unwrap();
        assert_eq!(d.take(&hb, &mut w), Taken::Other);
        pump(&mut d, &mut w);
        assert!(!d.ready());
        let why = d.waiting_for("sim:x", 0.5);
        assert!(
            why.starts_with("no CANopen node 3 answers on sim:x (no SDO answer to reading 1000.00"),
            "{why}"
        );
        assert!(why.contains("heard instead: node 5"), "{why}");
    }
}
