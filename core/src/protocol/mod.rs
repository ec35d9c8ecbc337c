//! The fleet's protocol as state machines with no I/O and no clock of their own (the style of
//! quinn-proto: events and the time in, messages out). Every runner drives these types and
//! only moves bytes and keeps time, so "the fleet equals the in-process run" holds by
//! construction (and is still tested):
//!
//! | runner | drives |
//! |---|---|
//! | `agent` process | one [`AgentMachine`] (Zenoh callbacks feed it, its outputs are published) |
//! | `simulator` process | one [`PlantTick`] (sensor samples published, torques offered) |
//! | in-process twin (`fleet sim` with chaos) | one [`PlantTick`], n [`AgentMachine`]s and the relay |
//! | in-process run (`fleet sim`) | one [`PlantTick`], n [`AgentStep`]s fed from the graph (large fleets: their phases split over threads, [`PlantTick::advance_parts`]) |
//!
//! One tick's data path: sensor ([`PlantTick::sense`]) -> agent step ([`AgentMachine::poll`]:
//! torque, shared data) -> torque ([`PlantTick::offer`] / [`PlantTick::command`]) -> plant tick
//! ([`PlantTick::actuate`], [`PlantTick::advance`]).

pub mod agent;
pub mod plant;

pub use agent::{AgentMachine, AgentStep, MachineConfig, Output, Schedule, Stepped};
pub use plant::{Observer, Offered, PlantTick, TickEnd, WatchdogCounts};

/// The paper's H1 on G1, for the unit tests of both machines.
#[cfg(test)]
fn paper_h1() -> crate::scenario::Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper/h1-g1-ft.toml");
    let text = std::fs::read_to_string(path).expect("paper scenario");
    crate::scenario::Scenario::from_toml(&text).expect("valid")
}
