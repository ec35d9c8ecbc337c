//! Batches: the hot-path messages of one agent host's robots for one event in one Zenoh
//! sample (docs/hosts.md "Batched ticks"). Four schemas, one layout:
//!
//! | schema | kind | key | entries |
//! |---|---|---|---|
//! | `formation/sensor-batch/v1` | 7 | `{p}/host/{set}/sensor` | [`crate::messages::sim_to_agent::SensorSample`] |
//! | `formation/torque-batch/v1` | 8 | `{p}/host/{set}/torque` | [`crate::messages::agent_to_sim::TorqueCommand`] or [`crate::messages::agent_to_sim::BrakeCommand`] |
//! | `formation/bundle-batch/v1` | 9 | `{p}/host/{set}/inbox` | [`crate::messages::agent_to_agent::Bundle`] |
//! | `formation/shared-batch/v1` | 10 | `{p}/host/{set}/shared` | [`crate::messages::agent_to_agent::SharedData`] |
//!
//! Little-endian: header `[f0, 01, kind, 00]`, entry count u32 (1..=[`MAX_BATCH_ENTRIES`]),
//! then per entry its length u32 and the entry: a whole message of its own schema, header
//! included, exactly as it would travel alone on its robot's key. So a batch is decoded by the
//! same decoders as a single message (nothing about a robot is written twice), and every
//! entry must be of a robot of `{set}`, the host's robots in the form of [`crate::Ids`].
//! A batch with one bad entry is refused whole, like any malformed message.

use super::codec::{DecodeError, HEADER, MAGIC, VERSION, WireMessage};

/// Most entries a batch may hold (a host's robots; bounds what a forged count can claim).
pub const MAX_BATCH_ENTRIES: usize = 4096;

/// One of the three batch schemas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchKind {
    /// Kind byte of the header.
    pub kind: u8,
    /// Zenoh encoding schema.
    pub schema: &'static str,
}

/// The simulator's samples of one host's robots for one tick.
pub const SENSOR_BATCH: BatchKind = BatchKind { kind: 7, schema: "formation/sensor-batch/v1" };
/// A host's torques (and brakes) computed in one event, back to the plant.
pub const TORQUE_BATCH: BatchKind = BatchKind { kind: 8, schema: "formation/torque-batch/v1" };
/// The relay's bundles for one host's robots from one routing step.
pub const BUNDLE_BATCH: BatchKind = BatchKind { kind: 9, schema: "formation/bundle-batch/v1" };

/// A host's shared data computed in one event, to the relay.
pub const SHARED_BATCH: BatchKind = BatchKind { kind: 10, schema: "formation/shared-batch/v1" };

/// The four batch kinds.
pub const BATCH_KINDS: [BatchKind; 4] = [SENSOR_BATCH, TORQUE_BATCH, BUNDLE_BATCH, SHARED_BATCH];

/// Fixed part: header and count.
const FIXED: usize = HEADER + 4;

/// Builds a batch in a buffer that is reused from one batch to the next (no allocation once
/// it has held the largest batch; [`Self::finish`] hands out a copy of the bytes for Zenoh).
#[derive(Debug, Clone)]
pub struct BatchWriter {
    kind: BatchKind,
    buf: Vec<u8>,
    count: u32,
}

impl BatchWriter {
    /// An empty batch of `kind`.
    pub fn new(kind: BatchKind) -> Self {
        let mut w = Self { kind, buf: Vec::with_capacity(256), count: 0 };
        w.clear();
        w
    }

    /// Empties the batch.
    pub fn clear(&mut self) {
        self.buf.clear();
        self.buf.extend_from_slice(&[MAGIC, VERSION, self.kind.kind, 0, 0, 0, 0, 0]);
        self.count = 0;
    }

    /// Entries so far.
    pub fn len(&self) -> usize {
        self.count as usize
    }

    /// True when there is no entry.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Appends an entry of `len` bytes written by `fill`.
    pub fn push_with(&mut self, len: usize, fill: impl FnOnce(&mut [u8])) {
        self.buf.extend_from_slice(&(len as u32).to_le_bytes());
        let at = self.buf.len();
        self.buf.resize(at + len, 0);
        fill(&mut self.buf[at..]);
        self.count += 1;
        self.buf[HEADER..FIXED].copy_from_slice(&self.count.to_le_bytes());
    }

    /// Appends a fixed-size message.
    pub fn push<M: WireMessage>(&mut self, m: &M) {
        self.push_with(M::SIZE, |b| {
            m.encode_into(b);
        });
    }

    /// The encoded batch.
    pub fn bytes(&self) -> &[u8] {
        &self.buf
    }

    /// The encoded batch as a buffer to publish, and the writer emptied for the next one.
    pub fn finish(&mut self) -> Vec<u8> {
        let out = self.buf.clone();
        self.clear();
        out
    }
}

/// The entries of a batch whose structure was checked (count, every length, nothing after
/// the last entry); each entry still has to be decoded by its own schema.
#[derive(Debug, Clone, Copy)]
pub struct Entries<'a> {
    rest: &'a [u8],
    left: usize,
}

