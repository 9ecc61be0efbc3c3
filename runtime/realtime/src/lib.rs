//! Real-time scheduling of the loop threads.
//!
//! A loop thread (the driver's, the controller's, the behaviour host's)
//! calls [`enter`] before its first cycle. With the session's
//! `realtime = "auto"` (the default) or `"on"`, on the real-time clock, it
//! asks for SCHED_FIFO at its role's priority (with SCHED_RESET_ON_FORK: a
//! child it starts runs at normal priority), locks the process's memory
//! (mlockall, current and future) and prefaults its stack and heap. Where
//! the host does not allow it, `auto` runs at normal priority and says why
//! and how to grant it; `on` refuses. Lockstep never asks: it has no
//! deadlines, and a lockstep loop at SCHED_FIFO would take CPUs it does not
//! need.
//!
//! Guards: no priority here is 99 ([`MAX_PRIORITY`]), and the kernel's RT
//! throttling is never touched; with it off (`sched_rt_runtime_us = -1`)
//! `auto` does not use real time, since a spinning loop could then take a
//! CPU whole.
//!
//! What a loop reports of its steady state (after warm-up), [`Meter`]: its
//! thread's allocations (with [`alloc::CountingAlloc`] installed) and page
//! faults.

#![warn(missing_docs)]

pub mod alloc;

use serde::{Deserialize, Serialize};
use std::fmt;
pub use tonus_config::RealtimeMode as Mode;
use tonus_messages::RealtimeState;

/// No thread of tonus runs at a priority above this (99 belongs to the
/// kernel's own watchdogs and migration threads).
pub const MAX_PRIORITY: u32 = 90;

/// The priority the host must allow (RLIMIT_RTPRIO) for every loop of a
/// session: the highest one the roles use.
pub const NEEDED_RTPRIO: u32 = 50;

/// Why a thread runs at normal priority.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum WhyNot {
    /// It runs at real-time priority.
    InUse = 0,
    /// The session says `realtime = "off"`.
    Off = 1,
    /// Lockstep has no deadlines.
    Lockstep = 2,
    /// The host does not allow it (no CAP_SYS_NICE, RLIMIT_RTPRIO too low).
    NotPermitted = 3,
    /// The kernel's RT throttling is off.
    ThrottlingOff = 4,
    /// The kernel refused for another reason (a cgroup without RT runtime).
    Refused = 5,
    /// Not a loop: supervisor, recorder, station, clients.
    NotALoop = 6,
}

impl WhyNot {
    /// From a [`RealtimeState`]'s code.
    pub fn from_code(code: u32) -> Option<Self> {
        [
            WhyNot::InUse,
            WhyNot::Off,
            WhyNot::Lockstep,
            WhyNot::NotPermitted,
            WhyNot::ThrottlingOff,
            WhyNot::Refused,
            WhyNot::NotALoop,
        ]
        .into_iter()
        .find(|w| *w as u32 == code)
    }

    /// A few words for a status line.
    pub fn words(self) -> &'static str {
        match self {
            WhyNot::InUse => "",
            WhyNot::Off => "realtime = \"off\"",
            WhyNot::Lockstep => "lockstep",
            WhyNot::NotPermitted => "not permitted",
            WhyNot::ThrottlingOff => "RT throttling off",
            WhyNot::Refused => "refused by the kernel",
            WhyNot::NotALoop => "not a loop",
        }
    }
}

/// How the host would let a loop run in real time: why not, in words that
/// say how to grant it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Denied {
    /// Which reason.
    pub why: WhyNot,
    /// The whole sentence.
    pub words: String,
}

impl fmt::Display for Denied {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.words)
    }
}

