//! `chaos`: the relay every agent-to-agent message crosses.
//!
//! - [`topology`]: the topology timeline (graphs by sim time) and the tables handed to agents;
//! - [`relay`]: the process that forwards shared data along the graph in force.

pub mod relay;
pub mod topology;
