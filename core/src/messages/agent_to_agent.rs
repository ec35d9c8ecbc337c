//! Agent -> relay -> agent: the data a robot shares with the robots that listen to it, and
//! the in-neighbour table the relay hands to each agent.

use super::codec::{DecodeError, Reader, WireMessage, Writer};
use crate::control::NeighbourData;
use serde::{Deserialize, Serialize};

/// `{p}/agent/{j}/shared`, schema `formation/shared/v1`, 72 bytes:
/// header, robot u32, tick u64, seq u64, r_bar 2×f64, dr_bar 2×f64, s_bar 2×f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SharedData {
    /// Sender j.
    pub robot: usize,
    /// Tick of the sensor sample the data was computed from.
    pub tick: u64,
    /// Sender's sequence number.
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
        w.u32(self.robot as u32);
        w.u64(self.tick);
        w.u64(self.seq);
        write_data(w, &self.data);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        Ok(Self { robot: r.robot("robot")?, tick: r.u64(), seq: r.u64(), data: read_data(r)? })
    }
}

/// `{p}/agent/{i}/inbox`, schema `formation/forwarded/v1`, 100 bytes: header, to u32, from u32,
/// tick u64, seq u64 (the sender's), relay_seq u64, topology_version u64, weight f64 (a_ij),
/// then the 6 f64 of [`SharedData`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Forwarded {
    /// Receiver i.
    pub to: usize,
    /// Sender j.
    pub from: usize,
    /// Sender's tick.
    pub tick: u64,
    /// Sender's sequence number.
    pub seq: u64,
    /// Relay's own sequence number for the link j -> i.
    pub relay_seq: u64,
    /// Version of the topology the relay forwarded under.
    pub topology_version: u64,
    /// a_ij under that topology.
    pub weight: f64,
    /// The shared data.
    pub data: NeighbourData,
}

impl WireMessage for Forwarded {
    const KIND: u8 = 4;
    const SIZE: usize = 100;
    const SCHEMA: &'static str = "formation/forwarded/v1";
    fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.to as u32);
        w.u32(self.from as u32);
        w.u64(self.tick);
        w.u64(self.seq);
        w.u64(self.relay_seq);
        w.u64(self.topology_version);
        w.f64(self.weight);
        write_data(w, &self.data);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        let to = r.robot("to")?;
        let from = r.robot("from")?;
        if to == from {
            return Err(DecodeError::Range { field: "from", reason: "a robot is not its own neighbour".into() });
        }
        let (tick, seq, relay_seq, topology_version) = (r.u64(), r.u64(), r.u64(), r.u64());
        let weight = r.f64("weight")?;
        if weight == 0.0 {
            return Err(DecodeError::Range { field: "weight", reason: "zero weight".into() });
        }
        Ok(Self { to, from, tick, seq, relay_seq, topology_version, weight, data: read_data(r)? })
    }
}

/// One in-neighbour j of robot i with a_ij.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InEdge {
    /// Sender j (1-based).
    pub from: usize,
    /// a_ij.
    pub weight: f64,
}

/// `{p}/agent/{i}/topology` and `{p}/chaos/topology/{i}` (JSON): robot i's in-neighbours under
/// the relay's current topology, from sim time `since_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InNeighbours {
    /// Receiver i.
    pub robot: usize,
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
        if !(1..=n).contains(&self.robot) {
            return bad("robot", format!("{} is not in 1..={n}", self.robot));
        }
        if !self.since_s.is_finite() {
            return Err(DecodeError::NonFinite("since_s"));
        }
        let mut prev = 0;
        for e in &self.edges {
            if !(1..=n).contains(&e.from) || e.from == self.robot {
                return bad("edges.from", format!("{} is not another robot in 1..={n}", e.from));
            }
            if e.from <= prev {
                return bad("edges.from", "edges must be sorted by `from` and unique".into());
            }
            if !e.weight.is_finite() || e.weight == 0.0 {
                return bad("edges.weight", format!("{} must be finite and non-zero", e.weight));
            }
            prev = e.from;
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
            robot: 3,
            tick: 42,
            seq: 43,
            t: 0.042,
            q: Vector2::new(0.1, 0.2),
            dq: Vector2::new(-1.0, 2.0),
        };
        assert_eq!(SensorSample::decode(&s.encode()).unwrap(), s);
        let t = TorqueCommand { robot: 8, tick: 7, seq: 9, tau: Vector2::new(1.5, -2.5), theta_hat_norm: 33.0, b: 1.0 };
        assert_eq!(TorqueCommand::decode(&t.encode()).unwrap(), t);
        let d = SharedData { robot: 2, tick: 5, seq: 6, data: data() };
        assert_eq!(SharedData::decode(&d.encode()).unwrap(), d);
        let f = Forwarded {
            to: 1,
            from: 2,
            tick: 5,
            seq: 6,
            relay_seq: 1,
            topology_version: 2,
            weight: -1.0,
            data: data(),
        };
        assert_eq!(Forwarded::decode(&f.encode()).unwrap(), f);
        assert_eq!(s.encode().len(), SensorSample::SIZE);
    }

    #[test]
    fn malformed_payloads_are_refused() {
        let d = SharedData { robot: 2, tick: 5, seq: 6, data: data() };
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
                &SensorSample { robot: 1, tick: 0, seq: 0, t: 0.0, q: Vector2::zeros(), dq: Vector2::zeros() }.encode()
            )
            .is_err()
        );
        let f =
            Forwarded { to: 1, from: 1, tick: 0, seq: 0, relay_seq: 0, topology_version: 0, weight: 1.0, data: data() };
        assert!(Forwarded::decode(&f.encode()).is_err());
    }

    #[test]
    fn in_neighbour_tables_are_validated() {
        let ok = InNeighbours {
            robot: 2,
            version: 1,
            since_s: 0.0,
            seq: 0,
            edges: vec![InEdge { from: 1, weight: 1.0 }, InEdge { from: 3, weight: -1.0 }],
        };
        assert!(ok.validate(3).is_ok());
        let mut bad = ok.clone();
        bad.edges.reverse();
        assert!(bad.validate(3).is_err());
        let mut bad = ok.clone();
        bad.edges[0].from = 2;
        assert!(bad.validate(3).is_err());
        let mut bad = ok.clone();
        bad.edges[1].weight = f64::INFINITY;
        assert!(bad.validate(3).is_err());
        assert!(ok.validate(2).is_err());
    }
}
