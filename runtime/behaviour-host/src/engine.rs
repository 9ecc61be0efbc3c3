//! The loop-thread side of the behaviour host: steps the active behaviour,
//! runs a candidate in shadow, cross-fades, and turns any misbehaviour into a
//! fault of that behaviour. Allocation-free in `step`; instances come and go
//! through the control thread.

use tonus_ipc::clock::monotonic_ns;
use tonus_plugin::{Input, MAX_JOINTS, Output};
use tonus_plugin_host::Instance;

/// Something that steps like a plugin instance.
pub trait Stepper: Send {
    /// One step; 0 is success.
    fn step(&mut self, input: &Input, output: &mut Output) -> i32;
}

impl Stepper for Instance {
    fn step(&mut self, input: &Input, output: &mut Output) -> i32 {
        Instance::step(self, input, output)
    }
}

/// A behaviour instance the engine owns.
pub struct Slot {
    /// Unique per instance on this host.
    pub id: u64,
    /// The instance.
    pub stepper: Box<dyn Stepper>,
    /// As a candidate: the cycle at which its shadow steps begin (0: at once).
    pub start_cycle: u64,
    /// The behaviour may give the person energy (its plugin says active).
    pub active: bool,
    started_at_s: Option<f64>,
    overruns: u32,
}

/// Consecutive steps over budget that make a fault. One long step can be the
/// machine's doing (a preempted thread, a stalled virtual CPU); a behaviour
/// that is too slow is slow every step.
pub const OVERRUNS_FOR_FAULT: u32 = 3;

/// The calling thread's scheduling so far, from one `getrusage`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Usage {
    /// Involuntary context switches: the kernel took the CPU away (a step
    /// that ran long through one ran long through no fault of its own).
    pub preempted: i64,
    /// Voluntary ones: the thread blocked (slept, waited on a lock).
    pub blocked: i64,
    /// Time on the CPU, user and system, ns.
    pub cpu_ns: u64,
}

impl Usage {
    /// The calling thread's, now (all zero if the kernel refuses).
    pub fn now() -> Self {
        // SAFETY: getrusage fills the struct we own; RUSAGE_THREAD is the caller.
        let ru = unsafe {
            let mut ru: libc::rusage = core::mem::zeroed();
            if libc::getrusage(libc::RUSAGE_THREAD, &mut ru) != 0 {
                return Self::default();
            }
            ru
        };
        let ns = |t: libc::timeval| {
            t.tv_sec.max(0) as u64 * 1_000_000_000 + t.tv_usec.max(0) as u64 * 1_000
        };
        Self {
            preempted: ru.ru_nivcsw,
            blocked: ru.ru_nvcsw,
            cpu_ns: ns(ru.ru_utime) + ns(ru.ru_stime),
        }
    }

    /// What happened between `before` and `self`.
    pub fn since(self, before: Usage) -> Usage {
        Usage {
            preempted: self.preempted - before.preempted,
            blocked: self.blocked - before.blocked,
            cpu_ns: self.cpu_ns.saturating_sub(before.cpu_ns),
        }
    }
}

std::thread_local! {
    /// The thread's usage when the loop last woke.
    static WOKE: core::cell::Cell<Option<Usage>> = const { core::cell::Cell::new(None) };
    /// Its involuntary switches when the loop last woke or last judged a
    /// long step.
    static PREEMPTED: core::cell::Cell<Option<i64>> = const { core::cell::Cell::new(None) };
}

/// Notes the calling thread's usage: the loop calls this once per wake-up,
/// so that a step is judged by one system call only when it went over its
/// budget (a switch anywhere since the note excuses it; without a note,
/// nothing does), and a stall by one more only when there was one.
pub fn note_wake() {
    let now = Usage::now();
    WOKE.with(|w| w.set(Some(now)));
    PREEMPTED.with(|p| p.set(Some(now.preempted)));
}

