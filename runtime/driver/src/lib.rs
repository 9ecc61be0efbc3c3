//! The driver role: owns the device and the clock.
//!
//! Each cycle k: apply the newest command (computed from state k−1) within the
//! hard limits, step the device one period, publish `DeviceState` k, wake the
//! controller and the behaviour host, then wait for the command computed from
//! state k. In real time the wait ends at the next tick and a late command is a
//! missed deadline; in lockstep the next step starts when the command arrives.
//!
//! Lifecycle (`DriverState`, the pure core in [`safety`]): disabled until the
//! other roles are ready; enabling, with the effort limit ramped up over
//! `enable_ramp_s`; active; fault latched (the command watchdog, an
//! over-speed, an e-stop), with the output ramped to zero over
//! `fault_ramp_s` (an e-stop: at once) until a re-enable request, or, after
//! a watchdog trip that a stall caused, until fresh commands flow again
//! (`watchdog_resume_s`); stopping. A command computed from a state that a
//! drive of this host, stalled with it, had nothing new for is not fresh
//! (`Device::feedback_stale`): that drive's stall trips the watchdog and
//! resumes as the controller's does.

#![warn(missing_docs)]

mod histogram;
mod limits;
pub mod safety;

pub use tonus_roles::{
    DeviceFault, DriverReport, EXIT_DEVICE_FAULT, EstopLatch, JointReport, LatencyUs, WatchdogEntry,
};

pub use histogram::Histogram;
pub use limits::{Bound, Impossible, bumper, implausible, limit_command, off_command};
pub use safety::{Cause, OffInterval, WayBack};
use safety::{Inputs, Output, Safety};

use anyhow::bail;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tonus_config::Clock;
use tonus_device::{Device, Session, Stage, Trainer};

use tonus_ipc::clock::{Periodic, monotonic_ns};
use tonus_ipc::{GroupPublisher, GroupSubscriber, Namespace, signals, topics};
use tonus_messages::{
    CommandMode, DeviceState, DriverControl, DriverRequest, DriverState, Heartbeat, MAX_JOINTS,
    MotorCommand, Role, Seat,
};

/// How the driver runs.
#[derive(Debug, Clone)]
pub struct DriverOptions {
    /// Real time or lockstep.
    pub clock: Clock,
    /// Session length, s.
    pub duration_s: f64,
    /// How long to wait for the controller and the behaviour host to be ready.
    pub startup_timeout: Duration,
    /// Lockstep only: how long to wait for a command before giving up.
    pub lockstep_timeout: Duration,
    /// The trainers a recorder records (lockstep keeps each within its buffer).
    pub recorded: Vec<String>,
    /// Whether the loop asks for real-time scheduling (see `tonus-realtime`).
    pub realtime: tonus_realtime::Mode,
}

/// How many cycle start times the driver keeps to place an e-stop request.
const STARTS: usize = 64;
/// How many e-stop latches and watchdog trips a report keeps (the first ones).
const MAX_LATCHES: usize = 256;

static ESTOP_SIGNAL: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigusr1(_: libc::c_int) {
    ESTOP_SIGNAL.store(true, Ordering::SeqCst);
}

/// SIGUSR1 is an e-stop for the driver that receives it.
fn install_estop_signal() {
    // SAFETY: a zeroed sigaction with a handler that only stores an atomic.
    unsafe {
        let mut action: libc::sigaction = core::mem::zeroed();
        action.sa_sigaction = on_sigusr1 as *const () as usize;
        libc::sigemptyset(&mut action.sa_mask);
        action.sa_flags = libc::SA_RESTART;
        libc::sigaction(libc::SIGUSR1, &action, core::ptr::null_mut());
    }
}

/// The heartbeat's period: ten beats a second, however slow the cycles.
const HEARTBEAT_PERIOD_NS: u64 = 100_000_000;

/// The driver reads a trainer's control topic when its doorbell rang, and
/// at least once in this many cycles (a request that does not ring: one
/// published with iceoryx2 by another program). 16 ms at 1 kHz.
const LOOK_EVERY: u64 = 16;

/// Recent latencies for the heartbeat (the full histogram is for the report).
struct Window {
    values: [f64; 128],
    len: usize,
}

impl Window {
    fn push(&mut self, v: f64) {
        if self.len < self.values.len() {
            self.values[self.len] = v;
            self.len += 1;
        }
    }

    /// (median, max), then empty.
    fn take(&mut self) -> (f64, f64) {
        let n = self.len;
        self.len = 0;
        if n == 0 {
            return (0.0, 0.0);
        }
        let v = &mut self.values[..n];
        v.sort_unstable_by(f64::total_cmp);
        (tonus_stats::quantile(v, 0.5).unwrap_or(0.0), v[n - 1])
    }
}