/// How one role's loop thread runs: what its report, the run summary and
/// `tonus status --json` say.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Realtime {
    /// `fifo` or `other` (normal).
    pub policy: String,
    /// Its real-time priority (0 at normal priority).
    pub priority: u32,
    /// The CPU it last ran on.
    pub cpu: Option<usize>,
    /// The CPUs it may run on.
    pub cpus: Vec<usize>,
    /// Whether the process's memory is locked.
    pub memory_locked: bool,
    /// Why it is not real time, or why memory is not locked (None: both are).
    pub why_not: Option<String>,
    /// The kernel's RT throttling, as this host has it.
    pub rt_throttling: String,
}

impl Realtime {
    /// A thread at normal priority, for `why`.
    pub fn normal(why: &Denied) -> Self {
        Realtime {
            policy: "other".into(),
            priority: 0,
            cpu: current_cpu(),
            cpus: allowed_cpus(),
            memory_locked: false,
            why_not: Some(why.words.clone()),
            rt_throttling: throttling().to_string(),
        }
    }

    /// Whether the thread runs at SCHED_FIFO.
    pub fn is_fifo(&self) -> bool {
        self.policy == "fifo"
    }

    /// The compact form a heartbeat carries (the CPU as of now).
    pub fn state(&self, why: WhyNot) -> RealtimeState {
        RealtimeState {
            policy: if self.is_fifo() {
                RealtimeState::POLICY_FIFO
            } else {
                RealtimeState::POLICY_OTHER
            },
            priority: self.priority,
            cpu: current_cpu().map_or(-1, |c| c as i32),
            flags: (u32::from(self.memory_locked) * RealtimeState::FLAG_LOCKED)
                | ((why as u32) << 8),
        }
    }

    /// One line for people: `fifo 49, CPU 1, memory locked`.
    pub fn line(&self) -> String {
        let mut s = if self.is_fifo() {
            format!("fifo {}", self.priority)
        } else {
            "normal".to_string()
        };
        if let Some(cpu) = self.cpu {
            s += &format!(", CPU {cpu}");
        }
        s += if self.memory_locked {
            ", memory locked"
        } else {
            ", memory not locked"
        };
        if let Some(w) = &self.why_not {
            s += &format!(" ({w})");
        }
        s
    }
}

/// One line for a [`RealtimeState`] (a heartbeat's, a status's).
pub fn state_line(s: &RealtimeState) -> String {
    let mut out = match s.policy {
        RealtimeState::POLICY_FIFO => format!("fifo {}", s.priority),
        RealtimeState::POLICY_OTHER => "normal".to_string(),
        _ => return "-".into(),
    };
    if s.cpu >= 0 {
        out += &format!(" cpu{}", s.cpu);
    }
    if s.flags & RealtimeState::FLAG_LOCKED != 0 {
        out += " locked";
    }
    if let Some(w) = why_words(s) {
        out += &format!(" ({w})");
    }
    out
}

/// The kernel's RT throttling (`/proc/sys/kernel/sched_rt_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Throttling {
    /// `sched_rt_runtime_us` (-1: off); None: not readable.
    pub runtime_us: Option<i64>,
    /// `sched_rt_period_us`.
    pub period_us: Option<i64>,
}

impl Throttling {
    /// Whether real-time threads are throttled (the kernel's default).
    pub fn on(&self) -> bool {
        self.runtime_us != Some(-1)
    }
}

impl fmt::Display for Throttling {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.runtime_us, self.period_us) {
            (Some(-1), _) => f.write_str("off (sched_rt_runtime_us = -1)"),
            (Some(r), Some(p)) => write!(f, "{r} us of every {p} us"),
            _ => f.write_str("unknown"),
        }
    }
}

/// This host's RT throttling.
pub fn throttling() -> Throttling {
    let read = |name: &str| {
        std::fs::read_to_string(format!("/proc/sys/kernel/{name}"))
            .ok()
            .and_then(|s| s.trim().parse::<i64>().ok())
    };
    Throttling {
        runtime_us: read("sched_rt_runtime_us"),
        period_us: read("sched_rt_period_us"),
    }
}

