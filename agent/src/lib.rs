//! The `agent` process: one robot's controller on the fleet bus.
//!
//! - [`node`]: the process (flags, start-up, the control loop). The neighbour rules (bundles,
//!   duplicates, reordering, silence) are `formation_core::chaos::Inbox`, shared with the
//!   in-process simulator.

pub mod node;
