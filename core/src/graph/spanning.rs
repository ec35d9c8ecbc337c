//! Directed spanning tree (Assumption 2, ERRATA 2): some root reaches every robot along edges
//! j -> i. Linear time: the root of the last depth-first search started over all robots is the
//! only candidate ("mother vertex"); the graph has a spanning tree iff it reaches everybody.

use super::{Digraph, GraphError, number};
use crate::AgentIndex;

/// Returns a root of a directed spanning tree, or names a robot that no root reaches.
pub fn spanning_tree_root(graph: &Digraph) -> Result<AgentIndex, GraphError> {
    let n = graph.len();
    if n == 0 {
        return Ok(0);
    }
    // Out-neighbour lists: information flows j -> i.
    let mut out = vec![Vec::new(); n];
    for e in graph.edges() {
        out[e.from].push(e.to);
    }
    let mut seen = vec![false; n];
    let mut candidate = 0;
    for start in 0..n {
        if !seen[start] {
            reach(&out, start, &mut seen);
            candidate = start;
        }
    }
    let mut from_candidate = vec![false; n];
    reach(&out, candidate, &mut from_candidate);
    match from_candidate.iter().position(|&r| !r) {
        None => Ok(candidate),
        Some(unreached) => Err(GraphError::NoSpanningTree { root: number(candidate), unreachable: number(unreached) }),
    }
}

fn reach(out: &[Vec<usize>], start: usize, seen: &mut [bool]) {
    let mut stack = vec![start];
    seen[start] = true;
    while let Some(u) = stack.pop() {
        for &v in &out[u] {
            if !seen[v] {
                seen[v] = true;
                stack.push(v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::Edge;

    fn graph(n: usize, edges: &[(usize, usize)]) -> Digraph {
        let edges = edges.iter().map(|&(from, to)| Edge { from, to, weight: 1.0 }).collect();
        Digraph::new(n, edges).unwrap()
    }

    #[test]
    fn chain_has_its_head_as_root() {
        let g = graph(4, &[(2, 1), (1, 0), (2, 3)]);
        assert_eq!(spanning_tree_root(&g), Ok(2));
    }

    #[test]
    fn two_sources_have_no_spanning_tree() {
        // 1 -> 2 <- 3: robots 1 and 3 are both sources; neither reaches the other.
        let g = graph(3, &[(0, 1), (2, 1)]);
        match spanning_tree_root(&g) {
            Err(GraphError::NoSpanningTree { root, unreachable }) => {
                assert_eq!(root, 3);
                assert_eq!(unreachable, 1);
            }
            other => panic!("expected NoSpanningTree, got {other:?}"),
        }
    }

    #[test]
    fn isolated_robot_is_named() {
        let g = graph(3, &[(0, 1), (1, 0)]);
        assert!(matches!(spanning_tree_root(&g), Err(GraphError::NoSpanningTree { unreachable: 1, root: 3 })));
    }

    #[test]
    fn ring_is_strongly_connected() {
        let g = graph(5, &[(0, 1), (1, 2), (2, 3), (3, 4), (4, 0)]);
        assert!(spanning_tree_root(&g).is_ok());
    }
}
