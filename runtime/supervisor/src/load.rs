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

/// One thread's times and state (`/proc/PID/task/TID`).
fn sched_of_task(task: &std::path::Path) -> Option<Sched> {
    let text = std::fs::read_to_string(task.join("schedstat")).ok()?;
    let mut s = parse_schedstat(&text)?;
    s.runnable = std::fs::read_to_string(task.join("stat"))
        .ok()
        .and_then(|l| state_of_stat(&l))
        == Some('R');
    Some(s)
}

/// The summed times of every thread of `pid` (what the process costs);
/// `None` when the process is gone or the kernel keeps no such accounting.
pub fn sched_of(pid: u32) -> Option<Sched> {
    if pid == 0 {
        return None;
    }
    let mut sum: Option<Sched> = None;
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .ok()?
        .flatten()
    {
        if let Some(s) = sched_of_task(&task.path()) {
            let acc = sum.get_or_insert_with(Sched::default);
            acc.run_ns += s.run_ns;
            acc.wait_ns += s.wait_ns;
            acc.runnable |= s.runnable;
        }
    }
    sum
}

/// The times of the thread of `pid` that runs its loop and beats: every
/// role's main thread. Whether a quiet role is starved is its loop's
/// question alone: a behaviour host's control thread, at normal priority
/// and free to run on another CPU, used 100 ms in 2 s while the loop
/// waited for its pinned CPU, and the sum read as a spinning role.
pub fn loop_sched_of(pid: u32) -> Option<Sched> {
    if pid == 0 {
        return None;
    }
    sched_of_task(std::path::Path::new(&format!("/proc/{pid}/task/{pid}")))
}

/// The most CPU a heard role may have used since its last heartbeat and
/// still be starved, not hung. Every role beats ten times a second by its
/// own clock, so one given the CPU beats after at most 100 ms and a cycle;
/// one that ran longer without beating is spinning, however slowly the
/// machine runs it (a budget in proportion to the quiet time never binds a
/// spinning role that gets an eighth of a CPU).
pub const RUN_WITHOUT_BEAT: Duration = Duration::from_millis(150);
/// The same for a role that does not beat: not yet heard since its start,
/// which opens its group's ports first (16 trainers' took half a second of
/// CPU on a loaded machine), or whose loop is over, closing them: at most a
/// quarter of the time, and this.
pub const RUN_BEFORE_FIRST_BEAT: Duration = Duration::from_secs(5);

