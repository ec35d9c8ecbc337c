//! `formation-sim`: in-process runs and the outputs of a run, with no network, no async runtime
//! and no Zenoh (the `simulator` process is a thin crate on top).
//!
//! - [`inprocess`]: the plant and one controller per robot in one loop, driving the same
//!   protocol types as the processes ([`formation_core::protocol`]), with the information
//!   pattern of the scenario, and the in-process twin of a lockstep fleet under chaos;
//! - [`continuous`]: the same law in continuous time (the fleet's closed loop as one ODE);
//! - [`parallel`]: a tick's robots over threads for large fleets (identical results);
//! - [`record`]: what a run records and the metrics of `metrics.json`;
//! - [`study`]: sampled against continuous (the sampling study);
//! - [`output`]: trajectory.csv, metrics.json, PNG/SVG figures and report.md of a run.
//!
//! The plant itself (every arm, RK4 and Dormand-Prince) is [`formation_core::plant`].

pub mod continuous;
pub mod dry_run;
pub mod inprocess;
pub mod options;
pub mod output;
pub mod parallel;
pub mod record;
pub mod study;

pub use formation_core::plant::{ArmState, Plant};
pub use inprocess::{RunOptions, run};
pub use record::{Metrics, Recording};
