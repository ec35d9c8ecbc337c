//! `chaos`: the chaos proxy every agent-to-agent message crosses. The routing, the fault
//! engine and the plans are in `formation_core::faults` and `formation_core::network` (no I/O); [`relay`] is the process.

mod delay_line;
pub mod relay;
