//! A trainer's values in its group's samples.
//!
//! The loop publishes one sample per group and direction
//! ([`tonus_ipc::group`]): the states of every trainer of an execution
//! group in one sample, the references in one, the commands in one, in the
//! namespace of the group's first trainer. A reader of one trainer finds
//! its group and slot in the seat its driver publishes in the trainer's own
//! namespace (`tonus/seat`, with every heartbeat), and copies its slot of
//! each sample, never the whole group.
//!
//! ```no_run
//! # fn main() -> anyhow::Result<()> {
//! let ns = tonus_ipc::Namespace::trainer("tonus", "elbow-1")?;
//! let node = ns.node("reader")?;
//! let mut slots = tonus_client::Slots::new(&ns, &node, "reader")?;
//! if let Some(open) = slots.wait(std::time::Duration::from_millis(500)) {
//!     let state = open.state()?; // this trainer's newest state, if new
//! #   let _ = state;
//! }
//! # Ok(())
//! # }
//! ```

use std::cell::{Cell, RefCell};
use std::rc::{Rc, Weak};
use std::time::{Duration, Instant};
use tonus_ipc::{GroupSample, GroupSubscriber, Namespace, Node, Subscriber, ZeroCopySend, topics};
use tonus_messages::{BehaviourRef, DeviceState, MotorCommand, Seat};

/// Finds a trainer's group through its seat, and opens the group's topics.
pub struct Slots {
    base: String,
    who: String,
    seat: Subscriber<Seat>,
    open: Option<GroupPorts>,
}

/// The group's topics of one trainer's reader, and its slot in them.
pub struct GroupPorts {
    seat: Seat,
    shared: Rc<Shared>,
    /// The generation of each topic's newest sample this reader took.
    seen: [Cell<u64>; 3],
}

/// A group's topics as this thread reads them: one subscriber per topic,
/// shared by every reader of the group's trainers (the station and `top`
/// read every trainer of a group; a subscriber each would outnumber what a
/// group topic admits), each holding the newest sample for its readers.
struct Shared {
    leader: Namespace,
    size: usize,
    // Ports before their node (fields drop in order).
    state: Newest<DeviceState>,
    command: Newest<MotorCommand>,
    reference: Newest<BehaviourRef>,
    node: Node,
}

/// A group topic's newest sample, held, and how many there have been.
struct Newest<T: ZeroCopySend + core::fmt::Debug + Copy + 'static> {
    // The sample before its subscriber (fields drop in order).
    sample: RefCell<Option<GroupSample<T>>>,
    generation: Cell<u64>,
    sub: GroupSubscriber<T>,
}

impl<T: ZeroCopySend + core::fmt::Debug + Copy + 'static> Newest<T> {
    fn new(sub: GroupSubscriber<T>) -> Self {
        Self {
            sample: RefCell::new(None),
            generation: Cell::new(0),
            sub,
        }
    }

    /// Slot `slot` of the newest sample, if it holds it written and is
    /// newer than `seen` (then `seen` is its generation).
    fn slot(&self, slot: usize, seen: &Cell<u64>) -> Result<Option<T>, tonus_ipc::Error> {
        while let Some(s) = self.sub.receive()? {
            // The last one goes once the next is held.
            self.sample.replace(Some(s));
            self.generation.set(self.generation.get() + 1);
        }
        if seen.get() == self.generation.get() {
            return Ok(None);
        }
        seen.set(self.generation.get());
        Ok(self.sample.borrow().as_ref().and_then(|s| {
            s.payload()
                .get(slot)
                .filter(|_| s.user_header().has(slot))
                .copied()
        }))
    }
}

thread_local! {
    /// The groups this thread reads, by leader prefix and size.
    static SHARED: RefCell<Vec<(String, usize, Weak<Shared>)>> = const { RefCell::new(Vec::new()) };
}

