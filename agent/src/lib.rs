//! The `agent` process: one robot's controller on the fleet bus.
//!
//! - [`neighbours`]: the in-neighbour table and the per-sender duplicate / reorder rules;
//! - [`node`]: the process (flags, start-up, the control loop).

pub mod neighbours;
pub mod node;
