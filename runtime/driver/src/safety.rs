//! The driver's safety state machine, without ports or clocks: what the
//! output may be in cycle `k`, given the requests, whether the command
//! computed from the previous state arrived, and the joint speeds.
//!
//! - **Enabling**: the limited command, scaled up over `enable_cycles`; then
//!   **active**: the limited command.
//! - **Watchdog**: no command computed from one of the last `timeout_cycles`
//!   states, or a joint over its speed limit: fault latched, the last output
//!   faded to zero over `ramp_cycles`.
//! - **E-stop**: latched, output off at once; only an enable request leaves it.
//! - **Resume** (the short way back from a stall): after a watchdog trip,
//!   once `timeout_cycles` consecutive fresh commands have arrived from the
//!   same controller process, within `resume_within_cycles` of the trip (the
//!   latest, when it tripped again while ramping back) and
//!   at most [`MAX_RESUMES`] times in [`RESUME_WINDOW_S`], the output ramps
//!   back on from where the fade had reached, at the enable ramp's rate. A
//!   restarted controller, an over-speed and an e-stop never resume: they
//!   wait for an enable request (the supervisor's policy, or a person).
//!
//! Every trip and e-stop opens an [`OffInterval`], closed when the output is
//! active again; the first [`MAX_INTERVALS`] are kept (preallocated). One
//! that comes while the output ramps back on ends the interval there and
//! opens its own (but a stall during the ramp back from a stall, which goes
//! on with it): an over-speed or an e-stop during a resume is never resumed,
//! and a stall during the ramp after a release resumes like any stall.

use tonus_messages::{DriverRequest, DriverState};
pub use tonus_roles::{Cause, OffInterval, WayBack};

/// How many off intervals a report lists (the first ones).
pub const MAX_INTERVALS: usize = 1024;
/// At most this many resumes in [`RESUME_WINDOW_S`]; more, and a trip waits
/// for an enable request like any other (a machine that stalls that often is
/// not fit to run a person, and the supervisor's incidents say so).
pub const MAX_RESUMES: usize = 3;
/// See [`MAX_RESUMES`], s.
pub const RESUME_WINDOW_S: f64 = 10.0;

/// The timing of a profile, in loop cycles.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// The command timeout (`command_timeout_s`).
    pub timeout_cycles: u64,
    /// The enable ramp (`enable_ramp_s`).
    pub enable_cycles: u64,
    /// The fault ramp (`fault_ramp_s`).
    pub ramp_cycles: u64,
    /// How long after a watchdog trip the driver may resume on its own
    /// (`watchdog_resume_s`; 0: never).
    pub resume_within_cycles: u64,
    /// Loop cycles in [`RESUME_WINDOW_S`].
    pub resume_window_cycles: u64,
}

/// What one cycle's inputs are.
#[derive(Debug, Clone, Copy)]
pub struct Inputs {
    /// A request read this cycle.
    pub request: DriverRequest,
    /// The command computed from the previous state arrived in time.
    pub arrived: bool,
    /// When it arrived (monotonic ns); only read when `arrived`.
    pub arrived_ns: u64,
    /// A joint is over its speed limit.
    pub overspeed: bool,
    /// The controller process the driver last heard from (0: none).
    pub controller_pid: u32,
}

/// What the output is in this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Output {
    /// The limited command, times this (1 when active).
    Scaled(f64),
    /// The output of the cycle before the trip, times this (0: off).
    Fading(f64),
    /// Off.
    Off,
}

/// The open interval's bookkeeping.
#[derive(Debug, Clone, Copy)]
struct Open {
    /// Index into `intervals` (None: the list was full).
    index: Option<usize>,
    start_cycle: u64,
    /// The cycle of its latest trip: a stall during the ramp back from a
    /// stall goes on with the interval, and is resumed within the resume
    /// window of its own trip, not the interval's first.
    trip_cycle: u64,
    cause: Cause,
    /// The controller's pid at the trip.
    pid: u32,
    /// When the last fresh command before the (last) trip arrived, ns.
    last_fresh_ns: Option<u64>,
    /// The stall since the last trip is not timed yet (no fresh command
    /// since it).
    timing_stall: bool,
    /// Consecutive fresh commands since the trip.
    fresh_run: u64,
    /// The longest stall in it: a trip while ramping back from a stall is
    /// the same interval, and its stall counts too.
    stall_ms: Option<f64>,
    controller_restarted: Option<bool>,
    way_back: Option<WayBack>,
    /// It would have resumed but for [`MAX_RESUMES`].
    budget_spent: bool,
    /// Resumes within it.
    resumes: u32,
}