impl Shared {
    /// This thread's reader of the group led by `leader`, opened the first time.
    fn of(base: &str, who: &str, leader: &str, size: usize) -> Result<Rc<Self>, tonus_ipc::Error> {
        let ns = Namespace::trainer(base, leader)?;
        let found = SHARED.with(|s| {
            let mut s = s.borrow_mut();
            s.retain(|(_, _, w)| w.strong_count() > 0);
            s.iter()
                .find(|(p, n, _)| p == ns.prefix() && *n == size)
                .and_then(|(_, _, w)| w.upgrade())
        });
        if let Some(shared) = found {
            return Ok(shared);
        }
        let node = ns.node(who)?;
        let shared = Rc::new(Self {
            state: Newest::new(ns.group_subscriber(&node, topics::STATE, size, 1)?),
            command: Newest::new(ns.group_subscriber(&node, topics::COMMAND, size, 1)?),
            reference: Newest::new(ns.group_subscriber(&node, topics::REFERENCE, size, 1)?),
            node,
            leader: ns,
            size,
        });
        SHARED.with(|s| {
            s.borrow_mut().push((
                shared.leader.prefix().to_string(),
                size,
                Rc::downgrade(&shared),
            ))
        });
        Ok(shared)
    }
}

impl Slots {
    /// A reader of trainer namespace `ns`'s seat, on `node` (a node of that
    /// namespace); `who` is the name of the node it opens in the group
    /// leader's.
    pub fn new(ns: &Namespace, node: &Node, who: &str) -> Result<Self, tonus_ipc::Error> {
        let base = ns
            .prefix()
            .split('.')
            .next()
            .unwrap_or_default()
            .to_string();
        Ok(Self {
            base,
            who: who.to_string(),
            seat: ns.subscriber(node, topics::SEAT)?,
            open: None,
        })
    }

    /// The group's ports, once the trainer's driver said where its values
    /// are (reopened when a new driver seats it elsewhere); `None` before.
    pub fn ports(&mut self) -> Option<&GroupPorts> {
        if let Ok(Some(seat)) = self.seat.latest()
            && self
                .open
                .as_ref()
                .is_none_or(|o| !same_seat(&o.seat, &seat))
        {
            self.open = None;
            self.open = GroupPorts::open(&self.base, &self.who, seat).ok();
        }
        self.open.as_ref()
    }

    /// The group leader's namespace, once known.
    pub fn leader(&self) -> Option<Namespace> {
        self.open.as_ref().map(|o| o.leader().clone())
    }

    /// [`Slots::ports`], waiting up to `within` for the seat (a driver
    /// publishes it ten times a second).
    pub fn wait(&mut self, within: Duration) -> Option<&GroupPorts> {
        let start = Instant::now();
        while self.ports().is_none() && start.elapsed() < within {
            std::thread::sleep(Duration::from_millis(5));
        }
        self.open.as_ref()
    }
}

fn same_seat(a: &Seat, b: &Seat) -> bool {
    a.leader == b.leader && a.slot == b.slot && a.size == b.size
}

impl GroupPorts {
    fn open(base: &str, who: &str, seat: Seat) -> Result<Self, tonus_ipc::Error> {
        let size = seat.size.max(1) as usize;
        Ok(Self {
            shared: Shared::of(base, who, &seat.leader(), size)?,
            seat,
            seen: Default::default(),
        })
    }

    /// The trainer's slot.
    pub fn slot(&self) -> usize {
        self.seat.slot as usize
    }

    /// Trainers in the group.
    pub fn size(&self) -> usize {
        self.shared.size
    }

    /// The group leader's namespace (where the group's samples are).
    pub fn leader(&self) -> &Namespace {
        &self.shared.leader
    }

    /// The node opened in the leader's namespace, for a reader that opens
    /// more ports of the group (a buffered subscriber, a publisher).
    pub fn node(&self) -> &Node {
        &self.shared.node
    }

    /// The trainer's newest state since the last call, if any.
    pub fn state(&self) -> Result<Option<DeviceState>, tonus_ipc::Error> {
        self.shared.state.slot(self.slot(), &self.seen[0])
    }

    /// The trainer's newest command since the last call, if any.
    pub fn command(&self) -> Result<Option<MotorCommand>, tonus_ipc::Error> {
        self.shared.command.slot(self.slot(), &self.seen[1])
    }

    /// The trainer's newest reference since the last call, if any.
    pub fn reference(&self) -> Result<Option<BehaviourRef>, tonus_ipc::Error> {
        self.shared.reference.slot(self.slot(), &self.seen[2])
    }

