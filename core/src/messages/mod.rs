//! Wire types of the fleet and the only encode/decode entry points (dora's `message` crate
//! layout: one file per direction, one codec).
//!
//! Hot-path messages (sensor, torque, shared data, forwarded data) use a fixed little-endian
//! binary layout ([`codec`]), Zenoh encoding `application/octet-stream` with a schema such as
//! `formation/sensor/v1`; every queryable and the rare control messages use JSON. Every message
//! carries the sender's tick (or version) and a per-sender sequence number, so receivers can
//! drop duplicated, reordered and stale samples.

pub mod agent_to_agent;
pub mod agent_to_sim;
pub mod batch;
pub mod checkpoint;
pub mod codec;
pub mod keys;
pub mod sim_to_agent;
pub mod state;
pub mod tender;

pub use codec::{DecodeError, WireMessage};
