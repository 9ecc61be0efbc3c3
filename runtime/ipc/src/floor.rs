//! The floor under a trainer's cycle on this machine: three processes that
//! wake each other and do nothing else, as the roles do, with either
//! wake-up: the futex of [`crate::wake`] (what the loops use) or
//! iceoryx2's socket events (what they used before). For benchmarks, not
//! loops; each measurement forks, so call it before any thread of yours
//! holds a lock the children could need.
//!
//! - [`periodic_us`]: a timer wakes the "driver", which wakes a
//!   "controller" and a "host"; the controller's answer is read at the next
//!   tick (real time). The CPU all three use per cycle, at normal priority
//!   or at the loops' real-time priorities ([`Fifo`]): the kernel places
//!   woken SCHED_FIFO processes differently (each on a CPU where nothing of
//!   its priority or above runs, often an idle one), which on a virtual
//!   machine costs the wake-ups themselves more.
//! - [`serial_us`]: driver → host → controller → driver and again at once,
//!   three wake-ups in series (lockstep). The wall time and CPU per round.

use crate::clock::{Periodic, pin_to_cpu};
use crate::{Namespace, Node, SocketWake, SocketWakeListener, Wake, WakeListener};
use core::time::Duration;
use std::io;

/// Which wake-up a floor measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mechanism {
    /// A futex in shared memory ([`crate::wake`]).
    Futex,
    /// iceoryx2's socket events.
    Socket,
}

impl Mechanism {
    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Mechanism::Futex => "futex",
            Mechanism::Socket => "socket",
        }
    }
}

/// The SCHED_FIFO priorities of a floor's three processes: a floor of
/// loops that run in real time runs as they do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fifo {
    /// The "driver"'s.
    pub driver: u32,
    /// The "controller"'s.
    pub controller: u32,
    /// The "host"'s.
    pub host: u32,
}

/// SCHED_FIFO `priority` for the calling thread (a forked child: its
/// process); whether the kernel agreed. Not `tonus_realtime::fifo_thread`,
/// which caps a loop's priority at `MAX_PRIORITY`: a floor runs at exactly
/// the priorities it is given, or says it could not.
fn enter_fifo(priority: u32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority as i32,
    };
    // SAFETY: a syscall on the calling thread with a param we own.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
}

/// One process's ports.
enum Notifier {
    Futex(Wake),
    Socket(Box<SocketWake>),
}

impl Notifier {
    fn notify(&self) {
        match self {
            Notifier::Futex(w) => w.notify(),
            Notifier::Socket(w) => {
                let _ = w.notify();
            }
        }
    }
}

enum Listener {
    Futex(WakeListener),
    Socket(Box<SocketWakeListener>),
}

impl Listener {
    fn wait(&self, timeout: Duration) -> bool {
        match self {
            Listener::Futex(l) => l.wait(timeout),
            Listener::Socket(l) => l.wait(timeout),
        }
    }
}

/// The ports of one role of a floor: its node (sockets), what it listens
/// on and whom it wakes.
struct Ports {
    _node: Option<Node>,
    listen: Listener,
    wake: Vec<Notifier>,
}

fn ports(ns: &Namespace, m: Mechanism, me: &str, wakes: &[&str]) -> io::Result<Ports> {
    let err = |e: crate::Error| io::Error::other(e.to_string());
    Ok(match m {
        Mechanism::Futex => Ports {
            _node: None,
            listen: Listener::Futex(ns.listener(me).map_err(err)?),
            wake: wakes
                .iter()
                .map(|w| ns.notifier(w).map(Notifier::Futex))
                .collect::<Result<_, _>>()
                .map_err(err)?,
        },
        Mechanism::Socket => {
            let node = ns
                .node(&format!("floor-{}", me.replace('/', "-")))
                .map_err(err)?;
            Ports {
                listen: Listener::Socket(Box::new(ns.socket_listener(&node, me).map_err(err)?)),
                wake: wakes
                    .iter()
                    .map(|w| {
                        ns.socket_notifier(&node, w)
                            .map(|n| Notifier::Socket(Box::new(n)))
                    })
                    .collect::<Result<_, _>>()
                    .map_err(err)?,
                _node: Some(node),
            }
        }
    })
}

