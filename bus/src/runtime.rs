//! Zenoh's own thread pools, chosen per process by the launcher through `ZENOH_RUNTIME`
//! (zenoh-runtime reads it once, when the first session opens).
//!
//! By default Zenoh runs its receive (`rx`, 2 threads), transmit (`tx`), network (`net`),
//! acceptor (`acc`) and application (`app`) tasks on five pools. A message an agent receives is
//! then decoded on an `rx` thread, the law runs in our callback there, and the torque it puts is
//! written by a `tx` thread: one wake-up of another thread per message. With 12 processes on
//! 2 cores those wake-ups dominate. [`COMPACT`] hands every pool over to a single `app` thread,
//! so receive, callback and transmit run on one thread and a put is written without waking
//! anyone. Measured (BENCHMARKS.md "Zenoh's thread pools"): lockstep 881 -> 1218 ticks/s.
//!
//! Only for processes whose receive callbacks put a bounded amount (at most what they
//! received): the agents, the simulator (it publishes from its own thread) and the
//! tender-service. The chaos proxy and the router publish bursts from receive callbacks; on one
//! thread a blocking put on a full queue would wait for the transmit task of its own thread
//! (measured: the proxy closed its transport after 9 s), so they keep Zenoh's pools.

/// The most robots an agent host may run on the compact runtime. Each received batch runs one
/// callback per robot on the one thread, and each puts a shared-data message and a torque; a
/// host of 256 robots filled its transmit queue inside one batch and, its transmit task being
/// that same thread, wedged: "Unable to push non droppable network message ... Closing
/// transport", every controller lost (2026-12-17, generated 256-robot scenario, lockstep).
/// 128 ran clean; 64 leaves a factor of two. Larger hosts keep Zenoh's pools (256 in one host
/// ran clean on them).
pub const COMPACT_MAX_ROBOTS_PER_PROCESS: usize = 64;

/// The environment variable zenoh-runtime reads.
pub const ENV: &str = "ZENOH_RUNTIME";

/// Every Zenoh pool handed over to one `app` worker thread (RON, zenoh-runtime's syntax).
pub const COMPACT: &str =
    "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app), app: (worker_threads: 1))";

/// The `ZENOH_RUNTIME` a child should get: None when the user set one (theirs wins, it is
/// inherited) or when `compact` is off.
pub fn child_env(compact: bool) -> Option<(&'static str, &'static str)> {
    (compact && std::env::var_os(ENV).is_none()).then_some((ENV, COMPACT))
}
