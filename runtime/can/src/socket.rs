//! A SocketCAN interface (`can0` on an adapter, or a kernel `vcan0`),
//! through the `socketcan` crate, with error frames turned on so that a
//! bus-off reaches the driver.

use crate::{Bus, BusError, Frame};
use socketcan::{CanSocket, Socket, SocketOptions};
use std::os::fd::AsRawFd;
use tonus_ipc::clock::monotonic_ns;

/// One raw CAN socket bound to an interface.
pub struct SocketCanBus {
    name: String,
    socket: CanSocket,
}

impl SocketCanBus {
    /// Opens `iface`, non-blocking, receiving every error frame.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        let socket = CanSocket::open(iface).map_err(|e| {
            BusError::Open(format!(
                "SocketCAN interface {iface}: {e} (is it up? `ip link show {iface}`; \
                 a virtual one: `sudo modprobe vcan && sudo ip link add dev vcan0 type vcan \
                 && sudo ip link set up vcan0`)"
            ))
        })?;
        let setup = |e: std::io::Error| BusError::Open(format!("SocketCAN interface {iface}: {e}"));
        socket.set_nonblocking(true).map_err(setup)?;
        socket.set_error_filter_accept_all().map_err(setup)?;
        Ok(Self {
            name: iface.to_string(),
            socket,
        })
    }
}

impl Bus for SocketCanBus {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        // SAFETY: can_frame is plain old data; zeroed is a valid value.
        let mut raw: libc::can_frame = unsafe { core::mem::zeroed() };
        raw.can_id = frame.id;
        raw.can_dlc = frame.len.min(8);
        raw.data = frame.data;
        let size = core::mem::size_of::<libc::can_frame>();
        // SAFETY: writes `size` bytes from a valid can_frame to the socket.
        let n = unsafe {
            libc::write(
                self.socket.as_raw_fd(),
                (&raw as *const libc::can_frame).cast(),
                size,
            )
        };
        if n != size as isize {
            return Err(BusError::Io(format!(
                "{}: send: {}",
                self.name,
                std::io::Error::last_os_error()
            )));
        }
        Ok(())
    }

    fn recv(&mut self, deadline_ns: u64) -> Result<Option<Frame>, BusError> {
        loop {
            match self.socket.read_raw_frame() {
                Ok(raw) => {
                    let mut f =
                        Frame::new(raw.can_id, &raw.data[..usize::from(raw.can_dlc.min(8))]);
                    f.timestamp_ns = monotonic_ns();
                    return Ok(Some(f));
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => return Err(BusError::Io(format!("{}: receive: {e}", self.name))),
            }
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            let wait = deadline_ns - now;
            let mut pfd = libc::pollfd {
                fd: self.socket.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            let ts = libc::timespec {
                tv_sec: (wait / 1_000_000_000) as libc::time_t,
                tv_nsec: (wait % 1_000_000_000) as libc::c_long,
            };
            // SAFETY: one valid pollfd and a valid timespec.
            unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        }
    }
}
