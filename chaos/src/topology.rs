//! The topology timeline the relay owns: for every graph of the scenario (the base
//! `[topology]` and each `[[topology.switch]]`), each robot's in-neighbour table and each
//! robot's out-neighbours, precomputed so forwarding is a slice scan.

use formation_core::messages::agent_to_agent::{InEdge, InNeighbours};
use formation_core::scenario::Scenario;

/// One graph of the timeline, seen from the relay.
#[derive(Debug, Clone)]
pub struct Phase {
    /// Sim time from which it holds (s).
    pub from_s: f64,
    /// Version (1 for the base graph, +1 per switch).
    pub version: u64,
    /// `out[j]` = (i, a_ij) for every robot i that listens to robot j (0-based j, 1-based i).
    pub out: Vec<Vec<(usize, f64)>>,
    /// Edge count.
    pub edges: usize,
}

/// The whole timeline.
#[derive(Debug, Clone)]
pub struct Timeline {
    /// Graphs by time.
    pub phases: Vec<Phase>,
    n: usize,
}

impl Timeline {
    /// From a validated scenario.
    pub fn new(s: &Scenario) -> Self {
        let n = s.len();
        let phases = s
            .topologies
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let mut out = vec![Vec::new(); n];
                for e in p.graph.edges() {
                    out[e.from].push((e.to + 1, e.weight));
                }
                out.iter_mut().for_each(|o| o.sort_by_key(|&(i, _)| i));
                Phase { from_s: p.from_s, version: k as u64 + 1, out, edges: p.graph.edges().len() }
            })
            .collect();
        Self { phases, n }
    }

    /// Index of the graph in force at sim time t.
    pub fn index_at(&self, t: f64) -> usize {
        self.phases.iter().rposition(|p| p.from_s <= t + 1e-12).unwrap_or(0)
    }

    /// Robot `robot`'s (1-based) in-neighbour table for every graph of the timeline.
    pub fn tables(&self, robot: usize) -> Vec<InNeighbours> {
        self.phases
            .iter()
            .map(|p| {
                let mut edges: Vec<InEdge> = (0..self.n)
                    .flat_map(|j| {
                        p.out[j]
                            .iter()
                            .filter(|&&(i, _)| i == robot)
                            .map(move |&(_, w)| InEdge { from: j + 1, weight: w })
                    })
                    .collect();
                edges.sort_by_key(|e| e.from);
                InNeighbours { robot, version: p.version, since_s: p.from_s, seq: p.version, edges }
            })
            .collect()
    }
}