/// Why a device's loop ended: an impossible state, or the device's own
/// fault (the hardware's: no feedback, a bus error, over-temperature).
#[derive(Debug, Clone, Copy)]
enum Ending {
    Impossible(limits::Impossible),
    Hardware,
}

/// One device of the group: its ports, its safety state machine and its
/// figures. Everything is preallocated; a cycle allocates nothing.
struct Unit {
    id: String,
    device: Box<dyn Device>,
    /// Where the device's power stage was last asked to be.
    stage: Stage,
    limits: Vec<tonus_device::JointLimits>,
    joints: usize,
    /// Where its values are in the group's samples (published with every
    /// heartbeat, for readers that know only the trainer).
    seat_pub: tonus_ipc::Publisher<Seat>,
    seat: Seat,
    control_sub: tonus_ipc::RungSubscriber<DriverControl>,
    heartbeat_pub: tonus_ipc::Publisher<Heartbeat>,
    controller_hb: tonus_ipc::Subscriber<Heartbeat>,
    host_hb: tonus_ipc::Subscriber<Heartbeat>,
    recorder: RecorderPace,
    hb: Heartbeat,
    /// The behaviour host steps every `decimation`-th state.
    decimation: u64,
    // The loop's state.
    safety: Safety,
    state: DeviceState,
    command: MotorCommand,
    applied: MotorCommand,
    ramp_from: MotorCommand,
    command_arrived: bool,
    /// When the command computed from the last state arrived, ns.
    arrived_ns: u64,
    /// The controller process last heard from.
    controller_pid: u32,
    /// `seq` of the newest request on the control port, taken or left over
    /// from before this driver started.
    last_control: u64,
    /// `seq` of the last request this driver took (0: none yet), published
    /// in every state as `control_seq`.
    taken_control: u64,
    /// When this driver took it (CLOCK_MONOTONIC, ns), as `control_mono_ns`.
    taken_control_mono_ns: u64,
    /// Why this unit's loop ended (None: it runs).
    ended: Option<&'static str>,
    device_fault: Option<(u64, Ending)>,
    // Figures.
    histogram: Histogram,
    window: Window,
    missed: u64,
    cycles: u64,
    sim_ns: u64,
    pos_min: [f64; MAX_JOINTS],
    pos_max: [f64; MAX_JOINTS],
    effort_peak: [f64; MAX_JOINTS],
    starts: [u64; STARTS],
    latches: Vec<EstopLatch>,
    watchdog: Vec<WatchdogEntry>,
    last_publish_ns: u64,
    max_gap_ns: u64,
    recorder_wait_ns: u64,
}

impl Unit {
    /// Opens trainer `trainer`'s device and its ports in its namespace.
    fn open(
        session: &Session,
        trainer: &Trainer,
        seat: Seat,
        base: &str,
        opts: &DriverOptions,
    ) -> anyhow::Result<(Unit, tonus_ipc::Node)> {
        let section = trainer.profile.device();
        let device: Box<dyn Device> = trainer
            .profile
            .open(&tonus_device::Opening {
                session: &session.source,
                operator_at: &trainer.operator_path(),
                backend_at: &trainer.backend_path(),
                base,
                lockstep: opts.clock == Clock::Lockstep,
            })
            .map_err(|e| anyhow::anyhow!("the device of {}: {e}", trainer.id))?;
        let limits = device.limits().to_vec();
        let joints = limits.len();
        let ns = Namespace::trainer(base, &trainer.id)?;
        let node = ns.role_node("driver")?;
        let dt = section.period_s();
        let mut unit = Unit {
            id: trainer.id.clone(),
            device,
            joints,
            seat_pub: ns.publisher(&node, topics::SEAT)?,
            seat,
            control_sub: ns.rung_subscriber(&node, topics::CONTROL_DRIVER)?,
            heartbeat_pub: ns.publisher(&node, topics::HEARTBEAT_DRIVER)?,
            controller_hb: ns.subscriber(&node, topics::HEARTBEAT_CONTROLLER)?,
            host_hb: ns.subscriber(&node, topics::HEARTBEAT_BEHAVIOUR_HOST)?,
            recorder: RecorderPace {
                heartbeat: ns.subscriber(&node, topics::HEARTBEAT_RECORDER)?,
                expected: opts.recorded.contains(&trainer.id),
                last: None,
                changed: Instant::now(),
                given_up: false,
                slack: tonus_ipc::group_depth(seat.size as usize) as u64 / 2,
            },
            hb: Heartbeat {
                role: Role::Driver as u32,
                pid: std::process::id(),
                state: DriverState::Disabled as u32,
                ..Heartbeat::default()
            },
            decimation: section.behaviour_decimation(),
            safety: Safety::new(safety::Timing {
                timeout_cycles: section.command_timeout_cycles(),
                enable_cycles: ((section.enable_ramp_s.get() / dt).round() as u64).max(1),
                ramp_cycles: ((section.fault_ramp_s.get() / dt).round() as u64).max(1),
                resume_within_cycles: section.watchdog_resume_cycles(),
                resume_window_cycles: (safety::RESUME_WINDOW_S / dt).round() as u64,
            }),
            state: DeviceState::default(),
            command: off_command(joints),
            applied: off_command(joints),
            ramp_from: off_command(joints),
            command_arrived: false,
            arrived_ns: 0,
            controller_pid: 0,
            last_control: 0,
            taken_control: 0,
            taken_control_mono_ns: 0,
            ended: None,
            device_fault: None,
            histogram: Histogram::new(),
            window: Window {
                values: [0.0; 128],
                len: 0,
            },
            missed: 0,
            cycles: 0,
            sim_ns: 0,
            pos_min: [f64::INFINITY; MAX_JOINTS],
            pos_max: [f64::NEG_INFINITY; MAX_JOINTS],
            effort_peak: [0.0f64; MAX_JOINTS],
            starts: [0u64; STARTS],
            latches: Vec::with_capacity(MAX_LATCHES),
            watchdog: Vec::with_capacity(MAX_LATCHES),
            last_publish_ns: 0,
            max_gap_ns: 0,
            recorder_wait_ns: 0,
            limits,
            stage: Stage::Disabled,
        };
        // Off until the output turns on.
        unit.device.set_stage(Stage::Disabled);
        Ok((unit, node))
    }

