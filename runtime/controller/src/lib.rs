//! The controller role.
//!
//! Wakes on each `DeviceState`, takes the newest `BehaviourRef` (in lockstep:
//! the one computed from the same state), runs the device's controller and
//! publishes the `MotorCommand`. A stale reference means the built-in safe
//! behaviour, flagged in the command and the heartbeat, until a fresh one arrives.

#![warn(missing_docs)]

use std::time::{Duration, Instant};
use tonus_config::Clock;
use tonus_device::{Controller, Session, Trainer};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::{Namespace, signals, topics};
use tonus_messages::{BehaviourRef, DeviceState, Heartbeat, MotorCommand, Role};
pub mod passivity;

pub use tonus_roles::{ControllerReport, FallbackEntry};

/// How the controller runs.
#[derive(Debug, Clone)]
pub struct ControllerOptions {
    /// Real time or lockstep.
    pub clock: Clock,
    /// Lockstep only: how long to wait for the reference of a state before falling back.
    pub lockstep_reference_wait: Duration,
    /// Write every cycle's figures of each trainer to `<trainer>.csv` in
    /// this folder at exit (preallocated, not in the loop).
    pub trace_dir: Option<std::path::PathBuf>,
    /// Session length, s (what the traces are preallocated for).
    pub duration_s: f64,
    /// Whether the loop asks for real-time scheduling (see `tonus-realtime`).
    pub realtime: tonus_realtime::Mode,
}

/// One cycle of the controller's trace.
#[derive(Debug, Clone, Copy, Default)]
struct TraceRow {
    seq: u64,
    position: f64,
    velocity: f64,
    desired: f64,
    estimated: f64,
    behaviour: f64,
    effort: f64,
    interaction: f64,
}

fn rms(sum_sq: f64, n: u64) -> f64 {
    if n > 0 {
        (sum_sq / n as f64).sqrt()
    } else {
        0.0
    }
}

/// The built-in safe behaviour: no behaviour torque on any joint.
pub fn safe_reference(state: &DeviceState) -> BehaviourRef {
    BehaviourRef {
        state_seq: state.seq,
        joints: state.joints,
        flags: BehaviourRef::FLAG_SAFE,
        ..BehaviourRef::default()
    }
}

/// Is `reference` too old to use for `state`?
pub fn is_stale(
    reference: Option<&BehaviourRef>,
    state: &DeviceState,
    timeout_cycles: u64,
) -> bool {
    match reference {
        None => true,
        Some(r) => state.seq.saturating_sub(r.state_seq) > timeout_cycles,
    }
}

/// How many fall-backs a report lists (the first ones).
const MAX_FALLBACK_ENTRIES: usize = 256;

/// The controller's fallback, without ports: whether each command renders
/// the safe behaviour, and the record of every fall-back (when, from which
/// reference, for how long). Preallocated; the loop never allocates here.
#[derive(Debug)]
pub struct Fallback {
    timeout_cycles: u64,
    active: bool,
    /// Fall-backs so far.
    pub count: u64,
    /// Commands computed on the safe behaviour so far.
    pub cycles: u64,
    /// The first fall-backs (at most 256, `MAX_FALLBACK_ENTRIES`).
    pub entries: Vec<FallbackEntry>,
}

impl Fallback {
    /// Falls back when the reference is more than `timeout_cycles` states old.
    pub fn new(timeout_cycles: u64) -> Self {
        Self {
            timeout_cycles,
            active: false,
            count: 0,
            cycles: 0,
            entries: Vec::with_capacity(MAX_FALLBACK_ENTRIES),
        }
    }

    /// Is the safe behaviour rendering?
    pub fn active(&self) -> bool {
        self.active
    }

    /// The command for `state`, with `reference` the newest one: does it
    /// render the safe behaviour? Records a fall-back's start and end.
    pub fn command(&mut self, reference: Option<&BehaviourRef>, state: &DeviceState) -> bool {
        let stale = is_stale(reference, state, self.timeout_cycles);
        if stale && !self.active {
            self.count += 1;
            if self.entries.len() < MAX_FALLBACK_ENTRIES {
                self.entries.push(FallbackEntry {
                    cycle: state.seq,
                    reference_state_seq: reference.map(|r| r.state_seq),
                    cycles: None,
                });
            }
        }
        if !stale
            && self.active
            && let Some(e) = self.entries.last_mut().filter(|e| e.cycles.is_none())
        {
            e.cycles = Some(state.seq.saturating_sub(e.cycle));
        }
        self.active = stale;
        if stale {
            self.cycles += 1;
        }
        stale
    }
}