/// The state machine. Preallocated; a cycle allocates nothing.
#[derive(Debug)]
pub struct Safety {
    timing: Timing,
    state: DriverState,
    since: u64,
    estopped: bool,
    /// The last trip was an over-speed.
    overspeed_latched: bool,
    last_fresh_seq: Option<u64>,
    last_fresh_ns: Option<u64>,
    open: Option<Open>,
    intervals: Vec<OffInterval>,
    /// Cycles of the last resumes (a ring).
    recent_resumes: [Option<u64>; MAX_RESUMES],
    /// The enable ramp's share of the command when the watchdog last tripped.
    trip_scale: f64,
    /// The controller process the driver last heard from.
    controller_pid: u32,
    /// Times the watchdog tripped.
    pub trips: u64,
    /// Times a joint exceeded its speed limit.
    pub overspeeds: u64,
    /// E-stops served.
    pub estops: u64,
    /// Enable requests served.
    pub enables: u64,
    /// Times the driver resumed on its own.
    pub resumes: u64,
    /// Cycles with the output off by a fault (latched), e-stops included.
    pub fault_cycles: u64,
    /// Of `fault_cycles`, those latched by an e-stop (asked for, not a fault).
    pub estop_cycles: u64,
    /// Off intervals begun (all, not only the listed ones).
    pub intervals_total: u64,
}

impl Safety {
    /// Enabling from cycle 0.
    pub fn new(timing: Timing) -> Self {
        Self {
            timing,
            state: DriverState::Enabling,
            since: 0,
            estopped: false,
            overspeed_latched: false,
            last_fresh_seq: None,
            last_fresh_ns: None,
            open: None,
            intervals: Vec::with_capacity(MAX_INTERVALS),
            recent_resumes: [None; MAX_RESUMES],
            trip_scale: 0.0,
            controller_pid: 0,
            trips: 0,
            overspeeds: 0,
            estops: 0,
            enables: 0,
            resumes: 0,
            fault_cycles: 0,
            estop_cycles: 0,
            intervals_total: 0,
        }
    }

    /// The state after the last cycle.
    pub fn state(&self) -> DriverState {
        self.state
    }

    /// Latched by an e-stop (only an enable request leaves it).
    pub fn estopped(&self) -> bool {
        self.estopped
    }

    /// Whether the latched fault is an over-speed trip.
    pub fn overspeed_latched(&self) -> bool {
        self.state == DriverState::FaultLatched && self.overspeed_latched
    }

    /// The state the last fresh command was computed from.
    pub fn last_fresh_seq(&self) -> Option<u64> {
        self.last_fresh_seq
    }

    /// Latched by the watchdog: the loop keeps `controller_pid` current.
    pub fn watching_controller(&self) -> bool {
        self.open.is_some_and(|o| o.cause == Cause::Watchdog)
    }

    /// The intervals (the first [`MAX_INTERVALS`]).
    pub fn intervals(&self) -> &[OffInterval] {
        &self.intervals
    }