    fn publish_hb(&mut self) -> anyhow::Result<()> {
        self.hb.publish_mono_ns = monotonic_ns();
        self.heartbeat_pub.publish(&self.hb)?;
        self.seat_pub.publish(&self.seat)?;
        self.hb.seq += 1;
        Ok(())
    }

    /// The request on the driver's control port since the last cycle, if
    /// any; an e-stop is noted with how many cycles could have seen it
    /// before this one.
    fn request(&mut self, k: u64) -> anyhow::Result<DriverRequest> {
        let mut request = DriverRequest::None;
        // Read when its doorbell rang (every tonus sender rings it), and
        // anyway every LOOK_EVERY cycles, each trainer of a group in its
        // own cycle: a sender that does not ring waits that long at most.
        let anyway = k % LOOK_EVERY == u64::from(self.seat.slot) % LOOK_EVERY;
        if let Some(c) = self.control_sub.latest(anyway)?
            && c.seq != self.last_control
        {
            self.last_control = c.seq;
            self.taken_control = c.seq;
            self.taken_control_mono_ns = monotonic_ns();
            request = match c.request {
                1 => DriverRequest::EStop,
                2 => DriverRequest::Enable,
                _ => DriverRequest::None,
            };
            if request == DriverRequest::EStop
                && c.sent_mono_ns > 0
                && self.latches.len() < MAX_LATCHES
            {
                // Earlier cycles that began after it was sent could have seen it.
                let kept = (k as usize).min(STARTS);
                let cycles_late = (1..=kept)
                    .filter(|&back| self.starts[(k as usize - back) % STARTS] > c.sent_mono_ns)
                    .count() as u64;
                self.latches.push(EstopLatch {
                    request_seq: c.seq,
                    cycle: k,
                    cycles_late,
                    effort: f64::NAN,
                });
            }
        }
        Ok(request)
    }

    /// What the safety's `output` applies this cycle, before the bumper.
    fn output_of(&self, output: Output) -> MotorCommand {
        match output {
            Output::Scaled(scale) => {
                let mut c = limit_command(&self.command, &self.limits);
                for e in c.effort.iter_mut() {
                    *e *= scale;
                }
                c
            }
            // Ramp the last output down; nothing new is applied.
            Output::Fading(left) if left > 0.0 => {
                let mut c = self.ramp_from;
                for e in c.effort.iter_mut() {
                    *e *= left;
                }
                c.velocity = [0.0; MAX_JOINTS];
                c
            }
            _ => off_command(self.joints),
        }
    }