/// The calling thread's usage since it last woke (see [`note_wake`]).
pub fn usage_since_wake() -> Usage {
    let now = Usage::now();
    WOKE.with(|w| w.get())
        .map_or(Usage::default(), |before| now.since(before))
}

/// Did the calling thread keep the CPU since the last note? Notes again.
fn kept_cpu_since_note() -> bool {
    PREEMPTED.with(|p| {
        let now = Usage::now().preempted;
        let kept = p.get().is_none_or(|before| before == now);
        p.set(Some(now));
        kept
    })
}

/// A stall of the loop: `gap_ns` from one step to the next, `step_ns` of it
/// in the steps after it woke, with `usage` of the thread in them. Held
/// (the machine's doing) when the loop waited most of the gap, or when the
/// steps were long but the thread neither ran nor blocked for most of them
/// (preempted, or its virtual CPU stopped: a stalled vCPU is not a context
/// switch the guest sees); slow (the behaviour's doing) when its steps ran
/// or slept the time away.
pub fn held(gap_ns: u64, step_ns: u64, usage: Usage) -> bool {
    step_ns * 2 < gap_ns || (usage.cpu_ns * 2 < step_ns && usage.blocked == 0)
}

impl Slot {
    /// Wraps an instance.
    pub fn new(id: u64, stepper: Box<dyn Stepper>) -> Self {
        Self {
            id,
            stepper,
            start_cycle: 0,
            active: false,
            started_at_s: None,
            overruns: 0,
        }
    }
}

/// Why a behaviour was dropped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// The plugin returned this code (1: a Rust panic).
    Code(i32),
    /// A torque was NaN or infinite.
    NonFinite,
    /// The step took this long, over its budget.
    OverBudget {
        /// Duration of the step, ns.
        ns: u64,
    },
}

impl Fault {
    /// A fixed description (no formatting in the loop).
    pub fn describe(&self) -> &'static str {
        match self {
            Fault::Code(1) => "panicked inside step",
            Fault::Code(_) => "returned an error from step",
            Fault::NonFinite => "produced a non-finite torque",
            Fault::OverBudget { .. } => "took longer than its step budget",
        }
    }
}

/// What the engine reports to the control thread.
pub enum Event {
    /// A candidate took over at `cycle`.
    TookOver {
        /// Its id.
        id: u64,
        /// State seq.
        cycle: u64,
        /// The state seq of its first step (in shadow): the loop had it
        /// from the cycle before.
        first_cycle: u64,
        /// Largest per-cycle change of the output during the cross-fade, N·m.
        max_effort_step: f64,
        /// What the window implies for it, N·m.
        effort_step_bound: f64,
    },
    /// A candidate failed in shadow or during the fade; the previous stays.
    Rejected {
        /// Its id.
        id: u64,
        /// Why.
        fault: Fault,
        /// State seq.
        cycle: u64,
    },
    /// The active behaviour failed; the safe behaviour (zero torque) runs.
    Faulted {
        /// Its id.
        id: u64,
        /// Why.
        fault: Fault,
        /// State seq.
        cycle: u64,
    },
    /// An instance to destroy off the loop's thread.
    Retire(Slot),
    /// A candidate offered while another swap was in progress.
    Busy(Slot),
    /// The loop (not the engine) went more than two steps' time between
    /// two steps.
    Stalled {
        /// The state it stepped when it ran again.
        cycle: u64,
        /// From the end of the step before to the end of this one, ns.
        gap_ns: u64,
        /// Of which the steps after it woke (every trainer of the group), ns.
        step_ns: u64,
        /// The loop thread's usage in those steps.
        usage: Usage,
    },
}

/// How swaps run.
#[derive(Debug, Clone, Copy)]
pub struct EngineConfig {
    /// Steps a candidate runs in shadow before the fade.
    pub shadow_steps: u32,
    /// Steps of the cross-fade.
    pub fade_steps: u32,
    /// Longest a step may take.
    pub budget_ns: u64,
    /// Largest torque per joint leaving the host (the device's effort limit).
    pub torque_limit: [f64; MAX_JOINTS],
}