    /// Cycle `k`. Returns what the output is, and `true` in the cycle the
    /// watchdog or an over-speed tripped (the caller keeps the output it
    /// applied last, to fade it).
    pub fn cycle(&mut self, k: u64, i: &Inputs) -> (Output, bool) {
        self.controller_pid = i.controller_pid;
        if k > 0 && i.arrived {
            self.last_fresh_seq = Some(k - 1);
            if let Some(o) = self.open.as_mut() {
                o.fresh_run += 1;
                if o.timing_stall
                    && let Some(before) = o.last_fresh_ns
                {
                    let ms = i.arrived_ns.saturating_sub(before) as f64 * 1e-6;
                    o.stall_ms = Some(o.stall_ms.map_or(ms, |m| m.max(ms)));
                }
                o.timing_stall = false;
            }
            self.last_fresh_ns = Some(i.arrived_ns);
        } else if let Some(o) = self.open.as_mut() {
            o.fresh_run = 0;
        }
        match i.request {
            DriverRequest::EStop => {
                self.went_off(k, Cause::EStop, i.controller_pid);
                self.state = DriverState::FaultLatched;
                self.estopped = true;
                self.estops += 1;
            }
            DriverRequest::Enable if self.state == DriverState::FaultLatched => {
                self.state = DriverState::Enabling;
                self.estopped = false;
                self.overspeed_latched = false;
                self.since = k;
                self.enables += 1;
                // Only commands from now on count as fresh.
                self.last_fresh_seq = None;
                self.way_back(WayBack::ReEnabled, i.controller_pid);
            }
            _ => {}
        }
        if k == 0 {
            return (Output::Off, false);
        }
        let t = self.timing;
        let running = matches!(self.state, DriverState::Enabling | DriverState::Active);
        let fresh = self
            .last_fresh_seq
            .is_some_and(|s| k - 1 - s < t.timeout_cycles);
        let mut tripped = false;
        if running && (!fresh && k > self.since + t.timeout_cycles || i.overspeed) {
            let cause = if i.overspeed {
                self.overspeeds += 1;
                Cause::Overspeed
            } else {
                self.trips += 1;
                Cause::Watchdog
            };
            // The output's share of the command when it tripped: a resume
            // ramps back from that share faded, never from above it.
            self.trip_scale = if self.state == DriverState::Enabling {
                ((k - self.since) as f64 / t.enable_cycles as f64).min(1.0)
            } else {
                1.0
            };
            self.went_off(k, cause, i.controller_pid);
            self.state = DriverState::FaultLatched;
            self.overspeed_latched = cause == Cause::Overspeed;
            self.since = k;
            tripped = true;
        }
        let (would, budget) = self.may_resume(k, i);
        if !tripped
            && would
            && !budget
            && let Some(o) = self.open.as_mut()
            && !o.budget_spent
        {
            o.budget_spent = true;
            self.sync();
        }
        if !tripped && would && budget {
            // Ramp back on from where the fade has reached.
            let level = self.trip_scale * self.fade_level(k);
            self.state = DriverState::Enabling;
            self.since = k.saturating_sub((level * t.enable_cycles as f64).round() as u64);
            self.resumes += 1;
            self.recent_resumes[(self.resumes as usize) % MAX_RESUMES] = Some(k);
            if let Some(o) = self.open.as_mut() {
                o.resumes += 1;
            }
            self.way_back(WayBack::Resumed, i.controller_pid);
        }
        let out = match self.state {
            DriverState::Enabling => {
                let scale = ((k - self.since) as f64 / t.enable_cycles as f64).min(1.0);
                if scale >= 1.0 {
                    self.state = DriverState::Active;
                    self.close_interval(k);
                }
                Output::Scaled(scale)
            }
            DriverState::Active => Output::Scaled(1.0),
            DriverState::FaultLatched if !self.estopped => Output::Fading(self.fade_level(k)),
            _ => Output::Off,
        };
        if self.state == DriverState::FaultLatched {
            self.fault_cycles += 1;
            self.estop_cycles += u64::from(self.estopped);
        }
        (out, tripped)
    }

    /// What is left of the output `k - since` cycles into the fade.
    fn fade_level(&self, k: u64) -> f64 {
        1.0 - ((k - self.since) as f64 / self.timing.ramp_cycles as f64).min(1.0)
    }

    /// (whether this cycle shows a stall to resume from, whether the
    /// resume budget allows it).
    fn may_resume(&self, k: u64, i: &Inputs) -> (bool, bool) {
        let t = self.timing;
        let Some(o) = self.open else {
            return (false, false);
        };
        let stall = self.state == DriverState::FaultLatched
            && !self.estopped
            && o.cause == Cause::Watchdog
            && t.resume_within_cycles > 0
            && k - o.trip_cycle <= t.resume_within_cycles
            && o.fresh_run >= t.timeout_cycles
            && o.pid != 0
            && i.controller_pid == o.pid;
        let budget = self
            .recent_resumes
            .iter()
            .flatten()
            .filter(|&&c| k - c < t.resume_window_cycles)
            .count()
            < MAX_RESUMES;
        (stall, budget)
    }

    /// The output goes off in cycle `k` for `cause` (called before the
    /// state changes). While it is off already, the open interval goes on:
    /// its cause is why the output went off. While it ramps back on, a stall
    /// after a stall goes on with it too (one stall, seen twice); anything
    /// else ends the interval there and opens its own, so that an over-speed
    /// or an e-stop during a resume is never resumed as a stall, and a stall
    /// during the ramp after a release is resumed as one.
    fn went_off(&mut self, k: u64, cause: Cause, pid: u32) {
        let ramping = self.state == DriverState::Enabling;
        match self.open.as_mut() {
            None => self.open_interval(k, cause, pid),
            Some(_) if !ramping => {}
            Some(o) if o.cause == Cause::Watchdog && cause == Cause::Watchdog => {
                // Tripped again while ramping back: the same interval, and
                // a stall of its own to time.
                o.way_back = None;
                o.trip_cycle = k;
                o.last_fresh_ns = self.last_fresh_ns;
                o.timing_stall = true;
            }
            Some(_) => {
                self.close_interval(k);
                self.open_interval(k, cause, pid);
            }
        }
    }

