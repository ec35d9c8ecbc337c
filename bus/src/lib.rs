//! `formation-bus`: the only crate that knows Zenoh.
//!
//! - [`BusArgs`]: the flags every process shares (`--connect`, `--listen`, `--zenoh-config`,
//!   `--prefix`), like zenoh's `examples/src/lib.rs`;
//! - [`Bus`]: a session opened from explicit endpoints with multicast scouting off, and typed
//!   helpers: binary/JSON publishers, subscribers that hand raw payloads to a callback,
//!   queryables, queries, liveliness tokens and waits;
//! - [`Tasks`], [`serve`], [`serve_json`], [`Throttle`]: the plumbing every process shares
//!   (tracked tasks awaited on shutdown, queryable servers, throttled warnings);
//! - [`runtime`]: the `ZENOH_RUNTIME` the launcher gives each child (Zenoh's thread pools);
//! - [`cancel_on_signals`] and [`init_tracing`]: one cancellation token per process, logs to
//!   stderr.

pub mod acl;
mod alive;
mod args;
mod bus;
mod error;
mod handles;
mod process;
pub mod runtime;
mod shutdown;
mod tls;

pub use args::{
    BusArgs, ENV_CERTS, ENV_CONNECT, ENV_IDENTITY, ENV_PREFIX, ENV_RUN_ID, ENV_ZENOH_CONFIG, Mode, ModeArgs,
    SESSION_ENV, ScenarioLoadError, SessionMode, ToArgs, identity, is_loopback_endpoint, load_scenario, new_run_id,
    non_negative, positive, push_flag, push_opt, push_switch, read_scenario, run_id,
};
pub use bus::{
    Bus, BusError, Incoming, LOCKSTEP_TOKEN_LOSS_GRACE, Publisher, QueryRequest, ROUTER_LISTENING, Replies, Reply,
    StrayCounts, TOKEN_LOSS_GRACE, Token, WatchedSub, token_loss_grace,
};
pub use process::{Tasks, Throttle, serve, serve_command, serve_json};
pub use shutdown::{
    EXIT_DIVERGED, EXIT_REFLEX, WATCH_PARENT_ENV, cancel_on_signals, init_tracing, signal_exit_code, stop_signal,
};
pub use tokio_util::sync::CancellationToken;
