//! The regressor Y(q, q̇, a, v) of Lemma 3, derived from M a + C v + g (ERRATA 7):
//! Y(q, q̇, a, v) θ = M(q) a + C(q, q̇) v + g(q).
//!
//! Row 1: [a1, c2 (2 a1 + a2) - s2 (q̇2 v1 + (q̇1 + q̇2) v2), a2, 9.8 cos q1, 9.8 cos(q1 + q2)]
//! Row 2: [0, c2 a1 + s2 q̇1 v1, a1 + a2, 0, 9.8 cos(q1 + q2)]

use super::GRAVITY;
use nalgebra::{SMatrix, Vector2};

/// Y_i: 2 x 5, linear in the kinetic constants θ.
pub type Regressor = SMatrix<f64, 2, 5>;

/// Y(q, q̇, a, v). In the torque law a = q̇_r (the reference acceleration) and v = q_r.
#[inline]
pub fn regressor(q: &Vector2<f64>, dq: &Vector2<f64>, a: &Vector2<f64>, v: &Vector2<f64>) -> Regressor {
    let (s2, c2) = q[1].sin_cos();
    let (s1, c1) = q[0].sin_cos();
    let c12 = c1 * c2 - s1 * s2;
    let g1 = GRAVITY * c1;
    let g12 = GRAVITY * c12;
    let y12 = c2 * (2.0 * a[0] + a[1]) - s2 * (dq[1] * v[0] + (dq[0] + dq[1]) * v[1]);
    let y22 = c2 * a[0] + s2 * dq[0] * v[0];
    Regressor::new(
        a[0],
        y12,
        a[1],
        g1,
        g12, //
        0.0,
        y22,
        a[0] + a[1],
        0.0,
        g12,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{ArmParams, Theta, coriolis, gravity, mass};
    use approx::assert_relative_eq;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn v2(rng: &mut ChaCha8Rng, r: f64) -> Vector2<f64> {
        Vector2::new(rng.random_range(-r..r), rng.random_range(-r..r))
    }

    #[test]
    fn y_theta_equals_m_a_plus_c_v_plus_g_on_random_inputs() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for i in 0..8 {
            let theta = ArmParams::table1(i).theta();
            for _ in 0..500 {
                let (q, dq, a, v) = (v2(&mut rng, 7.0), v2(&mut rng, 5.0), v2(&mut rng, 20.0), v2(&mut rng, 5.0));
                let lhs = regressor(&q, &dq, &a, &v) * theta;
                let rhs = mass(&theta, &q) * a + coriolis(&theta, &q, &dq) * v + gravity(&theta, &q);
                assert_relative_eq!(lhs, rhs, epsilon = 1e-10, max_relative = 1e-12);
            }
        }
    }

    #[test]
    fn y_is_linear_in_arbitrary_theta() {
        // The identity holds for any θ, not only physical ones: each column is one term.
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..200 {
            let theta = Theta::from_fn(|_, _| rng.random_range(-3.0..3.0));
            let (q, dq, a, v) = (v2(&mut rng, 7.0), v2(&mut rng, 5.0), v2(&mut rng, 20.0), v2(&mut rng, 5.0));
            let lhs = regressor(&q, &dq, &a, &v) * theta;
            let rhs = mass(&theta, &q) * a + coriolis(&theta, &q, &dq) * v + gravity(&theta, &q);
            assert_relative_eq!(lhs, rhs, epsilon = 1e-10, max_relative = 1e-12);
        }
    }
}
