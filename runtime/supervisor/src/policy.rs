//! The supervisor's restart policy, without processes or clocks: how long a
//! role waits before its restart, when it has earned a fresh start, whether
//! it is crashing in a loop, and which trainers' behaviours a restarted
//! behaviour host re-applies.
//!
//! - A role that fails waits [`FIRST_BACKOFF`], then twice as long at each
//!   failure that follows, up to [`MAX_BACKOFF`]: a storm of crashes costs
//!   the machine a process start every 2 s at most.
//! - A role that has lived `5 × `[`CRASH_LOOP`] since its last start has
//!   earned [`FIRST_BACKOFF`] again.
//! - A behaviour host that dies within [`CRASH_LOOP`] of a restart is in a
//!   crash loop: its trainers get the safe behaviour, not what they ran.
//!   In a group, the trainer whose plugin took the host down (its exit code
//!   says which) gets the safe behaviour at once, the others what they ran.
//! - A role is hung when its heartbeat has not advanced for [`HUNG_AFTER`],
//!   or, never heard since its start, for [`STARTUP_GRACE`]. A role that
//!   said its loop has ended (its output off, closing its ports) is hung
//!   only once its [`stop_grace`] has passed: closing a group's ports takes
//!   tens of ms per trainer, more than [`HUNG_AFTER`] for a group of 16.
//! - A role asked to stop is killed once its [`stop_grace`] has passed.
//! - A driver whose command watchdog latched its output off (a stalled
//!   controller, not an e-stop) is re-enabled once the latch has lasted
//!   [`REENABLE_AFTER`] and the controller is answering again (its
//!   heartbeat advanced within [`CONTROLLER_ANSWERING`]); a restarted
//!   controller re-enables its driver as soon as it says it is ready. An
//!   over-speed latch waits for a person unless the profile's
//!   `reenable_after_overspeed` opts in to the same rule.

use std::time::Duration;
use tonus_roles::Role;

/// The first restart's delay.
pub const FIRST_BACKOFF: Duration = Duration::from_millis(100);
/// The longest delay between restarts.
pub const MAX_BACKOFF: Duration = Duration::from_secs(2);
/// A death this soon after a restart is a crash loop.
pub const CRASH_LOOP: Duration = Duration::from_secs(5);
/// A role whose heartbeat stops this long is hung.
pub const HUNG_AFTER: Duration = Duration::from_millis(500);
/// How long a role may take from its start to its first heartbeat.
pub const STARTUP_GRACE: Duration = Duration::from_secs(10);
/// How long a command-watchdog latch lasts before a re-enable.
pub const REENABLE_AFTER: Duration = Duration::from_millis(300);
/// A controller whose heartbeat advanced this recently is answering.
pub const CONTROLLER_ANSWERING: Duration = Duration::from_millis(200);

/// One role's backoff.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    next: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            next: FIRST_BACKOFF,
        }
    }
}

impl Backoff {
    /// The role failed: how long to wait before its restart (and the next
    /// failure waits twice as long, up to [`MAX_BACKOFF`]).
    pub fn failed(&mut self) -> Duration {
        let wait = self.next;
        self.next = (self.next * 2).min(MAX_BACKOFF);
        wait
    }

    /// The role has been running for `alive` since its last start: long
    /// enough, and the next failure waits [`FIRST_BACKOFF`] again.
    pub fn running_for(&mut self, alive: Duration) {
        if alive > CRASH_LOOP * 5 {
            self.next = FIRST_BACKOFF;
        }
    }
}

/// Is a role that died after `alive` in a crash loop? (Only a restarted
/// role can be: `restarted_before`.)
pub fn crash_loop(restarted_before: bool, alive: Duration) -> bool {
    restarted_before && alive < CRASH_LOOP
}

/// Which trainers of a behaviour host's group (by index) get the safe
/// behaviour at its restart, rather than what they ran: the one `blamed`
/// (its plugin took the host down), or, in a crash loop with no one to
/// blame, every one.
pub fn safe_at_restart(members: usize, blamed: Option<usize>, crash_loop: bool) -> Vec<bool> {
    (0..members)
        .map(|n| blamed == Some(n) || (crash_loop && blamed.is_none()))
        .collect()
}

/// How long a stopping role (or one that said its loop ended) may take to
/// write what it must and close its ports before it is killed: a controller
/// writing a long trace needs seconds (its output is already off, the
/// driver stopped first); a behaviour host's report waits for its control
/// thread, which runs at nice 10 and, beside a compile, can take seconds to
/// be scheduled (loaded runs lost a group host's reports, killed after
/// 800 ms); the others only their report. Each trainer of a group adds its
/// ports' closing: 30 to 50 ms each in a debug build on this machine (a
/// driver of 16 took 570 to 730 ms to drop its nodes, and was killed as
/// hung at 500 ms), allowed [`STOP_GRACE_PER_TRAINER`].
pub fn stop_grace(role: Role, tracing: bool, trainers: usize) -> Duration {
    let base = match role {
        Role::Controller if tracing => TRACE_WRITE_GRACE,
        Role::BehaviourHost => HOST_STOP_GRACE,
        _ => STOP_GRACE,
    };
    base + STOP_GRACE_PER_TRAINER * trainers as u32
}

/// A stopping driver's or controller's grace (beside its trainers').
pub const STOP_GRACE: Duration = Duration::from_millis(800);
/// A stopping controller's that writes traces.
pub const TRACE_WRITE_GRACE: Duration = Duration::from_secs(60);
/// A stopping behaviour host's.
pub const HOST_STOP_GRACE: Duration = Duration::from_secs(5);
/// What each trainer of a group adds to its roles' grace.
pub const STOP_GRACE_PER_TRAINER: Duration = Duration::from_millis(150);

