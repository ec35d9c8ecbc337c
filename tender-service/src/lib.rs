//! `tender-service`: owns B(t) and J(t).
//!
//! - [`book`]: the schedule and the award rules (pure logic);
//! - [`node`]: the process.

pub mod book;
pub mod node;
