//! M, C and g of the 2-link arm in terms of the kinetic constants θ = (θ1..θ5) (ERRATA 7):
//!
//! M = [[θ1 + 2θ2 cos q2, θ3 + θ2 cos q2], [θ3 + θ2 cos q2, θ3]]
//! C = [[-θ2 sin q2 · q̇2, -θ2 sin q2 · (q̇1 + q̇2)], [θ2 sin q2 · q̇1, 0]]
//! g = [9.8 θ4 cos q1 + 9.8 θ5 cos(q1 + q2), 9.8 θ5 cos(q1 + q2)]

use super::GRAVITY;
use nalgebra::{Matrix2, SVector, Vector2};

/// The kinetic constant vector θ_i (5 entries; units kg·m² for θ1..θ3, kg·m for θ4, θ5).
pub type Theta = SVector<f64, 5>;

/// Physical parameters of one arm (Table 1): link masses (kg) and lengths (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmParams {
    /// m_i1, mass of link 1 (kg).
    pub m1: f64,
    /// m_i2, mass of link 2 (kg).
    pub m2: f64,
    /// ℓ_i1, length of link 1 (m).
    pub l1: f64,
    /// ℓ_i2, length of link 2 (m).
    pub l2: f64,
}

impl ArmParams {
    /// θ as the paper prints it (Section 4, ERRATA 7 and 9), with J_ip = m_ip ℓ_ip² / 12:
    /// θ1 = m1 ℓ1² + m2 (ℓ1² + ℓ2²) + J1 + J2, θ2 = m2 ℓ1² / 2, θ3 = m2 ℓ2² / 4 + J2,
    /// θ4 = m1 ℓ1 / 2 + m2 ℓ1, θ5 = m2 ℓ2 / 2.
    pub fn theta(&self) -> Theta {
        let Self { m1, m2, l1, l2 } = *self;
        let j1 = m1 * l1 * l1 / 12.0;
        let j2 = m2 * l2 * l2 / 12.0;
        Theta::new(
            m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2) + j1 + j2,
            0.5 * m2 * l1 * l1,
            0.25 * m2 * l2 * l2 + j2,
            0.5 * m1 * l1 + m2 * l1,
            0.5 * m2 * l2,
        )
    }

    /// Table 1 of the paper: robot `i` (0-based, 0..8).
    pub fn table1(i: usize) -> Self {
        const M1: [f64; 8] = [1.4, 1.6, 1.8, 2.0, 2.2, 2.4, 2.6, 2.8];
        const M2: [f64; 8] = [1.52, 1.64, 1.76, 1.88, 2.0, 2.12, 2.24, 2.36];
        const L1: [f64; 8] = [1.88, 1.96, 2.04, 2.12, 2.2, 2.28, 2.36, 2.44];
        const L2: [f64; 8] = [2.34, 2.38, 2.42, 2.46, 2.5, 2.54, 2.58, 2.62];
        let k = i % 8;
        Self { m1: M1[k], m2: M2[k], l1: L1[k], l2: L2[k] }
    }
}

/// True when M(q) is positive definite for every q: θ1 > θ3 > 0 and θ1 θ3 > θ3² + θ2²
/// (det M = θ1 θ3 - θ3² - θ2² cos² q2, smallest at cos² q2 = 1).
pub fn mass_is_positive_definite(theta: &Theta) -> bool {
    theta[2] > 0.0 && theta[0] > theta[2] && theta[0] * theta[2] > theta[2] * theta[2] + theta[1] * theta[1]
}

/// Inertia matrix M(q) (kg·m²).
#[inline]
pub fn mass(theta: &Theta, q: &Vector2<f64>) -> Matrix2<f64> {
    let c2 = q[1].cos();
    let off = theta[2] + theta[1] * c2;
    Matrix2::new(theta[0] + 2.0 * theta[1] * c2, off, off, theta[2])
}

/// dM/dt along q̇: Ṁ = [[-2θ2 s2 q̇2, -θ2 s2 q̇2], [-θ2 s2 q̇2, 0]].
pub fn mass_derivative(theta: &Theta, q: &Vector2<f64>, dq: &Vector2<f64>) -> Matrix2<f64> {
    let k = -theta[1] * q[1].sin() * dq[1];
    Matrix2::new(2.0 * k, k, k, 0.0)
}

/// Centrifugal and Coriolis matrix C(q, q̇) (ERRATA 7: the text lost a minus sign).
#[inline]
pub fn coriolis(theta: &Theta, q: &Vector2<f64>, dq: &Vector2<f64>) -> Matrix2<f64> {
    let h = theta[1] * q[1].sin();
    Matrix2::new(-h * dq[1], -h * (dq[0] + dq[1]), h * dq[0], 0.0)
}

/// Gravity torque g(q) (N·m) (ERRATA 7: without the text's stray q̇2 factor).
#[inline]
pub fn gravity(theta: &Theta, q: &Vector2<f64>) -> Vector2<f64> {
    let c12 = (q[0] + q[1]).cos();
    let g2 = GRAVITY * theta[4] * c12;
    Vector2::new(GRAVITY * theta[3] * q[0].cos() + g2, g2)
}

