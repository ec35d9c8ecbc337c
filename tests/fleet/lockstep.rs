//! The lockstep fleet is the in-process simulator with the previous-tick pattern, exactly (a difference of 0) on
//! every state of every tick, through tender switches and a topology switch that changes Φ.

use fleet_tests::{Fleet, fleet_sim_metrics, processes_with, read_csv};
use std::time::Duration;

#[test]
fn lockstep_fleet_equals_the_in_process_previous_tick_run() {
    let scenario = "scenarios/test/switching.toml";
    let mut f = Fleet::start("lockstep", scenario, &["--record-every", "0.001", "--no-figures"]);
    let st = f.wait(Duration::from_secs(240));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    assert!(processes_with(&format!("--prefix {}", f.prefix)).is_empty(), "children left after fleet up ended");

    let args = [scenario, "--neighbour-data", "previous-tick", "--record-every", "0.001"];
    let (_, inproc) = fleet_sim_metrics("lockstep-inprocess", &args);

    let (ha, a) = read_csv(&f.out.join("trajectory.csv"));
    let (hb, b) = read_csv(&inproc.join("trajectory.csv"));
    assert_eq!(ha, hb);
    assert_eq!(a.len(), 3001, "one row per tick plus the final state");
    assert_eq!(a.len(), b.len());
    let worst = fleet_tests::rows_difference(&a, &b);
    println!("lockstep vs in-process: max |difference| over {} ticks x {} columns = {worst:e}", a.len(), ha.len());
    assert_eq!(worst, 0.0, "lockstep fleet differs from the in-process run by {worst:e}: it must be bit-identical");
    let m = f.metrics();
    assert_eq!(m["fleet"]["deadline_misses"], 0);
    assert_eq!(m["fleet"]["mode"], "lockstep");
    // The outputs say the information pattern the run used (issue 31: they said the file's
    // `same-tick`), and report.md has the fleet's section.
    assert_eq!(m["neighbour_data"], "previous-tick", "the lockstep fleet's information pattern");
    let report = std::fs::read_to_string(f.out.join("report.md")).unwrap();
    assert!(report.contains("neighbour data `previous-tick`"), "{report}");
    assert!(
        report.contains("## Fleet") && report.contains(&format!("`{}`", m["fleet"]["run_id"].as_str().unwrap())),
        "{report}"
    );
    assert!(report.contains("| deadline misses (ticks with a torque missing) | 0 |"), "{report}");
    // The run really moved and switched: robots 1-3 tracked, then 4-8.
    assert!(m["formation_error_final"].as_f64().unwrap() > 0.0);
}

/// Agent hosts (`--agents-per-process 3`: processes of robots 1-3, 4-6 and 7-8, one Zenoh
/// session each) give the same run, bit for bit; every robot still answers on its own keys
/// and holds its own liveliness token.
#[test]
fn agent_hosts_equal_the_in_process_run() {
    let scenario = "scenarios/test/switching.toml";
    let f = Fleet::start("hosts", scenario, &["--agents-per-process", "3", "--horizon", "6", "--no-figures"]);
    fleet_tests::wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let hosts: Vec<String> = processes_with(&format!("--prefix {}", f.prefix))
        .into_iter()
        .filter(|(_, c)| c.split(' ').next().is_some_and(|e| e.ends_with("/agent")))
        .filter_map(|(_, c)| c.split("--id ").nth(1).and_then(|r| r.split(' ').next()).map(str::to_string))
        .collect();
    let mut sorted = hosts.clone();
    sorted.sort();
    assert_eq!(sorted, ["1-3", "4-6", "7-8"], "three agent processes: {hosts:?}");
    let states = f.get("agent/*/state");
    let mut ids: Vec<u64> = states.iter().filter_map(|s| s["id"].as_u64()).collect();
    ids.sort_unstable();
    assert_eq!(ids, (1..=8).collect::<Vec<u64>>(), "every robot answers on its own key");
    let o = f.cli(&["keys", "--json"]);
    let text = String::from_utf8_lossy(&o.stdout);
    for i in 1..=8 {
        assert!(text.contains(&format!("{}/alive/agent/{i}", f.prefix)), "robot {i}'s token: {text}");
    }
    let mut f = f;
    assert!(f.wait(Duration::from_secs(240)).success(), "{}", f.stderr());
    // Each host's samples, torques and bundles travelled in batches (a bundle batch the hosts
    // did not take would have stalled every tick for a minute).
    let m = f.metrics();
    let (b, ticks) = (&m["fleet"]["batches"], m["ticks"].as_u64().unwrap());
    assert_eq!(b["sensor_batches_sent"].as_u64(), Some(3 * (ticks + 1)), "{b}");
    assert_eq!(b["commands_in_torque_batches"].as_u64(), Some(8 * (ticks + 1)), "{b}");
    assert!(b["torque_batches_taken"].as_u64().unwrap() < 4 * (ticks + 1), "about one torque batch a host a tick: {b}");
    assert!(f.equals_in_process("hosts", scenario, "6"), "agent hosts changed the run");
}

