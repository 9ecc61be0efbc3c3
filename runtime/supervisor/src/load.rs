//! What a group's processes cost and whether they get the CPU, from the
//! kernel's own accounting (`/proc/PID/task/TID/schedstat`: the time each
//! thread ran and the time it waited, runnable, for a CPU).
//!
//! Two uses:
//! - A role whose heartbeat stopped but that stayed runnable, waiting for a
//!   CPU, and ran little of that quiet time, was starved (its group or the
//!   host is overloaded), not hung: killing it would change nothing but the
//!   trainers' behaviour. A stopped or blocked process waits for no CPU, a
//!   spinning one runs: both are still hung.
//! - A group is overloaded when its driver misses deadlines in a sustained
//!   way ([`Overload`]); the incident gives the numbers: deadlines missed,
//!   the CPU its three processes used per cycle, against its period.

use std::time::Duration;

/// A process's threads' CPU time and run-queue wait, summed, ns, and
/// whether one of them is runnable (running or waiting for a CPU).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sched {
    /// Time on a CPU.
    pub run_ns: u64,
    /// Time runnable, waiting for a CPU (a real-time thread the kernel's
    /// throttling holds back waits uncounted).
    pub wait_ns: u64,
    /// A thread is runnable now.
    pub runnable: bool,
}

impl Sched {
    /// What happened between `earlier` and `self` (a thread that ended
    /// meanwhile takes its times with it: never below zero).
    pub fn since(self, earlier: Sched) -> Sched {
        Sched {
            run_ns: self.run_ns.saturating_sub(earlier.run_ns),
            wait_ns: self.wait_ns.saturating_sub(earlier.wait_ns),
            runnable: self.runnable,
        }
    }
}

/// One `schedstat` line: `run_ns wait_ns timeslices`.
pub fn parse_schedstat(line: &str) -> Option<Sched> {
    let mut fields = line.split_ascii_whitespace();
    let run_ns = fields.next()?.parse().ok()?;
    let wait_ns = fields.next()?.parse().ok()?;
    Some(Sched {
        run_ns,
        wait_ns,
        runnable: false,
    })
}

/// The state letter of a `/proc/PID/task/TID/stat` line (after the
/// command's closing parenthesis: a command may hold one).
pub fn state_of_stat(line: &str) -> Option<char> {
    line.rsplit_once(')')?.1.trim_start().chars().next()
}

/// The summed times of every thread of `pid`; `None` when the process is
/// gone or the kernel keeps no such accounting.
pub fn sched_of(pid: u32) -> Option<Sched> {
    if pid == 0 {
        return None;
    }
    let mut sum = Sched::default();
    let mut any = false;
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .ok()?
        .flatten()
    {
        let Ok(text) = std::fs::read_to_string(task.path().join("schedstat")) else {
            continue;
        };
        if let Some(s) = parse_schedstat(&text) {
            sum.run_ns += s.run_ns;
            sum.wait_ns += s.wait_ns;
            any = true;
        }
        sum.runnable |= std::fs::read_to_string(task.path().join("stat"))
            .ok()
            .and_then(|l| state_of_stat(&l))
            == Some('R');
    }
    any.then_some(sum)
}

/// Was a role that stayed quiet for `quiet` starved of the CPU? It ran at
/// most a quarter of that time, and waited, runnable, at least half of it
/// or is runnable now (held back by higher priorities and the kernel's
/// real-time throttling, which counts no wait). A stopped or sleeping
/// process is neither; a spinning one runs.
pub fn starved(during: Sched, quiet: Duration) -> bool {
    let quiet_ns = quiet.as_nanos() as u64;
    quiet_ns > 0
        && during.run_ns <= quiet_ns / 4
        && (during.wait_ns >= quiet_ns / 2 || during.runnable)
}

/// How long a window of a group's load is.
pub const WINDOW: Duration = Duration::from_secs(1);
/// A window with more than this share of its cycles missed is overloaded.
pub const MISSED_SHARE: f64 = 0.01;
/// A group whose processes use more than this share of its period per
/// cycle keeps no margin for a stall of the machine.
pub const CPU_SHARE: f64 = 0.7;
/// Clean windows in a row that end an overload.
pub const CLEAN_WINDOWS: u32 = 3;

