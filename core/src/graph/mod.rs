//! Signed weighted digraphs (ERRATA 1-3): the interaction topology of the fleet.
//!
//! An edge `from = j -> to = i` with weight `a_ij` means robot i receives information from
//! robot j (ERRATA 2). A positive weight is a cooperative link, a negative one competitive.

mod balance;
mod digraph;
mod file;
mod laplacian;
mod spanning;

pub use balance::{Gauge, structural_balance};
pub use digraph::{Digraph, Edge};
pub use file::{EdgeFile, TopologySwitchFile};
pub use laplacian::{formation_end_point, gauge_transformed, laplacian, left_null_vector};
pub use spanning::spanning_tree_root;

use crate::AgentIndex;

/// Why a graph cannot be used by the paper's protocol.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// Assumption 1 fails: a cycle (ignoring direction) carries an odd number of negative edges.
    /// The cycle lists 1-based robot numbers; the first robot is repeated at the end.
    #[error("not structurally balanced: cycle {} has an odd number ({negative}) of negative edges", fmt_cycle(cycle))]
    Unbalanced {
        /// 1-based robot numbers along the cycle, first repeated at the end.
        cycle: Vec<usize>,
        /// How many edges of the cycle are negative (odd).
        negative: usize,
    },
    /// Assumption 2 fails: no robot reaches every other one along j -> i edges.
    #[error(
        "no directed spanning tree: robot {unreachable} is not reached from robot {root} \
         (the only candidate root), nor from any other robot"
    )]
    NoSpanningTree {
        /// 1-based number of the best candidate root.
        root: usize,
        /// 1-based number of a robot the candidate root does not reach.
        unreachable: usize,
    },
    /// An edge names a robot outside 1..=n.
    #[error("edge {from} -> {to} names robot {bad}, but robots are numbered 1..={n}")]
    RobotOutOfRange {
        /// 1-based source.
        from: usize,
        /// 1-based target.
        to: usize,
        /// The offending 1-based number.
        bad: usize,
        /// Number of robots.
        n: usize,
    },
    /// An edge from a robot to itself.
    #[error("edge {0} -> {0} is a self-loop; a robot does not listen to itself")]
    SelfLoop(usize),
    /// The same directed edge twice.
    #[error("edge {from} -> {to} is given twice")]
    DuplicateEdge {
        /// 1-based source.
        from: usize,
        /// 1-based target.
        to: usize,
    },
    /// A weight that is zero or not finite.
    #[error("edge {from} -> {to} has weight {weight}: a weight must be finite and non-zero")]
    BadWeight {
        /// 1-based source.
        from: usize,
        /// 1-based target.
        to: usize,
        /// The weight given.
        weight: f64,
    },
}

fn fmt_cycle(cycle: &[usize]) -> String {
    cycle.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(" - ")
}

/// Both assumptions of the paper at once: returns the gauge Φ of a structurally balanced graph
/// with a directed spanning tree.
pub fn check_assumptions(graph: &Digraph) -> Result<Gauge, GraphError> {
    let gauge = structural_balance(graph)?;
    spanning_tree_root(graph)?;
    Ok(gauge)
}

/// Index helper shared by the submodules.
pub(crate) fn number(i: AgentIndex) -> usize {
    crate::robot_number(i)
}