    fn open_interval(&mut self, k: u64, cause: Cause, pid: u32) {
        self.intervals_total += 1;
        let index = (self.intervals.len() < MAX_INTERVALS).then(|| {
            self.intervals.push(OffInterval {
                start_cycle: k,
                cycles: None,
                cause,
                controller_restarted: None,
                stall_ms: None,
                way_back: None,
                resume_budget_spent: false,
                resumes: 0,
                resuming_at_end: false,
            });
            self.intervals.len() - 1
        });
        self.open = Some(Open {
            index,
            start_cycle: k,
            trip_cycle: k,
            cause,
            pid,
            last_fresh_ns: self.last_fresh_ns,
            timing_stall: true,
            fresh_run: 0,
            stall_ms: None,
            controller_restarted: None,
            way_back: None,
            budget_spent: false,
            resumes: 0,
        });
    }

    fn way_back(&mut self, how: WayBack, pid: u32) {
        if let Some(o) = self.open.as_mut() {
            o.way_back = Some(how);
            if o.cause == Cause::Watchdog {
                o.controller_restarted = Some(pid != o.pid);
            }
        }
        self.sync();
    }

    fn close_interval(&mut self, k: u64) {
        self.sync();
        if let Some(o) = self.open.take()
            && let Some(x) = o.index.and_then(|n| self.intervals.get_mut(n))
        {
            x.cycles = Some(k - o.start_cycle);
        }
    }

    /// Copies the open interval's findings into its listed entry.
    fn sync(&mut self) {
        if let Some(o) = self.open
            && let Some(x) = o.index.and_then(|n| self.intervals.get_mut(n))
        {
            x.stall_ms = o.stall_ms;
            x.controller_restarted = o.controller_restarted;
            x.way_back = o.way_back;
            x.resume_budget_spent = o.budget_spent;
            x.resumes = o.resumes;
        }
    }

    /// The device reported an impossible state: latched, and the loop ends.
    pub fn latch_device_fault(&mut self) {
        self.state = DriverState::FaultLatched;
        self.fault_cycles += 1;
    }

