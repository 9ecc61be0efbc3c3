//! Fixed-size payloads of a trainer's topics.
//!
//! Every message carries a sequence number and a timestamp; a reply names the
//! sequence number of the [`DeviceState`] it was computed from, so latency and
//! staleness can be measured anywhere.
//!
//! Units are SI, and a joint's kind says which: the joint fields are named
//! for the quantity (`position`, `velocity`, `effort`, as ROS's JointState
//! and the plugin ABI name them), and carry rad, rad/s, rad/s², N·m, N·m/rad
//! and N·m·s/rad on a revolute joint, m, m/s, m/s², N, N/m and N·s/m on a
//! prismatic one. A trainer's joint kinds are in its profile, its reports and
//! its recordings' metadata; `tonus_device::JointKind::units` names each
//! quantity's unit per kind. Every other field names its unit.
//!
//! ```
//! use tonus_messages::{DeviceState, MAX_JOINTS};
//! let mut state = DeviceState::default();
//! state.seq = 7;
//! state.joints = 1;
//! state.position[0] = 1.2;
//! assert_eq!(state.position.len(), MAX_JOINTS);
//! ```

#![warn(missing_docs)]

use iceoryx2::prelude::ZeroCopySend;

/// The most joints a trainer may have (the exoskeleton uses four).
pub const MAX_JOINTS: usize = 8;

/// Per-joint values, one slot per joint; unused slots stay zero.
pub type Joints = [f64; MAX_JOINTS];

/// Lifecycle of the driver, as published in [`DeviceState::driver_state`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriverState {
    /// Output off, waiting for the other roles.
    Disabled = 0,
    /// Output on, ramping the torque limit up.
    Enabling = 1,
    /// Output on, commands applied.
    Active = 2,
    /// Output off after a fault (watchdog, limit); latched until re-enabled.
    FaultLatched = 3,
    /// Output off, shutting down.
    Stopping = 4,
}

impl DriverState {
    /// Decodes the wire value; unknown values read as `FaultLatched`.
    pub fn from_u32(value: u32) -> Self {
        match value {
            0 => Self::Disabled,
            1 => Self::Enabling,
            2 => Self::Active,
            4 => Self::Stopping,
            _ => Self::FaultLatched,
        }
    }
}

/// What the driver measured at one tick, published every period.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("tonus::DeviceState.3")]
pub struct DeviceState {
    /// Tick number, from 0 at the start of the session.
    pub seq: u64,
    /// Device time of the sample since the session started, ns.
    pub time_ns: u64,
    /// CLOCK_MONOTONIC when the sample was published, ns.
    pub publish_mono_ns: u64,
    /// Number of joints in use.
    pub joints: u32,
    /// [`DriverState`] as u32.
    pub driver_state: u32,
    /// Output (joint) position: rad, or m on a prismatic joint.
    pub position: Joints,
    /// Output velocity, filtered derivative of the position: rad/s (m/s).
    pub velocity: Joints,
    /// Output acceleration, filtered second derivative of the position:
    /// rad/s² (m/s²).
    pub acceleration: Joints,
    /// Motor position reflected to the joint side of the spring: rad (m).
    pub motor_position: Joints,
    /// Motor velocity reflected to the joint side: rad/s (m/s).
    pub motor_velocity: Joints,
    /// Torque (force) in the series spring, sign as the device's paper
    /// defines it: N·m (N).
    pub spring_effort: Joints,
    /// Estimated torque (force) the person applies to the joint (eq. 17 on
    /// the task trainer): N·m (N).
    pub interaction_effort: Joints,
    /// Actuator effort the driver applied during the last period: an
    /// effort-mode joint's command after the driver's limits, ramps and
    /// bumper (N·m, or N on a prismatic joint); 0 for a joint driven by
    /// velocity or position, or off. Written by the driver, not the device.
    pub applied_effort: Joints,
    /// `seq` of the last [`DriverControl`] request the driver took, 0 before
    /// the first: a client that sent one knows from the first state naming
    /// it that its request was applied in that cycle.
    pub control_seq: u64,
    /// CLOCK_MONOTONIC when the driver took that request, ns (0 before the
    /// first): its cycle applied it from then on. A client that reads the
    /// state later (a new subscriber waits for the trainer's seat) still
    /// knows when its e-stop turned the output off.
    pub control_mono_ns: u64,
}

