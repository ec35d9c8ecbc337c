//! One test per validation rule: each bad scenario is refused, and the error names the field
//! and the reason. The base scenario is small and valid; each test changes one thing.

use formation_core::graph::GraphError;
use formation_core::scenario::{ConfigError, Scenario};

const BASE: &str = r#"
name = "three"
protocol = "finite-time"

[simulation]
horizon_s = 10.0
dt_s = 0.0005
control_period_s = 0.001
record_every_s = 0.01

[gains]
alpha = 0.333
beta = [0.1885, 0.1881]
k1 = [39.0, 48.0]
k2 = [20.0, 20.0]
gamma = [3.0, 3.0, 3.0, 3.0, 3.0]

[[gains.robot]]
id = 2
k2 = [60.0, 60.0]

[[robots]]
id = 1
m1 = 1.4
m2 = 1.52
l1 = 1.88
l2 = 2.34
q0 = [0.5, -0.5]
theta_hat0 = [30.0, 4.0, 4.0, 6.0, 2.0]

[[robots]]
id = 2
m1 = 1.6
m2 = 1.64
l1 = 1.96
l2 = 2.38
q0 = [0.1, 0.2]
theta_hat0 = [30.0, 4.0, 4.0, 6.0, 2.0]

[[robots]]
id = 3
m1 = 1.8
m2 = 1.76
l1 = 2.04
l2 = 2.42
q0 = [-0.3, 0.9]
theta_hat0 = [30.0, 4.0, 4.0, 6.0, 2.0]

[topology]
edges = [
  { from = 1, to = 2, weight = 1.0 },
  { from = 2, to = 3, weight = -1.0 },
  { from = 3, to = 1, weight = -1.0 },
]

[formation]
h = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]

[tracking]
signal = { kind = "paper-eq44" }

[[tracking.tenders]]
from_s = 0.0
until_s = 5.0
robots = [1, 2]

[[tracking.tenders]]
from_s = 5.0
until_s = 10.0
robots = [2, 3]
"#;

fn with(from: &str, to: &str) -> Result<Scenario, ConfigError> {
    assert!(BASE.contains(from), "test bug: {from:?} not in the base scenario");
    Scenario::from_toml(&BASE.replacen(from, to, 1))
}

fn expect_field(r: Result<Scenario, ConfigError>, field: &str, reason_part: &str) {
    match r {
        Ok(_) => panic!("expected {field} to be refused"),
        Err(e) => {
            let msg = e.to_string();
            assert_eq!(e.field(), Some(field), "{msg}");
            assert!(msg.contains(reason_part), "{msg:?} should contain {reason_part:?}");
        }
    }
}

#[test]
fn base_scenario_is_valid() {
    let s = Scenario::from_toml(BASE).unwrap();
    assert_eq!(s.len(), 3);
    assert_eq!(s.sim.substeps, 2);
    assert_eq!(s.sim.ticks, 10_000);
    assert_eq!(s.robots[1].gains.k2[0], 60.0);
    assert_eq!(s.robots[0].gains.k2[0], 20.0);
    // 1 -> 2 positive, 2 -> 3 and 3 -> 1 negative: {1, 2} against {3}.
    assert_eq!(s.gauge.phi, vec![1.0, 1.0, -1.0]);
    assert_eq!(s.tracking.unwrap().tenders.phases.len(), 2);
}

#[test]
fn unbalanced_graph_prints_the_odd_cycle() {
    let r = with("{ from = 3, to = 1, weight = -1.0 }", "{ from = 3, to = 1, weight = 1.0 }");
    match r {
        Err(e @ ConfigError::Graph(GraphError::Unbalanced { .. })) => {
            let msg = e.to_string();
            assert!(msg.contains("topology.edges") && msg.contains("odd number (1) of negative edges"), "{msg}");
            let ConfigError::Graph(GraphError::Unbalanced { cycle, .. }) = e else { unreachable!() };
            let mut c = cycle[..cycle.len() - 1].to_vec();
            c.sort();
            assert_eq!(c, vec![1, 2, 3]);
        }
        other => panic!("expected an unbalanced graph, got {other:?}"),
    }
}

