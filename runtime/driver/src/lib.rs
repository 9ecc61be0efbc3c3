//! The driver role: owns the device and the clock.
//!
//! Each cycle k: apply the newest command (computed from state k−1) within the
//! hard limits, step the device one period, publish `DeviceState` k, wake the
//! controller and the behaviour host, then wait for the command computed from
//! state k. In real time the wait ends at the next tick and a late command is a
//! missed deadline; in lockstep the next step starts when the command arrives.
//!
//! Lifecycle (`DriverState`): disabled until the other roles are ready;
//! enabling, with the effort limit ramped up over `enable_ramp_s`; active;
//! fault latched (the command watchdog, an over-speed, an e-stop), with the
//! output ramped to zero over `fault_ramp_s` (an e-stop: at once) until a
//! re-enable request; stopping.

mod histogram;
mod limits;

pub use histogram::Histogram;
pub use limits::{Bound, Impossible, bumper, implausible, limit_command, off_command};

use anyhow::bail;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tonus_config::Clock;
use tonus_device::{Device, Session, Trainer};
use tonus_ipc::clock::{Periodic, monotonic_ns};
use tonus_ipc::{Namespace, signals, topics};
use tonus_messages::{
    DeviceState, DriverControl, DriverRequest, DriverState, Heartbeat, MAX_JOINTS, MotorCommand,
    Role,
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
    /// A recorder records this trainer (lockstep keeps it within its buffer).
    pub recorded: bool,
}

/// Latency of the loop, µs: driver publishes a state → driver holds the command computed from it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LatencyUs {
    /// Median.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub p50: f64,
    /// 99th percentile.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub p99: f64,
    /// 99.9th percentile.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub p999: f64,
    /// Largest.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub max: f64,
}

/// Range a joint covered during the session.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointReport {
    /// Joint name.
    pub name: String,
    /// Revolute (rad, N·m) or prismatic (m, N): the units of the fields below.
    pub kind: tonus_device::JointKind,
    /// Smallest position, rad (or m).
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub position_min_rad: f64,
    /// Largest position, rad (or m).
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub position_max_rad: f64,
    /// Largest |effort| applied, N·m (or N).
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub effort_peak: f64,
    /// The effort limit of the profile.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub effort_limit: f64,
}

/// What the driver prints on stdout at exit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DriverReport {
    /// `"driver"`.
    pub role: String,
    /// Process id.
    pub pid: u32,
    /// Cycles completed.
    pub cycles: u64,
    /// Cycles whose command (computed from the previous state) had not arrived at the tick.
    pub missed_deadlines: u64,
    /// Ticks that woke more than half a period late.
    pub late_ticks: u64,
    /// Times the command watchdog turned the output off.
    pub watchdog_trips: u64,
    /// Times the joint speed exceeded its limit.
    pub overspeed_trips: u64,
    /// E-stops served.
    pub estops: u64,
    /// Re-enables served.
    pub enables: u64,
    /// Cycles run with the output off (fault latched).
    pub fault_cycles: u64,
    /// State-to-command latency.
    pub latency_us: LatencyUs,
    /// Wall time of the loop, s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub wall_s: f64,
    /// Device time simulated, s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub device_s: f64,
    /// Per joint.
    pub joints: Vec<JointReport>,
    /// Why the loop ended.
    pub ended: String,
    /// CPU time of the driver process, s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub cpu_s: f64,
    /// Wall time spent stepping and reading the device (the simulation), s.
    #[serde(deserialize_with = "tonus_device::lenient::f64")]
    pub device_step_s: f64,
    /// A physically impossible device state (see [`implausible`]) that
    /// turned the output off and stopped the loop, with the cycle it came in.
    #[serde(default)]
    pub device_fault: Option<DeviceFault>,
    /// The longest interval between two consecutive state publishes once
    /// the clock runs (from cycle 1), µs: what a stall of this loop shows.
    #[serde(default, deserialize_with = "tonus_device::lenient::f64")]
    pub max_state_gap_us: f64,
    /// Every e-stop requested on the topic: the cycle it latched in, and
    /// how many cycles had begun after the request was sent before that one
    /// (0: the first cycle that could see it turned the output off).
    #[serde(default)]
    pub estop_latches: Vec<EstopLatch>,
    /// Lockstep with a recorder: how long the loop waited for it, s, and
    /// whether it went on without it (silent for a second: gone).
    #[serde(default, deserialize_with = "tonus_device::lenient::f64")]
    pub recorder_wait_s: f64,
    /// See `recorder_wait_s`.
    #[serde(default)]
    pub recorder_given_up: bool,
    /// Each trip of the command watchdog (the first 16): the cycle it turned
    /// the output off in and the state of the last fresh command before it.
    #[serde(default)]
    pub watchdog_entries: Vec<WatchdogEntry>,
}

