//! Fault injection with no I/O: what the chaos proxy and the plant do *to* the fleet's links.
//! The `chaos` process, the `simulator` process and the in-process twin all run this code,
//! which is what makes a lockstep chaos run replayable from its seed and equal to its twin.
//!
//! - [`plan`]: `[chaos]` / plan files and their validation;
//! - [`engine`]: delay, loss (Bernoulli, Gilbert-Elliott), duplication, reordering, partition,
//!   per directed link, from per-link ChaCha8 streams;
//! - [`plant_links`]: sensor and actuator faults (the agent holds its last measurement, the
//!   plant its last torque);
//! - [`kernel`]: faults at a lab host's network stack (`layer = "kernel"`), carried out by
//!   `fleet up --lab-hosts` on the lab's links;
//! - [`process`]: planned process faults (crash, restart, pause of a named process at a sim
//!   time), carried out by `fleet up`.
//!
//! How the agents' data is routed and received (with or without faults) is [`crate::network`].

pub mod engine;
pub mod kernel;
pub mod plan;
pub mod plant_links;
pub mod process;

pub use engine::{Engine, Verdict};
pub use kernel::{KernelEffect, KernelFault};
pub use plan::{Channel, ChaosFile, ChaosPlan, Effect, Fault, FaultFile, Jitter, Scope};
pub use plant_links::PlantLinks;
pub use process::{AgentOutage, MAX_PAUSE_S, Process, ProcessAction, ProcessFault, Recovery};