#[test]
fn missing_spanning_tree_names_an_unreachable_robot() {
    // Without 1 -> 2 the chain 2 -> 3 -> 1 still has root 2; without 2 -> 3 as well, only
    // 3 -> 1 remains and robot 2 hears nobody and is heard by nobody.
    assert!(with("  { from = 1, to = 2, weight = 1.0 },\n", "").is_ok());
    let text = BASE.replacen("  { from = 1, to = 2, weight = 1.0 },\n", "", 1).replacen(
        "  { from = 2, to = 3, weight = -1.0 },\n",
        "",
        1,
    );
    match Scenario::from_toml(&text) {
        Err(e @ ConfigError::Graph(GraphError::NoSpanningTree { unreachable: 2, root: 3 })) => {
            let msg = e.to_string();
            assert!(msg.contains("topology.edges") && msg.contains("robot 2 is not reached"), "{msg}");
        }
        other => panic!("expected no spanning tree naming robot 2, got {other:?}"),
    }
}

#[test]
fn alpha_outside_the_open_unit_interval() {
    for bad in ["0.0", "1.0", "1.5", "-0.2"] {
        expect_field(with("alpha = 0.333", &format!("alpha = {bad}")), "gains.alpha", "(0, 1)");
    }
    expect_field(
        with("id = 2\nk2 = [60.0, 60.0]", "id = 2\nk2 = [60.0, 60.0]\nalpha = 1.0"),
        "gains.robot[0].alpha",
        "(0, 1)",
    );
}

#[test]
fn gains_that_are_not_positive() {
    expect_field(with("k1 = [39.0, 48.0]", "k1 = [39.0, 0.0]"), "gains.k1[1]", "must be positive");
    expect_field(with("beta = [0.1885, 0.1881]", "beta = [-0.1, 0.1881]"), "gains.beta[0]", "must be positive");
    expect_field(
        with("gamma = [3.0, 3.0, 3.0, 3.0, 3.0]", "gamma = [3.0, 3.0, 0.0, 3.0, 3.0]"),
        "gains.gamma[2]",
        "must be positive",
    );
    expect_field(with("k2 = [60.0, 60.0]", "k2 = [60.0, -1.0]"), "gains.robot[0].k2[1]", "must be positive");
}

#[test]
fn non_finite_numbers() {
    expect_field(with("q0 = [0.1, 0.2]", "q0 = [nan, 0.2]"), "robots[1].q0[0]", "not a finite number");
    expect_field(
        with("{ from = 1, to = 2, weight = 1.0 }", "{ from = 1, to = 2, weight = inf }"),
        "topology.edges[0].weight",
        "not a finite number",
    );
    expect_field(with("m2 = 1.64", "m2 = nan"), "robots[1].m2", "not a finite number");
    expect_field(with("horizon_s = 10.0", "horizon_s = inf"), "simulation.horizon_s", "not a finite number");
    expect_field(
        with(
            "theta_hat0 = [30.0, 4.0, 4.0, 6.0, 2.0]\n\n[[robots]]\nid = 3",
            "theta_hat0 = [30.0, 4.0, -inf, 6.0, 2.0]\n\n[[robots]]\nid = 3",
        ),
        "robots[1].theta_hat0[2]",
        "not a finite number",
    );
}

#[test]
fn robot_index_out_of_range() {
    expect_field(
        with("{ from = 2, to = 3, weight = -1.0 }", "{ from = 2, to = 4, weight = -1.0 }"),
        "topology.edges[1].to",
        "robot 4 is out of range",
    );
    expect_field(
        with("robots = [2, 3]", "robots = [2, 9]"),
        "tracking.tenders[1].robots[1]",
        "robot 9 is out of range",
    );
    expect_field(with("id = 2\nk2", "id = 0\nk2"), "gains.robot[0].id", "robot 0 is out of range");
    expect_field(with("id = 3\nm1", "id = 4\nm1"), "robots[2].id", "listed in position 3");
}

