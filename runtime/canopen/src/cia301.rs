//! The CiA 301 services a master uses, on `tonus-can`'s frames: NMT, SYNC,
//! heartbeat, EMCY, PDOs by their mapping, and SDO (whose transfers
//! `canopen-rs`'s client runs).
//!
//! Identifiers (the pre-defined connection set): NMT 0x000, SYNC 0x080,
//! EMCY 0x080 + node, TPDO1-4 0x180/0x280/0x380/0x480 + node, RPDO1-4
//! 0x200/0x300/0x400/0x500 + node, SDO 0x580 + node (server to client) and
//! 0x600 + node (client to server), heartbeat 0x700 + node. Multi-byte
//! values are little-endian.
//!
//! ```
//! use tonus_canopen::cia301::{Nmt, nmt, sync};
//! assert_eq!(nmt(Nmt::Start, 3).to_string(), "000#0103");
//! assert_eq!(sync().to_string(), "080#");
//! ```

use tonus_can::Frame;

/// NMT's identifier.
pub const NMT_ID: u32 = 0x000;
/// SYNC's identifier.
pub const SYNC_ID: u32 = 0x080;

/// Node ids are 1 to 127.
pub fn valid_node(node: u8) -> bool {
    (1..=127).contains(&node)
}

/// EMCY of `node`.
pub fn emcy_id(node: u8) -> u32 {
    0x080 + u32::from(node)
}

/// TPDO `n` (1-4) of `node`: what the node sends.
pub fn tpdo_id(n: u8, node: u8) -> u32 {
    0x080 + 0x100 * u32::from(n) + u32::from(node)
}

/// RPDO `n` (1-4) of `node`: what the node receives.
pub fn rpdo_id(n: u8, node: u8) -> u32 {
    0x100 + 0x100 * u32::from(n) + u32::from(node)
}

/// SDO from `node` (its answers).
pub fn sdo_tx_id(node: u8) -> u32 {
    0x580 + u32::from(node)
}

/// SDO to `node` (requests).
pub fn sdo_rx_id(node: u8) -> u32 {
    0x600 + u32::from(node)
}

/// Heartbeat (and boot-up) of `node`.
pub fn heartbeat_id(node: u8) -> u32 {
    0x700 + u32::from(node)
}

/// An NMT command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Nmt {
    /// To operational (PDOs flow).
    Start = 0x01,
    /// To stopped.
    Stop = 0x02,
    /// To pre-operational (SDO only).
    PreOperational = 0x80,
    /// Reset the application.
    ResetNode = 0x81,
    /// Reset communication.
    ResetCommunication = 0x82,
}

/// The NMT frame commanding `node` (0: every node).
pub fn nmt(command: Nmt, node: u8) -> Frame {
    Frame::new(NMT_ID, &[command as u8, node])
}

/// A SYNC without a counter.
pub fn sync() -> Frame {
    Frame::new(SYNC_ID, &[])
}

/// A node's NMT state, as its heartbeat reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    /// Boot-up (sent once).
    BootUp,
    /// Stopped.
    Stopped,
    /// Operational.
    Operational,
    /// Pre-operational.
    PreOperational,
}

impl NmtState {
    /// From the heartbeat's byte (bit 7, the guarding toggle, ignored).
    pub fn from_byte(b: u8) -> Option<Self> {
        Some(match b & 0x7F {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return None,
        })
    }

    /// The heartbeat's byte.
    pub fn byte(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }
}

/// A heartbeat frame: its node and state.
pub fn heartbeat_of(frame: &Frame) -> Option<(u8, NmtState)> {
    let id = frame.raw_id();
    if frame.is_error() || frame.id & tonus_can::EFF_FLAG != 0 || !(0x701..=0x77F).contains(&id) {
        return None;
    }
    let state = NmtState::from_byte(*frame.bytes().first()?)?;
    Some(((id - 0x700) as u8, state))
}

/// The heartbeat `node` sends in `state`.
pub fn heartbeat(node: u8, state: NmtState) -> Frame {
    Frame::new(heartbeat_id(node), &[state.byte()])
}

