//! The contract between the runtime and a robot crate.
//!
//! A robot crate exports a [`DeviceKind`]; its `load` reads a profile into a
//! [`Profile`], which builds the simulated [`Device`] (with its operator) and
//! the [`Controller`] a session asks for. The driver and controller roles only
//! see these traits, so a new robot needs no change to any role.

#![warn(missing_docs)]

pub mod bus;
mod session;

pub use session::{
    BehaviourSpec, FileKind, RESERVED_ID, Session, Trainer, check_file, load_profile, load_session,
    load_session_of, recording_path_problem, token_file_problem, zenoh_endpoint_problem,
    zenoh_host_problem,
};

use tonus_config::{ConfigError, DeviceSection, Key, Source};
use tonus_messages::{BehaviourRef, DeviceState, MotorCommand};

/// Revolute (rad, N·m) or prismatic (m, N).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// Angles in rad, torques in N·m.
    Revolute,
    /// Positions in m, forces in N.
    Prismatic,
}

impl JointKind {
    /// The units its quantities carry, in text: a message's joint fields
    /// carry them unnamed (`position`), a name that crosses a boundary for one
    /// joint carries them (`position_rad`, a trace column).
    pub const fn units(self) -> JointUnits {
        match self {
            JointKind::Revolute => JointUnits {
                position: "rad",
                velocity: "rad/s",
                acceleration: "rad/s²",
                effort: "N·m",
                stiffness: "N·m/rad",
                damping: "N·m·s/rad",
                effort_word: "torque",
                position_suffix: "rad",
                velocity_suffix: "rad_s",
                effort_suffix: "nm",
            },
            JointKind::Prismatic => JointUnits {
                position: "m",
                velocity: "m/s",
                acceleration: "m/s²",
                effort: "N",
                stiffness: "N/m",
                damping: "N·s/m",
                effort_word: "force",
                position_suffix: "m",
                velocity_suffix: "m_s",
                effort_suffix: "n",
            },
        }
    }
}

/// The SI units of one joint's quantities, by its [`JointKind`].
///
/// ```
/// use tonus_device::JointKind;
/// assert_eq!(JointKind::Prismatic.units().effort, "N");
/// assert_eq!(JointKind::Revolute.units().velocity_suffix, "rad_s");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JointUnits {
    /// Position: rad or m.
    pub position: &'static str,
    /// Velocity: rad/s or m/s.
    pub velocity: &'static str,
    /// Acceleration: rad/s² or m/s².
    pub acceleration: &'static str,
    /// Effort: N·m or N.
    pub effort: &'static str,
    /// Stiffness: N·m/rad or N/m.
    pub stiffness: &'static str,
    /// Damping: N·m·s/rad or N·s/m.
    pub damping: &'static str,
    /// What the effort is called: "torque" or "force".
    pub effort_word: &'static str,
    /// The position's unit as a name's suffix: `rad` or `m`.
    pub position_suffix: &'static str,
    /// The velocity's: `rad_s` or `m_s`.
    pub velocity_suffix: &'static str,
    /// The effort's: `nm` or `n`.
    pub effort_suffix: &'static str,
}

/// Hard limits of one joint, SI, that no command may exceed.
#[derive(Debug, Clone)]
pub struct JointLimits {
    /// Name, as in the profile.
    pub name: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Largest actuator effort at the joint side (N·m or N).
    pub effort_max: f64,
    /// Largest joint speed before the driver faults (rad/s or m/s).
    pub velocity_max: f64,
    /// Lower end of the range of motion (rad or m).
    pub position_min: f64,
    /// Upper end of the range of motion (rad or m).
    pub position_max: f64,
}

impl JointLimits {
    /// Whether a sample counts for tracking figures: the joint moves
    /// (faster than 1 % of its speed limit) inside its range of motion (at
    /// least 2 % of the range from either end), the task trainer paper's
    /// "throughout the ROM". Resting against a stop does not count.
    pub fn in_motion(&self, position: f64, velocity: f64) -> bool {
        let margin = 0.02 * (self.position_max - self.position_min);
        position > self.position_min + margin
            && position < self.position_max - margin
            && velocity.abs() > 0.01 * self.velocity_max
    }
}

/// Where the driver wants a device's power stage (ros2_control's
/// activate and deactivate; CiA 402's enable operation, disable voltage
/// and quick stop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The drives follow the commands.
    Enabled,
    /// Nothing drives the joints: a drive's power stage off, zero current.
    Disabled,
    /// Stop where it is, as the drive stops on its own (CiA 402's quick
    /// stop), then off: the loop is ending on a fault.
    QuickStop,
}

/// The plant the driver owns: a simulation (with its operator) or hardware.
/// It lives in the driver's thread (a bus port is not `Send`).
pub trait Device {
    /// The joints' hard limits, one per joint.
    fn limits(&self) -> &[JointLimits];

    /// Applies `command` (already limited by the driver) for one period of
    /// `dt_s` and advances the device.
    fn step(&mut self, command: &MotorCommand, dt_s: f64);