#[test]
fn tender_intervals_that_overlap_for_one_robot() {
    // Robot 2 is in both phases; make them overlap by one second.
    expect_field(with("from_s = 5.0", "from_s = 4.0"), "tracking.tenders[1]", "robot 2 is already tendered");
}

#[test]
fn tender_intervals_that_run_past_the_horizon() {
    expect_field(with("until_s = 10.0", "until_s = 12.0"), "tracking.tenders[1].until_s", "past the horizon");
    expect_field(with("until_s = 5.0", "until_s = 0.0"), "tracking.tenders[0].until_s", "not after");
}

#[test]
fn formation_size_must_match_robot_count() {
    expect_field(
        with("h = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]", "h = [[0.0, 0.0], [1.0, 0.0]]"),
        "formation",
        "2 places but the scenario has 3 robots",
    );
    expect_field(with("h = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]", "preset = \"H1\""), "formation", "8 places");
}

#[test]
fn unknown_fields_are_errors() {
    let r = with("horizon_s = 10.0", "horizon_s = 10.0\nhorizon = 3.0");
    match r {
        Err(ConfigError::Parse(msg)) => assert!(msg.contains("horizon"), "{msg}"),
        other => panic!("expected a parse error, got {other:?}"),
    }
    assert!(matches!(with("m1 = 1.4", "m1 = 1.4\nmass = 2.0"), Err(ConfigError::Parse(_))));
    assert!(matches!(
        with("kind = \"paper-eq44\"", "kind = \"paper-eq44\", amplitude = 2.0"),
        Err(ConfigError::Parse(_))
    ));
}

#[test]
fn time_settings_must_fit_together() {
    expect_field(with("dt_s = 0.0005", "dt_s = 0.0003"), "simulation.dt_s", "not a whole multiple");
    expect_field(with("dt_s = 0.0005", "dt_s = 0.002"), "simulation.dt_s", "longer than the control period");
    expect_field(
        with("record_every_s = 0.01", "integrator = \"euler\"\nrecord_every_s = 0.01"),
        "simulation.integrator",
        "not \"rk4\" or \"dopri5\"",
    );
}

#[test]
fn runs_too_large_to_record_are_refused_before_anything_is_allocated() {
    // 3 robots at 1 kHz: 2e8 robot-ticks is ~66 700 s. 1e9 s would ask for 48 TB.
    expect_field(with("horizon_s = 10.0", "horizon_s = 1e9"), "simulation.horizon_s", "robot-ticks; at most");
    expect_field(with("horizon_s = 10.0", "horizon_s = 1e300"), "simulation.horizon_s", "robot-ticks; at most");
    assert!(with("horizon_s = 10.0", "horizon_s = 60000.0").is_ok(), "just under the limit");
    // Recording every tick of 60 000 s is 1.8e8 robot-rows.
    let every_tick = BASE.replacen("horizon_s = 10.0", "horizon_s = 60000.0", 1).replacen(
        "record_every_s = 0.01",
        "record_every_s = 0.001",
        1,
    );
    expect_field(Scenario::from_toml(&every_tick), "simulation.record_every_s", "recorded robot-rows");
}

#[test]
fn physically_impossible_arm_is_refused() {
    expect_field(with("l1 = 1.88", "l1 = -1.88"), "robots[0].l1", "must be positive");
}

#[test]
fn every_paper_scenario_file_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&path).unwrap();
            let s = Scenario::from_toml(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(s.len(), 8);
            count += 1;
        }
    }
    assert_eq!(count, 10);
}

/// Appends TOML to the base scenario (the base ends inside `[[tracking.tenders]]`, so
/// sections appended here are new top-level tables).
fn plus(extra: &str) -> Result<Scenario, ConfigError> {
    Scenario::from_toml(&format!("{BASE}\n{extra}"))
}