/// The controller's heartbeat, at ~10 Hz by time: from the loop and from
/// every wait inside it.
struct Liveness {
    publisher: tonus_ipc::Publisher<Heartbeat>,
    seq: u64,
    last: Instant,
    realtime: tonus_messages::RealtimeState,
}

impl Liveness {
    /// Beats if the last beat is 100 ms older than `now` (or none was).
    fn beat(
        &mut self,
        now: Instant,
        in_fallback: bool,
        (cycles, fallbacks): (u64, u64),
        last_state: Option<u64>,
        passivity: &passivity::Passivity,
    ) -> anyhow::Result<()> {
        if self.seq == 0 || now.saturating_duration_since(self.last) >= Duration::from_millis(100) {
            let flags = Heartbeat::FLAG_READY
                | if in_fallback {
                    Heartbeat::FLAG_FALLBACK
                } else {
                    0
                };
            let mut hb = heartbeat(self.seq, flags, cycles, fallbacks, last_state.unwrap_or(0));
            hb.realtime = self.realtime;
            hb.energy_j = passivity.energy().iter().sum();
            hb.passivity_cycles = passivity.acted_cycles();
            self.publisher.publish(&hb)?;
            self.seq += 1;
            self.last = now;
        }
        Ok(())
    }
}

fn heartbeat(seq: u64, flags: u32, cycles: u64, fallbacks: u64, last: u64) -> Heartbeat {
    Heartbeat {
        seq,
        publish_mono_ns: monotonic_ns(),
        role: Role::Controller as u32,
        pid: std::process::id(),
        state: 0,
        flags,
        cycles,
        missed_deadlines: 0,
        faults: fallbacks,
        last_state_seq: last,
        ..Heartbeat::default()
    }
}

/// One trainer of the group: its ports, its control law and its figures.
struct Unit {
    id: String,
    controller: Box<dyn Controller>,
    limits: Vec<tonus_device::JointLimits>,
    joints: usize,
    decimation: u64,
    period_s: f64,
    liveness: Liveness,
    trace_path: Option<std::path::PathBuf>,
    /// The kind of the traced (first) joint: the units of its columns.
    trace_kind: tonus_device::JointKind,
    last_state: Option<u64>,
    reference: Option<BehaviourRef>,
    /// When the reference last taken was published: a group's sample
    /// repeats the references of the trainers it did not step, taken once
    /// (after a restarted driver's first state, not the old one again).
    reference_ns: u64,
    command: MotorCommand,
    fallback: Fallback,
    cycles: u64,
    sq: Vec<f64>,
    sq_all: Vec<f64>,
    rmse_cycles: u64,
    sq_dir: Vec<[f64; 2]>,
    peak_dir: Vec<[f64; 2]>,
    n_dir: Vec<[u64; 2]>,
    trace: Vec<TraceRow>,
    peak: Vec<f64>,
    behaviour_abs: Vec<f64>,
    behaviour_peak: Vec<f64>,
    update_ns: u64,
    passivity: passivity::Passivity,
}

impl Unit {
    fn beat(&mut self, now: Instant) -> anyhow::Result<()> {
        self.liveness.beat(
            now,
            self.fallback.active(),
            (self.cycles, self.fallback.count),
            self.last_state,
            &self.passivity,
        )
    }

    /// `state`, this unit's slot of the group's newest states, if it is
    /// one this unit has not yet answered.
    fn new_state(&mut self, state: &DeviceState) -> Option<DeviceState> {
        if self.last_state == Some(state.seq) {
            return None;
        }
        // A latest-value topic never goes back: an older state is a new
        // driver's (a restarted one counts from 0 again). Start afresh with it.
        if self.last_state.is_some_and(|s| state.seq < s) {
            self.controller.reset();
            self.reference = None;
        }
        Some(*state)
    }

    /// Does `state` wait for the reference computed from it (lockstep, and
    /// the priming cycle 0 in real time), and has that not arrived yet?
    fn awaits_reference(&self, state: &DeviceState, lockstep: bool) -> bool {
        (lockstep || state.seq == 0)
            && state.seq.is_multiple_of(self.decimation)
            && self.reference.is_none_or(|r| r.state_seq < state.seq)
    }