    /// The first half of cycle `k`, which began at `began_ns`: requests,
    /// the watchdog, the limited command applied for one period, the device
    /// read. `false`: the device state is impossible, the output is off and
    /// this unit has ended.
    fn advance(
        &mut self,
        k: u64,
        began_ns: u64,
        dt: f64,
        period_ns: u64,
        estop_signal: bool,
    ) -> anyhow::Result<bool> {
        let joints = self.joints;
        // Requests: e-stop (topic or SIGUSR1, which stops every device of
        // the process) and re-enable.
        let mut request = self.request(k)?;
        self.starts[k as usize % STARTS] = began_ns;
        if estop_signal {
            request = DriverRequest::EStop;
        }
        if self.safety.watching_controller() {
            // A stall or a restart: which, the controller's pid tells.
            // A peer's heartbeat that cannot be read is no reason to stop
            // the loop: the pid stays the last one read.
            if let Ok(Some(h)) = self.controller_hb.latest() {
                self.controller_pid = h.pid;
            }
        }
        let overspeed = k > 0
            && (0..joints).any(|i| self.state.velocity[i].abs() > self.limits[i].velocity_max);
        let last_fresh = self.safety.last_fresh_seq();
        // A command computed from a state the device had nothing new for
        // (a drive of this host, stalled with it) is no fresh command.
        let stale = self.device.feedback_stale();
        let (output, tripped) = self.safety.cycle(
            k,
            &Inputs {
                request,
                arrived: self.command_arrived && !stale,
                arrived_ns: self.arrived_ns,
                overspeed,
                controller_pid: self.controller_pid,
            },
        );
        // The device's own time: its step and read, timed together.
        let device_ns;
        if k > 0 {
            if !self.command_arrived {
                self.missed += 1;
            }
            if tripped {
                if !overspeed && self.watchdog.len() < MAX_LATCHES {
                    self.watchdog.push(WatchdogEntry {
                        cycle: k,
                        last_fresh_seq: last_fresh,
                    });
                }
                self.ramp_from = self.applied;
            }
            self.applied = self.output_of(output);
            bumper(&mut self.applied, &self.state, &self.limits);
            // The power stage follows the output: on while it drives
            // (ramping up, active, fading after a trip), off otherwise.
            let stage = match output {
                Output::Scaled(_) => Stage::Enabled,
                Output::Fading(left) if left > 0.0 => Stage::Enabled,
                _ => Stage::Disabled,
            };
            if stage != self.stage {
                self.device.set_stage(stage);
                self.stage = stage;
            }
            if let Some(l) = self.latches.last_mut().filter(|l| l.cycle == k) {
                l.effort = self.applied.effort[..joints]
                    .iter()
                    .fold(0.0f64, |m, e| m.max(e.abs()));
            }
            device_ns = monotonic_ns();
            self.device.step(&self.applied, dt);
            for (peak, e) in self
                .effort_peak
                .iter_mut()
                .zip(&self.applied.effort)
                .take(joints)
            {
                *peak = peak.max(e.abs());
            }
        } else {
            device_ns = monotonic_ns();
        }
        let last_good = self.state;
        self.device.read(&mut self.state);
        self.sim_ns += monotonic_ns() - device_ns;
        // What this driver applied over the last period: an effort-mode
        // joint's effort after its limits, ramps and bumper; 0 for a joint
        // driven by velocity or position, or off.
        for i in 0..MAX_JOINTS {
            self.state.applied_effort[i] = if i < joints
                && CommandMode::from_u32(self.applied.mode[i]) == CommandMode::Effort
            {
                self.applied.effort[i]
            } else {
                0.0
            };
        }
        let fault = if self.device.fault() {
            Some(Ending::Hardware)
        } else {
            implausible(&self.state, &self.limits).map(Ending::Impossible)
        };
        if let Some(impossible) = fault {
            // Nothing can control this device: output off now, latched, and
            // its loop ends; the others see the last real state, faulted.
            // The drive stops as it stops on its own, then is disabled.
            self.device.set_stage(Stage::QuickStop);
            self.stage = Stage::QuickStop;
            self.device.step(&off_command(joints), 0.0);
            self.safety.latch_device_fault();
            self.state = last_good;
            self.state.seq = k;
            self.state.time_ns = k * period_ns;
            self.state.driver_state = self.safety.state() as u32;
            self.state.control_seq = self.taken_control;
            self.state.control_mono_ns = self.taken_control_mono_ns;
            self.state.applied_effort = [0.0; MAX_JOINTS];
            // Out with the group's states of this cycle.
            self.state.publish_mono_ns = monotonic_ns();
            self.device_fault = Some((k, impossible));
            self.ended = Some("device fault");
            self.cycles = k + 1;
            return Ok(false);
        }
        self.state.seq = k;
        self.state.time_ns = k * period_ns;
        self.state.driver_state = self.safety.state() as u32;
        self.state.control_seq = self.taken_control;
        self.state.control_mono_ns = self.taken_control_mono_ns;
        for i in 0..joints {
            self.pos_min[i] = self.pos_min[i].min(self.state.position[i]);
            self.pos_max[i] = self.pos_max[i].max(self.state.position[i]);
        }
        Ok(true)
    }

    /// Stamps the state of cycle `k`, which goes out with the group's
    /// states at `published_ns`; the command computed from it is awaited.
    fn stamp(&mut self, k: u64, published_ns: u64) {
        self.state.publish_mono_ns = published_ns;
        if k >= 2 {
            self.max_gap_ns = self.max_gap_ns.max(
                self.state
                    .publish_mono_ns
                    .saturating_sub(self.last_publish_ns),
            );
        }
        self.last_publish_ns = self.state.publish_mono_ns;
        self.command_arrived = false;
    }

