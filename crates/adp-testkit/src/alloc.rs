//! A counting allocator, for tests that a hot path allocates nothing once warm.
//!
//! A test binary installs it with
//! `#[global_allocator] static GLOBAL: adp_testkit::alloc::Counting = adp_testkit::alloc::Counting;`
//! and reads [`allocations`] before and after the code under test. The count is the
//! calling thread's own: the test harness runs tests on parallel threads and allocates on
//! its own (names, results, captured output), and none of that is counted against the
//! code under test, which must run on the test's thread.
#![allow(unsafe_code)] // a GlobalAlloc implementation is unsafe by definition

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting every allocation and reallocation per thread.
pub struct Counting;

thread_local! {
    // `const`, of a type without `Drop`: reading it never allocates, registers no
    // destructor, and works while the thread is being torn down.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// Allocations and reallocations made so far by the calling thread.
pub fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

fn count() {
    // `try_with`: a thread's last allocations may come after its locals are gone.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards to the system allocator; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static GLOBAL: Counting = Counting;

    #[test]
    fn counts_this_threads_allocations_only() {
        let before = allocations();
        // Another thread allocates 1000 times while this one counts.
        let theirs = std::thread::spawn(|| {
            let before = allocations();
            let v: Vec<Box<u32>> = (0..1000).map(Box::new).collect();
            assert_eq!(v.len(), 1000);
            allocations() - before
        })
        .join()
        .unwrap();
        let v: Vec<Box<u32>> = (0..10).map(Box::new).collect();
        let mine = allocations() - before;
        // Its 1000 boxes (and its vector) are its own; this thread made 10 boxes, a
        // vector, and the spawn's bookkeeping.
        assert!(theirs >= 1001, "{theirs}");
        assert!((11..100).contains(&mine), "{mine}");
        assert_eq!(v.len(), 10);
    }
}