    /// Computes the command for `state` (published with the group's).
    fn answer(&mut self, state: &DeviceState) {
        self.last_state = Some(state.seq);
        // Transitions are reported through the heartbeat's fallback flag and
        // counter; nothing is logged from the loop.
        let stale = self.fallback.command(self.reference.as_ref(), state);
        let mut used = match (&self.reference, stale) {
            (Some(r), false) => *r,
            _ => safe_reference(state),
        };
        // The energy the behaviour gives the person; a passive one kept so.
        let added_damping = self.passivity.step(
            state.seq,
            used.behaviour_instance,
            used.flags & BehaviourRef::FLAG_ACTIVE != 0,
            &mut used.effort,
            &state.velocity,
        );
        let t_update = monotonic_ns();
        self.controller.update(state, &used, &mut self.command);
        self.update_ns += monotonic_ns() - t_update;
        let command = &mut self.command;
        command.seq = self.cycles;
        command.state_seq = state.seq;
        command.ref_seq = used.seq;
        command.flags = if stale {
            MotorCommand::FLAG_FALLBACK
        } else {
            0
        };
        command.behaviour_energy_j = *self.passivity.energy();
        command.added_damping = added_damping;
        self.cycles += 1;
        let command = &self.command;
        // Preallocated: a full trace stops growing instead of allocating.
        if self.trace_path.is_some() && self.trace.len() < self.trace.capacity() {
            self.trace.push(TraceRow {
                seq: state.seq,
                position: state.position[0],
                velocity: state.velocity[0],
                desired: command.desired_effort[0],
                estimated: command.estimated_effort[0],
                behaviour: used.effort[0],
                effort: command.effort[0],
                interaction: state.interaction_effort[0],
            });
        }
        let in_motion = self
            .limits
            .iter()
            .enumerate()
            .all(|(i, l)| l.in_motion(state.position[i], state.velocity[i]));
        if in_motion {
            self.rmse_cycles += 1;
        }
        for i in 0..self.joints {
            let e = command.desired_effort[i] - command.estimated_effort[i];
            self.sq_all[i] += e * e;
            if in_motion {
                self.sq[i] += e * e;
                let d = usize::from(state.velocity[i] < 0.0);
                self.sq_dir[i][d] += e * e;
                self.peak_dir[i][d] = self.peak_dir[i][d].max(command.desired_effort[i].abs());
                self.n_dir[i][d] += 1;
            }
            self.peak[i] = self.peak[i].max(command.desired_effort[i].abs());
            self.behaviour_abs[i] += used.effort[i].abs();
            self.behaviour_peak[i] = self.behaviour_peak[i].max(used.effort[i].abs());
        }
    }

    fn report(
        self,
        cpu_s: f64,
        group_size: usize,
        realtime: &tonus_realtime::Realtime,
        steady: Option<tonus_realtime::Steady>,
    ) -> anyhow::Result<ControllerReport> {
        if let Some(path) = &self.trace_path {
            write_trace(path, &self.trace, self.period_s, self.trace_kind)?;
        }
        let cycles = self.cycles;
        Ok(ControllerReport {
            role: "controller".into(),
            trainer: self.id,
            pid: std::process::id(),
            cycles,
            fallback_cycles: self.fallback.cycles,
            fallbacks: self.fallback.count,
            fallback_entries: self.fallback.entries,
            rmse_nm: self.sq.iter().map(|s| rms(*s, self.rmse_cycles)).collect(),
            rmse_all_nm: self.sq_all.iter().map(|s| rms(*s, cycles)).collect(),
            rmse_cycles: self.rmse_cycles,
            rmse_positive_nm: self
                .sq_dir
                .iter()
                .zip(&self.n_dir)
                .map(|(s, n)| rms(s[0], n[0]))
                .collect(),
            rmse_negative_nm: self
                .sq_dir
                .iter()
                .zip(&self.n_dir)
                .map(|(s, n)| rms(s[1], n[1]))
                .collect(),
            peak_desired_nm: self.peak,
            peak_desired_positive_nm: self.peak_dir.iter().map(|p| p[0]).collect(),
            peak_desired_negative_nm: self.peak_dir.iter().map(|p| p[1]).collect(),
            mean_behaviour_nm: self
                .behaviour_abs
                .iter()
                .map(|s| if cycles > 0 { s / cycles as f64 } else { 0.0 })
                .collect(),
            peak_behaviour_nm: self.behaviour_peak,
            cpu_s,
            group_size,
            update_s: self.update_ns as f64 * 1e-9,
            realtime: Some(realtime.clone()),
            steady,
            passivity: self.passivity.report(),
        })
    }
}