/// How to grant real time, for the message of a host that refuses it.
pub const HOW_TO_GRANT: &str = "grant it with `@tonus - rtprio 50` and `@tonus - memlock unlimited` in \
     /etc/security/limits.conf (and the user in group tonus), `LimitRTPRIO=50` and \
     `LimitMEMLOCK=infinity` in a systemd unit, or for a container `--cap-add=sys_nice \
     --ulimit rtprio=50 --ulimit memlock=-1` and RT runtime for its cgroup (cpu.rt_runtime_us)";

fn rlimit(resource: libc::__rlimit_resource_t) -> (u64, u64) {
    // SAFETY: getrlimit fills a struct we own.
    let mut r: libc::rlimit = unsafe { core::mem::zeroed() };
    unsafe { libc::getrlimit(resource, &mut r) };
    (r.rlim_cur, r.rlim_max)
}

fn limit_text(v: u64) -> String {
    if v == libc::RLIM_INFINITY {
        "unlimited".into()
    } else {
        v.to_string()
    }
}

/// Why the calling thread may not go real time at `priority`, from the errno of the refusal.
fn denied(errno: i32, priority: u32) -> Denied {
    let (soft, _) = rlimit(libc::RLIMIT_RTPRIO);
    if errno == libc::EPERM && (soft < u64::from(priority)) {
        Denied {
            why: WhyNot::NotPermitted,
            words: format!(
                "real time needs CAP_SYS_NICE or an RLIMIT_RTPRIO of {priority} or more (this process \
                 has rtprio {}); {HOW_TO_GRANT}",
                limit_text(soft)
            ),
        }
    } else {
        Denied {
            why: WhyNot::Refused,
            words: format!(
                "the kernel refused SCHED_FIFO {priority}: {} (a container or cgroup with no RT \
                 runtime does this); {HOW_TO_GRANT}",
                std::io::Error::from_raw_os_error(errno)
            ),
        }
    }
}

/// Whether this host lets a session's loops run in real time: asked of the
/// kernel on a scratch thread (which then ends), so a cgroup without RT
/// runtime is found as well as a missing permission.
pub fn permission() -> Result<(), Denied> {
    let t = throttling();
    if !t.on() {
        return Err(Denied {
            why: WhyNot::ThrottlingOff,
            words: format!(
                "the kernel's RT throttling is {t}: a loop that spins at real-time priority could \
                 take a CPU whole; set /proc/sys/kernel/sched_rt_runtime_us back to 950000 (tonus never \
                 changes it)"
            ),
        });
    }
    let tried = std::thread::Builder::new()
        .name("rt-probe".into())
        .spawn(|| set_fifo(NEEDED_RTPRIO))
        .map_err(|e| Denied {
            why: WhyNot::Refused,
            words: format!("could not start a thread to ask the kernel: {e}"),
        })?
        .join()
        .unwrap_or(Err(libc::EINVAL));
    tried.map_err(|errno| denied(errno, NEEDED_RTPRIO))
}

/// SCHED_FIFO for the calling thread; the errno of a refusal.
fn set_fifo(priority: u32) -> Result<(), i32> {
    let priority = priority.min(MAX_PRIORITY);
    let param = libc::sched_param {
        sched_priority: priority as i32,
    };
    // SAFETY: a syscall on the calling thread (pid 0) with a param we own.
    let r = unsafe {
        libc::sched_setscheduler(0, libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, &param)
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().raw_os_error().unwrap_or(0))
    }
}

/// SCHED_FIFO `priority` for a helper thread of a loop (the behaviour
/// host's stuck-step watch); memory is the process's, locked by the loop.
pub fn fifo_thread(priority: u32) -> Result<(), Denied> {
    set_fifo(priority).map_err(|errno| denied(errno, priority))
}

/// The calling thread raised to SCHED_FIFO for a moment, put back as it
/// was scheduled when the guard drops: for a tool's thread that stands in
/// for a loop (a fault injector playing the controller), or that must act
/// on time (a test's 40 ms stall of a process) on a busy machine.
pub struct Raised {
    policy: i32,
    priority: u32,
}

