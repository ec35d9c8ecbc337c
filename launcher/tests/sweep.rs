//! `fleet sweep` (issue 30, item 1): a 2-D grid whose every point is `fleet sim` of its
//! scenario file to the last bit, a refused point reported with its reason and not run, and a
//! second run that runs nothing again.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn fleet(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fleet")).args(args).current_dir(root()).output().unwrap()
}

fn out(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn every_point_is_fleet_sim_of_its_scenario_and_a_second_run_runs_nothing() {
    let dir = out("sweep-grid");
    let d = dir.to_str().unwrap();
    // 3 × 2 points of the paper's H1 on G1 over 2 s: a torque limit (a number for the per-joint
    // field) against k1; one point (k1 = -1) is refused by the validation.
    let args = [
        "sweep",
        "scenarios/paper/h1-g1-ft.toml",
        "--param",
        "plant.torque_limit=50,5000",
        "--param",
        "gains.k1=-1,20,39",
        "--horizon",
        "2",
        "--tolerance",
        "0.5",
        "--out",
        d,
    ];
    let o = fleet(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(said.contains("6 points (0 run before and kept)"), "{said}");
    let sweep = json(&dir.join("sweep.json"));
    let points = sweep["points"].as_array().unwrap();
    assert_eq!(points.len(), 6);
    let refused: Vec<&serde_json::Value> = points.iter().filter(|p| p["status"] == "refused").collect();
    assert_eq!(refused.len(), 2, "k1 = -1 at both limits: {refused:?}");
    let why = refused[0]["refused"].as_str().unwrap();
    assert!(why.contains("k1"), "the reason names the field: {why}");
    for p in points.iter().filter(|p| p["status"] != "refused") {
        let pd = dir.join(p["dir"].as_str().unwrap());
        let scenario = std::fs::read_to_string(pd.join("scenario.toml")).unwrap();
        let limit = p["values"][0].as_str().unwrap();
        assert!(scenario.contains(&format!("torque_limit = [{limit}.0, {limit}.0]")), "{scenario}");
        // `fleet sim` of the point's own scenario file: the same numbers, to the bit.
        let sim = out(&format!("sweep-sim-{}", p["index"]));
        let o =
            fleet(&["sim", pd.join("scenario.toml").to_str().unwrap(), "--out", sim.to_str().unwrap(), "--no-figures"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (a, b) = (json(&pd.join("metrics.json")), json(&sim.join("metrics.json")));
        for key in ["formation_error_final", "final_q", "max_abs_torque", "settling_time_s", "outcome", "ticks"] {
            assert_eq!(a[key], b[key], "point {}: {key}", p["index"]);
        }
        assert_eq!(p["formation_error_final"], b["formation_error_final"]);
    }
    // At 50 N·m the limit binds: some samples at it, and the peak is the limit.
    let tight = points.iter().find(|p| p["values"][0] == "50" && p["values"][1] == "39").unwrap();
    assert!(tight["saturated_share"].as_f64().unwrap() > 0.0, "{tight}");
    assert!((tight["peak_abs_torque"].as_f64().unwrap() - 50.0).abs() < 1e-9, "{tight}");
    let loose = points.iter().find(|p| p["values"][0] == "5000" && p["values"][1] == "39").unwrap();
    assert_ne!(loose["formation_error_final"], tight["formation_error_final"], "the limit changes the run");
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7, "a header and a row per point");
    assert!(csv.lines().next().unwrap().starts_with("index,plant.torque_limit,gains.k1,status,"));
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("refused: ") && report.contains("`gains.k1`"), "{report}");

    // Again: every point that ran is kept, none runs.
    let o = fleet(&args);
    assert!(o.status.success());
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(said.contains("6 points (4 run before and kept)"), "{said}");
}

#[test]
fn bad_parameters_are_refused_before_anything_runs() {
    let dir = out("sweep-bad");
    let d = dir.to_str().unwrap();
    for (param, says) in [
        ("gains.k1", "PATH=VALUES"),
        ("gains.k1=lin:1:2", "three numbers"),
        ("nosuchfield=1,2", "every point of the sweep was refused"),
    ] {
        let o = fleet(&["sweep", "scenarios/paper/h1-g1-ft.toml", "--param", param, "--horizon", "0.1", "--out", d]);
        assert_eq!(o.status.code(), Some(1), "{param}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{param}: {err}");
    }
    let o =
        fleet(&["sweep", "scenarios/paper/h1-g1-ft.toml", "--param", "gains.k1=1,2", "--axes", "gains.k2", "--out", d]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not one of the --param paths"));
}
