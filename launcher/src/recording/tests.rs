//! Unit tests of `recording`.

use super::*;
use formation_core::RobotId;
use formation_core::messages::agent_to_sim::TorqueCommand;
use nalgebra::Vector2;

fn entry(key: &str, payload: Vec<u8>) -> Entry {
    Entry { key: key.into(), payload, put: true, log_ns: now_ns(), publish_ns: None, liveliness: false }
}

/// Every kind of payload goes in and comes back as it came, with its schema; a file cut
/// short is read up to its last complete chunk and says so.
#[test]
fn a_recording_gives_back_what_it_was_given_even_cut_short() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let header = Header {
        fleet: BTreeMap::from([("prefix".into(), "p".into())]),
        attachments: vec![("scenario.toml".into(), "application/toml".into(), b"name = 'x'".to_vec())],
    };
    let rec = Recorder::create(&path, header).unwrap();
    let sink = rec.sink();
    let torque = |k: u64| {
        TorqueCommand {
            robot: RobotId::of(2),
            tick: k,
            seq: k,
            tau: Vector2::new(0.1, -0.2),
            theta_hat_norm: 1.5,
            b: 0.0,
        }
        .encode()
    };
    let sent = [
        entry("p/agent/2/torque", torque(7)),
        entry("p/sim/progress", br#"{"tick": 3, "t_s": 0.1}"#.to_vec()),
        entry("p/agent/2/torque", vec![0xF0, 1, 2, 0, 1]),
        entry("p/x", b"hello".to_vec()),
        Entry { liveliness: true, ..entry("p/alive/agent/2", Vec::new()) },
        entry("p/host/1-2/torque", {
            let mut w =
                formation_core::messages::batch::BatchWriter::new(formation_core::messages::batch::TORQUE_BATCH);
            w.push_with(TorqueCommand::SIZE, |b| b.copy_from_slice(&torque(7)));
            w.push_with(TorqueCommand::SIZE, |b| b.copy_from_slice(&torque(8)));
            w.finish()
        }),
    ];
    for e in &sent {
        sink.send(e.clone());
    }
    drop(sink);
    let s = rec.finish().unwrap();
    assert_eq!((s.messages, s.dropped, s.channels), (6, 0, 6), "{s:?}");
    assert_eq!(s.per_topic["p/agent/2/torque"], 2);
    let r = Recording::read(&path).unwrap();
    assert_eq!(r.truncated, None);
    assert_eq!(r.fleet("prefix"), Some("p"));
    assert_eq!(r.attachments["scenario.toml"], b"name = 'x'");
    assert_eq!(r.metadata["recorder"]["messages"], "6");
    let m = &r.messages;
    assert_eq!((m[0].schema.as_str(), m[0].sequence), ("formation/torque/v1", 7));
    assert_eq!(m[0].json().unwrap()["tau"], json!([0.1, -0.2]));
    assert_eq!((m[1].sequence, m[1].schema.as_str()), (3, "p/sim/progress"));
    assert_eq!(m[2].schema, RAW_SCHEMA);
    assert!(m[2].json().unwrap()["malformed"].is_string());
    for (got, want) in m.iter().zip(&sent).take(4) {
        assert_eq!(got.payload().as_ref(), Some(&want.payload), "{}", got.topic);
    }
    assert_eq!((m[4].schema.as_str(), m[4].payload()), (ALIVE_SCHEMA, None));
    // An agent host's batch: its own schema, the tick of its first entry, its entries as
    // objects, and its bytes back.
    assert_eq!((m[5].schema.as_str(), m[5].sequence), ("formation/torque-batch/v1", 7));
    assert_eq!(m[5].json().unwrap()["entries"][1]["tick"], 8);
    assert_eq!(m[5].payload().as_ref(), Some(&sent[5].payload));

    // Cut short: the first half of a file of many chunks.
    let big = dir.path().join("big.mcap");
    let rec = Recorder::create(&big, Header::default()).unwrap();
    let sink = rec.sink();
    for k in 0..40_000 {
        sink.send(entry("p/agent/2/torque", torque(k)));
    }
    drop(sink);
    assert_eq!(rec.finish().unwrap().messages, 40_000);
    let bytes = std::fs::read(&big).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let r = Recording::read(&cut).unwrap();
    assert!(r.truncated.is_some(), "a file cut in half must say so");
    let n = r.messages.len();
    assert!(n > 1000 && n < 40_000, "{n} messages of the first half");
    assert!(r.messages.iter().enumerate().all(|(k, m)| m.sequence as usize == k), "in order, none lost before the cut");

    // Not a recording at all (issue 31: random bytes read as "no scenario.toml attachment").
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, (0..5000u32).map(|k| (k.wrapping_mul(2_654_435_761) >> 24) as u8).collect::<Vec<_>>())
        .unwrap();
    let e = Recording::read(&junk).unwrap_err().to_string();
    assert!(e.contains("junk.mcap") && e.contains("not an MCAP file"), "{e}");
}

#[test]
fn inferred_schemas_follow_the_types() {
    let s = infer_schema(&json!({"a": 1, "b": [0.5], "c": {"d": "x"}, "e": true}));
    assert_eq!(s["properties"]["a"]["type"], "integer");
    assert_eq!(s["properties"]["b"]["items"]["type"], "number");
    assert_eq!(s["properties"]["c"]["properties"]["d"]["type"], "string");
    assert_eq!(s["properties"]["e"]["type"], "boolean");
}