/// Raises the calling thread to SCHED_FIFO `priority` (see [`Raised`]).
pub fn raise_thread(priority: u32) -> Result<Raised, Denied> {
    let (policy, was) = current_policy();
    fifo_thread(priority)?;
    Ok(Raised {
        policy,
        priority: was,
    })
}

impl Drop for Raised {
    fn drop(&mut self) {
        let p = libc::sched_param {
            sched_priority: self.priority as i32,
        };
        // SAFETY: back to the calling thread's own earlier scheduling.
        unsafe { libc::sched_setscheduler(0, self.policy, &p) };
    }
}

/// The calling thread's scheduling: (policy, priority) as the kernel has it.
pub fn current_policy() -> (i32, u32) {
    // SAFETY: plain queries of the calling thread.
    unsafe {
        let policy = libc::sched_getscheduler(0) & !libc::SCHED_RESET_ON_FORK;
        let mut p: libc::sched_param = core::mem::zeroed();
        libc::sched_getparam(0, &mut p);
        (policy, p.sched_priority.max(0) as u32)
    }
}

/// The CPU the calling thread runs on.
pub fn current_cpu() -> Option<usize> {
    // SAFETY: no arguments.
    let c = unsafe { libc::sched_getcpu() };
    (c >= 0).then_some(c as usize)
}

/// The CPUs the calling thread may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: sched_getaffinity fills the set we own.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    let r =
        unsafe { libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if r != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: reading a bit of a set we own.
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

/// Puts the calling loop thread at SCHED_FIFO `priority` and locks and
/// prefaults memory, as `mode` and the clock ask. `on` and a refusal: the
/// error, in words that say how to grant it.
pub fn enter(mode: Mode, lockstep: bool, priority: u32) -> Result<Realtime, Denied> {
    enter_why(mode, lockstep, priority).map(|(r, _)| r)
}

/// [`enter`], and why it is not real time ([`WhyNot::InUse`]: it is).
fn enter_why(mode: Mode, lockstep: bool, priority: u32) -> Result<(Realtime, WhyNot), Denied> {
    let normal = |d: Denied| (Realtime::normal(&d), d.why);
    if mode == Mode::Off {
        return Ok(normal(Denied {
            why: WhyNot::Off,
            words: "the session asks for realtime = \"off\"".into(),
        }));
    }
    if lockstep {
        return Ok(normal(Denied {
            why: WhyNot::Lockstep,
            words: "lockstep has no deadlines: real time is for the real-time clock".into(),
        }));
    }
    let t = throttling();
    // Asked first (on a helper thread), then the memory locked while this
    // thread is still at normal priority, then FIFO: mlockall faults in every
    // page, long work inside the kernel, and at FIFO it would hold every
    // loop of this CPU at its priority or below (a restarted role beside
    // running ones; on a kernel without preemption, for tens of ms).
    let tried = permission().and_then(|()| {
        let locked = lock_memory();
        set_fifo(priority)
            .map(|()| locked)
            .map_err(|errno| denied(errno, priority))
    });
    let locked = match tried {
        Ok(locked) => locked,
        Err(d) => {
            return match mode {
                Mode::On => Err(d),
                _ => Ok(normal(d)),
            };
        }
    };
    prefault_stack();
    let (_, priority) = current_policy();
    let r = Realtime {
        policy: "fifo".into(),
        priority,
        cpu: current_cpu(),
        cpus: allowed_cpus(),
        memory_locked: locked.is_ok(),
        why_not: locked.err(),
        rt_throttling: t.to_string(),
    };
    Ok((r, WhyNot::InUse))
}

/// [`enter`], and the compact state the loop's heartbeats carry.
pub fn enter_loop(
    mode: Mode,
    lockstep: bool,
    priority: u32,
) -> Result<(Realtime, RealtimeState), Denied> {
    let (r, why) = enter_why(mode, lockstep, priority)?;
    let state = r.state(why);
    Ok((r, state))
}

/// `fifo`, `other` or `unknown` (not told yet), for a [`RealtimeState`].
pub fn policy_name(s: &RealtimeState) -> &'static str {
    match s.policy {
        RealtimeState::POLICY_FIFO => "fifo",
        RealtimeState::POLICY_OTHER => "other",
        _ => "unknown",
    }
}