impl<'a> Iterator for Entries<'a> {
    type Item = &'a [u8];
    fn next(&mut self) -> Option<&'a [u8]> {
        if self.left == 0 {
            return None;
        }
        let (len, rest) = self.rest.split_at(4);
        let len = u32::from_le_bytes([len[0], len[1], len[2], len[3]]) as usize;
        let (entry, rest) = rest.split_at(len);
        self.rest = rest;
        self.left -= 1;
        Some(entry)
    }
}

/// Checks the structure of a batch of `kind` and returns its entries.
pub fn entries(bytes: &[u8], kind: BatchKind) -> Result<Entries<'_>, DecodeError> {
    let short = |expected| DecodeError::Length { got: bytes.len(), expected, schema: kind.schema };
    if bytes.len() < FIXED {
        return Err(short(FIXED));
    }
    let head = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if head != [MAGIC, VERSION, kind.kind, 0] {
        return Err(DecodeError::Header(head, kind.kind));
    }
    let count = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]) as usize;
    if count == 0 || count > MAX_BATCH_ENTRIES {
        return Err(DecodeError::Range {
            field: "count",
            reason: format!("{count} entries: a batch holds 1..={MAX_BATCH_ENTRIES}"),
        });
    }
    let mut at = FIXED;
    for _ in 0..count {
        if bytes.len() < at + 4 {
            return Err(short(at + 4));
        }
        let len = u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]) as usize;
        at += 4;
        if bytes.len() - at < len {
            return Err(short(at + len));
        }
        at += len;
    }
    if at != bytes.len() {
        return Err(short(at));
    }
    Ok(Entries { rest: &bytes[FIXED..], left: count })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RobotId;
    use crate::messages::agent_to_sim::{BrakeCommand, Command, TorqueCommand};
    use crate::messages::sim_to_agent::SensorSample;
    use nalgebra::Vector2;

    fn sample(i: usize) -> SensorSample {
        SensorSample {
            robot: RobotId::of(i),
            tick: 7,
            seq: 7,
            t: 0.007,
            q: Vector2::new(i as f64, -1.0),
            dq: Vector2::new(0.5, 0.25),
        }
    }

    #[test]
    fn a_batch_holds_whole_messages_that_decode_as_they_would_alone() {
        let mut w = BatchWriter::new(SENSOR_BATCH);
        for i in [3, 1, 2] {
            w.push(&sample(i));
        }
        assert_eq!(w.len(), 3);
        let bytes = w.finish();
        assert!(w.is_empty(), "finish empties the writer");
        assert_eq!(bytes.len(), 8 + 3 * (4 + SensorSample::SIZE));
        let got: Vec<SensorSample> =
            entries(&bytes, SENSOR_BATCH).unwrap().map(|e| SensorSample::decode(e).unwrap()).collect();
        assert_eq!(got, vec![sample(3), sample(1), sample(2)]);
        // Each entry is byte for byte the message as it travels alone.
        assert_eq!(entries(&bytes, SENSOR_BATCH).unwrap().next().unwrap(), &sample(3).encode()[..]);
    }

    #[test]
    fn torques_and_brakes_share_a_batch_in_order() {
        let t = TorqueCommand {
            robot: RobotId::of(2),
            tick: 9,
            seq: 9,
            tau: Vector2::new(1.0, 2.0),
            theta_hat_norm: 3.0,
            b: 0.0,
        };
        let b = BrakeCommand { robot: RobotId::of(1), tick: 8, seq: 10, age_s: 0.2 };
        let mut w = BatchWriter::new(TORQUE_BATCH);
        w.push(&t);
        w.push(&b);
        let bytes = w.finish();
        let got: Vec<Command> = entries(&bytes, TORQUE_BATCH).unwrap().map(|e| Command::decode(e).unwrap()).collect();
        assert_eq!(got, vec![Command::Torque(t), Command::Brake(b)]);
    }

    #[test]
    fn malformed_batches_are_refused() {
        let mut w = BatchWriter::new(SENSOR_BATCH);
        w.push(&sample(1));
        w.push(&sample(2));
        let good = w.finish();
        assert!(entries(&good, SENSOR_BATCH).is_ok());
        assert!(matches!(entries(&good, TORQUE_BATCH), Err(DecodeError::Header(..))), "another kind");
        assert!(matches!(entries(&good[..good.len() - 1], SENSOR_BATCH), Err(DecodeError::Length { .. })));
        let mut longer = good.clone();
        longer.push(0);
        assert!(matches!(entries(&longer, SENSOR_BATCH), Err(DecodeError::Length { .. })), "trailing bytes");
        for count in [0u32, 3, MAX_BATCH_ENTRIES as u32 + 1, u32::MAX] {
            let mut c = good.clone();
            c[4..8].copy_from_slice(&count.to_le_bytes());
            assert!(entries(&c, SENSOR_BATCH).is_err(), "count {count}");
        }
        let mut huge = good.clone();
        huge[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(entries(&huge, SENSOR_BATCH), Err(DecodeError::Length { .. })), "an entry past the end");
        assert!(entries(&[], SENSOR_BATCH).is_err() && entries(&good[..7], SENSOR_BATCH).is_err());
        let mut empty = BatchWriter::new(SENSOR_BATCH);
        assert!(entries(&empty.finish(), SENSOR_BATCH).is_err(), "an empty batch says nothing");
    }
}
