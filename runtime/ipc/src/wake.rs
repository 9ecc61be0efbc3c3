//! Wake-ups as a futex in shared memory: the loops' events.
//!
//! A wake-up event is one 32-bit counter in a small shared-memory file of
//! the namespace (`<prefix><event>.futex` in `/dev/shm`, removed with
//! the namespace's other files), and a count of the listeners asleep on it.
//! A notifier bumps the counter and makes the `futex` wake call only when
//! someone sleeps; a listener sleeps in `futex` wait while the counter is
//! the value it last saw, with a nanosecond timeout on CLOCK_MONOTONIC.
//! Every listener keeps its own last value, so each sees every wake-up
//! that came after its last wait (several at once read as one), and a
//! restarted role beside its predecessor is woken as well.
//!
//! The counter and the sleepers' count are read and written in sequential
//! consistency, so a notifier that finds nobody asleep bumped the counter
//! before a listener's `futex` wait compares it: that wait returns at once.
//! A wake-up costs one system call for the notifier and one for the
//! listener, where iceoryx2's socket events (what tonus used before) cost
//! a datagram's send, a poll and a receive (`tonus bench scale` prints both
//! floors).

use core::sync::atomic::{AtomicU32, Ordering};
use core::time::Duration;
use std::ffi::CString;

/// The shared word pair of an event.
#[repr(C)]
struct Word {
    /// Bumped by every notification.
    seq: AtomicU32,
    /// Listeners inside a futex wait.
    sleepers: AtomicU32,
}

/// The file's size: one cache line.
const SIZE: usize = 64;

/// An event's shared memory, mapped.
struct Mapping {
    word: *const Word,
}

// SAFETY: the mapping holds only atomics, shared by design between
// processes; it lives until the owner drops it.
unsafe impl Send for Mapping {}
// SAFETY: as above: every access is atomic.
unsafe impl Sync for Mapping {}

impl Mapping {
    /// Opens (creating it when missing) the event file `name`, a name
    /// without '/' of at most 255 bytes.
    fn open(name: &str) -> std::io::Result<Self> {
        let path = CString::new(format!("/{name}"))
            .map_err(|_| std::io::Error::other(format!("event name {name:?} holds a NUL")))?;
        // SAFETY: a valid C string; the flags and mode are plain integers.
        let fd = unsafe { libc::shm_open(path.as_ptr(), libc::O_CREAT | libc::O_RDWR, 0o600) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // Every opener sizes it: one that maps a file its creator has not
        // sized yet would fault on the first access. The size never shrinks.
        // SAFETY: our descriptor.
        let sized = unsafe { libc::ftruncate(fd, SIZE as libc::off_t) };
        let err = std::io::Error::last_os_error();
        if sized != 0 {
            // SAFETY: our descriptor.
            unsafe { libc::close(fd) };
            return Err(err);
        }
        // SAFETY: a shared read-write mapping of the file we just sized.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                SIZE,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                0,
            )
        };
        let err = std::io::Error::last_os_error();
        // SAFETY: our descriptor; the mapping keeps the file.
        unsafe { libc::close(fd) };
        if p == libc::MAP_FAILED {
            return Err(err);
        }
        Ok(Self {
            word: p.cast::<Word>(),
        })
    }

    fn word(&self) -> &Word {
        // SAFETY: mapped, sized and aligned (a page) for as long as `self`.
        unsafe { &*self.word }
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: the mapping this value made; nothing refers to it after.
        unsafe { libc::munmap(self.word.cast_mut().cast(), SIZE) };
    }
}

/// The file name of event `event` in the namespace of prefix `prefix`.
pub(crate) fn file_name(prefix: &str, event: &str) -> String {
    let event: String = event
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("{prefix}{event}.futex")
}

/// Wakes the listeners of an event.
pub struct FutexNotifier {
    map: Mapping,
}

impl FutexNotifier {
    pub(crate) fn open(file: &str) -> std::io::Result<Self> {
        Ok(Self {
            map: Mapping::open(file)?,
        })
    }

    /// Wakes every listener: one atomic add, and one system call when a
    /// listener sleeps.
    pub fn notify(&self) {
        let w = self.map.word();
        w.seq.fetch_add(1, Ordering::SeqCst);
        if w.sleepers.load(Ordering::SeqCst) > 0 {
            // SAFETY: a futex word of a live shared mapping; FUTEX_WAKE
            // reads nothing else.
            unsafe {
                libc::syscall(
                    libc::SYS_futex,
                    &w.seq as *const AtomicU32,
                    libc::FUTEX_WAKE,
                    i32::MAX,
                    core::ptr::null::<libc::timespec>(),
                    core::ptr::null::<u32>(),
                    0u32,
                )
            };
        }
    }
}

