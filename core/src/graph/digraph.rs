//! The signed weighted digraph, stored as compressed in-neighbour rows (CSR) so that the
//! controller's sums over in-neighbours are a contiguous scan with no allocation.

use super::{GraphError, number};
use crate::AgentIndex;

/// One directed edge `from -> to` (robot `to` receives from robot `from`), 0-based.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Sender j (0-based).
    pub from: AgentIndex,
    /// Receiver i (0-based).
    pub to: AgentIndex,
    /// a_ij: positive = cooperative, negative = competitive.
    pub weight: f64,
}

/// A signed weighted digraph over robots `0..n` (ERRATA 2: a_ij != 0 means j -> i).
#[derive(Debug, Clone, PartialEq)]
pub struct Digraph {
    n: usize,
    edges: Vec<Edge>,
    /// CSR offsets: in-neighbours of i are `nbr[row[i]..row[i + 1]]`.
    row: Vec<usize>,
    /// (j, a_ij) for every in-neighbour j of i, rows ordered by j.
    nbr: Vec<(AgentIndex, f64)>,
}

impl Digraph {
    /// Builds a graph from 0-based edges, rejecting out-of-range robots, self-loops, duplicate
    /// edges and zero or non-finite weights.
    pub fn new(n: usize, edges: Vec<Edge>) -> Result<Self, GraphError> {
        for e in &edges {
            if e.from >= n || e.to >= n {
                let bad = if e.from >= n { e.from } else { e.to };
                return Err(GraphError::RobotOutOfRange {
                    from: number(e.from),
                    to: number(e.to),
                    bad: number(bad),
                    n,
                });
            }
            if e.from == e.to {
                return Err(GraphError::SelfLoop(number(e.from)));
            }
            if !e.weight.is_finite() || e.weight == 0.0 {
                return Err(GraphError::BadWeight { from: number(e.from), to: number(e.to), weight: e.weight });
            }
        }
        let mut rows: Vec<Vec<(AgentIndex, f64)>> = vec![Vec::new(); n];
        for e in &edges {
            rows[e.to].push((e.from, e.weight));
        }
        let mut row = Vec::with_capacity(n + 1);
        let mut nbr = Vec::with_capacity(edges.len());
        row.push(0);
        for (i, r) in rows.iter_mut().enumerate() {
            r.sort_by_key(|&(j, _)| j);
            if let Some(w) = r.windows(2).find(|w| w[0].0 == w[1].0) {
                return Err(GraphError::DuplicateEdge { from: number(w[0].0), to: number(i) });
            }
            nbr.extend_from_slice(r);
            row.push(nbr.len());
        }
        Ok(Self { n, edges, row, nbr })
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for a graph with no robots.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The edges as given.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// In-neighbours of robot `i` with their weights a_ij, ordered by j.
    #[inline]
    pub fn in_neighbours(&self, i: AgentIndex) -> &[(AgentIndex, f64)] {
        &self.nbr[self.row[i]..self.row[i + 1]]
    }

    /// a_ij, or 0 when there is no edge j -> i.
    pub fn weight(&self, i: AgentIndex, j: AgentIndex) -> f64 {
        self.in_neighbours(i).iter().find(|&&(k, _)| k == j).map_or(0.0, |&(_, w)| w)
    }

    /// Dense adjacency matrix A = \[a_ij\] (for analysis and tests; n x n).
    pub fn adjacency(&self) -> nalgebra::DMatrix<f64> {
        let mut a = nalgebra::DMatrix::zeros(self.n, self.n);
        for e in &self.edges {
            a[(e.to, e.from)] = e.weight;
        }
        a
    }

    /// Undirected neighbour lists with the sign of each edge (used by the balance check).
    pub(crate) fn undirected(&self) -> Vec<Vec<(AgentIndex, f64)>> {
        let mut adj = vec![Vec::new(); self.n];
        for e in &self.edges {
            adj[e.to].push((e.from, e.weight));
            adj[e.from].push((e.to, e.weight));
        }
        adj
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(from: usize, to: usize, weight: f64) -> Edge {
        Edge { from, to, weight }
    }

    #[test]
    fn in_neighbours_follow_edge_direction() {
        let g = Digraph::new(3, vec![e(0, 1, 2.0), e(2, 1, -1.0), e(1, 0, 1.0)]).unwrap();
        assert_eq!(g.in_neighbours(1), &[(0, 2.0), (2, -1.0)]);
        assert_eq!(g.in_neighbours(0), &[(1, 1.0)]);
        assert!(g.in_neighbours(2).is_empty());
        assert_eq!(g.weight(1, 0), 2.0);
        assert_eq!(g.weight(0, 1), 1.0);
        assert_eq!(g.adjacency()[(1, 2)], -1.0);
    }

    #[test]
    fn rejects_malformed_edges() {
        assert!(matches!(Digraph::new(2, vec![e(0, 2, 1.0)]), Err(GraphError::RobotOutOfRange { bad: 3, .. })));
        assert_eq!(Digraph::new(2, vec![e(1, 1, 1.0)]), Err(GraphError::SelfLoop(2)));
        assert!(matches!(
            Digraph::new(2, vec![e(0, 1, 1.0), e(0, 1, 2.0)]),
            Err(GraphError::DuplicateEdge { from: 1, to: 2 })
        ));
        assert!(matches!(Digraph::new(2, vec![e(0, 1, 0.0)]), Err(GraphError::BadWeight { .. })));
        assert!(matches!(Digraph::new(2, vec![e(0, 1, f64::NAN)]), Err(GraphError::BadWeight { .. })));
    }
}
