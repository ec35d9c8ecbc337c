//! Payloads for people and for scripts: the fleet's binary messages decoded, JSON as is,
//! anything else as hex.
//!
//! A binary message is recognised by its header (`[0xF0, 1, kind, 0]`), not by its key or its
//! Zenoh encoding, exactly as the zenoh-cli decoder in `tools/zenoh-cli-formation` does, so
//! `fleet sub --json` and `zenoh subscribe --decoder formation` print the same objects.

use formation_core::RobotId;
use formation_core::control::NeighbourData;
use formation_core::messages::agent_to_agent::{Bundle, InEdge, Item, MAX_BUNDLE_ENTRIES, SharedData};
use formation_core::messages::agent_to_sim::{BrakeCommand, TorqueCommand};
use formation_core::messages::batch::{
    self, BATCH_KINDS, BatchKind, BatchWriter, SENSOR_BATCH, SHARED_BATCH, TORQUE_BATCH,
};
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::messages::{WireMessage, codec};
use nalgebra::Vector2;
use serde_json::{Value, json};

/// A payload, decoded.
pub enum Decoded {
    /// `formation/sensor/v1`.
    Sensor(SensorSample),
    /// `formation/torque/v1`.
    Torque(TorqueCommand),
    /// `formation/brake/v1`.
    Brake(BrakeCommand),
    /// `formation/shared/v1`.
    Shared(SharedData),
    /// `formation/bundle/v1`.
    Bundle(Bundle),
    /// An agent host's batch (`formation/*-batch/v1`), its entries decoded.
    Batch(BatchKind, Vec<Decoded>),
    /// A binary header of ours that did not decode (the reason).
    Malformed(String),
    /// JSON.
    Json(Value),
    /// Text that is not JSON.
    Text(String),
    /// Anything else.
    Bytes,
}

/// Decodes a payload.
pub fn decode(payload: &[u8]) -> Decoded {
    let head = payload.get(..4);
    if let Some(&[0xF0, 1, kind, 0]) = head {
        let r = match kind {
            SensorSample::KIND => SensorSample::decode(payload).map(Decoded::Sensor),
            TorqueCommand::KIND => TorqueCommand::decode(payload).map(Decoded::Torque),
            BrakeCommand::KIND => BrakeCommand::decode(payload).map(Decoded::Brake),
            SharedData::KIND => SharedData::decode(payload).map(Decoded::Shared),
            Bundle::KIND => Bundle::decode(payload, MAX_BUNDLE_ENTRIES).map(Decoded::Bundle),
            k => match BATCH_KINDS.into_iter().find(|b| b.kind == k) {
                Some(b) => decode_batch(b, payload),
                None => Err(codec::DecodeError::Header([0xF0, 1, k, 0], k)),
            },
        };
        return r.unwrap_or_else(|e| Decoded::Malformed(e.to_string()));
    }
    if let Ok(j) = serde_json::from_slice::<Value>(payload) {
        return Decoded::Json(j);
    }
    match std::str::from_utf8(payload) {
        Ok(s) if !s.chars().any(char::is_control) => Decoded::Text(s.to_string()),
        _ => Decoded::Bytes,
    }
}

/// The kinds each batch may hold.
fn holds(b: BatchKind) -> &'static [u8] {
    match b.kind {
        k if k == SENSOR_BATCH.kind => &[SensorSample::KIND],
        k if k == TORQUE_BATCH.kind => &[TorqueCommand::KIND, BrakeCommand::KIND],
        k if k == SHARED_BATCH.kind => &[SharedData::KIND],
        _ => &[Bundle::KIND],
    }
}

fn decode_batch(b: BatchKind, payload: &[u8]) -> Result<Decoded, codec::DecodeError> {
    let mut out = Vec::new();
    for e in batch::entries(payload, b)? {
        let kind = e.get(2).copied().unwrap_or(0);
        if !holds(b).contains(&kind) {
            return Err(codec::DecodeError::Range { field: "entries", reason: format!("kind {kind} in {}", b.schema) });
        }
        match decode(e) {
            Decoded::Malformed(why) => return Err(codec::DecodeError::Range { field: "entries", reason: why }),
            d => out.push(d),
        }
    }
    Ok(Decoded::Batch(b, out))
}

fn v(x: &Vector2<f64>) -> [f64; 2] {
    [x[0], x[1]]
}

fn hex(payload: &[u8]) -> String {
    let mut s: String = payload.iter().take(64).map(|b| format!("{b:02x}")).collect();
    if payload.len() > 64 {
        s.push('…');
    }
    s
}

