//! Agent -> relay -> agent: the data a robot shares with the robots that listen to it, and
//! the in-neighbour table the relay hands to each agent.

use super::codec::{DecodeError, Reader, WireMessage, Writer};
use crate::control::NeighbourData;
use crate::ids::RobotId;
use serde::{Deserialize, Serialize};

/// `{p}/agent/{j}/shared`, schema `formation/shared/v1`, 72 bytes:
/// header, robot u32, tick u64, seq u64, r_bar 2×f64, dr_bar 2×f64, s_bar 2×f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SharedData {
    /// Sender j.
    pub robot: RobotId,
    /// Tick of the sensor sample the data was computed from.
    pub tick: u64,
    /// Sender's sequence number: the tick itself (one message per tick), so that "newest wins"
    /// has an upper bound: the proxy and the agents refuse any other value.
    pub seq: u64,
    /// (r̄_j, dr̄_j, s̄_j).
    pub data: NeighbourData,
}

fn write_data(w: &mut Writer<'_>, d: &NeighbourData) {
    w.v2(&d.r_bar);
    w.v2(&d.dr_bar);
    w.v2(&d.s_bar);
}

fn read_data(r: &mut Reader<'_>) -> Result<NeighbourData, DecodeError> {
    Ok(NeighbourData { r_bar: r.v2("r_bar")?, dr_bar: r.v2("dr_bar")?, s_bar: r.v2("s_bar")? })
}

impl WireMessage for SharedData {
    const KIND: u8 = 3;
    const SIZE: usize = 72;
    const SCHEMA: &'static str = "formation/shared/v1";
    fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.robot.get() as u32);
        w.u64(self.tick);
        w.u64(self.seq);
        write_data(w, &self.data);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        Ok(Self { robot: r.robot("robot")?, tick: r.u64(), seq: r.u64(), data: read_data(r)? })
    }
}

/// Most robots a bundle may name (edges or items): bounds what a malformed length can claim.
pub const MAX_BUNDLE_ENTRIES: usize = 4096;

/// One robot's shared data inside a [`Bundle`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Item {
    /// Sender j.
    pub from: RobotId,
    /// Sender's tick.
    pub tick: u64,
    /// Sender's sequence number.
    pub seq: u64,
    /// The shared data.
    pub data: NeighbourData,
}

/// `{p}/agent/{i}/inbox`, schema `formation/bundle/v1`: what the relay delivers to robot i for
/// one consuming tick. Little-endian: header `[f0, 01, 05, 00]`, to u32, tick u64 (the tick
/// that consumes it, lockstep; the relay's tick, realtime), seq u64 (per receiver),
/// topology_version u64, edge count u32, item count u32, then per edge from u32 + a_ij f64
/// (i's in-neighbours under the graph in force, sorted by from), then per item from u32, tick
/// u64, seq u64 and the 6 f64 of [`SharedData`]: 40 + 12 e + 68 m bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Bundle {
    /// Receiver i.
    pub to: RobotId,
    /// Consuming tick.
    pub tick: u64,
    /// Relay's sequence number for receiver i.
    pub seq: u64,
    /// Version of the topology of `edges`.
    pub topology_version: u64,
    /// i's in-neighbours and weights.
    pub edges: Vec<InEdge>,
    /// Data delivered now (may be empty, may hold duplicates or several ticks of one sender).
    pub items: Vec<Item>,
}

impl Bundle {
    /// Schema name (Zenoh encoding schema).
    pub const SCHEMA: &'static str = "formation/bundle/v1";
    /// Header kind byte.
    pub const KIND: u8 = 5;
    const FIXED: usize = 40;
    const EDGE: usize = 12;
    const ITEM: usize = 68;

    /// Encoded size.
    pub fn size(&self) -> usize {
        Self::FIXED + Self::EDGE * self.edges.len() + Self::ITEM * self.items.len()
    }

    /// Encodes into a fresh buffer.
    pub fn encode(&self) -> Vec<u8> {
        let mut buf = vec![0u8; self.size()];
        self.encode_into(&mut buf);
        buf
    }

    /// Encodes into `buf` (exactly [`Self::size`] bytes; a batch's entry).
    pub fn encode_into(&self, buf: &mut [u8]) {
        let mut w = Writer::with_header(buf, Self::KIND);
        w.u32(self.to.get() as u32);
        w.u64(self.tick);
        w.u64(self.seq);
        w.u64(self.topology_version);
        w.u32(self.edges.len() as u32);
        w.u32(self.items.len() as u32);
        for e in &self.edges {
            w.u32(e.from.get() as u32);
            w.f64(e.weight);
        }
        for it in &self.items {
            w.u32(it.from.get() as u32);
            w.u64(it.tick);
            w.u64(it.seq);
            write_data(&mut w, &it.data);
        }
    }