/// Is a role hung? `heard`: its heartbeat advanced since its start;
/// `quiet`: since it last advanced; `alive`: since its start; `ended`: the
/// trainers of a role that said its loop has ended.
pub fn hung(heard: bool, quiet: Duration, alive: Duration, ended: Option<(Role, usize)>) -> bool {
    if let Some((role, trainers)) = ended {
        quiet > stop_grace(role, false, trainers)
    } else if heard {
        quiet > HUNG_AFTER
    } else {
        alive > STARTUP_GRACE
    }
}

/// Is a driver that its command watchdog latched (not an e-stop) to be
/// re-enabled? `latched_for`: how long the latch has lasted;
/// `controller_quiet`: since the controller's heartbeat last advanced
/// (`None`: no controller running); `restart_pending`: the controller is
/// being restarted, whose readiness re-enables the driver instead.
pub fn reenable_after_watchdog(
    latched_for: Duration,
    controller_quiet: Option<Duration>,
    restart_pending: bool,
) -> bool {
    !restart_pending
        && latched_for > REENABLE_AFTER
        && controller_quiet.is_some_and(|q| q < CONTROLLER_ANSWERING)
}

/// Does a restarted controller re-enable its driver now? `running`: the pid
/// the supervisor started (0: none); `heartbeat_pid` and `ready`: what its
/// last heartbeat said. A heartbeat of the controller before it (its pid)
/// does not count.
pub fn reenable_after_restart(running: u32, heartbeat_pid: u32, ready: bool) -> bool {
    running != 0 && heartbeat_pid == running && ready
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restart_storm_backs_off_to_two_seconds_and_stays_there() {
        let mut b = Backoff::default();
        let waits: Vec<u128> = (0..8).map(|_| b.failed().as_millis()).collect();
        assert_eq!(waits, [100, 200, 400, 800, 1600, 2000, 2000, 2000]);
    }

    #[test]
    fn a_role_that_lived_long_enough_starts_again_from_the_first_backoff() {
        let mut b = Backoff::default();
        for _ in 0..4 {
            b.failed();
        }
        // 25 s is not "well past" the crash-loop window: still backed off.
        b.running_for(Duration::from_secs(25));
        assert_eq!(b.failed(), Duration::from_millis(1600));
        b.running_for(Duration::from_millis(25_001));
        assert_eq!(b.failed(), FIRST_BACKOFF);
        assert_eq!(b.failed(), Duration::from_millis(200));
    }

    #[test]
    fn only_a_restarted_role_that_dies_soon_is_in_a_crash_loop() {
        assert!(!crash_loop(false, Duration::from_millis(10)));
        assert!(crash_loop(true, Duration::from_millis(4_999)));
        assert!(!crash_loop(true, CRASH_LOOP));
    }

    #[test]
    fn the_blamed_trainer_or_in_a_crash_loop_everyone_gets_the_safe_behaviour() {
        assert_eq!(safe_at_restart(3, None, false), [false, false, false]);
        assert_eq!(safe_at_restart(3, Some(1), false), [false, true, false]);
        // Blame is precise even in a loop: the others keep what they ran.
        assert_eq!(safe_at_restart(3, Some(2), true), [false, false, true]);
        assert_eq!(safe_at_restart(3, None, true), [true, true, true]);
    }

    #[test]
    fn a_role_is_hung_after_half_a_second_of_silence_or_ten_unheard_seconds() {
        let ms = Duration::from_millis;
        assert!(!hung(true, ms(500), ms(60_000), None));
        assert!(hung(true, ms(501), ms(600), None));
        // Never heard: its start may take its time, up to the grace.
        assert!(!hung(false, ms(9_000), ms(9_000), None));
        assert!(hung(false, ms(10_001), ms(10_001), None));
    }

    #[test]
    fn a_role_whose_loop_ended_has_its_groups_grace_to_exit() {
        let ms = Duration::from_millis;
        let driver_of = |n| Some((Role::Driver, n));
        // A driver of 16 closing its ports: 800 + 16 x 150 ms.
        assert!(!hung(true, ms(3_200), ms(9_000), driver_of(16)));
        assert!(hung(true, ms(3_201), ms(9_000), driver_of(16)));
        assert!(hung(true, ms(951), ms(9_000), driver_of(1)));
        assert_eq!(stop_grace(Role::BehaviourHost, false, 4), ms(5_600));
        assert_eq!(stop_grace(Role::Controller, true, 1), ms(60_150));
    }

    #[test]
    fn a_watchdog_latch_is_re_enabled_only_with_the_controller_answering_after_300_ms() {
        let ms = Duration::from_millis;
        assert!(reenable_after_watchdog(ms(301), Some(ms(10)), false));
        // Too soon, the controller silent or gone, or its restart pending.
        assert!(!reenable_after_watchdog(ms(300), Some(ms(10)), false));
        assert!(!reenable_after_watchdog(ms(301), Some(ms(200)), false));
        assert!(!reenable_after_watchdog(ms(301), None, false));
        assert!(!reenable_after_watchdog(ms(301), Some(ms(10)), true));
    }

    #[test]
    fn a_restarted_controller_re_enables_when_it_says_ready_under_its_own_pid() {
        assert!(reenable_after_restart(42, 42, true));
        assert!(!reenable_after_restart(42, 42, false));
        // The heartbeat of the controller it replaced, or none running.
        assert!(!reenable_after_restart(42, 41, true));
        assert!(!reenable_after_restart(0, 0, true));
    }
}
