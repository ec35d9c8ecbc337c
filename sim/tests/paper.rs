//! End-to-end: every paper scenario of scenarios/paper runs in process to its horizon, and
//! the paper's claims hold: formation below 1e-3 at T, the mirrored bipartite formation of
//! Remark 3, and tender tracking within each phase.

#![allow(clippy::unwrap_used)] // test helpers: a failure should panic with the cause

use formation_core::scenario::{Scenario, ScenarioFile, validate};
use formation_sim::{Recording, RunOptions, run};
use nalgebra::Vector2;
use std::path::PathBuf;

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper").join(format!("{name}.toml"))
}

fn file(name: &str) -> ScenarioFile {
    toml::from_str(&std::fs::read_to_string(path(name)).unwrap()).unwrap()
}

fn scenario(name: &str) -> Scenario {
    validate(file(name)).unwrap()
}

fn simulate(s: &Scenario) -> Recording {
    run(s, &RunOptions::default())
}

fn all_finite(rec: &Recording) -> bool {
    rec.rows.iter().all(|r| {
        r.q.iter().chain(&r.dq).all(|x| x.is_finite())
            && r.theta_hat_norm.is_finite()
            && (r.tau.iter().all(|x| x.is_finite()) || r.tau.iter().all(|x| x.is_nan()))
    })
}

#[test]
fn every_paper_scenario_reaches_its_formation_with_finite_numbers() {
    // Every file of scenarios/paper, not a list kept here: a new paper scenario is covered too.
    let dir = path("h1-g1-ft").parent().unwrap().to_path_buf();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok()?.path().file_stem()?.to_str().map(String::from))
        .collect();
    names.sort();
    assert_eq!(names.len(), 10, "the ten paper scenarios: {names:?}");
    for name in &names {
        let name = name.as_str();
        let s = scenario(name);
        let rec = simulate(&s);
        assert!(all_finite(&rec), "{name}: non-finite state");
        let t_end = *rec.times.last().unwrap();
        assert!((t_end - s.sim.horizon).abs() < 1e-9, "{name}: stopped at {t_end}");
        assert!(rec.formation_error_final < 1e-3, "{name}: formation error at T = {:e}", rec.formation_error_final);
        // It is a real convergence, not a start in formation.
        assert!(rec.formation_error[0] > 1.0, "{name}: started in formation ({:e})", rec.formation_error[0]);
        let speed = rec.final_state.iter().map(|r| Vector2::new(r.dq[0], r.dq[1]).norm()).fold(0.0, f64::max);
        assert!(speed < 1e-2, "{name}: still moving at T: {speed:e} rad/s");
    }
}

#[test]
fn bipartite_g2_mirrors_robots_1_to_3_as_remark_3_says() {
    let g1 = scenario("h4-g1-ft");
    let g2 = scenario("h4-g2-ft");
    assert!(g1.gauge.is_identity());
    assert_eq!(g2.gauge.phi, vec![-1., -1., -1., 1., 1., 1., 1., 1.]);
    let (r1, r2) = (simulate(&g1), simulate(&g2));
    let r = |s: &Scenario, rec: &Recording, i: usize| {
        let q = rec.final_state[i].q;
        Vector2::new(q[0], q[1]) - s.robots[i].h
    };
    // Under G2: r_i = -c for i in {1,2,3}, r_j = +c for j in {4..8}, with c clearly non-zero.
    let c = r(&g2, &r2, 3);
    assert!(c.norm() > 0.5, "common offset too small to show a mirror: {c}");
    for i in 0..3 {
        assert!((r(&g2, &r2, i) + c).norm() < 1e-3, "robot {} is not mirrored", i + 1);
    }
    for j in 3..8 {
        assert!((r(&g2, &r2, j) - c).norm() < 1e-3, "robot {} left the pentagon group", j + 1);
    }
    // Under G1 every robot has the same r_i: no mirror.
    let c1 = r(&g1, &r1, 0);
    for i in 1..8 {
        assert!((r(&g1, &r1, i) - c1).norm() < 1e-3);
    }
}

