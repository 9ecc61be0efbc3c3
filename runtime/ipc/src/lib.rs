//! A trainer's namespace on iceoryx2.
//!
//! ```no_run
//! use tonus_ipc::{Namespace, topics};
//! use tonus_messages::DeviceState;
//!
//! # fn main() -> Result<(), tonus_ipc::Error> {
//! let ns = Namespace::trainer("tonus", "elbow-1")?; // prefix "tonus.elbow-1."
//! let node = ns.node("driver")?;
//! // A group of one trainer: a GroupPublisher<DeviceState>, one slot.
//! let states = ns.group_publisher(&node, topics::STATE, 1)?;
//! let wake = ns.notifier(topics::WAKE_CONTROLLER)?;
//! states.publish(&[DeviceState::default()], 0b1)?;
//! wake.notify();
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]

pub mod clock;
pub mod floor;
pub mod group;
mod service;
pub mod signals;
pub mod wake;

use core::fmt;
use core::marker::PhantomData;
use core::time::Duration;
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use tonus_realtime::alloc::port_operation;

/// The bound of every payload (`#[derive(ZeroCopySend)]` in tonus-messages).
pub use iceoryx2::prelude::ZeroCopySend;

pub use group::{GroupPublisher, GroupSample, GroupSubscriber, GroupTopic, group_depth};
/// The iceoryx2 service type every tonus process uses.
pub use service::Service;
/// A node of a tonus process.
pub type Node = iceoryx2::node::Node<Service>;

/// A publish-subscribe topic and the payload it carries: a port opened on
/// it has that type, so a topic's name is never paired with another payload.
pub struct Topic<T> {
    name: &'static str,
    _payload: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    /// The topic `name`, carrying `T`.
    pub const fn new(name: &'static str) -> Self {
        Self {
            name,
            _payload: PhantomData,
        }
    }

    /// Its name (under a namespace's prefix).
    pub const fn name(&self) -> &'static str {
        self.name
    }
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Topic<T> {}

/// A request-response service and its request and response types.
pub struct RequestTopic<Req, Resp> {
    name: &'static str,
    _payload: PhantomData<fn() -> (Req, Resp)>,
}

impl<Req, Resp> RequestTopic<Req, Resp> {
    /// The service `name`: `Req` asked, `Resp` answered.
    pub const fn new(name: &'static str) -> Self {
        Self {
            name,
            _payload: PhantomData,
        }
    }

    /// Its name (under a namespace's prefix).
    pub const fn name(&self) -> &'static str {
        self.name
    }
}

impl<Req, Resp> Clone for RequestTopic<Req, Resp> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<Req, Resp> Copy for RequestTopic<Req, Resp> {}

/// A trainer's services (each lives under the trainer's prefix), each with
/// the payload it carries; the wake-up events carry none.
pub mod topics {
    use super::{GroupTopic, RequestTopic, Topic};
    use tonus_messages::{
        BehaviourRef, DeviceState, DriverControl, Heartbeat, HostEvent, HostStatus, MotorCommand,
        Seat, SessionStatus, SupervisorRequest, SupervisorResponse, SwapRequest, SwapResponse,
    };

    /// Driver → controller, behaviour host: the group's states, one sample
    /// per cycle (in the leader's namespace; [`crate::group`]).
    pub const STATE: GroupTopic<DeviceState> = GroupTopic::new("tonus/group/state");
    /// Behaviour host → controller: the group's references.
    pub const REFERENCE: GroupTopic<BehaviourRef> = GroupTopic::new("tonus/group/reference");
    /// Controller → driver: the group's commands.
    pub const COMMAND: GroupTopic<MotorCommand> = GroupTopic::new("tonus/group/command");
    /// Where the trainer's values are in its group's samples, published by
    /// its driver with every heartbeat (in the trainer's own namespace).
    pub const SEAT: Topic<Seat> = Topic::new("tonus/seat");
    /// The driver's heartbeat.
    pub const HEARTBEAT_DRIVER: Topic<Heartbeat> = Topic::new("tonus/heartbeat/driver");
    /// The controller's heartbeat.
    pub const HEARTBEAT_CONTROLLER: Topic<Heartbeat> = Topic::new("tonus/heartbeat/controller");
    /// The behaviour host's heartbeat.
    pub const HEARTBEAT_BEHAVIOUR_HOST: Topic<Heartbeat> =
        Topic::new("tonus/heartbeat/behaviour-host");
    /// The recorder's heartbeat (`last_state_seq`: the newest state written).
    pub const HEARTBEAT_RECORDER: Topic<Heartbeat> = Topic::new("tonus/heartbeat/recorder");
    /// Event: a new state or reference for the controller.
    pub const WAKE_CONTROLLER: &str = "tonus/wake/controller";
    /// Event: a new state (or a request) for the behaviour host.
    pub const WAKE_BEHAVIOUR_HOST: &str = "tonus/wake/behaviour-host";
    /// Event: a new command for the driver.
    pub const WAKE_DRIVER: &str = "tonus/wake/driver";
    /// Swaps, served by the behaviour host: one request, a stream of answers.
    pub const CONTROL_BEHAVIOUR: RequestTopic<SwapRequest, SwapResponse> =
        RequestTopic::new("tonus/control/behaviour");
    /// The behaviour host's status.
    pub const STATUS_BEHAVIOUR_HOST: Topic<HostStatus> = Topic::new("tonus/status/behaviour-host");
    /// The behaviour host's events, one sample per event.
    pub const EVENTS_BEHAVIOUR_HOST: Topic<HostEvent> = Topic::new("tonus/events/behaviour-host");
    /// E-stop and re-enable requests to the driver.
    pub const CONTROL_DRIVER: Topic<DriverControl> = Topic::new("tonus/control/driver");
    /// Host namespace: the running supervisor's status.
    pub const SESSION_STATUS: Topic<SessionStatus> = Topic::new("tonus/session/status");
    /// Host namespace: requests to the supervisor (restart a role).
    pub const CONTROL_SUPERVISOR: RequestTopic<SupervisorRequest, SupervisorResponse> =
        RequestTopic::new("tonus/control/supervisor");
}