    /// Decodes and validates: exact length, robots in 1..=n and not the receiver, edges sorted
    /// and unique with finite non-zero weights, finite data.
    pub fn decode(bytes: &[u8], n: usize) -> Result<Self, DecodeError> {
        let range = |field, reason: String| DecodeError::Range { field, reason };
        if bytes.len() < Self::FIXED {
            return Err(DecodeError::Length { got: bytes.len(), expected: Self::FIXED, schema: Self::SCHEMA });
        }
        let mut r = Reader::after_header(bytes, Self::KIND)?;
        let to = r.robot("to")?;
        let (tick, seq, topology_version) = (r.u64(), r.u64(), r.u64());
        let (ne, ni) = (r.u32() as usize, r.u32() as usize);
        if ne > MAX_BUNDLE_ENTRIES || ni > MAX_BUNDLE_ENTRIES {
            return Err(range("count", format!("{ne} edges / {ni} items")));
        }
        let expected = Self::FIXED + Self::EDGE * ne + Self::ITEM * ni;
        if bytes.len() != expected {
            return Err(DecodeError::Length { got: bytes.len(), expected, schema: Self::SCHEMA });
        }
        let other = |field, j: RobotId| {
            if j.get() > n || j == to {
                Err(range(field, format!("robot {j} is not another robot of 1..={n}")))
            } else {
                Ok(j)
            }
        };
        if to.get() > n {
            return Err(range("to", format!("robot {to} is not in 1..={n}")));
        }
        let mut edges = Vec::with_capacity(ne);
        for _ in 0..ne {
            let from = other("edges.from", r.robot("edges.from")?)?;
            let weight = r.f64("edges.weight")?;
            if weight == 0.0 {
                return Err(range("edges.weight", "zero weight".into()));
            }
            if edges.last().is_some_and(|e: &InEdge| e.from >= from) {
                return Err(range("edges.from", "edges must be sorted by `from` and unique".into()));
            }
            edges.push(InEdge { from, weight });
        }
        let mut items = Vec::with_capacity(ni);
        for _ in 0..ni {
            let from = other("items.from", r.robot("items.from")?)?;
            items.push(Item { from, tick: r.u64(), seq: r.u64(), data: read_data(&mut r)? });
        }
        Ok(Self { to, tick, seq, topology_version, edges, items })
    }
}

/// One in-neighbour j of robot i with a_ij.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InEdge {
    /// Sender j (1-based).
    pub from: RobotId,
    /// a_ij.
    pub weight: f64,
}

/// `{p}/agent/{i}/topology` and `{p}/chaos/topology/{i}` (JSON): robot i's in-neighbours under
/// the relay's current topology, from sim time `since_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InNeighbours {
    /// Receiver i.
    pub robot: RobotId,
    /// Topology version (increases at every switch).
    pub version: u64,
    /// Sim time from which this table holds (s).
    pub since_s: f64,
    /// Relay's sequence number for this message.
    pub seq: u64,
    /// In-neighbours, ordered by `from`.
    pub edges: Vec<InEdge>,
}

