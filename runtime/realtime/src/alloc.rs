//! Allocation counting at the C allocator: each thread counts its own
//! `malloc`, `calloc`, `realloc` and aligned allocations, so a loop thread
//! can say how many of its cycles allocated, whoever asked: tonus's own
//! code, iceoryx2, or a behaviour plugin (Rust or C), which calls the same
//! `malloc`.
//!
//! The `tonus` executable defines those symbols with
//! [`count_allocations!`](crate::count_allocations), which wins over the C
//! library's for every shared object of the process (glibc's documented
//! way of replacing malloc) and passes each call on to glibc's own
//! (`__libc_malloc` and the rest). A program that does not reads `None`
//! from [`thread_allocations`], never a 0 that was not measured.
//!
//! iceoryx2 connects a port to a peer that came (or lets go of one that
//! left) inside the next send or receive on it, and that allocates. The
//! port operations of `tonus-ipc` run in [`port_operation`], so those
//! allocations are counted apart ([`thread_port_allocations`]): a loop's
//! own work (its step, its roles' code, a plugin) is what remains. So are
//! the page faults of such a connection (it maps the peer's shared memory,
//! which locked memory faults in at once): from its first allocation to the
//! end of the port operation ([`thread_port_page_faults`]).

use core::ffi::c_void;
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

static INSTALLED: AtomicBool = AtomicBool::new(false);

thread_local! {
    // A const-initialized Cell has no destructor: reading it never allocates
    // and works while a thread is being torn down.
    static COUNT: Cell<u64> = const { Cell::new(0) };
    /// Of `COUNT`, those inside a [`port_operation`].
    static PORT_COUNT: Cell<u64> = const { Cell::new(0) };
    static IN_PORT: Cell<bool> = const { Cell::new(false) };
    /// The thread's (minor, major) page faults at the first allocation of
    /// the port operation under way; `None` while it has made none.
    static OP_FAULTS_FROM: Cell<Option<(u64, u64)>> = const { Cell::new(None) };
    /// (minor, major) page faults inside port operations that allocated.
    static PORT_FAULTS: Cell<(u64, u64)> = const { Cell::new((0, 0)) };
}