    /// Reads the sensors: fills the joint fields of `state` (not the header).
    fn read(&mut self, state: &mut DeviceState);

    /// Puts the power stage where the driver wants it, when that changes:
    /// `Enabled` when its output turns on (the start, a release),
    /// `Disabled` when it turns off (an e-stop, a stop, a latched fault,
    /// the end), `QuickStop` when the loop ends on the device's fault. Until
    /// `Enabled` a device drives nothing, whatever [`Device::step`] is
    /// given. A simulation has no stage: its commands say it all.
    fn set_stage(&mut self, _stage: Stage) {}

    /// A fault of the hardware seen in the last [`Device::read`] (no
    /// feedback, a bus error, over-temperature): the driver turns the output
    /// off, latches and ends this device's loop, as for an impossible state.
    /// Cheap and allocation-free: the loop asks every cycle.
    fn fault(&self) -> bool {
        false
    }

    /// The last [`Device::read`] brought nothing new from a device that this
    /// host's stalls stop too (a simulated drive on a virtual bus, in real
    /// time): the driver takes the command computed from that state as not
    /// fresh, so its watchdog turns the output off and resumes as after a
    /// stalled controller. A silence that outlasts the resume window is a
    /// [`Device::fault`], as for any drive. Cheap: the loop asks every cycle.
    fn feedback_stale(&self) -> bool {
        false
    }

    /// What the fault was, in words (asked once, off the loop).
    fn describe_fault(&self) -> String {
        String::new()
    }

    /// Counters of the device's own, for the driver's report (asked once,
    /// off the loop): for hardware, frames received and ignored.
    fn counters(&self) -> Vec<(String, u64)> {
        Vec::new()
    }
}

/// The device's low-level loop: from a state and a behaviour reference, a command.
pub trait Controller: Send {
    /// One step. `reference` is the behaviour's latest output (the safe one
    /// when the controller has fallen back). Writes mode, set points and the
    /// diagnostics fields of `command`; the role fills the header.
    fn update(&mut self, state: &DeviceState, reference: &BehaviourRef, command: &mut MotorCommand);

    /// Forgets internal state (integrators, filters), for a restart.
    fn reset(&mut self);
}

/// A simulated device with its operator, built from a session.
pub struct Simulation {
    /// The plant and operator.
    pub device: Box<dyn Device>,
    /// How long the operator's movements last, s.
    pub natural_duration_s: f64,
}

/// Which device joints the behaviour acts on, in plugin order (`joints = [...]`, default all).
pub fn joint_map(
    spec: &session::BehaviourSpec,
    limits: &[JointLimits],
) -> Result<Vec<usize>, String> {
    match spec.params.get("joints") {
        None => Ok((0..limits.len().min(tonus_messages::MAX_JOINTS)).collect()),
        Some(toml::Value::Array(names)) => {
            let all = || {
                limits
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            if names.is_empty() {
                return Err(format!(
                    "`joints` names no joint; name at least one of {} (or leave it out for all)",
                    all()
                ));
            }
            let mut map: Vec<usize> = Vec::new();
            for n in names {
                let n = n.as_str().ok_or("`joints` lists joint names as strings")?;
                let d = limits.iter().position(|l| l.name == n).ok_or_else(|| {
                    format!("no joint {n:?} on this device; its joints: {}", all())
                })?;
                if map.contains(&d) {
                    return Err(format!("`joints` names {n:?} twice; name each joint once"));
                }
                map.push(d);
            }
            Ok(map)
        }
        Some(_) => Err("`joints` must be a list of joint names".into()),
    }
}

/// How many behaviour steps a cross-fade of `crossfade_s` takes at a
/// behaviour step of `behaviour_dt_s` (at least one).
pub fn fade_steps(crossfade_s: f64, behaviour_dt_s: f64) -> u32 {
    ((crossfade_s / behaviour_dt_s).round() as u32).max(1)
}

/// A validated profile of one robot.
pub trait Profile: Send + Sync {
    /// `[device]` of the profile.
    fn device(&self) -> &DeviceSection;

    /// The joints' hard limits.
    fn limits(&self) -> Vec<JointLimits>;

    /// Builds the simulated device with the operator described at `at` in
    /// `session` (absent: the device's default operator).
    fn simulate(&self, session: &Source, at: &[Key]) -> Result<Simulation, ConfigError>;

    /// Builds the controller, with the overrides at `at` in `session` if present.
    fn controller(&self, session: &Source, at: &[Key]) -> Result<Box<dyn Controller>, ConfigError>;

    /// The backend the trainer runs, with the session's `[trainer.backend]`
    /// at `at` (checked by `tonus check`). A robot without hardware support
    /// runs simulated and refuses the table.
    fn backend(&self, session: &Source, at: &[Key]) -> Result<Backend, ConfigError> {
        match session.deserialize_at::<toml::Table>(at)? {
            None => Ok(Backend::simulated()),
            Some(_) => Err(session.error_at(
                at,
                format!(
                    "a {} runs simulated only: it has no hardware backend to choose",
                    self.device().kind
                ),
            )),
        }
    }

    /// Opens the device the driver runs: the simulation, or the hardware
    /// of [`Profile::backend`] (an error says what did not answer, and where).
    fn open(&self, o: &Opening<'_>) -> Result<Box<dyn Device>, String> {
        Ok(self
            .simulate(o.session, o.operator_at)
            .map_err(|e| e.to_string())?
            .device)
    }
}

/// Which backend runs a trainer's device: the profile's `[backend]`, with
/// the session's `[trainer.backend]` over it. A profile names its backends
/// (the simulation, `c620`, `canopen`, whatever its crate opens); this is
/// what the runtime needs to know of one, not a list of them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Backend {
    /// The backend's name as the profile writes it (`simulated`, `c620`,
    /// `canopen`).
    pub kind: String,
    /// Its bus, as a user names it (`can0`, `sim:NAME`); None: simulated.
    pub bus: Option<String>,
    /// The bus's bit rate, bit/s.
    pub bitrate_bit_s: f64,
    /// What answers on it, for messages (`C620 drive 1`, `EPOS2 node 1`).
    pub drive: String,
    /// The session asks for a simulated drive of this kind (`c620`,
    /// `epos2`) on its virtual bus: the supervisor starts `tonus can
    /// sim-drive` for the trainer.
    pub simulated_drive: Option<String>,
    /// The frames each period puts on the bus (for the bus budget).
    pub frames: Vec<BusFrame>,
}

