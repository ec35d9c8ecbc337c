//! A runtime tender award changes which robots track; an invalid award is refused with a
//! reason.

use fleet_tests::{Fleet, wait_until};
use std::time::Duration;

fn b_of(f: &Fleet, robot: usize) -> Option<f64> {
    f.get(&format!("agent/{robot}/state")).first().and_then(|v| v["b"].as_f64())
}

#[test]
fn runtime_award_changes_who_tracks_and_invalid_awards_are_refused() {
    // Tender B1: robots 2, 3 track in 0-15 s, robots 3, 4 in 15-30 s.
    let f = Fleet::start("tender", "scenarios/paper/h4-g2-b1.toml", &["--no-figures"]);
    let now = wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let from = (now + 1.5).ceil();
    let from_s = format!("{from}");
    assert_eq!(b_of(&f, 6), Some(0.0), "robot 6 does not track before the award");

    let ok = f.cli(&["tender", "award", "--robots", "6,7", "--from", &from_s, "--until", "14"]);
    let out = String::from_utf8_lossy(&ok.stdout);
    assert!(ok.status.success(), "valid award refused: {}", String::from_utf8_lossy(&ok.stderr));
    assert!(out.contains("accepted") && out.contains("[6, 7]"), "{out}");

    for (robots, reason) in [("2", "robot 2 is already tendered"), ("9", "robot 9 is out of range")] {
        let bad = f.cli(&["tender", "award", "--robots", robots, "--from", &from_s]);
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(!bad.status.success(), "award of robot {robots} must be refused");
        assert!(err.contains("award refused") && err.contains(reason), "{err}");
    }
    let past = f.cli(&["tender", "award", "--robots", "8", "--from", "0.0"]);
    assert!(!past.status.success() && String::from_utf8_lossy(&past.stderr).contains("too early"));
    // Issue 31, bug 4: b = 1000 lies within the bounds ([0, 1e3]) but the plant cannot take
    // it (it diverged ~2 ms after the award took effect): refused by the service's dry run.
    let huge = f.cli(&["tender", "award", "--robots", "8", "--from", &from_s, "--until", "14", "--b", "1000"]);
    let err = String::from_utf8_lossy(&huge.stderr);
    assert!(!huge.status.success(), "b = 1000 must be refused");
    assert!(err.contains("award refused") && err.contains("diverges"), "{err}");
    println!("b = 1000: {}", err.trim());

    wait_until(Duration::from_secs(120), "sim time past the award start", || f.sim_time().filter(|&t| t > from + 0.2));
    assert_eq!(b_of(&f, 6), Some(1.0), "robot 6 tracks after the award");
    assert_eq!(b_of(&f, 7), Some(1.0), "robot 7 tracks after the award");
    assert_eq!(b_of(&f, 5), Some(0.0), "robot 5 was not awarded");
    assert_eq!(b_of(&f, 2), Some(1.0), "robot 2 keeps its scenario tender");
    let state = f.get("tender/state");
    assert_eq!(state[0]["version"], 2);
}
