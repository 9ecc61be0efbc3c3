//! CLOCK_MONOTONIC time and an absolute periodic sleep.
//!
//! iceoryx2's WaitSet interval rounds 1 ms up and ticks about 900 times a
//! second; an absolute `clock_nanosleep` holds the period without drift.
//!
//! ```
//! use tonus_ipc::clock::{monotonic_ns, Periodic};
//! let mut tick = Periodic::start(1_000_000); // 1 kHz
//! let before = monotonic_ns();
//! let late_ns = tick.wait_next();
//! assert!(monotonic_ns() >= before);
//! assert!(late_ns < 1_000_000_000);
//! ```

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// Clock `id` in nanoseconds.
#[inline]
fn clock_ns(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clocks asked for
    // (monotonic, this thread's CPU clock) always exist on Linux.
    unsafe { libc::clock_gettime(id, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (returns at once if it has passed).
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        // EINTR: a signal arrived; an absolute deadline makes the retry exact.
        if rc != libc::EINTR {
            return;
        }
        if crate::signals::stop_requested() {
            return;
        }
    }
}

/// The most periods a tick catches up after a stall before it skips ahead.
pub const MAX_CATCH_UP: u64 = 1000;

/// A periodic tick on absolute deadlines.
pub struct Periodic {
    period_ns: u64,
    next_ns: u64,
}

impl Periodic {
    /// Starts a tick of `period_ns`; the first deadline is one period from now.
    pub fn start(period_ns: u64) -> Self {
        Self {
            period_ns,
            next_ns: monotonic_ns() + period_ns,
        }
    }

    /// The deadline of the next tick.
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_ns
    }

    /// The period.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Sleeps until the next deadline and advances it by one period.
    /// Returns how late the wake-up was, in ns. After a stall the following
    /// deadlines are already past and return at once, so the tick catches up
    /// and holds the rate on average; only when more than `MAX_CATCH_UP`
    /// periods were lost does the schedule skip ahead.
    pub fn wait_next(&mut self) -> u64 {
        sleep_until(self.next_ns);
        let now = monotonic_ns();
        let late = now.saturating_sub(self.next_ns);
        self.next_ns += self.period_ns;
        if now >= self.next_ns + MAX_CATCH_UP * self.period_ns {
            let behind = (now - self.next_ns) / self.period_ns + 1;
            self.next_ns += behind * self.period_ns;
        }
        late
    }
}

/// Lateness of a bare periodic tick on this machine: what the OS and any
/// hypervisor give before tonus does anything. For benchmarks, not loops.
#[derive(Debug, Clone, Copy)]
pub struct TimerJitter {
    /// Ticks measured.
    pub ticks: u64,
    /// Ticks that woke more than half a period late.
    pub late_ticks: u64,
    /// Median lateness, µs.
    pub p50_us: f64,
    /// 99th percentile lateness, µs.
    pub p99_us: f64,
    /// Largest lateness, µs.
    pub max_us: f64,
}

/// Runs a bare [`Periodic`] for `ticks` periods and measures its lateness.
pub fn measure_timer(period_ns: u64, ticks: u64) -> TimerJitter {
    let mut tick = Periodic::start(period_ns);
    let mut late: Vec<u64> = Vec::with_capacity(ticks as usize);
    for _ in 0..ticks {
        late.push(tick.wait_next());
    }
    late.sort_unstable();
    let q = |f: f64| tonus_stats::quantile(&late, f).unwrap_or(0) as f64 / 1000.0;
    TimerJitter {
        ticks,
        late_ticks: late.iter().filter(|&&l| l > period_ns / 2).count() as u64,
        p50_us: q(0.5),
        p99_us: q(0.99),
        max_us: late.last().copied().unwrap_or(0) as f64 / 1000.0,
    }
}

/// CPU time this process has used (user + system), s. For reports, not loops.
pub fn process_cpu_s() -> f64 {
    rusage_cpu_s(libc::RUSAGE_SELF)
}

/// CPU time of this process's reaped children (user + system), s.
pub fn children_cpu_s() -> f64 {
    rusage_cpu_s(libc::RUSAGE_CHILDREN)
}

/// User + system time of `who` (`RUSAGE_SELF`, `_CHILDREN`, `_THREAD`), s.
fn rusage_cpu_s(who: libc::c_int) -> f64 {
    // SAFETY: getrusage writes into a zeroed struct we own.
    let mut u: libc::rusage = unsafe { core::mem::zeroed() };
    unsafe { libc::getrusage(who, &mut u) };
    cpu_s(&u)
}

/// The calling thread's CPU clock, ns (`CLOCK_THREAD_CPUTIME_ID`): what the
/// floors measure their driver thread with, and what a test spins on to use
/// a known amount of CPU however often it is preempted.
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

pub(crate) fn cpu_s(u: &libc::rusage) -> f64 {
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// Runs the calling thread (a process just forked: the process) on `cpu`
/// only. One system call, async-signal-safe: a child may call it between
/// fork and exec.
pub fn pin_to_cpu(cpu: usize) {
    // SAFETY: a zeroed set we own, one CPU in it, for the caller.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// After a stall the tick catches up: the deadlines missed come due at
    /// once, each later than the last by one period less, so the loop runs
    /// them back to back and the average rate holds. Lower bounds only: a
    /// loaded machine can only make each wake-up later.
    #[test]
    fn after_a_stall_the_missed_ticks_come_due_at_once() {
        let period = 1_000_000;
        let mut tick = Periodic::start(period);
        let first = tick.next_deadline_ns();
        sleep_until(first + 20 * period);
        let late: Vec<u64> = (0..20).map(|_| tick.wait_next()).collect();
        for (i, l) in late.iter().enumerate() {
            assert!(*l >= (20 - i as u64) * period, "tick {i}: {l} ns late");
        }
        // The schedule kept its phase: the deadlines are whole periods apart.
        assert_eq!(tick.next_deadline_ns(), first + 20 * period);
    }

    /// More than MAX_CATCH_UP periods behind, the schedule skips ahead
    /// instead of running a thousand ticks back to back.
    #[test]
    fn beyond_the_catch_up_limit_the_schedule_skips_ahead() {
        let period = 10_000; // 10 µs: the limit is 10 ms behind
        let mut tick = Periodic::start(period);
        let first = tick.next_deadline_ns();
        sleep_until(first + 2 * MAX_CATCH_UP * period);
        let before = monotonic_ns();
        let late = tick.wait_next();
        assert!(late >= 2 * MAX_CATCH_UP * period - period, "{late}");
        assert!(
            tick.next_deadline_ns() > before,
            "still {} periods behind",
            (before - tick.next_deadline_ns()) / period
        );
    }
}
