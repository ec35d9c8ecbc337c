//! The adaptive coupled-sliding-variable protocol (eqs 7-13) and tender tracking (eqs 29-34),
//! in the conventions of ERRATA 4 and 5, plus the non-finite-time comparison law (ERRATA 10).

mod controller;
mod law;
mod sig;

pub use controller::{AgentController, ControlOutput, Measurement, NeighbourData, NonFiniteStep, Rates, Reference};
pub use law::{Gains, Protocol};
pub use sig::{sig, sig_banded, sig_derivative, sig_scalar};