/// Why a [`RealtimeState`]'s thread is not real time, in a few words
/// (None: it is, or nothing was said).
pub fn why_words(s: &RealtimeState) -> Option<&'static str> {
    WhyNot::from_code(s.why_not())
        .filter(|w| *w != WhyNot::InUse)
        .map(WhyNot::words)
}

/// What a thread outside the loop reports (it stays at normal priority).
pub fn outside_loop() -> Realtime {
    Realtime::normal(&Denied {
        why: WhyNot::NotALoop,
        words: "not a loop: normal priority by design".into(),
    })
}

/// mlockall, current and future, and a heap that glibc never gives back
/// (so memory once faulted in stays), grown once now.
fn lock_memory() -> Result<(), String> {
    // SAFETY: mallopt and mlockall take plain values; malloc/free of a
    // block we own, touched a page at a time.
    unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
        libc::mallopt(libc::M_MMAP_MAX, 0);
        if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) != 0 {
            let e = std::io::Error::last_os_error();
            let (soft, _) = rlimit(libc::RLIMIT_MEMLOCK);
            return Err(format!(
                "mlockall: {e} (RLIMIT_MEMLOCK {} bytes); {HOW_TO_GRANT}",
                limit_text(soft)
            ));
        }
        const HEAP: usize = 8 << 20;
        let p = libc::malloc(HEAP).cast::<u8>();
        if !p.is_null() {
            for i in (0..HEAP).step_by(4096) {
                core::ptr::write_volatile(p.add(i), 0);
            }
            libc::free(p.cast());
        }
    }
    Ok(())
}

/// Touches the stack the loop may use, so that it is mapped (and locked).
#[inline(never)]
fn prefault_stack() {
    const STACK: usize = 256 << 10;
    let mut block = [0u8; STACK];
    for i in (0..STACK).step_by(4096) {
        // SAFETY: a write to our own array, volatile so it stays.
        unsafe { core::ptr::write_volatile(block.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&block);
}

/// Page faults of the calling thread.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PageFaults {
    /// Minor (no I/O).
    pub minor: u64,
    /// Major (I/O).
    pub major: u64,
}

/// The calling thread's page faults so far.
pub fn thread_page_faults() -> PageFaults {
    let (minor, major) = alloc::faults_now();
    PageFaults { minor, major }
}

/// Of [`thread_page_faults`], those of iceoryx2 connecting a port
/// ([`alloc::thread_port_page_faults`]).
pub fn thread_port_page_faults() -> PageFaults {
    let (minor, major) = alloc::thread_port_page_faults();
    PageFaults { minor, major }
}

/// What a loop did in its steady state: from the end of warm-up to its end.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Steady {
    /// Cycles measured.
    pub cycles: u64,
    /// Allocations by the loop thread's own work: its step, its role's
    /// code, a plugin (None: the program does not count).
    pub allocations: Option<u64>,
    /// `allocations / cycles`.
    pub allocations_per_cycle: Option<f64>,
    /// Allocations by iceoryx2 connecting the loop's ports to a peer that
    /// came or went, within a send or a receive (not in `allocations`).
    #[serde(default)]
    pub port_allocations: Option<u64>,
    /// The loop thread's page faults, but those of `port_page_faults`.
    pub page_faults: PageFaults,
    /// Page faults of iceoryx2 connecting the loop's ports to a peer (it
    /// maps the peer's memory; not in `page_faults`).
    #[serde(default)]
    pub port_page_faults: PageFaults,
}

/// Cycles a loop runs before its steady state is measured.
pub const WARMUP_CYCLES: u64 = 500;