    /// Takes command `c`, its slot of the group's newest commands, taken
    /// at `taken_ns`; `true` once the one computed from state `k` is here.
    fn take_command(&mut self, c: MotorCommand, k: u64, taken_ns: u64) -> bool {
        if self.command_arrived {
            return true;
        }
        {
            self.command = c;
            if c.state_seq == k {
                self.command_arrived = true;
                self.arrived_ns = taken_ns;
                // From the state's publication to the command's, both on
                // this host's monotonic clock (a command without a stamp: when taken).
                let held = if c.publish_mono_ns > 0 {
                    c.publish_mono_ns
                } else {
                    taken_ns
                };
                let latency = held.saturating_sub(self.state.publish_mono_ns);
                self.histogram.record(latency);
                self.window.push(latency as f64 / 1000.0);
            }
        }
        self.command_arrived
    }

    fn heartbeat(&mut self, k: u64) -> anyhow::Result<()> {
        // Which controller is commanding (a watchdog trip asks whether it
        // is the same one when the commands come back).
        if let Ok(Some(h)) = self.controller_hb.latest() {
            self.controller_pid = h.pid;
        }
        let (p50, max) = self.window.take();
        self.hb.state = self.safety.state() as u32;
        self.hb.cycles = self.cycles;
        self.hb.missed_deadlines = self.missed;
        let s = &self.safety;
        self.hb.faults = s.trips + s.overspeeds + s.estops;
        self.hb.resumes = s.resumes;
        self.hb.last_state_seq = k;
        self.hb.latency_p50_us = p50;
        self.hb.latency_max_us = max;
        self.hb.effort_peak = self.effort_peak[0];
        self.hb.flags = if self.safety.estopped() {
            Heartbeat::FLAG_ESTOPPED
        } else if self.safety.overspeed_latched() {
            Heartbeat::FLAG_OVERSPEED
        } else {
            0
        };
        self.publish_hb()
    }

    /// The loop has ended: output off, the fault described, the last
    /// heartbeat out, and the report.
    fn finish(mut self, end: &LoopEnd) -> anyhow::Result<DriverReport> {
        self.safety.finish();
        // Output off, and say so.
        self.device.set_stage(Stage::Disabled);
        self.device.step(&off_command(self.joints), 0.0);
        // Described off the loop, now that it has ended.
        let device_fault = self.device_fault.take().map(|(cycle, impossible)| {
            let what = match impossible {
                Ending::Hardware => self.device.describe_fault(),
                Ending::Impossible(i) => i.describe(&self.limits),
            };
            eprintln!(
                "driver of {}: device fault in cycle {cycle}: {what}; output off, loop stopped",
                self.id
            );
            DeviceFault { cycle, what }
        });
        self.hb.state = if device_fault.is_some() {
            DriverState::FaultLatched
        } else {
            DriverState::Stopping
        } as u32;
        self.hb.cycles = self.cycles;
        self.hb.faults += u64::from(device_fault.is_some());
        self.hb.flags |= Heartbeat::FLAG_ENDED;
        self.publish_hb()?;
        Ok(DriverReport {
            role: "driver".into(),
            trainer: self.id.clone(),
            pid: std::process::id(),
            cycles: self.cycles,
            missed_deadlines: self.missed,
            late_ticks: end.late_ticks,
            watchdog_trips: self.safety.trips,
            overspeed_trips: self.safety.overspeeds,
            estops: self.safety.estops,
            enables: self.safety.enables,
            fault_cycles: self.safety.fault_cycles,
            estop_cycles: self.safety.estop_cycles,
            latency_us: LatencyUs {
                p50: self.histogram.quantile_us(0.5),
                p99: self.histogram.quantile_us(0.99),
                p999: self.histogram.quantile_us(0.999),
                max: self.histogram.max_us(),
            },
            wall_s: end.wall_s,
            device_s: self.cycles as f64 * end.dt,
            joints: self
                .limits
                .iter()
                .enumerate()
                .map(|(i, l)| JointReport {
                    name: l.name.clone(),
                    kind: l.kind,
                    position_min: self.pos_min[i],
                    position_max: self.pos_max[i],
                    effort_peak: self.effort_peak[i],
                    effort_limit: l.effort_max,
                })
                .collect(),
            ended: self.ended.unwrap_or(end.ended).to_string(),
            // The process's CPU, shared evenly among the devices it steps.
            cpu_s: end.cpu_s / end.group_size as f64,
            group_size: end.group_size,
            device_step_s: self.sim_ns as f64 * 1e-9,
            device_fault,
            max_state_gap_us: self.max_gap_ns as f64 * 1e-3,
            estop_latches: self.latches,
            recorder_wait_s: self.recorder_wait_ns as f64 * 1e-9,
            recorder_given_up: self.recorder.given_up,
            watchdog_entries: self.watchdog,
            resumes: self.safety.resumes,
            off_intervals: self.safety.intervals().to_vec(),
            off_intervals_total: self.safety.intervals_total,
            device_counters: self.device.counters().into_iter().collect(),
            realtime: Some(end.realtime.clone()),
            steady: end.steady,
        })
    }
}