/// What went wrong in the IPC layer, with the service it concerns.
#[derive(Debug)]
pub struct Error(String);

impl Error {
    fn new(what: impl fmt::Display, detail: impl fmt::Debug) -> Self {
        Self(format!("{what}: {detail:?}"))
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Error {}

/// How many subscribers a topic admits (roles, recorder, external readers).
const MAX_SUBSCRIBERS: usize = 16;
/// How many publishers a topic admits (a restarted role may overlap its predecessor).
const MAX_PUBLISHERS: usize = 4;
/// How many nodes may open one service.
const MAX_NODES: usize = 24;
/// How often a request-response service that another process is creating
/// is asked again, 20 ms apart: a second in all.
const CREATION_RETRIES: u32 = 50;

/// A trainer's (or the host's) iceoryx2 namespace: a config prefix under which
/// every shared-memory file of its services is created.
#[derive(Clone)]
pub struct Namespace {
    prefix: String,
    config: Config,
}

impl fmt::Debug for Namespace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Namespace")
            .field("prefix", &self.prefix)
            .finish()
    }
}

/// The longest namespace base.
pub const MAX_BASE_LEN: usize = 48;

/// The id no trainer may take: it names the host's own namespace.
pub const HOST_ID: &str = "host";

/// Checks a namespace base: 1 to [`MAX_BASE_LEN`] letters, digits, '_' or '-'.
///
/// Namespaces are `<base>.<id>.`: neither a base nor a trainer id holds a
/// '.', so the first two dots of any file name in `/dev/shm` tell whose it
/// is, and no namespace is a prefix of another's (`a_` and `a_b_` were).
pub fn check_base(base: &str) -> Result<(), Error> {
    if base.is_empty()
        || base.len() > MAX_BASE_LEN
        || !base
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        return Err(Error(format!(
            "namespace {base:?} must be 1-{MAX_BASE_LEN} letters, digits, '_' or '-' (for example \"tonus\" or \"lab-2\")"
        )));
    }
    Ok(())
}

impl Namespace {
    /// The namespace of trainer `id` under the host prefix `base` (for
    /// example `tonus`): the config prefix `<base>.<id>.`.
    pub fn trainer(base: &str, id: &str) -> Result<Self, Error> {
        check_base(base)?;
        if id.is_empty() || id.contains('.') {
            return Err(Error(format!(
                "trainer id {id:?} may not be empty or hold a '.'"
            )));
        }
        Self::with_prefix(&format!("{base}.{id}."))
    }

    /// The host-wide namespace of a session (control requests, discovery):
    /// `<base>.host.`.
    pub fn host(base: &str) -> Result<Self, Error> {
        Self::trainer(base, HOST_ID)
    }

    /// A namespace with an explicit prefix.
    pub fn with_prefix(prefix: &str) -> Result<Self, Error> {
        if prefix.is_empty()
            || !prefix
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
        {
            return Err(Error(format!(
                "namespace prefix {prefix:?} may hold only letters, digits, '_', '-' and '.'"
            )));
        }
        let mut config = Config::default();
        config.global.prefix = prefix
            .try_into()
            .map_err(|e| Error::new(format!("namespace prefix {prefix:?}"), e))?;
        Ok(Self {
            prefix: prefix.to_string(),
            config,
        })
    }

    /// The config prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 config of this namespace.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Creates a node in this namespace; tonus handles signals itself, so the
    /// node never installs handlers.
    pub fn node(&self, name: &str) -> Result<Node, Error> {
        self.node_of(name, &self.config)
    }

    /// A node of a session's role (driver, controller, behaviour host,
    /// recorder). Unlike [`Namespace::node`] it does not look for dead
    /// nodes to clean when it is made or dropped: iceoryx2 then lists every
    /// node of every namespace on the host, so that a group of 64, one
    /// node per trainer, made 64 listings of hundreds of files at its start
    /// (the behaviour host's control thread spent 170 ms of CPU a second on
    /// it for 10 s while the loop ran) and as many at its end. The
    /// supervisor cleans a namespace's dead nodes itself: before a run
    /// opens it, when one of its roles failed, and before it starts a
    /// role again.
    pub fn role_node(&self, name: &str) -> Result<Node, Error> {
        let mut config = self.config.clone();
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        self.node_of(name, &config)
    }

    /// A node named `name` with `config` (this namespace's prefix).
    fn node_of(&self, name: &str, config: &Config) -> Result<Node, Error> {
        let node_name: NodeName = name
            .try_into()
            .map_err(|e| Error::new(format!("node name {name:?}"), e))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Service>()
            .map_err(|e| Error::new(format!("node {name} in {}", self.prefix), e))
    }

    fn service_name(name: &str) -> Result<ServiceName, Error> {
        name.try_into()
            .map_err(|e| Error::new(format!("service name {name:?}"), e))
    }

