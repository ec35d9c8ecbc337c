//! The scenarios on motors that exist (`scenarios/limited/`): each paper scenario with every
//! joint's torque limited to 200 N·m and the law's integrators frozen at the limit. Each must
//! reach the formation (error below 1e-3 rad at its horizon) without any joint's torque past
//! its limit, in process with the neighbour data as the file says and as a fleet runs it
//! (previous tick), and as a lockstep fleet.

use fleet_tests::{Fleet, fleet_sim_metrics, root, same_trajectory};
use std::time::Duration;

/// The largest |τ| of any joint of any robot in a metrics.json, and the scenario's limit.
fn peak_and_limit(m: &serde_json::Value) -> (f64, f64) {
    let peak = m["max_abs_torque"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|t| t.as_f64().unwrap_or(f64::INFINITY)))
        .fold(0.0, f64::max);
    let limit = m["inputs"]["torque_limit"]
        .as_array()
        .map_or(f64::INFINITY, |l| l.iter().map(|x| x.as_f64().unwrap()).fold(f64::INFINITY, f64::min));
    (peak, limit)
}

fn limited_files() -> Vec<String> {
    let mut files: Vec<String> = std::fs::read_dir(root().join("scenarios/limited"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| p.strip_prefix(root()).unwrap().display().to_string())
        .collect();
    files.sort();
    files
}

#[test]
fn every_limited_scenario_converges_within_its_torque_limit_in_process() {
    let files = limited_files();
    assert_eq!(files.len(), 10, "one per paper scenario: {files:?}");
    let runs: Vec<(String, &str)> =
        files.iter().flat_map(|f| [(f.clone(), "same-tick"), (f.clone(), "previous-tick")]).collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failures = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|sc| {
        for _ in 0..2 {
            sc.spawn(|| {
                while let Some((file, data)) = runs.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed)) {
                    let name = format!("limited-{}-{data}", file.rsplit('/').next().unwrap().trim_end_matches(".toml"));
                    let (m, _) = fleet_sim_metrics(&name, &[file, "--neighbour-data", data]);
                    let fe = m["formation_error_final"].as_f64().unwrap_or(f64::NAN);
                    let (peak, limit) = peak_and_limit(&m);
                    println!("{file} ({data}): error at T {fe:e}, peak |τ| {peak} N·m of {limit}, {}", m["outcome"]);
                    if !(fe < 1e-3 && peak <= limit && limit <= 200.0 && m["outcome"] == "ok") {
                        failures
                            .lock()
                            .unwrap()
                            .push(format!("{file} ({data}): {fe:e}, peak {peak}, {}", m["outcome"]));
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap();
    assert!(failures.is_empty(), "limited scenarios that do not converge within 200 N·m: {failures:?}");
}

/// The tender-tracking case (the one whose gains differ from the paper's) as a lockstep fleet
/// of one agent host routed by the simulator: it converges within its limit and equals `fleet
/// sim --neighbour-data previous-tick` bit for bit.
#[test]
fn a_limited_scenario_as_a_lockstep_fleet_converges_within_its_limit_and_equals_the_in_process_run() {
    let scenario = "scenarios/limited/h4-g2-b1.toml";
    let mut f =
        Fleet::start("limited-fleet", scenario, &["--agents-per-process", "8", "--sim-hosts-router", "--no-figures"]);
    let st = f.wait(Duration::from_secs(600));
    assert!(st.success(), "fleet up {scenario} failed: {}", f.stderr());
    let m = f.metrics();
    let fe = m["formation_error_final"].as_f64().unwrap_or(f64::NAN);
    let (peak, limit) = peak_and_limit(&m);
    println!(
        "{scenario} as a lockstep fleet: error at T {fe:e}, peak |τ| {peak} of {limit} N·m, wall {} s",
        m["wall_time_s"]
    );
    assert!(fe < 1e-3, "the fleet did not converge: {fe:e}");
    assert!(peak <= limit && limit == 200.0, "peak |τ| {peak} past the limit {limit}");
    let (_, inproc) = fleet_sim_metrics("limited-fleet-inprocess", &[scenario, "--neighbour-data", "previous-tick"]);
    assert!(same_trajectory(&f.out.join("trajectory.csv"), &inproc.join("trajectory.csv")));
}
