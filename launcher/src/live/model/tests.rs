//! Unit tests of `model`.

use super::*;
use formation_core::ids::RobotId;
use nalgebra::Vector2;

fn sensor(robot: usize, t: f64, q: [f64; 2]) -> Vec<u8> {
    SensorSample {
        robot: RobotId::new(robot).unwrap(),
        tick: (t * 1000.0) as u64,
        seq: 0,
        t,
        q: Vector2::new(q[0], q[1]),
        dq: Vector2::zeros(),
    }
    .encode()
}

#[test]
fn sensors_progress_and_the_tender_schedule_make_the_frame() {
    let now = Instant::now();
    let mut m = Model::new("fleet", "live fleet".into());
    m.on_sample("fleet/agent/2/sensor", &sensor(2, 0.5, [0.1, -0.2]), now);
    m.on_sample("fleet/agent/1/sensor", &sensor(1, 0.5, [0.3, 0.4]), now);
    let progress = br#"{"tick":500,"t_s":0.5,"horizon_s":30.0,"done":false,"seq":3,"formation_error":0.25}"#;
    m.on_sample("fleet/sim/progress", progress, now);
    let tender = serde_json::json!({
        "version": 1, "seq": 1, "t_s": 0.4, "horizon_s": 30.0, "robots": 2,
        "tracking": {"signal": {"kind": "paper-eq44"}, "tenders": [
            {"from_s": 0.0, "until_s": 1.0, "robots": [2], "b": 1.0},
            {"from_s": 1.0, "until_s": 30.0, "robots": [1], "b": 1.0}]},
        "b": [0.0, 1.0], "j": [0.0, 3.0]
    });
    m.on_sample("fleet/tender/schedule", tender.to_string().as_bytes(), now);
    let f = m.frame(now);
    assert_eq!(f.robots, 2);
    assert_eq!(f.arms[0].q, Some([0.3, 0.4]));
    assert_eq!(f.arms[1].q, Some([0.1, -0.2]));
    assert_eq!(f.error, Some([0.5, 0.25]));
    assert_eq!(f.horizon, Some(30.0));
    assert_eq!(f.tracking, vec![2], "robot 2 tracks in [0, 1)");
    assert!(f.problems.is_empty(), "{:?}", f.problems);
    // The schedule, not the b of the message's own time, says who tracks at 1.5 s.
    m.on_sample("fleet/agent/1/sensor", &sensor(1, 1.5, [0.3, 0.4]), now);
    assert_eq!(m.frame(now).tracking, vec![1]);
    let h = m.history();
    assert_eq!(h.trails[0].len(), 2);
    assert_eq!(h.error, vec![[0.5, 0.25]]);
}

#[test]
fn bad_samples_are_problems_and_change_nothing() {
    let now = Instant::now();
    let mut m = Model::new("fleet", "live fleet".into());
    m.on_sample("fleet/agent/1/sensor", &sensor(1, 0.5, [0.3, 0.4]), now);
    let before = serde_json::to_value(m.frame(now)).unwrap();
    m.on_sample("fleet/agent/1/sensor", b"garbage", now);
    m.on_sample("fleet/agent/1/sensor", &sensor(2, 0.6, [9.0, 9.0]), now);
    m.on_sample("fleet/agent/3000/sensor", &sensor(3000, 0.6, [9.0, 9.0]), now);
    m.on_sample("fleet/sim/progress", b"{\"tick\": \"x\"}", now);
    m.on_sample("fleet/sim/state", b"[]", now);
    m.on_sample("fleet/chaos/state", b"\xff\xfe", now);
    m.on_sample("fleet/tender/schedule", b"null", now);
    m.on_sample("other/agent/1/sensor", &sensor(1, 0.7, [9.0, 9.0]), now);
    let after = serde_json::to_value(m.frame(now)).unwrap();
    assert_eq!(after["arms"], before["arms"]);
    assert_eq!(after["robots"], 1, "no arm for robot 3000");
    let p = &after["problems"];
    assert_eq!(p["agent/*/sensor"]["count"], 3, "{p}");
    assert!(p["agent/*/sensor"]["last"].as_str().unwrap().contains("3000"), "{p}");
    for k in ["sim/progress", "sim/state", "chaos/state", "tender/schedule"] {
        assert_eq!(p[k]["count"], 1, "{k}: {p}");
    }
    let forged = br#"{"tick":1,"t_s":0.6,"horizon_s":30.0,"done":false,"seq":4,"formation_error":-1.0}"#;
    m.on_sample("fleet/sim/progress", forged, now);
    assert_eq!(m.frame(now).error, None, "a negative error is refused");
}

#[test]
fn a_hosts_sensor_batch_moves_its_arms_and_an_alien_one_nothing() {
    let now = Instant::now();
    let mut m = Model::new("fleet", "live fleet".into());
    let batch = |robots: &[usize]| {
        let mut w = batch::BatchWriter::new(batch::SENSOR_BATCH);
        for &i in robots {
            w.push_with(SensorSample::SIZE, |b| b.copy_from_slice(&sensor(i, 0.5, [0.1 * i as f64, 0.0])));
        }
        w.finish()
    };
    m.on_sample("fleet/host/1-2/sensor", &batch(&[1, 2]), now);
    let f = serde_json::to_value(m.frame(now)).unwrap();
    assert_eq!(f["robots"], 2, "{f}");
    m.on_sample("fleet/host/1-2/sensor", &batch(&[1, 3]), now);
    m.on_sample("fleet/host/1-2/sensor", b"garbage", now);
    let after = serde_json::to_value(m.frame(now)).unwrap();
    assert_eq!(after["arms"], f["arms"], "a batch with a robot of another host changes nothing");
    assert_eq!(after["problems"]["host/*/sensor"]["count"], 2, "{after}");
}

#[test]
fn a_trail_stays_bounded_and_spans_the_whole_run() {
    let mut t = Trail::new(0.01);
    for k in 0..100_000 {
        t.push(k as f64 * 0.001, k);
    }
    assert!(t.points.len() <= MAX_POINTS, "{}", t.points.len());
    assert_eq!(t.points[0].1, 0, "the start is kept");
    assert!(t.points.last().unwrap().0 > 99.0, "the end is there");
    t.push(0.0, 1);
    assert_eq!(t.points.len(), 1, "time going back starts a new trail");
}

#[test]
fn stale_and_missing_data_show_as_such() {
    let t0 = Instant::now();
    let mut m = Model::new("fleet", "live fleet".into());
    let state = serde_json::json!({
        "scenario": "x", "t": 0.0, "tick": 0, "ticks": 10, "mode": "realtime", "rate": 1.0,
        "robots": 3, "deadline_misses": 0, "missing_torques": 0, "dropped_torques": 0,
        "done": false, "braked": [2], "lost": [3]
    });
    m.on_sample("fleet/sim/state", state.to_string().as_bytes(), t0);
    m.on_sample("fleet/agent/1/sensor", &sensor(1, 0.5, [0.3, 0.4]), t0);
    let f = m.frame(t0 + std::time::Duration::from_secs(3));
    assert_eq!(f.robots, 3);
    assert!(f.arms[0].stale && f.arms[0].q.is_some(), "3 s old");
    assert!(f.arms[1].q.is_none() && f.arms[1].stale && f.arms[1].braked);
    assert!(f.arms[2].lost);
    assert_eq!(f.graph_source, None, "no proxy state yet");
}