/// The calling thread's (minor, major) page faults; one system call, no
/// allocation (callable inside `malloc`).
pub(crate) fn faults_now() -> (u64, u64) {
    // SAFETY: getrusage writes into a struct we own.
    let mut u: libc::rusage = unsafe { core::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
    (u.ru_minflt.max(0) as u64, u.ru_majflt.max(0) as u64)
}

#[inline]
fn count() {
    if !INSTALLED.load(Ordering::Relaxed) {
        INSTALLED.store(true, Ordering::Relaxed);
    }
    let _ = COUNT.try_with(|c| c.set(c.get() + 1));
    if IN_PORT.try_with(Cell::get).unwrap_or(false) {
        let _ = PORT_COUNT.try_with(|c| c.set(c.get() + 1));
        if OP_FAULTS_FROM.try_with(Cell::get).ok().flatten().is_none() {
            let _ = OP_FAULTS_FROM.try_with(|f| f.set(Some(faults_now())));
        }
    }
}

/// Runs `f`, an operation on an iceoryx2 port (a send, a receive, a
/// notification), with the allocations it makes counted as the ports'
/// too ([`thread_port_allocations`]). Only the port call itself: never
/// code of the caller's, which would hide its allocations.
#[inline]
pub fn port_operation<R>(f: impl FnOnce() -> R) -> R {
    let outer = IN_PORT.try_with(|p| p.replace(true)).unwrap_or(false);
    let r = f();
    let _ = IN_PORT.try_with(|p| p.set(outer));
    // The outermost operation that allocated (a connection) closes its
    // page-fault count; one that did not costs nothing more.
    if !outer && let Some((minor, major)) = OP_FAULTS_FROM.try_with(Cell::take).ok().flatten() {
        let (m, j) = faults_now();
        let _ = PORT_FAULTS.try_with(|p| {
            let (pm, pj) = p.get();
            p.set((pm + m.saturating_sub(minor), pj + j.saturating_sub(major)));
        });
    }
    r
}

unsafe extern "C" {
    fn __libc_malloc(size: usize) -> *mut c_void;
    fn __libc_calloc(n: usize, size: usize) -> *mut c_void;
    fn __libc_realloc(p: *mut c_void, size: usize) -> *mut c_void;
    fn __libc_memalign(align: usize, size: usize) -> *mut c_void;
}

/// `malloc`, counted.
///
/// # Safety
/// As `malloc`.
pub unsafe fn malloc(size: usize) -> *mut c_void {
    count();
    // SAFETY: glibc's own malloc.
    unsafe { __libc_malloc(size) }
}

/// `calloc`, counted.
///
/// # Safety
/// As `calloc`.
pub unsafe fn calloc(n: usize, size: usize) -> *mut c_void {
    count();
    // SAFETY: glibc's own calloc.
    unsafe { __libc_calloc(n, size) }
}

/// `realloc`, counted.
///
/// # Safety
/// As `realloc`.
pub unsafe fn realloc(p: *mut c_void, size: usize) -> *mut c_void {
    count();
    // SAFETY: glibc's own realloc.
    unsafe { __libc_realloc(p, size) }
}

/// `memalign` and `aligned_alloc`, counted.
///
/// # Safety
/// As `memalign`.
pub unsafe fn memalign(align: usize, size: usize) -> *mut c_void {
    count();
    // SAFETY: glibc's own memalign.
    unsafe { __libc_memalign(align, size) }
}

/// `posix_memalign`, counted.
///
/// # Safety
/// As `posix_memalign`.
pub unsafe fn posix_memalign(out: *mut *mut c_void, align: usize, size: usize) -> i32 {
    if !align.is_power_of_two() || !align.is_multiple_of(core::mem::size_of::<usize>()) {
        return libc::EINVAL;
    }
    // SAFETY: as memalign; `out` is the caller's.
    unsafe {
        let p = memalign(align, size);
        if p.is_null() && size != 0 {
            return libc::ENOMEM;
        }
        *out = p;
    }
    0
}

/// Defines `malloc`, `calloc`, `realloc`, `memalign`, `aligned_alloc` and
/// `posix_memalign` in the executable that invokes it, counting each call
/// per thread ([`thread_allocations`]). Once per program, in its binary.
#[macro_export]
macro_rules! count_allocations {
    () => {
        /// `malloc`, counted per thread (tonus_realtime::alloc).
        ///
        /// # Safety
        /// As `malloc`.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn malloc(size: usize) -> *mut core::ffi::c_void {
            // SAFETY: the caller's contract, passed on.
            unsafe { $crate::alloc::malloc(size) }
        }
        /// `calloc`, counted per thread.
        ///
        /// # Safety
        /// As `calloc`.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn calloc(n: usize, size: usize) -> *mut core::ffi::c_void {
            // SAFETY: the caller's contract, passed on.
            unsafe { $crate::alloc::calloc(n, size) }
        }
        /// `realloc`, counted per thread.
        ///
        /// # Safety
        /// As `realloc`.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn realloc(
            p: *mut core::ffi::c_void,
            size: usize,
        ) -> *mut core::ffi::c_void {
            // SAFETY: the caller's contract, passed on.
            unsafe { $crate::alloc::realloc(p, size) }
        }
        /// `memalign`, counted per thread.
        ///
        /// # Safety
        /// As `memalign`.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn memalign(align: usize, size: usize) -> *mut core::ffi::c_void {
            // SAFETY: the caller's contract, passed on.
            unsafe { $crate::alloc::memalign(align, size) }
        }
        /// `aligned_alloc`, counted per thread.
        ///
        /// # Safety
        /// As `aligned_alloc`.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn aligned_alloc(
            align: usize,
            size: usize,
        ) -> *mut core::ffi::c_void {
            // SAFETY: the caller's contract, passed on.
            unsafe { $crate::alloc::memalign(align, size) }
        }
        /// `posix_memalign`, counted per thread.
        ///
        /// # Safety
        /// As `posix_memalign`.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn posix_memalign(
            out: *mut *mut core::ffi::c_void,
            align: usize,
            size: usize,
        ) -> i32 {
            // SAFETY: the caller's contract, passed on.
            unsafe { $crate::alloc::posix_memalign(out, align, size) }
        }
    };
}

/// How many times the calling thread has allocated so far; `None` when
/// the program does not count (no [`count_allocations!`](crate::count_allocations)).
pub fn thread_allocations() -> Option<u64> {
    // Anything this program has run so far allocated once at least (the
    // standard library's own start-up does), so a counting malloc in place
    // has been seen by now.
    INSTALLED
        .load(Ordering::Relaxed)
        .then(|| COUNT.try_with(Cell::get).unwrap_or(0))
}

/// The calling thread's (minor, major) page faults inside port operations
/// that allocated (connections), from their first allocation on.
pub fn thread_port_page_faults() -> (u64, u64) {
    PORT_FAULTS.try_with(Cell::get).unwrap_or((0, 0))
}

/// Of [`thread_allocations`], those made inside a [`port_operation`].
pub fn thread_port_allocations() -> Option<u64> {
    INSTALLED
        .load(Ordering::Relaxed)
        .then(|| PORT_COUNT.try_with(Cell::get).unwrap_or(0))
}
