//! One sample per execution group and direction.
//!
//! The loop's three topics (states, references, commands) carry a whole
//! group in one sample: a slice of one value per trainer, in the group's
//! order, with a [`GroupHeader`] that says which slots hold a written
//! value. A group-cycle is then one publish and one receive per role and
//! direction, whatever the group's size (it was one per trainer). The
//! samples live in the namespace of the group's first trainer (its
//! *leader*, where the group's wake-ups are too); each trainer's driver
//! publishes where its values are ([`Seat`], `tonus/seat`) in the trainer's
//! own namespace, so that a reader that knows only the trainer finds them.
//!
//! A trainer isolated in its own group is a group of one: a slice of one
//! value in its own namespace, the cost of a single value.
//!
//! Layout of a sample (for a reader in another language): the header (one
//! little-endian u64, bit i: slot i written), then `size` values of the
//! topic's payload (`#[repr(C)]`, `tonus-messages`), slot i for the
//! trainer whose [`Seat::slot`] is i.

use super::{
    Error, MAX_NODES, MAX_PUBLISHERS, MAX_SUBSCRIBERS, Namespace, Node, RECORD_DEPTH, Service,
    Topic, ZeroCopySend,
};
use core::fmt;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use tonus_messages::GroupHeader;
use tonus_realtime::alloc::port_operation;

/// A group topic: a [`Topic`] whose samples hold one `T` per trainer of
/// a group (a port opened on it has that type).
pub struct GroupTopic<T>(Topic<T>);

impl<T> GroupTopic<T> {
    /// The group topic `name`, each slot a `T`.
    pub const fn new(name: &'static str) -> Self {
        Self(Topic::new(name))
    }

    /// Its name (under the leader's prefix).
    pub const fn name(&self) -> &'static str {
        self.0.name()
    }
}

impl<T> Clone for GroupTopic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for GroupTopic<T> {}

/// How many samples a recorder's subscriber of a group of `size` may keep.
///
/// Every publisher preallocates this many samples of the whole group per
/// possible subscriber, and a group admits one subscriber more per trainer
/// (each trainer's recorder), so the depth shrinks as the group grows: the
/// shared memory of a group's topic is that of `size` single topics of
/// [`RECORD_DEPTH`] (256 ms at 1 kHz alone, 131 ms in a group of 16, 51 ms
/// in a group of 64), never less than 32 samples.
pub fn group_depth(size: usize) -> usize {
    // Each subscriber's buffer and a borrowed sample, against a single
    // topic's (a group's subscriber may borrow one more).
    let size = size.max(1);
    (MAX_SUBSCRIBERS * (RECORD_DEPTH + 1) / (MAX_SUBSCRIBERS + size - 1) - 1).max(32)
}

/// How many samples a subscriber of a group topic may hold at once: a
/// reader that keeps the newest sample for several readers of its slots
/// receives the next before it lets the last go.
pub const GROUP_BORROWED: usize = 2;

/// How many subscribers a group topic admits: a single topic's, and one
/// per trainer more (its recorder).
pub fn group_subscribers(size: usize) -> usize {
    MAX_SUBSCRIBERS + size.max(1) - 1
}

type Factory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Service, [T], GroupHeader>;

impl Namespace {
    fn group_service<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        name: &str,
        size: usize,
    ) -> Result<Factory<T>, Error> {
        let size = size.max(1);
        node.service_builder(&Self::service_name(name)?)
            .publish_subscribe::<[T]>()
            .user_header::<GroupHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(group_depth(size))
            .subscriber_max_borrowed_samples(GROUP_BORROWED)
            .enable_safe_overflow(true)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(group_subscribers(size))
            .max_nodes(MAX_NODES + size - 1)
            .open_or_create()
            .map_err(|e| Error::new(format!("group topic {name} in {}", self.prefix), e))
    }

    /// The publisher of a group of `size` on `topic` (this namespace is the
    /// group's leader's).
    pub fn group_publisher<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        topic: GroupTopic<T>,
        size: usize,
    ) -> Result<GroupPublisher<T>, Error> {
        let name = topic.name();
        let port = self
            .group_service::<T>(node, name, size)?
            .publisher_builder()
            .initial_max_slice_len(size.max(1))
            .max_loaned_samples(1)
            .create()
            .map_err(|e| Error::new(format!("publisher on {name}"), e))?;
        Ok(GroupPublisher {
            port,
            name: name.to_string(),
        })
    }

    /// A subscriber of a group of `size` on `topic` that keeps up to `depth`
    /// samples (1: the newest only; at most [`group_depth`]).
    pub fn group_subscriber<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        topic: GroupTopic<T>,
        size: usize,
        depth: usize,
    ) -> Result<GroupSubscriber<T>, Error> {
        let name = topic.name();
        let port = self
            .group_service::<T>(node, name, size)?
            .subscriber_builder()
            .buffer_size(depth.clamp(1, group_depth(size)))
            .create()
            .map_err(|e| Error::new(format!("subscriber on {name}"), e))?;
        Ok(GroupSubscriber {
            port,
            name: name.to_string(),
        })
    }
}

/// Publishes a group's values, one sample for the whole group; never blocks.
pub struct GroupPublisher<T: ZeroCopySend + fmt::Debug + Copy + 'static> {
    port: IoxPublisher<Service, [T], GroupHeader>,
    name: String,
}

