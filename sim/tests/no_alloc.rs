//! The hot loop allocates nothing: a counting global allocator sees no allocation between two
//! progress callbacks in the middle of a run (after every buffer was sized).

#![allow(unsafe_code)] // a GlobalAlloc wrapper is unsafe by definition; it only counts
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations counted between ticks `from` and `to` of a run of `s` on `threads` threads.
fn allocations_between(
    s: &formation_core::scenario::Scenario,
    threads: usize,
    from: usize,
    to: usize,
    history: bool,
) -> usize {
    let marks = Mutex::new(Vec::with_capacity(2)); // sized up front: recording a mark allocates nothing
    let progress = |k: usize, _| {
        if k == from || k == to {
            let n = ALLOCATIONS.load(Ordering::Relaxed);
            marks.lock().unwrap().push(n);
        }
    };
    let opts = formation_sim::RunOptions {
        settling_history: history,
        progress: Some(&progress),
        progress_every: 100,
        threads,
    };
    let rec = formation_sim::run(s, &opts);
    assert!(rec.end.is_none() && rec.formation_error.len() > 5);
    assert_eq!(rec.threads, threads);
    let m = marks.lock().unwrap().clone();
    assert_eq!(m.len(), 2);
    m[1] - m[0]
}

/// One test (the counter is global: two tests of this binary running at once would count
/// each other's allocations).
#[test]
fn control_and_plant_loop_allocates_nothing() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/h4-g2-b2.toml");
    let mut s = formation_core::scenario::Scenario::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
    s.sim.ticks = 20_000; // 20 s: crosses the tender switch at 15 s
    assert_eq!(allocations_between(&s, 1, 2_000, 19_000, true), 0, "allocations in 17 000 ticks of the loop");
    // A large fleet with its robots spread over two threads: the hand-over allocates nothing either.
    let g = formation_core::scenario::validate(formation_core::scenario::generate(512, 0.6)).unwrap();
    assert_eq!(allocations_between(&g, 2, 100, 500, false), 0, "allocations in 400 ticks on 2 threads");
}