/// Trainer `trainer`'s unit: its control law, figures and heartbeat, and
/// the node of its namespace.
fn open_unit(
    session: &Session,
    trainer: &Trainer,
    base: &str,
    opts: &ControllerOptions,
) -> anyhow::Result<(Unit, tonus_ipc::Node)> {
    let device = trainer.profile.device().clone();
    let controller: Box<dyn Controller> = trainer
        .profile
        .controller(&session.source, &trainer.controller_path())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let limits = trainer.profile.limits();
    let joints = limits.len();
    let ns = Namespace::trainer(base, &trainer.id)?;
    let node = ns.role_node("controller")?;
    let trace_path = opts
        .trace_dir
        .as_ref()
        .map(|d| d.join(format!("{}.csv", trainer.id)));
    let trace_cycles = (opts.duration_s * device.rate_hz.get()) as usize + 16;
    let unit = Unit {
        id: trainer.id.clone(),
        controller,
        joints,
        decimation: device.behaviour_decimation(),
        period_s: device.period_s(),
        liveness: Liveness {
            publisher: ns.publisher(&node, topics::HEARTBEAT_CONTROLLER)?,
            seq: 0,
            last: Instant::now(),
            realtime: Default::default(),
        },
        trace: Vec::with_capacity(if trace_path.is_some() {
            trace_cycles
        } else {
            0
        }),
        trace_path,
        trace_kind: limits
            .first()
            .map_or(tonus_device::JointKind::Revolute, |l| l.kind),
        last_state: None,
        reference: None,
        reference_ns: 0,
        command: MotorCommand::default(),
        fallback: Fallback::new(device.reference_timeout_cycles()),
        cycles: 0,
        sq: vec![0.0; joints],
        sq_all: vec![0.0; joints],
        rmse_cycles: 0,
        sq_dir: vec![[0.0; 2]; joints],
        peak_dir: vec![[0.0; 2]; joints],
        n_dir: vec![[0; 2]; joints],
        peak: vec![0.0; joints],
        behaviour_abs: vec![0.0; joints],
        behaviour_peak: vec![0.0; joints],
        update_ns: 0,
        passivity: passivity::Passivity::new(
            session.file.session.passivity,
            device.passivity_threshold_j.get(),
            core::array::from_fn(|j| match limits.get(j).map(|l| l.kind) {
                Some(tonus_device::JointKind::Prismatic) => {
                    device.passivity_max_damping_ns_per_m.get()
                }
                _ => device.passivity_max_damping_nms_per_rad.get(),
            }),
            joints,
            device.period_s(),
        ),
        limits,
    };
    Ok((unit, node))
}

