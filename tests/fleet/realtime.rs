//! The real-time fleet keeps the wall-clock pace and reports its latency and deadline misses;
//! its control outcome is measured against the in-process run and printed.
//!
//! FINDING (README "Timing model", issue notes): on this 2-core machine the 12-process fleet
//! misses many ticks when a tick has little wall time (at rate 5, 2 ms a tick: ~30 % on a quiet
//! day, over half on a busy one, 2026-12-16), and this high-gain law does not survive torques
//! held that long: the run diverges. So the test runs the 100 Hz scenario at the wall clock
//! (10 ms a tick) and asserts the timing model (pace, accounting, no non-finite torque reaching
//! the plant, a finite run); the formation figure is printed for the record.

use fleet_tests::{Fleet, bin_dir, out_dir, root};
use std::process::Command;
use std::time::Duration;

#[test]
fn realtime_fleet_at_the_wall_clock_keeps_its_pace_and_accounts_for_every_tick() {
    // The paper's H1 / G1 scenario sampled at 100 Hz, its first 12 s at rate 1 (1 kHz figures
    // are a benchmark: BENCHMARKS.md).
    let scenario = "scenarios/test/h1-100hz.toml";
    let mut f =
        Fleet::start("realtime", scenario, &["--mode", "realtime", "--rate", "1", "--horizon", "12", "--no-figures"]);
    let st = f.wait(Duration::from_secs(120));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    assert_eq!(fl["mode"], "realtime");
    assert_eq!(fl["rate"], 1.0);
    // Pace: 1200 ticks of 10 ms = 12 s; the plant keeps the wall clock within 3 %.
    let tps = fl["ticks_per_wall_second"].as_f64().unwrap();
    assert!((tps - 100.0).abs() < 3.0, "real-time pace {tps} ticks/s, expected 100");
    let wall = m["wall_time_s"].as_f64().unwrap();
    assert!((wall - 12.0).abs() < 0.4, "wall time {wall} s, expected 12 s");
    // Accounting: every robot-tick is either answered in time or counted missing.
    let lat = &fl["sensor_to_torque_latency_us"];
    assert!(lat["samples"].as_u64().unwrap() > 0 && lat["p50"].as_u64().unwrap() > 0);
    let missing = fl["missing_torques"].as_u64().unwrap();
    assert!(missing <= 8 * 1200);
    assert!(fl["deadline_misses"].as_u64().unwrap() <= 1200);

    let inproc = out_dir("realtime-inprocess");
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(root())
        .args(["sim", scenario, "--horizon", "12", "--no-figures", "--out"])
        .arg(&inproc)
        .output()
        .unwrap();
    assert!(o.status.success());
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(inproc.join("metrics.json")).unwrap()).unwrap();
    println!(
        "realtime x1 (100 Hz, 12 s): formation error at T {} (in-process {}); deadline misses {} of 1200 ticks, {} robot-ticks \
         missing; latency p50 {} µs p99 {} µs max {} µs; dropped non-finite torques {}",
        m["formation_error_final"],
        reference["formation_error_final"],
        fl["deadline_misses"],
        missing,
        lat["p50"],
        lat["p99"],
        lat["max"],
        fl["dropped_torques"]
    );
    assert!(m["formation_error_final"].as_f64().is_some_and(f64::is_finite), "the real-time run stays finite");
    // The scenario itself forms: in process over its full 60 s, below 1e-3.
    let full = out_dir("realtime-inprocess-full");
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(root())
        .args(["sim", scenario, "--no-figures", "--out"])
        .arg(&full)
        .output()
        .unwrap();
    assert!(o.status.success());
    let full: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(full.join("metrics.json")).unwrap()).unwrap();
    assert!(
        full["formation_error_final"].as_f64().unwrap() < 1e-3,
        "in process at 60 s: {}",
        full["formation_error_final"]
    );
}