/// Was a role whose loop stayed quiet for `quiet` starved of the CPU?
/// `beating`: it beats (heard, its loop not over), and `quiet` is since its
/// last heartbeat; else since its start, or since its loop ended or it was
/// asked to stop (closing a group's ports is work too). Its loop's thread
/// ran little of that time (see [`RUN_WITHOUT_BEAT`],
/// [`RUN_BEFORE_FIRST_BEAT`]), and waited, runnable, at least half of it
/// or is runnable now (the kernel adds a wait to the count only when the
/// thread gets a CPU, so a thread still queued shows none; and the
/// real-time throttling holds one back uncounted). A stopped or sleeping
/// thread is neither; a spinning one runs.
pub fn starved(during: Sched, quiet: Duration, beating: bool) -> bool {
    let quiet_ns = quiet.as_nanos() as u64;
    let budget_ns = if beating {
        RUN_WITHOUT_BEAT.as_nanos() as u64
    } else {
        (quiet_ns / 4).min(RUN_BEFORE_FIRST_BEAT.as_nanos() as u64)
    };
    quiet_ns > 0
        && during.run_ns <= budget_ns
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

    /// How many trainers a group of this host would keep inside
    /// [`CPU_SHARE`] of the period, at this window's CPU per trainer-cycle
    /// (a group of `trainers`): about, since the group's own wake-ups are
    /// in that figure, and a smaller group pays them from fewer trainers.
    pub fn fitting_group_size(&self, trainers: usize) -> usize {
        let per_trainer_us = self.per_trainer_us(trainers);
        if per_trainer_us <= 0.0 {
            return trainers;
        }
        // All of it per trainer: no part of the group's own.
        crate::fit::Cost {
            fixed_us: 0.0,
            per_trainer_us,
        }
        .fitting_size(self.period_us(), usize::MAX)
    }

    /// CPU per cycle of each of a group's `trainers`, µs.
    fn per_trainer_us(&self, trainers: usize) -> f64 {
        self.cpu_us_per_cycle() / trainers.max(1) as f64
    }

    /// The period, µs.
    fn period_us(&self) -> f64 {
        self.period_ns as f64 / 1000.0
    }

    /// What to do about a group of `trainers` this heavy, with the
    /// numbers: the group size that would fit, or that a trainer alone
    /// does not.
    pub fn advice(&self, trainers: usize) -> String {
        let (per_trainer_us, period_us) = (self.per_trainer_us(trainers), self.period_us());
        match self.fitting_group_size(trainers) {
            0 => format!(
                "a trainer alone needs {per_trainer_us:.0} us of its {period_us:.0} us period here: run it on a faster host or at a lower rate"
            ),
            fit if fit < trainers => format!(
                "at {per_trainer_us:.2} us per trainer-cycle (its share of the group's wake-ups included), about {fit} trainers fit a group here (group_size = {fit}; fewer where the wake-ups are most of it), or run fewer on this host"
            ),
            _ => "run fewer trainers per group (group_size) or on this host".to_string(),
        }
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
            self.period_us()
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

    /// A group of 64 that used 877 us of its 1000 us period per cycle:
    /// 13.7 us per trainer-cycle, of which 700 us hold 51.
    #[test]
    fn a_heavy_group_is_told_the_group_size_that_would_fit() {
        let w = |cpu_us: u64| Window {
            cycles: 1000,
            missed: 0,
            cpu_ns: cpu_us * 1000 * 1000,
            period_ns: 1_000_000,
            length: Duration::from_secs(1),
        };
        assert_eq!(w(877).fitting_group_size(64), 51);
        assert!(
            w(877)
                .advice(64)
                .starts_with("at 13.70 us per trainer-cycle (its share of the group's wake-ups included), about 51 trainers fit a group here (group_size = 51;"),
            "{}",
            w(877).advice(64)
        );
        // A trainer alone over 70 % of its period: no group size fits.
        assert_eq!(w(800).fitting_group_size(1), 0);
        assert!(
            w(800)
                .advice(1)
                .starts_with("a trainer alone needs 800 us of its 1000 us period")
        );
        // A light group fits whole.
        assert_eq!(w(350).fitting_group_size(16), 32);
        assert!(w(350).advice(16).starts_with("run fewer"));
        assert_eq!(w(0).fitting_group_size(16), 16);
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
        // The main thread's own, without the others': a thread that spins
        // beside it adds to the process, not to its loop.
        let main = loop_sched_of(std::process::id()).expect("the main thread");
        // (Read while the spinning thread lives: an ended thread takes its
        // times with it.)
        let (spun, done) = (
            std::sync::mpsc::channel::<()>(),
            std::sync::mpsc::channel::<()>(),
        );
        let spin = std::thread::spawn(move || {
            let start = cpu_ns();
            while cpu_ns() - start < 50_000_000 {
                std::hint::black_box(0u64);
            }
            let _ = spun.0.send(());
            let _ = done.1.recv();
        });
        spun.1.recv().expect("the spinning thread spun");
        let main_after = loop_sched_of(std::process::id()).expect("again");
        let all_after = sched_of(std::process::id()).expect("again");
        let _ = done.0.send(());
        spin.join().expect("the spinning thread");
        assert!(all_after.since(later).run_ns >= 50_000_000);
        assert!(
            main_after.since(main).run_ns < 40_000_000,
            "{main:?} {main_after:?}"
        );
        assert_eq!(loop_sched_of(0), None);
    }

    #[test]
    fn starved_is_waiting_for_a_cpu_not_running_and_not_sleeping() {
        let quiet = ms(500);
        let at = |run: u64, wait: u64| Sched {
            run_ns: run * 1_000_000,
            wait_ns: wait * 1_000_000,
            runnable: false,
        };
        assert!(starved(at(10, 480), quiet, true), "waited, barely run");
        let throttled = Sched {
            runnable: true,
            ..at(50, 100)
        };
        assert!(starved(throttled, quiet, true), "runnable now, barely run");
        let spinning = Sched {
            runnable: true,
            ..at(480, 0)
        };
        assert!(
            !starved(spinning, quiet, true),
            "runnable and running: hung"
        );
        assert!(!starved(at(490, 5), quiet, true), "spinning: hung");
        assert!(!starved(at(0, 0), quiet, true), "stopped or blocked: hung");
        assert!(!starved(at(200, 300), quiet, true), "ran 40 %: hung");
        assert!(!starved(at(0, 0), Duration::ZERO, true));
        // A spinning role given an eighth of a CPU beside seven others: it
        // waits most of the time, and is hung once it ran 150 ms unheard.
        let slow_spin = |quiet_ms: u64| Sched {
            runnable: true,
            ..at(quiet_ms / 8, quiet_ms * 7 / 8)
        };
        assert!(starved(slow_spin(800), ms(800), true));
        assert!(!starved(slow_spin(1600), ms(1600), true));
        // Before its first heartbeat a role may run a quarter of its time,
        // up to 5 s: opening a group's ports is work.
        assert!(starved(at(523, 9230), ms(10_010), false));
        assert!(!starved(at(523, 9230), ms(10_010), true));
        assert!(!starved(slow_spin(48_000), ms(48_000), false));
        // A loop that ended, closing its ports, does not beat: a quarter
        // of the time. Runnable and 5 ms run in 954 ms is starved; 700 ms
        // of closing is its own work, the stop grace's to bound.
        let closing = |run: u64| Sched {
            runnable: true,
            ..at(run, 3)
        };
        assert!(starved(closing(5), ms(954), false));
        assert!(!starved(closing(700), ms(954), false));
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
