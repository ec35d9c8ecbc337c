//! The agent's side of the relay: the bundles it receives, its view of the topology, and the
//! newest data of every in-neighbour, with the duplicate / reorder / silence rules. The agent
//! process and the in-process simulator run this same code.
//!
//! Rules (docs/faults.md "Robust agents"):
//! - a sample is used only if its sequence number is newer than the newest held from that
//!   sender: the same sequence number again is a duplicate, an older one is stale (it was
//!   reordered); neither is ever used, so an agent never goes back in time;
//! - the topology is the table of the newest bundle (by topology version) applied;
//! - **silence**: the last value of a neighbour is held while its age (sim time between the
//!   agent's tick and the tick the data was computed at) is at most `timeout_s`; past that the
//!   neighbour is dropped from the sums (its term is 0, as if the edge were cut) until fresh
//!   data arrives;
//! - lockstep: the bundle of consuming tick k is applied only when the agent computes tick k
//!   (bundles of later ticks wait in a small stash), so what an agent knows at tick k does not
//!   depend on how fast the network was.

use super::relay::WINDOW;
use crate::control::NeighbourData;
use crate::ids::{RobotId, SimClock};
use crate::messages::agent_to_agent::{Bundle, InEdge, Item};
use std::collections::BTreeMap;

/// The newest sample held from one sender.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// Sender's tick.
    pub tick: u64,
    /// Sender's sequence number.
    pub seq: u64,
    /// The data.
    pub data: NeighbourData,
}

/// What happened to one item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accept {
    /// Newer than anything held: now the newest.
    Ok,
    /// Same sequence number as the newest held.
    Duplicate,
    /// Older than the newest held.
    Stale,
}

/// Per-sender counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SenderCounters {
    /// Items accepted.
    pub received: u64,
    /// Duplicates dropped.
    pub duplicates: u64,
    /// Stale (reordered) items dropped.
    pub stale: u64,
}

/// The agent's inbox.
#[derive(Debug, Clone)]
pub struct Inbox {
    newest: Vec<Option<Held>>,
    counters: Vec<SenderCounters>,
    version: u64,
    edges: Vec<InEdge>,
    stash: BTreeMap<u64, Bundle>,
    applied_through: Option<u64>,
    /// Bundles refused because their tick was already applied or too far ahead.
    pub bundles_refused: u64,
}

impl Inbox {
    /// For robot `to` of a fleet of `n`.
    pub fn new(n: usize) -> Self {
        Self {
            newest: vec![None; n],
            counters: vec![SenderCounters::default(); n],
            version: 0,
            edges: Vec::new(),
            stash: BTreeMap::new(),
            applied_through: None,
            bundles_refused: 0,
        }
    }

    /// Topology version of the table in use (0 before any bundle).
    pub fn topology_version(&self) -> u64 {
        self.version
    }

    /// In-neighbours in use, sorted by `from`.
    pub fn edges(&self) -> &[InEdge] {
        &self.edges
    }

    /// Newest sample held from `from`.
    pub fn newest(&self, from: RobotId) -> Option<&Held> {
        self.newest[from.index()].as_ref()
    }

    /// Counters of sender `from`.
    pub fn sender(&self, from: RobotId) -> SenderCounters {
        self.counters[from.index()]
    }

    /// Totals over every sender.
    pub fn totals(&self) -> SenderCounters {
        self.counters.iter().fold(SenderCounters::default(), |a, c| SenderCounters {
            received: a.received + c.received,
            duplicates: a.duplicates + c.duplicates,
            stale: a.stale + c.stale,
        })
    }

    /// Stores one item under the sequence rules.
    pub fn accept(&mut self, it: &Item) -> Accept {
        let k = it.from.index();
        let verdict = match self.newest[k] {
            Some(h) if it.seq == h.seq => Accept::Duplicate,
            Some(h) if it.seq < h.seq => Accept::Stale,
            _ => Accept::Ok,
        };
        let c = &mut self.counters[k];
        match verdict {
            Accept::Ok => {
                self.newest[k] = Some(Held { tick: it.tick, seq: it.seq, data: it.data });
                c.received += 1;
            }
            Accept::Duplicate => c.duplicates += 1,
            Accept::Stale => c.stale += 1,
        }
        verdict
    }

    /// Applies a bundle now (realtime, or from the stash): its table if not older than the one
    /// in use, then its items in order.
    pub fn apply(&mut self, b: &Bundle) {
        if b.topology_version >= self.version {
            self.version = b.topology_version;
            self.edges.clone_from(&b.edges);
        }
        for it in &b.items {
            self.accept(it);
        }
    }

    /// Lockstep: keeps a bundle until its tick is computed. Refuses one whose tick was applied
    /// already, one more than [`WINDOW`] ticks ahead, and a second bundle for the same tick.
    pub fn stash(&mut self, b: Bundle) -> bool {
        let floor = self.applied_through.map_or(0, |a| a + 1);
        if b.tick < floor || b.tick > floor + WINDOW || self.stash.contains_key(&b.tick) {
            self.bundles_refused += 1;
            return false;
        }
        self.stash.insert(b.tick, b);
        true
    }

    /// Lockstep: true when the bundle of consuming tick `k` is here (or was applied).
    pub fn has(&self, k: u64) -> bool {
        self.stash.contains_key(&k) || self.applied_through.is_some_and(|a| a >= k)
    }