const ODD_CYCLE: &str = "edges = [\n  { from = 1, to = 2, weight = 1.0 },\n  { from = 2, to = 3, weight = 1.0 },\n  { from = 3, to = 1, weight = -1.0 },\n]";
const NO_TREE: &str = "edges = [\n  { from = 1, to = 2, weight = 1.0 },\n  { from = 3, to = 2, weight = 1.0 },\n]";

#[test]
fn plan_switches_are_validated_like_the_base_graph_unless_allowed() {
    // An odd cycle with one negative edge is not structurally balanced.
    expect_field(
        plus(&format!("[chaos]\n[[chaos.switch]]\nat_s = 2.0\n{ODD_CYCLE}")),
        "chaos.switch[0].edges",
        "allow_unbalanced",
    );
    let s = plus(&format!("[chaos]\n[[chaos.switch]]\nat_s = 2.0\nallow_unbalanced = true\n{ODD_CYCLE}")).unwrap();
    assert_eq!(s.topologies.len(), 2);
    assert!(s.topologies[1].gauge.is_identity(), "an allowed unbalanced graph is measured with Φ = I");
    expect_field(
        plus(&format!("[chaos]\n[[chaos.switch]]\nat_s = 2.0\n{NO_TREE}")),
        "chaos.switch[0].edges",
        "allow_no_spanning_tree",
    );
    let s = plus(&format!("[chaos]\n[[chaos.switch]]\nat_s = 2.0\nallow_no_spanning_tree = true\n{NO_TREE}")).unwrap();
    assert!(!s.topologies[1].spanning);
    expect_field(
        plus(&format!("[chaos]\n[[chaos.switch]]\nat_s = 12.0\n{NO_TREE}")),
        "chaos.switch[0].at_s",
        "horizon",
    );
}

#[test]
fn plan_switches_merge_with_the_scenario_timeline_by_time() {
    let s = plus(&format!(
        "[chaos]\nseed = 4\n[[chaos.switch]]\nat_s = 6.0\n{G}\n[[chaos.switch]]\nat_s = 2.0\n{G}",
        G = "edges = [\n  { from = 1, to = 2, weight = 2.0 },\n  { from = 2, to = 3, weight = 1.0 },\n  { from = 3, to = 1, weight = 1.0 },\n]"
    ))
    .unwrap();
    let times: Vec<f64> = s.topologies.iter().map(|p| p.from_s).collect();
    assert_eq!(times, vec![0.0, 2.0, 6.0]);
    assert_eq!(s.chaos.seed, 4);
    assert!(s.chaos.is_transparent(), "switches alone are not network faults");
}

#[test]
fn chaos_faults_are_validated_with_their_scenario_path() {
    expect_field(plus("[chaos]\n[[chaos.fault]]\nkind = \"loss\"\nrate = -0.1"), "chaos.fault[0].rate", "probability");
    expect_field(
        plus("[chaos]\n[[chaos.fault]]\nkind = \"partition\"\nagents = [4]"),
        "chaos.fault[0].agents",
        "robot 4",
    );
    let s = plus("[chaos]\nseed = 9\n[[chaos.fault]]\nkind = \"delay\"\nfixed_ms = 20\n").unwrap();
    assert!(!s.chaos.is_transparent());
    expect_field(
        with("record_every_s = 0.01", "record_every_s = 0.01\nneighbour_timeout_s = 0"),
        "simulation.neighbour_timeout_s",
        "",
    );
}