/// A group's load over one window: from its driver's heartbeats and its
/// processes' CPU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Group-cycles the driver ran.
    pub cycles: u64,
    /// Of them, missed deadlines (the most any member missed).
    pub missed: u64,
    /// CPU its three processes used, ns.
    pub cpu_ns: u64,
    /// Its period, ns.
    pub period_ns: u64,
    /// The window's length.
    pub length: Duration,
}

impl Window {
    /// CPU per group-cycle, µs.
    pub fn cpu_us_per_cycle(&self) -> f64 {
        if self.cycles == 0 {
            return 0.0;
        }
        self.cpu_ns as f64 / self.cycles as f64 / 1000.0
    }

    /// That CPU as a share of the period.
    pub fn cpu_share(&self) -> f64 {
        self.cpu_us_per_cycle() * 1000.0 / self.period_ns.max(1) as f64
    }

    /// The cycles the clock asked for in the window.
    pub fn due_cycles(&self) -> u64 {
        (self.length.as_nanos() / u128::from(self.period_ns.max(1))) as u64
    }

    /// Too heavy for its period: its processes used more than
    /// [`CPU_SHARE`] of it per cycle, and it missed deadlines (more than
    /// [`MISSED_SHARE`] of the cycles due) or ran fewer cycles than the
    /// clock asked by that share. Deadlines missed at a light load are a
    /// stall of the machine, which the driver's off intervals tell.
    pub fn overloaded(&self) -> bool {
        let due = self.due_cycles().max(1) as f64;
        let behind = self.missed as f64 > MISSED_SHARE * due
            || (self.cycles as f64) < (1.0 - MISSED_SHARE) * due;
        behind && self.cpu_share() > CPU_SHARE
    }

    /// The numbers, in a sentence.
    pub fn describe(&self) -> String {
        format!(
            "{} of {} cycles in the last {:.1} s missed their deadline ({} cycles run); its processes used {:.0} us of CPU per cycle, {:.0} % of its {:.0} us period",
            self.missed,
            self.due_cycles(),
            self.length.as_secs_f64(),
            self.cycles,
            self.cpu_us_per_cycle(),
            100.0 * self.cpu_share(),
            self.period_ns as f64 / 1000.0
        )
    }
}

/// What a group's windows say, told once per episode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Told {
    /// Nothing to tell.
    #[default]
    Nothing,
    /// The group is overloaded (since told).
    Overloaded {
        /// Clean windows since.
        clean: u32,
    },
}

/// What to tell about the next window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tell {
    /// Nothing.
    Nothing,
    /// An overload began.
    Overloaded,
    /// The group uses more of its period than leaves a margin, without
    /// missing deadlines yet (told once in a session).
    NoMargin,
    /// An overload ended.
    Recovered,
}