/// An emergency message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emergency {
    /// The node that sent it.
    pub node: u8,
    /// The error code (CiA 301 and the device profile's; 0: error reset).
    pub code: u16,
    /// The error register (0x1001) when it was sent.
    pub register: u8,
    /// Five manufacturer-specific bytes.
    pub vendor: [u8; 5],
}

impl Emergency {
    /// Reads an EMCY frame (0x081-0x0FF, eight bytes).
    pub fn decode(frame: &Frame) -> Option<Self> {
        let id = frame.raw_id();
        if frame.is_error() || frame.id & tonus_can::EFF_FLAG != 0 || !(0x081..=0x0FF).contains(&id)
        {
            return None;
        }
        let m = canopen_rs::EmergencyMessage::decode(frame.bytes()).ok()?;
        Some(Self {
            node: (id - 0x080) as u8,
            code: m.error_code,
            register: m.error_register.0,
            vendor: m.vendor_specific,
        })
    }

    /// The frame that carries it.
    pub fn encode(&self) -> Frame {
        let m = canopen_rs::EmergencyMessage::new(
            self.code,
            canopen_rs::ErrorRegister(self.register),
            self.vendor,
        );
        Frame::new(emcy_id(self.node), &m.encode())
    }

    /// In words: `EMCY 0x2310 (continuous over-current), error register 0x03`.
    pub fn describe(&self) -> String {
        format!(
            "EMCY {:#06x} ({}), error register {:#04x}",
            self.code,
            error_text(self.code),
            self.register
        )
    }
}

/// An emergency error code in words: the codes of CiA 301 and of the
/// drive profile CiA 402 (IEC 61800-7-201's annex) that drives report,
/// else the code's class.
pub fn error_text(code: u16) -> &'static str {
    match code {
        0x0000 => "error reset or no error",
        0x1000 => "generic error",
        0x2310 => "continuous over-current",
        0x2320 => "short circuit at the outputs",
        0x3210 => "DC link over-voltage",
        0x3220 => "DC link under-voltage",
        0x4210 => "excess temperature of the device",
        0x4310 => "excess temperature of the drive",
        0x5113 => "internal supply voltage too low",
        0x6100 => "internal software error",
        0x7121 => "motor blocked",
        0x7300 => "sensor error",
        0x7320 => "position sensor error",
        0x8110 => "CAN overrun, messages lost",
        0x8120 => "CAN in error passive mode",
        0x8130 => "life guard or heartbeat error",
        0x8140 => "recovered from bus-off",
        0x8210 => "PDO not processed: length error",
        0x8250 => "RPDO timeout",
        0x8611 => "following error",
        0xFF00..=0xFFFF => "manufacturer-specific error",
        _ => match code & 0xF000 {
            0x2000 => "current error",
            0x3000 => "voltage error",
            0x4000 => "temperature error",
            0x5000 => "device hardware error",
            0x6000 => "device software error",
            0x7000 => "additional modules error",
            0x8000 => "monitoring error",
            0x9000 => "external error",
            _ => "unknown error",
        },
    }
}

/// One object mapped into a PDO: index, sub-index, bits (8, 16 or 32).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mapped {
    /// The object's index.
    pub index: u16,
    /// Its sub-index.
    pub sub: u8,
    /// Its width, bits: 8, 16 or 32.
    pub bits: u8,
    /// Whether it is signed (for decoding).
    pub signed: bool,
}

impl Mapped {
    /// The mapping entry's value, `0xIIIISSLL` (CiA 301 §7.4.8.3).
    pub fn entry(&self) -> u32 {
        (u32::from(self.index) << 16) | (u32::from(self.sub) << 8) | u32::from(self.bits)
    }
}

/// A PDO's layout: its number (1-4), direction and mapped objects.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pdo {
    /// 1-4.
    pub number: u8,
    /// The node sends it (a TPDO), or receives it (an RPDO).
    pub transmit: bool,
    /// The objects, in frame order.
    pub objects: Vec<Mapped>,
}

impl Pdo {
    /// Its bytes on the wire.
    pub fn bytes(&self) -> usize {
        self.objects.iter().map(|m| usize::from(m.bits / 8)).sum()
    }

