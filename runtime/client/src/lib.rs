//! A client of a running session: its status, and per trainer e-stop,
//! release, restart and swap, on ports it keeps open.
//!
//! `tonus status`, `tonus estop`, `tonus restart`, `tonus swap`, the station,
//! the Zenoh bridge, the protocols and the benches all go through
//! [`Session`]. A session client opens a trainer's ports the first time it
//! is asked about that trainer and keeps them: an e-stop from a long-lived
//! client (the station's) is one publish, one wake-up and the driver's next
//! cycle, with no node to create and no connection for the driver's loop to
//! make. A short-lived one (`tonus estop`) pays for its node once.
//!
//! While a client lives, its nodes keep the session's namespaces in
//! `/dev/shm`; it removes what is left of them when it is dropped or told to
//! [`Session::let_go`], once no other node lives there.
//!
//! Ports are not `Send` (iceoryx2's), so a client lives on one thread.

use anyhow::{Context, bail};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, Node, RungPublisher, Subscriber, next_response, topics};
use tonus_messages::{
    DeviceState, DriverControl, DriverRequest, DriverState, SessionStatus, SupervisorRequest,
    SupervisorResponse, SwapRequest, SwapResponse, SwapStatus, TrainerStatus, read_str, write_str,
};

pub mod observe;
pub mod report;
pub mod slots;
pub mod swap;

pub use observe::{Observed, SessionObserver, TrainerObserver};
pub use slots::{GroupPorts, SlotBuffer, Slots};
pub use swap::Outcome;

/// How long an e-stop or a release waits for the driver to show it took it.
pub const CONFIRM_WITHIN: Duration = Duration::from_millis(500);

/// How long a request looks for a trainer's driver before it says there is
/// none (one listing of the nodes can miss a node another process is
/// touching; an e-stop must not fail on that).
const DRIVER_LOOKUP: Duration = Duration::from_millis(500);

/// A client of the session in one namespace (its `--namespace` base).
pub struct Session {
    base: String,
    host: Namespace,
    /// `None` only while the client is dropped.
    ports: Option<HostPorts>,
    /// The newest status read (a latest-value read returns only what is
    /// new since the last one).
    last_status: Option<SessionStatus>,
    trainers: BTreeMap<String, Trainer>,
}

/// The session's own ports, in the host namespace.
struct HostPorts {
    // Ports before the node they were opened on (fields drop in order).
    status: Subscriber<SessionStatus>,
    supervisor: tonus_ipc::Client<SupervisorRequest, SupervisorResponse>,
    _node: Node,
}

/// One trainer's ports.
struct Trainer {
    ns: Namespace,
    /// Its slot of the group's states.
    state: Slots,
    control: RungPublisher<DriverControl>,
    /// Opened at the first swap (a behaviour host serves few clients).
    swap: Option<tonus_ipc::Client<SwapRequest, SwapResponse>>,
    node: Node,
}

impl Trainer {
    /// The trainer's newest state since the last read, if any (its seat
    /// looked for up to [`DRIVER_LOOKUP`] the first time).
    fn state(&mut self) -> anyhow::Result<Option<DeviceState>> {
        match self.state.wait(DRIVER_LOOKUP) {
            Some(g) => Ok(g.state()?),
            None => Ok(None),
        }
    }
}

/// An e-stop the driver took.
#[derive(Debug, Clone, Copy)]
pub struct Estopped {
    /// The driver's process.
    pub driver_pid: u32,
    /// The first state this client read that shows it (its `seq`).
    pub state_seq: u64,
    /// From the request to the driver taking it (the cycle that turned the
    /// output off), on the host's monotonic clock, s: the driver's own
    /// stamp, however late this client read the state.
    pub latency_s: f64,
}

/// What a release did.
#[derive(Debug, Clone, PartialEq)]
pub enum Released {
    /// The driver left its latch; the output ramps back on.
    Released {
        /// The driver's process.
        driver_pid: u32,
    },
    /// The output was on: nothing to release.
    NotStopped,
}

/// A node name unique on this host.
fn node_name(what: &str) -> String {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("{what}-{}-{n}", std::process::id())
}