    fn pubsub<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        name: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Service, T, ()>,
        Error,
    > {
        node.service_builder(&Self::service_name(name)?)
            .publish_subscribe::<T>()
            .history_size(1)
            .subscriber_max_buffer_size(max_buffer(name))
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| Error::new(format!("topic {name} in {}", self.prefix), e))
    }

    /// A latest-value publisher on `topic`.
    pub fn publisher<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        topic: Topic<T>,
    ) -> Result<Publisher<T>, Error> {
        let name = topic.name();
        let port = self
            .pubsub::<T>(node, name)?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| Error::new(format!("publisher on {name}"), e))?;
        Ok(Publisher {
            port,
            name: name.to_string(),
        })
    }

    /// A subscriber that keeps up to `depth` values of topic `name` (at most
    /// [`RECORD_DEPTH`]; see [`max_buffer`]), for a reader that must see every
    /// one: read them with [`Subscriber::drain`].
    pub fn buffered_subscriber<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        topic: Topic<T>,
        depth: usize,
    ) -> Result<Subscriber<T>, Error> {
        let name = topic.name();
        let port = self
            .pubsub::<T>(node, name)?
            .subscriber_builder()
            .buffer_size(depth.clamp(1, max_buffer(name)))
            .create()
            .map_err(|e| Error::new(format!("buffered subscriber on {name}"), e))?;
        Ok(Subscriber {
            port,
            name: name.to_string(),
            single: false,
            _t: PhantomData,
        })
    }

    /// A latest-value subscriber on `topic`.
    pub fn subscriber<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        topic: Topic<T>,
    ) -> Result<Subscriber<T>, Error> {
        let name = topic.name();
        let port = self
            .pubsub::<T>(node, name)?
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| Error::new(format!("subscriber on {name}"), e))?;
        Ok(Subscriber {
            port,
            name: name.to_string(),
            single: true,
            _t: PhantomData,
        })
    }

    /// A publisher on `topic` that rings its doorbell ([`RungPublisher`]).
    pub fn rung_publisher<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        topic: Topic<T>,
    ) -> Result<RungPublisher<T>, Error> {
        Ok(RungPublisher {
            publisher: self.publisher(node, topic)?,
            bell: self.notifier(&bell_of(topic.name()))?,
        })
    }

    /// A latest-value subscriber of `topic` that reads it when its doorbell
    /// rang ([`RungSubscriber`]); rings before it are not its.
    pub fn rung_subscriber<T: ZeroCopySend + fmt::Debug + Copy + 'static>(
        &self,
        node: &Node,
        topic: Topic<T>,
    ) -> Result<RungSubscriber<T>, Error> {
        Ok(RungSubscriber {
            subscriber: self.subscriber(node, topic)?,
            bell: self.listener(&bell_of(topic.name()))?,
        })
    }

    /// A notifier for the wake-up event `name` (a futex: [`wake`]).
    pub fn notifier(&self, name: &str) -> Result<Wake, Error> {
        let file = wake::file_name(&self.prefix, name);
        wake::FutexNotifier::open(&file)
            .map(|port| Wake { port })
            .map_err(|e| Error(format!("notifier on {name} ({file}): {e}")))
    }

    /// A listener for the wake-up event `name` (a futex: [`wake`]).
    pub fn listener(&self, name: &str) -> Result<WakeListener, Error> {
        let file = wake::file_name(&self.prefix, name);
        wake::FutexListener::open(&file)
            .map(|port| WakeListener { port })
            .map_err(|e| Error(format!("listener on {name} ({file}): {e}")))
    }

    fn event(
        &self,
        node: &Node,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Service>, Error> {
        node.service_builder(&Self::service_name(name)?)
            .event()
            // A wake-up carries no id: every listener drains one event bit, not 256.
            .event_id_max_value(1)
            .max_notifiers(MAX_SUBSCRIBERS)
            .max_listeners(max_listeners(name))
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| Error::new(format!("event {name} in {}", self.prefix), e))
    }

    /// A notifier of iceoryx2's own (socket) event `name`: what the loops
    /// woke each other with before [`wake`]; `tonus bench scale` measures
    /// it beside the futex.
    pub fn socket_notifier(&self, node: &Node, name: &str) -> Result<SocketWake, Error> {
        let port = self
            .event(node, name)?
            .notifier_builder()
            .create()
            .map_err(|e| Error::new(format!("notifier on {name}"), e))?;
        Ok(SocketWake { port })
    }

    /// A listener of iceoryx2's own (socket) event `name`.
    pub fn socket_listener(&self, node: &Node, name: &str) -> Result<SocketWakeListener, Error> {
        let port = self
            .event(node, name)?
            .listener_builder()
            .create()
            .map_err(|e| Error::new(format!("listener on {name}"), e))?;
        Ok(SocketWakeListener { port })
    }

    fn request_response<Req, Resp>(
        &self,
        node: &Node,
        name: &str,
    ) -> Result<
        iceoryx2::service::port_factory::request_response::PortFactory<Service, Req, (), Resp, ()>,
        Error,
    >
    where
        Req: ZeroCopySend + fmt::Debug + Copy + 'static,
        Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
    {
        use iceoryx2::service::builder::request_response::{
            RequestResponseOpenError, RequestResponseOpenOrCreateError as E,
        };
        let service = Self::service_name(name)?;
        // A service another process is creating right now (a behaviour host
        // restarting as a swap is asked) reads as hanging in creation, or the
        // system as in flux, for a moment: asked again, it opens.
        let mut tries = 0;
        loop {
            let r = node
                .service_builder(&service)
                .request_response::<Req, Resp>()
                .max_clients(8)
                .max_servers(2)
                .max_active_requests_per_client(4)
                .max_response_buffer_size(8)
                .max_nodes(MAX_NODES)
                .open_or_create();
            match r {
                Err(
                    E::RequestResponseOpenError(RequestResponseOpenError::HangsInCreation)
                    | E::SystemInFlux,
                ) if tries < CREATION_RETRIES => {
                    tries += 1;
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
                r => {
                    return r
                        .map_err(|e| Error::new(format!("service {name} in {}", self.prefix), e));
                }
            }
        }
    }

    /// A server for requests `Req` answered with `Resp` (streams allowed).
    pub fn server<Req, Resp>(
        &self,
        node: &Node,
        topic: RequestTopic<Req, Resp>,
    ) -> Result<Server<Req, Resp>, Error>
    where
        Req: ZeroCopySend + fmt::Debug + Copy + 'static,
        Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
    {
        let name = topic.name();
        let port = self
            .request_response::<Req, Resp>(node, name)?
            .server_builder()
            .create()
            .map_err(|e| Error::new(format!("server on {name}"), e))?;
        Ok(Server {
            port,
            bell: self.listener(&bell_of(name))?,
        })
    }

    /// A client sending `Req` and receiving `Resp`.
    pub fn client<Req, Resp>(
        &self,
        node: &Node,
        topic: RequestTopic<Req, Resp>,
    ) -> Result<Client<Req, Resp>, Error>
    where
        Req: ZeroCopySend + fmt::Debug + Copy + 'static,
        Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
    {
        let name = topic.name();
        let port = self
            .request_response::<Req, Resp>(node, name)?
            .client_builder()
            .create()
            .map_err(|e| Error::new(format!("client on {name}"), e))?;
        Ok(Client {
            port,
            bell: self.notifier(&bell_of(name))?,
        })
    }

    /// Removes the resources of dead nodes in this namespace (a crashed earlier run).
    /// Returns how many were cleaned up.
    pub fn remove_dead_nodes(&self) -> usize {
        // iceoryx2 opens each service of a dead node to remove it from it,
        // and waits, without end, for a shared memory file its creator never
        // sized: a role stopped or killed while it created a service hung
        // the supervisor that cleaned up after it.
        remove_unfinished_creations(&self.prefix, UNFINISHED_AFTER);
        let mut cleaned = 0;
        let _ = iceoryx2::node::Node::<Service>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state
                && view.try_remove_stale_resources().is_ok()
            {
                cleaned += 1;
            }
            CallbackProgression::Continue
        });
        cleaned
    }

    /// Process ids of the live nodes in this namespace. A listing that
    /// fails part way (iceoryx2 gives up on the whole list when one node's
    /// monitor cannot be read, as while another process makes or removes a
    /// node) is tried again, up to three times.
    pub fn live_node_pids(&self) -> Vec<(String, u32)> {
        let mut pids = Vec::new();
        for _ in 0..3 {
            pids.clear();
            let listed = iceoryx2::node::Node::<Service>::list(&self.config, |state| {
                if let NodeState::Alive(view) = state
                    && let Some(details) = view.details()
                {
                    pids.push((
                        details.name().to_string(),
                        details.process_id().value() as u32,
                    ));
                }
                CallbackProgression::Continue
            });
            if listed.is_ok() {
                break;
            }
        }
        pids
    }

    /// The process id of the live node `name` of this namespace, looked for
    /// until `within` has passed: a node whose details another process is
    /// reading or writing at that moment may be missing from one listing.
    pub fn live_pid_of(&self, name: &str, within: std::time::Duration) -> Option<u32> {
        let start = std::time::Instant::now();
        loop {
            if let Some((_, pid)) = self.live_node_pids().into_iter().find(|(n, _)| n == name) {
                return Some(pid);
            }
            if start.elapsed() >= within {
                return None;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }

    /// Deletes the files this namespace left in `/dev/shm` once no node of it
    /// is alive; iceoryx2 keeps one management segment per prefix otherwise.
    /// Returns the number of files removed.
    pub fn remove_leftovers(&self) -> usize {
        self.remove_dead_nodes();
        if !self.live_node_pids().is_empty() {
            return 0;
        }
        remove_shm_files_with_prefix(&self.prefix)
    }
}

/// How long a creation may leave its shared memory file empty before it is
/// taken as abandoned: a live creator sizes it at once.
const UNFINISHED_AFTER: std::time::Duration = std::time::Duration::from_secs(1);

/// Removes the files in `/dev/shm` whose name starts with `prefix` that a
/// creation left unfinished: empty, not yet readable (iceoryx2 makes a
/// segment readable once initialized) and unchanged for `after`. Returns
/// how many.
fn remove_unfinished_creations(prefix: &str, after: std::time::Duration) -> usize {
    use std::os::unix::fs::PermissionsExt;
    remove_shm_files_where(prefix, |meta| {
        meta.is_file()
            && meta.len() == 0
            && meta.permissions().mode() & 0o400 == 0
            && meta
                .modified()
                .ok()
                .and_then(|m| m.elapsed().ok())
                .is_some_and(|age| age >= after)
    })
}

/// Removes every file in `/dev/shm` whose name starts with `prefix`; only
/// ever called with a whole namespace prefix that no live node holds.
fn remove_shm_files_with_prefix(prefix: &str) -> usize {
    remove_shm_files_where(prefix, |_| true)
}

/// Removes the files in `/dev/shm` whose name starts with `prefix` and
/// whose metadata `remove` accepts; returns how many.
fn remove_shm_files_where(prefix: &str, remove: impl Fn(&std::fs::Metadata) -> bool) -> usize {
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return 0;
    };
    let mut removed = 0;
    for entry in dir.flatten() {
        if entry.file_name().to_string_lossy().starts_with(prefix)
            && entry.metadata().is_ok_and(|m| remove(&m))
            && std::fs::remove_file(entry.path()).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// The namespaces that have files in `/dev/shm`, as `(base, id)` (the
/// host's id is [`HOST_ID`]), read from the file names.
pub fn namespaces_in_shm() -> std::collections::BTreeSet<(String, String)> {
    let mut out = std::collections::BTreeSet::new();
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for entry in dir.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some((base, id)) = split_file_name(&name)
                && check_base(base).is_ok()
            {
                out.insert((base.to_string(), id.to_string()));
            }
        }
    }
    out
}

