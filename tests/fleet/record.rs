//! The flight recorder: `fleet up --record` keeps every message of a lockstep run (read back by
//! the third-party `mcap` Python package), and `fleet report` rebuilds the run's outputs from
//! it; `fleet record` against a running fleet, killed with SIGKILL, leaves a file readable up
//! to its last chunk; `fleet replay` publishes it again (counted by `fleet sub`) and refuses
//! the prefix of a running fleet.

use fleet_tests::{Fleet, Reaped, bin_dir, free_port, out_dir, root, same_trajectory, wait_until};
use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::Duration;

const BASE: &str = "scenarios/chaos/base.toml";

fn fleet(args: &[&str]) -> std::process::Output {
    Command::new(bin_dir().join("fleet")).args(args).output().unwrap()
}

fn read_json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn read_mcap(path: &std::path::Path) -> serde_json::Value {
    let o = fleet_tests::python()
        .arg(root().join("tests/python/read_mcap.py"))
        .arg(path)
        .output()
        .expect("python3 (with `pip install mcap`, see .ci/run)");
    assert!(o.status.success(), "read_mcap.py: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Messages per topic and schema, from read_mcap.py's channel list.
fn counts(r: &serde_json::Value) -> BTreeMap<(String, String), u64> {
    let mut m = BTreeMap::new();
    for c in r["channels"].as_array().unwrap() {
        let k = (c["topic"].as_str().unwrap().to_string(), c["schema"].as_str().unwrap_or_default().to_string());
        *m.entry(k).or_default() += c["messages"].as_u64().unwrap();
    }
    m
}

/// A recorded fleet of batched agent hosts (`--agents-per-process 4`): the recording holds
/// each host's batches, and `fleet report` rebuilds the run from them exactly.
#[test]
fn a_recorded_run_of_batched_hosts_reports_exactly() {
    let rec = out_dir("record-hosts").join("run.mcap");
    let args = ["--horizon", "1", "--agents-per-process", "4", "--no-figures", "--record", rec.to_str().unwrap()];
    let mut f = Fleet::start("record-hosts-up", BASE, &args);
    assert!(f.wait(Duration::from_secs(120)).success(), "{}", f.stderr());
    let ticks = f.metrics()["ticks"].as_u64().unwrap() + 1;
    let c = counts(&read_mcap(&rec));
    let p = &f.prefix;
    for host in ["1-4", "5-8"] {
        let n = |what: &str, schema: &str| c.get(&(format!("{p}/host/{host}/{what}"), schema.to_string())).copied();
        let sensor = n("sensor", "formation/sensor-batch/v1");
        assert_eq!(sensor, Some(ticks), "host {host}: one sensor batch a tick (re-sends go on each robot's key)");
        // At least one a tick; an answer to a re-request repeats the tick's batch.
        let shared = n("shared", "formation/shared-batch/v1").unwrap_or(0);
        assert!(shared >= ticks, "host {host}: {shared} shared-data batches for {ticks} ticks");
        // One bundle batch a routing step: the relay's first step releases the bundles of
        // ticks 0 and 1 together (measured: 499 batches of 4 bundles and one of 8).
        let inbox = n("inbox", "formation/bundle-batch/v1").unwrap_or(0);
        assert!((ticks - 1..=ticks).contains(&inbox), "host {host}: {inbox} bundle batches for {ticks} ticks");
    }
    let rebuilt = out_dir("record-hosts-report");
    let o = fleet(&["report", rec.to_str().unwrap(), "--no-figures", "--out", rebuilt.to_str().unwrap()]);
    assert!(o.status.success(), "fleet report: {}", String::from_utf8_lossy(&o.stderr));
    assert!(same_trajectory(&f.out.join("trajectory.csv"), &rebuilt.join("trajectory.csv")));
    let rep = read_json(&rebuilt.join("metrics.json"));
    assert_eq!(rep["rebuilt_from"]["states_checked"], 8 * ticks, "{}", rep["rebuilt_from"]);
    assert_eq!(rep["rebuilt_from"]["states_differing"], 0);
}

#[test]
fn a_recorded_run_holds_every_message_and_replays() {
    // 1. A lockstep run recorded by `fleet up --record`: 2 s at 500 Hz, 8 robots.
    let rec = out_dir("record-run").join("run.mcap");
    let mut f = Fleet::start("record-up", BASE, &["--horizon", "2", "--no-figures", "--record", rec.to_str().unwrap()]);
    assert!(f.wait(Duration::from_secs(120)).success(), "{}", f.stderr());
    // Ticks 0..=T: the sample of the final state is sent, and answered, too.
    let ticks = f.metrics()["ticks"].as_u64().unwrap() + 1;
    let r = read_mcap(&rec);
    assert!(r["truncated"].is_null(), "{}", r["truncated"]);
    let c = counts(&r);
    let p = &f.prefix;
    for i in 1..=8 {
        for (what, schema) in [
            ("sensor", "formation/sensor/v1"),
            ("torque", "formation/torque/v1"),
            ("shared", "formation/shared/v1"),
            ("inbox", "formation/bundle/v1"),
        ] {
            let n = c.get(&(format!("{p}/agent/{i}/{what}"), schema.to_string())).copied().unwrap_or(0);
            assert_eq!(n, ticks, "robot {i} {what}: {n} messages recorded, the run had {ticks} ticks (0..=T)");
        }
        let t = &r["ticks"][format!("{p}/agent/{i}/torque")];
        assert_eq!((t["distinct"].as_u64(), t["min"].as_u64()), (Some(ticks), Some(0)), "each tick once: {t}");
    }
    let enc: Vec<_> = r["channels"].as_array().unwrap().iter().map(|c| c["encoding"].as_str().unwrap()).collect();
    assert!(enc.iter().all(|&e| e == "json"), "{enc:?}");
    assert!(r["channels"].as_array().unwrap().iter().all(|c| c["schema_encoding"] == "jsonschema"));
    assert!(c.keys().any(|(t, _)| t == &format!("{p}/sim/progress")), "the progress (formation error) is recorded");
    assert!(c.keys().any(|(t, s)| t == &format!("{p}/alive/agent/3") && s == "formation/liveliness/v1"));
    assert_eq!(r["torque"]["robot"].as_u64().map(|x| x > 0), Some(true), "{}", r["torque"]);
    assert_eq!(r["torque"]["tau"].as_array().map(Vec::len), Some(2), "{}", r["torque"]);
    assert_eq!(r["sensor"]["q"].as_array().map(Vec::len), Some(2), "{}", r["sensor"]);
    assert_eq!(r["metadata"]["fleet"]["prefix"], p.as_str());
    assert_eq!(r["metadata"]["fleet"]["mode"], "lockstep");
    assert_eq!(r["metadata"]["recorder"]["dropped"], "0");
    let att = r["attachments"].as_array().unwrap();
    assert!(att.contains(&"scenario.toml".into()) && att.contains(&"chaos_plan.json".into()), "{att:?}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(f.out.join("recording.json")).unwrap()).unwrap();
    println!(
        "fleet up --record: {ticks} ticks, {} messages, {} bytes ({} of payload)",
        summary["messages"], summary["file_bytes"], summary["payload_bytes"]
    );

    // `fleet report` from the recording alone: the run's trajectory.csv, and every metric but
    // the wall time; a torque changed in the file (by the Python `mcap` writer) is caught.
    let rebuilt = out_dir("record-report");
    let o = fleet(&["report", rec.to_str().unwrap(), "--no-figures", "--out", rebuilt.to_str().unwrap()]);
    assert!(o.status.success(), "fleet report: {}", String::from_utf8_lossy(&o.stderr));
    assert!(same_trajectory(&f.out.join("trajectory.csv"), &rebuilt.join("trajectory.csv")));
    let (run, rep) = (f.metrics(), read_json(&rebuilt.join("metrics.json")));
    let rep_keys = rep.as_object().unwrap();
    let differ: Vec<_> = rep_keys
        .keys()
        .filter(|k| !["wall_time_s", "rebuilt_from"].contains(&k.as_str()) && run[k] != rep[k])
        .collect();
    assert!(differ.is_empty(), "metrics the report got wrong: {differ:?}");
    assert!(rep_keys.len() > 10, "{rep}");
    assert_eq!(rep["rebuilt_from"]["states_checked"], 8 * ticks);
    assert_eq!(rep["rebuilt_from"]["states_differing"], 0);
    let tampered = rebuilt.join("tampered.mcap");
    let o = fleet_tests::python()
        .arg(root().join("tests/python/tamper_mcap.py"))
        .args([rec.as_os_str(), tampered.as_os_str()])
        .args(["3", "100", "1.0"])
        .output()
        .unwrap();
    assert!(o.status.success(), "tamper_mcap.py: {}", String::from_utf8_lossy(&o.stderr));
    let o =
        fleet(&["report", tampered.to_str().unwrap(), "--no-figures", "--out", rebuilt.join("t").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("robot 3 at tick 101"), "{err}");
    // A recording whose torques stop before the horizon is no success (issue 31: exit 0 with
    // outcome `aborted`): the rebuilt outputs are kept, the command fails saying where it ends.
    let short = rebuilt.join("short.mcap");
    let o = fleet_tests::python()
        .arg(root().join("tests/python/tamper_mcap.py"))
        .args([rec.as_os_str(), short.as_os_str()])
        .args(["3", "100", "drop-from"])
        .output()
        .unwrap();
    assert!(o.status.success(), "tamper_mcap.py: {}", String::from_utf8_lossy(&o.stderr));
    let o = fleet(&["report", short.to_str().unwrap(), "--no-figures", "--out", rebuilt.join("s").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("does not cover the whole run") && err.contains("robot 3 for tick 100"), "{err}");
    assert_eq!(read_json(&rebuilt.join("s/metrics.json"))["outcome"], "aborted");

    // `fleet view --play` shows what the recording holds: every sensor sample, the last
    // formation error, the scenario's graph and tender schedule.
    let addr = format!("127.0.0.1:{}", free_port());
    let _view = Reaped::spawn(Command::new(bin_dir().join("fleet")).args([
        "view",
        "--play",
        rec.to_str().unwrap(),
        "--rate",
        "0",
        "--listen",
        &addr,
    ]));
    let frame = wait_until(Duration::from_secs(60), "the played recording's last frame", || {
        fleet_tests::http_get(&addr, "/frame")
            .and_then(|b| serde_json::from_str::<serde_json::Value>(&b).ok())
            .filter(|v| v["done"] == true && v["received"]["sensor"] == 8 * ticks)
    });
    assert_eq!(frame["robots"], 8, "{frame}");
    assert_eq!(frame["t"], 2.0, "{frame}");
    assert!(frame["error"][1].as_f64().is_some_and(|e| e > 0.0), "{frame}");
    assert!(frame["graph_source"].as_str().unwrap().contains("scenario"), "{frame}");
    assert!(!frame["edges"].as_array().unwrap().is_empty(), "{frame}");
    assert!(frame["problems"].as_object().unwrap().is_empty(), "{frame}");
    let history: serde_json::Value = serde_json::from_str(&fleet_tests::http_get(&addr, "/history").unwrap()).unwrap();
    assert_eq!(history["trails"].as_array().unwrap().len(), 8);

    // 2. `fleet record` against a running fleet, killed with SIGKILL.
    let g = Fleet::start("record-live", BASE, &["--horizon", "6", "--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || g.sim_time().filter(|&t| t > 0.2));
    let live = out_dir("record-live-file").join("live.mcap");
    let recorder = Reaped::spawn(Command::new(bin_dir().join("fleet")).args([
        "record",
        "--out",
        live.to_str().unwrap(),
        "--connect",
        &g.endpoint,
        "--prefix",
        &g.prefix,
    ]));
    // Killed once 1.5 s of sim time (6000 sensor samples) went by since it started: its
    // chunks close every wall second, so most of that is in complete chunks, however slow
    // the machine is.
    let (t0, started) = (g.sim_time().unwrap(), std::time::Instant::now());
    wait_until(Duration::from_secs(60), "1.5 s of sim time and 2.5 s of wall time recorded", || {
        g.sim_time().filter(|&t| t > t0 + 1.5 && started.elapsed() > Duration::from_millis(2500))
    });
    drop(recorder); // SIGKILL
    let cut = read_mcap(&live);
    assert!(cut["truncated"].is_string(), "a killed recorder leaves no summary: {}", cut["truncated"]);
    let sensors: u64 = counts(&cut).iter().filter(|((_, s), _)| s == "formation/sensor/v1").map(|(_, &n)| n).sum();
    assert!(sensors > 800, "the complete chunks of 1.5 s of a 500 Hz fleet: {sensors} sensor samples");
    let o = fleet(&["report", live.to_str().unwrap(), "--out", out_dir("record-report-live").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no scenario.toml"), "{err}");

    // 3. Replay: refused onto the running fleet's prefix; under another prefix, `fleet sub` sees
    // what the killed recorder kept of the sensor samples.
    let o = Command::new(bin_dir().join("fleet"))
        .args(["replay", rec.to_str().unwrap(), "--rate", "0", "--prefix", &g.prefix, "--connect", &g.endpoint])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("a fleet is running"), "{err}");
    let router_ep = format!("tcp/127.0.0.1:{}", free_port());
    let router = Reaped::spawn(Command::new(bin_dir().join("fleet")).args(["router", "--listen", &router_ep]));
    let addr = router_ep.trim_start_matches("tcp/").to_string();
    wait_until(Duration::from_secs(30), "the router to listen", || std::net::TcpStream::connect(&addr).ok());
    let mut sub = Command::new(bin_dir().join("fleet"))
        .args(["sub", "replayed/agent/*/sensor", "--count", &sensors.to_string(), "--duration", "60"])
        .args(["--connect", &router_ep, "--prefix", "replayed"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // `fleet sub` says when its subscription is declared (bounded: it gives up after 60 s).
    let mut err = std::io::BufReader::new(sub.stderr.take().unwrap());
    let mut line = String::new();
    while !line.contains("subscribed") {
        line.clear();
        assert!(std::io::BufRead::read_line(&mut err, &mut line).unwrap() > 0, "fleet sub ended before subscribing");
    }
    std::thread::sleep(Duration::from_millis(300)); // the declaration reaches the router
    let o = Command::new(bin_dir().join("fleet"))
        .args(["replay", live.to_str().unwrap(), "--rate", "0", "--prefix", "replayed", "--json"])
        .args(["--connect", &router_ep])
        .output()
        .unwrap();
    let seen = sub.wait_with_output().unwrap();
    drop(router);
    assert!(o.status.success(), "replay: {}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rep["per_schema"]["formation/sensor/v1"], sensors, "{rep}");
    assert!(rep["truncated"].is_string());
    let lines = String::from_utf8_lossy(&seen.stdout).lines().filter(|l| l.contains("sensor robot=")).count();
    assert_eq!(lines as u64, sensors, "fleet sub saw every replayed sensor sample");
    let mut g = g;
    assert!(g.wait(Duration::from_secs(120)).success(), "{}", g.stderr());
}
