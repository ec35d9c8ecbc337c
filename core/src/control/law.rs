//! Gains of one robot (Table 1 footnote, ERRATA 8) and the choice of protocol.

use nalgebra::{SVector, Vector2};

/// Which law the controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// The paper's finite-time law: β sig^α(ε) in q_r and K2 sig^α(ξ) in τ (eqs 7-13, 29-34).
    FiniteTime,
    /// The comparison law of Section 4.1 (ERRATA 10): K2 = 0 and β ε instead of β sig^α(ε).
    NonFiniteTime,
}

impl Protocol {
    /// The scenario-file spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::FiniteTime => "finite-time",
            Self::NonFiniteTime => "non-finite-time",
        }
    }
}

/// Gains of robot i. All diagonal matrices are stored as their diagonals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// α in (0, 1), the exponent of sig^α.
    pub alpha: f64,
    /// β_i = diag(β1, β2) (1/s), weight of the ε term in q_r.
    pub beta: Vector2<f64>,
    /// K1_i = diag (N·m·s/rad), linear damping of ξ.
    pub k1: Vector2<f64>,
    /// K2_i = diag (N·m·(s/rad)^α), finite-time term on ξ.
    pub k2: Vector2<f64>,
    /// Γ_i = diag (5 entries), adaptation gain.
    pub gamma: SVector<f64, 5>,
    /// δ of the regularised d/dt sig^α (ERRATA 6), in the units of ε (rad).
    pub sig_delta: f64,
    /// Band of the Lipschitz sig^α ([`super::sig_banded`]); 0 (the exact sig^α) except in the
    /// continuous closed loop.
    pub sig_band: f64,
    /// Conditional integration (`gains.saturation = "freeze"`): the actuator's limit per joint
    /// (N·m). On an instant whose commanded |τ_j| reaches it on a joint, θ̂ and s̄ do not move
    /// (their rates are 0). None: they always integrate (the paper's law).
    pub freeze_at: Option<Vector2<f64>>,
}

impl Gains {
    /// The paper's gains for robot `i` (0-based): α = 0.333, β = diag(0.1885, 0.1881),
    /// K1 = diag(39, 48), K2 = 10 z_i I2 with z = (2, 6, 3, 2, 3, 2, 2, 2), Γ = 3 I5 (ERRATA 8).
    pub fn paper(i: usize) -> Self {
        const Z: [f64; 8] = [2.0, 6.0, 3.0, 2.0, 3.0, 2.0, 2.0, 2.0];
        let k2 = 10.0 * Z[i % 8];
        Self {
            alpha: 0.333,
            beta: Vector2::new(0.1885, 0.1881),
            k1: Vector2::new(39.0, 48.0),
            k2: Vector2::new(k2, k2),
            gamma: SVector::<f64, 5>::repeat(3.0),
            sig_delta: Self::DEFAULT_SIG_DELTA,
            sig_band: 0.0,
            freeze_at: None,
        }
    }

    /// Default δ of the regularised derivative (rad).
    pub const DEFAULT_SIG_DELTA: f64 = 1e-3;
}
