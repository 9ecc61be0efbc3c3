//! One drive interface for every hardware backend, and the bus safety
//! written once over it.
//!
//! A [`Drive`] is a drive's protocol: the frames that bring it up, carry a
//! period's [`Setpoint`] and bring it down, and what its frames mean
//! ([`Taken`]). The C620 ([`crate::c620::C620`]) and a CANopen drive
//! (`tonus-canopen`) implement it. A [`DriveLink`] owns the bus and one
//! drive and does what every backend needs the same way:
//!
//! - **start**: the drive's own start-up (probe, configuration, enable),
//!   answered within `answer_timeout_s`, then its first feedback;
//! - **each period**: the set-point out (nothing but [`Setpoint::Off`]
//!   once a fault is latched), then what came back; in lockstep it waits
//!   for the answer to this period's set-point;
//! - **faults, latched**: no feedback for `feedback_timeout_s`, an error
//!   frame (bus-off, bus errors), a send that fails, what the drive itself
//!   reports (an emergency, a lost heartbeat: [`Taken::Fault`],
//!   [`Drive::check`]); over-temperature ramps the set-point down over
//!   `fault_ramp_s` first, then faults;
//! - **every way out** (a stop, an error, a panic unwinding) ends with the
//!   drive's [`Drive::stop`] frames: a zero set-point, or disable.
//!
//! Frames the drive does not claim go to the device's [`Extra`] (the elbow
//! trainer's joint encoder shares the C620's bus).

use crate::{Bus, BusError, Frame};
pub use tonus_device::Stage;
use tonus_ipc::clock::monotonic_ns;

/// In lockstep, the longest a period waits for the simulated drive's
/// answer (at most the answer timeout): a silent drive's periods add up to
/// its feedback timeout well before the supervisor would take the driver
/// for hung (500 ms without its heartbeat).
pub const LOCKSTEP_ANSWER_S: f64 = 0.05;

/// What a drive is asked to do for one period, SI at its own shaft.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setpoint {
    /// Torque current, A.
    Current(f64),
    /// Torque at the drive's shaft, N·m (a CiA 402 drive in cyclic
    /// synchronous torque).
    Torque(f64),
    /// Position of the drive's position sensor, rad (counted from where
    /// the drive started).
    Position(f64),
    /// Nothing may move: zero current, or the stage disabled (what the
    /// drive does is [`Drive::send`]'s to say).
    Off,
    /// Stop as the drive stops on its own (CiA 402's quick stop), then
    /// off; a drive without one: [`Setpoint::Off`].
    QuickStop,
}

impl Setpoint {
    /// This set-point scaled by `factor` (a derate): a current or torque
    /// shrinks, a position cannot.
    pub fn scaled(self, factor: f64) -> Self {
        match self {
            Setpoint::Current(a) => Setpoint::Current(a * factor),
            Setpoint::Torque(t) => Setpoint::Torque(t * factor),
            other => other,
        }
    }
}

/// A drive's newest feedback, SI at its own shaft.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Feedback {
    /// Its position sensor, rad, counted over turns from its first reading.
    pub position_rad: f64,
    /// Velocity, rad/s (0 where the drive does not report it).
    pub velocity_rad_s: f64,
    /// Actual torque current, A (0 where not reported).
    pub current_a: f64,
    /// The motor's temperature, °C, where the drive reports it.
    pub temperature_c: Option<f64>,
    /// A second encoder the drive reads (an auxiliary input), rad.
    pub aux_position_rad: Option<f64>,
}

/// What a frame meant to the drive.
#[derive(Debug, Clone, PartialEq)]
pub enum Taken {
    /// The period's feedback is complete ([`Drive::feedback`] has it).
    Feedback,
    /// Part of the drive's traffic (an answer, part of a feedback).
    Own,
    /// The drive reports a fault, in its own words: output off.
    Fault(String),
    /// Not the drive's.
    Other,
}

/// A drive's protocol on its bus (see the module).
pub trait Drive: Send {
    /// What the drive is, for messages: `C620 drive 1`, `EPOS2 node 1`.
    fn describe(&self) -> String;

    /// Sends what starts the drive (a probe, its first configuration
    /// request). [`Drive::take`] goes on from the answers.
    fn begin(&mut self, bus: &mut dyn Bus) -> Result<(), BusError>;

    /// Whether it is up (configured, enabled) and has sent its feedback.
    fn ready(&self) -> bool;

    /// Why it is not up on `bus` after `within_s`, for the message when it
    /// never is.
    fn waiting_for(&self, bus: &str, within_s: f64) -> String;

    /// Sends one period's set-point (and whatever the period needs: a
    /// SYNC).
    fn send(&mut self, bus: &mut dyn Bus, setpoint: Setpoint) -> Result<(), BusError>;

    /// Takes one frame from the bus (answering it on `bus` if it must).
    fn take(&mut self, frame: &Frame, bus: &mut dyn Bus) -> Taken;

    /// The newest feedback.
    fn feedback(&self) -> Option<Feedback>;