    /// Its identifier for `node`.
    pub fn id(&self, node: u8) -> u32 {
        if self.transmit {
            tpdo_id(self.number, node)
        } else {
            rpdo_id(self.number, node)
        }
    }

    /// The frame carrying `values` (one per object, truncated to its width).
    pub fn pack(&self, node: u8, values: &[i64]) -> Frame {
        let mut data = [0u8; 8];
        let mut at = 0;
        for (m, v) in self.objects.iter().zip(values) {
            let n = usize::from(m.bits / 8);
            data[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
            at += n;
        }
        Frame::new(self.id(node), &data[..at])
    }

    /// The values of a frame of this PDO, one per object in order (None:
    /// too short); no allocation, for the loop.
    pub fn unpack(&self, frame: &Frame) -> Option<[i64; 8]> {
        let d = frame.bytes();
        if d.len() < self.bytes() {
            return None;
        }
        let mut at = 0;
        let mut out = [0i64; 8];
        for (m, v) in self.objects.iter().zip(out.iter_mut()) {
            let n = usize::from(m.bits / 8);
            let mut raw = [0u8; 8];
            raw[..n].copy_from_slice(&d[at..at + n]);
            let u = u64::from_le_bytes(raw);
            let shift = 64 - 8 * n as u32;
            *v = if m.signed {
                ((u << shift) as i64) >> shift
            } else {
                u as i64
            };
            at += n;
        }
        Some(out)
    }

    /// The SDO writes that configure it on `node` (CiA 301 §7.4.8): the
    /// PDO off (bit 31 of its COB-ID), synchronous (transmission type 1:
    /// every SYNC), its mapping, then on.
    pub fn configuration(&self, node: u8) -> Vec<(u16, u8, canopen_rs::Value)> {
        use canopen_rs::Value;
        let n = u16::from(self.number - 1);
        let (comm, map) = if self.transmit {
            (0x1800 + n, 0x1A00 + n)
        } else {
            (0x1400 + n, 0x1600 + n)
        };
        let cob = self.id(node);
        let mut w = vec![
            (comm, 1, Value::Unsigned32(cob | 0x8000_0000)),
            (comm, 2, Value::Unsigned8(1)),
            (map, 0, Value::Unsigned8(0)),
        ];
        for (i, m) in self.objects.iter().enumerate() {
            w.push((map, i as u8 + 1, Value::Unsigned32(m.entry())));
        }
        w.push((map, 0, Value::Unsigned8(self.objects.len() as u8)));
        w.push((comm, 1, Value::Unsigned32(cob)));
        w
    }
}

/// An SDO request frame to `node`.
pub fn sdo_request(node: u8, payload: &[u8; 8]) -> Frame {
    Frame::new(sdo_rx_id(node), payload)
}

/// What `tonus can dump` prints after a CANopen frame (the PDOs decoded by
/// `pdos`, the layouts it knows, for `node`s): NMT, SYNC, EMCY, SDO,
/// heartbeat. None: not CANopen's.
pub fn describe(frame: &Frame, pdos: &[(u8, Pdo)]) -> Option<String> {
    if frame.is_error() || frame.id & tonus_can::EFF_FLAG != 0 {
        return None;
    }
    let id = frame.raw_id();
    let d = frame.bytes();
    if id == NMT_ID && d.len() == 2 {
        let what = match d[0] {
            0x01 => "start",
            0x02 => "stop",
            0x80 => "enter pre-operational",
            0x81 => "reset node",
            0x82 => "reset communication",
            _ => return None,
        };
        let to = if d[1] == 0 {
            "every node".to_string()
        } else {
            format!("node {}", d[1])
        };
        return Some(format!("NMT {what}, {to}"));
    }
    if id == SYNC_ID {
        return Some(match d.first() {
            Some(c) => format!("SYNC, counter {c}"),
            None => "SYNC".into(),
        });
    }
    if let Some(e) = Emergency::decode(frame) {
        return Some(format!("node {}: {}", e.node, e.describe()));
    }
    if let Some((node, state)) = heartbeat_of(frame) {
        return Some(format!("node {node} heartbeat: {state:?}"));
    }
    for (node, p) in pdos {
        if id == p.id(*node)
            && let Some(v) = p.unpack(frame)
        {
            let fields: Vec<String> = p
                .objects
                .iter()
                .zip(v)
                .map(|(m, v)| format!("{:04X}.{:02X} = {v}", m.index, m.sub))
                .collect();
            return Some(format!(
                "node {node} {}PDO{}: {}",
                if p.transmit { "T" } else { "R" },
                p.number,
                fields.join(", ")
            ));
        }
    }
    if let Some((kind, n)) = [
        (0x180, "TPDO1"),
        (0x200, "RPDO1"),
        (0x280, "TPDO2"),
        (0x300, "RPDO2"),
        (0x380, "TPDO3"),
        (0x400, "RPDO3"),
        (0x480, "TPDO4"),
        (0x500, "RPDO4"),
    ]
    .iter()
    .find(|(base, _)| (base + 1..=base + 0x7F).contains(&id))
    .map(|(base, n)| (n, id - base))
    {
        return Some(format!("node {n} {kind} (mapping not seen)"));
    }
    if (0x581..=0x5FF).contains(&id) || (0x601..=0x67F).contains(&id) {
        let node = (id & 0x7F) as u8;
        let dir = if id >= 0x600 {
            "request to"
        } else {
            "answer from"
        };
        if d.len() == 8 {
            let index = u16::from_le_bytes([d[1], d[2]]);
            let what = match d[0] >> 5 {
                1 if id >= 0x600 => "write",
                2 if id >= 0x600 => "read",
                3 if id < 0x600 => "written",
                2 if id < 0x600 => "value",
                4 => "abort",
                _ => "segment",
            };
            return Some(format!(
                "SDO {dir} node {node}: {what} {index:04X}.{:02X}",
                d[3]
            ));
        }
        return Some(format!("SDO {dir} node {node}"));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames worked out by hand from CiA 301's layouts.
    #[test]
    fn nmt_sync_heartbeat_and_emcy_by_hand() {
        // NMT: [command specifier, node]; start node 5 = 000#0105, reset
        // communication of every node = 000#8200.
        assert_eq!(nmt(Nmt::Start, 5).to_string(), "000#0105");
        assert_eq!(nmt(Nmt::ResetCommunication, 0).to_string(), "000#8200");
        assert_eq!(nmt(Nmt::PreOperational, 127).to_string(), "000#807F");
        // Heartbeat of node 1, operational: 701#05; pre-operational 0x7F.
        assert_eq!(heartbeat(1, NmtState::Operational).to_string(), "701#05");
        let f = Frame::parse("77F#7F").unwrap();
        assert_eq!(heartbeat_of(&f), Some((127, NmtState::PreOperational)));
        assert_eq!(
            heartbeat_of(&Frame::parse("703#00").unwrap()),
            Some((3, NmtState::BootUp))
        );
        assert_eq!(heartbeat_of(&Frame::parse("703#33").unwrap()), None);
        assert_eq!(heartbeat_of(&Frame::parse("700#05").unwrap()), None);
        // EMCY of node 2: over-current 0x2310 little-endian (10 23),
        // register 0x03 (generic + current), five vendor bytes.
        let e = Emergency::decode(&Frame::parse("082#1023030000000000").unwrap()).unwrap();
        assert_eq!((e.node, e.code, e.register), (2, 0x2310, 0x03));
        assert_eq!(
            e.describe(),
            "EMCY 0x2310 (continuous over-current), error register 0x03"
        );
        assert_eq!(e.encode().to_string(), "082#1023030000000000");
        // 0x080 is SYNC, not an EMCY; an EMCY has eight bytes.
        assert_eq!(Emergency::decode(&sync()), None);
        assert_eq!(Emergency::decode(&Frame::parse("082#1023").unwrap()), None);
        assert_eq!(error_text(0x8130), "life guard or heartbeat error");
        assert_eq!(error_text(0xFF12), "manufacturer-specific error");
        assert_eq!(error_text(0x2399), "current error");
    }

    #[test]
    fn identifiers_of_the_predefined_connection_set() {
        assert_eq!(
            [tpdo_id(1, 1), tpdo_id(2, 1), tpdo_id(4, 127)],
            [0x181, 0x281, 0x4FF]
        );
        assert_eq!([rpdo_id(1, 1), rpdo_id(3, 10)], [0x201, 0x40A]);
        assert_eq!(
            [sdo_tx_id(3), sdo_rx_id(3), heartbeat_id(3), emcy_id(3)],
            [0x583, 0x603, 0x703, 0x083]
        );
        assert!(valid_node(1) && valid_node(127) && !valid_node(0) && !valid_node(128));
    }

    /// An RPDO of controlword (0x6040, u16) and a position set-point
    /// (0x2062, i32): 0x000F and -2 are 0F 00 FE FF FF FF.
    #[test]
    fn pdos_pack_and_unpack_little_endian() {
        let rpdo = Pdo {
            number: 1,
            transmit: false,
            objects: vec![
                Mapped {
                    index: 0x6040,
                    sub: 0,
                    bits: 16,
                    signed: false,
                },
                Mapped {
                    index: 0x2062,
                    sub: 0,
                    bits: 32,
                    signed: true,
                },
            ],
        };
        let f = rpdo.pack(1, &[0x000F, -2]);
        assert_eq!(f.to_string(), "201#0F00FEFFFFFF");
        assert_eq!(rpdo.unpack(&f).unwrap()[..2], [0x000F, -2]);
        assert_eq!(rpdo.bytes(), 6);
        // The mapping entries: 0x60400010 and 0x20620020.
        assert_eq!(rpdo.objects[0].entry(), 0x6040_0010);
        assert_eq!(rpdo.objects[1].entry(), 0x2062_0020);
        // Its configuration: COB-ID off, type 1, entries, count, COB-ID on.
        let c = rpdo.configuration(1);
        assert_eq!(c.len(), 7);
        assert_eq!(
            c[0],
            (0x1400, 1, canopen_rs::Value::Unsigned32(0x8000_0201))
        );
        assert_eq!(
            c[3],
            (0x1600, 1, canopen_rs::Value::Unsigned32(0x6040_0010))
        );
        assert_eq!(
            c[6],
            (0x1400, 1, canopen_rs::Value::Unsigned32(0x0000_0201))
        );
        let tpdo = Pdo {
            number: 2,
            transmit: true,
            objects: vec![Mapped {
                index: 0x6064,
                sub: 0,
                bits: 32,
                signed: true,
            }],
        };
        assert_eq!(tpdo.configuration(5)[0].0, 0x1801);
        assert_eq!(
            describe(&tpdo.pack(5, &[-1]), &[(5, tpdo.clone())]).unwrap(),
            "node 5 TPDO2: 6064.00 = -1"
        );
        assert_eq!(tpdo.unpack(&Frame::parse("285#FF").unwrap()), None);
    }

    #[test]
    fn dump_names_every_service() {
        let d = |t: &str| describe(&Frame::parse(t).unwrap(), &[]);
        assert_eq!(d("000#0103").unwrap(), "NMT start, node 3");
        assert_eq!(d("080#").unwrap(), "SYNC");
        assert_eq!(d("701#05").unwrap(), "node 1 heartbeat: Operational");
        // SDO expedited write of 0x6060.00 = 0xFF (1 byte: 0x2F).
        assert_eq!(
            d("601#2F606000FF000000").unwrap(),
            "SDO request to node 1: write 6060.00"
        );
        assert_eq!(
            d("581#6060600000000000").unwrap(),
            "SDO answer from node 1: written 6060.00"
        );
        assert!(d("081#1023030000000000").unwrap().contains("over-current"));
        assert_eq!(d("123#00"), None);
        assert_eq!(d("181#0000").unwrap(), "node 1 TPDO1 (mapping not seen)");
    }

    /// The dump learns a PDO's mapping from the master's SDO writes (here
    /// 0x1A00.1 = 0x60410010 and 0x1A00.2 = 0x60640020, then the count 2),
    /// and decodes the PDOs after them, the statusword in CiA 402's words.
    #[test]
    fn the_dump_decodes_pdos_by_the_mapping_it_saw_written() {
        let mut d = Dumper::default();
        let mut see = |t: &str| d.describe(&Frame::parse(t).unwrap());
        see("601#23001A0000000000");
        see("601#2F001A0000000000");
        see("601#23001A0110004160");
        see("601#23001A0220006460");
        see("601#2F001A0002000000");
        // Statusword 0x0237 (operation enabled), position -2.
        assert_eq!(
            see("181#3702FEFFFFFF").unwrap(),
            "node 1 TPDO1: 6041.00 = 567, 6064.00 = -2 (statusword 0x0237: Some(OperationEnabled))"
        );
    }
}

/// What `tonus can dump` knows of a CANopen bus: the PDO layouts it learns
/// from the master's SDO writes (the mapping objects 0x1600-0x1603 and
/// 0x1A00-0x1A03, each node's), so that the PDOs that follow are decoded by
/// their mapping.
#[derive(Debug, Default)]
pub struct Dumper {
    /// Per node and PDO (transmit, number): the mapping entries written.
    maps: std::collections::BTreeMap<(u8, bool, u8), Vec<u32>>,
}

impl Dumper {
    /// Describes `frame` (None: not CANopen's), learning from SDO writes.
    pub fn describe(&mut self, frame: &Frame) -> Option<String> {
        self.learn(frame);
        let pdos: Vec<(u8, Pdo)> = self
            .maps
            .iter()
            .map(|(&(node, transmit, number), entries)| {
                let objects = entries
                    .iter()
                    .filter(|&&e| e != 0)
                    .map(|&e| Mapped {
                        index: (e >> 16) as u16,
                        sub: (e >> 8) as u8,
                        bits: e as u8,
                        signed: e as u8 >= 32,
                    })
                    .collect();
                (
                    node,
                    Pdo {
                        number,
                        transmit,
                        objects,
                    },
                )
            })
            .collect();
        let d = describe(frame, &pdos)?;
        Some(self.annotate(frame, &pdos, d))
    }

    /// A controlword or statusword in a PDO, in CiA 402's words.
    fn annotate(&self, frame: &Frame, pdos: &[(u8, Pdo)], d: String) -> String {
        let Some((_, p)) = pdos.iter().find(|(n, p)| p.id(*n) == frame.raw_id()) else {
            return d;
        };
        let Some(values) = p.unpack(frame) else {
            return d;
        };
        let mut notes = Vec::new();
        for (m, v) in p.objects.iter().zip(values) {
            if m.index == 0x6041 {
                let s = crate::cia402::State::from_statusword(v as u16);
                notes.push(format!("statusword {v:#06x}: {s:?}"));
            }
            if m.index == 0x6040 {
                let c = crate::cia402::Command::from_controlword(v as u16, 0);
                notes.push(format!("controlword {v:#06x}: {c:?}"));
            }
        }
        if notes.is_empty() {
            d
        } else {
            format!("{d} ({})", notes.join("; "))
        }
    }

    fn learn(&mut self, frame: &Frame) {
        let id = frame.raw_id();
        let d = frame.bytes();
        // An expedited SDO download (ccs 1, e and s set) to a node.
        if !(0x601..=0x67F).contains(&id) || d.len() != 8 || d[0] & 0xE3 != 0x23 {
            return;
        }
        let node = (id - 0x600) as u8;
        let index = u16::from_le_bytes([d[1], d[2]]);
        let (transmit, number) = match index {
            0x1600..=0x1603 => (false, (index - 0x1600) as u8 + 1),
            0x1A00..=0x1A03 => (true, (index - 0x1A00) as u8 + 1),
            _ => return,
        };
        let value = u32::from_le_bytes([d[4], d[5], d[6], d[7]]);
        let sub = usize::from(d[3]);
        let entries = self.maps.entry((node, transmit, number)).or_default();
        if sub == 0 {
            // The count: 0 clears the mapping, n keeps the first n entries.
            entries.truncate(value as usize);
        } else {
            if entries.len() < sub {
                entries.resize(sub, 0);
            }
            entries[sub - 1] = value;
        }
    }
}
