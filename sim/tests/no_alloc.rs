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

#[test]
fn control_and_plant_loop_allocates_nothing() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/h4-g2-b2.toml");
    let mut s = formation_core::scenario::Scenario::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
    s.sim.ticks = 20_000; // 20 s: crosses the tender switch at 15 s
    let marks = Mutex::new(Vec::with_capacity(2)); // sized up front: recording a mark allocates nothing
    let progress = |k: usize, _| {
        if k == 2_000 || k == 19_000 {
            let n = ALLOCATIONS.load(Ordering::Relaxed);
            marks.lock().unwrap().push(n);
        }
    };
    let opts = formation_sim::RunOptions { settling_history: true, progress: Some(&progress), progress_every: 1000 };
    let rec = formation_sim::run(&s, &opts);
    let m = marks.lock().unwrap().clone();
    assert_eq!(m.len(), 2);
    assert_eq!(m[1] - m[0], 0, "allocations in 17 000 ticks of the loop");
    assert!(rec.formation_error.len() > 1000);
}