    /// Once a period after the frames: a fault the drive's own timing
    /// finds (a heartbeat not heard for its consumer time, counted in
    /// periods).
    fn check(&mut self) -> Option<String> {
        None
    }

    /// Sends what leaves it safe on every way out: a zero set-point, or the
    /// stage disabled.
    fn stop(&mut self, bus: &mut dyn Bus);
}

/// What shares the bus with the drive and belongs to the device (an
/// encoder's frames).
pub trait Extra {
    /// Takes a frame the drive did not claim; `true` if it was the device's.
    fn take(&mut self, frame: &Frame) -> bool;
    /// Whether the device has what it needs to start.
    fn ready(&self) -> bool;
    /// What it waits for on `bus` after `within_s`, for the message when it
    /// never comes.
    fn waiting_for(&self, bus: &str, within_s: f64) -> String;
}

/// Nothing else on the bus.
impl Extra for () {
    fn take(&mut self, _: &Frame) -> bool {
        false
    }
    fn ready(&self) -> bool {
        true
    }
    fn waiting_for(&self, _: &str, _: f64) -> String {
        String::new()
    }
}

/// The link's limits, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkConfig {
    /// The loop's period, s.
    pub period_s: f64,
    /// No feedback for this long latches a fault, s.
    pub feedback_timeout_s: f64,
    /// How long the drive may take to come up, s.
    pub answer_timeout_s: f64,
    /// Above this motor temperature the set-point ramps down, then faults.
    pub temperature_limit_c: Option<f64>,
    /// The ramp's length, s.
    pub fault_ramp_s: f64,
    /// The session runs in lockstep: a simulated drive answers each period.
    pub lockstep: bool,
}

/// A latched fault of the drive or its bus.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    /// No feedback for this many periods.
    Silent(u64),
    /// An error frame of this class (the `ERR_*` bits; 0: the adapter
    /// failed).
    Bus(u32),
    /// Sending failed.
    Send,
    /// The motor's temperature, °C, over the limit (after the ramp down).
    Hot(f64),
    /// What the drive reported, in its words.
    Drive(String),
}

/// A drive on its bus, with the bus safety of every backend (see the module).
pub struct DriveLink {
    bus: Box<dyn Bus>,
    drive: Box<dyn Drive>,
    cfg: LinkConfig,
    /// A set-point went out since the last read (lockstep waits for its answer).
    awaiting: bool,
    silent_cycles: u64,
    timeout_cycles: u64,
    ramp_cycles: u64,
    /// Over-temperature: periods of the ramp down left.
    derate: Option<u64>,
    /// Where the driver wants the power stage.
    stage: Stage,
    fault: Option<Fault>,
    received: u64,
    ignored: u64,
    sent: u64,
}

impl DriveLink {
    /// Starts `drive` on `bus` and waits, up to `answer_timeout_s`, until it
    /// is up and `extra` has what it needs.
    pub fn open(
        mut bus: Box<dyn Bus>,
        mut drive: Box<dyn Drive>,
        cfg: LinkConfig,
        extra: &mut dyn Extra,
    ) -> Result<Self, String> {
        let period = cfg.period_s;
        drive.begin(bus.as_mut()).map_err(|e| e.to_string())?;
        let mut link = Self {
            bus,
            drive,
            awaiting: false,
            silent_cycles: 0,
            timeout_cycles: ((cfg.feedback_timeout_s / period).round() as u64).max(1),
            ramp_cycles: ((cfg.fault_ramp_s / period).round() as u64).max(1),
            derate: None,
            stage: Stage::Enabled,
            fault: None,
            received: 0,
            ignored: 0,
            sent: 0,
            cfg,
        };
        let deadline = monotonic_ns() + (cfg.answer_timeout_s * 1e9) as u64;
        while !link.drive.ready() || !extra.ready() {
            if let Some(f) = &link.fault {
                return Err(link.describe(f));
            }
            match link.bus.recv(deadline) {
                Ok(Some(frame)) => {
                    link.take(&frame, extra);
                }
                Ok(None) => {
                    let (bus, within) = (link.bus.name(), cfg.answer_timeout_s);
                    return Err(if link.drive.ready() {
                        extra.waiting_for(bus, within)
                    } else {
                        link.drive.waiting_for(bus, within)
                    });
                }
                Err(e) => return Err(e.to_string()),
            }
        }
        Ok(link)
    }

    /// The bus's name.
    pub fn bus_name(&self) -> &str {
        self.bus.name()
    }

    /// The drive's newest feedback.
    pub fn feedback(&self) -> Option<Feedback> {
        self.drive.feedback()
    }

    /// Puts the power stage where the driver wants it ([`Stage`]): from
    /// the next period, `Disabled` sends [`Setpoint::Off`] and `QuickStop`
    /// [`Setpoint::QuickStop`] whatever the device asks. The link starts
    /// `Enabled`, as the drive's start left it.
    pub fn set_stage(&mut self, stage: Stage) {
        self.stage = stage;
    }