    /// At the end of the loop: an open interval keeps what it found. A
    /// watchdog interval whose controller was answering again (fresh
    /// commands from the same process, not yet enough to resume) when the
    /// loop ended says so: a stall the end cut short.
    pub fn finish(&mut self) {
        self.sync();
        if let Some(o) = self.open
            && o.cause == Cause::Watchdog
            && o.way_back.is_none()
            && !self.estopped
            && o.fresh_run > 0
            && o.pid != 0
            && self.controller_pid == o.pid
            && let Some(x) = o.index.and_then(|n| self.intervals.get_mut(n))
        {
            x.resuming_at_end = true;
            x.controller_restarted = Some(false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Timing = Timing {
        timeout_cycles: 5,
        enable_cycles: 200,
        ramp_cycles: 10,
        resume_within_cycles: 250,
        resume_window_cycles: 10_000,
    };
    const PID: u32 = 42;

    fn inputs(arrived: bool) -> Inputs {
        Inputs {
            request: DriverRequest::None,
            arrived,
            arrived_ns: 0,
            overspeed: false,
            controller_pid: PID,
        }
    }

    /// Runs cycles `from..to` with the commands arriving (or not); the last output.
    fn run(s: &mut Safety, from: u64, to: u64, arrived: bool) -> Output {
        let mut out = Output::Off;
        for k in from..to {
            let mut i = inputs(arrived);
            i.arrived_ns = k * 1_000_000;
            out = s.cycle(k, &i).0;
        }
        out
    }

    /// A stall during the first enable ramp (at 5 % of the command) resumes
    /// from that 5 % faded, not from the fade's share of the whole command;
    /// early in a session that share once put the ramp's start before cycle
    /// 0 (a subtraction overflow: the driver panicked in CI).
    #[test]
    fn a_trip_during_the_enable_ramp_resumes_from_its_own_level() {
        let mut s = Safety::new(T);
        run(&mut s, 0, 12, true);
        assert_eq!(s.state(), DriverState::Enabling);
        run(&mut s, 12, 18, false);
        assert_eq!(s.state(), DriverState::FaultLatched);
        let out = run(&mut s, 18, 24, true);
        assert_eq!(s.resumes, 1);
        match out {
            Output::Scaled(x) => assert!(x <= 0.06, "resumed at {x}, above the 5 % it tripped at"),
            other => panic!("{other:?}"),
        }
    }

    fn active(k0: u64) -> Safety {
        let mut s = Safety::new(T);
        run(&mut s, 0, k0, true);
        assert_eq!(s.state(), DriverState::Active);
        s
    }

    #[test]
    fn enables_over_the_ramp_then_is_active() {
        let mut s = Safety::new(T);
        assert_eq!(s.cycle(0, &inputs(false)).0, Output::Off);
        assert_eq!(run(&mut s, 1, 101, true), Output::Scaled(0.5));
        assert_eq!(s.state(), DriverState::Enabling);
        assert_eq!(run(&mut s, 101, 201, true), Output::Scaled(1.0));
        assert_eq!(s.state(), DriverState::Active);
        // The start is not a dropout.
        assert!(s.intervals().is_empty());
    }

    #[test]
    fn watchdog_trips_on_the_sixth_cycle_without_a_command_and_fades() {
        let mut s = active(300);
        // The commands computed from states 0..=298 arrived (the last in
        // cycle 299); none from 300 on: the five of states 299..=303 are
        // missing in cycle 304.
        assert_eq!(run(&mut s, 300, 304, false), Output::Scaled(1.0));
        let (out, tripped) = s.cycle(304, &inputs(false));
        assert!(tripped);
        assert_eq!(out, Output::Fading(1.0));
        assert_eq!(run(&mut s, 305, 310, false), Output::Fading(0.5));
        assert_eq!(run(&mut s, 310, 400, false), Output::Fading(0.0));
        assert_eq!(s.trips, 1);
        assert_eq!(s.intervals()[0].cause, Cause::Watchdog);
        assert_eq!(s.intervals()[0].start_cycle, 304);
    }

    #[test]
    fn a_stall_resumes_after_as_many_fresh_commands_as_the_timeout() {
        let mut s = active(300);
        run(&mut s, 300, 320, false); // tripped at 304, faded out by 314
        // Fresh commands again from cycle 320: four are not enough.
        run(&mut s, 320, 324, true);
        assert_eq!(s.state(), DriverState::FaultLatched);
        // The fifth resumes, from zero (the fade had ended).
        let (out, _) = s.cycle(324, &inputs(true));
        assert_eq!(s.state(), DriverState::Enabling);
        assert_eq!(out, Output::Scaled(0.0));
        assert_eq!(run(&mut s, 325, 525, true), Output::Scaled(1.0));
        assert_eq!(s.state(), DriverState::Active);
        let x = s.intervals()[0];
        assert_eq!(x.way_back, Some(WayBack::Resumed));
        assert_eq!(x.controller_restarted, Some(false));
        // Active again in cycle 524: 324 + 200 of ramp.
        assert_eq!(x.cycles, Some(524 - 304));
        // The last fresh command came in cycle 299, the next in 320: 21 ms
        // at 1 ms a cycle.
        assert_eq!(x.stall_ms, Some(21.0));
        assert_eq!(s.resumes, 1);
        assert_eq!(s.enables, 0);
    }

    /// A machine's short stall, and while the output ramps back from it the
    /// controller's long one: one interval (the output never got back), and
    /// its stall is the longer (a fault test once saw its 40 ms stall
    /// reported as the 6 ms one before it).
    #[test]
    fn a_second_stall_while_ramping_back_is_the_intervals_stall() {
        let mut s = active(300);
        run(&mut s, 300, 310, false); // tripped at 304
        run(&mut s, 310, 320, true); // fresh from 310 (11 ms after 299), resumed at 314
        assert_eq!(s.state(), DriverState::Enabling);
        run(&mut s, 320, 360, false); // tripped again at 324, ramping
        run(&mut s, 360, 600, true); // fresh from 360 (41 ms after 319), resumed, active
        assert_eq!(s.state(), DriverState::Active);
        assert_eq!(s.trips, 2);
        assert_eq!(s.intervals().len(), 1, "{:?}", s.intervals());
        let x = s.intervals()[0];
        assert_eq!(x.stall_ms, Some(41.0), "{x:?}");
        assert_eq!(x.resumes, 2);
    }

    /// A stall that the loop's end cuts short: the same controller's
    /// commands had come again (not yet five) when it ended: a machine
    /// stall. None came, or another controller's: not one.
    #[test]
    fn a_stall_the_end_cuts_short_while_its_controller_answers_is_the_machines() {
        let ended = |fresh_from: Option<u64>, pid: u32| {
            let mut s = active(300);
            run(&mut s, 300, 320, false); // tripped at 304
            if let Some(from) = fresh_from {
                for k in from..322 {
                    s.cycle(
                        k,
                        &Inputs {
                            controller_pid: pid,
                            ..inputs(true)
                        },
                    );
                }
            }
            s.finish();
            assert_eq!(s.state(), DriverState::FaultLatched);
            s.intervals()[0]
        };
        let cut = ended(Some(320), PID);
        assert!(cut.resuming_at_end && cut.machine_stall(), "{cut:?}");
        assert_eq!(cut.way_back, None);
        for x in [ended(None, PID), ended(Some(320), PID + 1)] {
            assert!(!x.resuming_at_end && !x.machine_stall(), "{x:?}");
        }
    }

    #[test]
    fn a_resume_during_the_fade_starts_the_ramp_where_the_fade_is() {
        let mut s = active(300);
        run(&mut s, 300, 305, false); // tripped at 304
        // Fresh from 305: the fifth in 309, 5 cycles into a 10-cycle fade.
        run(&mut s, 305, 309, true);
        let (out, _) = s.cycle(309, &inputs(true));
        assert_eq!(s.state(), DriverState::Enabling);
        assert_eq!(out, Output::Scaled(0.5));
    }

    #[test]
    fn a_gap_in_the_fresh_commands_starts_the_count_again() {
        let mut s = active(300);
        run(&mut s, 300, 320, false);
        run(&mut s, 320, 324, true);
        s.cycle(324, &inputs(false));
        run(&mut s, 325, 329, true);
        assert_eq!(s.state(), DriverState::FaultLatched);
        s.cycle(329, &inputs(true));
        assert_eq!(s.state(), DriverState::Enabling);
    }

    #[test]
    fn a_restarted_controller_waits_for_the_enable_request() {
        let mut s = active(300);
        run(&mut s, 300, 320, false);
        for k in 320..400 {
            let mut i = inputs(true);
            i.controller_pid = PID + 1;
            s.cycle(k, &i);
        }
        assert_eq!(s.state(), DriverState::FaultLatched);
        let mut i = inputs(true);
        i.controller_pid = PID + 1;
        i.request = DriverRequest::Enable;
        s.cycle(400, &i);
        assert_eq!(s.state(), DriverState::Enabling);
        let x = s.intervals()[0];
        assert_eq!(x.way_back, Some(WayBack::ReEnabled));
        assert_eq!(x.controller_restarted, Some(true));
    }

    #[test]
    fn no_resume_after_the_window() {
        let mut s = active(300);
        // Tripped at 304; commands back only after 250 cycles.
        run(&mut s, 300, 560, false);
        run(&mut s, 560, 700, true);
        assert_eq!(s.state(), DriverState::FaultLatched);
        assert_eq!(s.resumes, 0);
    }

    #[test]
    fn no_resume_when_the_profile_says_never() {
        let mut s = Safety::new(Timing {
            resume_within_cycles: 0,
            ..T
        });
        run(&mut s, 0, 300, true);
        run(&mut s, 300, 320, false);
        run(&mut s, 320, 400, true);
        assert_eq!(s.state(), DriverState::FaultLatched);
    }

    #[test]
    fn an_estop_never_resumes_and_is_off_at_once() {
        let mut s = active(300);
        let mut i = inputs(true);
        i.request = DriverRequest::EStop;
        assert_eq!(s.cycle(300, &i).0, Output::Off);
        assert_eq!(run(&mut s, 301, 2000, true), Output::Off);
        assert_eq!(s.state(), DriverState::FaultLatched);
        assert_eq!(s.intervals()[0].cause, Cause::EStop);
        assert_eq!(s.intervals()[0].cycles, None);
        // Released: ramps back on, and the interval closes.
        let mut i = inputs(true);
        i.request = DriverRequest::Enable;
        s.cycle(2000, &i);
        run(&mut s, 2001, 2201, true);
        assert_eq!(s.state(), DriverState::Active);
        assert_eq!(s.intervals()[0].cycles, Some(1900));
        assert_eq!(s.intervals()[0].way_back, Some(WayBack::ReEnabled));
    }

    #[test]
    fn an_estop_during_enabling_latches() {
        let mut s = Safety::new(T);
        run(&mut s, 0, 50, true);
        let mut i = inputs(true);
        i.request = DriverRequest::EStop;
        assert_eq!(s.cycle(50, &i).0, Output::Off);
        assert_eq!(run(&mut s, 51, 400, true), Output::Off);
    }

    #[test]
    fn an_estop_during_a_fade_turns_the_output_off_and_stops_the_resume() {
        let mut s = active(300);
        run(&mut s, 300, 307, false); // tripped at 304, fading
        let mut i = inputs(true);
        i.request = DriverRequest::EStop;
        assert_eq!(s.cycle(307, &i).0, Output::Off);
        assert_eq!(run(&mut s, 308, 400, true), Output::Off);
        assert_eq!(s.resumes, 0);
        // One interval: the watchdog's, ended by a person.
        assert_eq!(s.intervals_total, 1);
    }

    #[test]
    fn the_watchdog_trips_during_a_resumed_ramp_and_the_interval_goes_on() {
        let mut s = active(300);
        run(&mut s, 300, 320, false);
        run(&mut s, 320, 330, true); // resumed at 324
        assert_eq!(s.state(), DriverState::Enabling);
        run(&mut s, 330, 336, false); // trips again at 334 (last fresh 328)
        assert_eq!(s.state(), DriverState::FaultLatched);
        assert_eq!(s.trips, 2);
        assert_eq!(s.intervals_total, 1);
        run(&mut s, 336, 600, true);
        assert_eq!(s.state(), DriverState::Active);
        assert_eq!(s.intervals()[0].way_back, Some(WayBack::Resumed));
        // Both resumes are the one interval's, as the budget counts them.
        assert_eq!(s.intervals()[0].resumes, 2);
        assert_eq!(s.resumes, 2);
    }

    /// The chaos soak, beside a loaded machine: three stalls in a row, the
    /// second and third while ramping back, are one interval whose third
    /// trip came 296 cycles after its first. The window of 250 once counted
    /// from the first: the third stall, as short as the others, was never
    /// resumed, its budget unspent, and the supervisor's enable left it
    /// unexplained. Each trip has the window of its own.
    #[test]
    fn each_stall_while_ramping_back_has_its_own_resume_window() {
        let mut s = active(300);
        run(&mut s, 300, 320, false); // trips at 304
        run(&mut s, 320, 496, true); // resumed at 324, ramping
        run(&mut s, 496, 502, false); // trips again at 500
        run(&mut s, 502, 596, true); // resumed at 506, ramping
        assert_eq!(s.state(), DriverState::Enabling);
        run(&mut s, 596, 602, false); // trips a third time at 600
        assert_eq!((s.trips, s.intervals_total), (3, 1));
        run(&mut s, 602, 900, true); // fresh again: resumed at 606
        assert_eq!(s.state(), DriverState::Active);
        assert_eq!(s.resumes, 3);
        let x = s.intervals()[0];
        assert_eq!((x.resumes, x.way_back), (3, Some(WayBack::Resumed)));
        assert!(x.machine_stall(), "{x:?}");
        // A stall longer than the window after the latest trip still waits.
        let mut s = active(300);
        run(&mut s, 300, 320, false);
        run(&mut s, 320, 496, true);
        run(&mut s, 496, 760, false); // trips at 500, answers again 260 later
        run(&mut s, 760, 900, true);
        assert_eq!(s.state(), DriverState::FaultLatched);
        assert_eq!(s.resumes, 1);
    }

    fn request(s: &mut Safety, k: u64, request: DriverRequest) {
        let mut i = inputs(true);
        i.request = request;
        s.cycle(k, &i);
    }

    /// CI, beside a loaded machine: released from an e-stop, the loop
    /// stalled during the ramp back on; the stall continued the e-stop's
    /// interval, which never resumes, and the trainer stayed off.
    #[test]
    fn a_stall_during_the_ramp_after_a_release_is_its_own_and_resumes() {
        let mut s = active(300);
        request(&mut s, 300, DriverRequest::EStop);
        run(&mut s, 301, 1000, true);
        request(&mut s, 1000, DriverRequest::Enable);
        run(&mut s, 1001, 1050, true);
        run(&mut s, 1050, 1060, false); // trips at 1054 (last fresh 1048)
        assert_eq!(s.state(), DriverState::FaultLatched);
        run(&mut s, 1060, 1400, true);
        assert_eq!(s.state(), DriverState::Active);
        assert_eq!(s.resumes, 1);
        assert_eq!(s.intervals_total, 2);
        let [asked, stall] = s.intervals() else {
            panic!("{:?}", s.intervals())
        };
        assert_eq!(asked.cause, Cause::EStop);
        assert_eq!(
            (asked.cycles, asked.way_back),
            (Some(754), Some(WayBack::ReEnabled))
        );
        assert_eq!(stall.start_cycle, 1054);
        assert!(stall.machine_stall(), "{stall:?}");
    }

    #[test]
    fn an_overspeed_during_a_resume_is_never_resumed() {
        let mut s = active(300);
        run(&mut s, 300, 320, false);
        run(&mut s, 320, 330, true); // resumed at 324
        assert_eq!(s.state(), DriverState::Enabling);
        let mut i = inputs(true);
        i.overspeed = true;
        assert!(s.cycle(330, &i).1);
        run(&mut s, 331, 1000, true);
        assert_eq!(s.state(), DriverState::FaultLatched);
        assert_eq!(s.resumes, 1);
        let [stall, overspeed] = s.intervals() else {
            panic!("{:?}", s.intervals())
        };
        assert_eq!(stall.cycles, Some(26));
        assert!(stall.machine_stall(), "{stall:?}");
        assert_eq!(
            (overspeed.cause, overspeed.cycles),
            (Cause::Overspeed, None)
        );
    }

    #[test]
    fn an_estop_during_a_resume_is_its_own_interval() {
        let mut s = active(300);
        run(&mut s, 300, 320, false);
        run(&mut s, 320, 330, true); // resumed at 324
        request(&mut s, 330, DriverRequest::EStop);
        run(&mut s, 331, 1000, true);
        let causes: Vec<_> = s.intervals().iter().map(|x| x.cause).collect();
        assert_eq!(causes, [Cause::Watchdog, Cause::EStop]);
        assert_eq!(s.intervals()[1].start_cycle, 330);
    }

    #[test]
    fn overspeed_fades_and_waits_for_the_enable_request() {
        let mut s = active(300);
        let mut i = inputs(true);
        i.overspeed = true;
        let (out, tripped) = s.cycle(300, &i);
        assert!(tripped);
        assert_eq!(out, Output::Fading(1.0));
        run(&mut s, 301, 600, true);
        assert_eq!(s.state(), DriverState::FaultLatched);
        assert_eq!(s.intervals()[0].cause, Cause::Overspeed);
        // Said as an over-speed latch until the enable request.
        assert!(s.overspeed_latched() && !s.estopped());
        let mut enable = inputs(true);
        enable.request = DriverRequest::Enable;
        s.cycle(600, &enable);
        assert!(!s.overspeed_latched());
        assert_eq!(s.state(), DriverState::Enabling);
        // A watchdog trip is not one.
        run(&mut s, 601, 700, true);
        run(&mut s, 700, 800, false);
        assert_eq!(s.state(), DriverState::FaultLatched);
        assert!(!s.overspeed_latched());
    }

    #[test]
    fn a_machine_that_stalls_too_often_stops_resuming() {
        let mut s = active(300);
        let mut k = 300;
        for _ in 0..MAX_RESUMES {
            run(&mut s, k, k + 20, false);
            run(&mut s, k + 20, k + 300, true);
            assert_eq!(s.state(), DriverState::Active);
            k += 300;
        }
        run(&mut s, k, k + 20, false);
        run(&mut s, k + 20, k + 300, true);
        assert_eq!(s.state(), DriverState::FaultLatched);
        assert_eq!(s.resumes, MAX_RESUMES as u64);
        // The one it did not resume says why: it would have.
        let last = s.intervals()[MAX_RESUMES];
        assert!(last.resume_budget_spent, "{last:?}");
        assert_eq!(last.resumes, 0);
        assert!(s.intervals()[..MAX_RESUMES].iter().all(|x| x.resumes == 1));
        assert!(
            s.intervals()[..MAX_RESUMES]
                .iter()
                .all(|x| !x.resume_budget_spent)
        );
        s.cycle(
            k + 300,
            &Inputs {
                request: DriverRequest::Enable,
                ..inputs(true)
            },
        );
        let last = s.intervals()[MAX_RESUMES];
        assert_eq!(last.way_back, Some(WayBack::ReEnabled));
        assert!(last.machine_stall(), "{last:?}");
        // Ten seconds after the first resume, it may again.
        let mut s2 = active(300);
        let mut k = 300;
        for _ in 0..MAX_RESUMES {
            run(&mut s2, k, k + 20, false);
            run(&mut s2, k + 20, k + 300, true);
            k += 300;
        }
        run(&mut s2, k, k + 10_400, true);
        k += 10_400;
        run(&mut s2, k, k + 20, false);
        run(&mut s2, k + 20, k + 300, true);
        assert_eq!(s2.state(), DriverState::Active);
    }

    #[test]
    fn the_list_stops_at_its_capacity_and_the_count_goes_on() {
        let mut s = Safety::new(Timing {
            resume_within_cycles: 0,
            ..T
        });
        run(&mut s, 0, 300, true);
        let mut k = 300;
        for _ in 0..MAX_INTERVALS + 10 {
            let mut i = inputs(true);
            i.request = DriverRequest::EStop;
            s.cycle(k, &i);
            let mut i = inputs(true);
            i.request = DriverRequest::Enable;
            s.cycle(k + 1, &i);
            run(&mut s, k + 2, k + 210, true);
            k += 210;
        }
        assert_eq!(s.intervals().len(), MAX_INTERVALS);
        assert_eq!(s.intervals_total, MAX_INTERVALS as u64 + 10);
        assert!(s.intervals().iter().all(|x| x.cycles == Some(201)));
    }
}