impl InNeighbours {
    /// Checks a received table: robot numbers in 1..=n, not itself, sorted and unique, finite
    /// non-zero weights.
    pub fn validate(&self, n: usize) -> Result<(), DecodeError> {
        let bad = |field, reason: String| Err(DecodeError::Range { field, reason });
        if self.robot.get() > n {
            return bad("robot", format!("{} is not in 1..={n}", self.robot));
        }
        if !self.since_s.is_finite() {
            return Err(DecodeError::NonFinite("since_s"));
        }
        let mut prev = 0;
        for e in &self.edges {
            if e.from.get() > n || e.from == self.robot {
                return bad("edges.from", format!("{} is not another robot in 1..={n}", e.from));
            }
            if e.from.get() <= prev {
                return bad("edges.from", "edges must be sorted by `from` and unique".into());
            }
            if !e.weight.is_finite() || e.weight == 0.0 {
                return bad("edges.weight", format!("{} must be finite and non-zero", e.weight));
            }
            prev = e.from.get();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::agent_to_sim::TorqueCommand;
    use crate::messages::sim_to_agent::SensorSample;
    use nalgebra::Vector2;

    fn data() -> NeighbourData {
        NeighbourData {
            r_bar: Vector2::new(0.1, -0.2),
            dr_bar: Vector2::new(1e-300, -3.5),
            s_bar: Vector2::new(123.456, f64::MIN_POSITIVE),
        }
    }

    #[test]
    fn every_message_round_trips_bit_exactly() {
        let s = SensorSample {
            robot: RobotId::of(3),
            tick: 42,
            seq: 43,
            t: 0.042,
            q: Vector2::new(0.1, 0.2),
            dq: Vector2::new(-1.0, 2.0),
        };
        assert_eq!(SensorSample::decode(&s.encode()).unwrap(), s);
        let t = TorqueCommand {
            robot: RobotId::of(8),
            tick: 7,
            seq: 9,
            tau: Vector2::new(1.5, -2.5),
            theta_hat_norm: 33.0,
            b: 1.0,
        };
        assert_eq!(TorqueCommand::decode(&t.encode()).unwrap(), t);
        let d = SharedData { robot: RobotId::of(2), tick: 5, seq: 6, data: data() };
        assert_eq!(SharedData::decode(&d.encode()).unwrap(), d);
        let b = Bundle {
            to: RobotId::of(1),
            tick: 5,
            seq: 6,
            topology_version: 2,
            edges: vec![InEdge { from: RobotId::of(2), weight: -1.0 }, InEdge { from: RobotId::of(3), weight: 0.5 }],
            items: vec![
                Item { from: RobotId::of(2), tick: 4, seq: 4, data: data() },
                Item { from: RobotId::of(2), tick: 4, seq: 4, data: data() },
            ],
        };
        assert_eq!(b.encode().len(), b.size());
        assert_eq!(Bundle::decode(&b.encode(), 3).unwrap(), b);
        assert_eq!(s.encode().len(), SensorSample::SIZE);
    }

    #[test]
    fn malformed_payloads_are_refused() {
        let d = SharedData { robot: RobotId::of(2), tick: 5, seq: 6, data: data() };
        let good = d.encode();
        assert!(matches!(SharedData::decode(&good[..70]), Err(DecodeError::Length { .. })));
        assert!(matches!(SharedData::decode(&[]), Err(DecodeError::Length { .. })));
        let mut wrong_kind = good.clone();
        wrong_kind[2] = 1;
        assert!(matches!(SharedData::decode(&wrong_kind), Err(DecodeError::Header(..))));
        let mut nan = good.clone();
        nan[24..32].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(matches!(SharedData::decode(&nan), Err(DecodeError::NonFinite(_))));
        let mut zero = good.clone();
        zero[4..8].copy_from_slice(&0u32.to_le_bytes());
        assert!(matches!(SharedData::decode(&zero), Err(DecodeError::Range { .. })));
        // A sensor payload is not a torque even if the sizes happened to match.
        assert!(
            TorqueCommand::decode(
                &SensorSample {
                    robot: RobotId::of(1),
                    tick: 0,
                    seq: 0,
                    t: 0.0,
                    q: Vector2::zeros(),
                    dq: Vector2::zeros()
                }
                .encode()
            )
            .is_err()
        );
        let b = Bundle {
            to: RobotId::of(1),
            tick: 0,
            seq: 0,
            topology_version: 1,
            edges: vec![InEdge { from: RobotId::of(2), weight: 1.0 }],
            items: vec![Item { from: RobotId::of(2), tick: 0, seq: 0, data: data() }],
        };
        let good = b.encode();
        assert!(Bundle::decode(&good, 2).is_ok());
        assert!(Bundle::decode(&good, 1).is_err(), "robot 2 does not exist in a fleet of 1");
        assert!(Bundle::decode(&good[..good.len() - 1], 2).is_err());
        let mut lying_count = good.clone();
        lying_count[36..40].copy_from_slice(&2u32.to_le_bytes());
        assert!(matches!(Bundle::decode(&lying_count, 2), Err(DecodeError::Length { .. })));
        let mut huge = good.clone();
        huge[36..40].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(Bundle::decode(&huge, 2).is_err());
        let mut self_edge = b.clone();
        self_edge.edges[0].from = RobotId::of(1);
        assert!(Bundle::decode(&self_edge.encode(), 2).is_err());
        let mut zero = b.clone();
        zero.edges[0].weight = 0.0;
        assert!(Bundle::decode(&zero.encode(), 2).is_err());
        let mut nan = b.clone();
        nan.items[0].data.s_bar[1] = f64::NAN;
        assert!(matches!(Bundle::decode(&nan.encode(), 2), Err(DecodeError::NonFinite(_))));
        let mut unsorted = b.clone();
        unsorted.to = RobotId::of(3);
        unsorted.edges =
            vec![InEdge { from: RobotId::of(2), weight: 1.0 }, InEdge { from: RobotId::of(1), weight: 1.0 }];
        assert!(Bundle::decode(&unsorted.encode(), 3).is_err());
    }

    #[test]
    fn in_neighbour_tables_are_validated() {
        let ok = InNeighbours {
            robot: RobotId::of(2),
            version: 1,
            since_s: 0.0,
            seq: 0,
            edges: vec![InEdge { from: RobotId::of(1), weight: 1.0 }, InEdge { from: RobotId::of(3), weight: -1.0 }],
        };
        assert!(ok.validate(3).is_ok());
        let mut bad = ok.clone();
        bad.edges.reverse();
        assert!(bad.validate(3).is_err());
        let mut bad = ok.clone();
        bad.edges[0].from = RobotId::of(2);
        assert!(bad.validate(3).is_err());
        let mut bad = ok.clone();
        bad.edges[1].weight = f64::INFINITY;
        assert!(bad.validate(3).is_err());
        assert!(ok.validate(2).is_err());
    }
}