/// The bases with a session's host namespace in `/dev/shm`.
pub fn session_bases() -> std::collections::BTreeSet<String> {
    namespaces_in_shm()
        .into_iter()
        .filter(|(_, id)| id == HOST_ID)
        .map(|(base, _)| base)
        .collect()
}

/// `<base>.<id>.<rest>` → `(base, id)`.
fn split_file_name(name: &str) -> Option<(&str, &str)> {
    let (base, rest) = name.split_once('.')?;
    let (id, _) = rest.split_once('.')?;
    (!base.is_empty() && !id.is_empty()).then_some((base, id))
}

/// Removes what dead namespaces left in `/dev/shm`: every namespace whose
/// base `select` selects and in which no node lives (a live one, a running
/// session's, is never touched). Returns the files removed.
pub fn remove_dead_namespaces(select: impl Fn(&str) -> bool) -> usize {
    namespaces_in_shm()
        .iter()
        .filter(|(base, _)| select(base))
        .filter_map(|(base, id)| Namespace::trainer(base, id).ok())
        .map(|ns| ns.remove_leftovers())
        .sum()
}

/// Publishes the latest value of a topic; never blocks.
pub struct Publisher<T: ZeroCopySend + fmt::Debug + Copy + 'static> {
    port: IoxPublisher<Service, T, ()>,
    name: String,
}