/// What the active behaviour asks of each joint, computed from one [`DeviceState`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("tonus::BehaviourRef")]
pub struct BehaviourRef {
    /// Reference number, counting up from 0.
    pub seq: u64,
    /// `seq` of the state this reference was computed from.
    pub state_seq: u64,
    /// CLOCK_MONOTONIC when published, ns.
    pub publish_mono_ns: u64,
    /// Number of joints in use.
    pub joints: u32,
    /// Bit field of [`BehaviourRef::FLAG_SAFE`] and friends.
    pub flags: u32,
    /// Identifier of the behaviour instance that produced it (changes on swap).
    pub behaviour_instance: u64,
    /// Torque (force) the behaviour renders on the person's limb at each
    /// joint, N·m (N): a resisting tissue gives one against the motion.
    pub effort: Joints,
    /// Optional impedance the controller may use: stiffness, per joint,
    /// N·m/rad (N/m).
    pub stiffness: Joints,
    /// Optional impedance: damping, per joint, N·m·s/rad (N·s/m).
    pub damping: Joints,
    /// Bit i set: joint i's impedance fields are valid.
    pub impedance_mask: u32,
    /// Padding to keep the layout free of implicit gaps.
    pub reserved: u32,
}

impl BehaviourRef {
    /// Produced by the built-in safe behaviour, not by a plugin.
    pub const FLAG_SAFE: u32 = 1;
    /// Produced during a cross-fade between two behaviours.
    pub const FLAG_CROSSFADE: u32 = 2;
    /// An active behaviour (one that may give the person energy, an
    /// assistance) is in it: the passivity controller only observes it.
    pub const FLAG_ACTIVE: u32 = 4;
}

/// How the driver interprets a joint's command.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandMode {
    /// No output: the actuator is off.
    Off = 0,
    /// `effort` is an actuator torque (N·m) or force (N) at the joint side of the gearing.
    Effort = 1,
    /// `velocity` is an actuator velocity set point.
    Velocity = 2,
    /// `position` is an actuator position set point.
    Position = 3,
}

impl CommandMode {
    /// Decodes the wire value; unknown values read as `Off`.
    pub fn from_u32(value: u32) -> Self {
        match value {
            1 => Self::Effort,
            2 => Self::Velocity,
            3 => Self::Position,
            _ => Self::Off,
        }
    }
}

/// What the controller asks of the actuators, computed from one [`DeviceState`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("tonus::MotorCommand.2")]
pub struct MotorCommand {
    /// Command number, counting up from 0.
    pub seq: u64,
    /// `seq` of the state this command was computed from.
    pub state_seq: u64,
    /// `seq` of the behaviour reference it used.
    pub ref_seq: u64,
    /// CLOCK_MONOTONIC when published, ns.
    pub publish_mono_ns: u64,
    /// Number of joints in use.
    pub joints: u32,
    /// Bit field of [`MotorCommand::FLAG_FALLBACK`].
    pub flags: u32,
    /// [`CommandMode`] per joint, as u32.
    pub mode: [u32; MAX_JOINTS],
    /// Actuator effort at the joint side (N·m, or N on a prismatic joint).
    pub effort: Joints,
    /// Actuator velocity set point (joint side), rad/s (m/s).
    pub velocity: Joints,
    /// Actuator position set point (joint side), rad (m).
    pub position: Joints,
    /// Diagnostics: the interaction torque (force) the controller wants the
    /// person to feel, N·m (N).
    pub desired_effort: Joints,
    /// Diagnostics: the interaction torque (force) the controller estimates
    /// the person feels, N·m (N).
    pub estimated_effort: Joints,
    /// The passivity observer: the energy the behaviour has given the
    /// person since it took over, J (negative: it took energy).
    pub behaviour_energy_j: Joints,
    /// The damping the passivity controller added this period, N·m·s/rad
    /// (N·s/m); 0 while the behaviour stays passive.
    pub added_damping: Joints,
}