#[test]
fn implausible_magnitudes_are_refused_with_field_value_and_limit() {
    // The issue's inputs: gains, masses and weights of 1e308, dt of 1e-300.
    expect_field(with("k1 = [39.0, 48.0]", "k1 = [1e308, 1e308]"), "gains.k1[0]", "plausible limit");
    expect_field(with("m1 = 1.4", "m1 = 1e308"), "robots[0].m1", "1e3");
    expect_field(with("l2 = 2.34", "l2 = 1e5"), "robots[0].l2", "plausible limit");
    expect_field(
        with("{ from = 1, to = 2, weight = 1.0 }", "{ from = 1, to = 2, weight = 1e308 }"),
        "topology.edges[0].weight",
        "plausible range",
    );
    expect_field(with("dt_s = 0.0005", "dt_s = 1e-300"), "simulation.dt_s", "floor");
    expect_field(
        with(
            "dt_s = 0.0005\ncontrol_period_s = 0.001\nrecord_every_s = 0.01",
            "dt_s = 0.000001\ncontrol_period_s = 0.1\nrecord_every_s = 0.1",
        ),
        "simulation.dt_s",
        "plant steps per control period",
    );
    expect_field(with("q0 = [0.5, -0.5]", "q0 = [1e9, -0.5]"), "robots[0].q0[0]", "plausible range");
    expect_field(
        with("theta_hat0 = [30.0, 4.0, 4.0, 6.0, 2.0]", "theta_hat0 = [3e7, 4.0, 4.0, 6.0, 2.0]"),
        "robots[0].theta_hat0[0]",
        "plausible range",
    );
    expect_field(with("robots = [1, 2]", "robots = [1, 2]\nb = 1e9"), "tracking.tenders[0].b", "plausible limit");
    expect_field(
        with("[tracking]", "[plant]\ntorque_limit = [1e300, 1.0]\n\n[tracking]"),
        "plant.torque_limit[0]",
        "1e6",
    );
    // Values at the edge of the ranges are fine.
    assert!(with("k1 = [39.0, 48.0]", "k1 = [1e6, 48.0]").is_ok());
    assert!(with("dt_s = 0.0005", "dt_s = 0.000001").is_ok());
}

#[test]
fn too_many_robots_or_a_huge_file_are_refused_before_anything_is_built() {
    let big = " ".repeat(formation_core::scenario::bounds::MAX_SCENARIO_BYTES + 1);
    let e = Scenario::from_toml(&big).unwrap_err();
    assert!(e.to_string().contains("at most"), "{e}");
    let text =
        toml::to_string(&formation_core::scenario::generate(formation_core::scenario::bounds::MAX_ROBOTS + 1, 1.0))
            .unwrap();
    expect_field(Scenario::from_toml(&text), "robots", "at most 32768");
}

#[test]
fn the_actuator_watchdog_is_refused_shorter_than_a_period_or_with_a_pushing_brake() {
    let plant = |body: &str| with("[tracking]", &format!("[plant]\n{body}\n\n[tracking]"));
    expect_field(plant("actuator_watchdog_s = 0.0005"), "plant.actuator_watchdog_s", "shorter than the control period");
    expect_field(plant("actuator_watchdog_s = -1.0"), "plant.actuator_watchdog_s", "positive");
    expect_field(plant("actuator_watchdog_s = nan"), "plant.actuator_watchdog_s", "finite");
    expect_field(plant("brake_damping = [10.0, -1.0]"), "plant.brake_damping[1]", "cannot push");
    expect_field(plant("brake_damping = [1e300, 1.0]"), "plant.brake_damping[0]", "1e6");
    let s = plant("actuator_watchdog_s = 0.02\nbrake_damping = [5.0, 7.0]").unwrap();
    assert_eq!((s.watchdog.after_s, s.watchdog.damping.as_slice()), (0.02, &[5.0, 7.0][..]));
    let d = with("[tracking]", "[tracking]").unwrap();
    assert_eq!(d.watchdog.after_s, 0.005, "default: 5 ms (docs/timing.md \"Real-time safety\")");
    assert_eq!(d.watchdog.damping.as_slice(), &[50.0, 50.0]);
    assert_eq!((d.watchdog.missed_ticks, d.watchdog.stop_after_s), (0, 5.0), "no missed-ticks limit by default");
}

