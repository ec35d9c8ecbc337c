//! The simulator: the plant with the true parameters of every arm, and the in-process fleet.
//!
//! - [`plant`]: every arm's state and its integration under held torques (sampled data);
//! - [`integrate`]: fixed-step RK4 and adaptive Dormand-Prince 5(4) for one arm;
//! - [`inprocess`]: plant + one [`formation_core::control::AgentController`] per robot in one
//!   process, with the information pattern of the scenario;
//! - [`record`]: what a run records and the metrics of `metrics.json`;
//! - [`output`]: trajectory.csv, metrics.json, PNG/SVG figures and report.md of a run.

pub mod inprocess;
pub mod integrate;
pub mod node;
pub mod output;
pub mod plant;
pub mod record;

pub use inprocess::{RunOptions, run};
pub use plant::{ArmState, Plant};
pub use record::{Metrics, Recording};