/// Whether the states a driver publishes show that it took an e-stop sent
/// as request `seq`: every state names the last request its driver took
/// (`control_seq`), so the answer is the first latched state naming this
/// one or a later one. A latch from before (a watchdog trip, say) names an
/// older request, and is not the answer.
#[derive(Debug, Clone, Copy)]
struct Confirm {
    seq: u64,
}

impl Confirm {
    fn new(seq: u64) -> Self {
        Self { seq }
    }

    /// Looks at the newest state; true once it shows the e-stop.
    fn shows_estop(&self, s: &DeviceState) -> bool {
        s.control_seq >= self.seq && latched(s)
    }
}

fn latched(s: &DeviceState) -> bool {
    DriverState::from_u32(s.driver_state) == DriverState::FaultLatched
}

/// Whether the supervisor of namespace `base` is alive.
pub fn is_running(base: &str) -> bool {
    Namespace::host(base).is_ok_and(|h| {
        h.live_node_pids()
            .iter()
            .any(|(name, _)| name == "supervisor")
    })
}

impl Session {
    /// A client of the session running in namespace `base`; an error when
    /// none runs there.
    pub fn connect(base: &str) -> anyhow::Result<Self> {
        let host = Namespace::host(base)?;
        if !is_running(base) {
            bail!("no session is running in namespace {base}");
        }
        let node = host.node(&node_name("client"))?;
        let ports = HostPorts {
            status: host.subscriber(&node, topics::SESSION_STATUS)?,
            supervisor: host.client(&node, topics::CONTROL_SUPERVISOR)?,
            _node: node,
        };
        Ok(Self {
            ports: Some(ports),
            last_status: None,
            host,
            base: base.to_string(),
            trainers: BTreeMap::new(),
        })
    }

    /// The namespace base.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// Whether the session's supervisor is still alive (lists the
    /// namespace's nodes: not for every cycle of a loop).
    pub fn is_running(&self) -> bool {
        is_running(&self.base)
    }

    fn ports(&self) -> anyhow::Result<&HostPorts> {
        self.ports.as_ref().context("the session client is closed")
    }

