//! The agent's view of its in-neighbours: the topology tables the relay hands out, and the
//! newest data of every sender, with duplicate / reorder / staleness rules.
//!
//! Rules (README "Robust agents"):
//! - a sample is accepted only if its sequence number is newer than the newest held from that
//!   sender: a repeated sequence number is a duplicate, an older one is stale (reordered);
//!   neither is ever used;
//! - the last few accepted samples are kept per sender, so that the lockstep information
//!   pattern can pick the data of tick k-1 even when tick k already arrived;
//! - the table in force at sim time t is the newest one whose `since_s` <= t.

use formation_core::control::NeighbourData;
use formation_core::messages::agent_to_agent::{Forwarded, InNeighbours};

/// Samples kept per sender.
pub const RING: usize = 4;

/// One accepted sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// Sender's tick.
    pub tick: u64,
    /// Sender's sequence number.
    pub seq: u64,
    /// The data.
    pub data: NeighbourData,
}

/// Outcome of [`Neighbours::accept`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accept {
    /// Stored.
    Ok,
    /// Same sequence number as one already held.
    Duplicate,
    /// Older than one already held.
    Stale,
}

#[derive(Debug, Clone, Default)]
struct Sender {
    ring: [Option<Held>; RING],
    next: usize,
    newest_seq: Option<u64>,
    received: u64,
}

/// Data of every sender plus the topology tables.
#[derive(Debug, Clone)]
pub struct Neighbours {
    senders: Vec<Sender>,
    tables: Vec<InNeighbours>,
}

impl Neighbours {
    /// For a fleet of `n` robots.
    pub fn new(n: usize) -> Self {
        Self { senders: vec![Sender::default(); n], tables: Vec::new() }
    }

    /// Installs a table (validated by the caller). A newer version replaces every table from
    /// its `since_s` on; an older or equal version is ignored. Returns true when installed.
    pub fn set_table(&mut self, t: InNeighbours) -> bool {
        if self.tables.iter().any(|x| x.version >= t.version && x.since_s == t.since_s) {
            return false;
        }
        self.tables.retain(|x| x.since_s < t.since_s);
        self.tables.push(t);
        self.tables.sort_by(|a, b| a.since_s.total_cmp(&b.since_s));
        true
    }

    /// The table in force at sim time t (None before any table arrived).
    pub fn table_at(&self, t: f64) -> Option<&InNeighbours> {
        self.tables.iter().rev().find(|x| x.since_s <= t + 1e-12).or(self.tables.first())
    }

    /// Stores a forwarded sample (the caller checked `to` and `from` ranges).
    pub fn accept(&mut self, f: &Forwarded) -> Accept {
        let s = &mut self.senders[f.from - 1];
        match s.newest_seq {
            Some(q) if f.seq == q => return Accept::Duplicate,
            Some(q) if f.seq < q => return Accept::Stale,
            _ => {}
        }
        if s.ring.iter().flatten().any(|h| h.seq == f.seq) {
            return Accept::Duplicate;
        }
        s.newest_seq = Some(f.seq);
        s.ring[s.next] = Some(Held { tick: f.tick, seq: f.seq, data: f.data });
        s.next = (s.next + 1) % RING;
        s.received += 1;
        Accept::Ok
    }

    /// The newest sample from `from` with tick <= `max_tick` (any tick when None).
    pub fn newest(&self, from: usize, max_tick: Option<u64>) -> Option<&Held> {
        self.senders[from - 1]
            .ring
            .iter()
            .flatten()
            .filter(|h| max_tick.is_none_or(|m| h.tick <= m))
            .max_by_key(|h| h.seq)
    }

    /// Samples accepted from `from`.
    pub fn received(&self, from: usize) -> u64 {
        self.senders[from - 1].received
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_core::messages::agent_to_agent::InEdge;
    use nalgebra::Vector2;

    fn fwd(from: usize, tick: u64, seq: u64) -> Forwarded {
        Forwarded {
            to: 1,
            from,
            tick,
            seq,
            relay_seq: seq,
            topology_version: 1,
            weight: 1.0,
            data: NeighbourData { r_bar: Vector2::new(tick as f64, 0.0), ..Default::default() },
        }
    }

    #[test]
    fn duplicates_and_reordered_samples_are_never_used() {
        let mut nb = Neighbours::new(3);
        assert_eq!(nb.accept(&fwd(2, 5, 5)), Accept::Ok);
        assert_eq!(nb.accept(&fwd(2, 5, 5)), Accept::Duplicate);
        assert_eq!(nb.accept(&fwd(2, 4, 4)), Accept::Stale);
        assert_eq!(nb.accept(&fwd(2, 7, 7)), Accept::Ok);
        assert_eq!(nb.newest(2, None).unwrap().tick, 7);
        assert_eq!(nb.received(2), 2);
        assert!(nb.newest(3, None).is_none());
    }

    #[test]
    fn lockstep_pattern_picks_the_previous_tick_when_the_current_one_arrived() {
        let mut nb = Neighbours::new(2);
        nb.accept(&fwd(2, 9, 9));
        nb.accept(&fwd(2, 10, 10));
        assert_eq!(nb.newest(2, Some(9)).unwrap().tick, 9);
        assert_eq!(nb.newest(2, Some(10)).unwrap().tick, 10);
        assert!(nb.newest(2, Some(8)).is_none());
    }

    #[test]
    fn tables_apply_by_sim_time_and_version() {
        let t = |version, since_s, from| InNeighbours {
            robot: 1,
            version,
            since_s,
            seq: 0,
            edges: vec![InEdge { from, weight: 1.0 }],
        };
        let mut nb = Neighbours::new(3);
        assert!(nb.set_table(t(1, 0.0, 2)));
        assert!(nb.set_table(t(2, 5.0, 3)));
        assert_eq!(nb.table_at(1.0).unwrap().edges[0].from, 2);
        assert_eq!(nb.table_at(5.0).unwrap().edges[0].from, 3);
        assert!(!nb.set_table(t(1, 5.0, 2)), "an older version must not replace a newer one");
        // A runtime change from 3 s on replaces everything scheduled after it.
        assert!(nb.set_table(t(3, 3.0, 2)));
        assert_eq!(nb.table_at(6.0).unwrap().version, 3);
    }
}
