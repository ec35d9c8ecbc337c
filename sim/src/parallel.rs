//! A tick's robots over threads, for large fleets (`fleet sim --threads`, `fleet bench`).
//!
//! Within a tick of the in-process run ([`crate::run`]) the per-robot phases — the data each
//! robot shares, its law step, its arm's control period — read only that robot's own state and
//! data fixed before the phase begins (the tick's sensor samples, the tick's shared data), and
//! write only that robot's slots; nothing is summed across robots. So the robots may be split
//! over threads in any way and every robot still computes the same numbers in the same order as
//! in the single-threaded loop: the run is identical bit for bit, whatever the thread count
//! (tested: `sim/tests/threads.rs`). What is not per robot (sensing, the torque limits, the state
//! check, the recorder's formation error) stays on one thread, between the phases.
//!
//! The threads are a [rayon] pool of `threads` workers that is the run's own (not the global
//! pool, so that nested runs such as `fleet reproduce`'s do not share it): the loop runs on one
//! worker and each phase halves the robots with `rayon::join` down to a grain, the other workers
//! stealing halves. A phase then costs a few microseconds of hand-over, which pays only for
//! fleets of hundreds of robots: [`auto_threads`] (BENCHMARKS.md has the figures).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use formation_core::plant::ArmSpan;
use rayon::ThreadPool;

/// Fleets from this size get every core when the thread count is left to [`auto_threads`]
/// (below it the hand-over of a phase costs more than it saves: BENCHMARKS.md).
pub const AUTO_MIN_ROBOTS: usize = 128;

/// The threads a run of `robots` robots uses when none is asked for: every core the process may
/// use for [`AUTO_MIN_ROBOTS`] robots or more, else one.
pub fn auto_threads(robots: usize) -> usize {
    if robots < AUTO_MIN_ROBOTS {
        return 1;
    }
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// How long a standing-by worker looks for a phase's work without finding any before it goes
/// back to the pool's own sleeping (then it is woken for each phase again: slower, never wrong).
/// A tick's serial part (sensing, torque limits, the state check, the recorder) lasts well
/// under this even for 16 384 robots; the bound keeps a worker from spinning through a long
/// pause of the machine or of the run's caller.
const STAND_BY_IDLE: Duration = Duration::from_millis(20);

/// Executes the pool's pending work (the halves of the phases) as it appears, until `done` or
/// until `idle` passes without any.
fn stand_by(done: &AtomicBool, idle: Duration) {
    let mut last_work = Instant::now();
    let mut polls = 0u32;
    while !done.load(Ordering::Acquire) {
        if rayon::yield_now() == Some(rayon::Yield::Executed) {
            last_work = Instant::now();
            polls = 0;
            continue;
        }
        std::hint::spin_loop();
        polls = polls.wrapping_add(1);
        // Every 64 idle polls (a few microseconds): the clock, and the core to any other
        // thread that is ready to run (several runs at once, the machine's own work).
        if polls.is_multiple_of(64) {
            if last_work.elapsed() > idle {
                return;
            }
            std::thread::yield_now();
        }
    }
}

/// Sets its flag when dropped.
struct SetOnDrop(Arc<AtomicBool>);

impl Drop for SetOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// Work that can be cut in two at any index and done on any thread.
pub(crate) trait Part: Sized + Send {
    /// Robots in the part.
    fn len(&self) -> usize;
    /// The first `at` robots and the rest.
    fn split_at(self, at: usize) -> (Self, Self);
}

impl Part for ArmSpan<'_> {
    fn len(&self) -> usize {
        ArmSpan::len(self)
    }
    fn split_at(self, at: usize) -> (Self, Self) {
        ArmSpan::split_at(self, at)
    }
}

/// Two per-robot slices of the same robots, from robot index `first`.
pub(crate) struct Robots<'a, A, B> {
    /// Index of the first robot of the part.
    pub first: usize,
    /// First slice (e.g. the controllers).
    pub a: &'a mut [A],
    /// Second slice (e.g. their outputs).
    pub b: &'a mut [B],
}

impl<'a, A, B> Robots<'a, A, B> {
    /// Every robot of `a` and `b` (same length).
    pub fn all(a: &'a mut [A], b: &'a mut [B]) -> Self {
        debug_assert_eq!(a.len(), b.len());
        Self { first: 0, a, b }
    }
}

impl<A: Send, B: Send> Part for Robots<'_, A, B> {
    fn len(&self) -> usize {
        self.a.len()
    }
    fn split_at(self, at: usize) -> (Self, Self) {
        let (a0, a1) = self.a.split_at_mut(at);
        let (b0, b1) = self.b.split_at_mut(at);
        (Self { first: self.first, a: a0, b: b0 }, Self { first: self.first + at, a: a1, b: b1 })
    }
}

/// The threads of one run: none (the calling thread alone) or a pool.
pub(crate) struct Workers {
    pool: Option<ThreadPool>,
    /// Parts of at most this many robots are not split further.
    grain: usize,
}

