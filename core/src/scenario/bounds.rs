//! The plausible ranges of every physical and numerical input, checked at validation (naming
//! the field, the value and the limit) so that an absurd value is refused before anything
//! starts instead of overflowing a run, hanging it or exhausting memory. The same checks serve
//! scenario files, runtime tender awards (through `validate_tracking`) and fault plans.
//!
//! The ranges are wide: each is at least a thousand times what a planar 2-link arm of the
//! paper's kind (Table 1: masses ~2 kg, links ~2 m, gains ≤ 60) plausibly uses, so they refuse
//! only inputs that are mistakes or attacks.

use crate::error::ConfigError;

/// Most robots in one scenario (in process; the fleet's own cap is in the launcher): twice the
/// 16 384 of `fleet bench`. At about 2 KB of state per robot plus its share of the recorder,
/// 32 768 robots stay well under a GB.
pub const MAX_ROBOTS: usize = 32_768;
/// Largest scenario file accepted (bytes): a 32 768-robot file is about 10 MB.
pub const MAX_SCENARIO_BYTES: usize = 16 << 20;
/// Shortest plant step (s): below it a run of any horizon would take days.
pub const MIN_DT_S: f64 = 1e-6;
/// Shortest control period (s).
pub const MIN_CONTROL_PERIOD_S: f64 = 1e-5;
/// Most plant steps per control period (RK4 sub-steps).
pub const MAX_STEPS_PER_PERIOD: f64 = 10_000.0;
/// Link masses (kg): (0, 1000].
pub const MAX_MASS_KG: f64 = 1e3;
/// Link lengths (m): (0, 100].
pub const MAX_LENGTH_M: f64 = 1e2;
/// |q(0)| (rad) and |h| (rad).
pub const MAX_ANGLE_RAD: f64 = 1e3;
/// |q̇(0)| (rad/s).
pub const MAX_SPEED_RAD_S: f64 = 1e3;
/// |θ̂(0)| entries (kg·m², kg·m).
pub const MAX_THETA: f64 = 1e6;
/// Gains β, K1, K2, Γ: (0, 10^6].
pub const MAX_GAIN: f64 = 1e6;
/// |a_ij|, the edge weights: (0, 1000].
pub const MAX_WEIGHT: f64 = 1e3;
/// Tender values b: [0, 1000].
pub const MAX_TENDER_B: f64 = 1e3;
/// Torque limits (N·m): (0, 10^6].
pub const MAX_TORQUE_NM: f64 = 1e6;
/// Tracking signal amplitudes and offsets (rad), decay rates (1/s) and frequencies (rad/s).
pub const MAX_SIGNAL: f64 = 1e3;

/// `x` within [-limit, limit] (and finite).
pub fn magnitude(field: &str, x: f64, limit: f64) -> Result<f64, ConfigError> {
    if x.abs() <= limit {
        Ok(x)
    } else {
        Err(ConfigError::Invalid {
            field: field.into(),
            reason: format!("{x} is outside the plausible range [-{limit:e}, {limit:e}]"),
        })
    }
}

/// Every entry of `xs` within [-limit, limit], naming the entry.
pub fn magnitudes(field: &str, xs: &[f64], limit: f64) -> Result<(), ConfigError> {
    for (k, &x) in xs.iter().enumerate() {
        magnitude(&format!("{field}[{k}]"), x, limit)?;
    }
    Ok(())
}

/// `x` in (0, limit].
pub fn at_most(field: &str, x: f64, limit: f64) -> Result<f64, ConfigError> {
    if x <= limit {
        Ok(x)
    } else {
        Err(ConfigError::Invalid { field: field.into(), reason: format!("{x} is above the plausible limit {limit:e}") })
    }
}

/// Every entry of `xs` at most `limit`, naming the entry.
pub fn all_at_most(field: &str, xs: &[f64], limit: f64) -> Result<(), ConfigError> {
    for (k, &x) in xs.iter().enumerate() {
        at_most(&format!("{field}[{k}]"), x, limit)?;
    }
    Ok(())
}