impl MotorCommand {
    /// The controller used its built-in safe behaviour: the reference was stale.
    pub const FLAG_FALLBACK: u32 = 1;
}

/// Which process a [`Heartbeat`] comes from.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Owns the device and the clock.
    Driver = 1,
    /// Low-level control loop.
    Controller = 2,
    /// Runs the behaviour plugins.
    BehaviourHost = 3,
    /// Spawns and watches the others.
    Supervisor = 4,
    /// Writes the trainer's topics to an MCAP file.
    Recorder = 5,
}

impl Role {
    /// Every role, in the order of their codes.
    pub const ALL: [Role; 5] = [
        Role::Driver,
        Role::Controller,
        Role::BehaviourHost,
        Role::Supervisor,
        Role::Recorder,
    ];

    /// Its name: in its process's command line, its iceoryx2 node, its
    /// report, and what a person reads.
    pub const fn name(self) -> &'static str {
        match self {
            Role::Driver => "driver",
            Role::Controller => "controller",
            Role::BehaviourHost => "behaviour-host",
            Role::Supervisor => "supervisor",
            Role::Recorder => "recorder",
        }
    }

    /// The role named `name`.
    pub fn from_name(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.name() == name)
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How a role's loop thread is scheduled, as its heartbeat carries it (the
/// whole account, with the reason in words, is in the role's report).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("tonus::RealtimeState")]
pub struct RealtimeState {
    /// [`RealtimeState::POLICY_OTHER`], [`RealtimeState::POLICY_FIFO`]; 0: not told yet.
    pub policy: u32,
    /// The real-time priority (0 at normal priority).
    pub priority: u32,
    /// The CPU the loop thread last ran on (-1: not known).
    pub cpu: i32,
    /// Bit 0: memory locked ([`RealtimeState::FLAG_LOCKED`]); bits 8 to 15:
    /// why real time is not in use, a `tonus_realtime::WhyNot` code (0: it is).
    pub flags: u32,
}

impl RealtimeState {
    /// The loop runs at normal priority (SCHED_OTHER).
    pub const POLICY_OTHER: u32 = 1;
    /// The loop runs at SCHED_FIFO.
    pub const POLICY_FIFO: u32 = 2;
    /// Its memory is locked (mlockall).
    pub const FLAG_LOCKED: u32 = 1;

    /// The why-not code of `flags`.
    pub fn why_not(&self) -> u32 {
        (self.flags >> 8) & 0xff
    }
}

/// Liveness and loop figures of one role, published a few times a second.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("tonus::Heartbeat.4")]
pub struct Heartbeat {
    /// Heartbeat number.
    pub seq: u64,
    /// CLOCK_MONOTONIC when published, ns.
    pub publish_mono_ns: u64,
    /// [`Role`] as u32.
    pub role: u32,
    /// Process id of the role.
    pub pid: u32,
    /// Role-specific state (the driver: [`DriverState`]).
    pub state: u32,
    /// Bit field of role-specific flags (the controller: in fallback).
    pub flags: u32,
    /// Loop cycles completed.
    pub cycles: u64,
    /// Cycles that missed their deadline.
    pub missed_deadlines: u64,
    /// Faults reported so far (the driver: watchdog trips, overspeed
    /// trips and e-stops).
    pub faults: u64,
    /// The driver: watchdog trips it ramped back from by itself, the same
    /// controller commanding again (the machine's stalls).
    pub resumes: u64,
    /// Latest `DeviceState::seq` the role has seen.
    pub last_state_seq: u64,
    /// The driver: median state-to-command latency over the last heartbeat period, µs.
    pub latency_p50_us: f64,
    /// The driver: largest state-to-command latency over the last heartbeat period, µs.
    pub latency_max_us: f64,
    /// The driver: the largest |effort| applied so far, per the first joint.
    pub effort_peak: f64,
    /// The controller: the passivity observer's energy, what the behaviour
    /// has given the person since it took over, summed over the joints, J.
    pub energy_j: f64,
    /// The controller: periods the passivity controller added damping in.
    pub passivity_cycles: u64,
    /// How the role's loop thread is scheduled.
    pub realtime: RealtimeState,
}

