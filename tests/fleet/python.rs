//! The unmodified Python `eclipse-zenoh` client (installed by .ci/run) queries
//! `fleet/agent/*/state` while the fleet runs and gets one well-formed reply per agent.

use fleet_tests::{Fleet, root, wait_until};
use std::time::Duration;

#[test]
fn python_zenoh_client_reads_every_agent_state() {
    let f = Fleet::start("python", "scenarios/paper/h4-g2-b2.toml", &["--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
    let o = fleet_tests::python()
        .arg(root().join("tests/python/query_states.py"))
        .args(["--connect", &f.endpoint, "--prefix", &f.prefix, "--robots", "8", "--timeout", "30"])
        .output()
        .expect("python3 (with `pip install eclipse-zenoh`, see .ci/run)");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "python client: {}{}", out, String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(summary["agents"], serde_json::json!([1, 2, 3, 4, 5, 6, 7, 8]));
    println!("python client: {out}");
}
