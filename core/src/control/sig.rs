//! sig^α (eq 4, ERRATA 6) and its regularised derivative.
//!
//! sig^α(x) = sign(x) |x|^α element-wise. Its derivative α |x|^(α-1) is unbounded at x = 0,
//! and q̇_r needs it (ERRATA 4). We regularise it as
//!
//!   d/dx sig^α(x) ≈ α (x² + δ²)^((α-1)/2),
//!
//! which equals the true derivative to relative error O(δ²/x²) for |x| >> δ, is smooth, even,
//! and bounded by α δ^(α-1) at x = 0. δ (`sig_derivative_delta`, in the units of x) is a
//! scenario field; for α = 1 the expression is exactly 1, so the linear law is unaffected.

use nalgebra::Vector2;

/// sig^α(x) = sign(x)|x|^α for a scalar; sig^α(0) = 0.
#[inline]
pub fn sig_scalar(x: f64, alpha: f64) -> f64 {
    if alpha == 1.0 { x } else { x.abs().powf(alpha).copysign(x) }
}

/// sig^α(x), element-wise on a 2-vector (eq 4).
#[inline]
pub fn sig(x: &Vector2<f64>, alpha: f64) -> Vector2<f64> {
    Vector2::new(sig_scalar(x[0], alpha), sig_scalar(x[1], alpha))
}

/// sig^α(x) element-wise, or with `band` > 0 its Lipschitz version x (x² + band²)^((α−1)/2):
/// sig^α to relative error O(band²/x²) for |x| ≫ band, slope band^(α−1) at 0 instead of ∞.
/// The sampled controller uses `band` = 0 (the exact sig^α); the continuous closed loop uses
/// `simulation.continuous_sig_band` (see [`crate::plant::closed_loop`] for why).
#[inline]
pub fn sig_banded(x: &Vector2<f64>, alpha: f64, band: f64) -> Vector2<f64> {
    if band == 0.0 || alpha == 1.0 {
        return sig(x, alpha);
    }
    let e = 0.5 * (alpha - 1.0);
    let b2 = band * band;
    Vector2::new(x[0] * (x[0] * x[0] + b2).powf(e), x[1] * (x[1] * x[1] + b2).powf(e))
}

/// Regularised element-wise derivative α (x² + δ²)^((α-1)/2) (see the module doc).
#[inline]
pub fn sig_derivative(x: &Vector2<f64>, alpha: f64, delta: f64) -> Vector2<f64> {
    if alpha == 1.0 {
        return Vector2::new(1.0, 1.0);
    }
    let e = 0.5 * (alpha - 1.0);
    let d2 = delta * delta;
    Vector2::new(alpha * (x[0] * x[0] + d2).powf(e), alpha * (x[1] * x[1] + d2).powf(e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn sig_is_odd_and_keeps_sign() {
        let a = 0.333;
        assert_eq!(sig_scalar(0.0, a), 0.0);
        assert_relative_eq!(sig_scalar(8.0, 1.0 / 3.0), 2.0, epsilon = 1e-12);
        assert_relative_eq!(sig_scalar(-8.0, 1.0 / 3.0), -2.0, epsilon = 1e-12);
        let v = sig(&Vector2::new(-0.5, 2.0), a);
        assert!(v[0] < 0.0 && v[1] > 0.0);
        // x^T sig^α(x) >= 0 (Section 2.3).
        let x = Vector2::new(-0.3, 0.7);
        assert!(x.dot(&sig(&x, a)) > 0.0);
        // |sig^α(x)| > |x| for |x| < 1: the finite-time term is stronger near the origin.
        assert!(sig_scalar(0.01, a) > 0.01);
    }

    #[test]
    fn regularised_derivative_matches_true_derivative_away_from_zero() {
        let (a, d) = (0.333, 1e-3);
        for &x in &[0.1, -0.5, 2.0, -7.0] {
            let truth = a * f64::abs(x).powf(a - 1.0);
            let fd = (sig_scalar(x + 1e-7, a) - sig_scalar(x - 1e-7, a)) / 2e-7;
            let reg = sig_derivative(&Vector2::new(x, x), a, d)[0];
            assert_relative_eq!(truth, fd, max_relative = 1e-6);
            assert_relative_eq!(reg, truth, max_relative = 1e-4);
        }
    }

    #[test]
    fn banded_sig_is_sig_away_from_the_band_and_lipschitz_inside() {
        let (a, band) = (0.333, 1e-6);
        for &x in &[1e-3, -0.5, 2.0, -7.0] {
            let v = sig_banded(&Vector2::new(x, -x), a, band);
            assert_relative_eq!(v[0], sig_scalar(x, a), max_relative = 1e-6);
            assert_relative_eq!(v[1], -sig_scalar(x, a), max_relative = 1e-6);
        }
        // Odd, keeps the sign, and its slope at 0 is band^(α−1), not infinite.
        let tiny = 1e-12;
        let v = sig_banded(&Vector2::new(tiny, -tiny), a, band);
        assert!(v[0] > 0.0 && v[1] < 0.0);
        assert_relative_eq!(v[0] / tiny, band.powf(a - 1.0), max_relative = 1e-6);
        assert!(sig_scalar(tiny, a) / tiny > 1e3 * band.powf(a - 1.0));
        // band 0 and α = 1 are the exact sig^α, bit for bit.
        let x = Vector2::new(0.3, -1e-9);
        assert_eq!(sig_banded(&x, a, 0.0), sig(&x, a));
        assert_eq!(sig_banded(&x, 1.0, band), x);
    }

    #[test]
    fn regularised_derivative_is_bounded_at_zero() {
        let (a, d) = (0.333, 1e-3);
        let at0 = sig_derivative(&Vector2::zeros(), a, d)[0];
        assert_relative_eq!(at0, a * d.powf(a - 1.0), max_relative = 1e-12);
        assert!(at0.is_finite());
        assert_eq!(sig_derivative(&Vector2::new(1e-300, 0.0), 1.0, d), Vector2::new(1.0, 1.0));
    }
}
