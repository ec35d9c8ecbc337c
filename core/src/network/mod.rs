//! The agents' network side with no I/O: how a robot's shared data reaches its in-neighbours.
//!
//! - [`timeline`]: the topology timeline (graphs by sim time) as routing tables;
//! - [`relay`]: lockstep routing (deterministic bundles) and realtime routing, each message
//!   passed through the fault [`crate::faults::Engine`];
//! - [`inbox`]: what an agent keeps: newest data per sender, duplicate/reorder/silence rules.
//!
//! The `chaos` process runs the relay, the agents their inbox, and the in-process twin both.

pub mod inbox;
pub mod relay;
pub mod timeline;

pub use inbox::Inbox;
pub use relay::{LockstepRelay, Offer, Routed};
pub use timeline::Timeline;