struct Candidate {
    slot: Slot,
    /// The cycle of its first step (in shadow).
    first_cycle: Option<u64>,
    shadow_left: u32,
    fade_done: u32,
    max_step: f64,
    bound: f64,
    prev_old: [f64; MAX_JOINTS],
    prev_new: [f64; MAX_JOINTS],
}

/// The behaviour host's loop state.
pub struct Engine {
    cfg: EngineConfig,
    active: Option<Slot>,
    candidate: Option<Candidate>,
    last: [f64; MAX_JOINTS],
    scratch: Output,
    impedance: Impedance,
}

/// Output flag: the built-in safe behaviour produced this step.
pub const SAFE: u32 = 1;
/// Output flag: a cross-fade produced this step.
pub const CROSSFADE: u32 = 2;
/// Output flag: an active behaviour (one that may give energy) is in it.
pub const ACTIVE: u32 = 4;

fn run(
    slot: &mut Slot,
    input: &Input,
    time_s: f64,
    budget_ns: u64,
    out: &mut Output,
) -> Result<(), Fault> {
    let t0 = *slot.started_at_s.get_or_insert(time_s);
    let mut local = *input;
    local.time_s = time_s - t0;
    *out = Output::default();
    let start = monotonic_ns();
    let code = slot.stepper.step(&local, out);
    let took = monotonic_ns().saturating_sub(start);
    if code != 0 {
        return Err(Fault::Code(code));
    }
    if out.torque[..input.joint_count()]
        .iter()
        .any(|t| !t.is_finite())
    {
        return Err(Fault::NonFinite);
    }
    let kept_cpu = took <= budget_ns || kept_cpu_since_note();
    if over_budget(&mut slot.overruns, took, budget_ns, kept_cpu) {
        return Err(Fault::OverBudget { ns: took });
    }
    Ok(())
}

/// The budget rule, on one step that took `took_ns`: over budget counts
/// against the behaviour only if its thread kept the CPU (a plugin that
/// sleeps or computes too long does; a preempted one did not), and
/// [`OVERRUNS_FOR_FAULT`] such steps in a row are a fault (`true`); a step
/// within budget starts the count again; a preempted long step neither
/// counts nor resets it.
fn over_budget(overruns: &mut u32, took_ns: u64, budget_ns: u64, kept_cpu: bool) -> bool {
    if took_ns <= budget_ns {
        *overruns = 0;
    } else if kept_cpu {
        *overruns += 1;
    }
    *overruns >= OVERRUNS_FOR_FAULT
}

impl Engine {
    /// An engine running the safe behaviour until `offer`ed another.
    pub fn new(cfg: EngineConfig) -> Self {
        Self {
            cfg,
            active: None,
            candidate: None,
            last: [0.0; MAX_JOINTS],
            scratch: Output::default(),
            impedance: Impedance::default(),
        }
    }

    /// Installs `slot` as the active behaviour at once (before the loop starts).
    pub fn install(&mut self, slot: Slot) -> Option<Slot> {
        self.active.replace(slot)
    }

    /// The safe behaviour from the next step on (as after a fault of the
    /// active one): a replay of a recorded fault. Gives the active back.
    pub fn clear(&mut self) -> Option<Slot> {
        self.active.take()
    }

    /// Id of the active behaviour (None: the safe one).
    pub fn active_id(&self) -> Option<u64> {
        self.active.as_ref().map(|s| s.id)
    }

    /// Is a swap in progress?
    pub fn swapping(&self) -> bool {
        self.candidate.is_some()
    }

    /// Starts a swap to `slot`; gives it back if one is already in progress.
    pub fn offer(&mut self, slot: Slot) -> Result<(), Slot> {
        if self.candidate.is_some() {
            return Err(slot);
        }
        self.candidate = Some(Candidate {
            slot,
            first_cycle: None,
            shadow_left: self.cfg.shadow_steps,
            fade_done: 0,
            max_step: 0.0,
            bound: 0.0,
            prev_old: [0.0; MAX_JOINTS],
            prev_new: [0.0; MAX_JOINTS],
        });
        Ok(())
    }

