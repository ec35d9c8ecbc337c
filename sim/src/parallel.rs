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
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(p) => p.install(f),
            None => f(),
        }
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
    fn threads_are_capped_by_the_fleet_and_auto_keeps_small_fleets_on_one() {
        assert_eq!(Workers::new(8, 3).threads(), 3);
        assert_eq!(Workers::new(1, 10_000).threads(), 1);
        assert_eq!(auto_threads(AUTO_MIN_ROBOTS - 1), 1);
        assert!(auto_threads(AUTO_MIN_ROBOTS) >= 1);
    }
}
