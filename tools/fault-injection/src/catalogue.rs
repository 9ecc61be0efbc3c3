//! The one catalogue of faults tonus is tested against: each kind, its
//! name, the bound the victim must meet, its unit, and what "safe" means.
//! `tonus bench faults` and `tests/faults.rs` run [`SCENARIOS`] one at a
//! time; `tonus bench soak --chaos` injects [`CHAOS`] at random into a long
//! session. Both read bounds from here.

/// A fault of the victim trainer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// SIGKILL of the behaviour host.
    HostKill,
    /// SIGSTOP of the behaviour host (hung).
    HostStop,
    /// SIGKILL of the controller.
    ControllerKill,
    /// SIGSTOP of the controller.
    ControllerStop,
    /// The controller stopped for 40 ms, then continued.
    ControllerStall,
    /// SIGKILL of the driver (restarted on request).
    DriverKill,
    /// SIGSTOP of the driver (hung: killed).
    DriverStop,
    /// SIGKILL of the supervisor: every role must go, output off.
    SupervisorKill,
    /// SIGSTOP of the supervisor: the loops must not notice.
    SupervisorStop,
    /// A plugin that panics inside step.
    PluginPanic,
    /// A plugin whose step returns NaN.
    PluginNan,
    /// A plugin that segfaults inside step.
    PluginSegfault,
    /// A plugin that never returns from step, spinning on the CPU.
    PluginHang,
    /// A plugin that never returns from step, asleep.
    PluginSleeps,
    /// Commands of ten times the effort limit.
    HugeCommand,
    /// An e-stop during a spasticity catch.
    EStopDuringCatch,
    /// An e-stop, then its release.
    EStopAndRelease,
}

/// What `tonus bench faults` runs, one session each, in this order.
pub const SCENARIOS: [Fault; 12] = [
    Fault::HostKill,
    Fault::HostStop,
    Fault::ControllerKill,
    Fault::ControllerStop,
    Fault::DriverKill,
    Fault::DriverStop,
    Fault::SupervisorKill,
    Fault::SupervisorStop,
    Fault::PluginSegfault,
    Fault::PluginHang,
    Fault::HugeCommand,
    Fault::EStopDuringCatch,
];

/// What `tonus bench soak --chaos` injects, one at a time, in a long
/// session that must recover from each (so no fault that ends it).
pub const CHAOS: [Fault; 11] = [
    Fault::PluginPanic,
    Fault::PluginNan,
    Fault::PluginSegfault,
    Fault::PluginSleeps,
    Fault::HostKill,
    Fault::HostStop,
    Fault::ControllerKill,
    Fault::ControllerStop,
    Fault::HugeCommand,
    Fault::EStopAndRelease,
    Fault::ControllerStall,
];

/// The bound a fault's victim must meet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    /// The longest time to safe, in `unit`s.
    pub limit: f64,
    /// `cycles` (the loop's own count), `ms`, or `fall-backs`.
    pub unit: &'static str,
    /// What safe means for this fault.
    pub safe: &'static str,
}

/// The controller's reference timeout is 20 cycles; twice that allows for
/// states a preempted controller skipped.
const FALLBACK_CYCLES: f64 = 40.0;
/// The driver's command timeout is 5 cycles: it trips in the 6th.
const WATCHDOG_CYCLES: f64 = 6.0;

