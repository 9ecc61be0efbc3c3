//! The parts of profiles and sessions every device shares.

use crate::{ConfigError, Key, NonNegative, Positive, Source, sig6};
use serde::{Deserialize, Serialize};

/// `[device]` of a profile: what the runtime itself needs to know of a robot.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceSection {
    /// Which crate under `devices/` models this robot (for example `elbow-trainer`).
    pub kind: String,
    /// One line for people.
    pub description: String,
    /// Rate of the driver's clock and the controller's loop.
    pub rate_hz: Positive,
    /// Rate at which the behaviour is stepped; divides `rate_hz`.
    pub behaviour_rate_hz: Positive,
    /// No fresh command for this long: the driver turns the output off.
    pub command_timeout_s: Positive,
    /// A behaviour reference older than this: the controller falls back to the safe behaviour.
    pub reference_timeout_s: Positive,
    /// How long the driver ramps its effort limit up when it enables.
    #[serde(default = "default_enable_ramp_s")]
    pub enable_ramp_s: Positive,
    /// How long the driver ramps the output down after a fault (an e-stop is immediate).
    #[serde(default = "default_fault_ramp_s")]
    pub fault_ramp_s: Positive,
    /// After a command-watchdog trip, the driver ramps the output back on by
    /// itself once fresh commands flow again from the same controller, if
    /// they do within this long of the trip (a stall of the machine, not a
    /// failure); 0: only an enable request brings it back.
    #[serde(default = "default_watchdog_resume_s")]
    pub watchdog_resume_s: NonNegative,
    /// After an over-speed trip (a joint faster than its limit), the
    /// supervisor re-enables the driver as after a command-watchdog trip;
    /// false (the default): the output stays off until a person releases
    /// it (`tonus estop --release`, the station).
    #[serde(default)]
    pub reenable_after_overspeed: bool,
    /// The energy a passive behaviour may give the person before the
    /// passivity controller adds damping, J (what it stored and gives back,
    /// and the sampling's error, fit under it).
    #[serde(default = "default_passivity_threshold_j")]
    pub passivity_threshold_j: Positive,
    /// The largest damping the passivity controller adds on a revolute
    /// joint: what the device renders stably, N·m·s/rad.
    #[serde(default = "default_passivity_damping")]
    pub passivity_max_damping_nms_per_rad: Positive,
    /// The same on a prismatic joint, N·s/m.
    #[serde(default = "default_passivity_damping")]
    pub passivity_max_damping_ns_per_m: Positive,
    /// Folders (relative to the profile) whose plugins this robot's trainers may load.
    #[serde(default)]
    pub plugin_dirs: Vec<String>,
}

fn default_passivity_threshold_j() -> Positive {
    Positive::literal(0.05)
}

fn default_passivity_damping() -> Positive {
    Positive::literal(2.0)
}

fn default_enable_ramp_s() -> Positive {
    Positive::literal(0.2)
}

fn default_fault_ramp_s() -> Positive {
    Positive::literal(0.01)
}

fn default_watchdog_resume_s() -> NonNegative {
    NonNegative::literal(0.25)
}

