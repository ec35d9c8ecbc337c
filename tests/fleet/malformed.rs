//! Malformed traffic on every key the fleet uses, sent by the unmodified Python client while a
//! lockstep fleet runs: nothing crashes, nothing reaches a robot, the drops are counted, and the
//! run is still the in-process run.

use fleet_tests::{Fleet, bin_dir, out_dir, read_csv, root, wait_until};
use std::process::Command;
use std::time::Duration;

#[test]
fn malformed_traffic_on_every_key_is_dropped_and_counted() {
    let scenario = "scenarios/test/switching.toml";
    let mut f = Fleet::start("malformed", scenario, &["--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.05));
    let o = Command::new("python3")
        .arg(root().join("tests/python/garbage.py"))
        .args(["--connect", &f.endpoint, "--prefix", &f.prefix, "--robots", "8", "--rounds", "5"])
        .output()
        .expect("python3 with eclipse-zenoh");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("garbage sent: {}", String::from_utf8_lossy(&o.stdout).trim());
    // Counters while the fleet still runs (it may also have finished: then skip).
    let states = f.get("agent/*/state");
    let dropped: u64 = states.iter().map(|s| s["counters"]["dropped_malformed"].as_u64().unwrap_or(0)).sum();
    if !states.is_empty() {
        assert!(dropped > 0, "agents dropped nothing: {states:?}");
    }
    let st = f.wait(Duration::from_secs(240));
    assert!(st.success(), "the fleet did not survive malformed traffic: {}", f.stderr());
    let m = f.metrics();
    assert!(m["fleet"]["dropped_torques"].as_u64().unwrap() > 0, "the simulator counted no malformed torque");
    assert_eq!(m["fleet"]["deadline_misses"], 0);

    // And the run is still exactly the in-process one: nothing malformed reached a robot.
    let inproc = out_dir("malformed-inprocess");
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(root())
        .args(["sim", scenario, "--neighbour-data", "previous-tick", "--no-figures", "--out"])
        .arg(&inproc)
        .output()
        .unwrap();
    assert!(o.status.success());
    let (_, a) = read_csv(&f.out.join("trajectory.csv"));
    let (_, b) = read_csv(&inproc.join("trajectory.csv"));
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(&b)
        .flat_map(|(x, y)| x.iter().zip(y))
        .filter(|(x, y)| !(x.is_nan() && y.is_nan()))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-9, "malformed traffic changed the run by {worst:e}");
}
