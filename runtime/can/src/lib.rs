//! CAN for the driver: one interface ([`Bus`]: send a frame, receive frames
//! until a deadline) over a real adapter or a kernel `vcan` ([`socket`],
//! SocketCAN) or over a virtual bus that processes of one host share under a
//! name in shared memory ([`virtual_bus`], no kernel module needed), and the
//! frames of the drives tonus knows ([`c620`]), and one drive interface
//! with the bus safety every backend shares ([`drive`]).
//!
//! A bus is named as a user types it: `can0` (a SocketCAN interface) or
//! `sim:NAME` (the virtual bus NAME in a session's namespace).
//!
//! ```
//! use tonus_can::{BusSpec, Frame};
//! assert_eq!(BusSpec::parse("sim:elbow-1").unwrap(), BusSpec::Virtual("elbow-1".into()));
//! assert_eq!(BusSpec::parse("can0").unwrap(), BusSpec::SocketCan("can0".into()));
//! let f = Frame::parse("200#0400FC00").unwrap();
//! assert_eq!((f.id, f.len, f.data[..4].to_vec()), (0x200, 4, vec![4, 0, 0xFC, 0]));
//! assert_eq!(f.to_string(), "200#0400FC00");
//! ```

#![warn(missing_docs)]

pub mod c620;
pub mod drive;
pub mod socket;
pub mod virtual_bus;

use core::fmt;
use tonus_ipc::ZeroCopySend;

/// The identifier is a 29-bit extended one (as in Linux's `can_id`).
pub const EFF_FLAG: u32 = 0x8000_0000;
/// A remote transmission request.
pub const RTR_FLAG: u32 = 0x4000_0000;
/// An error frame: the class is in the identifier's low bits (Linux's
/// `CAN_ERR_*`), the details in the data.
pub const ERR_FLAG: u32 = 0x2000_0000;
/// Error class: the controller went bus-off (Linux's `CAN_ERR_BUSOFF`).
pub const ERR_BUSOFF: u32 = 0x0040;
/// Error class: controller problems, such as error-passive (`CAN_ERR_CRTL`).
pub const ERR_CRTL: u32 = 0x0004;
/// Error class: a frame was not acknowledged (`CAN_ERR_ACK`).
pub const ERR_ACK: u32 = 0x0020;
/// Error class: a bus error (`CAN_ERR_BUSERROR`).
pub const ERR_BUSERROR: u32 = 0x0080;

/// One classic CAN frame, laid out as Linux's `can_frame` (identifier with
/// its flags, length, three bytes of padding, eight data bytes) followed by
/// the time it was sent on this host's monotonic clock: 24 bytes, the
/// virtual bus's payload.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
pub struct Frame {
    /// The identifier (11 bits, or 29 with [`EFF_FLAG`]) and its flags.
    pub id: u32,
    /// Data bytes used, 0 to 8.
    pub len: u8,
    /// Padding, zero.
    pub pad: [u8; 3],
    /// The data; bytes past `len` are zero.
    pub data: [u8; 8],
    /// When it was sent (monotonic, ns; 0: unknown).
    pub timestamp_ns: u64,
}

impl Frame {
    /// A data frame with identifier `id` and `data` (at most 8 bytes).
    pub fn new(id: u32, data: &[u8]) -> Self {
        let len = data.len().min(8);
        let mut f = Frame {
            id,
            len: len as u8,
            ..Frame::default()
        };
        f.data[..len].copy_from_slice(&data[..len]);
        f
    }

    /// An error frame of `class` (the `ERR_*` bits).
    pub fn error(class: u32) -> Self {
        Frame {
            id: ERR_FLAG | class,
            len: 8,
            ..Frame::default()
        }
    }

    /// The identifier without its flags.
    pub fn raw_id(&self) -> u32 {
        if self.id & EFF_FLAG != 0 {
            self.id & 0x1FFF_FFFF
        } else {
            self.id & 0x7FF
        }
    }

    /// Whether this is an error frame.
    pub fn is_error(&self) -> bool {
        self.id & ERR_FLAG != 0
    }

    /// The data bytes in use.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..usize::from(self.len.min(8))]
    }

    /// Reads `cansend`'s notation: `123#DEADBEEF` (11-bit identifier, three
    /// hex digits), `1F334455#00` (29-bit, eight digits), `123#R` (remote).
    pub fn parse(text: &str) -> Result<Self, String> {
        let bad = |why: &str| format!("{text:?} is not a frame ({why}; for example 200#0400FC00)");
        let (id, data) = text.split_once('#').ok_or_else(|| bad("no '#'"))?;
        let raw = u32::from_str_radix(id, 16).map_err(|_| bad("the identifier is not hex"))?;
        let id = match id.len() {
            3 if raw <= 0x7FF => raw,
            8 if raw <= 0x1FFF_FFFF => raw | EFF_FLAG,
            8 if raw & ERR_FLAG != 0 => raw,
            _ => return Err(bad("the identifier has 3 hex digits, or 8 for 29 bits")),
        };
        if data == "R" {
            return Ok(Frame {
                id: id | RTR_FLAG,
                ..Frame::default()
            });
        }
        let data = data.replace('.', "");
        if data.len() % 2 != 0 || data.len() > 16 {
            return Err(bad("the data is 0 to 8 bytes of two hex digits each"));
        }
        let mut bytes = [0u8; 8];
        for (i, b) in bytes.iter_mut().take(data.len() / 2).enumerate() {
            *b = u8::from_str_radix(&data[2 * i..2 * i + 2], 16)
                .map_err(|_| bad("the data is not hex"))?;
        }
        Ok(Frame::new(id, &bytes[..data.len() / 2]))
    }
}