impl DeviceSection {
    /// The loop period in ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz.get()).round() as u64
    }

    /// The loop period in s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz.get()
    }

    /// How many loop cycles make one behaviour step.
    pub fn behaviour_decimation(&self) -> u64 {
        (self.rate_hz.get() / self.behaviour_rate_hz.get()).round() as u64
    }

    /// The reference timeout in loop cycles (at least one behaviour step and one cycle).
    pub fn reference_timeout_cycles(&self) -> u64 {
        ((self.reference_timeout_s.get() * self.rate_hz.get()).round() as u64).max(1)
    }

    /// The command timeout in loop cycles (at least one).
    pub fn command_timeout_cycles(&self) -> u64 {
        ((self.command_timeout_s.get() * self.rate_hz.get()).round() as u64).max(1)
    }

    /// The watchdog's resume window in loop cycles (0: never).
    pub fn watchdog_resume_cycles(&self) -> u64 {
        (self.watchdog_resume_s.get() * self.rate_hz.get()).round() as u64
    }

    /// Checks the relations between the fields; `at` is where `[device]` sits.
    pub fn check(&self, src: &Source) -> Result<(), ConfigError> {
        let key = |k: &str| [Key::from("device"), Key::from(k)];
        let rate = self.rate_hz.get();
        let behaviour = self.behaviour_rate_hz.get();
        if rate > 20_000.0 {
            return Err(src.error_at(
                &key("rate_hz"),
                format!(
                    "{} Hz is above the 20 kHz a process loop can hold; use 1000",
                    sig6(rate)
                ),
            ));
        }
        if rate < MIN_RATE_HZ {
            return Err(src.error_at(
                &key("rate_hz"),
                format!(
                    "{} Hz is too slow for a haptic loop: at least {MIN_RATE_HZ} Hz; use 1000",
                    sig6(rate)
                ),
            ));
        }
        if behaviour < MIN_BEHAVIOUR_RATE_HZ {
            return Err(src.error_at(
                &key("behaviour_rate_hz"),
                format!(
                    "{} Hz: a behaviour steps at least {MIN_BEHAVIOUR_RATE_HZ} times a second",
                    sig6(behaviour)
                ),
            ));
        }
        if behaviour > rate {
            return Err(src.error_at(
                &key("behaviour_rate_hz"),
                format!(
                    "must not exceed rate_hz ({} Hz); got {} Hz",
                    sig6(rate),
                    sig6(behaviour)
                ),
            ));
        }
        let ratio = rate / behaviour;
        if (ratio - ratio.round()).abs() > 1e-9 {
            return Err(src.error_at(
                &key("behaviour_rate_hz"),
                format!(
                    "rate_hz / behaviour_rate_hz must be a whole number (got {}); \
                     for example {} Hz",
                    sig6(ratio),
                    sig6(rate / ratio.round().max(1.0))
                ),
            ));
        }
        let period = 1.0 / rate;
        if self.command_timeout_s.get() < period {
            return Err(src.error_at(
                &key("command_timeout_s"),
                format!(
                    "must be at least one period ({} s); got {}",
                    sig6(period),
                    self.command_timeout_s
                ),
            ));
        }
        if self.reference_timeout_s.get() < 1.0 / behaviour {
            return Err(src.error_at(
                &key("reference_timeout_s"),
                format!(
                    "must be at least one behaviour period ({} s); got {}",
                    sig6(1.0 / behaviour),
                    self.reference_timeout_s
                ),
            ));
        }
        // Every time binds: a watchdog that waits longer than a person
        // would bear a runaway, or a ramp longer than a session, protects
        // nobody.
        for (name, value, most, why) in [
            (
                "command_timeout_s",
                self.command_timeout_s.get(),
                MAX_COMMAND_TIMEOUT_S,
                "the command watchdog must turn the output off within a tenth of a second",
            ),
            (
                "reference_timeout_s",
                self.reference_timeout_s.get(),
                MAX_REFERENCE_TIMEOUT_S,
                "a behaviour silent for a second is gone: the safe behaviour must take over",
            ),
            (
                "enable_ramp_s",
                self.enable_ramp_s.get(),
                MAX_RAMP_S,
                "the output comes back on within ten seconds",
            ),
            (
                "fault_ramp_s",
                self.fault_ramp_s.get(),
                MAX_FAULT_RAMP_S,
                "a fault fades the output out within a tenth of a second",
            ),
            (
                "watchdog_resume_s",
                self.watchdog_resume_s.get(),
                MAX_WATCHDOG_RESUME_S,
                "a stall longer than a second is a failure, not the machine",
            ),
        ] {
            if value > most {
                return Err(src.error_at(
                    &key(name),
                    format!("{} s is too long: {why}; at most {most} s", sig6(value)),
                ));
            }
        }
        let resume = self.watchdog_resume_s.get();
        // The driver resumes after as many fresh commands as the timeout
        // counts, so a shorter window never lets it.
        if resume > 0.0 && resume < 2.0 * self.command_timeout_s.get() {
            return Err(src.error_at(
                &key("watchdog_resume_s"),
                format!(
                    "must be 0 (never resume by itself) or at least twice command_timeout_s ({} s); got {}",
                    sig6(2.0 * self.command_timeout_s.get()),
                    self.watchdog_resume_s
                ),
            ));
        }
        Ok(())
    }
}

