//! The continuous-time controller (`simulation.controller = "continuous"`): the paper's law
//! inside the integrator reaches the analytic end point q*, sampling is a first-order effect of
//! the control period, and the end point itself equals a computation by hand.

#![allow(clippy::unwrap_used)] // test helpers: a failure should panic with the cause

use formation_core::scenario::{EdgeFile, FormationFile, ScenarioFile, TopologyFile, validate};
use formation_sim::study::sampling_study;
use formation_sim::{RunOptions, run};
use std::path::PathBuf;

fn file(name: &str) -> ScenarioFile {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper").join(format!("{name}.toml"));
    toml::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The continuous law at the tolerances `fleet reproduce` uses for it.
fn continuous(mut f: ScenarioFile) -> ScenarioFile {
    f.simulation.controller = "continuous".into();
    f.simulation.rtol = 1e-8;
    f.simulation.atol = 1e-10;
    f
}

/// Runs a FT/G1 formation scenario with the continuous law to `horizon`: it must end within
/// 1e-5 rad of q*, with every number finite and every coordinate settled against q*. The band
/// of sig^α is 1e-5 here, not the default 1e-6: 4-8× fewer steps on the sliding surfaces
/// (h3: 59 s instead of 464 s in release), q moved by at most 2.8e-5 rad in the transient
/// and the end point by 1e-7 rad (docs/law.md "Continuous-time controller").
fn ends_at_q_star(name: &str, horizon: f64) {
    let mut f = continuous(file(name)).with_horizon(horizon);
    f.simulation.continuous_sig_band = 1e-5;
    let s = validate(f).unwrap();
    let rec = run(&s, &RunOptions::default());
    let m = rec.metrics(&s);
    assert_eq!(m.outcome, "ok", "{name}: {:?}", m.divergence);
    assert_eq!(m.controller, "continuous");
    let d = m.distance_to_q_star_final.unwrap();
    assert!(d < 1e-5, "{name}: the continuous law ends {d:e} rad from q*");
    let st = m.settling_time_q_star_s.as_ref().unwrap();
    assert!(st.iter().flatten().all(|t| t.is_some_and(|t| t < s.sim.horizon)), "{name}: {st:?}");
}

#[test]
fn continuous_law_ends_at_q_star_h1_g1() {
    ends_at_q_star("h1-g1-ft", 120.0);
}

#[test]
fn continuous_law_ends_at_q_star_h2_g1() {
    // H2 is the slow one: its ε is large after the transient and β sig^α(ε) (β ≈ 0.19) takes
    // ~110 s to bring it in, so at the paper's T = 120 s it is still 1.6e-5 rad from q* (7.7e-6
    // at 160 s). A property of the law with these gains, not of the integration: the sampled
    // law is 2.0e-5 away at 120 s too. So H2 runs to 160 s.
    ends_at_q_star("h2-g1-ft", 160.0);
}

#[test]
fn continuous_law_ends_at_q_star_h3_g1() {
    ends_at_q_star("h3-g1-ft", 120.0);
}

#[test]
fn continuous_law_ends_at_q_star_h4_g1() {
    ends_at_q_star("h4-g1-ft", 120.0);
}

#[test]
fn sampling_is_a_first_order_effect_of_the_control_period() {
    // h1-nft over [0, 1] s: halving the control period must cut the largest difference from
    // the continuous run at least 1.8× (first order: the torque is held over the period).
    let st = sampling_study(&file("h1-g1-nft"), &[1e-3, 5e-4, 2.5e-4], 1.0).unwrap();
    let d: Vec<f64> = st.rows.iter().map(|r| r.max_q_difference_first_s).collect();
    assert!(d[0] > 1e-3, "sampling at 1 ms should move the transient visibly: {d:?}");
    for (k, r) in st.ratios().into_iter().enumerate() {
        assert!(r >= 1.8, "halving the period {k} cut the difference only {r:.2}× ({d:?})");
    }
}

#[test]
fn continuous_run_switches_tenders_and_stays_finite() {
    // B1 (tender switches at 15 and 30 s) over 20 s: the run crosses a switch, stays finite,
    // and its tracking robots follow J within the first phase's window as the sampled ones do.
    let f = continuous(file("h4-g2-b1")).with_horizon(20.0);
    let s = validate(f).unwrap();
    let rec = run(&s, &RunOptions::default());
    assert_eq!(rec.outcome(), "ok");
    assert!(rec.rows.iter().all(|r| r.q.iter().chain(&r.dq).all(|x| x.is_finite())));
    let m = rec.metrics(&s);
    let first = &m.tracking_error[0];
    assert_eq!(first.tracking_robots, vec![2, 3]);
    assert!(first.velocity_error < 0.2, "{first:?}");
}

#[test]
fn final_q_star_equals_a_computation_by_hand_on_a_three_robot_signed_graph() {
    // 1 -> 2 (weight 3), 2 -> 1 (1), 2 -> 3 (-1, competitive), 3 -> 1 (-1, competitive):
    // balanced with φ = (1, 1, -1). Laplacian of |A| (row i: robot i's in-edges):
    // L = [[2, -1, -1], [-3, 3, 0], [0, -1, 1]]; πᵀ L = 0 gives π1 = 1.5 π2, π3 = 1.5 π2, so
    // π = (0.375, 0.25, 0.375). With h1 = (0.5, -0.2), h2 = (-0.3, 0.4), h3 = (0.1, 0.6):
    // Σ π φ h = (0.075, -0.2), z* = (-0.075, 0.2), q_i* = h_i + φ_i z*.
    let mut f = file("h1-g1-ft");
    f.robots.truncate(3);
    f.gains.robot.retain(|r| r.id <= 3);
    let e = |from, to, weight| EdgeFile { from, to, weight };
    f.topology = TopologyFile { edges: vec![e(1, 2, 3.0), e(2, 1, 1.0), e(2, 3, -1.0), e(3, 1, -1.0)], switch: vec![] };
    f.formation = FormationFile { h: Some(vec![[0.5, -0.2], [-0.3, 0.4], [0.1, 0.6]]), ..Default::default() };
    let f = continuous(f).with_horizon(60.0);
    let s = validate(f).unwrap();
    let expected = [[0.425, 0.0], [-0.375, 0.6], [0.175, 0.4]];
    let rec = run(&s, &RunOptions::default());
    let m = rec.metrics(&s);
    let q_star = m.final_q_star.clone().unwrap();
    for (got, want) in q_star.iter().zip(&expected) {
        assert!((got[0] - want[0]).abs() < 1e-12 && (got[1] - want[1]).abs() < 1e-12, "{q_star:?}");
    }
    // And the continuous law gets there: the end point is where the dynamics go, not only a formula.
    let d = m.distance_to_q_star_final.unwrap();
    assert!(d < 1e-5, "3 robots: {d:e} rad from q* at 60 s; final q {:?}", m.final_q);
}