impl Heartbeat {
    /// Controller flag: the built-in safe behaviour is in use.
    pub const FLAG_FALLBACK: u32 = 1;
    /// The role has set up its ports and waits for the clock.
    pub const FLAG_READY: u32 = 2;
    /// Driver: the latched fault is an e-stop (only a person re-enables it).
    pub const FLAG_ESTOPPED: u32 = 4;
    /// The role's loop has ended and its output is off: it is writing its
    /// report and closing its ports, then exits.
    pub const FLAG_ENDED: u32 = 8;
    /// Driver: the latched fault is an over-speed trip (a person releases
    /// it, unless the profile lets the supervisor re-enable it).
    pub const FLAG_OVERSPEED: u32 = 16;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_no_implicit_padding() {
        // 8-byte aligned, sizes are the sum of their fields.
        assert_eq!(
            core::mem::size_of::<DeviceState>(),
            8 * 3 + 4 * 2 + 8 * 8 * MAX_JOINTS + 8 * 2
        );
        assert_eq!(
            core::mem::size_of::<BehaviourRef>(),
            8 * 3 + 4 * 2 + 8 + 8 * 3 * MAX_JOINTS + 4 * 2
        );
        assert_eq!(
            core::mem::size_of::<MotorCommand>(),
            8 * 4 + 4 * 2 + 4 * MAX_JOINTS + 8 * 7 * MAX_JOINTS
        );
        assert_eq!(
            core::mem::size_of::<Heartbeat>(),
            8 * 2 + 4 * 4 + 8 * 5 + 8 * 3 + 8 * 2 + 16
        );
    }

    #[test]
    fn enums_round_trip() {
        for s in [
            DriverState::Disabled,
            DriverState::Enabling,
            DriverState::Active,
            DriverState::FaultLatched,
            DriverState::Stopping,
        ] {
            assert_eq!(DriverState::from_u32(s as u32), s);
        }
        assert_eq!(CommandMode::from_u32(99), CommandMode::Off);
    }
}

/// Copies `s` into a fixed, NUL-padded byte field (truncated on a char boundary).
pub fn write_str(field: &mut [u8], s: &str) {
    field.fill(0);
    let mut n = s.len().min(field.len().saturating_sub(1));
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    field[..n].copy_from_slice(&s.as_bytes()[..n]);
}

/// A digest (a plugin's `library_sha256`) as lowercase hex, as `sha256sum`
/// prints it.
pub fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// Reads a fixed, NUL-padded byte field.
pub fn read_str(field: &[u8]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    String::from_utf8_lossy(&field[..end]).into_owned()
}

/// One parameter of a [`SwapRequest`]: a number, or a word (a choice option).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::ParamEntry")]
pub struct ParamEntry {
    /// Parameter or choice name, NUL-padded.
    pub key: [u8; 48],
    /// The word, when `is_text` is 1.
    pub text: [u8; 16],
    /// The number, when `is_text` is 0.
    pub number: f64,
    /// 1: `text` holds the value.
    pub is_text: u32,
    /// Padding.
    pub reserved: u32,
}

impl Default for ParamEntry {
    fn default() -> Self {
        Self {
            key: [0; 48],
            text: [0; 16],
            number: 0.0,
            is_text: 0,
            reserved: 0,
        }
    }
}