/// `--sim-hosts-router`: the simulator is the Zenoh router (no `fleet router` process; the
/// samples and torques go straight between it and the agent hosts), and the run is the
/// in-process run bit for bit; a client of the simulator's router still reads every robot.
#[test]
fn a_fleet_whose_simulator_hosts_the_router_equals_the_in_process_run() {
    let scenario = "scenarios/test/switching.toml";
    let extra = ["--sim-hosts-router", "--agents-per-process", "4", "--horizon", "2", "--no-figures"];
    let f = Fleet::start("simrouter", scenario, &extra);
    fleet_tests::wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let children = processes_with(&format!("--prefix {}", f.prefix));
    let sim: Vec<_> =
        children.iter().filter(|(_, c)| c.split(' ').next().is_some_and(|e| e.ends_with("/simulator"))).collect();
    assert_eq!(sim.len(), 1, "{children:?}");
    assert!(
        sim[0].1.contains(&format!("--listen {}", f.endpoint)) && sim[0].1.contains("--session-mode router"),
        "the simulator listens as the router: {}",
        sim[0].1
    );
    let routers = processes_with(&format!("router --listen {}", f.endpoint));
    assert!(routers.is_empty(), "no separate router: {routers:?}");
    let states = f.get("agent/*/state");
    let mut ids: Vec<u64> = states.iter().filter_map(|s| s["id"].as_u64()).collect();
    ids.sort_unstable();
    assert_eq!(ids, (1..=8).collect::<Vec<u64>>(), "every robot answers through the simulator's router");
    let mut f = f;
    assert!(f.wait(Duration::from_secs(240)).success(), "{}", f.stderr());
    assert!(processes_with(&format!("--prefix {}", f.prefix)).is_empty(), "children left after fleet up ended");
    assert_eq!(f.metrics()["fleet"]["batches"]["hosts"], 2);
    assert!(f.equals_in_process("simrouter", scenario, "2"), "the simulator as the router changed the run");
}

/// A 256-robot fleet (`fleet generate`: ring plus chords, circle formation) in eight agent
/// hosts of 32 robots: 12 processes carry 1024 messages a tick, and the run is the in-process
/// run bit for bit; each of the 256 robots answers its own state query.
#[test]
fn a_256_robot_fleet_of_agent_hosts_equals_the_in_process_run() {
    let dir = fleet_tests::out_dir("big-scenario");
    let scenario = dir.join("generated-256.toml");
    let o = std::process::Command::new(fleet_tests::bin_dir().join("fleet"))
        .args(["generate", "--robots", "256", "--horizon", "0.1", "--out"])
        .arg(&scenario)
        .output()
        .unwrap();
    assert!(o.status.success(), "fleet generate: {}", String::from_utf8_lossy(&o.stderr));
    let s = scenario.to_str().unwrap();
    let f = Fleet::start("big", s, &["--agents-per-process", "32", "--record-every", "0.001", "--no-figures"]);
    fleet_tests::wait_until(Duration::from_secs(120), "the fleet to run", || f.sim_time().filter(|&t| t > 0.01));
    let states = f.get("agent/*/state");
    let mut ids: Vec<u64> = states.iter().filter_map(|s| s["id"].as_u64()).collect();
    ids.sort_unstable();
    assert_eq!(ids, (1..=256).collect::<Vec<u64>>(), "every robot answers on its own key");
    let agents = processes_with(&format!("--prefix {}", f.prefix))
        .into_iter()
        .filter(|(_, c)| c.split(' ').next().is_some_and(|e| e.ends_with("/agent")))
        .count();
    assert_eq!(agents, 8, "eight agent hosts");
    let mut f = f;
    assert!(f.wait(Duration::from_secs(300)).success(), "{}", f.stderr());
    let m = f.metrics();
    assert_eq!(m["ticks"], 100);
    println!("256 robots, 8 hosts: {} ticks in {:.1} s", m["ticks"], m["wall_time_s"].as_f64().unwrap());
    let args = [s, "--neighbour-data", "previous-tick", "--record-every", "0.001"];
    let (_, inproc) = fleet_sim_metrics("big-inprocess", &args);
    assert!(
        fleet_tests::same_trajectory(&f.out.join("trajectory.csv"), &inproc.join("trajectory.csv")),
        "the 256-robot fleet differs from the in-process run"
    );
}