/// Runs the controller of `trainers` (one execution group, each in its own
/// namespace under `base`) until a stop signal: one wake-up computes every
/// trainer with a new state, and one wakes the driver. Returns one report
/// per trainer, in order.
pub fn run(
    session: &Session,
    trainers: &[&Trainer],
    base: &str,
    opts: &ControllerOptions,
) -> anyhow::Result<Vec<ControllerReport>> {
    let Some(first) = trainers.first() else {
        anyhow::bail!("a controller needs at least one trainer");
    };
    let lockstep = opts.clock == Clock::Lockstep;
    let group_ns = Namespace::trainer(base, &first.id)?;
    let wake_driver = group_ns.notifier(topics::WAKE_DRIVER)?;
    let wake_me = group_ns.listener(topics::WAKE_CONTROLLER)?;
    let mut nodes = Vec::with_capacity(trainers.len());
    let mut units = Vec::with_capacity(trainers.len());
    for trainer in trainers {
        let (unit, node) = open_unit(session, trainer, base, opts)?;
        units.push(unit);
        nodes.push(node);
    }
    // The group's ports: one sample of states and one of references in,
    // one of commands out, per cycle.
    let n = units.len();
    let group_node = group_ns.role_node("controller")?;
    let states = group_ns.group_subscriber(&group_node, topics::STATE, n, 1)?;
    let references = group_ns.group_subscriber(&group_node, topics::REFERENCE, n, 1)?;
    let commands = group_ns.group_publisher(&group_node, topics::COMMAND, n)?;
    // The states of this wake-up and the commands out, one slot per unit
    // (preallocated); a command slot is written once its unit answered.
    let mut pending: Vec<Option<DeviceState>> = vec![None; n];
    let mut out: Vec<MotorCommand> = vec![MotorCommand::default(); n];
    let mut answered_once = 0u64;
    let take_references = |units: &mut [Unit]| {
        // One receive: the subscriber keeps the host's newest (see the
        // driver's commands).
        references.take(|h, refs| {
            for (i, (u, r)) in units.iter_mut().zip(refs).enumerate() {
                if h.has(i) && r.publish_mono_ns != u.reference_ns {
                    u.reference = Some(*r);
                    u.reference_ns = r.publish_mono_ns;
                }
            }
        })
    };

    let (realtime, rt_state) =
        tonus_realtime::enter_loop(opts.realtime, lockstep, tonus_roles::priority::CONTROLLER)
            .map_err(|d| anyhow::anyhow!("controller: {d}"))?;
    for u in units.iter_mut() {
        u.liveness.realtime = rt_state;
    }
    // Wake-ups that answered a state: the controller's cycles.
    let mut meter = tonus_realtime::Meter::default();
    let mut answered = 0u64;
    while !signals::stop_requested() {
        let now = Instant::now();
        for u in units.iter_mut() {
            u.beat(now)?;
        }
        wake_me.wait(Duration::from_millis(100));
        take_references(&mut units)?;
        let mut any = false;
        states.take(|h, slots| {
            for (i, ((u, p), s)) in units
                .iter_mut()
                .zip(pending.iter_mut())
                .zip(slots)
                .enumerate()
            {
                *p = if h.has(i) { u.new_state(s) } else { None };
                any |= p.is_some();
            }
        })?;
        if !any {
            continue;
        }
        meter.cycle(answered);
        answered += 1;
        // Deterministic where it must be: wait for the reference computed
        // from the very state (the behaviour host wakes us once per batch).
        let started = Instant::now();
        while units
            .iter()
            .zip(&pending)
            .any(|(u, p)| p.as_ref().is_some_and(|s| u.awaits_reference(s, lockstep)))
            && started.elapsed() < opts.lockstep_reference_wait
            && !signals::stop_requested()
        {
            let now = Instant::now();
            for u in units.iter_mut() {
                // Alive while waiting, not hung.
                u.beat(now)?;
            }
            wake_me.wait(Duration::from_millis(20));
            take_references(&mut units)?;
        }
        let mut answered_now = 0u64;
        for (i, ((u, p), c)) in units
            .iter_mut()
            .zip(pending.iter_mut())
            .zip(out.iter_mut())
            .enumerate()
        {
            if let Some(state) = p.take() {
                u.answer(&state);
                *c = u.command;
                answered_now |= 1 << i;
            }
        }
        answered_once |= answered_now;
        // The commands of this wake-up go out in one sample, at one time (a
        // slot not answered now holds an older command, for an older state).
        let published_ns = monotonic_ns();
        for (i, c) in out.iter_mut().enumerate() {
            if answered_now & (1 << i) != 0 {
                c.publish_mono_ns = published_ns;
            }
        }
        commands.publish(&out, answered_once)?;
        wake_driver.notify();
    }
    let steady = meter.finish(answered);
    let cpu_s = tonus_ipc::clock::process_cpu_s() / units.len() as f64;
    drop((states, references, commands, group_node));
    let reports = units
        .into_iter()
        .map(|u| u.report(cpu_s, n, &realtime, steady))
        .collect::<anyhow::Result<Vec<_>>>();
    drop(nodes);
    reports
}

