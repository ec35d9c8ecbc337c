//! The graph as a scenario file writes it (`[topology]` edges, `[[topology.switch]]`, and a
//! chaos plan's switches): what the user typed, before validation makes a [`super::Digraph`].

use serde::{Deserialize, Serialize};

/// `[[topology.switch]]`: from `at_s` on, the graph is `edges`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopologySwitchFile {
    /// Sim time of the switch (s), in (0, horizon), increasing.
    pub at_s: f64,
    /// The new edges (structural balance is required).
    pub edges: Vec<EdgeFile>,
    /// Accept a graph without a directed spanning tree for this interval (default false).
    #[serde(default)]
    pub allow_no_spanning_tree: bool,
    /// Accept a graph that is not structurally balanced for this interval (default false): the
    /// paper's assumption 1 fails, the recorder measures the formation error with Φ = I.
    #[serde(default)]
    pub allow_unbalanced: bool,
}

/// One edge.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeFile {
    /// Sender j (1-based).
    pub from: usize,
    /// Receiver i (1-based).
    pub to: usize,
    /// a_ij, non-zero; negative = competitive.
    pub weight: f64,
}
