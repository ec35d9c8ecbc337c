//! `formation-core`: the numerical truth of the formation fleet, with no I/O and no async.
//!
//! It implements the paper "Adaptive coupled-sliding-variable-based finite-time control of
//! composite formation for multi-robot systems" with the conventions of `shared/paper/ERRATA.md`
//! (cited as `ERRATA n` in the code):
//!
//! - [`graph`]: signed weighted digraphs, structural balance and the gauge Φ, directed spanning
//!   trees, the signed Laplacian and the left null vector π of ΦLΦ;
//! - [`dynamics`]: the planar 2-link Lagrange arm (M, C, g) and its regressor Y;
//! - [`control`]: sig^α, the coupled sliding variables ε and ξ, the torque and adaptation laws
//!   for formation (eqs 7-13) and tender tracking (eqs 29-34), and the non-finite-time variant;
//! - [`plant`]: every arm with its true parameters, integrated (RK4, Dormand-Prince) under
//!   held torques;
//! - [`faults`]: fault plans, the seeded fault engine, sensor and actuator link faults;
//! - [`network`]: the relay's routing and topology timeline, and the agent's inbox;
//! - [`protocol`]: one robot's tick and the plant's tick as state machines that every runner
//!   (processes, in-process run, chaos twin) drives;
//! - [`ids`]: robot numbers and the control clock; [`error`]: the configuration error;
//! - [`scenario`]: the TOML scenario format, its validation, the paper's formations and tracking
//!   signal, and a generator for large fleets.
//!
//! Robots are numbered from 1 in every file, message and error (as in the paper); internally
//! they are indices from 0.

pub mod control;
pub mod dynamics;
pub mod error;
pub mod faults;
pub mod graph;
pub mod ids;
pub mod messages;
pub mod network;
pub mod num;
pub mod plant;
pub mod protocol;
pub mod scenario;

pub use ids::{Ids, RobotId, SimClock};

/// Index of a robot inside the library (0-based). Files and messages use `index + 1`.
pub type AgentIndex = usize;

/// The 1-based robot number shown to users for a 0-based index.
#[inline]
pub fn robot_number(index: AgentIndex) -> usize {
    index + 1
}