impl<T: ZeroCopySend + fmt::Debug + Copy + 'static> Publisher<T> {
    /// Publishes `value` (copied into shared memory; no allocation).
    pub fn publish(&self, value: &T) -> Result<(), Error> {
        let sample = port_operation(|| self.port.loan_uninit())
            .map_err(|e| Error::new(format!("loan on {}", self.name), e))?;
        port_operation(|| sample.write_payload(*value).send())
            .map_err(|e| Error::new(format!("send on {}", self.name), e))?;
        Ok(())
    }
}

/// A latest-value publisher whose every value also rings the topic's
/// doorbell (a futex counter of the namespace, as a wake-up event with
/// nobody asleep on it: one atomic add), so that a reader that looks every
/// cycle asks iceoryx2 only when something came. The driver's control
/// topic, empty in nearly every cycle of every trainer of a group, is one:
/// an empty receive costs more than the rest of a trainer's bookkeeping.
pub struct RungPublisher<T: ZeroCopySend + fmt::Debug + Copy + 'static> {
    publisher: Publisher<T>,
    bell: Wake,
}

impl<T: ZeroCopySend + fmt::Debug + Copy + 'static> RungPublisher<T> {
    /// Publishes `value`, then rings (a reader that hears the bell finds
    /// the value).
    pub fn publish(&self, value: &T) -> Result<(), Error> {
        self.publisher.publish(value)?;
        self.bell.notify();
        Ok(())
    }
}

/// The reader of a [`RungPublisher`]'s topic.
pub struct RungSubscriber<T: ZeroCopySend + fmt::Debug + Copy + 'static> {
    subscriber: Subscriber<T>,
    bell: WakeListener,
}

impl<T: ZeroCopySend + fmt::Debug + Copy + 'static> RungSubscriber<T> {
    /// The newest value since the last look that found one, if any; the
    /// topic is read only when the bell rang since the last call, or when
    /// `anyway` (a publisher that does not ring, an iceoryx2 program of
    /// someone else's, is heard at those looks).
    pub fn latest(&self, anyway: bool) -> Result<Option<T>, Error> {
        // The bell first: a value published after it is found now or
        // rings again for the next call.
        if self.bell.drain() || anyway {
            self.subscriber.latest()
        } else {
            Ok(None)
        }
    }
}

/// The doorbell's event name of topic `name`.
fn bell_of(name: &str) -> String {
    format!("{name}/bell")
}

/// How many values a recorder's subscriber of a trainer's topic may keep:
/// 256 ms of the 1 kHz loop. Every publisher preallocates this many samples
/// per possible subscriber, so only the topics a recorder must see whole
/// have it (in a group, [`group_depth`]).
pub const RECORD_DEPTH: usize = 256;

/// How many behaviour-host events a subscriber may keep. An event is
/// rare (a start, a swap, a fault: a few a second at most) but large (it
/// carries the behaviour's parameters, ~2.3 kB), so 32 of them hold
/// seconds of events where [`RECORD_DEPTH`] holds 256 ms of states, in a
/// publisher's shared memory the size it had before the parameters.
pub const EVENT_DEPTH: usize = 32;

/// The largest subscriber buffer topic `name` allows (the loop's group
/// topics: [`group_depth`]).
pub fn max_buffer(name: &str) -> usize {
    if name == topics::EVENTS_BEHAVIOUR_HOST.name() {
        EVENT_DEPTH
    } else {
        1
    }
}

/// The prefix of the virtual CAN buses' services (`tonus-can`): every node
/// on a bus listens on its wake-up event.
pub const BUS_PREFIX: &str = "tonus/can/";

/// How many listeners the wake-up event `name` admits.
pub fn max_listeners(name: &str) -> usize {
    if name.starts_with(BUS_PREFIX) {
        MAX_SUBSCRIBERS
    } else {
        MAX_PUBLISHERS
    }
}

/// Reads the latest value of a topic; a slow reader only ever misses old values.
pub struct Subscriber<T: ZeroCopySend + fmt::Debug + Copy + 'static> {
    port: IoxSubscriber<Service, T, ()>,
    name: String,
    /// A buffer of one: at most one value waits per publisher.
    single: bool,
    _t: PhantomData<T>,
}

