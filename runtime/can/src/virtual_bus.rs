//! A CAN bus in user space: the processes of one host that open the same
//! name share it, as the nodes of a wire do. Each frame goes to every other
//! node (never back to its sender), each sender's in the order sent (a
//! node that keeps up reads them all in the order sent); a node that does
//! not read for a long time loses each sender's oldest frames, as a
//! controller's receive queue overruns. No kernel module, so every machine and CI can run the
//! whole hardware path.
//!
//! A node counts the frames it lost that way ([`Bus::lost`]), as
//! SocketCAN's `SO_RXQ_OVFL` does: every sender numbers its frames.
//!
//! Underneath: an iceoryx2 publish-subscribe service `tonus/can/NAME` of
//! [`Frame`]s (each with its sender's sequence number in the user header)
//! and a wake-up event beside it, in the session's host namespace.

use crate::{Bus, BusError, Frame};
use core::time::Duration;
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{BUS_PREFIX, Namespace, Node, Service, Wake, WakeListener, ZeroCopySend};

/// What a frame carries besides itself: who sent it, when.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
struct Sent {
    /// The sender's count of frames, this one included.
    seq: u64,
    /// When the sender joined the bus (monotonic, ns).
    opened_ns: u64,
}

/// Frames a node may have waiting: a second of a 1 kHz drive's feedback.
const QUEUE: usize = 1024;
/// Nodes on one bus.
const MAX_PORTS: usize = 16;

/// One node on a virtual bus.
pub struct VirtualBus {
    name: String,
    publisher: Publisher<Service, Frame, Sent>,
    subscriber: Subscriber<Service, Frame, Sent>,
    /// This node's last frame sent and when it joined.
    sent: Sent,
    /// The last number heard from each other sender.
    heard: [Option<(UniquePublisherId, u64)>; MAX_PORTS],
    /// Frames lost to a full receive queue.
    lost: u64,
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
            .user_header::<Sent>()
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
        let wake = ns.notifier(&event).map_err(|e| open(&e))?;
        let woken = ns.listener(&event).map_err(|e| open(&e))?;
        Ok(Self {
            name: format!("sim:{name}"),
            publisher,
            subscriber,
            sent: Sent {
                seq: 0,
                opened_ns: monotonic_ns(),
            },
            heard: [None; MAX_PORTS],
            lost: 0,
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
                    let from = sample.header().publisher_id();
                    if from != own {
                        self.count(from, *sample.user_header());
                        return Ok(Some(*sample));
                    }
                }
                Ok(None) => return Ok(None),
                Err(e) => return Err(BusError::Io(format!("{}: receive: {e:?}", self.name))),
            }
        }
    }
}

impl VirtualBus {
    /// Notes frame `sent` of sender `from`: a gap since its last is
    /// frames the queue dropped. A sender that joined after this node
    /// counts from its first frame; one that was there before, from the
    /// first heard.
    fn count(&mut self, from: UniquePublisherId, sent: Sent) {
        let known = self.heard.iter_mut().flatten().find(|(id, _)| *id == from);
        let last = match known {
            Some((_, last)) => last,
            None => {
                let Some(free) = self.heard.iter_mut().find(|h| h.is_none()) else {
                    return;
                };
                let before = if sent.opened_ns > self.sent.opened_ns {
                    0
                } else {
                    sent.seq - 1
                };
                &mut free.insert((from, before)).1
            }
        };
        self.lost += sent.seq.saturating_sub(*last + 1);
        *last = sent.seq;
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
        let mut sample = self.publisher.loan_uninit().map_err(|e| io(&e))?;
        self.sent.seq += 1;
        *sample.user_header_mut() = self.sent;
        sample.write_payload(f).send().map_err(|e| io(&e))?;
        self.wake.notify();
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

    fn lost(&self) -> Option<u64> {
        Some(self.lost)
    }

    fn on_this_host(&self) -> bool {
        true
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
    fn a_node_that_does_not_read_loses_the_oldest_frames_and_counts_them() {
        let b = base("lost");
        let mut c = VirtualBus::open(&b, "t").unwrap();
        let mut a = VirtualBus::open(&b, "t").unwrap();
        let mut d = VirtualBus::open(&b, "t").unwrap();
        // A queue and ten more from a, seven from d: a's first ten are
        // gone, d's seven are all there.
        for i in 0..(QUEUE as u16 + 10) {
            a.send(&Frame::new(0x200, &i.to_le_bytes())).unwrap();
        }
        for i in 0..7u16 {
            d.send(&Frame::new(0x300, &i.to_le_bytes())).unwrap();
        }
        let mut heard = Vec::new();
        while let Some(f) = c.recv(0).unwrap() {
            heard.push((f.id, u16::from_le_bytes([f.data[0], f.data[1]])));
        }
        let from = |id| heard.iter().filter(move |f| f.0 == id).map(|f| f.1);
        assert!(from(0x200).eq(10..QUEUE as u16 + 10), "{heard:?}");
        assert!(from(0x300).eq(0..7));
        assert_eq!(c.lost(), Some(10));
        // A node that joins later counts a sender that was there from the
        // first frame it hears.
        let mut late = VirtualBus::open(&b, "t").unwrap();
        for i in 0..(QUEUE as u16 + 5) {
            a.send(&Frame::new(0x200, &i.to_le_bytes())).unwrap();
        }
        while late.recv(0).unwrap().is_some() {}
        assert_eq!(late.lost(), Some(0));
        while c.recv(0).unwrap().is_some() {}
        assert_eq!(c.lost(), Some(15));
        drop((a, c, d, late));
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