/// A pipe the children say they are ready on, and a flag in memory the
/// parent shares with them (mapped before they fork) that tells them to stop.
struct Ready {
    pipe: [libc::c_int; 2],
    stop: *const core::sync::atomic::AtomicBool,
}

impl Ready {
    fn new() -> io::Result<Self> {
        let mut pipe = [0; 2];
        // SAFETY: pipe writes two descriptors into the array we own.
        if unsafe { libc::pipe(pipe.as_mut_ptr()) } != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: an anonymous shared page, zeroed: a false flag.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                4096,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(Self {
            pipe,
            stop: p.cast(),
        })
    }

    fn stopped(&self) -> bool {
        // SAFETY: the page lives as long as `self` (in a child: until it exits).
        unsafe { (*self.stop).load(core::sync::atomic::Ordering::SeqCst) }
    }

    fn stop(&self) {
        // SAFETY: as above.
        unsafe { (*self.stop).store(true, core::sync::atomic::Ordering::SeqCst) };
    }

    /// Tells the parent this child is ready; `ok`: as asked (its ports
    /// open, its priority granted).
    fn say(&self, ok: bool) {
        let b = u8::from(ok);
        // SAFETY: one byte from a buffer we own.
        unsafe { libc::write(self.pipe[1], (&b as *const u8).cast(), 1) };
    }

    /// Waits for `n` children; whether every one is as asked.
    fn hear(&self, n: usize) -> bool {
        let mut all = true;
        for _ in 0..n {
            let mut b = 0u8;
            // SAFETY: one byte into a buffer we own.
            let got = unsafe { libc::read(self.pipe[0], (&mut b as *mut u8).cast(), 1) };
            all &= got == 1 && b == 1;
        }
        all
    }
}

impl Drop for Ready {
    fn drop(&mut self) {
        for fd in self.pipe {
            // SAFETY: descriptors this value opened.
            unsafe { libc::close(fd) };
        }
        // SAFETY: the page this value mapped; no child is left to read it.
        unsafe { libc::munmap(self.stop.cast_mut().cast(), 4096) };
    }
}

/// Where a floor's process runs: on one CPU or where the kernel puts it,
/// at normal priority or SCHED_FIFO.
#[derive(Debug, Clone, Copy)]
struct Placement {
    cpu: Option<usize>,
    fifo: Option<u32>,
}

/// A child that opens its ports, says it is ready and runs `body` (one
/// wait, and what it does when woken) until the ready pipe's stop flag is
/// set: wake-ups that come together read as one, so a child cannot count
/// the driver's cycles to know its end.
fn child(
    ns: &Namespace,
    m: Mechanism,
    me: &'static str,
    wakes: &'static [&'static str],
    ready: &Ready,
    at: Placement,
    body: impl Fn(&Ports),
) -> io::Result<libc::pid_t> {
    // SAFETY: the child only opens its ports, waits, wakes and exits.
    let pid = unsafe { libc::fork() };
    if pid < 0 {
        return Err(io::Error::last_os_error());
    }
    if pid == 0 {
        if let Some(c) = at.cpu {
            pin_to_cpu(c);
        }
        let granted = at.fifo.is_none_or(enter_fifo);
        let opened = ports(ns, m, me, wakes);
        ready.say(granted && opened.is_ok());
        // Not as asked: the parent stops it at once.
        if let Ok(p) = opened {
            while !ready.stopped() {
                body(&p);
            }
            drop(p);
        }
        // SAFETY: the child ends without running the parent's destructors.
        unsafe { libc::_exit(0) };
    }
    Ok(pid)
}

/// A child's step that passes a wake-up on: wait, and wake whom it wakes.
fn answer(p: &Ports) {
    if p.listen.wait(LINGER) {
        p.wake[0].notify();
    }
}

/// Stops and reaps `pids`, removes the floor's files in `ns`, and returns
/// the CPU the children used, s.
fn reap(ready: &Ready, ns: &Namespace, pids: &[libc::pid_t]) -> f64 {
    ready.stop();
    let mut s = 0.0;
    for &pid in pids {
        // SAFETY: wait4 on our own child, into a zeroed rusage we own.
        let mut u: libc::rusage = unsafe { core::mem::zeroed() };
        let mut status = 0;
        unsafe { libc::wait4(pid, &mut status, 0, &mut u) };
        s += crate::clock::cpu_s(&u);
    }
    ns.remove_leftovers();
    s
}