#[test]
fn tracking_robots_follow_b_j_within_each_phase() {
    for name in ["h4-g2-b1", "h4-g2-b2"] {
        let s = scenario(name);
        let rec = simulate(&s);
        let tr = s.tracking.as_ref().unwrap();
        assert_eq!(rec.tracking.len(), 3, "{name}: two tender phases and the final formation phase");
        for p in &rec.tracking {
            assert!(p.samples > 1000, "{name}: window too short");
            // Measured (README): velocity error <= 0.083 rad/s, formation error of r̄ <= 0.27 rad
            // in tracking phases; margin 50 %.
            assert!(
                p.velocity_error < 0.125,
                "{name} {:?}: velocity error {:e}",
                (p.from_s, p.until_s),
                p.velocity_error
            );
            if p.tracking_robots.is_empty() {
                assert!(p.formation_error_r_bar < 1e-3, "{name}: final formation {:e}", p.formation_error_r_bar);
            } else {
                assert!(p.formation_error_r_bar < 0.4, "{name}: r̄ formation {:e}", p.formation_error_r_bar);
            }
        }
        // In the window of each tracking phase, a tracking robot moves with J̇ and a robot that
        // does not track does not: compare speeds with |J̇| at every recorded time.
        for p in rec.tracking.iter().filter(|p| !p.tracking_robots.is_empty()) {
            for (k, &t) in rec.times.iter().enumerate().filter(|&(_, &t)| t >= p.window_from_s && t < p.until_s) {
                let dj = tr.signal.sample(t).dj;
                for i in 0..s.len() {
                    let dq = Vector2::new(rec.at(k, i).dq[0], rec.at(k, i).dq[1]);
                    let b = tr.tenders.b(i, t);
                    let err = (dq - b * dj).norm();
                    assert!(
                        err < 0.125 && (b == 0.0 || dj.norm() < 1e-9 || err < 0.5 * dj.norm()),
                        "{name} t = {t}: robot {} b = {b} q̇ = {dq} J̇ = {dj}",
                        i + 1
                    );
                }
            }
        }
    }
}

#[test]
fn previous_tick_information_pattern_also_converges() {
    let mut f = file("h1-g1-ft");
    f.simulation.neighbour_data = "previous-tick".into();
    let s = validate(f).unwrap();
    let rec = simulate(&s);
    assert!(rec.formation_error_final < 1e-3, "{:e}", rec.formation_error_final);
    // And it is a different run from the same-tick one.
    let same = simulate(&scenario("h1-g1-ft"));
    assert!((rec.final_state[0].q[0] - same.final_state[0].q[0]).abs() > 0.0);
}

#[test]
fn fixed_step_and_accurate_mode_agree() {
    // Non-finite-time law (smooth): RK4 at 1 ms and dopri5 at rtol 1e-10 agree to 1e-8 rad
    // (measured 2.3e-10). The finite-time law amplifies integration differences through the
    // non-Lipschitz sig^α terms: measured 1.2e-5 rad over 120 s; bound 1e-4.
    for (name, bound) in [("h1-g1-nft", 1e-8), ("h1-g1-ft", 1e-4)] {
        let fixed = simulate(&scenario(name));
        let mut f = file(name);
        f.simulation.integrator = "dopri5".into();
        let accurate = simulate(&validate(f).unwrap());
        let mut worst = 0.0f64;
        for (a, b) in fixed.rows.iter().zip(&accurate.rows) {
            worst = worst.max((a.q[0] - b.q[0]).abs()).max((a.q[1] - b.q[1]).abs());
        }
        assert!(worst < bound, "{name}: max |Δq| = {worst:e}");
        assert!(worst > 0.0, "{name}: the two integrators gave bit-identical results (not really run?)");
    }
}

#[test]
fn torque_limit_is_applied_by_the_plant() {
    let mut f = file("h1-g1-ft");
    f.plant.torque_limit = Some([300.0, 150.0]);
    f.simulation.horizon_s = 10.0;
    let rec = simulate(&validate(f).unwrap());
    for m in &rec.max_abs_torque {
        assert!(m[0] <= 300.0 && m[1] <= 150.0, "{m:?}");
    }
    assert!(rec.max_abs_torque.iter().any(|m| m[0] == 300.0), "the limit never bound");
}

#[test]
fn settling_times_are_reported_for_every_coordinate() {
    let s = scenario("h1-g1-ft");
    let rec = simulate(&s);
    let st = rec.settling_time_s.as_ref().unwrap();
    assert_eq!(st.len(), 8);
    for (i, r) in st.iter().enumerate() {
        for (k, v) in r.iter().enumerate() {
            let t = v.unwrap_or_else(|| panic!("robot {} joint {} never settles", i + 1, k + 1));
            assert!(t > 1.0 && t < s.sim.horizon, "robot {} joint {}: {t}", i + 1, k + 1);
        }
    }
    let m = rec.metrics(&s);
    let json = serde_json::to_value(&m).unwrap();
    for key in [
        "scenario",
        "robots",
        "horizon_s",
        "dt_s",
        "control_period_s",
        "integrator",
        "steps",
        "wall_time_s",
        "formation_error_final",
        "max_speed_final",
        "settling_time_s",
        "settling_iterations_0_15",
        "final_q",
        "max_abs_torque",
        "tracking_error",
        "inputs",
    ] {
        assert!(json.get(key).is_some(), "metrics.json lacks {key}");
    }
    assert_eq!(json["inputs"]["phi"].as_array().unwrap().len(), 8);
    assert_eq!(json["inputs"]["edges"].as_array().unwrap().len(), 18);
}