    /// One behaviour step at device time `time_s` for state `cycle`: writes the
    /// torque per joint into `torque` and returns the output flags.
    pub fn step(
        &mut self,
        input: &Input,
        time_s: f64,
        cycle: u64,
        torque: &mut [f64; MAX_JOINTS],
        emit: &mut dyn FnMut(Event),
    ) -> u32 {
        let n = input.joint_count();
        let budget = self.cfg.budget_ns;
        let mut old = [0.0; MAX_JOINTS];
        let mut old_impedance = Impedance::default();
        let mut flags = 0;
        if let Some(slot) = self.active.as_mut() {
            match run(slot, input, time_s, budget, &mut self.scratch) {
                Ok(()) => {
                    old = self.scratch.torque;
                    old_impedance = Impedance::of(&self.scratch);
                }
                Err(fault) => {
                    let id = slot.id;
                    emit(Event::Faulted { id, fault, cycle });
                    if let Some(s) = self.active.take() {
                        emit(Event::Retire(s));
                    }
                }
            }
        }
        match &self.active {
            None => flags |= SAFE,
            Some(a) if a.active => flags |= ACTIVE,
            Some(_) => {}
        }
        let mut out = old;
        self.impedance = old_impedance;
        // A candidate asked for a later cycle waits, unstepped, until then.
        if let Some(c) = self
            .candidate
            .as_mut()
            .filter(|c| cycle >= c.slot.start_cycle)
        {
            match run(&mut c.slot, input, time_s, budget, &mut self.scratch) {
                Err(fault) => {
                    let id = c.slot.id;
                    emit(Event::Rejected { id, fault, cycle });
                    if let Some(c) = self.candidate.take() {
                        emit(Event::Retire(c.slot));
                    }
                }
                Ok(()) => {
                    c.first_cycle.get_or_insert(cycle);
                    let new = self.scratch.torque;
                    let new_impedance = Impedance::of(&self.scratch);
                    if c.shadow_left > 0 {
                        c.shadow_left -= 1;
                    } else {
                        flags |= CROSSFADE;
                        if c.slot.active {
                            flags |= ACTIVE;
                        }
                        c.fade_done += 1;
                        let steps = self.cfg.fade_steps.max(1);
                        let w = c.fade_done as f64 / steps as f64;
                        self.impedance = old_impedance.blend(&new_impedance, w);
                        for i in 0..n {
                            out[i] = (1.0 - w) * old[i] + w * new[i];
                            // The window's bound: each side's own change plus
                            // one step of the weight across their gap.
                            let own = (old[i] - c.prev_old[i])
                                .abs()
                                .max((new[i] - c.prev_new[i]).abs());
                            let bound = own + (new[i] - old[i]).abs() / steps as f64;
                            c.bound = c.bound.max(bound);
                            c.max_step = c.max_step.max((out[i] - self.last[i]).abs());
                        }
                    }
                    c.prev_old = old;
                    c.prev_new = new;
                    if c.fade_done >= self.cfg.fade_steps.max(1) {
                        if let Some(c) = self.candidate.take() {
                            emit(Event::TookOver {
                                id: c.slot.id,
                                cycle,
                                first_cycle: c.first_cycle.unwrap_or(cycle),
                                max_effort_step: c.max_step,
                                effort_step_bound: c.bound,
                            });
                            if let Some(previous) = self.active.replace(c.slot) {
                                emit(Event::Retire(previous));
                            }
                        }
                        flags &= !SAFE;
                    }
                }
            }
        }
        for i in 0..MAX_JOINTS {
            let limit = self.cfg.torque_limit[i];
            torque[i] = if i < n {
                out[i].clamp(-limit, limit)
            } else {
                0.0
            };
        }
        self.last = *torque;
        flags
    }

    /// The impedance the behaviour reported with the last step's torque.
    pub fn impedance(&self) -> &Impedance {
        &self.impedance
    }
}