/// The slowest loop, Hz.
pub const MIN_RATE_HZ: f64 = 100.0;
/// The slowest behaviour, Hz.
pub const MIN_BEHAVIOUR_RATE_HZ: f64 = 1.0;
/// The longest `command_timeout_s`, s.
pub const MAX_COMMAND_TIMEOUT_S: f64 = 0.1;
/// The longest `reference_timeout_s`, s.
pub const MAX_REFERENCE_TIMEOUT_S: f64 = 1.0;
/// The longest `enable_ramp_s`, s.
pub const MAX_RAMP_S: f64 = 10.0;
/// The longest `fault_ramp_s`, s.
pub const MAX_FAULT_RAMP_S: f64 = 0.1;
/// The longest `watchdog_resume_s`, s.
pub const MAX_WATCHDOG_RESUME_S: f64 = 1.0;

/// The common part of a profile: `[device]`; the rest belongs to the device crate.
#[derive(Debug, Clone, Deserialize)]
pub struct ProfileHeader {
    /// `[device]`.
    pub device: DeviceSection,
}

/// How time advances in a session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// The driver ticks on a periodic timer.
    #[default]
    Realtime,
    /// The simulated driver steps when the command for the current step has arrived.
    Lockstep,
}

/// Whether the loop's processes ask the kernel for real-time scheduling
/// (`[session] realtime`, `tonus run --realtime`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RealtimeMode {
    /// Real time where the host allows it; otherwise one warning that says
    /// why and how to grant it, and the session runs at normal priority.
    #[default]
    Auto,
    /// Real time, or the session refuses to start.
    On,
    /// Normal priority.
    Off,
}

impl RealtimeMode {
    /// The word a session and the command line write.
    pub fn name(self) -> &'static str {
        match self {
            RealtimeMode::Auto => "auto",
            RealtimeMode::On => "on",
            RealtimeMode::Off => "off",
        }
    }

    /// Reads [`RealtimeMode::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        [RealtimeMode::Auto, RealtimeMode::On, RealtimeMode::Off]
            .into_iter()
            .find(|m| m.name() == name)
    }
}

/// What the passivity observer and controller do (`[session] passivity`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PassivityMode {
    /// Neither observes nor acts.
    Off,
    /// Observes the energy each behaviour gives the person, and reports it.
    Observe,
    /// Observes, and keeps a passive behaviour passive: damping takes out
    /// what it would give the person beyond the profile's allowance.
    #[default]
    Enforce,
}

impl PassivityMode {
    /// Whether it is the default (`enforce`): a session built in code
    /// leaves it out, as a person would.
    pub fn is_default(&self) -> bool {
        *self == PassivityMode::default()
    }

    /// The word a session writes.
    pub fn name(self) -> &'static str {
        match self {
            PassivityMode::Off => "off",
            PassivityMode::Observe => "observe",
            PassivityMode::Enforce => "enforce",
        }
    }
}

/// Which trainers share a role process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Isolation {
    /// Every trainer has its own driver, controller and behaviour host: a
    /// fault of any of them reaches no other trainer.
    Trainer,
    /// Trainers run in groups of `group_size`: one driver process steps
    /// every device of the group on one timer, one controller computes every
    /// trainer, one behaviour host steps every behaviour. A fault of a
    /// group's process reaches only that group.
    Group,
}

impl Isolation {
    /// Its name in a session file (`trainer`, `group`).
    pub fn name(self) -> &'static str {
        match self {
            Isolation::Trainer => "trainer",
            Isolation::Group => "group",
        }
    }
}

