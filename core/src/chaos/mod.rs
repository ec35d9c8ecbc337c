//! The chaos layer with no I/O: fault plans, the seeded fault engine, the relay's routing of
//! shared data into per-receiver bundles, and the agent's inbox. The `chaos` process, the
//! agents and the in-process simulator all run this code, which is what makes a lockstep
//! chaos run replayable from its seed and equal to its in-process twin.
//!
//! - [`plan`]: `[chaos]` / plan files and their validation;
//! - [`engine`]: delay, loss (Bernoulli, Gilbert-Elliott), duplication, reordering, partition,
//!   per directed link, from per-link ChaCha8 streams;
//! - [`timeline`]: the topology timeline (graphs by sim time) as routing tables;
//! - [`relay`]: lockstep routing (deterministic bundles) and realtime routing;
//! - [`inbox`]: what an agent keeps: newest data per sender, duplicate/reorder/silence rules;
//! - [`plant_links`]: sensor and actuator faults (the agent holds its last measurement, the
//!   plant its last torque).

pub mod engine;
pub mod inbox;
pub mod plan;
pub mod plant_links;
pub mod relay;
pub mod timeline;

pub use engine::{Engine, Verdict};
pub use inbox::Inbox;
pub use plan::{Channel, ChaosFile, ChaosPlan, Effect, Fault, FaultFile, Jitter, Scope};
pub use plant_links::PlantLinks;
pub use relay::{LockstepRelay, Offer, Routed};
pub use timeline::Timeline;