impl<T: ZeroCopySend + fmt::Debug + Copy + 'static> GroupPublisher<T> {
    /// Publishes `values` (slot i: the group's trainer i), `written` saying
    /// which slots hold a value (copied into shared memory; no allocation).
    pub fn publish(&self, values: &[T], written: u64) -> Result<(), Error> {
        let mut sample = port_operation(|| self.port.loan_slice_uninit(values.len()))
            .map_err(|e| Error::new(format!("loan on {}", self.name), e))?;
        *sample.user_header_mut() = GroupHeader { written };
        let sample = sample.write_from_slice(values);
        port_operation(|| sample.send())
            .map_err(|e| Error::new(format!("send on {}", self.name), e))?;
        Ok(())
    }
}

/// A received sample of a group topic, held until dropped.
pub type GroupSample<T> = iceoryx2::sample::Sample<Service, [T], GroupHeader>;

/// Reads a group's samples in place: a reader of one slot copies that slot
/// and nothing else.
pub struct GroupSubscriber<T: ZeroCopySend + fmt::Debug + Copy + 'static> {
    port: IoxSubscriber<Service, [T], GroupHeader>,
    name: String,
}

impl<T: ZeroCopySend + fmt::Debug + Copy + 'static> GroupSubscriber<T> {
    /// Hands the next pending sample (its header and slots) to `each`, if
    /// there is one; `true` if there was. One receive: a loop reads one
    /// sample per cycle (while a restarted role overlaps its predecessor,
    /// the other's sample comes with the next call).
    pub fn take(&self, each: impl FnOnce(&GroupHeader, &[T])) -> Result<bool, Error> {
        match port_operation(|| self.port.receive()) {
            Ok(Some(sample)) => {
                each(sample.user_header(), sample.payload());
                // The sample is let go inside a port operation too.
                port_operation(|| drop(sample));
                Ok(true)
            }
            Ok(None) => Ok(false),
            Err(e) => Err(Error::new(format!("receive on {}", self.name), e)),
        }
    }

    /// Hands every pending sample to `each`, oldest first; returns how many.
    pub fn drain(&self, mut each: impl FnMut(&GroupHeader, &[T])) -> Result<usize, Error> {
        let mut n = 0;
        while self.take(&mut each)? {
            n += 1;
        }
        Ok(n)
    }

    /// The next pending sample, to hold (at most [`GROUP_BORROWED`] at
    /// once, this one included); `None` when there is none.
    pub fn receive(&self) -> Result<Option<GroupSample<T>>, Error> {
        port_operation(|| self.port.receive())
            .map_err(|e| Error::new(format!("receive on {}", self.name), e))
    }

    /// Slot `slot` of the newest pending sample that holds it written, if
    /// any (a copy of that slot alone).
    pub fn latest_slot(&self, slot: usize) -> Result<Option<T>, Error> {
        let mut newest = None;
        self.drain(|h, values| {
            if h.has(slot)
                && let Some(v) = values.get(slot)
            {
                newest = Some(*v);
            }
        })?;
        Ok(newest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics;
    use tonus_messages::DeviceState;

    fn state(seq: u64) -> DeviceState {
        DeviceState {
            seq,
            ..DeviceState::default()
        }
    }

    #[test]
    fn a_group_topic_takes_the_shared_memory_of_as_many_single_topics() {
        assert_eq!(group_depth(1), RECORD_DEPTH);
        assert_eq!(group_subscribers(1), MAX_SUBSCRIBERS);
        assert_eq!(group_depth(16), 131);
        assert_eq!(group_depth(64), 51);
        for n in 1..=64 {
            // Samples of the whole group a publisher keeps, in values,
            // against n single topics (buffer and one borrowed each), and
            // the one more a group's subscriber may borrow.
            let group = group_subscribers(n) * (group_depth(n) + GROUP_BORROWED) * n;
            let single = n * MAX_SUBSCRIBERS * (RECORD_DEPTH + 1) + group_subscribers(n) * n;
            assert!(group <= single, "{n}: {group} > {single}");
            assert!(group_depth(n) >= 32);
        }
    }

    #[test]
    fn a_sample_carries_its_written_slots_and_a_reader_copies_its_own() {
        let ns =
            Namespace::with_prefix(&format!("tonus_grouptest_{}.", std::process::id())).unwrap();
        let node = ns.node("test").unwrap();
        let out = ns.group_publisher(&node, topics::STATE, 3).unwrap();
        let newest = ns.group_subscriber(&node, topics::STATE, 3, 1).unwrap();
        let every = ns.group_subscriber(&node, topics::STATE, 3, 8).unwrap();
        out.publish(&[state(1), state(2), state(3)], 0b101).unwrap();
        out.publish(&[state(4), state(5), state(6)], 0b111).unwrap();
        // The buffered reader sees both, in order, each with its header.
        let mut seen = Vec::new();
        let n = every
            .drain(|h, v| seen.push((h.written, v.iter().map(|s| s.seq).collect::<Vec<_>>())))
            .unwrap();
        assert_eq!(n, 2);
        assert_eq!(seen, [(0b101, vec![1, 2, 3]), (0b111, vec![4, 5, 6])]);
        // The latest-value reader keeps only the newest.
        assert_eq!(newest.latest_slot(1).unwrap().map(|s| s.seq), Some(5));
        assert_eq!(newest.latest_slot(1).unwrap().map(|s| s.seq), None);
        // A slot not written is not read as a value.
        out.publish(&[state(7), state(8), state(9)], 0b001).unwrap();
        assert_eq!(newest.latest_slot(1).unwrap().map(|s| s.seq), None);
        out.publish(&[state(10), state(11), state(12)], 0b011)
            .unwrap();
        assert_eq!(newest.latest_slot(2).unwrap().map(|s| s.seq), None);
        drop((out, newest, every, node));
        ns.remove_leftovers();
        let prefix = ns.prefix().to_string();
        let left: Vec<String> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&prefix))
            .collect();
        assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    }
}