fn namespace(what: &str) -> io::Result<Namespace> {
    use core::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    Namespace::with_prefix(&format!("tonus_floor_{}_{what}{n}.", std::process::id()))
        .map_err(|e| io::Error::other(e.to_string()))
}

const DRIVER: &str = "floor/driver";
const CONTROLLER: &str = "floor/controller";
const HOST: &str = "floor/host";
/// The longest the floor's driver waits for one wake-up: one lost costs
/// this, and is counted.
const PATIENCE: Duration = Duration::from_secs(1);
/// The longest a child sleeps before it looks whether it is to stop (ten
/// wake-ups a second against the floor's thousand).
const LINGER: Duration = Duration::from_millis(100);

/// The CPU three processes that only wake each other once per `period_ns`
/// use per cycle, µs, over `cycles` cycles; `cpu`: pin all three to it;
/// `fifo`: at these real-time priorities (an error if the kernel refuses
/// one).
pub fn periodic_us(
    period_ns: u64,
    cycles: u32,
    cpu: Option<usize>,
    fifo: Option<Fifo>,
    m: Mechanism,
) -> io::Result<f64> {
    let ns = namespace("p")?;
    let ready = Ready::new()?;
    let at = |f: fn(&Fifo) -> u32| Placement {
        cpu,
        fifo: fifo.as_ref().map(f),
    };
    let controller = child(
        &ns,
        m,
        CONTROLLER,
        &[DRIVER],
        &ready,
        at(|f| f.controller),
        answer,
    )?;
    let host = child(&ns, m, HOST, &[], &ready, at(|f| f.host), |p| {
        p.listen.wait(LINGER);
    })?;
    if !ready.hear(2) {
        reap(&ready, &ns, &[controller, host]);
        return Err(io::Error::other(match fifo {
            Some(f) => format!(
                "a floor's process could not open its ports or run at SCHED_FIFO {} or {}",
                f.controller, f.host
            ),
            None => "a floor's process could not open its ports".into(),
        }));
    }
    // The "driver" is a thread of ours, placed like the others.
    let in_thread = ns.clone();
    let driver_at = at(|f| f.driver);
    let driver = std::thread::spawn(move || -> io::Result<f64> {
        let ns = in_thread;
        if let Some(c) = driver_at.cpu {
            pin_to_cpu(c);
        }
        if let Some(p) = driver_at.fifo
            && !enter_fifo(p)
        {
            return Err(io::Error::other(format!(
                "the floor's driver could not run at SCHED_FIFO {p}: {}",
                io::Error::last_os_error()
            )));
        }
        let p = ports(&ns, m, DRIVER, &[CONTROLLER, HOST])?;
        let mut tick = Periodic::start(period_ns);
        let cpu0 = crate::clock::thread_cpu_ns() as f64 * 1e-9;
        for i in 0..cycles {
            tick.wait_next();
            if i > 0 {
                // The answer to the last cycle came while we slept.
                p.listen.wait(Duration::ZERO);
            }
            p.wake[0].notify();
            p.wake[1].notify();
        }
        Ok((crate::clock::thread_cpu_ns() as f64 * 1e-9) - cpu0)
    });
    let driver_s = driver
        .join()
        .map_err(|_| io::Error::other("the floor's driver thread panicked"));
    let children_s = reap(&ready, &ns, &[controller, host]);
    Ok((driver_s?? + children_s) * 1e6 / f64::from(cycles.max(1)))
}

/// Three wake-ups in series, as a lockstep cycle makes them.
#[derive(Debug, Clone, Copy)]
pub struct Serial {
    /// Wall time per round, µs.
    pub wall_us: f64,
    /// CPU of the three processes per round, µs.
    pub cpu_us: f64,
    /// Rounds whose wake-up never came back within a second.
    pub lost: u32,
}

