//! tonus's iceoryx2 service variant: `ipc::Service` in everything that
//! crosses a process (shared memory, storage, connections, events), with a
//! reference-counted handle that recycles its memory.
//!
//! iceoryx2 0.10 keeps each loaned sample's bookkeeping in a new
//! reference-counted allocation (its `ArcThreadSafetyPolicy`; `ipc::Service`
//! uses an `Rc`, 48 bytes per sample), so every publish mallocs. A service
//! variant chooses that policy: [`Recycled`] is an `Rc` whose block, once
//! freed, goes to a free list of the thread and is taken again by the next
//! loan. In a loop's steady state a publish then allocates nothing. The
//! processes of a namespace see the same shared memory whichever variant
//! opened it (the Python example's `ipc` service reads it too).

use core::cell::Cell;
use core::fmt::{self, Debug};
use core::marker::PhantomData;
use core::ops::Deref;
use core::ptr::NonNull;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;
use std::alloc::Layout;

/// The service variant every tonus port is opened with.
#[derive(Debug, Clone)]
pub struct Service {}

impl iceoryx2::service::Service for Service {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::recommended::Ipc;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = Recycled<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<Service> for Service {}

/// A block of the free lists: every handle whose count and value fit in it.
const BLOCK: Layout = match Layout::from_size_align(64, 16) {
    Ok(l) => l,
    Err(_) => panic!("a 64-byte block"),
};

/// A free block, linked to the next.
struct Free {
    next: *mut Free,
}

thread_local! {
    // No destructor: the blocks still listed when a thread ends are left
    // (a few per port the thread used).
    static FREE: Cell<*mut Free> = const { Cell::new(core::ptr::null_mut()) };
}

/// A block of `layout`: a recycled one where it fits one, else the allocator's.
fn take(layout: Layout) -> Result<NonNull<u8>, ArcSyncPolicyCreationError> {
    if fits(layout) {
        let head = FREE.try_with(Cell::get).unwrap_or(core::ptr::null_mut());
        if let Some(head) = NonNull::new(head) {
            // SAFETY: a listed block is ours and free; its first word is the link.
            let next = unsafe { (*head.as_ptr()).next };
            let _ = FREE.try_with(|f| f.set(next));
            return Ok(head.cast());
        }
    }
    let layout = if fits(layout) { BLOCK } else { layout };
    // SAFETY: a layout of non-zero size (it holds a count).
    NonNull::new(unsafe { std::alloc::alloc(layout) })
        .ok_or(ArcSyncPolicyCreationError::InsufficientResources)
}

/// Gives back a block [`take`] gave for `layout`.
///
/// # Safety
/// `p` came from `take(layout)` and nothing uses it any more.
unsafe fn give(p: NonNull<u8>, layout: Layout) {
    if fits(layout) {
        let block = p.cast::<Free>().as_ptr();
        let listed = FREE.try_with(|f| {
            // SAFETY: the block is free and large enough for the link.
            unsafe { block.write(Free { next: f.get() }) };
            f.set(block);
        });
        if listed.is_err() {
            // The thread is ending: back to the allocator.
            // SAFETY: allocated with BLOCK.
            unsafe { std::alloc::dealloc(p.as_ptr(), BLOCK) };
        }
    } else {
        // SAFETY: allocated with this layout.
        unsafe { std::alloc::dealloc(p.as_ptr(), layout) };
    }
}

fn fits(layout: Layout) -> bool {
    layout.size() <= BLOCK.size() && layout.align() <= BLOCK.align()
}

struct Inner<T> {
    count: Cell<usize>,
    value: T,
}

/// A single-threaded reference-counted handle (as iceoryx2's
/// `SingleThreaded`, an `Rc`) whose memory is recycled through the
/// thread's free list. Not `Send`: a port and its samples stay on the
/// thread that made them.
pub struct Recycled<T: Send + Debug + Abandonable> {
    inner: NonNull<Inner<T>>,
    _rc: PhantomData<std::rc::Rc<T>>,
}

impl<T: Send + Debug + Abandonable> Recycled<T> {
    fn inner(&self) -> &Inner<T> {
        // SAFETY: the block lives while a handle counts it.
        unsafe { self.inner.as_ref() }
    }
}

impl<T: Send + Debug + Abandonable> Clone for Recycled<T> {
    fn clone(&self) -> Self {
        let c = &self.inner().count;
        c.set(c.get() + 1);
        Self {
            inner: self.inner,
            _rc: PhantomData,
        }
    }
}

impl<T: Send + Debug + Abandonable> Drop for Recycled<T> {
    fn drop(&mut self) {
        let c = &self.inner().count;
        let left = c.get() - 1;
        c.set(left);
        if left == 0 {
            // SAFETY: the last handle: the value is dropped once, then its block is free.
            unsafe {
                core::ptr::drop_in_place(self.inner.as_ptr());
                give(self.inner.cast(), Layout::new::<Inner<T>>());
            }
        }
    }
}

impl<T: Send + Debug + Abandonable> Debug for Recycled<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Recycled")
            .field("value", &self.inner().value)
            .finish()
    }
}

