//! The driver role: owns the device and the clock.
//!
//! Each cycle k: apply the newest command (computed from state k−1) within the
//! hard limits, step the device one period, publish `DeviceState` k, wake the
//! controller and the behaviour host, then wait for the command computed from
//! state k. In real time the wait ends at the next tick and a late command is a
//! missed deadline; in lockstep the next step starts when the command arrives.

mod histogram;

pub use histogram::Histogram;

use anyhow::bail;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use tonus_config::Clock;
use tonus_device::{Device, JointLimits, Session, Trainer};
use tonus_ipc::clock::{Periodic, monotonic_ns};
use tonus_ipc::{Namespace, signals, topics};
use tonus_messages::{
    CommandMode, DeviceState, DriverState, Heartbeat, MAX_JOINTS, MotorCommand, Role,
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
}

/// Latency of the loop, µs: driver publishes a state → driver holds the command computed from it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LatencyUs {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

/// Range a joint covered during the session.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointReport {
    /// Joint name.
    pub name: String,
    /// Smallest position, rad (or m).
    pub position_min_rad: f64,
    /// Largest position, rad (or m).
    pub position_max_rad: f64,
    /// Largest |effort| applied, N·m (or N).
    pub effort_peak: f64,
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
    /// State-to-command latency.
    pub latency_us: LatencyUs,
    /// Wall time of the loop, s.
    pub wall_s: f64,
    /// Device time simulated, s.
    pub device_s: f64,
    /// Per joint.
    pub joints: Vec<JointReport>,
    /// Why the loop ended.
    pub ended: String,
}

/// Clamps a command to the hard limits; returns the limited copy.
pub fn limit_command(command: &MotorCommand, limits: &[JointLimits]) -> MotorCommand {
    let mut out = *command;
    for (i, l) in limits.iter().enumerate().take(MAX_JOINTS) {
        out.effort[i] = clamp_finite(out.effort[i], -l.effort_max, l.effort_max);
        out.velocity_rad_s[i] =
            clamp_finite(out.velocity_rad_s[i], -l.velocity_max, l.velocity_max);
        out.position_rad[i] = clamp_finite(out.position_rad[i], l.position_min, l.position_max);
    }
    for i in limits.len()..MAX_JOINTS {
        out.mode[i] = CommandMode::Off as u32;
    }
    out
}

/// Clamps `x` to [lo, hi]; a non-finite value becomes 0.
fn clamp_finite(x: f64, lo: f64, hi: f64) -> f64 {
    if x.is_finite() { x.clamp(lo, hi) } else { 0.0 }
}

fn off_command(joints: usize) -> MotorCommand {
    let mut c = MotorCommand {
        joints: joints as u32,
        ..MotorCommand::default()
    };
    for m in c.mode.iter_mut() {
        *m = CommandMode::Off as u32;
    }
    c
}

