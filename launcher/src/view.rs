//! Payloads for people and for scripts: the fleet's binary messages decoded, JSON as is,
//! anything else as hex.
//!
//! A binary message is recognised by its header (`[0xF0, 1, kind, 0]`), not by its key or its
//! Zenoh encoding, exactly as the zenoh-cli decoder in `tools/zenoh-cli-formation` does, so
//! `fleet sub --json` and `zenoh subscribe --decoder formation` print the same objects.

use formation_core::messages::agent_to_agent::{Bundle, MAX_BUNDLE_ENTRIES, SharedData};
use formation_core::messages::agent_to_sim::TorqueCommand;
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
    /// `formation/shared/v1`.
    Shared(SharedData),
    /// `formation/bundle/v1`.
    Bundle(Bundle),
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
            SharedData::KIND => SharedData::decode(payload).map(Decoded::Shared),
            Bundle::KIND => Bundle::decode(payload, MAX_BUNDLE_ENTRIES).map(Decoded::Bundle),
            k => Err(codec::DecodeError::Header([0xF0, 1, k, 0], k)),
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

/// The payload as a JSON value: binary messages as objects with their `schema` and fields
/// (README "Looking inside"), JSON as is, text as a string, anything else as
/// `{"bytes": n, "hex": "..."}`.
pub fn to_json(payload: &[u8]) -> Value {
    match decode(payload) {
        Decoded::Sensor(m) => json!({
            "schema": SensorSample::SCHEMA, "robot": m.robot, "tick": m.tick, "seq": m.seq, "t": m.t,
            "q": v(&m.q), "dq": v(&m.dq),
        }),
        Decoded::Torque(m) => json!({
            "schema": TorqueCommand::SCHEMA, "robot": m.robot, "tick": m.tick, "seq": m.seq,
            "tau": v(&m.tau), "theta_hat_norm": m.theta_hat_norm, "b": m.b,
        }),
        Decoded::Shared(m) => json!({
            "schema": SharedData::SCHEMA, "robot": m.robot, "tick": m.tick, "seq": m.seq,
            "r_bar": v(&m.data.r_bar), "dr_bar": v(&m.data.dr_bar), "s_bar": v(&m.data.s_bar),
        }),
        Decoded::Bundle(m) => json!({
            "schema": Bundle::SCHEMA, "to": m.to, "tick": m.tick, "seq": m.seq,
            "topology_version": m.topology_version,
            "edges": m.edges.iter().map(|e| json!({"from": e.from, "weight": e.weight})).collect::<Vec<_>>(),
            "items": m.items.iter().map(|it| json!({
                "from": it.from, "tick": it.tick, "seq": it.seq,
                "r_bar": v(&it.data.r_bar), "dr_bar": v(&it.data.dr_bar), "s_bar": v(&it.data.s_bar),
            })).collect::<Vec<_>>(),
        }),
        Decoded::Malformed(reason) => json!({ "malformed": reason, "bytes": payload.len(), "hex": hex(payload) }),
        Decoded::Json(j) => j,
        Decoded::Text(s) => Value::String(s),
        Decoded::Bytes => json!({ "bytes": payload.len(), "hex": hex(payload) }),
    }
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
        Decoded::Malformed(reason) => format!("<malformed: {reason}> {}", hex(payload)),
        Decoded::Json(j) => j.to_string(),
        Decoded::Text(s) => s,
        Decoded::Bytes => format!("<{} bytes> {}", payload.len(), hex(payload)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_core::RobotId;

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
