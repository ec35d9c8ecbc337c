//! Malformed traffic on every key the fleet uses, sent by the unmodified Python client while a
//! lockstep fleet runs: nothing crashes, nothing reaches a robot, the drops are counted, and the
//! run is still the in-process run.

use fleet_tests::{Fleet, fleet_sim_metrics, root, wait_until};
use std::time::Duration;

#[test]
fn malformed_traffic_on_every_key_is_dropped_and_counted() {
    let scenario = "scenarios/test/switching.toml";
    let mut f = Fleet::start("malformed", scenario, &["--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.05));
    let o = fleet_tests::python()
        .arg(root().join("tests/python/garbage.py"))
        .args(["--connect", &f.endpoint, "--prefix", &f.prefix, "--robots", "8", "--rounds", "5"])
        .args(["--run-id", &f.run_id()]) // past the run-id filter, into the decoders
        .output()
        .expect("python3 with eclipse-zenoh");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("garbage sent: {}", String::from_utf8_lossy(&o.stdout).trim());
    let st = f.wait(Duration::from_secs(240));
    assert!(st.success(), "the fleet did not survive malformed traffic: {}", f.stderr());
    let m = f.metrics();
    // Every agent's counters at the end of the run (the simulator reads them into metrics.json).
    let agents = m["agents"].as_array().expect("every agent's state in metrics.json");
    assert_eq!(agents.len(), 8, "{agents:?}");
    let dropped: u64 = agents.iter().map(|a| a["counters"]["dropped_malformed"].as_u64().unwrap()).sum();
    assert!(dropped > 0, "agents dropped nothing: {agents:?}");
    assert!(m["fleet"]["dropped_torques"].as_u64().unwrap() > 0, "the simulator counted no malformed torque");
    assert_eq!(m["fleet"]["deadline_misses"], 0);

    // And the run is still exactly the in-process one: nothing malformed reached a robot.
    let (_, inproc) = fleet_sim_metrics("malformed-inprocess", &[scenario, "--neighbour-data", "previous-tick"]);
    let worst = fleet_tests::trajectory_difference(&f.out.join("trajectory.csv"), &inproc.join("trajectory.csv"));
    assert_eq!(worst, 0.0, "malformed traffic changed the run by {worst:e}");
}

/// The same with agent hosts, whose samples, torques and bundles travel in batches: malformed
/// batches on every host key, and well-formed ones of a robot the host does not have, are
/// refused whole and counted; the run is still the in-process run.
#[test]
fn malformed_and_alien_batches_on_every_host_key_are_refused() {
    let scenario = "scenarios/test/switching.toml";
    let mut f = Fleet::start("malformed-hosts", scenario, &["--agents-per-process", "3", "--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.05));
    let o = fleet_tests::python()
        .arg(root().join("tests/python/garbage.py"))
        .args(["--connect", &f.endpoint, "--prefix", &f.prefix, "--robots", "8", "--rounds", "5"])
        .args(["--host", "1-3", "--host", "4-6", "--host", "7-8", "--run-id", &f.run_id()])
        .output()
        .expect("python3 with eclipse-zenoh");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("garbage sent: {}", String::from_utf8_lossy(&o.stdout).trim());
    let st = f.wait(Duration::from_secs(240));
    assert!(st.success(), "the fleet did not survive malformed batches: {}", f.stderr());
    let m = f.metrics();
    // A host counts what it refused on its first robot: robot 1 also counts its host's
    // sensor and bundle batches (5 rounds of 2 × 7 bad batches and more), robot 2 only its own keys.
    let dropped = |i: u64| {
        let a = m["agents"].as_array().unwrap().iter().find(|a| a["id"] == i).expect("robot in metrics");
        a["counters"]["dropped_malformed"].as_u64().unwrap()
    };
    assert!(dropped(1) >= dropped(2) + 70, "robot 1 {} vs robot 2 {}", dropped(1), dropped(2));
    let b = &m["fleet"]["batches"];
    assert_eq!(b["hosts"], 3, "{b}");
    let ticks = m["ticks"].as_u64().unwrap();
    assert_eq!(b["sensor_batches_sent"].as_u64(), Some(3 * (ticks + 1)), "one sensor batch a host a tick: {b}");
    assert_eq!(b["commands_in_torque_batches"].as_u64(), Some(8 * (ticks + 1)), "every torque came batched: {b}");
    assert!(m["fleet"]["dropped_torques"].as_u64().unwrap() >= 5 * 3 * 7, "{}", m["fleet"]);
    assert_eq!(m["fleet"]["deadline_misses"], 0);
    assert!(f.equals_in_process("malformed-hosts", scenario, "3"), "malformed batches changed the run");
}

/// Forged but well-formed messages (tests/python/forged.py) on every key, first without the
/// run's id and with another run's (stray: dropped before decoding), then with it (refused by
/// the plausibility checks). Every check needs its reply: forged.py fails when the run does not
/// answer on sim/state, the stray counts are read while the run goes on (20 s of sim time,
/// ~13 s of wall time on 2 cores against ~4 s of forging and reading), and the final counts
/// come from metrics.json, which the simulator fills from every process at the end.
#[test]
fn forged_but_well_formed_messages_are_refused_counted_and_change_nothing() {
    let scenario = "scenarios/paper/h4-g2-b2.toml";
    let horizon = "20";
    let ticks = "20000";
    let mut f = Fleet::start("forged", scenario, &["--horizon", horizon, "--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let forge = |run_id: Option<&str>| {
        let mut cmd = fleet_tests::python();
        cmd.arg(root().join("tests/python/forged.py")).args([
            "--connect",
            &f.endpoint,
            "--prefix",
            &f.prefix,
            "--ticks",
            ticks,
            "--rounds",
            "5",
        ]);
        if let Some(id) = run_id {
            cmd.args(["--run-id", id]);
        }
        let o = cmd.output().expect("python3 with eclipse-zenoh");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        println!("forged messages sent (run id {run_id:?}): {}", String::from_utf8_lossy(&o.stdout).trim());
    };
    // First without the run's id (a client of no run, as the unmodified tools put) and with
    // another run's: every message is stray, dropped before it is decoded, and counted where
    // it landed.
    forge(None);
    forge(Some("another-run"));
    let t_read = f.sim_time().expect("the run answers after the stray forgeries");
    let stray_agents = f.get("agent/*/state");
    let stray_tender = f.get("tender/state");
    let stray_chaos = f.get("chaos/state");
    println!("stray counts read at sim time {t_read} s of {horizon}");
    let agent = |states: &[serde_json::Value], i: u64| {
        states.iter().find(|a| a["id"] == i).cloned().unwrap_or_else(|| panic!("agent {i} did not answer: {states:?}"))
    };
    let a3 = agent(&stray_agents, 3);
    assert!(a3["counters"]["stray"].as_u64().unwrap() >= 10, "{a3}");
    assert_eq!(a3["counters"]["implausible_sensor"], 0, "a stray sample reached the decoder: {a3}");
    let a4 = agent(&stray_agents, 4);
    assert!(a4["counters"]["stray"].as_u64().unwrap() >= 40, "{a4}");
    assert_eq!(a4["counters"]["implausible_bundles"], 0, "{a4}");
    let t = stray_tender.first().expect("the tender-service answers");
    assert!(t["stray"].as_u64().unwrap() >= 10, "{t}");
    assert_eq!(t["refused_progress"], 0, "{t}");
    let c = stray_chaos.first().expect("the proxy answers");
    assert!(c["stray"].as_u64().unwrap() >= 10, "{c}");

    // Then with it (an attacker who read OUT/run_id): the plausibility checks refuse them.
    forge(Some(&f.run_id()));
    let st = f.wait(Duration::from_secs(240));
    assert!(st.success(), "the fleet did not survive forged traffic: {}", f.stderr());
    let m = f.metrics();
    assert_eq!(m["fleet"]["deadline_misses"], 0, "a forged sample stalled the lockstep run");
    assert_eq!(m["fleet"]["run_id"].as_str(), Some(f.run_id().as_str()));
    assert!(m["fleet"]["stray_total"].as_u64().unwrap() >= 60, "{}", m["fleet"]);

    // Each attack was refused where it landed, and counted (metrics.json: every process's
    // state at the end of the run).
    let agents = m["agents"].as_array().expect("every agent's state in metrics.json").clone();
    assert_eq!(agents.len(), 8, "{agents:?}");
    let a3 = agent(&agents, 3);
    assert!(a3["counters"]["implausible_sensor"].as_u64().unwrap() >= 1, "{a3}");
    let a4 = agent(&agents, 4);
    assert!(a4["counters"]["implausible_bundles"].as_u64().unwrap() >= 1, "{a4}");
    let t = &m["tender"];
    assert!(t["refused_progress"].as_u64().unwrap() >= 1, "{t}");
    assert!(t["t_s"].as_f64().unwrap() <= 20.0, "the tender-service's clock was moved: {t}");
    assert!(
        m["chaos"]["dropped_malformed"].as_u64().unwrap_or(0) >= 1,
        "the proxy took shared data past the horizon: {}",
        m["chaos"]
    );
    // The forged brakes came while the run went on: a lockstep plant ignores (and counts) them.
    let brakes = &m["fleet"]["agent_brakes"];
    assert!(brakes["ignored_in_lockstep"].as_u64().unwrap() >= 1, "{brakes}");
    assert!(brakes["commands"].as_array().unwrap().iter().all(|c| c == 0), "a forged brake was taken: {brakes}");
    assert!(
        agents.iter().all(|a| a["topology_version"] == 1),
        "every agent ends on the scenario's topology (a forged one was installed): {agents:?}"
    );

    // Nothing reached a robot: the run is exactly the in-process one.
    assert!(f.equals_in_process("forged", scenario, horizon), "forged traffic changed the run");
}