impl fmt::Display for Frame {
    /// `cansend`'s notation (see [`Frame::parse`]).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.id & (EFF_FLAG | ERR_FLAG) != 0 {
            write!(f, "{:08X}#", self.id & !(EFF_FLAG | RTR_FLAG))?;
        } else {
            write!(f, "{:03X}#", self.raw_id())?;
        }
        if self.id & RTR_FLAG != 0 {
            return f.write_str("R");
        }
        for b in self.bytes() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// An error frame's class in words (`error frame: bus-off`).
pub fn describe_error(class: u32) -> String {
    let mut what = Vec::new();
    for (bit, name) in [
        (ERR_BUSOFF, "bus-off"),
        (ERR_CRTL, "controller problem"),
        (ERR_ACK, "no acknowledgement"),
        (ERR_BUSERROR, "bus error"),
    ] {
        if class & bit != 0 {
            what.push(name);
        }
    }
    if what.is_empty() {
        what.push("other");
    }
    format!("error frame: {}", what.join(", "))
}

/// What went wrong on a bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusError {
    /// The bus cannot be opened: the message says why and what to do.
    Open(String),
    /// Sending or receiving failed (the adapter's error).
    Io(String),
}

impl fmt::Display for BusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusError::Open(m) | BusError::Io(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for BusError {}

/// A CAN bus, as one node on it sees it: frames it sends reach every other
/// node, never itself.
pub trait Bus {
    /// The bus's name as the user gave it (`can0`, `sim:elbow-1`).
    fn name(&self) -> &str;

    /// Sends `frame` (its timestamp is set on the way); never blocks.
    fn send(&mut self, frame: &Frame) -> Result<(), BusError>;

    /// The next frame from another node, waiting at most until
    /// `deadline_ns` on the monotonic clock (a deadline in the past: only
    /// what is already here). `None` at the deadline.
    fn recv(&mut self, deadline_ns: u64) -> Result<Option<Frame>, BusError>;

    /// Frames this node lost to a full receive queue since it opened the
    /// bus (`None`: this bus does not count them).
    fn lost(&self) -> Option<u64> {
        None
    }

    /// Every node of this bus is a process of this host (a virtual bus): a
    /// node's silence can be this host's stall, which stops it too.
    fn on_this_host(&self) -> bool {
        false
    }
}

/// Which bus, as a user names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    /// A SocketCAN interface (`can0`, `vcan0`).
    SocketCan(String),
    /// The virtual bus of this name (`sim:NAME`).
    Virtual(String),
}

impl BusSpec {
    /// Reads `can0` or `sim:NAME` (NAME: letters, digits, '_' or '-').
    pub fn parse(text: &str) -> Result<Self, String> {
        let good = |s: &str| {
            !s.is_empty()
                && s.len() <= 15
                && s.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        };
        match text.strip_prefix("sim:") {
            Some(name) if good(name) => Ok(BusSpec::Virtual(name.to_string())),
            None if good(text) => Ok(BusSpec::SocketCan(text.to_string())),
            _ => Err(format!(
                "bus {text:?} must be a SocketCAN interface (can0, vcan0) or sim:NAME \
                 (NAME: 1-15 letters, digits, '_' or '-')"
            )),
        }
    }

    /// Opens the bus; a virtual bus lives in the session namespace `base`.
    pub fn open(&self, base: &str) -> Result<Box<dyn Bus>, BusError> {
        Ok(match self {
            BusSpec::SocketCan(iface) => Box::new(socket::SocketCanBus::open(iface)?),
            BusSpec::Virtual(name) => Box::new(virtual_bus::VirtualBus::open(base, name)?),
        })
    }
}

impl fmt::Display for BusSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusSpec::SocketCan(i) => f.write_str(i),
            BusSpec::Virtual(n) => write!(f, "sim:{n}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cansend_notation_round_trips() {
        for text in [
            "200#0400FC00",
            "201#",
            "7FF#0102030405060708",
            "1F334455#00",
        ] {
            assert_eq!(Frame::parse(text).unwrap().to_string(), text);
        }
        let ext = Frame::parse("1F334455#00").unwrap();
        assert_eq!(ext.id, 0x1F33_4455 | EFF_FLAG);
        assert_eq!(ext.raw_id(), 0x1F33_4455);
        let err = Frame::parse("20000040#0000000000000000").unwrap();
        assert!(err.is_error());
        assert_eq!(err.id & ERR_BUSOFF, ERR_BUSOFF);
        assert_eq!(Frame::parse("123#R").unwrap().to_string(), "123#R");
        for bad in [
            "200",
            "800#00",
            "20#00",
            "200#0",
            "200#zz",
            "200#000102030405060708",
        ] {
            assert!(Frame::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn bus_names() {
        assert!(BusSpec::parse("sim:").is_err());
        assert!(BusSpec::parse("sim:a.b").is_err());
        assert!(BusSpec::parse("").is_err());
        assert_eq!(BusSpec::parse("vcan0").unwrap().to_string(), "vcan0");
    }

    #[test]
    fn the_frame_is_linux_can_frame_and_a_timestamp() {
        assert_eq!(core::mem::size_of::<Frame>(), 16 + 8);
        assert_eq!(core::mem::size_of::<libc::can_frame>(), 16);
    }
}