impl<T: ZeroCopySend + fmt::Debug + Copy + 'static> Subscriber<T> {
    /// The newest value received since the last call, if any (every
    /// publisher's pending value is taken; the last one wins).
    pub fn latest(&self) -> Result<Option<T>, Error> {
        let mut newest = None;
        self.drain(|v| newest = Some(*v))?;
        Ok(newest)
    }

    /// One pending value, if any: one receive, where [`Subscriber::latest`]
    /// needs two for one value (the second finds the queue empty). For a
    /// latest-value topic with one publisher (the state for the controller
    /// and the behaviour host, the reference for the controller), read
    /// several times per cycle; while a restarted role overlaps its
    /// predecessor, the other publisher's value comes with the next call.
    pub fn take_one(&self) -> Result<Option<T>, Error> {
        if !self.single {
            return self.latest();
        }
        match port_operation(|| self.port.receive().map(|s| s.map(|s| *s))) {
            Ok(value) => Ok(value),
            Err(e) => Err(Error::new(format!("receive on {}", self.name), e)),
        }
    }

    /// Hands every value received since the last call to `each`, oldest
    /// first; returns how many there were.
    pub fn drain(&self, mut each: impl FnMut(&T)) -> Result<usize, Error> {
        let mut n = 0;
        loop {
            // The value is copied out (and its sample let go) inside the
            // port operation; `each` runs outside it.
            match port_operation(|| self.port.receive().map(|s| s.map(|s| *s))) {
                Ok(Some(value)) => {
                    each(&value);
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => return Err(Error::new(format!("receive on {}", self.name), e)),
            }
        }
    }
}

/// Wakes the processes listening on an event (a futex: [`wake`]).
pub struct Wake {
    port: wake::FutexNotifier,
}

impl Wake {
    /// Wakes every listener; cannot fail.
    pub fn notify(&self) {
        self.port.notify();
    }
}

/// Sleeps until an event arrives; no busy polling.
pub struct WakeListener {
    port: wake::FutexListener,
}

impl WakeListener {
    /// Waits up to `timeout` for a wake-up and consumes every pending one.
    /// Returns `true` when woken, `false` on timeout or interruption.
    pub fn wait(&self, timeout: Duration) -> bool {
        self.port.wait(timeout)
    }

    /// Consumes pending wake-ups without blocking; `true` if there were any.
    pub fn drain(&self) -> bool {
        self.port.drain()
    }
}

/// Wakes the listeners of an iceoryx2 (socket) event.
pub struct SocketWake {
    port: Notifier<Service>,
}

impl SocketWake {
    /// Wakes every listener.
    pub fn notify(&self) -> Result<(), Error> {
        port_operation(|| self.port.notify())
            .map(|_| ())
            .map_err(|e| Error::new("notify", e))
    }
}

/// Sleeps until an iceoryx2 (socket) event arrives.
pub struct SocketWakeListener {
    port: Listener<Service>,
}

