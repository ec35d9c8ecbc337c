//! The topology timeline as the relay serves it: for every graph of the scenario (the base
//! `[topology]` and each `[[topology.switch]]`), each robot's out-neighbours (for routing) and
//! in-neighbour table (handed to the agent in every bundle), precomputed so that routing is a
//! slice scan.

use crate::ids::RobotId;
use crate::messages::agent_to_agent::{InEdge, InNeighbours};
use crate::scenario::Scenario;

/// One graph of the timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct Phase {
    /// Sim time from which it holds (s).
    pub from_s: f64,
    /// Version (1 for the base graph, +1 per switch).
    pub version: u64,
    /// `out[j]` = (i, a_ij) for every robot i that listens to robot j (indexed by j's slot),
    /// sorted by i.
    pub out: Vec<Vec<(RobotId, f64)>>,
    /// `inn[i]` = robot i+1's in-neighbours, sorted by `from`.
    pub inn: Vec<Vec<InEdge>>,
    /// Edge count.
    pub edges: usize,
}

/// The whole timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    /// Graphs by time.
    pub phases: Vec<Phase>,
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
                let mut inn = vec![Vec::new(); n];
                for e in p.graph.edges() {
                    out[e.from].push((RobotId::from_index(e.to), e.weight));
                    inn[e.to].push(InEdge { from: RobotId::from_index(e.from), weight: e.weight });
                }
                out.iter_mut().for_each(|o| o.sort_by_key(|&(i, _)| i));
                inn.iter_mut().for_each(|o| o.sort_by_key(|e| e.from));
                Phase { from_s: p.from_s, version: k as u64 + 1, out, inn, edges: p.graph.edges().len() }
            })
            .collect();
        Self { phases }
    }

    /// Index of the graph in force at sim time t.
    pub fn index_at(&self, t: f64) -> usize {
        self.phases.iter().rposition(|p| p.from_s <= t + 1e-12).unwrap_or(0)
    }

    /// The graph in force at sim time t.
    pub fn at(&self, t: f64) -> &Phase {
        &self.phases[self.index_at(t)]
    }

    /// Robot `robot`'s in-neighbour table for every graph of the timeline.
    pub fn tables(&self, robot: RobotId) -> Vec<InNeighbours> {
        self.phases
            .iter()
            .map(|p| InNeighbours {
                robot,
                version: p.version,
                since_s: p.from_s,
                seq: p.version,
                edges: p.inn[robot.index()].clone(),
            })
            .collect()
    }
}