/// When the command watchdog tripped.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct WatchdogEntry {
    /// The cycle whose output it turned off (ramped down from).
    pub cycle: u64,
    /// The state the last fresh command was computed from (None: none yet).
    pub last_fresh_seq: Option<u64>,
}

/// When an e-stop request took effect.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct EstopLatch {
    /// The request's `seq`.
    pub request_seq: u64,
    /// The cycle whose command was turned off (its state carries no effort).
    pub cycle: u64,
    /// Cycles that began after the request was sent, before `cycle`.
    pub cycles_late: u64,
    /// The largest |effort| applied in `cycle`, N·m (or N): 0 when off.
    pub effort: f64,
}

/// How many cycle start times the driver keeps to place an e-stop request.
const STARTS: usize = 64;
/// How many e-stop latches a report keeps (the first ones).
const MAX_LATCHES: usize = 16;

/// A device state that cannot be real: the output went off in its cycle.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DeviceFault {
    /// The cycle whose state it was.
    pub cycle: u64,
    /// What was impossible.
    pub what: String,
}

/// The exit code of a driver that stopped on a [`DeviceFault`].
pub const EXIT_DEVICE_FAULT: u8 = 3;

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
        (v[n / 2], v[n - 1])
    }
}

/// Runs the driver of `trainer` until the session's duration or a stop signal.
pub fn run(
    session: &Session,
    trainer: &Trainer,
    ns: &Namespace,
    opts: &DriverOptions,
) -> anyhow::Result<DriverReport> {
    let device_section = trainer.profile.device().clone();
    let sim = trainer
        .profile
        .simulate(&session.source, &trainer.operator_path())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut device: Box<dyn Device> = sim.device;
    let limits = device.limits().to_vec();
    let joints = limits.len();
    install_estop_signal();

    let node = ns.node("driver")?;
    let state_pub = ns.publisher::<DeviceState>(&node, topics::STATE)?;
    let command_sub = ns.subscriber::<MotorCommand>(&node, topics::COMMAND)?;
    let control_sub = ns.subscriber::<DriverControl>(&node, topics::CONTROL_DRIVER)?;
    let heartbeat_pub = ns.publisher::<Heartbeat>(&node, topics::HEARTBEAT_DRIVER)?;
    let wake_controller = ns.notifier(&node, topics::WAKE_CONTROLLER)?;
    let wake_host = ns.notifier(&node, topics::WAKE_BEHAVIOUR_HOST)?;
    let wake_me = ns.listener(&node, topics::WAKE_DRIVER)?;
    let controller_hb = ns.subscriber::<Heartbeat>(&node, topics::HEARTBEAT_CONTROLLER)?;
    let mut recorder = RecorderPace {
        heartbeat: ns.subscriber::<Heartbeat>(&node, topics::HEARTBEAT_RECORDER)?,
        expected: opts.recorded,
        last: None,
        changed: Instant::now(),
        given_up: false,
    };
    let host_hb = ns.subscriber::<Heartbeat>(&node, topics::HEARTBEAT_BEHAVIOUR_HOST)?;

    let mut hb = Heartbeat {
        role: Role::Driver as u32,
        pid: std::process::id(),
        state: DriverState::Disabled as u32,
        ..Heartbeat::default()
    };
    let publish_hb = |hb: &mut Heartbeat| -> anyhow::Result<()> {
        hb.publish_mono_ns = monotonic_ns();
        heartbeat_pub.publish(hb)?;
        hb.seq += 1;
        Ok(())
    };

    // Wait until the controller and the behaviour host have their ports up.
    let started = Instant::now();
    let (mut controller_ready, mut host_ready) = (false, false);
    while !(controller_ready && host_ready) {
        if signals::stop_requested() {
            bail!("stopped before the loop started");
        }
        if started.elapsed() > opts.startup_timeout {
            bail!(
                "the {} did not start within {:?}",
                match (controller_ready, host_ready) {
                    (false, false) => "controller and the behaviour host",
                    (false, true) => "controller",
                    _ => "behaviour host",
                },
                opts.startup_timeout
            );
        }
        controller_ready |= controller_hb
            .latest()?
            .is_some_and(|h| h.flags & Heartbeat::FLAG_READY != 0);
        host_ready |= host_hb
            .latest()?
            .is_some_and(|h| h.flags & Heartbeat::FLAG_READY != 0);
        publish_hb(&mut hb)?;
        std::thread::sleep(Duration::from_millis(5));
    }
    // A request left over from before this driver started is not for it.
    let mut last_control = control_sub.latest()?.map_or(0, |c| c.seq);

    let period_ns = device_section.period_ns();
    let dt = device_section.period_s();
    let total_cycles = (opts.duration_s / dt).round().max(1.0) as u64;
    let timeout_cycles = device_section.command_timeout_cycles();
    let enable_cycles = ((device_section.enable_ramp_s.get() / dt).round() as u64).max(1);
    let ramp_cycles = ((device_section.fault_ramp_s.get() / dt).round() as u64).max(1);
    let heartbeat_every = (device_section.rate_hz.get() / 10.0).round().max(1.0) as u64;
    let lockstep = opts.clock == Clock::Lockstep;

    let mut histogram = Histogram::new();
    let mut window = Window {
        values: [0.0; 128],
        len: 0,
    };
    let mut state = DeviceState::default();
    let mut command = off_command(joints);
    let mut applied = off_command(joints);
    let mut ramp_from = off_command(joints);
    let mut command_arrived = false;
    let mut last_fresh_seq: Option<u64> = None;
    let mut driver_state = DriverState::Enabling;
    let (mut since, mut estopped) = (0u64, false);
    let (mut missed, mut late_ticks, mut trips, mut overspeeds) = (0u64, 0u64, 0u64, 0u64);
    let (mut estops, mut enables, mut fault_cycles) = (0u64, 0u64, 0u64);
    let mut pos_min = [f64::INFINITY; MAX_JOINTS];
    let mut pos_max = [f64::NEG_INFINITY; MAX_JOINTS];
    let mut effort_peak = [0.0f64; MAX_JOINTS];
    let mut recorder_wait_ns = 0u64;
    let mut ended = "duration reached";
    let mut device_fault: Option<(u64, limits::Impossible)> = None;
    // When each recent cycle began reading its requests (a ring), and the
    // e-stops placed against them; preallocated: the loop allocates nothing.
    let mut starts = [0u64; STARTS];
    let mut latches: Vec<EstopLatch> = Vec::with_capacity(MAX_LATCHES);
    let mut watchdog: Vec<WatchdogEntry> = Vec::with_capacity(MAX_LATCHES);
    let (mut last_publish_ns, mut max_gap_ns) = (0u64, 0u64);
    let wall = Instant::now();
    let mut tick = Periodic::start(period_ns);
    let mut cycles = 0u64;
    let mut sim_ns = 0u64;

    for k in 0..total_cycles {
        if signals::stop_requested() {
            ended = "stop requested";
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
        // Requests: e-stop (topic or SIGUSR1) and re-enable.
        let mut request = DriverRequest::None;
        let read_ns = monotonic_ns();
        if let Some(c) = control_sub.latest()?
            && c.seq != last_control
        {
            last_control = c.seq;
            request = match c.request {
                1 => DriverRequest::EStop,
                2 => DriverRequest::Enable,
                _ => DriverRequest::None,
            };
            if request == DriverRequest::EStop && c.sent_mono_ns > 0 && latches.len() < MAX_LATCHES
            {
                // Earlier cycles that began after it was sent could have seen it.
                let kept = (k as usize).min(STARTS);
                let cycles_late = (1..=kept)
                    .filter(|&back| starts[(k as usize - back) % STARTS] > c.sent_mono_ns)
                    .count() as u64;
                latches.push(EstopLatch {
                    request_seq: c.seq,
                    cycle: k,
                    cycles_late,
                    effort: f64::NAN,
                });
            }
        }
        starts[k as usize % STARTS] = read_ns;
        if ESTOP_SIGNAL.swap(false, Ordering::SeqCst) {
            request = DriverRequest::EStop;
        }
        match request {
            DriverRequest::EStop => {
                driver_state = DriverState::FaultLatched;
                estopped = true;
                estops += 1;
            }
            DriverRequest::Enable if driver_state == DriverState::FaultLatched => {
                driver_state = DriverState::Enabling;
                estopped = false;
                since = k;
                enables += 1;
                // Only commands from now on count as fresh.
                last_fresh_seq = None;
            }
            _ => {}
        }
        if k > 0 {
            if !command_arrived {
                missed += 1;
            }
            let running = matches!(driver_state, DriverState::Enabling | DriverState::Active);
            // Watchdog: no command computed from a recent state means output off.
            let fresh = last_fresh_seq.is_some_and(|s| k - 1 - s < timeout_cycles);
            let overspeed =
                (0..joints).any(|i| state.velocity_rad_s[i].abs() > limits[i].velocity_max);
            if running && (!fresh && k > since + timeout_cycles || overspeed) {
                if overspeed {
                    overspeeds += 1;
                } else {
                    trips += 1;
                    if watchdog.len() < MAX_LATCHES {
                        watchdog.push(WatchdogEntry {
                            cycle: k,
                            last_fresh_seq,
                        });
                    }
                }
                driver_state = DriverState::FaultLatched;
                ramp_from = applied;
                since = k;
            }
            applied = match driver_state {
                DriverState::Enabling => {
                    let scale = ((k - since) as f64 / enable_cycles as f64).min(1.0);
                    if scale >= 1.0 {
                        driver_state = DriverState::Active;
                    }
                    let mut c = limit_command(&command, &limits);
                    for e in c.effort.iter_mut() {
                        *e *= scale;
                    }
                    c
                }
                DriverState::Active => limit_command(&command, &limits),
                DriverState::FaultLatched if !estopped => {
                    // Ramp the last output down; nothing new is applied.
                    let left = 1.0 - ((k - since) as f64 / ramp_cycles as f64).min(1.0);
                    let mut c = ramp_from;
                    for e in c.effort.iter_mut() {
                        *e *= left;
                    }
                    c.velocity_rad_s = [0.0; MAX_JOINTS];
                    if left == 0.0 {
                        c = off_command(joints);
                    }
                    c
                }
                _ => off_command(joints),
            };
            if driver_state == DriverState::FaultLatched {
                fault_cycles += 1;
            }
            bumper(&mut applied, &state, &limits);
            if let Some(l) = latches.last_mut().filter(|l| l.cycle == k) {
                l.effort = applied.effort[..joints]
                    .iter()
                    .fold(0.0f64, |m, e| m.max(e.abs()));
            }
            let t_sim = monotonic_ns();
            device.step(&applied, dt);
            sim_ns += monotonic_ns() - t_sim;
            for (peak, e) in effort_peak.iter_mut().zip(&applied.effort).take(joints) {
                *peak = peak.max(e.abs());
            }
        }
        let t_read = monotonic_ns();
        let last_good = state;
        device.read(&mut state);
        sim_ns += monotonic_ns() - t_read;
        if let Some(impossible) = implausible(&state, &limits) {
            // Nothing can control this device: output off now, latched, and
            // the loop ends; the others see the last real state, faulted.
            device.step(&off_command(joints), 0.0);
            driver_state = DriverState::FaultLatched;
            fault_cycles += 1;
            state = last_good;
            state.seq = k;
            state.time_ns = k * period_ns;
            state.driver_state = driver_state as u32;
            state.applied_effort = [0.0; MAX_JOINTS];
            state.publish_mono_ns = monotonic_ns();
            state_pub.publish(&state)?;
            device_fault = Some((k, impossible));
            ended = "device fault";
            cycles = k + 1;
            break;
        }
        state.seq = k;
        state.time_ns = k * period_ns;
        state.driver_state = driver_state as u32;
        for i in 0..joints {
            pos_min[i] = pos_min[i].min(state.position_rad[i]);
            pos_max[i] = pos_max[i].max(state.position_rad[i]);
        }
        if lockstep {
            let waited_from = monotonic_ns();
            while !recorder.keep_up(k)? {
                // Waiting for the recorder is not hanging.
                if monotonic_ns().saturating_sub(hb.publish_mono_ns) >= 100_000_000 {
                    publish_hb(&mut hb)?;
                }
            }
            recorder_wait_ns += monotonic_ns() - waited_from;
        }
        state.publish_mono_ns = monotonic_ns();
        state_pub.publish(&state)?;
        wake_controller.notify()?;
        wake_host.notify()?;
        if k >= 2 {
            max_gap_ns = max_gap_ns.max(state.publish_mono_ns.saturating_sub(last_publish_ns));
        }
        last_publish_ns = state.publish_mono_ns;

        // Wait for the command computed from this state.
        command_arrived = false;
        let wait_started = Instant::now();
        loop {
            if let Some(c) = command_sub.latest()? {
                command = c;
                if c.state_seq == k {
                    command_arrived = true;
                    last_fresh_seq = Some(k);
                    let latency = monotonic_ns().saturating_sub(state.publish_mono_ns);
                    histogram.record(latency);
                    window.push(latency as f64 / 1000.0);
                    break;
                }
            }
            if signals::stop_requested() {
                break;
            }
            let timeout = if lockstep || k == 0 {
                // Waiting is not hanging: keep the supervisor told (at least
                // every 100 ms, however the waits add up across cycles), so
                // that a stalled peer is blamed and not the driver waiting for it.
                if monotonic_ns().saturating_sub(hb.publish_mono_ns) >= 100_000_000 {
                    publish_hb(&mut hb)?;
                }
                if wait_started.elapsed() > opts.lockstep_timeout {
                    bail!(
                        "no command for state {k} within {:?}; is the controller alive?",
                        opts.lockstep_timeout
                    );
                }
                Duration::from_millis(50)
            } else {
                // Until the next tick; while catching up after a stall the
                // tick is already due, so the controller still gets half a period.
                let now = monotonic_ns();
                let deadline = tick
                    .next_deadline_ns()
                    .max(state.publish_mono_ns + period_ns / 2);
                if now >= deadline {
                    break;
                }
                Duration::from_nanos(deadline - now)
            };
            wake_me.wait(timeout);
        }
        cycles = k + 1;
        if k % heartbeat_every == 0 {
            let (p50, max) = window.take();
            hb.state = driver_state as u32;
            hb.cycles = cycles;
            hb.missed_deadlines = missed;
            hb.faults = trips + overspeeds + estops;
            hb.last_state_seq = k;
            hb.latency_p50_us = p50;
            hb.latency_max_us = max;
            hb.effort_peak = effort_peak[0];
            hb.flags = if estopped {
                Heartbeat::FLAG_ESTOPPED
            } else {
                0
            };
            publish_hb(&mut hb)?;
        }
    }
    // Output off, and say so.
    device.step(&off_command(joints), 0.0);
    // Described off the loop, now that it has ended.
    let device_fault = device_fault.map(|(cycle, impossible)| {
        let what = impossible.describe(&limits);
        eprintln!("driver: device fault in cycle {cycle}: {what}; output off, loop stopped");
        DeviceFault { cycle, what }
    });
    hb.state = if device_fault.is_some() {
        DriverState::FaultLatched
    } else {
        DriverState::Stopping
    } as u32;
    hb.cycles = cycles;
    hb.faults += u64::from(device_fault.is_some());
    publish_hb(&mut hb)?;

    Ok(DriverReport {
        role: "driver".into(),
        pid: std::process::id(),
        cycles,
        missed_deadlines: missed,
        late_ticks,
        watchdog_trips: trips,
        overspeed_trips: overspeeds,
        estops,
        enables,
        fault_cycles,
        latency_us: LatencyUs {
            p50: histogram.quantile_us(0.5),
            p99: histogram.quantile_us(0.99),
            p999: histogram.quantile_us(0.999),
            max: histogram.max_us(),
        },
        wall_s: wall.elapsed().as_secs_f64(),
        device_s: cycles as f64 * dt,
        joints: limits
            .iter()
            .enumerate()
            .map(|(i, l)| JointReport {
                name: l.name.clone(),
                kind: l.kind,
                position_min_rad: pos_min[i],
                position_max_rad: pos_max[i],
                effort_peak: effort_peak[i],
                effort_limit: l.effort_max,
            })
            .collect(),
        ended: ended.to_string(),
        cpu_s: tonus_ipc::clock::process_cpu_s(),
        device_step_s: sim_ns as f64 * 1e-9,
        device_fault,
        max_state_gap_us: max_gap_ns as f64 * 1e-3,
        estop_latches: latches,
        recorder_wait_s: recorder_wait_ns as f64 * 1e-9,
        recorder_given_up: recorder.given_up,
        watchdog_entries: watchdog,
    })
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
}

impl RecorderPace {
    /// A recorder that has been silent this long is gone (the supervisor
    /// reports it); the loop goes on without it.
    const GONE_AFTER: Duration = Duration::from_secs(1);
    const SLACK: u64 = tonus_ipc::RECORD_DEPTH as u64 / 2;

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
            if written + Self::SLACK >= k || signals::stop_requested() {
                return Ok(true);
            }
            if started.elapsed() > Duration::from_millis(50) {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}