    /// The session's newest status (the supervisor publishes it ten times
    /// a second), waiting up to `timeout` for the first.
    pub fn status(&mut self, timeout: Duration) -> anyhow::Result<SessionStatus> {
        let start = Instant::now();
        loop {
            if let Some(s) = self.ports()?.status.latest()? {
                self.last_status = Some(s);
            }
            if let Some(s) = self.last_status {
                return Ok(s);
            }
            if start.elapsed() > timeout {
                bail!(
                    "the session in namespace {} published no status within {timeout:?}",
                    self.base
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Trainer `id`'s entry in the newest status (waiting up to a second
    /// for one).
    pub fn trainer_status(&mut self, id: &str) -> anyhow::Result<TrainerStatus> {
        let s = self.status(Duration::from_secs(1))?;
        s.listed()
            .iter()
            .find(|t| read_str(&t.id) == id)
            .copied()
            .with_context(|| format!("the session in namespace {} has no trainer {id}", self.base))
    }

    /// Trainer `id`'s ports, opened the first time.
    fn trainer(&mut self, id: &str) -> anyhow::Result<&mut Trainer> {
        if !self.trainers.contains_key(id) {
            let ns = Namespace::trainer(&self.base, id)?;
            if ns.live_pid_of("driver", DRIVER_LOOKUP).is_none() {
                bail!(
                    "trainer {id} has no running driver in namespace {}",
                    ns.prefix()
                );
            }
            let node = ns.node(&node_name("client"))?;
            let t = Trainer {
                state: Slots::new(&ns, &node, &node_name("client"))?,
                control: ns.rung_publisher(&node, topics::CONTROL_DRIVER)?,
                swap: None,
                node,
                ns,
            };
            self.trainers.insert(id.to_string(), t);
        }
        self.trainers
            .get_mut(id)
            .context("a trainer's ports just opened are gone")
    }

    /// Opens the ports of every trainer the newest status lists (those
    /// whose driver runs), so that the first request to each costs no more
    /// than the next: for a client that waits for requests.
    pub fn open_all(&mut self) {
        let Ok(s) = self.status(Duration::ZERO) else {
            return;
        };
        for t in s.listed() {
            let _ = self.trainer(&read_str(&t.id));
        }
    }

    /// Trainer `id`'s newest state, if its driver published one.
    pub fn state(&mut self, id: &str) -> anyhow::Result<Option<DeviceState>> {
        self.trainer(id)?.state()
    }

    /// E-stops trainer `id` and waits until its driver shows it took it.
    pub fn estop(&mut self, id: &str) -> anyhow::Result<Estopped> {
        self.estop_all(&[id])
            .pop()
            .context("no answer for the trainer")?
    }

    /// E-stops every trainer of `ids` at once (all requests first, then
    /// the confirmations), each answered on its own.
    pub fn estop_all(&mut self, ids: &[&str]) -> Vec<anyhow::Result<Estopped>> {
        let sent: Vec<anyhow::Result<u64>> = ids
            .iter()
            .map(|id| self.request(id, DriverRequest::EStop))
            .collect();
        // Every request is out before anything else is asked.
        let pids: BTreeMap<String, u32> = self
            .status(Duration::from_millis(200))
            .map(|s| {
                s.listed()
                    .iter()
                    .map(|t| (read_str(&t.id), t.pids[0]))
                    .collect()
            })
            .unwrap_or_default();
        let mut out: Vec<Option<anyhow::Result<Estopped>>> = sent
            .iter()
            .map(|s| s.as_ref().err().map(|e| Err(anyhow::anyhow!("{e:#}"))))
            .collect();
        let confirm: Vec<Option<Confirm>> = sent
            .iter()
            .map(|s| s.as_ref().ok().map(|&ns| Confirm::new(ns)))
            .collect();
        let started = Instant::now();
        while out.iter().any(Option::is_none) {
            for (i, id) in ids.iter().enumerate() {
                let (Some(c), None) = (&confirm[i], &out[i]) else {
                    continue;
                };
                let state = match self.trainer(id).map(|t| t.state()) {
                    Ok(Ok(s)) => s,
                    Ok(Err(e)) => {
                        out[i] = Some(Err(e));
                        continue;
                    }
                    Err(e) => {
                        out[i] = Some(Err(e));
                        continue;
                    }
                };
                if let Some(s) = state
                    && c.shows_estop(&s)
                {
                    out[i] = Some(Ok(Estopped {
                        driver_pid: pids.get(*id).copied().unwrap_or(0),
                        state_seq: s.seq,
                        latency_s: s.control_mono_ns.saturating_sub(c.seq) as f64 * 1e-9,
                    }));
                }
            }
            if started.elapsed() > CONFIRM_WITHIN {
                for (i, o) in out.iter_mut().enumerate() {
                    if o.is_none() {
                        *o = Some(Err(anyhow::anyhow!(
                            "the driver of {} did not show the e-stop within {CONFIRM_WITHIN:?}: its output may still be on",
                            ids[i]
                        )));
                    }
                }
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        out.into_iter().flatten().collect()
    }

    /// Sends `request` to trainer `id`'s driver, stamped now; its `seq`,
    /// which is when it was sent (monotonic ns): the driver's states name
    /// it as `control_seq` once it took it. The driver reads its requests
    /// at the start of every cycle, in real time and in lockstep alike (a
    /// wake-up would only make it look for commands again).
    fn request(&mut self, id: &str, request: DriverRequest) -> anyhow::Result<u64> {
        let t = self.trainer(id)?;
        let now = monotonic_ns();
        t.control.publish(&DriverControl {
            seq: now,
            sent_mono_ns: now,
            request: request as u32,
            reserved: 0,
        })?;
        Ok(now)
    }

    /// Releases trainer `id`'s latch (an e-stop's or a fault's) and waits
    /// until the output ramps back on.
    pub fn release(&mut self, id: &str) -> anyhow::Result<Released> {
        let driver_pid = self.trainer_status(id).map_or(0, |t| t.pids[0]);
        let started = Instant::now();
        let first = loop {
            if let Some(s) = self.state(id)? {
                break s;
            }
            if started.elapsed() > Duration::from_secs(2) {
                bail!("no state from the driver of {id} within 2 s");
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        if !latched(&first) {
            return Ok(Released::NotStopped);
        }
        let seq = self.request(id, DriverRequest::Enable)?;
        let started = Instant::now();
        while started.elapsed() < Duration::from_secs(2) {
            if let Some(s) = self.state(id)?
                && s.control_seq >= seq
                && !latched(&s)
            {
                return Ok(Released::Released { driver_pid });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        bail!("the driver of {id} did not leave its latch within 2 s");
    }

    /// Asks the supervisor to restart trainer `id`'s `role`; whether it did,
    /// and its answer.
    pub fn restart(&self, id: &str, role: &str) -> anyhow::Result<(bool, String)> {
        let mut req = SupervisorRequest::default();
        write_str(&mut req.trainer, id);
        write_str(&mut req.role, role);
        let pending = self.ports()?.supervisor.send(req)?;
        let start = Instant::now();
        loop {
            if let Some(r) = next_response(&pending)? {
                return Ok((r.ok == 1, read_str(&r.message)));
            }
            if start.elapsed() > Duration::from_secs(5) {
                bail!("the supervisor did not answer");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Sends a swap request to trainer `id`'s behaviour host and follows it
    /// to its end (took over, failed or refused), up to `timeout`.
    pub fn swap(
        &mut self,
        id: &str,
        req: SwapRequest,
        timeout: Duration,
    ) -> anyhow::Result<Outcome> {
        let t = self.trainer(id)?;
        let client = match &mut t.swap {
            Some(c) => c,
            empty => empty.insert(t.ns.client(&t.node, topics::CONTROL_BEHAVIOUR)?),
        };
        let started = Instant::now();
        let mut pending = None;
        let mut answered = false;
        loop {
            if tonus_ipc::signals::stop_requested() {
                bail!("stopped by a signal before the swap ended");
            }
            if started.elapsed() > timeout {
                bail!(
                    "{} from trainer {id} within {timeout:?}",
                    match (&pending, answered) {
                        (None, _) => "no behaviour host took the swap request",
                        (Some(_), false) => "no answer",
                        (Some(_), true) => "no takeover",
                    }
                );
            }
            // A request that reached no behaviour host (its server not
            // connected yet, as while a host restarts or still opens its
            // trainers' services, or no longer) is with nobody: sent again.
            let Some(p) = &pending else {
                pending = client
                    .send_to_a_server(req)
                    .context("sending the swap request")?;
                if pending.is_none() {
                    std::thread::sleep(Duration::from_millis(10));
                }
                continue;
            };
            match next_response(p)? {
                Some(r) => {
                    answered = true;
                    if SwapStatus::from_u32(r.status) != Some(SwapStatus::Accepted) {
                        return Ok(Outcome {
                            last: r,
                            wall: started.elapsed(),
                        });
                    }
                }
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }

    /// Closes every trainer's ports and removes what the session left of
    /// their namespaces (only where no node lives any more).
    pub fn let_go(&mut self) {
        for (_, t) in std::mem::take(&mut self.trainers) {
            let ns = t.ns.clone();
            drop(t);
            ns.remove_leftovers();
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.let_go();
        drop(self.ports.take());
        self.host.remove_leftovers();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64, control_seq: u64, driver: DriverState) -> DeviceState {
        DeviceState {
            seq,
            control_seq,
            driver_state: driver as u32,
            ..DeviceState::default()
        }
    }

    #[test]
    fn a_latch_from_before_the_request_was_taken_is_not_the_answer() {
        let c = Confirm::new(1_000);
        // Latched (a watchdog trip, say) by a driver that has not taken the
        // request yet: the last one it took is older.
        assert!(!c.shows_estop(&state(8, 0, DriverState::FaultLatched)));
        assert!(!c.shows_estop(&state(9, 900, DriverState::FaultLatched)));
        // The cycle that took it.
        assert!(c.shows_estop(&state(10, 1_000, DriverState::FaultLatched)));
        // A later e-stop taken in its place (two between two cycles) also
        // latched it.
        assert!(c.shows_estop(&state(11, 1_200, DriverState::FaultLatched)));
    }

    #[test]
    fn an_output_still_on_after_the_request_is_not_an_estop() {
        let c = Confirm::new(1_000);
        assert!(!c.shows_estop(&state(10, 1_000, DriverState::Active)));
        assert!(!c.shows_estop(&state(10, 1_000, DriverState::Enabling)));
        // A release taken after it: the output is back on.
        assert!(!c.shows_estop(&state(12, 1_500, DriverState::Enabling)));
    }
}
