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
    let mut worst = 0.0f64;
    for (ra, rb) in a.iter().zip(&b) {
        for (x, y) in ra.iter().zip(rb) {
            if x.is_nan() && y.is_nan() {
                continue;
            }
            worst = worst.max((x - y).abs());
        }
    }
    println!("lockstep vs in-process: max |difference| over {} ticks x {} columns = {worst:e}", a.len(), ha.len());
    assert_eq!(worst, 0.0, "lockstep fleet differs from the in-process run by {worst:e}: it must be bit-identical");
    let m = f.metrics();
    assert_eq!(m["fleet"]["deadline_misses"], 0);
    assert_eq!(m["fleet"]["mode"], "lockstep");
    // The run really moved and switched: robots 1-3 tracked, then 4-8.
    assert!(m["formation_error_final"].as_f64().unwrap() > 0.0);
}