/// What the group's loop says of itself at its end, for every report.
struct LoopEnd {
    steady: Option<tonus_realtime::Steady>,
    wall_s: f64,
    cpu_s: f64,
    late_ticks: u64,
    ended: &'static str,
    group_size: usize,
    dt: f64,
    realtime: tonus_realtime::Realtime,
}

/// Waits until every controller and behaviour host of the group has its
/// ports up (its heartbeat says ready), telling the supervisor meanwhile;
/// a request left from before this driver started is not for it.
/// The group's side of the loop's topics: one sample of every trainer's
/// state out per cycle, one sample of commands in.
struct GroupPorts {
    states: GroupPublisher<DeviceState>,
    commands: GroupSubscriber<MotorCommand>,
    /// Woken by the controller once the group's commands are out.
    wake_me: tonus_ipc::WakeListener,
    /// The states of the cycle, slot i trainer i's (preallocated).
    out: Vec<DeviceState>,
}

impl GroupPorts {
    fn open(ns: &Namespace, node: &tonus_ipc::Node, n: usize) -> anyhow::Result<Self> {
        Ok(Self {
            states: ns.group_publisher(node, topics::STATE, n)?,
            commands: ns.group_subscriber(node, topics::COMMAND, n, 1)?,
            wake_me: ns.listener(topics::WAKE_DRIVER)?,
            out: vec![DeviceState::default(); n],
        })
    }

    /// Publishes every unit's state of this cycle in one sample.
    fn publish(&mut self, units: &[Unit]) -> anyhow::Result<()> {
        for (slot, u) in self.out.iter_mut().zip(units) {
            *slot = u.state;
        }
        self.states.publish(&self.out, written(units.len()))?;
        Ok(())
    }

    /// Takes the newest commands of the units still running; `true` once
    /// each has the one computed from state `k`. One receive: the
    /// subscriber keeps one sample per publisher, the controller's newest
    /// (a restarted controller overlapping its predecessor is heard at the
    /// next call); a second receive, which finds none, cost as much as the
    /// first.
    fn take_commands(&self, units: &mut [Unit], k: u64) -> anyhow::Result<bool> {
        let taken_ns = monotonic_ns();
        self.commands.take(|h, commands| {
            for (i, (u, c)) in units.iter_mut().zip(commands).enumerate() {
                if h.has(i) && u.ended.is_none() {
                    u.take_command(*c, k, taken_ns);
                }
            }
        })?;
        Ok(units.iter().all(|u| u.ended.is_some() || u.command_arrived))
    }
}

/// The header of a sample whose first `n` slots are written.
fn written(n: usize) -> u64 {
    if n >= 64 { u64::MAX } else { (1u64 << n) - 1 }
}