/// `rounds` rounds of driver → host → controller → driver, each started as
/// soon as the last ended; all three on CPU `cpu` when given (a lockstep
/// session's roles share one, `[session] pin`), else where the kernel puts
/// them (each wake-up may then cross to an idle CPU, which costs a virtual
/// machine far more).
pub fn serial_us(rounds: u32, cpu: Option<usize>, m: Mechanism) -> io::Result<Serial> {
    let ns = namespace("s")?;
    let ready = Ready::new()?;
    let at = Placement { cpu, fifo: None };
    let host = child(&ns, m, HOST, &[CONTROLLER], &ready, at, answer)?;
    let controller = child(&ns, m, CONTROLLER, &[DRIVER], &ready, at, answer)?;
    if !ready.hear(2) {
        reap(&ready, &ns, &[host, controller]);
        return Err(io::Error::other(
            "a floor's process could not open its ports",
        ));
    }
    let in_thread = ns.clone();
    let driver = std::thread::spawn(move || -> io::Result<(f64, f64, u32)> {
        let ns = in_thread;
        if let Some(c) = cpu {
            pin_to_cpu(c);
        }
        let p = ports(&ns, m, DRIVER, &[HOST])?;
        let cpu0 = crate::clock::thread_cpu_ns() as f64 * 1e-9;
        let t0 = std::time::Instant::now();
        let mut lost = 0;
        for _ in 0..rounds {
            p.wake[0].notify();
            if !p.listen.wait(PATIENCE) {
                lost += 1;
            }
        }
        let wall = t0.elapsed().as_secs_f64();
        Ok((
            wall,
            (crate::clock::thread_cpu_ns() as f64 * 1e-9) - cpu0,
            lost,
        ))
    });
    let (wall_s, driver_s, lost) = driver
        .join()
        .map_err(|_| io::Error::other("the floor's driver thread panicked"))??;
    let children_s = reap(&ready, &ns, &[host, controller]);
    let per = |s: f64| s * 1e6 / f64::from(rounds.max(1));
    Ok(Serial {
        wall_us: per(wall_s),
        cpu_us: per(driver_s + children_s),
        lost,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// This process's floors' files in /dev/shm; the tests that look take
    /// turns (under `cargo test` they share the process).
    fn leftovers() -> Vec<std::fs::DirEntry> {
        let mine = format!("tonus_floor_{}_", std::process::id());
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&mine))
            .collect()
    }

    static TURNS: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// A floor at real-time priorities runs there, or says it could not:
    /// never a floor at normal priority read as one in real time.
    #[test]
    fn a_floor_at_real_time_priorities_runs_there_or_says_why_not() {
        let _turn = TURNS.lock().unwrap_or_else(|e| e.into_inner());
        let roles = Fifo {
            driver: 49,
            controller: 48,
            host: 46,
        };
        // Priorities no kernel grants (SCHED_FIFO ends at 99).
        for refused in [
            Fifo {
                controller: 100,
                ..roles
            },
            Fifo {
                driver: 100,
                ..roles
            },
        ] {
            let e = periodic_us(1_000_000, 20, None, Some(refused), Mechanism::Futex).unwrap_err();
            assert!(e.to_string().contains("SCHED_FIFO"), "{e}");
        }
        // Where this process may use real time, the floor runs in it.
        let may = std::thread::spawn(|| enter_fifo(49)).join().unwrap();
        let r = periodic_us(1_000_000, 50, None, Some(roles), Mechanism::Futex);
        assert_eq!(r.is_ok(), may, "{r:?}");
        let left = leftovers();
        assert!(left.is_empty(), "{left:?}");
    }

    /// Every round's three wake-ups arrive, with either mechanism, and
    /// neither floor leaves anything in /dev/shm.
    #[test]
    fn a_serial_round_trip_loses_no_wake_up() {
        let _turn = TURNS.lock().unwrap_or_else(|e| e.into_inner());
        for (m, cpu) in [
            (Mechanism::Futex, None),
            (Mechanism::Futex, Some(0)),
            (Mechanism::Socket, None),
        ] {
            let s = serial_us(2000, cpu, m).unwrap();
            assert_eq!(s.lost, 0, "{} on {cpu:?}: {s:?}", m.name());
            assert!(s.cpu_us > 0.0 && s.wall_us > 0.0, "{s:?}");
            // And the periodic floor, 50 cycles at 1 kHz.
            assert!(periodic_us(1_000_000, 50, None, None, m).unwrap() > 0.0);
        }
        let left = leftovers();
        assert!(left.is_empty(), "{left:?}");
    }
}