/// Writes the first joint's trace: one row per cycle, each column named
/// with its unit for a joint of kind `kind` (`position_rad`,
/// `desired_torque_nm` on a revolute joint; `position_m`, `desired_force_n`
/// on a prismatic one).
fn write_trace(
    path: &std::path::Path,
    rows: &[TraceRow],
    period_s: f64,
    kind: tonus_device::JointKind,
) -> anyhow::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(f, "{}", trace_header(kind))?;
    for r in rows {
        writeln!(
            f,
            "{:.4},{:.7},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            r.seq as f64 * period_s,
            r.position,
            r.velocity,
            r.desired,
            r.estimated,
            r.behaviour,
            r.effort,
            r.interaction
        )?;
    }
    Ok(())
}

/// The trace's first line: its columns, each with its unit.
fn trace_header(kind: tonus_device::JointKind) -> String {
    let u = kind.units();
    let (p, v, e, w) = (
        u.position_suffix,
        u.velocity_suffix,
        u.effort_suffix,
        u.effort_word,
    );
    format!(
        "time_s,position_{p},velocity_{v},desired_{w}_{e},estimated_{w}_{e},behaviour_{w}_{e},effort_{e},interaction_{w}_{e}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trace_names_each_column_with_its_joints_unit() {
        assert_eq!(
            trace_header(tonus_device::JointKind::Revolute),
            "time_s,position_rad,velocity_rad_s,desired_torque_nm,estimated_torque_nm,behaviour_torque_nm,effort_nm,interaction_torque_nm"
        );
        assert_eq!(
            trace_header(tonus_device::JointKind::Prismatic),
            "time_s,position_m,velocity_m_s,desired_force_n,estimated_force_n,behaviour_force_n,effort_n,interaction_force_n"
        );
    }

    #[test]
    fn staleness_counts_states_since_the_reference() {
        let state = DeviceState {
            seq: 100,
            ..DeviceState::default()
        };
        let fresh = BehaviourRef {
            state_seq: 90,
            ..BehaviourRef::default()
        };
        assert!(!is_stale(Some(&fresh), &state, 20));
        assert!(is_stale(Some(&fresh), &state, 5));
        assert!(is_stale(None, &state, 20));
        let safe = safe_reference(&state);
        assert_eq!(safe.flags, BehaviourRef::FLAG_SAFE);
        assert!(safe.effort.iter().all(|&t| t == 0.0));
    }

    fn at(seq: u64) -> DeviceState {
        DeviceState {
            seq,
            ..DeviceState::default()
        }
    }

    fn from(state_seq: u64) -> BehaviourRef {
        BehaviourRef {
            state_seq,
            ..BehaviourRef::default()
        }
    }

    #[test]
    fn the_fallback_starts_on_a_stale_reference_and_ends_on_a_fresh_one() {
        let mut f = Fallback::new(20);
        // No reference yet: the safe behaviour, from the first state.
        assert!(f.command(None, &at(0)));
        assert!(f.command(None, &at(1)));
        // A fresh one: the behaviour is back; the fall-back lasted 2 commands.
        assert!(!f.command(Some(&from(2)), &at(2)));
        // 20 states old is still fresh; 21 is stale: a second fall-back,
        // from the reference of state 2.
        assert!(!f.command(Some(&from(2)), &at(22)));
        assert!(f.command(Some(&from(2)), &at(23)));
        assert!(f.active());
        assert_eq!((f.count, f.cycles), (2, 3));
        let e = &f.entries;
        assert_eq!(e.len(), 2);
        assert_eq!(
            (e[0].cycle, e[0].reference_state_seq, e[0].cycles),
            (0, None, Some(2))
        );
        // Still falling back: its length is not known yet.
        assert_eq!(
            (e[1].cycle, e[1].reference_state_seq, e[1].cycles),
            (23, Some(2), None)
        );
    }

    #[test]
    fn the_record_stops_at_its_capacity_and_the_count_goes_on() {
        let mut f = Fallback::new(0);
        for k in 0..(MAX_FALLBACK_ENTRIES as u64 + 10) {
            // Alternately stale (no reference) and fresh.
            let r = from(2 * k + 1);
            f.command(None, &at(2 * k));
            f.command(Some(&r), &at(2 * k + 1));
        }
        assert_eq!(f.count, MAX_FALLBACK_ENTRIES as u64 + 10);
        assert_eq!(f.entries.len(), MAX_FALLBACK_ENTRIES);
        assert_eq!(f.entries.capacity(), MAX_FALLBACK_ENTRIES, "never grew");
    }
}