/// Sleeps until an event's next wake-up.
pub struct FutexListener {
    map: Mapping,
    /// The counter as this listener last saw it.
    seen: AtomicU32,
}

impl FutexListener {
    pub(crate) fn open(file: &str) -> std::io::Result<Self> {
        let map = Mapping::open(file)?;
        // Wake-ups before it listened are not its.
        let seen = AtomicU32::new(map.word().seq.load(Ordering::SeqCst));
        Ok(Self { map, seen })
    }

    /// Consumes every wake-up since the last call; `true` if there was any.
    /// A listener is drained by one thread at a time (each role's is its
    /// loop's).
    pub fn drain(&self) -> bool {
        let now = self.map.word().seq.load(Ordering::SeqCst);
        // `seen` is this listener's alone: a plain load and store (no
        // locked swap; a driver drains a doorbell per trainer every cycle).
        if self.seen.load(Ordering::Relaxed) == now {
            return false;
        }
        self.seen.store(now, Ordering::Relaxed);
        true
    }

    /// Waits up to `timeout` for a wake-up, consuming every pending one.
    /// `true` when woken; `false` on timeout or a signal.
    pub fn wait(&self, timeout: Duration) -> bool {
        if self.drain() {
            return true;
        }
        self.sleep(timeout);
        self.drain()
    }

    /// One futex wait while the counter is the value last seen; `false`
    /// when it timed out (a wake-up, a counter already changed or a
    /// signal end it early).
    fn sleep(&self, timeout: Duration) -> bool {
        let w = self.map.word();
        let seen = self.seen.load(Ordering::Relaxed);
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        w.sleepers.fetch_add(1, Ordering::SeqCst);
        // SAFETY: a futex word of a live shared mapping and a valid
        // relative timeout; the kernel sleeps only while the word is `seen`.
        let rc = unsafe {
            libc::syscall(
                libc::SYS_futex,
                &w.seq as *const AtomicU32,
                libc::FUTEX_WAIT,
                seen,
                &ts as *const libc::timespec,
                core::ptr::null::<u32>(),
                0u32,
            )
        };
        let timed_out =
            rc != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ETIMEDOUT);
        w.sleepers.fetch_sub(1, Ordering::SeqCst);
        !timed_out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    struct Removed(String);
    impl Drop for Removed {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(format!("/dev/shm/{}", self.0));
        }
    }

    fn event(test: &str) -> Removed {
        Removed(file_name(
            &format!("tonus_test_futex_{}_{test}.", std::process::id()),
            "tonus/wake/x",
        ))
    }

    #[test]
    fn a_wake_up_before_the_wait_is_kept_and_taken_once() {
        let e = event("kept");
        let n = FutexNotifier::open(&e.0).unwrap();
        let l = FutexListener::open(&e.0).unwrap();
        assert!(!l.drain(), "nothing before");
        n.notify();
        n.notify();
        assert!(l.wait(Duration::from_secs(5)), "at once");
        let t = Instant::now();
        assert!(!l.wait(Duration::from_millis(20)), "two read as one");
        assert!(
            t.elapsed() >= Duration::from_millis(19),
            "slept the timeout"
        );
    }

    #[test]
    fn a_sleeping_listener_is_woken_by_another_thread_and_each_listener_sees_it() {
        let e = event("woken");
        let n = FutexNotifier::open(&e.0).unwrap();
        let a = FutexListener::open(&e.0).unwrap();
        let b = FutexListener::open(&e.0).unwrap();
        for _ in 0..100 {
            // The kernel ends the sleep (or finds the counter changed before
            // it): a notification that wakes nobody lets it time out.
            let woken = std::thread::scope(|s| {
                let h = s.spawn(|| a.sleep(Duration::from_secs(2)));
                std::thread::sleep(Duration::from_millis(1));
                n.notify();
                h.join().unwrap()
            });
            assert!(woken, "timed out: the notification woke nobody");
            assert!(a.drain(), "and then the wake-up is there");
            assert!(b.drain(), "the other listener saw it too");
        }
    }

    #[test]
    fn an_event_name_becomes_a_file_of_its_namespace() {
        assert_eq!(
            file_name("tonus.elbow-1.", "tonus/wake/driver"),
            "tonus.elbow-1.tonus_wake_driver.futex"
        );
    }
}