/// What the supervisor or `tonus estop` asks of a driver.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriverRequest {
    /// Nothing.
    None = 0,
    /// Output off at once, latched.
    EStop = 1,
    /// Leave a latched fault: ramp the output back on.
    Enable = 2,
}

/// A request to a driver, on its control topic; `seq` counts requests.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("tonus::DriverControl")]
pub struct DriverControl {
    /// Request number: the driver acts once per new number.
    pub seq: u64,
    /// CLOCK_MONOTONIC when sent, ns.
    pub sent_mono_ns: u64,
    /// [`DriverRequest`] as u32.
    pub request: u32,
    /// Padding.
    pub reserved: u32,
}

/// Most parameters a swap request carries.
pub const MAX_SWAP_PARAMS: usize = 24;

/// Asks a behaviour host to swap to another behaviour (request-response).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::SwapRequest")]
pub struct SwapRequest {
    /// Plugin name or library path, NUL-padded.
    pub behaviour: [u8; 128],
    /// Entries in use.
    pub count: u32,
    /// 1: reload the active behaviour's library with its parameters (ignores the rest).
    pub reload: u32,
    /// Parameters.
    pub entries: [ParamEntry; MAX_SWAP_PARAMS],
    /// The loop cycle (state seq) at which the new behaviour starts its
    /// shadow steps; 0 (or a cycle already past): at once. A protocol that
    /// swaps at set moments asks ahead with it, so that when the swap
    /// happens does not depend on how fast its request travelled.
    pub start_cycle: u64,
    /// Lockstep only: device time stops at this cycle (its first behaviour
    /// step at or after it) until the host's next swap request arrives; 0:
    /// no hold. A protocol that swaps at set moments names its next moment
    /// here, so that the loop never runs past it before that swap is asked,
    /// however slowly the asker runs. Real time ignores it: a real loop
    /// never waits.
    pub hold_at_cycle: u64,
}

impl Default for SwapRequest {
    fn default() -> Self {
        Self {
            behaviour: [0; 128],
            count: 0,
            reload: 0,
            entries: [ParamEntry::default(); MAX_SWAP_PARAMS],
            start_cycle: 0,
            hold_at_cycle: 0,
        }
    }
}

/// How a swap went, streamed back to the requester.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SwapStatus {
    /// Loaded and created; now in shadow, then cross-fading.
    Accepted = 1,
    /// Refused before anything changed (`message` says why).
    Refused = 2,
    /// The new behaviour has taken over.
    TookOver = 3,
    /// Failed in shadow or during the cross-fade; the previous behaviour stays.
    Failed = 4,
}

impl SwapStatus {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Accepted),
            2 => Some(Self::Refused),
            3 => Some(Self::TookOver),
            4 => Some(Self::Failed),
            _ => None,
        }
    }

    /// Its name as `tonus swap --json` prints it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Accepted => "accepted",
            Self::Refused => "refused",
            Self::TookOver => "took-over",
            Self::Failed => "failed",
        }
    }
}

/// One answer to a [`SwapRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::SwapResponse")]
pub struct SwapResponse {
    /// [`SwapStatus`] as u32.
    pub status: u32,
    /// Padding.
    pub reserved: u32,
    /// The last loop cycle (state seq) before the new behaviour reached the
    /// loop: when accepted, as the control thread read it; when taken over,
    /// the cycle before the loop's first shadow step of it.
    pub requested_cycle: u64,
    /// Loop cycle when the new behaviour took over (0 until then).
    pub takeover_cycle: u64,
    /// Deadlines the driver missed between request and takeover.
    pub missed_deadlines: u64,
    /// Largest per-cycle change of the output effort during the cross-fade,
    /// N·m (N on a prismatic joint).
    pub max_effort_step: f64,
    /// The bound the window implies for that change, N·m (N).
    pub effort_step_bound: f64,
    /// Instance id of the new behaviour.
    pub instance: u64,
    /// Human-readable detail, NUL-padded.
    pub message: [u8; 256],
}

