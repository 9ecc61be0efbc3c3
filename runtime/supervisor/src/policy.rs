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

use std::time::Duration;

/// The first restart's delay.
pub const FIRST_BACKOFF: Duration = Duration::from_millis(100);
/// The longest delay between restarts.
pub const MAX_BACKOFF: Duration = Duration::from_secs(2);
/// A death this soon after a restart is a crash loop.
pub const CRASH_LOOP: Duration = Duration::from_secs(5);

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
}
