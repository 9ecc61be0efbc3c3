//! Watching a session without ever slowing it: every read is of a topic's
//! latest value, so a loop never waits for an observer, however slow.
//! `tonus top`, the station, the soak and the benches read trainers through
//! these.

use crate::slots::{GroupPorts, Slots};
use std::collections::BTreeMap;
use tonus_ipc::{Namespace, Node, Subscriber, topics};
use tonus_messages::{
    BehaviourRef, DeviceState, HostStatus, MAX_JOINTS, MotorCommand, SessionStatus, read_str,
};

/// What an observer last read of a trainer (each `None` until its first).
#[derive(Debug, Clone, Copy, Default)]
pub struct Observed {
    /// The driver's newest state.
    pub state: Option<DeviceState>,
    /// The controller's newest command.
    pub command: Option<MotorCommand>,
    /// The behaviour host's newest reference.
    pub reference: Option<BehaviourRef>,
    /// The behaviour host's newest status (what it runs).
    pub host: Option<HostStatus>,
    /// The busiest joint: the one whose estimated effort has been largest
    /// since the observer opened (the one a single trace shows).
    pub joint: usize,
}

impl Observed {
    /// The loop period from the newest state's device time, s (1 ms until
    /// a state has a cycle behind it).
    pub fn period_s(&self) -> f64 {
        match self.state {
            Some(s) if s.seq > 0 => s.time_ns as f64 * 1e-9 / s.seq as f64,
            _ => 1e-3,
        }
    }
}

/// One trainer's latest values.
pub struct TrainerObserver {
    ns: Namespace,
    // Ports before their node (fields drop in order). The state, command
    // and reference are the trainer's slots of its group's samples.
    slots: Slots,
    host: Subscriber<HostStatus>,
    node: Node,
    seen: Observed,
    peak: [f64; MAX_JOINTS],
}

impl TrainerObserver {
    /// Opens trainer `id` of the session in namespace `base`; `who` names
    /// the observer's node (`top`, `station`).
    pub fn open(base: &str, id: &str, who: &str) -> Result<Self, tonus_ipc::Error> {
        let ns = Namespace::trainer(base, id)?;
        let node = ns.node(&format!("{who}-{}", std::process::id()))?;
        Ok(Self {
            slots: Slots::new(&ns, &node, &format!("{who}-{}", std::process::id()))?,
            host: ns.subscriber(&node, topics::STATUS_BEHAVIOUR_HOST)?,
            node,
            ns,
            seen: Observed::default(),
            peak: [0.0; MAX_JOINTS],
        })
    }

    /// The trainer's namespace.
    pub fn namespace(&self) -> &Namespace {
        &self.ns
    }

    /// The node, for an observer that opens more ports beside these.
    pub fn node(&self) -> &Node {
        &self.node
    }

    /// The group's ports and the trainer's slot, once its driver said where
    /// they are (waiting up to `within`): for an observer that reads every
    /// state itself (the fault harness's huge-command check).
    pub fn group(&mut self, within: std::time::Duration) -> Option<&GroupPorts> {
        self.slots.wait(within)
    }

    /// Reads every topic's latest value (a topic that cannot be read keeps
    /// what was read before) and returns what is known.
    pub fn sample(&mut self) -> &Observed {
        let (state, command, reference) = match self.slots.ports() {
            Some(g) => (
                g.state().ok().flatten(),
                g.command().ok().flatten(),
                g.reference().ok().flatten(),
            ),
            None => (None, None, None),
        };
        if let Some(s) = state {
            self.seen.state = Some(s);
        }
        if let Some(c) = command {
            let n = (c.joints as usize).clamp(1, MAX_JOINTS);
            for (p, e) in self.peak.iter_mut().zip(&c.estimated_effort).take(n) {
                *p = p.max(e.abs());
            }
            self.seen.joint = (0..n)
                .max_by(|a, b| self.peak[*a].total_cmp(&self.peak[*b]))
                .unwrap_or(0);
            self.seen.command = Some(c);
        }
        if let Some(r) = reference {
            self.seen.reference = Some(r);
        }
        if let Ok(Some(h)) = self.host.latest() {
            self.seen.host = Some(h);
        }
        &self.seen
    }

    /// What the last [`sample`](Self::sample) knew.
    pub fn observed(&self) -> &Observed {
        &self.seen
    }

    /// Closes the ports and removes what is left of the namespace when no
    /// other node lives in it (a session that ended while we watched could
    /// not remove it itself).
    pub fn close(self) {
        let ns = self.ns.clone();
        let leader = self.slots.leader();
        drop(self);
        ns.remove_leftovers();
        if let Some(l) = leader {
            l.remove_leftovers();
        }
    }
}

/// A session's status and every trainer it lists.
pub struct SessionObserver {
    base: String,
    who: String,
    ns: Namespace,
    status: Subscriber<SessionStatus>,
    _node: Node,
    last: Option<SessionStatus>,
    trainers: BTreeMap<String, TrainerObserver>,
}

impl SessionObserver {
    /// Opens the session in namespace `base`, if its supervisor is alive.
    pub fn open(base: &str, who: &str) -> Option<Self> {
        if !crate::is_running(base) {
            return None;
        }
        let ns = Namespace::host(base).ok()?;
        let node = ns.node(&format!("{who}-{}", std::process::id())).ok()?;
        let status = ns.subscriber(&node, topics::SESSION_STATUS).ok()?;
        Some(Self {
            base: base.to_string(),
            who: who.to_string(),
            ns,
            status,
            _node: node,
            last: None,
            trainers: BTreeMap::new(),
        })
    }

    /// Reads the status and every trainer's latest values; opens the
    /// trainers the status lists (and closes the ones it no longer does).
    pub fn sample(&mut self) {
        if let Ok(Some(s)) = self.status.latest() {
            self.last = Some(s);
        }
        let Some(s) = &self.last else { return };
        let ids: Vec<String> = s.listed().iter().map(|t| read_str(&t.id)).collect();
        let gone: Vec<String> = self
            .trainers
            .keys()
            .filter(|id| !ids.contains(id))
            .cloned()
            .collect();
        for id in gone {
            if let Some(t) = self.trainers.remove(&id) {
                t.close();
            }
        }
        for id in &ids {
            if !self.trainers.contains_key(id)
                && let Ok(t) = TrainerObserver::open(&self.base, id, &self.who)
            {
                self.trainers.insert(id.clone(), t);
            }
        }
        for t in self.trainers.values_mut() {
            t.sample();
        }
    }

    /// The namespace base.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// The newest status.
    pub fn status(&self) -> Option<&SessionStatus> {
        self.last.as_ref()
    }

    /// The trainers, by id.
    pub fn trainers(&self) -> &BTreeMap<String, TrainerObserver> {
        &self.trainers
    }

    /// The trainers, by id, to sample or extend.
    pub fn trainers_mut(&mut self) -> &mut BTreeMap<String, TrainerObserver> {
        &mut self.trainers
    }

    /// Lets go of the session's namespaces and removes what is left of them
    /// where no other node lives.
    pub fn close(self) {
        let Self {
            ns,
            status,
            _node,
            trainers,
            ..
        } = self;
        for (_, t) in trainers {
            t.close();
        }
        drop(status);
        drop(_node);
        ns.remove_leftovers();
    }
}