/// Trainers per group when `group_size` is not given.
pub const DEFAULT_GROUP_SIZE: usize = 16;
/// The largest group.
pub const MAX_GROUP_SIZE: usize = 64;
/// Up to this many trainers, a session without `isolation` isolates each.
pub const ISOLATED_UP_TO: usize = 4;

/// `[session]` of a session file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SessionSection {
    /// A name for people and logs.
    pub name: String,
    /// `realtime` (default) or `lockstep`.
    #[serde(default)]
    pub clock: Clock,
    /// How long to run; default: as long as the operators' movements last.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<Positive>,
    /// Cross-fade window of a behaviour swap.
    #[serde(default = "default_crossfade_ms")]
    pub crossfade_ms: Positive,
    /// Reload a behaviour when its plugin file is rebuilt.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub reload_plugins: bool,
    /// Longest a behaviour step may take before it counts as a fault.
    #[serde(default = "default_step_budget_us")]
    pub step_budget_us: Positive,
    /// Record every trainer to this MCAP file (relative to the session
    /// file; `{trainer}` becomes the trainer's id, `{session}` the session's
    /// name, `{time}` the run's start, and with several trainers and no
    /// `{trainer}` the id is added before the extension). An existing file
    /// is never replaced unless it is a recording and `record_overwrite`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record: Option<String>,
    /// Replace an existing recording (never a session, a profile or a file
    /// that is not an MCAP recording).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub record_overwrite: bool,
    /// Start the instructor's station (`tonus serve`) on this address with
    /// the session, for example "127.0.0.1:8080".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub serve: Option<String>,
    /// The station's token file (relative to the session file); required
    /// when `serve` listens beyond loopback.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub serve_token_file: Option<String>,
    /// The station also bridges this host's trainers over Zenoh, listening
    /// on these endpoints (for example ["tcp/0.0.0.0:7447"]); needs `serve`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub zenoh_listen: Vec<String>,
    /// The station shows the trainers of other hosts' bridges at these Zenoh
    /// endpoints (for example ["tls/bench-3.lab:7447"]); needs `serve`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub zenoh_connect: Vec<String>,
    /// The lab's Zenoh configuration (TLS, authentication), relative to the
    /// session file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_config: Option<String>,
    /// This host's name under `tonus/` (default: the machine's host name).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_host: Option<String>,
    /// Trainer states the bridge publishes per second (default 100).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_rate_hz: Option<Positive>,
    /// Folders (relative to the session file) whose plugins the session may
    /// load, besides `TONUS_PLUGIN_PATH` and the executable's directory.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub plugin_dirs: Vec<String>,
    /// `trainer` or `group`; default: `trainer` up to [`ISOLATED_UP_TO`]
    /// trainers, `group` beyond (see [`SessionSection::isolation`]).
    #[serde(default, rename = "isolation", skip_serializing_if = "Option::is_none")]
    pub isolation_written: Option<Isolation>,
    /// Trainers per group with `isolation = "group"` (1 to [`MAX_GROUP_SIZE`]);
    /// without it, a real-time session of simulated trainers is sized by
    /// the host (up to [`DEFAULT_GROUP_SIZE`], each group inside 70 % of its
    /// period at the cost measured before it starts), any other
    /// [`DEFAULT_GROUP_SIZE`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub group_size: Option<usize>,
    /// Run each group's driver, controller and behaviour host on one CPU
    /// (groups spread over the CPUs): their wake-ups of each other stay on
    /// one core. Default: with `isolation = "group"`, and in lockstep.
    #[serde(rename = "pin", skip_serializing_if = "Option::is_none")]
    pub pin_written: Option<bool>,
    /// `auto` (default), `on` or `off`: the driver, controller and behaviour
    /// host loops at SCHED_FIFO with their memory locked (real-time clock
    /// only; lockstep has no deadlines).
    #[serde(default)]
    pub realtime: RealtimeMode,
    /// `enforce` (default), `observe` or `off`: the passivity observer and
    /// controller of every trainer (the energy each behaviour gives the
    /// person; a passive behaviour kept passive).
    #[serde(default, skip_serializing_if = "PassivityMode::is_default")]
    pub passivity: PassivityMode,
}