/// The next step of a group's overload episodes: `margin_told` says the
/// group's lack of margin was already told.
pub fn judge(told: &mut Told, w: &Window, margin_told: bool) -> Tell {
    match (*told, w.overloaded()) {
        (Told::Nothing, true) => {
            *told = Told::Overloaded { clean: 0 };
            Tell::Overloaded
        }
        (Told::Nothing, false) if !margin_told && w.cpu_share() > CPU_SHARE => Tell::NoMargin,
        (Told::Nothing, false) => Tell::Nothing,
        (Told::Overloaded { .. }, true) => {
            *told = Told::Overloaded { clean: 0 };
            Tell::Nothing
        }
        (Told::Overloaded { clean }, false) if clean + 1 >= CLEAN_WINDOWS => {
            *told = Told::Nothing;
            Tell::Recovered
        }
        (Told::Overloaded { clean }, false) => {
            *told = Told::Overloaded { clean: clean + 1 };
            Tell::Nothing
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn a_schedstat_line_is_read_and_a_bad_one_refused() {
        assert_eq!(
            parse_schedstat("1065504 20 1\n"),
            Some(Sched {
                run_ns: 1_065_504,
                wait_ns: 20,
                runnable: false,
            })
        );
        assert_eq!(state_of_stat("812 (tonus) R 1 812 812 0"), Some('R'));
        assert_eq!(state_of_stat("812 (a (b) c) S 1 812"), Some('S'));
        assert_eq!(state_of_stat("812 tonus"), None);
        assert_eq!(parse_schedstat("12"), None);
        assert_eq!(parse_schedstat("a b c"), None);
    }

    /// This process has threads, a CPU time and an accounting the kernel
    /// keeps; a pid that is no process has none.
    #[test]
    fn the_kernel_accounts_for_this_process() {
        // This thread's own CPU clock, which the kernel's run time sums.
        let cpu_ns = tonus_ipc::clock::thread_cpu_ns;
        let me = sched_of(std::process::id()).expect("/proc/self/task/*/schedstat");
        let start = cpu_ns();
        while cpu_ns() - start < 20_000_000 {
            std::hint::black_box(0u64);
        }
        let later = sched_of(std::process::id()).expect("again");
        assert!(later.since(me).run_ns >= 20_000_000, "{me:?} {later:?}");
        assert!(later.runnable, "this thread runs as it reads");
        assert_eq!(sched_of(0), None);
        assert_eq!(sched_of(u32::MAX), None);
    }

    #[test]
    fn starved_is_waiting_for_a_cpu_not_running_and_not_sleeping() {
        let quiet = ms(500);
        let at = |run: u64, wait: u64| Sched {
            run_ns: run * 1_000_000,
            wait_ns: wait * 1_000_000,
            runnable: false,
        };
        assert!(starved(at(10, 480), quiet), "waited, barely run");
        let throttled = Sched {
            runnable: true,
            ..at(50, 100)
        };
        assert!(starved(throttled, quiet), "runnable now, barely run");
        let spinning = Sched {
            runnable: true,
            ..at(480, 0)
        };
        assert!(!starved(spinning, quiet), "runnable and running: hung");
        assert!(!starved(at(490, 5), quiet), "spinning: hung");
        assert!(!starved(at(0, 0), quiet), "stopped or blocked: hung");
        assert!(!starved(at(200, 300), quiet), "ran 40 %: hung");
        assert!(!starved(at(0, 0), Duration::ZERO));
    }

    fn window(cycles: u64, missed: u64, cpu_us_per_cycle: u64) -> Window {
        Window {
            cycles,
            missed,
            cpu_ns: cycles * cpu_us_per_cycle * 1000,
            period_ns: 1_000_000,
            length: Duration::from_secs(1),
        }
    }

    #[test]
    fn a_window_is_overloaded_when_it_misses_or_falls_behind_at_a_heavy_load() {
        assert!(!window(1000, 10, 800).overloaded(), "1 % exactly");
        assert!(window(1000, 11, 800).overloaded());
        assert!(
            window(980, 0, 800).overloaded(),
            "2 % of its cycles not run"
        );
        // A stall of the machine: 18 missed at 11 % of the period (the demo
        // in a loaded run).
        assert!(!window(1000, 18, 108).overloaded());
        assert!(!window(980, 0, 300).overloaded());
        let w = window(500, 200, 1800);
        assert_eq!(w.cpu_us_per_cycle(), 1800.0);
        assert!((w.cpu_share() - 1.8).abs() < 1e-12);
        assert_eq!(
            w.describe(),
            "200 of 1000 cycles in the last 1.0 s missed their deadline (500 cycles run); its processes used 1800 us of CPU per cycle, 180 % of its 1000 us period"
        );
    }

    #[test]
    fn an_overload_is_told_once_and_its_end_after_three_clean_windows() {
        let mut told = Told::default();
        let bad = window(900, 100, 1100);
        let good = window(1000, 0, 300);
        let tight = window(1000, 0, 800);
        assert_eq!(judge(&mut told, &good, false), Tell::Nothing);
        assert_eq!(judge(&mut told, &tight, false), Tell::NoMargin);
        assert_eq!(judge(&mut told, &tight, true), Tell::Nothing);
        assert_eq!(judge(&mut told, &bad, true), Tell::Overloaded);
        assert_eq!(judge(&mut told, &bad, true), Tell::Nothing);
        assert_eq!(judge(&mut told, &good, true), Tell::Nothing);
        assert_eq!(judge(&mut told, &bad, true), Tell::Nothing, "not over yet");
        assert_eq!(judge(&mut told, &good, true), Tell::Nothing);
        assert_eq!(judge(&mut told, &good, true), Tell::Nothing);
        assert_eq!(judge(&mut told, &good, true), Tell::Recovered);
        assert_eq!(judge(&mut told, &bad, true), Tell::Overloaded);
    }
}