    /// Sends this period's set-point: [`Setpoint::Off`] once a fault is
    /// latched or while the stage is disabled, scaled down during an
    /// over-temperature ramp.
    pub fn send(&mut self, setpoint: Setpoint) {
        let mut s = match (&self.fault, self.stage) {
            (Some(_), _) | (None, Stage::Disabled) => Setpoint::Off,
            (None, Stage::QuickStop) => Setpoint::QuickStop,
            (None, Stage::Enabled) => setpoint,
        };
        if let Some(left) = self.derate {
            s = s.scaled(left as f64 / self.ramp_cycles as f64);
        }
        if self.drive.send(self.bus.as_mut(), s).is_err() && self.fault.is_none() {
            self.fault = Some(Fault::Send);
        }
        self.sent += 1;
        self.awaiting = true;
    }

    /// Takes what came back this period: in real time what arrived since
    /// the last period (a drive streams on its own clock), in lockstep the
    /// answer to this period's set-point. Counts a silent period, ramps
    /// down an overheating motor, latches what the drive reports.
    pub fn read(&mut self, extra: &mut dyn Extra) {
        let expected = !self.cfg.lockstep || self.awaiting;
        let wait_s = self.cfg.answer_timeout_s.min(LOCKSTEP_ANSWER_S);
        let deadline = monotonic_ns() + (wait_s * 1e9) as u64;
        let mut fresh = false;
        loop {
            let wait = if self.cfg.lockstep && self.awaiting {
                deadline
            } else {
                0
            };
            match self.bus.recv(wait) {
                Ok(Some(frame)) => {
                    if self.take(&frame, extra) {
                        fresh = true;
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    self.fault.get_or_insert(Fault::Bus(0));
                    break;
                }
            }
        }
        if fresh || !expected {
            self.silent_cycles = 0;
        } else {
            self.silent_cycles += 1;
            if self.silent_cycles >= self.timeout_cycles {
                self.fault.get_or_insert(Fault::Silent(self.silent_cycles));
            }
        }
        if let Some(why) = self.drive.check() {
            self.fault.get_or_insert(Fault::Drive(why));
        }
        let temperature = self.drive.feedback().and_then(|f| f.temperature_c);
        let hot = temperature
            .zip(self.cfg.temperature_limit_c)
            .is_some_and(|(t, limit)| t > limit);
        if hot && self.derate.is_none() {
            self.derate = Some(self.ramp_cycles);
        }
        if let Some(left) = self.derate {
            if left == 0 {
                self.fault
                    .get_or_insert(Fault::Hot(temperature.unwrap_or(f64::NAN)));
            }
            self.derate = Some(left.saturating_sub(1));
        }
    }

    /// One frame: `true` if it completed the drive's feedback.
    fn take(&mut self, frame: &Frame, extra: &mut dyn Extra) -> bool {
        self.received += 1;
        if frame.is_error() {
            self.fault.get_or_insert(Fault::Bus(frame.id & 0x1FFF_FFFF));
            return false;
        }
        match self.drive.take(frame, self.bus.as_mut()) {
            Taken::Feedback => {
                self.awaiting = false;
                true
            }
            Taken::Own => false,
            Taken::Fault(why) => {
                self.fault.get_or_insert(Fault::Drive(why));
                false
            }
            Taken::Other => {
                if !extra.take(frame) {
                    self.ignored += 1;
                }
                false
            }
        }
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<&Fault> {
        self.fault.as_ref()
    }

    /// The latched fault in words (empty without one).
    pub fn describe_fault(&self) -> String {
        self.fault
            .as_ref()
            .map(|f| self.describe(f))
            .unwrap_or_default()
    }

    fn describe(&self, f: &Fault) -> String {
        let (drive, bus) = (self.drive.describe(), self.bus.name());
        match f {
            Fault::Silent(n) => format!(
                "no feedback from {drive} on {bus} for {n} cycles (the profile's \
                 feedback_timeout_s is {} s): output off; restart the driver once the drive answers",
                self.cfg.feedback_timeout_s
            ),
            Fault::Bus(class) => format!(
                "{bus}: {} (error class {class:#x}): output off; restart the driver once the bus is up",
                crate::describe_error(*class)
            ),
            Fault::Send => format!("{bus}: a set-point for {drive} could not be sent: output off"),
            Fault::Hot(t) => format!(
                "{drive} on {bus}: the motor is at {t} degC, over the profile's {} degC: \
                 current ramped down, output off",
                self.cfg.temperature_limit_c.unwrap_or(f64::NAN)
            ),
            Fault::Drive(why) => format!("{drive} on {bus}: {why}: output off"),
        }
    }

    /// Frames received, ignored (nobody's) and set-points sent.
    pub fn counters(&self) -> Vec<(String, u64)> {
        vec![
            ("can_frames_received".into(), self.received),
            ("can_frames_ignored".into(), self.ignored),
            ("can_frames_sent".into(), self.sent),
        ]
    }
}

impl Drop for DriveLink {
    /// Whatever ends the driver, the drive's last frames leave it safe.
    fn drop(&mut self) {
        self.drive.stop(self.bus.as_mut());
    }
}