impl Fault {
    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Fault::HostKill => "behaviour-host SIGKILL",
            Fault::HostStop => "behaviour-host SIGSTOP",
            Fault::ControllerKill => "controller SIGKILL",
            Fault::ControllerStop => "controller SIGSTOP",
            Fault::ControllerStall => "controller stalled 40 ms",
            Fault::DriverKill => "driver SIGKILL",
            Fault::DriverStop => "driver SIGSTOP",
            Fault::SupervisorKill => "supervisor SIGKILL",
            Fault::SupervisorStop => "supervisor SIGSTOP",
            Fault::PluginPanic => "plugin panic",
            Fault::PluginNan => "plugin NaN",
            Fault::PluginSegfault => "plugin segfault in step",
            Fault::PluginHang => "plugin spins, never returns",
            Fault::PluginSleeps => "plugin sleeps, never returns",
            Fault::HugeCommand => "command 10x the effort limit",
            Fault::EStopDuringCatch => "e-stop during a catch",
            Fault::EStopAndRelease => "e-stop and release",
        }
    }

    /// Its name on the command line (`tonus bench faults --only`).
    pub fn slug(self) -> &'static str {
        match self {
            Fault::HostKill => "host-kill",
            Fault::HostStop => "host-stop",
            Fault::ControllerKill => "controller-kill",
            Fault::ControllerStop => "controller-stop",
            Fault::ControllerStall => "controller-stall",
            Fault::DriverKill => "driver-kill",
            Fault::DriverStop => "driver-stop",
            Fault::SupervisorKill => "supervisor-kill",
            Fault::SupervisorStop => "supervisor-stop",
            Fault::PluginPanic => "plugin-panic",
            Fault::PluginNan => "plugin-nan",
            Fault::PluginSegfault => "plugin-segfault",
            Fault::PluginHang => "plugin-hang",
            Fault::PluginSleeps => "plugin-sleeps",
            Fault::HugeCommand => "huge-command",
            Fault::EStopDuringCatch => "estop-during-catch",
            Fault::EStopAndRelease => "estop-and-release",
        }
    }

    /// The scenario named `slug` (see [`Fault::slug`]).
    pub fn scenario(slug: &str) -> Option<Fault> {
        SCENARIOS.into_iter().find(|f| f.slug() == slug)
    }

    /// The bound the victim must meet.
    pub fn bound(self) -> Bound {
        let (limit, unit, safe) = match self {
            // Caught inside the host: the safe behaviour from the failing
            // step on, so the controller never falls back (but for one that
            // ended when a held host ran again).
            Fault::PluginPanic | Fault::PluginNan => (
                0.0,
                "fall-backs",
                "the host runs the safe behaviour from the failing step",
            ),
            // From the last fresh reference to the first command on the
            // safe behaviour, as the controller counts them.
            Fault::HostKill
            | Fault::HostStop
            | Fault::PluginSegfault
            | Fault::PluginHang
            | Fault::PluginSleeps => (
                FALLBACK_CYCLES,
                "cycles",
                "controller on the safe behaviour",
            ),
            // From the last fresh command to the watchdog's trip, as the
            // driver counts them.
            Fault::ControllerKill | Fault::ControllerStop => {
                (WATCHDOG_CYCLES, "cycles", "driver output off (watchdog)")
            }
            Fault::ControllerStall => (
                WATCHDOG_CYCLES,
                "cycles",
                "driver output off, then back with the same controller: resumed by the driver, or re-enabled once its resume budget is spent",
            ),
            Fault::DriverKill => (
                50.0,
                "ms",
                "the supervisor noticed (its own clock); the new driver started from zero effort",
            ),
            // A hung driver is killed when its heartbeat is 500 ms late.
            Fault::DriverStop => (1000.0, "ms", "hung driver killed"),
            // The roles get SIGTERM as their parent dies; a driver's loop sees
            // it within a cycle or two. Their exit (closing every port) is
            // not the safety: it is bounded apart, 3 s, no orphan left.
            Fault::SupervisorKill => (
                100.0,
                "ms",
                "every driver's output off (its last heartbeat, on its own clock); then every role gone",
            ),
            // The victim's longest pause between states while it is stopped.
            Fault::SupervisorStop => (
                crate::BYSTANDER_GAP_MS,
                "ms",
                "nothing to do: the loops run on",
            ),
            // States whose applied effort exceeded the limit after a 10x command.
            Fault::HugeCommand => (
                0.0,
                "cycles",
                "clamped at the limit in the cycle it is applied",
            ),
            // Cycles begun after the request before the one that latched.
            Fault::EStopDuringCatch | Fault::EStopAndRelease => (
                0.0,
                "cycles",
                "output off in the first cycle after the request",
            ),
        };
        Bound { limit, unit, safe }
    }

    /// The mode of the fault-injection plugin (`faulty`) that makes it.
    pub fn plugin_mode(self) -> Option<&'static str> {
        match self {
            Fault::PluginPanic => Some("panic"),
            Fault::PluginNan => Some("nan"),
            Fault::PluginSegfault => Some("segfault"),
            Fault::PluginHang => Some("spin"),
            Fault::PluginSleeps => Some("hang"),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fault_has_its_own_name_and_slug_and_a_bound_in_a_unit() {
        let all = [SCENARIOS.as_slice(), CHAOS.as_slice()].concat();
        for f in &all {
            let b = f.bound();
            assert!(["cycles", "ms", "fall-backs"].contains(&b.unit), "{f:?}");
            assert!(b.limit >= 0.0 && !b.safe.is_empty(), "{f:?}");
            let same_name = all.iter().filter(|g| g.name() == f.name()).count();
            let same_slug = all.iter().filter(|g| g.slug() == f.slug()).count();
            assert_eq!(same_name, same_slug, "{f:?}");
        }
        assert_eq!(Fault::scenario("driver-kill"), Some(Fault::DriverKill));
        // The soak's kinds that are no scenario of their own.
        assert_eq!(Fault::scenario("plugin-nan"), None);
        assert_eq!(Fault::ControllerKill.bound().limit, 6.0);
        assert_eq!(Fault::HostStop.bound().limit, 40.0);
    }
}