/// q̈ = M⁻¹ (τ - C q̇ - g), with a closed-form 2x2 inverse and one sin/cos per angle.
#[inline]
pub fn forward_dynamics(theta: &Theta, q: &Vector2<f64>, dq: &Vector2<f64>, tau: &Vector2<f64>) -> Vector2<f64> {
    let (s2, c2) = q[1].sin_cos();
    let c1 = q[0].cos();
    let c12 = c1 * c2 - q[0].sin() * s2;
    let m11 = theta[0] + 2.0 * theta[1] * c2;
    let m12 = theta[2] + theta[1] * c2;
    let m22 = theta[2];
    let h = theta[1] * s2;
    let g2 = GRAVITY * theta[4] * c12;
    // rhs = τ - C q̇ - g
    let r1 = tau[0] - (-h * dq[1] * dq[0] - h * (dq[0] + dq[1]) * dq[1]) - (GRAVITY * theta[3] * c1 + g2);
    let r2 = tau[1] - h * dq[0] * dq[0] - g2;
    let det = m11 * m22 - m12 * m12;
    Vector2::new((m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_state(rng: &mut ChaCha8Rng) -> (Vector2<f64>, Vector2<f64>) {
        let q = Vector2::new(rng.random_range(-7.0..7.0), rng.random_range(-7.0..7.0));
        let dq = Vector2::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
        (q, dq)
    }

    #[test]
    fn theta_of_robot_1_matches_hand_computation() {
        let t = ArmParams::table1(0).theta();
        let (m1, m2, l1, l2) = (1.4, 1.52, 1.88, 2.34);
        let j1 = m1 * l1 * l1 / 12.0;
        let j2 = m2 * l2 * l2 / 12.0;
        assert_relative_eq!(t[0], m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2) + j1 + j2);
        assert_relative_eq!(t[1], m2 * l1 * l1 / 2.0);
        assert_relative_eq!(t[2], m2 * l2 * l2 / 4.0 + j2);
        assert_relative_eq!(t[3], m1 * l1 / 2.0 + m2 * l1);
        assert_relative_eq!(t[4], m2 * l2 / 2.0);
    }

    #[test]
    fn mass_is_symmetric_positive_definite_for_every_table1_robot() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for i in 0..8 {
            let theta = ArmParams::table1(i).theta();
            assert!(mass_is_positive_definite(&theta));
            for _ in 0..200 {
                let (q, _) = random_state(&mut rng);
                let m = mass(&theta, &q);
                assert_relative_eq!(m, m.transpose());
                let eig = m.symmetric_eigenvalues();
                assert!(eig.min() > 0.0, "robot {} q {q}: {eig}", i + 1);
            }
        }
    }

    #[test]
    fn mdot_minus_2c_is_skew_symmetric() {
        // Lemma 2. A sign error in C (as in the OCR text) breaks this.
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for i in 0..8 {
            let theta = ArmParams::table1(i).theta();
            for _ in 0..200 {
                let (q, dq) = random_state(&mut rng);
                let n = mass_derivative(&theta, &q, &dq) - 2.0 * coriolis(&theta, &q, &dq);
                assert_relative_eq!(n + n.transpose(), Matrix2::zeros(), epsilon = 1e-10);
            }
        }
    }

    #[test]
    fn mass_derivative_matches_finite_difference() {
        let theta = ArmParams::table1(3).theta();
        let q = Vector2::new(0.3, -1.1);
        let dq = Vector2::new(0.7, -1.9);
        let h = 1e-6;
        let fd = (mass(&theta, &(q + h * dq)) - mass(&theta, &(q - h * dq))) / (2.0 * h);
        assert_relative_eq!(mass_derivative(&theta, &q, &dq), fd, epsilon = 1e-6);
    }

    #[test]
    fn forward_dynamics_inverts_the_equation_of_motion() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for i in 0..8 {
            let theta = ArmParams::table1(i).theta();
            for _ in 0..100 {
                let (q, dq) = random_state(&mut rng);
                let tau = Vector2::new(rng.random_range(-100.0..100.0), rng.random_range(-100.0..100.0));
                let ddq = forward_dynamics(&theta, &q, &dq, &tau);
                let back = mass(&theta, &q) * ddq + coriolis(&theta, &q, &dq) * dq + gravity(&theta, &q);
                assert_relative_eq!(back, tau, epsilon = 1e-9, max_relative = 1e-10);
            }
        }
    }

    #[test]
    fn gravity_points_down_at_rest_horizontal() {
        // q = 0: both links horizontal; gravity torques are the full lever arms, positive.
        let theta = ArmParams::table1(0).theta();
        let g = gravity(&theta, &Vector2::zeros());
        assert_relative_eq!(g[0], GRAVITY * (theta[3] + theta[4]));
        assert_relative_eq!(g[1], GRAVITY * theta[4]);
        // Pointing straight up, no gravity torque.
        let up = gravity(&theta, &Vector2::new(std::f64::consts::FRAC_PI_2, 0.0));
        assert_relative_eq!(up, Vector2::zeros(), epsilon = 1e-12);
    }
}