/// The JSON shape of one binary message (docs/inspect.md): the one definition that
/// `fleet sub --json`, `fleet get --json` and the flight recorder's channels share.
#[derive(serde::Serialize)]
#[serde(untagged)]
pub enum Fields {
    /// `formation/sensor/v1`.
    Sensor { schema: &'static str, robot: RobotId, tick: u64, seq: u64, t: f64, q: [f64; 2], dq: [f64; 2] },
    /// `formation/torque/v1`.
    Torque { schema: &'static str, robot: RobotId, tick: u64, seq: u64, tau: [f64; 2], theta_hat_norm: f64, b: f64 },
    /// `formation/brake/v1`.
    Brake { schema: &'static str, robot: RobotId, tick: u64, seq: u64, age_s: f64 },
    /// `formation/shared/v1`.
    Shared {
        schema: &'static str,
        robot: RobotId,
        tick: u64,
        seq: u64,
        r_bar: [f64; 2],
        dr_bar: [f64; 2],
        s_bar: [f64; 2],
    },
    /// `formation/bundle/v1`.
    Bundle {
        schema: &'static str,
        to: RobotId,
        tick: u64,
        seq: u64,
        topology_version: u64,
        edges: Vec<EdgeFields>,
        items: Vec<ItemFields>,
    },
    /// `formation/{sensor,torque,bundle}-batch/v1`: an agent host's batch.
    Batch { schema: &'static str, entries: Vec<Fields> },
}

/// An in-edge of a bundle as JSON.
#[derive(serde::Serialize)]
pub struct EdgeFields {
    from: RobotId,
    weight: f64,
}

/// An item of a bundle as JSON.
#[derive(serde::Serialize)]
pub struct ItemFields {
    from: RobotId,
    tick: u64,
    seq: u64,
    r_bar: [f64; 2],
    dr_bar: [f64; 2],
    s_bar: [f64; 2],
}

impl Fields {
    /// The fields of a decoded binary message; None for anything else.
    pub fn of(d: &Decoded) -> Option<Self> {
        Some(match d {
            Decoded::Sensor(m) => Fields::Sensor {
                schema: SensorSample::SCHEMA,
                robot: m.robot,
                tick: m.tick,
                seq: m.seq,
                t: m.t,
                q: v(&m.q),
                dq: v(&m.dq),
            },
            Decoded::Torque(m) => Fields::Torque {
                schema: TorqueCommand::SCHEMA,
                robot: m.robot,
                tick: m.tick,
                seq: m.seq,
                tau: v(&m.tau),
                theta_hat_norm: m.theta_hat_norm,
                b: m.b,
            },
            Decoded::Brake(m) => {
                Fields::Brake { schema: BrakeCommand::SCHEMA, robot: m.robot, tick: m.tick, seq: m.seq, age_s: m.age_s }
            }
            Decoded::Shared(m) => Fields::Shared {
                schema: SharedData::SCHEMA,
                robot: m.robot,
                tick: m.tick,
                seq: m.seq,
                r_bar: v(&m.data.r_bar),
                dr_bar: v(&m.data.dr_bar),
                s_bar: v(&m.data.s_bar),
            },
            Decoded::Bundle(m) => Fields::Bundle {
                schema: Bundle::SCHEMA,
                to: m.to,
                tick: m.tick,
                seq: m.seq,
                topology_version: m.topology_version,
                edges: m.edges.iter().map(|e| EdgeFields { from: e.from, weight: e.weight }).collect(),
                items: m
                    .items
                    .iter()
                    .map(|it| ItemFields {
                        from: it.from,
                        tick: it.tick,
                        seq: it.seq,
                        r_bar: v(&it.data.r_bar),
                        dr_bar: v(&it.data.dr_bar),
                        s_bar: v(&it.data.s_bar),
                    })
                    .collect(),
            },
            Decoded::Batch(b, entries) => {
                Fields::Batch { schema: b.schema, entries: entries.iter().filter_map(Fields::of).collect() }
            }
            _ => return None,
        })
    }
}

/// The payload as a JSON value: binary messages as objects with their `schema` and fields
/// ([`Fields`]), JSON as is, text as a string, anything else as `{"bytes": n, "hex": "..."}`.
pub fn to_json(payload: &[u8]) -> Value {
    let d = decode(payload);
    if let Some(f) = Fields::of(&d) {
        return serde_json::to_value(f).unwrap_or(Value::Null);
    }
    match d {
        Decoded::Malformed(reason) => json!({ "malformed": reason, "bytes": payload.len(), "hex": hex(payload) }),
        Decoded::Json(j) => j,
        Decoded::Text(s) => Value::String(s),
        _ => json!({ "bytes": payload.len(), "hex": hex(payload) }),
    }
}

/// Every byte of `payload` in hex (the recorder keeps undecodable payloads this way).
pub fn full_hex(payload: &[u8]) -> String {
    payload.iter().map(|b| format!("{b:02x}")).collect()
}

/// The bytes of a hex string, None if it is not one.
pub fn from_hex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok()).collect()
}

/// The wire bytes of a binary message from the object [`to_json`] made of it (the inverse:
/// the encoding is canonical and JSON numbers round-trip exactly, so the bytes are the
/// original ones); None for any other value, or one missing a field.
pub fn from_json(j: &Value) -> Option<Vec<u8>> {
    let u = |v: &Value, f: &str| v.get(f)?.as_u64();
    let x = |v: &Value, f: &str| v.get(f)?.as_f64();
    let robot = |v: &Value, f: &str| RobotId::new(usize::try_from(u(v, f)?).ok()?);
    let v2 = |v: &Value, f: &str| {
        let a = v.get(f)?.as_array()?;
        match a.as_slice() {
            [a, b] => Some(Vector2::new(a.as_f64()?, b.as_f64()?)),
            _ => None,
        }
    };
    let data =
        |v: &Value| Some(NeighbourData { r_bar: v2(v, "r_bar")?, dr_bar: v2(v, "dr_bar")?, s_bar: v2(v, "s_bar")? });
    let schema = j.get("schema")?.as_str()?;
    if let Some(b) = BATCH_KINDS.into_iter().find(|b| b.schema == schema) {
        let mut w = BatchWriter::new(b);
        for e in j.get("entries")?.as_array()? {
            let bytes = from_json(e)?;
            w.push_with(bytes.len(), |buf| buf.copy_from_slice(&bytes));
        }
        return Some(w.finish());
    }
    let (tick, seq) = (u(j, "tick")?, u(j, "seq")?);
    Some(match schema {
        SensorSample::SCHEMA => {
            SensorSample { robot: robot(j, "robot")?, tick, seq, t: x(j, "t")?, q: v2(j, "q")?, dq: v2(j, "dq")? }
                .encode()
        }
        TorqueCommand::SCHEMA => TorqueCommand {
            robot: robot(j, "robot")?,
            tick,
            seq,
            tau: v2(j, "tau")?,
            theta_hat_norm: x(j, "theta_hat_norm")?,
            b: x(j, "b")?,
        }
        .encode(),
        BrakeCommand::SCHEMA => BrakeCommand { robot: robot(j, "robot")?, tick, seq, age_s: x(j, "age_s")? }.encode(),
        SharedData::SCHEMA => SharedData { robot: robot(j, "robot")?, tick, seq, data: data(j)? }.encode(),
        Bundle::SCHEMA => Bundle {
            to: robot(j, "to")?,
            tick,
            seq,
            topology_version: u(j, "topology_version")?,
            edges: j
                .get("edges")?
                .as_array()?
                .iter()
                .map(|e| Some(InEdge { from: robot(e, "from")?, weight: x(e, "weight")? }))
                .collect::<Option<_>>()?,
            items: j
                .get("items")?
                .as_array()?
                .iter()
                .map(|it| {
                    Some(Item { from: robot(it, "from")?, tick: u(it, "tick")?, seq: u(it, "seq")?, data: data(it)? })
                })
                .collect::<Option<_>>()?,
        }
        .encode(),
        _ => return None,
    })
}

/// The payload on one line for people.
pub fn render(payload: &[u8]) -> String {
    let f = |x: &Vector2<f64>| format!("[{}, {}]", x[0], x[1]);
    match decode(payload) {
        Decoded::Sensor(m) => {
            format!("sensor robot={} tick={} seq={} t={} q={} dq={}", m.robot, m.tick, m.seq, m.t, f(&m.q), f(&m.dq))
        }
        Decoded::Torque(m) => format!(
            "torque robot={} tick={} seq={} tau={} |theta_hat|={} b={}",
            m.robot,
            m.tick,
            m.seq,
            f(&m.tau),
            m.theta_hat_norm,
            m.b
        ),
        Decoded::Brake(m) => {
            format!("brake robot={} tick={} seq={} age_s={}", m.robot, m.tick, m.seq, m.age_s)
        }
        Decoded::Shared(m) => format!(
            "shared robot={} tick={} seq={} r_bar={} dr_bar={} s_bar={}",
            m.robot,
            m.tick,
            m.seq,
            f(&m.data.r_bar),
            f(&m.data.dr_bar),
            f(&m.data.s_bar)
        ),
        Decoded::Bundle(m) => {
            let items: Vec<String> = m.items.iter().map(|it| format!("{}@{}", it.from, it.tick)).collect();
            let edges: Vec<String> = m.edges.iter().map(|e| format!("{}:{}", e.from, e.weight)).collect();
            format!(
                "bundle to={} tick={} seq={} topology_version={} in=[{}] items=[{}]",
                m.to,
                m.tick,
                m.seq,
                m.topology_version,
                edges.join(" "),
                items.join(" ")
            )
        }
        Decoded::Batch(b, _) => {
            let entries: Vec<String> = batch::entries(payload, b).into_iter().flatten().map(render).collect();
            format!("{} entries={}: {}", b.schema, entries.len(), entries.join(" | "))
        }
        Decoded::Malformed(reason) => format!("<malformed: {reason}> {}", hex(payload)),
        Decoded::Json(j) => j.to_string(),
        Decoded::Text(s) => s,
        Decoded::Bytes => format!("<{} bytes> {}", payload.len(), hex(payload)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_messages_become_objects_with_their_schema_and_fields() {
        let m = SensorSample {
            robot: RobotId::of(3),
            tick: 7,
            seq: 7,
            t: 0.007,
            q: Vector2::new(0.1, -0.2),
            dq: Vector2::new(1.0, 2.0),
        };
        let j = to_json(&m.encode());
        assert_eq!(j["schema"], "formation/sensor/v1");
        assert_eq!(j["robot"], 3);
        assert_eq!(j["tick"], 7);
        assert_eq!(j["q"], json!([0.1, -0.2]));
        assert!(render(&m.encode()).starts_with("sensor robot=3 tick=7"));
    }

    /// What the recorder keeps of a binary message gives back its bytes, bit for bit (f64s
    /// chosen to need all 17 digits, a subnormal, and negative zero).
    #[test]
    fn the_bytes_of_every_binary_message_come_back_from_its_json() {
        let d = NeighbourData {
            r_bar: Vector2::new(0.1 + 0.2, -1.0 / 3.0),
            dr_bar: Vector2::new(f64::MIN_POSITIVE / 3.0, -0.0),
            s_bar: Vector2::new(1e300, 2.0_f64.sqrt()),
        };
        let (r3, r5) = (RobotId::of(3), RobotId::of(5));
        let msgs = [
            SensorSample { robot: r3, tick: 7, seq: 9, t: 0.007, q: d.r_bar, dq: d.dr_bar }.encode(),
            TorqueCommand { robot: r3, tick: 7, seq: 9, tau: d.s_bar, theta_hat_norm: 1.0 / 7.0, b: 0.0 }.encode(),
            BrakeCommand { robot: r3, tick: 7, seq: 10, age_s: 0.1 + 0.2 }.encode(),
            SharedData { robot: r5, tick: 7, seq: 9, data: d }.encode(),
            Bundle {
                to: r3,
                tick: 8,
                seq: 2,
                topology_version: 4,
                edges: vec![InEdge { from: r5, weight: -1.5 }],
                items: vec![Item { from: r5, tick: 7, seq: 9, data: d }],
            }
            .encode(),
        ];
        let mut w = BatchWriter::new(TORQUE_BATCH);
        w.push(&TorqueCommand { robot: r3, tick: 7, seq: 9, tau: d.s_bar, theta_hat_norm: 1.0 / 7.0, b: 0.0 });
        w.push(&BrakeCommand { robot: r5, tick: 7, seq: 10, age_s: 0.1 + 0.2 });
        let batched = w.finish();
        let j = to_json(&batched);
        assert_eq!(
            (j["schema"].as_str(), j["entries"][1]["age_s"].as_f64()),
            (Some(TORQUE_BATCH.schema), Some(0.1 + 0.2))
        );
        assert!(
            render(&batched).starts_with("formation/torque-batch/v1 entries=2: torque robot=3"),
            "{}",
            render(&batched)
        );
        let mut wrong = BatchWriter::new(SENSOR_BATCH);
        wrong.push(&SharedData { robot: r5, tick: 7, seq: 9, data: d });
        assert!(to_json(&wrong.finish())["malformed"].as_str().unwrap().contains("kind 3"), "shared data is no sample");
        let msgs = msgs.into_iter().chain([batched]);
        for bytes in msgs {
            let text = to_json(&bytes).to_string();
            let back: Value = serde_json::from_str(&text).unwrap();
            assert_eq!(from_json(&back).as_deref(), Some(&bytes[..]), "{text}");
        }
        assert_eq!(from_json(&json!({"schema": "formation/sensor/v1", "tick": 1})), None, "a field missing");
        assert_eq!(from_hex(&full_hex(&[0, 0xF0, 0x7f])), Some(vec![0, 0xF0, 0x7f]));
        assert_eq!(from_hex("0g"), None);
    }

    #[test]
    fn json_text_garbage_and_broken_headers_are_told_apart() {
        assert_eq!(to_json(br#"{"a": 1}"#), json!({"a": 1}));
        assert_eq!(to_json(b"hello"), json!("hello"));
        assert_eq!(to_json(&[0, 1, 2])["bytes"], 3);
        let broken = to_json(&[0xF0, 1, 1, 0, 9]);
        assert!(broken["malformed"].as_str().unwrap().contains("sensor"), "{broken}");
        assert!(to_json(&[0xF0, 1, 9, 0])["malformed"].is_string());
    }
}
