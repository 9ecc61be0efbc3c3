//! A CAN bus in user space: the processes of one host that open the same
//! name share it, as the nodes of a wire do. Each frame goes to every other
//! node (never back to its sender) in the order sent; a node that does not
//! read for a long time loses the oldest frames, as a controller's receive
//! queue overruns. No kernel module, so every machine and CI can run the
//! whole hardware path.
//!
//! Underneath: an iceoryx2 publish-subscribe service `tonus/can/NAME` of
//! [`Frame`]s and a wake-up event beside it, in the session's host
//! namespace.

use crate::{Bus, BusError, Frame};
use core::time::Duration;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{BUS_PREFIX, Namespace, Node, Service, Wake, WakeListener};

/// Frames a node may have waiting: a second of a 1 kHz drive's feedback.
const QUEUE: usize = 1024;
/// Nodes on one bus.
const MAX_PORTS: usize = 16;

/// One node on a virtual bus.
pub struct VirtualBus {
    name: String,
    publisher: Publisher<Service, Frame, ()>,
    subscriber: Subscriber<Service, Frame, ()>,
    wake: Wake,
    woken: WakeListener,
    /// When this node last sent, ns.
    last_sent_ns: u64,
    _node: Node,
}

/// How long a node that leaves stays after its last frame: a frame lives in
/// its sender's shared memory, so the others get this long to read it (a
/// driver's last zero set-point among them).
pub const LINGER_NS: u64 = 50_000_000;

impl Drop for VirtualBus {
    fn drop(&mut self) {
        let until = self.last_sent_ns + LINGER_NS;
        let now = monotonic_ns();
        if self.last_sent_ns > 0 && now < until {
            std::thread::sleep(Duration::from_nanos(until - now));
        }
    }
}

impl VirtualBus {
    /// Joins the virtual bus `name` of the session namespace `base`
    /// (created by the first node that opens it).
    pub fn open(base: &str, name: &str) -> Result<Self, BusError> {
        let open = |e: &dyn core::fmt::Display| BusError::Open(format!("bus sim:{name}: {e}"));
        let ns = Namespace::host(base).map_err(|e| open(&e))?;
        let node = ns
            .node(&format!("can-{}", std::process::id()))
            .map_err(|e| open(&e))?;
        let service_name: ServiceName = format!("{BUS_PREFIX}{name}")
            .as_str()
            .try_into()
            .map_err(|e| open(&format!("{e:?}")))?;
        let service = node
            .service_builder(&service_name)
            .publish_subscribe::<Frame>()
            .history_size(0)
            .subscriber_max_buffer_size(QUEUE)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .max_publishers(MAX_PORTS)
            .max_subscribers(MAX_PORTS)
            .max_nodes(2 * MAX_PORTS)
            .open_or_create()
            .map_err(|e| open(&format!("{e:?}")))?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| open(&format!("{e:?}")))?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(QUEUE)
            .create()
            .map_err(|e| open(&format!("{e:?}")))?;
        let event = format!("{BUS_PREFIX}{name}/wake");
        let wake = ns.notifier(&node, &event).map_err(|e| open(&e))?;
        let woken = ns.listener(&node, &event).map_err(|e| open(&e))?;
        Ok(Self {
            name: format!("sim:{name}"),
            publisher,
            subscriber,
            wake,
            woken,
            last_sent_ns: 0,
            _node: node,
        })
    }

    /// The next frame another node sent, if one waits.
    fn take(&mut self) -> Result<Option<Frame>, BusError> {
        let own = self.publisher.id();
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    if sample.header().publisher_id() != own {
                        return Ok(Some(*sample));
                    }
                }
                Ok(None) => return Ok(None),
                Err(e) => return Err(BusError::Io(format!("{}: receive: {e:?}", self.name))),
            }
        }
    }
}

impl Bus for VirtualBus {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        let mut f = *frame;
        f.timestamp_ns = monotonic_ns();
        let io = |e: &dyn core::fmt::Debug| BusError::Io(format!("{}: send: {e:?}", self.name));
        let sample = self.publisher.loan_uninit().map_err(|e| io(&e))?;
        sample.write_payload(f).send().map_err(|e| io(&e))?;
        self.wake.notify().map_err(|e| io(&e))?;
        self.last_sent_ns = f.timestamp_ns;
        Ok(())
    }

    fn recv(&mut self, deadline_ns: u64) -> Result<Option<Frame>, BusError> {
        loop {
            if let Some(f) = self.take()? {
                return Ok(Some(f));
            }
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            self.woken.wait(Duration::from_nanos(deadline_ns - now));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base(tag: &str) -> String {
        format!("canut-{tag}-{}", std::process::id())
    }

    #[test]
    fn every_other_node_sees_a_frame_in_order_and_the_sender_does_not() {
        let b = base("order");
        let mut a = VirtualBus::open(&b, "t").unwrap();
        let mut c = VirtualBus::open(&b, "t").unwrap();
        let mut d = VirtualBus::open(&b, "t").unwrap();
        for i in 0..5u8 {
            a.send(&Frame::new(0x200, &[i])).unwrap();
        }
        for node in [&mut c, &mut d] {
            for i in 0..5u8 {
                let f = node.recv(monotonic_ns() + 100_000_000).unwrap().unwrap();
                assert_eq!((f.id, f.bytes()), (0x200, &[i][..]));
                assert!(f.timestamp_ns > 0);
            }
            assert_eq!(node.recv(0).unwrap(), None);
        }
        assert_eq!(a.recv(monotonic_ns() + 2_000_000).unwrap(), None);
        // Another bus of the same namespace is another wire.
        let mut other = VirtualBus::open(&b, "u").unwrap();
        c.send(&Frame::new(0x201, &[])).unwrap();
        assert_eq!(other.recv(monotonic_ns() + 2_000_000).unwrap(), None);
        assert_eq!(
            a.recv(monotonic_ns() + 100_000_000).unwrap().unwrap().id,
            0x201
        );
        drop((a, c, d, other));
        Namespace::host(&b).unwrap().remove_leftovers();
    }

    #[test]
    fn a_receiver_waits_for_a_frame_from_another_thread() {
        let b = base("wait");
        let mut rx = VirtualBus::open(&b, "t").unwrap();
        let b2 = b.clone();
        let sender = std::thread::spawn(move || {
            let mut tx = VirtualBus::open(&b2, "t").unwrap();
            std::thread::sleep(Duration::from_millis(20));
            tx.send(&Frame::new(0x123, &[1, 2])).unwrap();
            std::thread::sleep(Duration::from_millis(50));
        });
        let f = rx.recv(monotonic_ns() + 2_000_000_000).unwrap();
        assert_eq!(f.map(|f| f.id), Some(0x123));
        sender.join().unwrap();
        drop(rx);
        Namespace::host(&b).unwrap().remove_leftovers();
    }
}