/// A behaviour's optional impedance, per joint.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Impedance {
    /// Stiffness, N·m/rad (N/m).
    pub stiffness: [f64; MAX_JOINTS],
    /// Damping, N·m·s/rad (N·s/m).
    pub damping: [f64; MAX_JOINTS],
    /// Bit i: joint i's values are valid.
    pub mask: u32,
}

impl Impedance {
    fn of(o: &Output) -> Self {
        let mut i = Self {
            stiffness: o.stiffness,
            damping: o.damping,
            mask: o.impedance_mask,
        };
        for j in 0..MAX_JOINTS {
            if i.mask & (1 << j) == 0 || !i.stiffness[j].is_finite() || !i.damping[j].is_finite() {
                i.mask &= !(1 << j);
                i.stiffness[j] = 0.0;
                i.damping[j] = 0.0;
            }
        }
        i
    }

    /// (1 − w) self + w other; a joint is valid if either side is.
    fn blend(&self, other: &Self, w: f64) -> Self {
        let mut out = Self {
            mask: self.mask | other.mask,
            ..Self::default()
        };
        for j in 0..MAX_JOINTS {
            out.stiffness[j] = (1.0 - w) * self.stiffness[j] + w * other.stiffness[j];
            out.damping[j] = (1.0 - w) * self.damping[j] + w * other.damping[j];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Held or slow, each way a loop's stall can come about (ms).
    #[test]
    fn a_stall_is_held_when_the_thread_waited_or_lost_its_cpu_and_slow_when_it_stepped() {
        let ms = |x: f64| (x * 1e6) as u64;
        let usage = |cpu: f64, blocked: i64| Usage {
            preempted: 0,
            blocked,
            cpu_ns: ms(cpu),
        };
        // Waited 30 ms for a state, stepped 0.1 ms.
        assert!(held(ms(30.0), ms(0.1), usage(0.1, 0)));
        // Stopped 25 ms in the middle of a step, off the CPU, never blocked
        // (a stalled vCPU, or preempted).
        assert!(held(ms(30.0), ms(25.0), usage(0.2, 0)));
        // A step that computed 15 ms.
        assert!(!held(ms(16.0), ms(15.0), usage(14.9, 0)));
        // A step that slept 15 ms.
        assert!(!held(ms(16.0), ms(15.0), usage(0.1, 1)));
        // The edges: half the gap stepping, half the step on the CPU.
        assert!(!held(ms(20.0), ms(10.0), usage(5.0, 0)));
        assert!(held(ms(20.0), ms(10.0), usage(4.9, 0)));
    }

    /// The thread's own usage: CPU time while it spins (against the
    /// kernel's thread CPU clock, however often a busy machine preempts
    /// it), a block while it sleeps.
    #[test]
    fn usage_counts_the_threads_cpu_and_blocks() {
        let thread_cpu_ns = tonus_ipc::clock::thread_cpu_ns;
        note_wake();
        let start = thread_cpu_ns();
        while thread_cpu_ns() - start < 20_000_000 {
            std::hint::black_box(0);
        }
        let spun = usage_since_wake();
        assert!(spun.cpu_ns >= 19_000_000, "{spun:?}");
        note_wake();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let slept = usage_since_wake();
        assert!(slept.blocked >= 1 && slept.cpu_ns < 10_000_000, "{slept:?}");
    }

    struct Constant(f64);
    impl Stepper for Constant {
        fn step(&mut self, input: &Input, output: &mut Output) -> i32 {
            for i in 0..input.joint_count() {
                output.torque[i] = self.0;
            }
            0
        }
    }

    struct Failing(Fault, u32);
    impl Stepper for Failing {
        fn step(&mut self, _: &Input, output: &mut Output) -> i32 {
            if self.1 > 0 {
                self.1 -= 1;
                return 0;
            }
            match self.0 {
                Fault::Code(c) => c,
                Fault::NonFinite => {
                    output.torque[0] = f64::NAN;
                    0
                }
                Fault::OverBudget { .. } => {
                    std::thread::sleep(std::time::Duration::from_millis(2));
                    0
                }
            }
        }
    }

    fn engine(fade: u32) -> Engine {
        Engine::new(EngineConfig {
            shadow_steps: 5,
            fade_steps: fade,
            budget_ns: 1_000_000,
            torque_limit: [10.0; MAX_JOINTS],
        })
    }

    fn input() -> Input {
        Input {
            joints: 1,
            dt_s: 1e-3,
            ..Input::default()
        }
    }

    #[test]
    fn shadow_then_linear_fade_then_takeover() {
        let mut e = engine(50);
        e.install(Slot::new(1, Box::new(Constant(1.0))));
        assert!(e.offer(Slot::new(2, Box::new(Constant(3.0)))).is_ok());
        let mut events = Vec::new();
        let mut torque = [0.0; MAX_JOINTS];
        let mut trace = Vec::new();
        for k in 0..60u64 {
            let flags = e.step(&input(), k as f64 * 1e-3, k, &mut torque, &mut |ev| {
                events.push(ev)
            });
            trace.push((torque[0], flags));
        }
        // Five shadow steps at the old torque, then 50 steps from 1 to 3 N·m.
        for (k, (t, _)) in trace.iter().enumerate().take(5) {
            assert_eq!(*t, 1.0, "shadow step {k}");
        }
        for j in 1..=50 {
            let expected = 1.0 + 2.0 * j as f64 / 50.0;
            assert!((trace[4 + j].0 - expected).abs() < 1e-12, "fade step {j}");
            assert!(trace[4 + j].1 & CROSSFADE != 0);
        }
        assert_eq!(trace[59].0, 3.0);
        let took: Vec<_> = events
            .iter()
            .filter_map(|ev| match ev {
                Event::TookOver {
                    id,
                    cycle,
                    max_effort_step,
                    effort_step_bound,
                    ..
                } => Some((*id, *cycle, *max_effort_step, *effort_step_bound)),
                _ => None,
            })
            .collect();
        assert_eq!(took.len(), 1);
        let (id, cycle, max_step, bound) = took[0];
        assert_eq!((id, cycle), (2, 54));
        // The step is (3 - 1) / 50 per cycle, exactly the window's bound.
        assert!((max_step - 0.04).abs() < 1e-12 && (bound - 0.04).abs() < 1e-12);
        assert!(
            events
                .iter()
                .any(|ev| matches!(ev, Event::Retire(s) if s.id == 1))
        );
        assert_eq!(e.active_id(), Some(2));
    }

    #[test]
    fn a_candidate_asked_for_a_later_cycle_waits_for_it() {
        let mut e = engine(10);
        e.install(Slot::new(1, Box::new(Constant(1.0))));
        let mut later = Slot::new(2, Box::new(Constant(3.0)));
        later.start_cycle = 100;
        assert!(e.offer(later).is_ok());
        let mut torque = [0.0; MAX_JOINTS];
        let mut took = None;
        for k in 0..200u64 {
            let flags = e.step(&input(), k as f64 * 1e-3, k, &mut torque, &mut |ev| {
                if let Event::TookOver { cycle, .. } = ev {
                    took = Some(cycle);
                }
            });
            if k < 105 {
                // Waiting, then five shadow steps: the old torque, no fade.
                assert_eq!((torque[0], flags & CROSSFADE), (1.0, 0), "cycle {k}");
            }
        }
        // Shadow at 100..=104, ten fade steps at 105..=114.
        assert_eq!(took, Some(114));
        assert_eq!(torque[0], 3.0);
        // Meanwhile it is a swap in progress: another is turned away.
        let mut e = engine(10);
        let mut later = Slot::new(3, Box::new(Constant(2.0)));
        later.start_cycle = 1_000;
        assert!(e.offer(later).is_ok());
        assert!(e.offer(Slot::new(4, Box::new(Constant(2.0)))).is_err());
    }

    #[test]
    fn a_failing_candidate_leaves_the_previous_behaviour() {
        for fault in [
            Fault::Code(1),
            Fault::NonFinite,
            Fault::OverBudget { ns: 0 },
        ] {
            let mut e = engine(10);
            e.install(Slot::new(1, Box::new(Constant(2.0))));
            assert!(e.offer(Slot::new(2, Box::new(Failing(fault, 8)))).is_ok());
            let mut events = Vec::new();
            let mut torque = [0.0; MAX_JOINTS];
            for k in 0..30u64 {
                e.step(&input(), k as f64 * 1e-3, k, &mut torque, &mut |ev| {
                    events.push(ev)
                });
            }
            assert_eq!(torque[0], 2.0, "{fault:?}");
            assert_eq!(e.active_id(), Some(1));
            assert!(
                events
                    .iter()
                    .any(|ev| matches!(ev, Event::Rejected { id: 2, .. })),
                "{fault:?}"
            );
        }
    }

    #[test]
    fn a_failing_active_behaviour_gives_way_to_the_safe_one() {
        let mut e = engine(10);
        e.install(Slot::new(1, Box::new(Failing(Fault::Code(1), 3))));
        let mut events = Vec::new();
        let mut torque = [5.0; MAX_JOINTS];
        let mut flags = 0;
        for k in 0..6u64 {
            flags = e.step(&input(), k as f64 * 1e-3, k, &mut torque, &mut |ev| {
                events.push(ev)
            });
        }
        assert_eq!(torque[0], 0.0);
        assert!(flags & SAFE != 0);
        assert!(events.iter().any(|ev| matches!(
            ev,
            Event::Faulted {
                id: 1,
                fault: Fault::Code(1),
                cycle: 3
            }
        )));
        assert_eq!(e.active_id(), None);
    }

    #[test]
    fn outputs_are_clamped_to_the_device_limit() {
        let mut e = engine(10);
        e.install(Slot::new(1, Box::new(Constant(-50.0))));
        let mut torque = [0.0; MAX_JOINTS];
        e.step(&input(), 0.0, 0, &mut torque, &mut |_| {});
        assert_eq!(torque[0], -10.0);
        assert_eq!(torque[1], 0.0, "unused joints stay at zero");
    }

    #[test]
    fn three_long_steps_in_a_row_are_a_fault_and_a_good_one_forgives() {
        let (budget, long, short) = (300_000, 400_000, 100_000);
        let mut n = 0;
        assert!(!over_budget(&mut n, long, budget, true));
        assert!(!over_budget(&mut n, long, budget, true));
        assert!(
            over_budget(&mut n, long, budget, true),
            "the third in a row"
        );
        // Two long, one within budget, two long: never three in a row.
        let mut n = 0;
        for (took, fault) in [
            (long, false),
            (long, false),
            (short, false),
            (long, false),
            (long, false),
        ] {
            assert_eq!(over_budget(&mut n, took, budget, true), fault, "{took}");
        }
        // A step exactly at its budget is within it.
        assert!(!over_budget(&mut n, budget, budget, true));
        assert_eq!(n, 0);
    }

    #[test]
    fn a_preempted_long_step_neither_counts_nor_forgives() {
        let (budget, long) = (300_000, 5_000_000);
        let mut n = 0;
        assert!(!over_budget(&mut n, long, budget, true));
        assert!(!over_budget(&mut n, long, budget, true));
        // The kernel took the CPU: not the plugin's, and not a good step either.
        assert!(!over_budget(&mut n, long, budget, false));
        assert!(!over_budget(&mut n, long, budget, false));
        assert_eq!(n, 2);
        assert!(over_budget(&mut n, long, budget, true));
    }

    #[test]
    fn only_one_swap_at_a_time() {
        let mut e = engine(10);
        assert!(e.offer(Slot::new(2, Box::new(Constant(1.0)))).is_ok());
        assert!(e.offer(Slot::new(3, Box::new(Constant(1.0)))).is_err());
    }
}