/// Measures a loop thread's steady state: [`Meter::cycle`] every cycle on
/// the loop thread, [`Meter::finish`] there at the end. Allocates nothing.
#[derive(Debug, Default)]
pub struct Meter {
    from: Option<Start>,
}

/// Where the steady state began.
#[derive(Debug, Clone, Copy)]
struct Start {
    cycle: u64,
    allocations: Option<u64>,
    port_allocations: Option<u64>,
    page_faults: PageFaults,
    port_page_faults: PageFaults,
}

impl Meter {
    /// Cycle `k` of the loop is about to run: the steady state starts at
    /// [`WARMUP_CYCLES`].
    #[inline]
    pub fn cycle(&mut self, k: u64) {
        if k == WARMUP_CYCLES && self.from.is_none() {
            self.from = Some(Start {
                cycle: k,
                allocations: alloc::thread_allocations(),
                port_allocations: alloc::thread_port_allocations(),
                page_faults: thread_page_faults(),
                port_page_faults: thread_port_page_faults(),
            });
        }
    }

    /// The steady state after `cycles` cycles in all (None: the loop never
    /// got past warm-up).
    pub fn finish(&self, cycles: u64) -> Option<Steady> {
        let from = self.from?;
        let (now, ports_now) = (thread_page_faults(), thread_port_page_faults());
        let port_page_faults = PageFaults {
            minor: ports_now.minor.saturating_sub(from.port_page_faults.minor),
            major: ports_now.major.saturating_sub(from.port_page_faults.major),
        };
        let measured = cycles.saturating_sub(from.cycle);
        let since = |a: Option<u64>, b: Option<u64>| a.zip(b).map(|(a, b)| b.saturating_sub(a));
        let all = since(from.allocations, alloc::thread_allocations());
        let ports = since(from.port_allocations, alloc::thread_port_allocations());
        let allocations = all.zip(ports).map(|(a, p)| a.saturating_sub(p));
        Some(Steady {
            cycles: measured,
            allocations,
            allocations_per_cycle: allocations.map(|a| a as f64 / measured.max(1) as f64),
            port_allocations: ports,
            page_faults: PageFaults {
                minor: now
                    .minor
                    .saturating_sub(from.page_faults.minor)
                    .saturating_sub(port_page_faults.minor),
                major: now
                    .major
                    .saturating_sub(from.page_faults.major)
                    .saturating_sub(port_page_faults.major),
            },
            port_page_faults,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_and_lockstep_never_ask() {
        let r = enter(Mode::Off, false, 49).unwrap();
        assert_eq!((r.policy.as_str(), r.priority), ("other", 0));
        assert!(r.why_not.unwrap().contains("\"off\""));
        let r = enter(Mode::On, true, 49).unwrap();
        assert_eq!(r.policy, "other");
        assert!(r.why_not.unwrap().contains("lockstep"));
        assert_eq!(current_policy().0, libc::SCHED_OTHER);
    }

    #[test]
    fn a_refusal_says_how_to_grant_it() {
        let d = denied(libc::EPERM, 49);
        assert!(d.words.contains("LimitRTPRIO") && d.words.contains("--cap-add=sys_nice"));
        let d = denied(libc::EINVAL, 49);
        assert_eq!(d.why, WhyNot::Refused);
    }

    #[test]
    fn the_state_line_reads_the_flags() {
        let s = RealtimeState {
            policy: RealtimeState::POLICY_FIFO,
            priority: 49,
            cpu: 1,
            flags: RealtimeState::FLAG_LOCKED,
        };
        assert_eq!(state_line(&s), "fifo 49 cpu1 locked");
        let s = RealtimeState {
            policy: RealtimeState::POLICY_OTHER,
            priority: 0,
            cpu: -1,
            flags: (WhyNot::NotPermitted as u32) << 8,
        };
        assert_eq!(state_line(&s), "normal (not permitted)");
        assert_eq!(state_line(&RealtimeState::default()), "-");
    }
}