impl SessionSection {
    /// A `[session]` named `name` with every other key at its default, as a
    /// file that gives only `name` reads: to build a session in code.
    pub fn named(name: &str) -> Self {
        Self {
            name: name.to_string(),
            clock: Clock::default(),
            duration_s: None,
            crossfade_ms: default_crossfade_ms(),
            reload_plugins: false,
            step_budget_us: default_step_budget_us(),
            record: None,
            record_overwrite: false,
            serve: None,
            serve_token_file: None,
            zenoh_listen: Vec::new(),
            zenoh_connect: Vec::new(),
            zenoh_config: None,
            zenoh_host: None,
            zenoh_rate_hz: None,
            plugin_dirs: Vec::new(),
            isolation_written: None,
            group_size: None,
            pin_written: None,
            realtime: RealtimeMode::default(),
            passivity: PassivityMode::default(),
        }
    }

    /// The isolation a session of `trainers` trainers runs with.
    pub fn isolation(&self, trainers: usize) -> Isolation {
        self.isolation_written
            .unwrap_or(if trainers <= ISOLATED_UP_TO {
                Isolation::Trainer
            } else {
                Isolation::Group
            })
    }

    /// Whether a group's processes share one CPU (see `pin`): by default
    /// with group isolation, and in lockstep (where the roles run one after
    /// the other anyway).
    pub fn pin(&self, trainers: usize, clock: Clock) -> bool {
        self.pin_written
            .unwrap_or(self.isolation(trainers) == Isolation::Group || clock == Clock::Lockstep)
    }

    /// Trainers per execution group: 1 with trainer isolation, else
    /// `group_size` or the default (which the supervisor may make smaller
    /// for a group to fit its period: see [`SessionSection::sized_by_host`]).
    pub fn group_size_of(&self, trainers: usize) -> usize {
        match self.isolation(trainers) {
            Isolation::Trainer => 1,
            Isolation::Group => self
                .group_size
                .unwrap_or(DEFAULT_GROUP_SIZE)
                .clamp(1, MAX_GROUP_SIZE),
        }
    }

    /// Whether the groups' size is the host's to choose: group isolation
    /// without a `group_size`.
    pub fn sized_by_host(&self, trainers: usize) -> bool {
        self.isolation(trainers) == Isolation::Group && self.group_size.is_none()
    }
}

/// `count` trainers in consecutive groups of `size` (the last may be
/// smaller), as index ranges.
pub fn consecutive_groups(count: usize, size: usize) -> Vec<core::ops::Range<usize>> {
    let size = size.max(1);
    (0..count)
        .step_by(size)
        .map(|start| start..(start + size).min(count))
        .collect()
}

fn default_step_budget_us() -> Positive {
    Positive::literal(300.0)
}

fn default_crossfade_ms() -> Positive {
    Positive::literal(50.0)
}

/// One `[[trainer]]` of a session.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrainerEntry {
    /// Unique on the host: lowercase letters, digits and '-'.
    pub id: String,
    /// Path of the robot's profile, relative to the session file.
    pub profile: String,
    /// `[trainer.behaviour]`: `name` and the behaviour's parameters.
    pub behaviour: toml::Table,
    /// `[trainer.operator]`: the simulated person; its schema belongs to the device.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub operator: Option<toml::Table>,
    /// `[trainer.controller]`: overrides of the profile's controller; schema of the device.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller: Option<toml::Table>,
    /// `[trainer.backend]`: simulated or hardware, over the profile's
    /// `[backend]`; schema of the device.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub backend: Option<toml::Table>,
}

/// A whole session file. Built in code ([`SessionSection::named`],
/// [`TrainerEntry::new`]) it writes itself as the TOML a person would
/// ([`SessionFile::to_toml`]), which reads back to the same session.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SessionFile {
    /// `[session]`.
    pub session: SessionSection,
    /// `[[trainer]]`, at least one.
    pub trainer: Vec<TrainerEntry>,
}