#[test]
fn finite_time_formations_end_at_the_analytic_end_point_and_slow_ones_do_not_settle_to_it() {
    // The sampled finite-time law on every G1 scenario (and H4 on G2) ends close to
    // q* = h + φ z* (measured at T: h1 4.7e-6, h2 2.0e-5, h3 3.0e-6, h4-g1 5.3e-6, h4-g2 3.9e-6
    // rad: the sampled law's floor; the continuous law is issue 14's), and settles to it.
    for name in ["h1-g1-ft", "h2-g1-ft", "h3-g1-ft", "h4-g1-ft", "h4-g2-ft"] {
        let s = scenario(name);
        let m = simulate(&s).metrics(&s);
        let d = m.distance_to_q_star_final.unwrap();
        assert!(d < 3e-5, "{name}: {d:e} from q*");
        // Settled against q* well before T, except where the floor sits at the 2e-5 band (h2:
        // its second joints hover at 2.0e-5 and enter the band only near T).
        let st = m.settling_time_q_star_s.as_ref().unwrap();
        let by = if d < 1e-5 { 0.75 * s.sim.horizon } else { s.sim.horizon };
        assert!(st.iter().flatten().all(|t| t.is_some_and(|t| t <= by)), "{name}: {st:?}");
        assert!(m.q_star_note.is_none());
    }
    // The non-finite-time law is still 2.4e-4 rad from q* at T = 120 s: settling against q(T)
    // says ~119 s, settling against q* says "not settled" (the point).
    let s = scenario("h1-g1-nft");
    let m = simulate(&s).metrics(&s);
    assert!(m.distance_to_q_star_final.unwrap() > 1e-4);
    assert!(m.settling_time_q_star_s.as_ref().unwrap().iter().flatten().any(Option::is_none));
    assert!(m.settling_time_s.as_ref().unwrap().iter().flatten().all(Option::is_some));
    // Tracking: q*(T) includes b_i(T) J(T), and no settling against a moving point.
    let s = scenario("h4-g2-b2");
    let m = simulate(&s).metrics(&s);
    assert!(m.final_q_star.is_some() && m.settling_time_q_star_s.is_none());
    assert!(m.q_star_note.as_deref().unwrap().starts_with("tracking"));
}

/// Issue 31: a `--horizon` that cuts a tender phase made the headline error jump (h4-g2-b2
/// `--horizon 10`: 0.226 at 9.99 s, 1.153 at T) with nothing said. The metrics now carry the
/// error at the last recorded time of the phase and why the two differ; a horizon that ends
/// no phase carries nothing.
#[test]
fn a_horizon_that_ends_a_tender_phase_reports_the_error_before_t_beside_the_one_at_t() {
    let s = validate(file("h4-g2-b2").with_horizon(10.0)).unwrap();
    let rec = simulate(&s);
    let m = serde_json::to_value(rec.metrics(&s)).unwrap();
    let c = &m["schedule_change_at_t"];
    assert_eq!(c["robots"], serde_json::json!([1, 2, 3]), "{c}");
    let before = c["formation_error_before_t"].as_f64().unwrap();
    let at_t = m["formation_error_final"].as_f64().unwrap();
    assert!(before < 0.5 && at_t > 2.0 * before, "before T {before}, at T {at_t}");
    assert!(c["why"].as_str().unwrap().contains("next schedule"));
    // A real-time fleet's row at T holds an earlier tick's torque and the b it came with (the
    // phase's own): no jump at T, so nothing to say.
    let mut held = rec.clone();
    let tr = s.tracking.as_ref().unwrap();
    for (i, b) in held.b_final.iter_mut().enumerate() {
        *b = tr.tenders.b(i, 10.0 - 0.0005);
    }
    assert!(held.b_final.iter().take(3).all(|&b| b > 0.0), "robots 1-3 track J before T: {:?}", held.b_final);
    let m = serde_json::to_value(held.metrics(&s)).unwrap();
    assert!(m.get("schedule_change_at_t").is_none(), "{}", m["schedule_change_at_t"]);
    let full = scenario("h4-g2-b2");
    assert!(serde_json::to_value(simulate(&full).metrics(&full)).unwrap().get("schedule_change_at_t").is_none());
}

/// Issue 31: a full disk under `--out` said "No space left on device" without the file, left a
/// truncated trajectory.csv and no metrics.json. /dev/full stands in for the full disk (every
/// write fails with ENOSPC): metrics.json is written first, the error names trajectory.csv,
/// and no partial table is left.
#[test]
fn a_full_disk_names_the_file_keeps_the_metrics_and_leaves_no_truncated_table() {
    let s = validate(file("h4-g2-b2").with_horizon(0.5)).unwrap();
    let rec = simulate(&s);
    let metrics = serde_json::to_value(rec.metrics(&s)).unwrap();
    let dir = std::env::temp_dir().join(format!("full-disk-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink("/dev/full", dir.join("trajectory.csv.partial")).unwrap();
    let e = formation_sim::output::write_run(&dir, &s, &rec, &metrics, false).unwrap_err();
    let said = format!("{e:#}");
    assert!(said.contains("trajectory.csv") && said.contains("No space left"), "{said}");
    assert!(dir.join("metrics.json").is_file(), "the metrics come first");
    assert!(!dir.join("trajectory.csv").exists(), "no truncated table");
    assert!(std::fs::symlink_metadata(dir.join("trajectory.csv.partial")).is_err(), "the partial file is removed");
    std::fs::remove_dir_all(&dir).unwrap();
}
