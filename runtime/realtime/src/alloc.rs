//! A counting global allocator: each thread counts its own allocations,
//! so a loop thread can say how many of its cycles allocated.
//!
//! The `tonus` executable installs it (`#[global_allocator]`); a program
//! that does not reads `None` from [`thread_allocations`], never a 0 that
//! was not measured.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

/// The system allocator, counting every allocation (and reallocation) of
/// the calling thread. Frees are not counted: what the loop must not do is
/// ask for memory.
pub struct CountingAlloc;

static INSTALLED: AtomicBool = AtomicBool::new(false);

thread_local! {
    // A const-initialized Cell has no destructor: reading it never allocates
    // and works while a thread is being torn down.
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

#[inline]
fn count() {
    if !INSTALLED.load(Ordering::Relaxed) {
        INSTALLED.store(true, Ordering::Relaxed);
    }
    let _ = COUNT.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is passed to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// How many times the calling thread has allocated so far; `None` when
/// the program does not count (no [`CountingAlloc`] installed).
pub fn thread_allocations() -> Option<u64> {
    // Anything this program has run so far allocated once at least (the
    // standard library's own start-up does), so a counting allocator in
    // place has been seen by now.
    INSTALLED
        .load(Ordering::Relaxed)
        .then(|| COUNT.try_with(Cell::get).unwrap_or(0))
}