impl Default for SwapResponse {
    fn default() -> Self {
        Self {
            status: 0,
            reserved: 0,
            requested_cycle: 0,
            takeover_cycle: 0,
            missed_deadlines: 0,
            max_effort_step: 0.0,
            effort_step_bound: 0.0,
            instance: 0,
            message: [0; 256],
        }
    }
}

/// What the behaviour host runs, published a few times a second.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::HostStatus")]
pub struct HostStatus {
    /// Status number.
    pub seq: u64,
    /// Active behaviour name ("safe" for the built-in), NUL-padded.
    pub behaviour: [u8; 64],
    /// Active instance id.
    pub instance: u64,
    /// Swaps completed.
    pub swaps: u64,
    /// Plugin faults so far.
    pub faults: u64,
    /// Last fault, NUL-padded.
    pub last_fault: [u8; 128],
    /// SHA-256 of the active plugin file (zeros for the built-in).
    pub library_sha256: [u8; 32],
    /// The active behaviour and its parameters, as a swap would ask for it
    /// (the supervisor re-applies it after a restart).
    pub active: SwapRequest,
}

impl Default for HostStatus {
    fn default() -> Self {
        Self {
            seq: 0,
            behaviour: [0; 64],
            instance: 0,
            swaps: 0,
            faults: 0,
            last_fault: [0; 128],
            library_sha256: [0; 32],
            active: SwapRequest::default(),
        }
    }
}

/// What a [`HostEvent`] reports.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostEventKind {
    /// The host started with this behaviour.
    Started = 1,
    /// A swap was asked for and accepted (loaded, now in shadow).
    SwapAsked = 2,
    /// The new behaviour took over.
    TookOver = 3,
    /// A swap was refused or failed; the previous behaviour stays.
    SwapFailed = 4,
    /// The running behaviour faulted; the safe behaviour runs.
    Faulted = 5,
    /// The host's loop went more than two behaviour steps between two steps
    /// (the detail says `held` or `slow`, and for how long).
    Stalled = 6,
}

impl HostEventKind {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Started),
            2 => Some(Self::SwapAsked),
            3 => Some(Self::TookOver),
            4 => Some(Self::SwapFailed),
            5 => Some(Self::Faulted),
            6 => Some(Self::Stalled),
            _ => None,
        }
    }

    /// The name used in recordings.
    pub fn name(self) -> &'static str {
        match self {
            Self::Started => "started",
            Self::SwapAsked => "swap_asked",
            Self::TookOver => "took_over",
            Self::SwapFailed => "swap_failed",
            Self::Faulted => "fault",
            Self::Stalled => "stalled",
        }
    }
}

/// One thing the behaviour host did, published once per event (a recorder
/// keeps every one; see `tonus_ipc::topics::EVENTS_BEHAVIOUR_HOST`).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::HostEvent.2")]
pub struct HostEvent {
    /// Event number, from 1.
    pub seq: u64,
    /// [`HostEventKind`] as u32.
    pub kind: u32,
    /// Padding.
    pub reserved: u32,
    /// Loop cycle (state seq) the event refers to.
    pub cycle: u64,
    /// Instance id of the behaviour concerned.
    pub instance: u64,
    /// SHA-256 of its plugin file (zeros for the built-in).
    pub library_sha256: [u8; 32],
    /// Behaviour name, NUL-padded.
    pub behaviour: [u8; 64],
    /// Plugin version, NUL-padded.
    pub version: [u8; 32],
    /// Detail, NUL-padded.
    pub detail: [u8; 128],
    /// `took_over`: the cycle of the behaviour's first step (in shadow).
    pub first_cycle: u64,
    /// Parameters in use.
    pub parameter_count: u32,
    /// Padding.
    pub reserved2: u32,
    /// The behaviour's parameters as written (a replay creates it again
    /// from them).
    pub parameters: [ParamEntry; MAX_SWAP_PARAMS],
}

