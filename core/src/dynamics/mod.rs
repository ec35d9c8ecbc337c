//! The planar 2-link Lagrange arm of Section 4 (ERRATA 7) and its regressor (Lemma 3).
//!
//! M(q) q̈ + C(q, q̇) q̇ + g(q) = τ, with q in rad, q̇ in rad/s, τ in N·m.

mod arm2;
mod regressor;

pub use arm2::{
    ArmParams, Theta, coriolis, forward_dynamics, gravity, mass, mass_derivative, mass_is_positive_definite,
};
pub use regressor::{Regressor, regressor};

/// Gravitational acceleration used by the paper (m/s²).
pub const GRAVITY: f64 = 9.8;