    /// A buffered reader of the trainer's every state (as many as the
    /// group's topic keeps, [`tonus_ipc::group_depth`]), for a reader that
    /// must see each one.
    pub fn every_state(&self) -> Result<SlotBuffer<DeviceState>, tonus_ipc::Error> {
        Ok(SlotBuffer {
            sub: self.shared.leader.group_subscriber(
                &self.shared.node,
                topics::STATE,
                self.size(),
                tonus_ipc::RECORD_DEPTH,
            )?,
            slot: self.slot(),
        })
    }

    /// Removes what is left of the leader's namespace once no node lives
    /// in it (after these ports are gone).
    pub fn close(self) {
        let leader = self.shared.leader.clone();
        drop(self);
        leader.remove_leftovers();
    }
}

/// Every value of one trainer's slot of a group topic, buffered.
pub struct SlotBuffer<T: tonus_ipc::ZeroCopySend + core::fmt::Debug + Copy + 'static> {
    sub: GroupSubscriber<T>,
    slot: usize,
}

impl<T: tonus_ipc::ZeroCopySend + core::fmt::Debug + Copy + 'static> SlotBuffer<T> {
    /// Hands the trainer's value of every pending sample to `each`, oldest
    /// first (a sample that did not advance the trainer repeats its value);
    /// returns how many.
    pub fn drain(&self, mut each: impl FnMut(&T)) -> Result<usize, tonus_ipc::Error> {
        let slot = self.slot;
        let mut n = 0;
        self.sub.drain(|h, values| {
            if let Some(v) = values.get(slot).filter(|_| h.has(slot)) {
                each(v);
                n += 1;
            }
        })?;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// More readers of one group than its topics admit subscribers (the
    /// station and `top` each read every trainer of a group), on one
    /// thread: each reads its own slot, through one subscriber per topic.
    #[test]
    fn many_readers_of_a_group_share_one_subscriber_and_read_their_slots() {
        let base = format!("slotstest{}", std::process::id());
        let ns = [
            Namespace::trainer(&base, "a").unwrap(),
            Namespace::trainer(&base, "b").unwrap(),
        ];
        let nodes = [ns[0].node("test").unwrap(), ns[1].node("test").unwrap()];
        let seats = [
            ns[0].publisher(&nodes[0], topics::SEAT).unwrap(),
            ns[1].publisher(&nodes[1], topics::SEAT).unwrap(),
        ];
        let states = ns[0].group_publisher(&nodes[0], topics::STATE, 2).unwrap();
        let readers = tonus_ipc::group::group_subscribers(2) + 3;
        let mut slots: Vec<(usize, Slots)> = (0..readers)
            .map(|i| {
                let t = i % 2;
                (
                    t,
                    Slots::new(&ns[t], &nodes[t], &format!("reader-{i}")).unwrap(),
                )
            })
            .collect();
        let mut read = vec![None; readers];
        let start = Instant::now();
        while read.iter().any(Option::is_none) && start.elapsed() < Duration::from_secs(2) {
            seats[0].publish(&Seat::new("a", 0, 2)).unwrap();
            seats[1].publish(&Seat::new("a", 1, 2)).unwrap();
            let (s0, s1) = (
                DeviceState {
                    seq: 10,
                    ..DeviceState::default()
                },
                DeviceState {
                    seq: 11,
                    ..DeviceState::default()
                },
            );
            states.publish(&[s0, s1], 0b11).unwrap();
            for ((t, s), r) in slots.iter_mut().zip(read.iter_mut()) {
                if let Some(g) = s.ports() {
                    assert_eq!(g.slot(), *t);
                    if let Some(state) = g.state().unwrap() {
                        *r = Some(state.seq);
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        for (i, ((t, _), r)) in slots.iter().zip(&read).enumerate() {
            assert_eq!(*r, Some(10 + *t as u64), "reader {i}");
        }
        drop((slots, states, seats, nodes));
        for n in &ns {
            n.remove_leftovers();
        }
        let left: Vec<String> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&base))
            .collect();
        assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    }
}