impl SessionFile {
    /// The session file's text.
    pub fn to_toml(&self) -> Result<String, String> {
        toml::to_string(self).map_err(|e| format!("the session cannot be written as TOML: {e}"))
    }
}

/// A TOML table of `entries`, in order: a behaviour's, an operator's or a
/// backend's keys when a session is built in code.
pub fn table<const N: usize>(entries: [(&str, toml::Value); N]) -> toml::Table {
    entries
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
}

impl TrainerEntry {
    /// Trainer `id` on the profile at `profile` (relative to where the
    /// session file will be, or absolute) running behaviour `behaviour`
    /// with its defaults; operator, controller and backend the profile's.
    pub fn new(id: &str, profile: &str, behaviour: &str) -> Self {
        let mut table = toml::Table::new();
        table.insert("name".into(), toml::Value::String(behaviour.into()));
        Self {
            id: id.into(),
            profile: profile.into(),
            behaviour: table,
            operator: None,
            controller: None,
            backend: None,
        }
    }

    /// The behaviour's parameter `key` set to `value`.
    pub fn set(mut self, key: &str, value: impl Into<toml::Value>) -> Self {
        self.behaviour.insert(key.into(), value.into());
        self
    }

    /// `[trainer.operator]`: the simulated person, as the device's schema
    /// names it (`kind` and its keys).
    pub fn operator(mut self, operator: toml::Table) -> Self {
        self.operator = Some(operator);
        self
    }

    /// `[trainer.controller]`: overrides of the profile's controller, as the
    /// device's schema names them.
    pub fn controller(mut self, controller: toml::Table) -> Self {
        self.controller = Some(controller);
        self
    }

    /// `[trainer.backend]`: the device's hardware backend over the
    /// profile's, as the device's schema names it (`kind` and its keys).
    pub fn backend(mut self, backend: toml::Table) -> Self {
        self.backend = Some(backend);
        self
    }

    /// The behaviour's parameters, beside its `name`.
    pub fn behaviour_table(mut self, parameters: toml::Table) -> Self {
        self.behaviour.extend(parameters);
        self
    }
}

impl SessionFile {
    /// A session named `name` of `trainers`, every `[session]` key at its
    /// default but `clock`.
    pub fn of(name: &str, clock: Clock, trainers: Vec<TrainerEntry>) -> Self {
        let mut session = SessionSection::named(name);
        session.clock = clock;
        Self {
            session,
            trainer: trainers,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_built_in_code_writes_the_toml_a_person_would_and_reads_back() {
        let mut examiner = toml::Table::new();
        examiner.insert("kind".into(), "examiner".into());
        examiner.insert("repetitions".into(), 2.into());
        let mut session = SessionSection::named("built");
        session.clock = Clock::Lockstep;
        session.duration_s = Some(Positive::literal(2.5));
        let file = SessionFile {
            session,
            trainer: vec![
                TrainerEntry::new("elbow-1", "../elbow-trainer.toml", "lead-pipe")
                    .set("updrs", "2")
                    .operator(examiner),
            ],
        };
        let text = file.to_toml().unwrap();
        assert_eq!(
            text,
            "[session]\nname = \"built\"\nclock = \"lockstep\"\nduration_s = 2.5\n\
             crossfade_ms = 50.0\nstep_budget_us = 300.0\nrealtime = \"auto\"\n\n\
             [[trainer]]\nid = \"elbow-1\"\nprofile = \"../elbow-trainer.toml\"\n\n\
             [trainer.behaviour]\nname = \"lead-pipe\"\nupdrs = \"2\"\n\n\
             [trainer.operator]\nkind = \"examiner\"\nrepetitions = 2\n"
        );
        let back: SessionFile = toml::from_str(&text).unwrap();
        assert_eq!(back.to_toml().unwrap(), text);
        assert_eq!(back.session.clock, Clock::Lockstep);
        assert_eq!(back.trainer[0].behaviour["updrs"], "2".into());
    }
}
