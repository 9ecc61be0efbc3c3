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

use std::time::{Duration, Instant};
use tonus_ipc::{GroupSubscriber, Namespace, Node, Subscriber, topics};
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
    leader: Namespace,
    // Ports before their node (fields drop in order).
    state: GroupSubscriber<DeviceState>,
    command: GroupSubscriber<MotorCommand>,
    reference: GroupSubscriber<BehaviourRef>,
    node: Node,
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
        self.open.as_ref().map(|o| o.leader.clone())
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
        let leader = Namespace::trainer(base, &seat.leader())?;
        let node = leader.node(who)?;
        let size = seat.size.max(1) as usize;
        Ok(Self {
            state: leader.group_subscriber(&node, topics::STATE, size, 1)?,
            command: leader.group_subscriber(&node, topics::COMMAND, size, 1)?,
            reference: leader.group_subscriber(&node, topics::REFERENCE, size, 1)?,
            node,
            leader,
            seat,
        })
    }

    /// The trainer's slot.
    pub fn slot(&self) -> usize {
        self.seat.slot as usize
    }

    /// Trainers in the group.
    pub fn size(&self) -> usize {
        self.seat.size.max(1) as usize
    }

    /// The group leader's namespace (where the group's samples are).
    pub fn leader(&self) -> &Namespace {
        &self.leader
    }

    /// The node opened in the leader's namespace, for a reader that opens
    /// more ports of the group (a buffered subscriber, a publisher).
    pub fn node(&self) -> &Node {
        &self.node
    }

    /// The trainer's newest state since the last call, if any.
    pub fn state(&self) -> Result<Option<DeviceState>, tonus_ipc::Error> {
        self.state.latest_slot(self.slot())
    }

    /// The trainer's newest command since the last call, if any.
    pub fn command(&self) -> Result<Option<MotorCommand>, tonus_ipc::Error> {
        self.command.latest_slot(self.slot())
    }

    /// The trainer's newest reference since the last call, if any.
    pub fn reference(&self) -> Result<Option<BehaviourRef>, tonus_ipc::Error> {
        self.reference.latest_slot(self.slot())
    }

    /// A buffered reader of the trainer's every state (as many as the
    /// group's topic keeps, [`tonus_ipc::group_depth`]), for a reader that
    /// must see each one.
    pub fn every_state(&self) -> Result<SlotBuffer<DeviceState>, tonus_ipc::Error> {
        Ok(SlotBuffer {
            sub: self.leader.group_subscriber(
                &self.node,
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
        let leader = self.leader.clone();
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