fn heartbeat(
    seq: u64,
    state: DriverState,
    cycles: u64,
    missed: u64,
    faults: u64,
    last: u64,
) -> Heartbeat {
    Heartbeat {
        seq,
        publish_mono_ns: monotonic_ns(),
        role: Role::Driver as u32,
        pid: std::process::id(),
        state: state as u32,
        flags: 0,
        cycles,
        missed_deadlines: missed,
        faults,
        last_state_seq: last,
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

    let node = ns.node("driver")?;
    let state_pub = ns.publisher::<DeviceState>(&node, topics::STATE)?;
    let command_sub = ns.subscriber::<MotorCommand>(&node, topics::COMMAND)?;
    let heartbeat_pub = ns.publisher::<Heartbeat>(&node, topics::HEARTBEAT_DRIVER)?;
    let wake_controller = ns.notifier(&node, topics::WAKE_CONTROLLER)?;
    let wake_host = ns.notifier(&node, topics::WAKE_BEHAVIOUR_HOST)?;
    let wake_me = ns.listener(&node, topics::WAKE_DRIVER)?;
    let controller_hb = ns.subscriber::<Heartbeat>(&node, topics::HEARTBEAT_CONTROLLER)?;
    let host_hb = ns.subscriber::<Heartbeat>(&node, topics::HEARTBEAT_BEHAVIOUR_HOST)?;

    // Wait until the controller and the behaviour host have their ports up.
    let started = Instant::now();
    let (mut controller_ready, mut host_ready) = (false, false);
    let mut hb_seq = 0;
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
        heartbeat_pub.publish(&heartbeat(hb_seq, DriverState::Disabled, 0, 0, 0, 0))?;
        hb_seq += 1;
        std::thread::sleep(Duration::from_millis(5));
    }

    let period_ns = device_section.period_ns();
    let dt = device_section.period_s();
    let total_cycles = (opts.duration_s / dt).round().max(1.0) as u64;
    let timeout_cycles = device_section.command_timeout_cycles();
    let heartbeat_every = (device_section.rate_hz.get() / 10.0).round().max(1.0) as u64;
    let lockstep = opts.clock == Clock::Lockstep;

    let mut histogram = Histogram::new();
    let mut state = DeviceState::default();
    let mut command = off_command(joints);
    let mut command_arrived = false;
    let mut last_fresh_seq: Option<u64> = None;
    let mut driver_state = DriverState::Active;
    let (mut missed, mut late_ticks, mut trips) = (0u64, 0u64, 0u64);
    let mut pos_min = [f64::INFINITY; MAX_JOINTS];
    let mut pos_max = [f64::NEG_INFINITY; MAX_JOINTS];
    let mut effort_peak = [0.0f64; MAX_JOINTS];
    let mut ended = "duration reached";
    let wall = Instant::now();
    let mut tick = Periodic::start(period_ns);
    let mut cycles = 0u64;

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
        if k > 0 {
            if !command_arrived {
                missed += 1;
            }
            // Watchdog: no command computed from a recent state means output off.
            let fresh = last_fresh_seq.is_some_and(|s| k - 1 - s < timeout_cycles);
            let applied = if fresh && driver_state == DriverState::Active {
                limit_command(&command, &limits)
            } else {
                if driver_state == DriverState::Active {
                    driver_state = DriverState::FaultLatched;
                    trips += 1;
                }
                off_command(joints)
            };
            device.step(&applied, dt);
            for (peak, e) in effort_peak.iter_mut().zip(&applied.effort).take(joints) {
                *peak = peak.max(e.abs());
            }
        }
        device.read(&mut state);
        state.seq = k;
        state.time_ns = k * period_ns;
        state.driver_state = driver_state as u32;
        for i in 0..joints {
            pos_min[i] = pos_min[i].min(state.position_rad[i]);
            pos_max[i] = pos_max[i].max(state.position_rad[i]);
        }
        state.publish_mono_ns = monotonic_ns();
        state_pub.publish(&state)?;
        wake_controller.notify()?;
        wake_host.notify()?;

        // Wait for the command computed from this state.
        command_arrived = false;
        let wait_started = Instant::now();
        loop {
            if let Some(c) = command_sub.latest()? {
                command = c;
                if c.state_seq == k {
                    command_arrived = true;
                    last_fresh_seq = Some(k);
                    histogram.record(monotonic_ns().saturating_sub(state.publish_mono_ns));
                    break;
                }
            }
            if signals::stop_requested() {
                break;
            }
            let timeout = if lockstep || k == 0 {
                if wait_started.elapsed() > opts.lockstep_timeout {
                    bail!(
                        "lockstep: no command for state {k} within {:?}; is the controller alive?",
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
            heartbeat_pub.publish(&heartbeat(hb_seq, driver_state, cycles, missed, trips, k))?;
            hb_seq += 1;
        }
    }
    // Output off, and say so.
    device.step(&off_command(joints), 0.0);
    heartbeat_pub.publish(&heartbeat(
        hb_seq,
        DriverState::Stopping,
        cycles,
        missed,
        trips,
        cycles,
    ))?;

    Ok(DriverReport {
        role: "driver".into(),
        pid: std::process::id(),
        cycles,
        missed_deadlines: missed,
        late_ticks,
        watchdog_trips: trips,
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
                position_min_rad: pos_min[i],
                position_max_rad: pos_max[i],
                effort_peak: effort_peak[i],
            })
            .collect(),
        ended: ended.to_string(),
    })
}
