//! The `agent` process: one robot's controller on the fleet bus.
//!
//! - [`node`]: the process (flags, start-up, the callbacks and the watchdog), a thin driver of
//!   `formation_core::protocol::AgentMachine`: the protocol of a tick (the law, the inbox's
//!   neighbour rules, the lockstep wait, refused steps) is written once there, shared with the
//!   in-process twin.

pub mod node;
