//! The signed Laplacian (ERRATA 3) and the left null vector π of ΦLΦ (Section 2.1).
//!
//! l_ij = -a_ij for i != j and l_ii = Σ_j |a_ij|, so (L x)_i = Σ_j (|a_ij| x_i - a_ij x_j).
//! For a balanced graph Φ L Φ = L(Φ A Φ) is the Laplacian of an unsigned graph: its rows sum
//! to zero and, with a spanning tree, 0 is a simple eigenvalue with a positive left vector π.

use super::{Digraph, Gauge};
use nalgebra::{DMatrix, DVector, Vector2};

/// Dense signed Laplacian L of the graph (n x n).
pub fn laplacian(graph: &Digraph) -> DMatrix<f64> {
    let n = graph.len();
    let mut l = DMatrix::zeros(n, n);
    for i in 0..n {
        for &(j, a) in graph.in_neighbours(i) {
            l[(i, j)] -= a;
            l[(i, i)] += a.abs();
        }
    }
    l
}

/// Φ M Φ for a gauge Φ.
pub fn gauge_transformed(m: &DMatrix<f64>, gauge: &Gauge) -> DMatrix<f64> {
    let phi = DVector::from_column_slice(&gauge.phi);
    let d = DMatrix::from_diagonal(&phi);
    &d * m * &d
}

/// The positive left null vector π of ΦLΦ (π^T Φ L Φ = 0), normalised so that Σ π_i = 1.
///
/// Solved densely (O(n³)); returns `None` when the system is singular, i.e. the graph has no
/// spanning tree, or when n is so large that a dense solve is not worth it (n > 512).
pub fn left_null_vector(graph: &Digraph, gauge: &Gauge) -> Option<DVector<f64>> {
    let n = graph.len();
    if n == 0 || n > 512 {
        return None;
    }
    let m = gauge_transformed(&laplacian(graph), gauge).transpose();
    // Replace the last equation of (ΦLΦ)^T π = 0 by Σ π = 1.
    let mut a = m;
    for j in 0..n {
        a[(n - 1, j)] = 1.0;
    }
    let mut b = DVector::zeros(n);
    b[n - 1] = 1.0;
    let pi = a.lu().solve(&b)?;
    pi.iter().all(|p| p.is_finite()).then_some(pi)
}