impl Backend {
    /// The simulation.
    pub fn simulated() -> Self {
        Self {
            kind: "simulated".into(),
            ..Self::default()
        }
    }
}

/// One frame a backend puts on its bus every period.
#[derive(Debug, Clone, PartialEq)]
pub struct BusFrame {
    /// Its identifier (11 bits).
    pub id: u32,
    /// Its data bytes, 0-8.
    pub bytes: u8,
    /// Who sends it, for messages (`SYNC`, `RPDO1 of node 1`).
    pub what: String,
    /// Frames that several trainers' drives share (the C620's set-point
    /// frame of drives 1-4): one process must compose it.
    pub shared: bool,
}

impl BusFrame {
    /// Its length on the wire with worst-case bit stuffing, bits: a
    /// standard frame of `n` bytes is 47 + 8n bits with its interframe
    /// space, and up to ⌊(34 + 8n − 1)/4⌋ stuff bits (Davis et al., 2007).
    pub fn worst_case_bits(&self) -> u32 {
        let n = u32::from(self.bytes.min(8));
        47 + 8 * n + (34 + 8 * n - 1) / 4
    }
}

/// What the driver gives a profile to open a trainer's device.
pub struct Opening<'a> {
    /// The session file.
    pub session: &'a Source,
    /// Where the trainer's `[trainer.operator]` sits.
    pub operator_at: &'a [Key],
    /// Where the trainer's `[trainer.backend]` sits.
    pub backend_at: &'a [Key],
    /// The session's namespace base (a virtual bus lives in it).
    pub base: &'a str,
    /// The session runs in lockstep: a simulated drive answers each command.
    pub lockstep: bool,
}

/// A kind of device: what a profile's `device.kind` names, and how its
/// profiles are read.
#[derive(Clone, Copy)]
pub struct DeviceKind {
    /// The value of `device.kind` in its profiles.
    pub name: &'static str,
    /// Reads and validates a profile of this kind.
    pub load: fn(&Source) -> Result<Box<dyn Profile>, ConfigError>,
}

/// Reading the roles' JSON reports back: serde_json writes a non-finite
/// number as `null`, which these read as NaN, so a report with a figure
/// that blew up stays readable (`#[serde(deserialize_with = ...)]`).
pub mod lenient {
    use serde::{Deserialize, Deserializer};

    /// An `f64` that may be `null` (NaN).
    pub fn f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    /// A list of `f64`s, any of which may be `null` (NaN).
    pub fn vec_f64<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?
            .into_iter()
            .map(|v| v.unwrap_or(f64::NAN))
            .collect())
    }

    #[cfg(test)]
    mod tests {
        #[derive(serde::Serialize, serde::Deserialize)]
        struct R {
            #[serde(deserialize_with = "super::f64")]
            x: f64,
            #[serde(deserialize_with = "super::vec_f64")]
            v: Vec<f64>,
        }

        #[test]
        fn non_finite_figures_survive_the_round_trip() {
            let text = serde_json::to_string(&R {
                x: f64::INFINITY,
                v: vec![1.0, f64::NAN],
            })
            .unwrap();
            assert_eq!(text, r#"{"x":null,"v":[1.0,null]}"#);
            let r: R = serde_json::from_str(&text).unwrap();
            assert!(r.x.is_nan() && r.v[0] == 1.0 && r.v[1].is_nan());
        }
    }
}
