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
//! - **a drive of this host** (on a virtual bus, in real time: a simulated
//!   drive) stops when the host stalls, as the driver's controller does: its
//!   silence latches only `stall_resume_s` later than a wire's drive's.
//!   Meanwhile [`DriveLink::stale`] says the feedback is old, the driver
//!   takes no command computed from it as fresh, and its watchdog turns the
//!   output off and resumes as after a stalled controller. In lockstep the
//!   link waits for each answer, so no stall makes a silence there;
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
    /// In real time on a bus of this host's processes
    /// ([`Bus::on_this_host`]), how much longer than `feedback_timeout_s`
    /// a silence may be this host's stall before it latches (the profile's
    /// `watchdog_resume_s`), s.
    pub stall_resume_s: f64,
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
    /// Silent periods taken for this host's stall, beyond `timeout_cycles`
    /// (0: the bus has a wire, or the session runs in lockstep).
    stall_cycles: u64,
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
        let stall_cycles = if !cfg.lockstep && bus.on_this_host() {
            (cfg.stall_resume_s.max(0.0) / period).round() as u64
        } else {
            0
        };
        let mut link = Self {
            bus,
            drive,
            awaiting: false,
            silent_cycles: 0,
            timeout_cycles: ((cfg.feedback_timeout_s / period).round() as u64).max(1),
            stall_cycles,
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
            if self.silent_cycles >= self.timeout_cycles + self.stall_cycles {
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

    /// The last [`DriveLink::read`] brought no feedback from a drive of this
    /// host (see the module): what the driver has of it is old.
    pub fn stale(&self) -> bool {
        self.stall_cycles > 0 && self.silent_cycles > 0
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
            Fault::Silent(n) => {
                let stall = if self.stall_cycles > 0 {
                    format!(
                        ", and {} s more for a drive of this host, which the host's stalls \
                         stop: watchdog_resume_s",
                        self.cfg.stall_resume_s
                    )
                } else {
                    String::new()
                };
                format!(
                    "no feedback from {drive} on {bus} for {n} cycles (the profile's \
                     feedback_timeout_s is {} s{stall}): output off; restart the driver once \
                     the drive answers",
                    self.cfg.feedback_timeout_s
                )
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    /// A bus on which the drive answers each set-point with its feedback,
    /// until `silent` is set.
    struct Echo {
        host: bool,
        silent: Arc<AtomicBool>,
        answer: Option<Frame>,
    }

    impl Bus for Echo {
        fn name(&self) -> &str {
            "test"
        }
        fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
            if !self.silent.load(Ordering::Relaxed) {
                self.answer = Some(*frame);
            }
            Ok(())
        }
        fn recv(&mut self, _deadline_ns: u64) -> Result<Option<Frame>, BusError> {
            Ok(self.answer.take())
        }
        fn on_this_host(&self) -> bool {
            self.host
        }
    }

    /// A drive whose every frame back is its feedback.
    struct Plain {
        fed: bool,
    }

    impl Drive for Plain {
        fn describe(&self) -> String {
            "drive 1".into()
        }
        fn begin(&mut self, bus: &mut dyn Bus) -> Result<(), BusError> {
            bus.send(&Frame::new(1, &[]))
        }
        fn ready(&self) -> bool {
            self.fed
        }
        fn waiting_for(&self, bus: &str, _within_s: f64) -> String {
            format!("nothing on {bus}")
        }
        fn send(&mut self, bus: &mut dyn Bus, _setpoint: Setpoint) -> Result<(), BusError> {
            bus.send(&Frame::new(1, &[]))
        }
        fn take(&mut self, _frame: &Frame, _bus: &mut dyn Bus) -> Taken {
            self.fed = true;
            Taken::Feedback
        }
        fn feedback(&self) -> Option<Feedback> {
            self.fed.then(Feedback::default)
        }
        fn stop(&mut self, _bus: &mut dyn Bus) {}
    }

    /// A link at 1 kHz (5 ms feedback timeout, 250 ms stall window), and
    /// the switch that silences its drive.
    fn link(host: bool, lockstep: bool) -> (DriveLink, Arc<AtomicBool>) {
        let silent = Arc::new(AtomicBool::new(false));
        let bus = Echo {
            host,
            silent: silent.clone(),
            answer: None,
        };
        let cfg = LinkConfig {
            period_s: 1e-3,
            feedback_timeout_s: 5e-3,
            answer_timeout_s: 0.1,
            temperature_limit_c: None,
            fault_ramp_s: 0.01,
            lockstep,
            stall_resume_s: 0.25,
        };
        let link = DriveLink::open(Box::new(bus), Box::new(Plain { fed: false }), cfg, &mut ())
            .expect("the drive answers");
        (link, silent)
    }

    /// `n` periods: a set-point out, what came back in.
    fn periods(link: &mut DriveLink, n: usize) {
        for _ in 0..n {
            link.send(Setpoint::Off);
            link.read(&mut ());
        }
    }

    /// Periods of silence until the link latches its fault, and in how
    /// many of them it called its feedback stale.
    fn silent_until_latched(link: &mut DriveLink, silent: &AtomicBool) -> (u64, u64) {
        for _ in 0..10 {
            periods(link, 1);
            assert!(!link.stale() && link.fault().is_none());
        }
        silent.store(true, Ordering::Relaxed);
        let (mut silent_periods, mut stale) = (0, 0);
        while link.fault().is_none() {
            assert!(silent_periods < 1000, "never latched");
            periods(link, 1);
            silent_periods += 1;
            stale += u64::from(link.stale());
        }
        (silent_periods, stale)
    }

    #[test]
    fn a_wire_drives_silence_latches_at_the_feedback_timeout() {
        let (mut l, silent) = link(false, false);
        assert_eq!(silent_until_latched(&mut l, &silent), (5, 0));
        assert_eq!(l.fault(), Some(&Fault::Silent(5)));
        assert!(
            l.describe_fault()
                .starts_with("no feedback from drive 1 on test for 5 cycles (the profile's feedback_timeout_s is 0.005 s)"),
            "{}",
            l.describe_fault()
        );
    }

    #[test]
    fn a_drive_of_this_host_is_stale_first_and_latches_a_stall_window_later() {
        let (mut l, silent) = link(true, false);
        // Stale from the first silent period (the driver's watchdog trips
        // on it), latched after 5 + 250.
        assert_eq!(silent_until_latched(&mut l, &silent), (255, 255));
        assert_eq!(l.fault(), Some(&Fault::Silent(255)));
        assert!(
            l.describe_fault().contains(
                "for 255 cycles (the profile's feedback_timeout_s is 0.005 s, and 0.25 s more \
                 for a drive of this host"
            ),
            "{}",
            l.describe_fault()
        );
        // Answering again within the window, it is fresh at once.
        let (mut l, silent) = link(true, false);
        periods(&mut l, 10);
        silent.store(true, Ordering::Relaxed);
        periods(&mut l, 100);
        assert!(l.stale() && l.fault().is_none());
        silent.store(false, Ordering::Relaxed);
        periods(&mut l, 1);
        assert!(!l.stale() && l.fault().is_none());
    }

    #[test]
    fn in_lockstep_a_drive_of_this_host_latches_at_the_feedback_timeout() {
        let (mut l, silent) = link(true, true);
        assert_eq!(silent_until_latched(&mut l, &silent), (5, 0));
    }
}