/// Where the formation law ends on a fixed structurally balanced graph with a spanning tree:
/// q_i* = h_i + φ_i z* with z* = −Σ_j π_j φ_j h_j (at rest).
///
/// Why: ε = q + L s and π^T Φ L = 0 (π is the left null vector of ΦLΦ, Φ invertible), so
/// Σ_i π_i φ_i ε_i = Σ_i π_i φ_i q_i at every time. At the end the formation holds (r_i = φ_i z,
/// so L r = 0), the robots are at rest (q̇ = 0, so ξ = 0 and q_r = −L r − β sig^α(ε) = 0), hence
/// ε = 0 and Σ π_i φ_i (h_i + φ_i z) = 0, i.e. z = −Σ π_j φ_j h_j (Σ π = 1, φ² = 1). With
/// tracking the same holds for q̄ = q − b J: the offsets h_i + φ_i z* are where r̄ + h ends
/// (ERRATA 13). `None` when π is not defined (no spanning tree, or n > 512).
pub fn formation_end_point(graph: &Digraph, gauge: &Gauge, h: &[Vector2<f64>]) -> Option<Vec<Vector2<f64>>> {
    let pi = left_null_vector(graph, gauge)?;
    let z: Vector2<f64> = -(0..h.len()).map(|j| h[j] * (pi[j] * gauge.phi[j])).sum::<Vector2<f64>>();
    Some((0..h.len()).map(|i| h[i] + z * gauge.phi[i]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{Edge, structural_balance};
    use approx::assert_relative_eq;

    fn signed_example() -> Digraph {
        // {1,2} against {3,4}, directed, with a spanning tree rooted at robot 1.
        let e = |from, to, weight| Edge { from, to, weight };
        Digraph::new(4, vec![e(0, 1, 2.0), e(1, 0, 1.0), e(1, 2, -1.5), e(2, 3, 1.0), e(3, 0, -0.5), e(0, 3, -1.0)])
            .unwrap()
    }

    #[test]
    fn the_end_point_of_a_signed_chain_is_fixed_by_its_root() {
        // 1 -> 2 cooperative, 2 -> 3 competitive: φ = (1, 1, -1) and π = (1, 0, 0) (only the
        // root counts). By hand: robot 1 has no in-neighbour, so ε_1 = q_1 -> 0 and z* = -h_1;
        // q_2* = h_2 - h_1, q_3* = h_3 + h_1.
        let e = |from, to, weight| Edge { from, to, weight };
        let g = Digraph::new(3, vec![e(0, 1, 1.0), e(1, 2, -1.0)]).unwrap();
        let gauge = structural_balance(&g).unwrap();
        assert_eq!(gauge.phi, vec![1.0, 1.0, -1.0]);
        let h = [Vector2::new(0.3, -0.1), Vector2::new(1.0, 2.0), Vector2::new(-0.5, 0.25)];
        let q = formation_end_point(&g, &gauge, &h).unwrap();
        assert_relative_eq!(q[0], Vector2::zeros(), epsilon = 1e-12);
        assert_relative_eq!(q[1], Vector2::new(0.7, 2.1), epsilon = 1e-12);
        assert_relative_eq!(q[2], Vector2::new(-0.2, 0.15), epsilon = 1e-12);
    }

    #[test]
    fn the_end_point_of_a_balanced_pair_averages_in_the_gauge() {
        // 1 <-> 2 competitive, equal weights: φ = (1, -1), π = (1/2, 1/2),
        // z* = -(h_1 - h_2)/2, q_1* = (h_1 + h_2)/2, q_2* = h_2 + (h_1 - h_2)/2 = q_1*:
        // the two end at the same point, mirrored formation of zero spread.
        let e = |from, to, weight| Edge { from, to, weight };
        let g = Digraph::new(2, vec![e(0, 1, -2.0), e(1, 0, -2.0)]).unwrap();
        let gauge = structural_balance(&g).unwrap();
        let h = [Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0)];
        let q = formation_end_point(&g, &gauge, &h).unwrap();
        assert_relative_eq!(q[0], Vector2::new(0.5, 0.5), epsilon = 1e-12);
        assert_relative_eq!(q[1], Vector2::new(0.5, 0.5), epsilon = 1e-12);
        // The defining property: Σ π φ q* = 0.
        let pi = left_null_vector(&g, &gauge).unwrap();
        let s: Vector2<f64> = (0..2).map(|i| q[i] * (pi[i] * gauge.phi[i])).sum();
        assert_relative_eq!(s, Vector2::zeros(), epsilon = 1e-12);
    }

    #[test]
    fn diagonal_is_sum_of_absolute_weights_and_off_diagonal_is_minus_a() {
        let g = signed_example();
        let l = laplacian(&g);
        let a = g.adjacency();
        for i in 0..4 {
            let abs_sum: f64 = (0..4).map(|j| a[(i, j)].abs()).sum();
            assert_relative_eq!(l[(i, i)], abs_sum);
            for j in (0..4).filter(|&j| j != i) {
                assert_relative_eq!(l[(i, j)], -a[(i, j)]);
            }
        }
    }

    #[test]
    fn gauge_transformed_laplacian_rows_sum_to_zero_but_signed_rows_do_not() {
        let g = signed_example();
        let gauge = structural_balance(&g).unwrap();
        let l = laplacian(&g);
        let pl = gauge_transformed(&l, &gauge);
        for i in 0..4 {
            assert_relative_eq!(pl.row(i).sum(), 0.0, epsilon = 1e-12);
        }
        // The signed Laplacian's row sum is 2 Σ |negative weights|: robot 3 has one of 1.5.
        assert_relative_eq!(l.row(2).sum(), 3.0, epsilon = 1e-12);
    }

    #[test]
    fn phi_l_phi_is_laplacian_of_phi_a_phi() {
        let g = signed_example();
        let gauge = structural_balance(&g).unwrap();
        let pap = gauge_transformed(&g.adjacency(), &gauge);
        assert!(pap.iter().all(|&x| x >= 0.0));
        let n = 4;
        let mut l_of_pap = -pap.clone();
        for i in 0..n {
            l_of_pap[(i, i)] = pap.row(i).sum();
        }
        assert_relative_eq!(gauge_transformed(&laplacian(&g), &gauge), l_of_pap, epsilon = 1e-12);
    }

    #[test]
    fn pi_is_positive_normalised_left_null_vector() {
        let g = signed_example();
        let gauge = structural_balance(&g).unwrap();
        let pi = left_null_vector(&g, &gauge).unwrap();
        assert_relative_eq!(pi.sum(), 1.0, epsilon = 1e-12);
        assert!(pi.iter().all(|&p| p > 0.0), "{pi}");
        let residual = pi.transpose() * gauge_transformed(&laplacian(&g), &gauge);
        assert_relative_eq!(residual.norm(), 0.0, epsilon = 1e-12);
    }

    #[test]
    fn no_pi_without_spanning_tree() {
        let e = |from, to| Edge { from, to, weight: 1.0 };
        let g = Digraph::new(3, vec![e(0, 1), e(2, 1)]).unwrap();
        let gauge = structural_balance(&g).unwrap();
        assert!(left_null_vector(&g, &gauge).is_none());
    }
}
