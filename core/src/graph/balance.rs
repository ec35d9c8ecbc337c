//! Structural balance (Assumption 1, ERRATA 1): find a gauge Φ = diag(φ_i), φ_i = ±1, with
//! φ_i φ_j a_ij >= 0 on every edge, or a cycle with an odd number of negative edges.
//!
//! Breadth-first two-colouring of the undirected graph: a positive edge keeps the colour, a
//! negative edge flips it. A conflict on edge (u, v) closes a cycle through the BFS tree whose
//! parity of negative edges is odd, which is returned as the certificate.

use super::{Digraph, GraphError, number};
use std::collections::VecDeque;

/// The gauge Φ of a structurally balanced graph: `phi[i]` is +1 or -1.
///
/// Φ and -Φ are both gauges; we normalise so that the larger group is +1 and, on a tie, the
/// group of robot 1 is +1. For the paper's G2 this gives diag(-1,-1,-1,1,1,1,1,1).
#[derive(Debug, Clone, PartialEq)]
pub struct Gauge {
    /// φ_i for every robot (0-based index).
    pub phi: Vec<f64>,
}

impl Gauge {
    /// The identity gauge (an unsigned graph).
    pub fn identity(n: usize) -> Self {
        Self { phi: vec![1.0; n] }
    }

    /// True when every φ_i = 1 (no competitive partition).
    pub fn is_identity(&self) -> bool {
        self.phi.iter().all(|&p| p > 0.0)
    }
}

/// Checks Assumption 1 and returns the normalised gauge, or the odd cycle.
pub fn structural_balance(graph: &Digraph) -> Result<Gauge, GraphError> {
    let n = graph.len();
    let adj = graph.undirected();
    let mut colour = vec![0i8; n]; // 0 = unvisited, else ±1
    let mut parent = vec![usize::MAX; n];
    let mut depth = vec![0usize; n];
    for start in 0..n {
        if colour[start] != 0 {
            continue;
        }
        colour[start] = 1;
        let mut queue = VecDeque::from([start]);
        while let Some(u) = queue.pop_front() {
            for &(v, w) in &adj[u] {
                let want = if w > 0.0 { colour[u] } else { -colour[u] };
                if colour[v] == 0 {
                    colour[v] = want;
                    parent[v] = u;
                    depth[v] = depth[u] + 1;
                    queue.push_back(v);
                } else if colour[v] != want {
                    return Err(odd_cycle(graph, &parent, &depth, u, v));
                }
            }
        }
    }
    let plus = colour.iter().filter(|&&c| c > 0).count();
    let flip = match (2 * plus).cmp(&n) {
        std::cmp::Ordering::Less => true,
        std::cmp::Ordering::Greater => false,
        std::cmp::Ordering::Equal => n > 0 && colour[0] < 0,
    };
    let s = if flip { -1.0 } else { 1.0 };
    Ok(Gauge { phi: colour.iter().map(|&c| s * f64::from(c)).collect() })
}

/// The cycle u -> ... -> lca -> ... -> v -> u through the BFS tree, closed by edge (u, v).
fn odd_cycle(graph: &Digraph, parent: &[usize], depth: &[usize], u: usize, v: usize) -> GraphError {
    let (mut a, mut b) = (u, v);
    let mut left = vec![a];
    let mut right = vec![b];
    while depth[a] > depth[b] {
        a = parent[a];
        left.push(a);
    }
    while depth[b] > depth[a] {
        b = parent[b];
        right.push(b);
    }
    while a != b {
        a = parent[a];
        b = parent[b];
        left.push(a);
        right.push(b);
    }
    right.pop(); // the lowest common ancestor is already the last of `left`
    let mut cycle: Vec<usize> = left;
    cycle.extend(right.into_iter().rev());
    cycle.push(u);
    // Count negative edges along the cycle (either direction may carry the edge).
    let sign_between = |x: usize, y: usize| {
        let w = graph.weight(x, y);
        if w != 0.0 { w } else { graph.weight(y, x) }
    };
    let negative = cycle.windows(2).filter(|w| sign_between(w[0], w[1]) < 0.0).count();
    GraphError::Unbalanced { cycle: cycle.into_iter().map(number).collect(), negative }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::Edge;

    fn graph(n: usize, edges: &[(usize, usize, f64)]) -> Digraph {
        let edges = edges.iter().map(|&(from, to, weight)| Edge { from, to, weight }).collect();
        Digraph::new(n, edges).unwrap()
    }

    #[test]
    fn unsigned_graph_has_identity_gauge() {
        let g = graph(3, &[(0, 1, 1.0), (1, 2, 2.0), (2, 0, 0.5)]);
        assert_eq!(structural_balance(&g).unwrap(), Gauge::identity(3));
    }

    #[test]
    fn bipartite_graph_gauge_makes_phi_a_phi_non_negative() {
        // {1,2,3} against {4,5}: negative edges cross, positive edges stay inside.
        let g = graph(5, &[(0, 1, 1.0), (1, 2, 1.0), (2, 3, -1.0), (3, 4, 1.0), (4, 0, -2.0), (3, 2, -0.5)]);
        let gauge = structural_balance(&g).unwrap();
        assert_eq!(gauge.phi, vec![1.0, 1.0, 1.0, -1.0, -1.0]);
        let a = g.adjacency();
        for i in 0..5 {
            for j in 0..5 {
                assert!(gauge.phi[i] * a[(i, j)] * gauge.phi[j] >= 0.0, "({i},{j})");
            }
        }
    }

    #[test]
    fn majority_group_is_positive() {
        // Robots 1..3 against 4..8 as in the paper's G2: Φ = diag(-1,-1,-1,1,1,1,1,1).
        let mut e = Vec::new();
        for i in 0..8 {
            let j = (i + 1) % 8;
            let cross = (i < 3) != (j < 3);
            let w = if cross { -1.0 } else { 1.0 };
            e.push((i, j, w));
            e.push((j, i, w));
        }
        let gauge = structural_balance(&graph(8, &e)).unwrap();
        assert_eq!(gauge.phi, vec![-1., -1., -1., 1., 1., 1., 1., 1.]);
    }

    #[test]
    fn odd_negative_cycle_is_rejected_with_the_cycle() {
        // Triangle 1-2-3 with one negative edge, plus a balanced tail to robot 4.
        let g = graph(4, &[(0, 1, 1.0), (1, 2, 1.0), (2, 0, -1.0), (2, 3, -1.0)]);
        match structural_balance(&g) {
            Err(GraphError::Unbalanced { cycle, negative }) => {
                assert_eq!(negative % 2, 1);
                assert_eq!(cycle.first(), cycle.last());
                let mut inner = cycle[..cycle.len() - 1].to_vec();
                inner.sort();
                assert_eq!(inner, vec![1, 2, 3]);
            }
            other => panic!("expected Unbalanced, got {other:?}"),
        }
    }

    #[test]
    fn even_negative_cycle_is_balanced() {
        let g = graph(4, &[(0, 1, -1.0), (1, 2, -1.0), (2, 3, 1.0), (3, 0, 1.0)]);
        let gauge = structural_balance(&g).unwrap();
        assert_eq!(gauge.phi[0], gauge.phi[2]);
        assert_eq!(gauge.phi[0], -gauge.phi[1]);
    }
}