impl SocketWakeListener {
    /// Waits up to `timeout` for a wake-up and consumes every pending one.
    /// Returns `true` when woken, `false` on timeout or interruption.
    ///
    /// The wait is a `ppoll` on the listener's descriptor with a nanosecond
    /// timeout: a socket receive timeout (what the listener's own timed wait
    /// uses) is rounded to the kernel's tick, several milliseconds, which a
    /// 1 kHz loop cannot afford when the peer is silent.
    ///
    /// iceoryx2 sends a notifier's datagram only while the listener is not
    /// already marked as notified, and only its own wait calls clear that
    /// mark. A drain racing a notifier can leave the mark set with the socket
    /// empty; a bare `ppoll` would then sleep through every later wake-up. So
    /// pending wake-ups are taken (and the mark cleared) before sleeping.
    pub fn wait(&self, timeout: Duration) -> bool {
        if self.drain() {
            return true;
        }
        // SAFETY: the descriptor lives as long as the listener port, which outlives this call.
        let fd = unsafe { self.port.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        if rc > 0 { self.drain() } else { false }
    }

    /// Consumes pending wake-ups without blocking; `true` if there were any.
    pub fn drain(&self) -> bool {
        let mut woken = false;
        let _ = port_operation(|| self.port.try_wait(|_| woken = true));
        woken
    }
}

/// Serves requests; each request may be answered several times.
pub struct Server<Req, Resp>
where
    Req: ZeroCopySend + fmt::Debug + Copy + 'static,
    Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
{
    port: iceoryx2::port::server::Server<Service, Req, (), Resp, ()>,
    /// The topic's doorbell, rung by every [`Client`] after a request.
    bell: WakeListener,
}

/// A request being answered; keep it to stream more responses.
pub type ActiveRequest<Req, Resp> =
    iceoryx2::active_request::ActiveRequest<Service, Req, (), Resp, ()>;

impl<Req, Resp> Server<Req, Resp>
where
    Req: ZeroCopySend + fmt::Debug + Copy + 'static,
    Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
{
    /// The next pending request, if any (never blocks).
    pub fn receive(&self) -> Result<Option<ActiveRequest<Req, Resp>>, Error> {
        port_operation(|| self.port.receive()).map_err(|e| Error::new("receive request", e))
    }

    /// Whether a [`Client`] rang since the last call: a server that polls
    /// often calls [`Server::receive`] only then, and now and again anyway
    /// (a client that does not ring, another program's), since an empty
    /// receive checks every client's connection and costs microseconds.
    pub fn rang(&self) -> bool {
        self.bell.drain()
    }
}

/// Answers `request` with `response`.
pub fn respond<Req, Resp>(request: &ActiveRequest<Req, Resp>, response: Resp) -> Result<(), Error>
where
    Req: ZeroCopySend + fmt::Debug + Copy + 'static,
    Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
{
    port_operation(|| request.send_copy(response)).map_err(|e| Error::new("send response", e))
}

/// Sends requests and collects their responses.
pub struct Client<Req, Resp>
where
    Req: ZeroCopySend + fmt::Debug + Copy + 'static,
    Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
{
    port: iceoryx2::port::client::Client<Service, Req, (), Resp, ()>,
    /// The topic's doorbell (see [`Server::rang`]).
    bell: Wake,
}

/// A sent request whose responses are still coming.
pub type PendingResponse<Req, Resp> =
    iceoryx2::pending_response::PendingResponse<Service, Req, (), Resp, ()>;

impl<Req, Resp> Client<Req, Resp>
where
    Req: ZeroCopySend + fmt::Debug + Copy + 'static,
    Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
{
    /// Sends `request`.
    pub fn send(&self, request: Req) -> Result<PendingResponse<Req, Resp>, Error> {
        let pending = port_operation(|| self.port.send_copy(request))
            .map_err(|e| Error::new("send request", e))?;
        self.bell.notify();
        Ok(pending)
    }

    /// Sends `request` to the servers connected now; `None` when it reached
    /// none (none yet, or none any more): nobody has it, and it may be sent
    /// again without being served twice.
    pub fn send_to_a_server(
        &self,
        request: Req,
    ) -> Result<Option<PendingResponse<Req, Resp>>, Error> {
        let pending = self.send(request)?;
        Ok((pending.number_of_server_connections() > 0).then_some(pending))
    }
}

/// The next response to `pending`, if one has arrived.
pub fn next_response<Req, Resp>(pending: &PendingResponse<Req, Resp>) -> Result<Option<Resp>, Error>
where
    Req: ZeroCopySend + fmt::Debug + Copy + 'static,
    Resp: ZeroCopySend + fmt::Debug + Copy + 'static,
{
    match port_operation(|| pending.receive().map(|r| r.map(|r| *r))) {
        Ok(Some(r)) => Ok(Some(r)),
        Ok(None) => Ok(None),
        Err(e) => Err(Error::new("receive response", e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Removes a test namespace's files when dropped, a failed check's too.
    struct Leftovers(Namespace);
    impl Drop for Leftovers {
        fn drop(&mut self) {
            self.0.remove_leftovers();
        }
    }

    /// A namespace of this process for test `name`, and its cleaning.
    fn test_namespace(name: &str) -> (Namespace, Leftovers) {
        let prefix = format!("tonus_test_{name}_{}_", std::process::id());
        let ns = Namespace::with_prefix(&prefix).expect("namespace");
        (ns.clone(), Leftovers(ns))
    }

    /// A rung value is read at the next look; one published without the
    /// bell (another program's plain publisher) only at a look `anyway`;
    /// and nothing is read twice.
    #[test]
    fn a_rung_topic_is_read_when_its_bell_rang_or_when_asked_anyway() {
        let (ns, _leftovers) = test_namespace("rung");
        let node = ns.node("reader").expect("node");
        let reader = ns
            .rung_subscriber(&node, topics::CONTROL_DRIVER)
            .expect("subscriber");
        let rung = ns
            .rung_publisher(&node, topics::CONTROL_DRIVER)
            .expect("publisher");
        let plain = ns
            .publisher(&node, topics::CONTROL_DRIVER)
            .expect("publisher");
        let request = |seq| tonus_messages::DriverControl {
            seq,
            ..Default::default()
        };
        assert_eq!(reader.latest(true).expect("look").map(|c| c.seq), None);
        rung.publish(&request(1)).expect("publish");
        assert_eq!(reader.latest(false).expect("look").map(|c| c.seq), Some(1));
        assert_eq!(reader.latest(false).expect("look").map(|c| c.seq), None);
        plain.publish(&request(2)).expect("publish");
        assert_eq!(reader.latest(false).expect("look").map(|c| c.seq), None);
        assert_eq!(reader.latest(true).expect("look").map(|c| c.seq), Some(2));
        assert_eq!(reader.latest(true).expect("look").map(|c| c.seq), None);
    }

    /// A request sent before any server is there reaches nobody, and says
    /// so; sent again once one is, it reaches that server once.
    #[test]
    fn a_request_that_reached_no_server_says_so_and_is_served_once_sent_again() {
        let (ns, _leftovers) = test_namespace("noserver");
        let node = ns.node("asker").expect("node");
        let client = ns.client(&node, topics::CONTROL_BEHAVIOUR).expect("client");
        let request = tonus_messages::SwapRequest::default();
        assert!(client.send_to_a_server(request).expect("send").is_none());
        let host = ns.node("host").expect("node");
        let server = ns.server(&host, topics::CONTROL_BEHAVIOUR).expect("server");
        let pending = client
            .send_to_a_server(request)
            .expect("send")
            .expect("a server is connected now");
        let mut served = 0;
        for _ in 0..100 {
            while let Some(active) = server.receive().expect("receive") {
                served += 1;
                respond(&active, tonus_messages::SwapResponse::default()).expect("respond");
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(served, 1, "the request that reached nobody is not served");
        assert!(next_response(&pending).expect("receive").is_some());
        // A client's request rings the server's bell, once; another
        // program's (an iceoryx2 client alone) rings nothing and is there
        // for a receive all the same.
        assert!(server.rang(), "the requests above rang");
        assert!(!server.rang());
        client.send(request).expect("send");
        assert!(server.rang());
        assert!(!server.rang());
        let plain = ns
            .request_response::<tonus_messages::SwapRequest, tonus_messages::SwapResponse>(
                &node,
                topics::CONTROL_BEHAVIOUR.name(),
            )
            .expect("service")
            .client_builder()
            .create()
            .expect("client");
        let _pending = plain.send_copy(request).expect("send");
        assert!(!server.rang());
        let mut received = 0;
        while server.receive().expect("receive").is_some() {
            received += 1;
        }
        assert_eq!(received, 2);
    }

    /// A dead node's service whose shared memory its creator never sized:
    /// iceoryx2 waits for it without end when it removes the node. The
    /// creator is a forked child that exits in place of the role stopped or
    /// killed in the middle of it; the file is left as such a creation
    /// leaves it (empty, write-only, from more than a second ago).
    #[test]
    fn a_dead_nodes_unfinished_service_is_removed_not_waited_for() {
        use std::os::unix::fs::PermissionsExt;
        let prefix = format!("tonus_test_unfinished_{}_", std::process::id());
        let ns = Namespace::with_prefix(&prefix).expect("namespace");
        // SAFETY: the child only opens iceoryx2 ports and exits at once.
        let child = unsafe { libc::fork() };
        assert!(child >= 0, "fork");
        if child == 0 {
            let code = i32::from(
                ns.node("doomed")
                    .and_then(|node| ns.publisher(&node, topics::SEAT).map(|p| (node, p)))
                    .map(std::mem::forget)
                    .is_err(),
            );
            // SAFETY: leaves without running any destructor: a dead node.
            unsafe { libc::_exit(code) };
        }
        let mut status = 0;
        // SAFETY: waits for our own child.
        unsafe { libc::waitpid(child, &mut status, 0) };
        assert!(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0);
        let dynamic: Vec<_> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                let n = p.file_name().unwrap().to_string_lossy().into_owned();
                n.starts_with(&prefix) && n.ends_with(".dynamic")
            })
            .collect();
        assert!(!dynamic.is_empty(), "the service's dynamic segment");
        for path in &dynamic {
            let f = std::fs::File::options().write(true).open(path).unwrap();
            f.set_len(0).unwrap();
            f.set_modified(std::time::SystemTime::now() - Duration::from_secs(10))
                .unwrap();
            std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o200)).unwrap();
        }
        // Not waited for: the removal returns (a hang fails the test after a minute).
        let (tx, rx) = std::sync::mpsc::channel();
        let cleaner = ns.clone();
        std::thread::spawn(move || {
            let _ = tx.send(cleaner.remove_dead_nodes());
        });
        let cleaned = rx.recv_timeout(Duration::from_secs(60));
        assert!(
            cleaned.is_ok(),
            "removing the dead node waited for its service"
        );
        assert!(dynamic.iter().all(|p| !p.exists()), "{dynamic:?}");
        ns.remove_leftovers();
        remove_shm_files_with_prefix(&prefix);
    }

    /// Only an unfinished creation of this namespace is removed: empty,
    /// unreadable and older than the bound.
    #[test]
    fn only_an_abandoned_empty_unreadable_file_of_the_prefix_is_removed() {
        use std::os::unix::fs::PermissionsExt;
        let prefix = format!("tonus_test_abandoned_{}_", std::process::id());
        let other = format!("tonus_test_abandonedx_{}_", std::process::id());
        let make = |name: &str, len: u64, mode: u32, age_s: u64| {
            let path = std::path::PathBuf::from("/dev/shm").join(name);
            let f = std::fs::File::create(&path).unwrap();
            f.set_len(len).unwrap();
            f.set_modified(std::time::SystemTime::now() - Duration::from_secs(age_s))
                .unwrap();
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap();
            path
        };
        let abandoned = make(&format!("{prefix}.a.dynamic"), 0, 0o200, 10);
        let kept = [
            make(&format!("{prefix}.fresh.dynamic"), 0, 0o200, 0),
            make(&format!("{prefix}.sized.dynamic"), 8, 0o200, 10),
            make(&format!("{prefix}.readable.dynamic"), 0, 0o600, 10),
            make(&format!("{other}.a.dynamic"), 0, 0o200, 10),
        ];
        assert_eq!(
            remove_unfinished_creations(&prefix, Duration::from_secs(1)),
            1
        );
        assert!(!abandoned.exists());
        for k in &kept {
            assert!(k.exists(), "{k:?}");
            std::fs::remove_file(k).unwrap();
        }
    }

    /// The state a drain racing a notifier leaves behind: the listener marked
    /// as notified, its socket empty. iceoryx2 then sends no datagram for new
    /// notifications; the wait must still see them.
    #[test]
    fn a_wake_marked_pending_with_an_empty_socket_is_not_lost() {
        let ns = Namespace::with_prefix(&format!("tonus_test_wake_{}_", std::process::id()))
            .expect("namespace");
        {
            let node = ns.node("wake-test").expect("node");
            let wake = ns.socket_notifier(&node, "wake").expect("notifier");
            let listener = ns.socket_listener(&node, "wake").expect("listener");

            wake.notify().expect("notify");
            // Take the datagram behind iceoryx2's back, as the racing drain did.
            // SAFETY: the descriptor belongs to the live listener port.
            let fd = unsafe { listener.port.file_descriptor().native_handle() };
            let mut byte = [0u8; 16];
            // SAFETY: a valid buffer of the given length.
            let n =
                unsafe { libc::recv(fd, byte.as_mut_ptr().cast(), byte.len(), libc::MSG_DONTWAIT) };
            assert_eq!(n, 1, "the notification's datagram");

            wake.notify().expect("notify");
            assert!(
                listener.wait(Duration::from_millis(20)),
                "the second wake-up was lost"
            );
            // And the listener is back to normal: nothing pending, then one wake-up.
            assert!(!listener.wait(Duration::from_millis(5)));
            wake.notify().expect("notify");
            assert!(listener.wait(Duration::from_millis(20)));
        }
        assert!(ns.remove_leftovers() > 0, "the test's files in /dev/shm");
    }
}