impl Workers {
    /// `threads` threads (0: [`auto_threads`]) for a fleet of `robots`. More threads than
    /// robots are not started; if the pool cannot be started the run says so and goes on one
    /// thread (the results are the same).
    pub fn new(threads: usize, robots: usize) -> Self {
        let threads = if threads == 0 { auto_threads(robots) } else { threads }.min(robots.max(1));
        // Four parts per thread: a worker that finishes early steals from a slower one.
        Self::with_grain(threads, robots.div_ceil(threads * 4).max(8))
    }

    /// `threads` threads splitting parts down to `grain` robots (tests split down to one).
    pub fn with_grain(threads: usize, grain: usize) -> Self {
        if threads <= 1 {
            return Self { pool: None, grain: usize::MAX };
        }
        let pool =
            rayon::ThreadPoolBuilder::new().num_threads(threads).thread_name(|i| format!("fleet-sim-{i}")).build();
        match pool {
            Ok(pool) => Self { pool: Some(pool), grain },
            Err(e) => {
                tracing::warn!(threads, error = %e, "cannot start the run's threads: running on one");
                Self { pool: None, grain: usize::MAX }
            }
        }
    }

    /// Threads the run uses.
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, ThreadPool::current_num_threads)
    }

    /// Runs `f` (the whole loop) on the run's threads.
    ///
    /// The other workers stand by for the loop's phases ([`stand_by`]) instead of going to
    /// sleep between them: a tick has three phases, and a sleeping worker woken for each costs
    /// tens to hundreds of microseconds on a virtual machine (BENCHMARKS.md).
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        let Some(p) = &self.pool else { return f() };
        p.install(|| {
            let done = Arc::new(AtomicBool::new(false));
            let lead = rayon::current_thread_index();
            // Spawned from the loop's worker, the stand-by jobs sit at the bottom of its
            // queue, where the other workers steal first.
            for _ in 1..p.current_num_threads() {
                let done = Arc::clone(&done);
                rayon::spawn(move || {
                    // The loop's own worker may pop one while it waits: it returns at once.
                    if rayon::current_thread_index() != lead {
                        stand_by(&done, STAND_BY_IDLE);
                    }
                });
            }
            // Also when `f` panics: the workers stop standing by.
            let _end = SetOnDrop(done);
            f()
        })
    }

    /// `f` over every robot of `part`, split over the threads (call inside [`Self::install`]).
    pub fn each<P: Part>(&self, part: P, f: &(impl Fn(P) + Sync)) {
        if self.pool.is_none() || part.len() <= self.grain {
            f(part);
            return;
        }
        let half = part.len() / 2;
        let (a, b) = part.split_at(half);
        rayon::join(|| self.each(a, f), || self.each(b, f));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_robot_is_visited_once_whatever_the_split() {
        for (threads, n) in [(1, 10), (2, 1000), (3, 1001), (2, 1), (4, 3)] {
            let w = Workers::new(threads, n);
            let mut seen = vec![0u32; n];
            let mut index = vec![0usize; n];
            w.install(|| {
                w.each(Robots::all(&mut seen, &mut index), &|p: Robots<'_, u32, usize>| {
                    for (k, (s, i)) in p.a.iter_mut().zip(p.b.iter_mut()).enumerate() {
                        *s += 1;
                        *i = p.first + k;
                    }
                });
            });
            assert!(seen.iter().all(|&s| s == 1), "threads {threads}, n {n}");
            assert!(index.iter().enumerate().all(|(k, &i)| i == k), "first indices, threads {threads}, n {n}");
        }
    }

    #[test]
    fn a_worker_standing_by_returns_when_the_run_ends_or_idles() {
        // Idle (here no pool at all, so never any work): it returns after the bound.
        let start = Instant::now();
        stand_by(&AtomicBool::new(false), Duration::from_millis(5));
        assert!(start.elapsed() >= Duration::from_millis(5));
        // A loop that panics still ends its stand-by jobs: the pool runs the next loop, whose
        // halves the other worker takes.
        let w = Workers::new(2, 1000);
        let hit = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| w.install(|| panic!("in the loop"))));
        assert!(hit.is_err());
        let mut seen = vec![0u32; 1000];
        let mut index = vec![0usize; 1000];
        let other = std::sync::atomic::AtomicUsize::new(0);
        for _ in 0..50 {
            w.install(|| {
                let lead = rayon::current_thread_index();
                w.each(Robots::all(&mut seen, &mut index), &|p: Robots<'_, u32, usize>| {
                    if rayon::current_thread_index() != lead {
                        other.fetch_add(1, Ordering::Relaxed);
                    }
                    for s in p.a.iter_mut() {
                        *s += 1;
                    }
                    std::thread::sleep(Duration::from_micros(200));
                });
            });
        }
        assert!(seen.iter().all(|&s| s == 50));
        assert!(other.load(Ordering::Relaxed) > 0, "the second worker never took a part");
    }

    #[test]
    fn threads_are_capped_by_the_fleet_and_auto_keeps_small_fleets_on_one() {
        assert_eq!(Workers::new(8, 3).threads(), 3);
        assert_eq!(Workers::new(1, 10_000).threads(), 1);
        assert_eq!(auto_threads(AUTO_MIN_ROBOTS - 1), 1);
        assert!(auto_threads(AUTO_MIN_ROBOTS) >= 1);
    }
}