fn wait_for_peers(units: &mut [Unit], opts: &DriverOptions) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut ready = vec![(false, false); units.len()];
    while !ready.iter().all(|&(c, h)| c && h) {
        if signals::stop_requested() {
            bail!("stopped before the loop started");
        }
        if started.elapsed() > opts.startup_timeout {
            let (i, (c, h)) = ready
                .iter()
                .enumerate()
                .find(|(_, (c, h))| !(*c && *h))
                .map_or((0, (true, true)), |(i, r)| (i, *r));
            bail!(
                "the {} of {} did not start within {:?}",
                match (c, h) {
                    (false, false) => "controller and the behaviour host",
                    (false, true) => "controller",
                    _ => "behaviour host",
                },
                units[i].id,
                opts.startup_timeout
            );
        }
        for (u, r) in units.iter_mut().zip(ready.iter_mut()) {
            if let Some(h) = u.controller_hb.latest()? {
                u.controller_pid = h.pid;
                r.0 |= h.flags & Heartbeat::FLAG_READY != 0;
            }
            r.1 |= u
                .host_hb
                .latest()?
                .is_some_and(|h| h.flags & Heartbeat::FLAG_READY != 0);
            u.publish_hb()?;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    for u in units.iter_mut() {
        // A request left over from before this driver started is not for it.
        u.last_control = u.control_sub.latest(true)?.map_or(0, |c| c.seq);
    }
    Ok(())
}

/// After cycle `k`'s states are out: waits for the commands computed from
/// them. In real time the driver sleeps until the tick and takes the
/// commands then: it waits for them (woken by the controller) only in
/// lockstep, in the priming cycle 0, and while catching up after a stall,
/// when the tick is already due and the controller still gets half a
/// period.
fn wait_for_commands(
    group: &GroupPorts,
    units: &mut [Unit],
    k: u64,
    lockstep: bool,
    tick: &Periodic,
    period_ns: u64,
    opts: &DriverOptions,
) -> anyhow::Result<()> {
    let published_ns = monotonic_ns();
    let wait_started = Instant::now();
    let wait = lockstep || k == 0 || tick.next_deadline_ns() < published_ns + period_ns / 2;
    let mut look = lockstep || k == 0;
    loop {
        if !wait {
            break;
        }
        if look {
            let all = group.take_commands(units, k)?;
            if all || signals::stop_requested() {
                break;
            }
        }
        look = true;
        let timeout = if lockstep || k == 0 {
            // Waiting is not hanging: keep the supervisor told (at least
            // every 100 ms, however the waits add up across cycles), so
            // that a stalled peer is blamed and not the driver waiting for it.
            for u in units.iter_mut() {
                if monotonic_ns().saturating_sub(u.hb.publish_mono_ns) >= HEARTBEAT_PERIOD_NS {
                    u.publish_hb()?;
                }
            }
            if wait_started.elapsed() > opts.lockstep_timeout {
                let late: Vec<&str> = units
                    .iter()
                    .filter(|u| u.ended.is_none() && !u.command_arrived)
                    .map(|u| u.id.as_str())
                    .collect();
                bail!(
                    "no command for state {k} of {} within {:?}; is the controller alive?",
                    late.join(", "),
                    opts.lockstep_timeout
                );
            }
            Duration::from_millis(50)
        } else {
            // Until the next tick; while catching up after a stall the
            // tick is already due, so the controller still gets half a period.
            let now = monotonic_ns();
            let deadline = tick.next_deadline_ns().max(published_ns + period_ns / 2);
            if now >= deadline {
                break;
            }
            Duration::from_nanos(deadline - now)
        };
        group.wake_me.wait(timeout);
    }
    Ok(())
}

/// Runs the driver of `trainers` (one execution group; each trainer in its
/// own namespace under `base`) until the session's duration or a stop
/// signal. Every device is stepped in this one thread on one timer; the
/// group's wake-ups live in the first trainer's namespace. Returns one
/// report per trainer, in order.
pub fn run(
    session: &Session,
    trainers: &[&Trainer],
    base: &str,
    opts: &DriverOptions,
) -> anyhow::Result<Vec<DriverReport>> {
    let Some(first) = trainers.first() else {
        bail!("a driver needs at least one trainer");
    };
    let device_section = first.profile.device().clone();
    if let Some(t) = trainers.iter().find(|t| {
        let d = t.profile.device();
        d.rate_hz.get() != device_section.rate_hz.get()
    }) {
        bail!(
            "the trainers of a group share one clock: {} runs at {} Hz, {} at {} Hz (group them apart)",
            first.id,
            device_section.rate_hz.get(),
            t.id,
            t.profile.device().rate_hz.get()
        );
    }
    install_estop_signal();
    let group_ns = Namespace::trainer(base, &first.id)?;
    let wake_controller = group_ns.notifier(topics::WAKE_CONTROLLER)?;
    let wake_host = group_ns.notifier(topics::WAKE_BEHAVIOUR_HOST)?;
    let group_node = group_ns.role_node("driver")?;
    let mut group = GroupPorts::open(&group_ns, &group_node, trainers.len())?;
    let mut nodes = Vec::with_capacity(trainers.len());
    let mut units = Vec::with_capacity(trainers.len());
    for (slot, trainer) in trainers.iter().enumerate() {
        let seat = Seat::new(&first.id, slot, trainers.len());
        let (unit, node) = Unit::open(session, trainer, seat, base, opts)?;
        units.push(unit);
        nodes.push(node);
    }

    wait_for_peers(&mut units, opts)?;

    let period_ns = device_section.period_ns();
    let dt = device_section.period_s();
    let total_cycles = (opts.duration_s / dt).round().max(1.0) as u64;
    let heartbeat_every = (device_section.rate_hz.get() / 10.0).round().max(1.0) as u64;
    let lockstep = opts.clock == Clock::Lockstep;
    let (realtime, rt_state) =
        tonus_realtime::enter_loop(opts.realtime, lockstep, tonus_roles::priority::DRIVER)
            .map_err(|d| anyhow::anyhow!("driver: {d}"))?;
    for u in units.iter_mut() {
        u.hb.realtime = rt_state;
    }
    let mut meter = tonus_realtime::Meter::default();
    let mut late_ticks = 0u64;
    let mut ended = "duration reached";
    let wall = Instant::now();
    let mut tick = Periodic::start(period_ns);

    for k in 0..total_cycles {
        meter.cycle(k);
        if signals::stop_requested() {
            ended = "stop requested";
            break;
        }
        if units.iter().all(|u| u.ended.is_some()) {
            break;
        }
        if k == 1 && !lockstep {
            // Cycle 0 primes the pipeline (state, reference, command) without a
            // deadline; the clock starts now.
            tick = Periodic::start(period_ns);
        }
        if !lockstep && k > 0 {
            let late = tick.wait_next();
            if late > period_ns / 2 {
                late_ticks += 1;
            }
        }
        if !lockstep && k > 0 {
            // The commands computed from the last states arrived while we slept.
            group.take_commands(&mut units, k - 1)?;
        }
        // SIGUSR1 since the last cycle: an e-stop of every device.
        let estop_signal = ESTOP_SIGNAL.swap(false, Ordering::SeqCst);
        let began_ns = monotonic_ns();
        for u in units.iter_mut().filter(|u| u.ended.is_none()) {
            if !u.advance(k, began_ns, dt, period_ns, estop_signal)? {
                continue;
            }
            if lockstep {
                let waited_from = monotonic_ns();
                while !u.recorder.keep_up(k)? {
                    // Waiting for the recorder is not hanging.
                    if monotonic_ns().saturating_sub(u.hb.publish_mono_ns) >= HEARTBEAT_PERIOD_NS {
                        u.publish_hb()?;
                    }
                }
                u.recorder_wait_ns += monotonic_ns() - waited_from;
            }
        }
        // Every state of the cycle goes out in one sample, at one time.
        let published_ns = monotonic_ns();
        for u in units.iter_mut().filter(|u| u.ended.is_none()) {
            u.stamp(k, published_ns);
        }
        group.publish(&units)?;
        // One wake-up of each peer for the whole group. In lockstep the
        // controller waits for the references of these very states, and the
        // behaviour host wakes it once they are out: it is woken here only
        // for a state the host does not step.
        if !lockstep || units.iter().any(|u| k % u.decimation != 0) {
            wake_controller.notify();
        }
        wake_host.notify();

        // Wait for the commands computed from these states.
        wait_for_commands(&group, &mut units, k, lockstep, &tick, period_ns, opts)?;
        for u in units.iter_mut().filter(|u| u.ended.is_none()) {
            u.cycles = k + 1;
        }
        // Ten beats a second, by cycles and by time: a group too heavy for
        // its period runs slower than its clock, and still beats (it is
        // overloaded, not hung).
        if k % heartbeat_every == 0
            || units.first().is_some_and(|u| {
                monotonic_ns().saturating_sub(u.hb.publish_mono_ns) >= HEARTBEAT_PERIOD_NS
            })
        {
            for u in units.iter_mut() {
                u.heartbeat(k)?;
            }
        }
    }
    let loop_end = LoopEnd {
        steady: meter.finish(units.iter().map(|u| u.cycles).max().unwrap_or(0)),
        wall_s: wall.elapsed().as_secs_f64(),
        cpu_s: tonus_ipc::clock::process_cpu_s(),
        late_ticks,
        ended,
        group_size: units.len(),
        dt,
        realtime,
    };
    let mut reports = Vec::with_capacity(units.len());
    for u in units {
        reports.push(u.finish(&loop_end)?);
    }
    drop(group);
    drop(group_node);
    drop(nodes);
    Ok(reports)
}

/// In lockstep the loop runs faster than real time, faster than a recorder's
/// buffer allows: when a recorder records this trainer, the driver keeps it
/// within half its buffer, so a lockstep recording is whole too.
struct RecorderPace {
    heartbeat: tonus_ipc::Subscriber<Heartbeat>,
    /// Told by the supervisor: a recorder exists even before its first
    /// heartbeat reaches us (a stalled recorder publishes none, and a new
    /// subscriber gets the last one only when the publisher next publishes).
    expected: bool,
    last: Option<Heartbeat>,
    changed: Instant,
    /// The recorder fell silent for [`RecorderPace::GONE_AFTER`] and the
    /// loop went on without it (it waits again if the recorder speaks again).
    given_up: bool,
    /// How far the recorder may fall behind, in states: half the buffer
    /// its subscriber of the group's states has.
    slack: u64,
}

impl RecorderPace {
    /// A recorder that has been silent this long is gone (the supervisor
    /// reports it); the loop goes on without it.
    const GONE_AFTER: Duration = Duration::from_secs(1);

    /// `true` once state `k` may be published; `false` after 50 ms of
    /// waiting (the caller keeps its heartbeat going and asks again).
    fn keep_up(&mut self, k: u64) -> anyhow::Result<bool> {
        if !self.expected {
            return Ok(true);
        }
        let started = Instant::now();
        loop {
            if let Some(h) = self.heartbeat.latest()? {
                if self.last.is_none_or(|l| l.seq != h.seq) {
                    self.changed = Instant::now();
                }
                self.last = Some(h);
            }
            // Nothing heard yet: the recorder has written nothing.
            let written = self.last.map_or(0, |h| h.last_state_seq);
            if self.changed.elapsed() > Self::GONE_AFTER {
                self.given_up = true;
                return Ok(true);
            }
            if written + self.slack >= k || signals::stop_requested() {
                return Ok(true);
            }
            if started.elapsed() > Duration::from_millis(50) {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}