impl Default for HostEvent {
    fn default() -> Self {
        Self {
            seq: 0,
            kind: 0,
            reserved: 0,
            cycle: 0,
            instance: 0,
            library_sha256: [0; 32],
            behaviour: [0; 64],
            version: [0; 32],
            detail: [0; 128],
            first_cycle: 0,
            parameter_count: 0,
            reserved2: 0,
            parameters: [ParamEntry::default(); MAX_SWAP_PARAMS],
        }
    }
}

/// The loop's topics carry a whole execution group in one sample: a slice
/// of one value per trainer, in the group's order, published in the
/// namespace of the group's first trainer (its *leader*). This header comes
/// with every such sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("tonus::GroupHeader")]
pub struct GroupHeader {
    /// Bit i set: slot i holds a value its publisher wrote (a slot not yet
    /// written, before the trainer's first state, reference or command, is
    /// zero and must not be read as one).
    pub written: u64,
}

impl GroupHeader {
    /// Whether slot `slot` holds a written value.
    pub fn has(&self, slot: usize) -> bool {
        slot < 64 && self.written & (1 << slot) != 0
    }
}

/// Where a trainer's values are in its group's samples, published by its
/// driver in the trainer's own namespace (`tonus/seat`) with every
/// heartbeat: a reader that knows only the trainer finds its group here.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::Seat")]
pub struct Seat {
    /// The group's first trainer (the namespace of its samples), NUL-padded.
    pub leader: [u8; 32],
    /// The trainer's slot in the group's samples.
    pub slot: u32,
    /// Trainers in the group (the samples' length).
    pub size: u32,
}

impl Seat {
    /// Trainer `slot` of a group of `size` led by `leader`.
    pub fn new(leader: &str, slot: usize, size: usize) -> Self {
        let mut s = Self {
            leader: [0; 32],
            slot: slot as u32,
            size: size as u32,
        };
        write_str(&mut s.leader, leader);
        s
    }

    /// The leader's id.
    pub fn leader(&self) -> String {
        read_str(&self.leader)
    }
}

impl Default for Seat {
    fn default() -> Self {
        Self::new("", 0, 1)
    }
}

/// Most trainers one session runs.
pub const MAX_TRAINERS: usize = 64;

/// Lifecycle of a trainer as the supervisor sees it.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrainerState {
    /// Roles starting, driver enabling.
    Enabling = 0,
    /// Running with its behaviour.
    Active = 1,
    /// Running with the safe behaviour (behaviour host down or stale).
    Fallback = 2,
    /// Output off: a latched driver fault, an e-stop, or a role down.
    Fault = 3,
    /// Stopped.
    Stopped = 4,
}

impl TrainerState {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Self {
        match v {
            0 => Self::Enabling,
            1 => Self::Active,
            2 => Self::Fallback,
            3 => Self::Fault,
            _ => Self::Stopped,
        }
    }

    /// For people.
    pub fn name(self) -> &'static str {
        match self {
            Self::Enabling => "enabling",
            Self::Active => "active",
            Self::Fallback => "fallback",
            Self::Fault => "fault",
            Self::Stopped => "stopped",
        }
    }
}