    /// Lockstep: applies every stashed bundle up to tick `k`, in tick order.
    pub fn apply_through(&mut self, k: u64) {
        while let Some(entry) = self.stash.first_entry() {
            if *entry.key() > k {
                break;
            }
            let b = entry.remove();
            self.apply(&b);
        }
        self.applied_through = Some(self.applied_through.map_or(k, |a| a.max(k)));
    }

    /// Lockstep, an agent joining a run under way at tick `k`: drops every stashed bundle up
    /// to tick `k` unapplied (whether one came before the join depends on timing alone) and
    /// refuses any that comes later. Returns how many were dropped.
    pub fn skip_through(&mut self, k: u64) -> usize {
        let kept = self.stash.split_off(&(k + 1));
        let dropped = std::mem::replace(&mut self.stash, kept).len();
        self.bundles_refused += dropped as u64;
        self.applied_through = Some(self.applied_through.map_or(k, |a| a.max(k)));
        dropped
    }

    /// The neighbour terms for the agent's tick at sim time `t`: (a_ij, data) of every
    /// in-neighbour whose newest data is at most `timeout_s` old, into `out` (cleared first).
    /// Returns how many in-neighbours were left out (silent past the timeout, or never heard).
    pub fn select(&self, t: f64, period: f64, timeout_s: f64, out: &mut Vec<(f64, NeighbourData)>) -> usize {
        out.clear();
        let mut missing = 0;
        for e in &self.edges {
            match &self.newest[e.from.index()] {
                Some(h) if t - SimClock::new(period).time(h.tick) <= timeout_s + 1e-12 => out.push((e.weight, h.data)),
                _ => missing += 1,
            }
        }
        missing
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn item(from: usize, tick: u64) -> Item {
        Item {
            from: RobotId::of(from),
            tick,
            seq: tick,
            data: NeighbourData { r_bar: Vector2::new(tick as f64, 0.0), ..Default::default() },
        }
    }

    fn bundle(tick: u64, version: u64, items: Vec<Item>) -> Bundle {
        Bundle {
            to: RobotId::of(1),
            tick,
            seq: tick,
            topology_version: version,
            edges: vec![InEdge { from: RobotId::of(2), weight: 1.0 }, InEdge { from: RobotId::of(3), weight: -1.0 }],
            items,
        }
    }

    #[test]
    fn duplicates_and_reordered_samples_are_never_used() {
        let mut ib = Inbox::new(3);
        assert_eq!(ib.accept(&item(2, 5)), Accept::Ok);
        assert_eq!(ib.accept(&item(2, 5)), Accept::Duplicate);
        assert_eq!(ib.accept(&item(2, 4)), Accept::Stale);
        assert_eq!(ib.accept(&item(2, 7)), Accept::Ok);
        assert_eq!(ib.newest(RobotId::of(2)).unwrap().tick, 7);
        assert_eq!(ib.sender(RobotId::of(2)), SenderCounters { received: 2, duplicates: 1, stale: 1 });
        assert!(ib.newest(RobotId::of(3)).is_none());
    }

    #[test]
    fn a_silent_neighbour_is_held_until_the_timeout_then_dropped() {
        let mut ib = Inbox::new(3);
        ib.apply(&bundle(1, 1, vec![item(2, 0), item(3, 0)]));
        let mut out = Vec::new();
        assert_eq!(ib.select(0.5, 0.001, 0.5, &mut out), 0);
        assert_eq!(out.len(), 2);
        assert_eq!(ib.select(0.501, 0.001, 0.5, &mut out), 2, "both older than 0.5 s");
        assert!(out.is_empty());
        ib.apply(&bundle(2, 1, vec![item(3, 400)]));
        assert_eq!(ib.select(0.501, 0.001, 0.5, &mut out), 1);
        assert_eq!(out, vec![(-1.0, ib.newest(RobotId::of(3)).unwrap().data)]);
    }

    #[test]
    fn lockstep_bundles_apply_only_at_their_tick() {
        let mut ib = Inbox::new(3);
        assert!(ib.stash(bundle(0, 1, vec![item(2, 0)])));
        assert!(ib.stash(bundle(1, 1, vec![item(2, 1)])));
        assert!(!ib.stash(bundle(1, 1, vec![])), "a second bundle for one tick is refused");
        assert!(ib.has(0) && ib.has(1) && !ib.has(2));
        ib.apply_through(0);
        assert_eq!(ib.newest(RobotId::of(2)).unwrap().tick, 0, "tick 1's bundle must wait for tick 1");
        assert!(!ib.stash(bundle(0, 1, vec![])), "tick 0 was applied");
        assert!(!ib.stash(bundle(1 + WINDOW + 1, 1, vec![])));
        ib.apply_through(1);
        assert_eq!(ib.newest(RobotId::of(2)).unwrap().tick, 1);
        assert_eq!(ib.bundles_refused, 3);
    }

    #[test]
    fn the_newest_topology_version_wins() {
        let mut ib = Inbox::new(3);
        ib.apply(&bundle(5, 2, vec![]));
        let mut old = bundle(4, 1, vec![]);
        old.edges = vec![InEdge { from: RobotId::of(2), weight: 5.0 }];
        ib.apply(&old);
        assert_eq!(ib.topology_version(), 2);
        assert_eq!(ib.edges().len(), 2);
    }
}