impl<T: Send + Debug + Abandonable> Abandonable for Recycled<T> {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // SAFETY: the caller's contract: `this` is a live handle, not used after.
        let this = unsafe { this.as_ref() };
        let c = &this.inner().count;
        if c.get() == 1 {
            // The last handle: abandon the value (its resources are left as
            // they are); the block is left too.
            // SAFETY: the value is valid and not used after this.
            unsafe { T::abandon_in_place(NonNull::from(&this.inner().value)) };
        } else {
            c.set(c.get() - 1);
        }
    }
}

/// What [`Recycled::lock`] gives: the value, borrowed.
pub struct Guard<'parent, T: Send + Debug> {
    value: &'parent T,
}

impl<T: Send + Debug> Deref for Guard<'_, T> {
    type Target = T;

    fn deref(&self) -> &T {
        self.value
    }
}

impl<'parent, T: Send + Debug + Abandonable> LockGuard<'parent, T> for Guard<'parent, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for Recycled<T> {
    type LockGuard<'parent>
        = Guard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        let p = take(Layout::new::<Inner<T>>())?.cast::<Inner<T>>();
        // SAFETY: a free block of Inner<T>'s size and alignment or larger.
        unsafe {
            p.as_ptr().write(Inner {
                count: Cell::new(1),
                value,
            })
        };
        Ok(Self {
            inner: p,
            _rc: PhantomData,
        })
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        Guard {
            value: &self.inner().value,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Counted<'a>(&'a Cell<u32>);
    impl Drop for Counted<'_> {
        fn drop(&mut self) {
            self.0.set(self.0.get() + 1);
        }
    }
    impl Abandonable for Counted<'_> {
        unsafe fn abandon_in_place(_: NonNull<Self>) {}
    }
    // SAFETY: used on one thread only, in these tests.
    unsafe impl Send for Counted<'_> {}

    #[test]
    fn the_value_drops_once_with_its_last_handle_and_its_block_is_taken_again() {
        let drops = Cell::new(0);
        let a = Recycled::new(Counted(&drops)).unwrap();
        let first = a.inner.as_ptr() as usize;
        let b = a.clone();
        drop(a);
        assert_eq!(drops.get(), 0);
        assert!(core::ptr::eq(b.lock().0, &drops));
        drop(b);
        assert_eq!(drops.get(), 1);
        // The freed block is the next one given.
        let c = Recycled::new(Counted(&drops)).unwrap();
        assert_eq!(c.inner.as_ptr() as usize, first);
        drop(c);
        assert_eq!(drops.get(), 2);
    }

    #[test]
    fn a_value_larger_than_a_block_is_allocated_and_freed_as_itself() {
        #[derive(Debug)]
        struct Big([u64; 32]);
        impl Abandonable for Big {
            unsafe fn abandon_in_place(_: NonNull<Self>) {}
        }
        let a = Recycled::new(Big([7; 32])).unwrap();
        assert_eq!(a.lock().0[31], 7);
        drop(a);
    }
}