/// One trainer in a [`SessionStatus`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::TrainerStatus.3")]
pub struct TrainerStatus {
    /// Trainer id, NUL-padded.
    pub id: [u8; 32],
    /// [`TrainerState`] as u32.
    pub state: u32,
    /// Restarts of any role so far.
    pub restarts: u32,
    /// Process ids: driver, controller, behaviour host (0: not running).
    pub pids: [u32; 3],
    /// Bit i set: joint i is prismatic (m, N), clear: revolute (rad, N·m):
    /// the units of its joint fields ([`TrainerStatus::prismatic`]).
    pub prismatic_joints: u32,
    /// Active behaviour, NUL-padded.
    pub behaviour: [u8; 64],
    /// Loop rate over the last status period, Hz.
    pub rate_hz: f64,
    /// Driver cycles.
    pub cycles: u64,
    /// Missed deadlines.
    pub missed_deadlines: u64,
    /// Median state-to-command latency, last period, µs.
    pub latency_p50_us: f64,
    /// Largest state-to-command latency, last period, µs.
    pub latency_max_us: f64,
    /// Faults: plugin faults + driver faults + role failures.
    pub faults: u64,
    /// The latest fault, NUL-padded.
    pub last_fault: [u8; 128],
    /// The MCAP file the trainer is recorded to ("" when not), NUL-padded.
    pub recording: [u8; 256],
    /// How the loops of its driver, controller and behaviour host are
    /// scheduled, as their last heartbeats said.
    pub realtime: [RealtimeState; 3],
    /// The passivity observer: what the behaviour has given the person
    /// since it took over, summed over the joints, J.
    pub behaviour_energy_j: f64,
    /// Periods the passivity controller added damping in.
    pub passivity_cycles: u64,
}

impl TrainerStatus {
    /// Whether joint `j` is prismatic (m, N) rather than revolute (rad, N·m).
    pub fn prismatic(&self, j: usize) -> bool {
        j < 32 && self.prismatic_joints & (1 << j) != 0
    }
}

impl Default for TrainerStatus {
    fn default() -> Self {
        Self {
            id: [0; 32],
            state: TrainerState::Stopped as u32,
            restarts: 0,
            pids: [0; 3],
            prismatic_joints: 0,
            behaviour: [0; 64],
            rate_hz: 0.0,
            cycles: 0,
            missed_deadlines: 0,
            latency_p50_us: 0.0,
            latency_max_us: 0.0,
            faults: 0,
            last_fault: [0; 128],
            recording: [0; 256],
            realtime: [RealtimeState::default(); 3],
            behaviour_energy_j: 0.0,
            passivity_cycles: 0,
        }
    }
}

/// What a supervisor runs, published on the host namespace a few times a second.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::SessionStatus.3")]
pub struct SessionStatus {
    /// Status number.
    pub seq: u64,
    /// Supervisor process id.
    pub pid: u32,
    /// Trainers in use.
    pub count: u32,
    /// Session name, NUL-padded.
    pub session: [u8; 64],
    /// The session file, absolute, NUL-padded (empty when it does not fit).
    pub session_file: [u8; 256],
    /// The session's clock: 0 real time, 1 lockstep.
    pub lockstep: u32,
    /// Padding.
    pub reserved: u32,
    /// Per trainer.
    pub trainers: [TrainerStatus; MAX_TRAINERS],
}

impl SessionStatus {
    /// The trainers it lists (the first `count`).
    pub fn listed(&self) -> &[TrainerStatus] {
        &self.trainers[..(self.count as usize).min(self.trainers.len())]
    }
}

impl Default for SessionStatus {
    fn default() -> Self {
        Self {
            seq: 0,
            pid: 0,
            count: 0,
            session: [0; 64],
            session_file: [0; 256],
            lockstep: 0,
            reserved: 0,
            trainers: [TrainerStatus::default(); MAX_TRAINERS],
        }
    }
}

/// What `tonus restart` asks of the supervisor.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("tonus::SupervisorRequest")]
pub struct SupervisorRequest {
    /// Trainer id, NUL-padded.
    pub trainer: [u8; 32],
    /// Role name ("driver", "controller", "behaviour-host"), NUL-padded.
    pub role: [u8; 32],
}

/// The supervisor's answer.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tonus::SupervisorResponse")]
pub struct SupervisorResponse {
    /// 1: done; 0: refused.
    pub ok: u32,
    /// Padding.
    pub reserved: u32,
    /// Detail, NUL-padded.
    pub message: [u8; 256],
}

impl Default for SupervisorResponse {
    fn default() -> Self {
        Self {
            ok: 0,
            reserved: 0,
            message: [0; 256],
        }
    }
}