#[test]
fn the_reflex_limits_are_in_faults_and_refused_out_of_range_naming_the_field() {
    let faults = |body: &str| with("[tracking]", &format!("[faults]\n{body}\n\n[tracking]"));
    let s = faults("max_command_age_s = 0.003\nmax_missed_ticks = 7\nreflex_stop_s = 2.5").unwrap();
    assert_eq!((s.watchdog.after_s, s.watchdog.missed_ticks, s.watchdog.stop_after_s), (0.003, 7, 2.5));
    assert_eq!(faults("max_missed_ticks = 0").unwrap().watchdog.missed_ticks, 0, "0: no such limit");
    expect_field(faults("max_command_age_s = 0.0005"), "faults.max_command_age_s", "shorter than the control period");
    expect_field(faults("max_command_age_s = -1.0"), "faults.max_command_age_s", "positive");
    expect_field(faults("max_missed_ticks = 10000000"), "faults.max_missed_ticks", "limit");
    expect_field(faults("reflex_stop_s = 0.0"), "faults.reflex_stop_s", "positive");
    expect_field(faults("reflex_stop_s = 1e9"), "faults.reflex_stop_s", "plausible limit");
    // The older name of the age limit is still read, but not beside the new one.
    let both =
        with("[tracking]", "[plant]\nactuator_watchdog_s = 0.02\n\n[faults]\nmax_command_age_s = 0.02\n\n[tracking]");
    expect_field(both, "plant.actuator_watchdog_s", "older name");
    // At 100 Hz the 5 ms default is one control period: a torque for the previous tick is
    // never too old.
    let slow = with("control_period_s = 0.001", "control_period_s = 0.01").unwrap();
    assert_eq!(slow.watchdog.after_s, 0.01);
}

#[test]
fn the_agents_stale_measurement_timeout_defaults_to_a_tenth_of_a_second_and_is_refused_below_two_periods() {
    let faults = |body: &str| with("[tracking]", &format!("[faults]\n{body}\n\n[tracking]"));
    expect_field(faults("stale_measurement_s = 0.0015"), "faults.stale_measurement_s", "two control periods");
    expect_field(faults("stale_measurement_s = 0.0"), "faults.stale_measurement_s", "positive");
    expect_field(faults("stale_measurement_s = inf"), "faults.stale_measurement_s", "finite");
    expect_field(faults("stale_measurement_s = 1e9"), "faults.stale_measurement_s", "plausible limit");
    assert_eq!(faults("stale_measurement_s = 0.002").unwrap().stale_measurement_s, 0.002);
    assert_eq!(with("[tracking]", "[tracking]").unwrap().stale_measurement_s, 0.1, "default: 0.1 s");
    let p = with("[tracking]", "[plant]\nactuator_watchdog_s = 0.2\n\n[tracking]").unwrap();
    assert_eq!(p.stale_measurement_s, 0.1, "no longer follows the plant's age limit");
}

#[test]
fn the_saturation_option_needs_a_torque_limit_and_a_known_value() {
    let freeze = "gamma = [3.0, 3.0, 3.0, 3.0, 3.0]\nsaturation = \"freeze\"";
    expect_field(with("gamma = [3.0, 3.0, 3.0, 3.0, 3.0]", freeze), "gains.saturation", "plant.torque_limit");
    let odd = "gamma = [3.0, 3.0, 3.0, 3.0, 3.0]\nsaturation = \"clip\"";
    expect_field(with("gamma = [3.0, 3.0, 3.0, 3.0, 3.0]", odd), "gains.saturation", "\"clip\" is not");
    let s = Scenario::from_toml(&format!(
        "{}\n[plant]\ntorque_limit = [200.0, 100.0]\n",
        BASE.replacen("gamma = [3.0, 3.0, 3.0, 3.0, 3.0]", freeze, 1)
    ))
    .unwrap();
    assert!(s.robots.iter().all(|r| r.gains.freeze_at == Some(nalgebra::Vector2::new(200.0, 100.0))));
    // The default integrates always (the paper's law).
    assert!(Scenario::from_toml(BASE).unwrap().robots.iter().all(|r| r.gains.freeze_at.is_none()));
}
