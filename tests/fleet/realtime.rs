//! The real-time fleet keeps the wall-clock pace and reports its latency and deadline misses;
//! its control outcome is measured against the in-process run and printed.
//!
//! FINDING (docs/timing.md, issue notes): on this 2-core machine the 12-process fleet
//! misses many ticks when a tick has little wall time (at rate 5, 2 ms a tick: ~30 % on a quiet
//! day, over half on a busy one, 2026-12-16), and this high-gain law does not survive torques
//! held that long: the run diverges. So the test runs the 100 Hz scenario at the wall clock
//! (10 ms a tick) and asserts the timing model (pace, accounting, no non-finite torque reaching
//! the plant, a finite run); the formation figure is printed for the record.

use fleet_tests::{Fleet, fleet_sim_metrics, wait_until};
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
    // Real time with no topology flag (issue 32, item 1): one agent host of the 8 robots,
    // batched, the simulator as the router.
    assert_eq!(fl["batches"]["hosts"], 1, "{}", fl["batches"]);
    assert!(f.stderr().contains("the simulator as the router"), "{}", f.stderr());
    // Pace: 1200 ticks of 10 ms = 12 s; the plant keeps the wall clock within 3 % while it
    // runs. A stall of the plant loop longer than 50 ms of plant time (the machine starved
    // it) is not caught up in a burst; its wall time is counted apart.
    // The plant never runs ahead of the wall clock (exact: it waits for each tick's end), and a
    // machine that starves it makes it fall behind, which `fleet net-bench` measures against
    // `fleet hiccup`'s floor; here only a gross slip is refused (issue 31: ±3 % failed a CI
    // run on a loaded machine).
    let tps = fl["ticks_per_running_second"].as_f64().unwrap();
    assert!((100.0 * 0.9..=100.0 * 1.01).contains(&tps), "real-time pace {tps} ticks/s, expected 100");
    let stalled = fl["stalls"]["wall_s"].as_f64().unwrap();
    let wall = m["wall_time_s"].as_f64().unwrap();
    // The settled start (`--settle-s`, 0.5 s = 50 ticks): paced, never faster than the wall
    // clock; longer only by the torques it waited for, which the pace does not count.
    let settle = &fl["settle"];
    assert_eq!(settle["ticks"], 50, "{settle}");
    let settle_wall = settle["wall_s"].as_f64().unwrap();
    assert!(settle_wall >= 0.48, "50 ticks of 10 ms settled in {settle_wall} s: faster than the wall clock");
    let waited = (settle_wall - 0.5).max(0.0);
    let paced = wall - stalled - waited;
    assert!(
        (12.0 - 0.05..=12.0 * 1.1).contains(&paced),
        "wall time {wall} s with {stalled} s of stalls and {waited} s waited while settling: {paced} s, expected 12 s \
         (never less; at most 10 % more)"
    );
    // Accounting: the torques that came and the robot-ticks that went without. At 100 Hz the
    // fleet answers in time: measured 2026-12-22, 0 of 9600 robot-ticks missing on a quiet
    // machine and 62 (0.65 %) beside two busy loops; the bound, 5 %, tells a working fleet
    // from one whose torques do not come (the sum of misses could not exceed 8 × 1200 anyway).
    let lat = &fl["sensor_to_torque_latency_us"];
    assert!(lat["samples"].as_u64().unwrap() > 0 && lat["p50"].as_u64().unwrap() > 0);
    let missing = fl["missing_torques"].as_u64().unwrap();
    let misses = fl["deadline_misses"].as_u64().unwrap();
    assert!(missing >= misses && missing <= 8 * misses, "{missing} robot-ticks missing in {misses} ticks missed");
    assert!((missing as f64) < 0.05 * 8.0 * 1200.0, "{missing} of 9600 robot-ticks without their torque");

    let (reference, _) = fleet_sim_metrics("realtime-inprocess", &[scenario, "--horizon", "12"]);
    println!(
        "realtime x1 (100 Hz, 12 s): formation error at T {} (in-process {}); deadline misses {} of 1200 ticks, {} robot-ticks \
         missing; latency p50 {} µs p99 {} µs max {} µs; dropped non-finite torques {}; stalls {}; watchdog {}",
        m["formation_error_final"],
        reference["formation_error_final"],
        fl["deadline_misses"],
        missing,
        lat["p50"],
        lat["p99"],
        lat["max"],
        fl["dropped_torques"],
        fl["stalls"],
        fl["watchdog"]
    );
    // The objective, not only finite numbers: the error at 12 s within 1.5× the in-process
    // run's (measured 1.003× on a quiet machine, 1.001× beside two busy loops, 2026-12-22).
    let (got, want) =
        (m["formation_error_final"].as_f64().unwrap(), reference["formation_error_final"].as_f64().unwrap());
    assert!(got.is_finite() && got < 1.5 * want, "the formation at 12 s: {got}, in process {want}");
    // The scenario itself forms: in process over its full 60 s, below 1e-3.
    let (full, _) = fleet_sim_metrics("realtime-inprocess-full", &[scenario]);
    assert!(
        full["formation_error_final"].as_f64().unwrap() < 1e-3,
        "in process at 60 s: {}",
        full["formation_error_final"]
    );
}

/// Real time with one agent host of the 8 robots and batched ticks (issue 13): four messages a
/// tick through the router instead of 32. The 250 Hz scenario (4 ms a tick), 12 s at the wall
/// clock: the highest rate at which the measurements held the formation with margin
/// (BENCHMARKS.md "Batched ticks": 0.04 % of the ticks missing a torque at 250 Hz, 1-2 % at
/// 1 kHz). Asserts the pace, that the hot path went batched, and the formation objective: the
/// error at 12 s within 1.5× the in-process run's.
#[test]
fn realtime_batched_agent_host_at_250_hz_holds_the_formation() {
    let scenario = "scenarios/test/h1-250hz.toml";
    let args = ["--mode", "realtime", "--rate", "1", "--horizon", "12", "--agents-per-process", "8", "--no-figures"];
    let mut f = Fleet::start("rt-batched", scenario, &args);
    let st = f.wait(Duration::from_secs(120));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    let tps = fl["ticks_per_running_second"].as_f64().unwrap();
    assert!((250.0 * 0.9..=250.0 * 1.01).contains(&tps), "real-time pace {tps} ticks/s, expected 250");
    let (b, ticks) = (&fl["batches"], m["ticks"].as_u64().unwrap());
    assert_eq!(ticks, 3000);
    assert_eq!(b["sensor_batches_sent"].as_u64(), Some(ticks + 1), "one sensor batch a tick: {b}");
    assert!(b["commands_in_torque_batches"].as_u64().unwrap() > 0, "{b}");
    assert_eq!(fl["dropped_torques"], 0, "{fl}");
    let (reference, _) = fleet_sim_metrics("rt-batched-inprocess", &[scenario, "--horizon", "12"]);
    let (got, want) =
        (m["formation_error_final"].as_f64().unwrap(), reference["formation_error_final"].as_f64().unwrap());
    let lat = &fl["sensor_to_torque_latency_us"];
    println!(
        "batched host, 250 Hz, 12 s: formation error {got} (in process {want}); {} of {ticks} ticks missing a torque; \
         sensor→torque p50 {} µs p99 {} µs",
        fl["deadline_misses"], lat["p50"], lat["p99"]
    );
    assert!(got.is_finite() && got < 1.5 * want, "the formation at 12 s: {got}, in process {want}");
}

/// Real time survives pauses of its own processes (issue 16, item 5), the list: the
/// simulator stopped for 1 s, agent 3 for 5 s, the chaos proxy for 5 s, then the simulator
/// for 5 s (SIGSTOP / SIGCONT). Before the watchdog the plant held agent 3's torque through its
/// pause and diverged (q = NaN at 17.6 s, 2026-12-16); now the run ends finite and `ok`, the
/// simulator resumed at the wall clock after each stop (stalls of ~1 s and ~5 s, no burst),
/// the watchdog braked robot 3 while its agent was stopped (the torques it sent for old
/// measurements when it woke are refused: a unit test of `PlantTick`, and counted here as
/// `stale_torques`), and each stop of the simulator made every agent command its robot's brake.
/// Agent 3 wakes to its queued samples: they are stale on arrival, and only its s̄ takes them
/// in. The formation pays for the outages (measured 2026-12-21, 40 s run: error 0.26 before
/// them, up to 3.2 while agent 3 and then the proxy are stopped, 0.53 at 20 s, 0.36 at 30 s,
/// 0.17 at 40 s; fault-free 0.2 at 10 s): asserted at 30 s against a tenth of the initial 8.77.
#[test]
fn realtime_fleet_survives_pauses_of_its_own_processes() {
    let scenario = "scenarios/test/h1-100hz.toml";
    let mut f =
        // A process per robot (agent 3 is paused alone), through `fleet router` (the proxy's
        // pause must not stop the router): the topology of issue 16.
        Fleet::start(
            "rt-pauses",
            scenario,
            &["--mode", "realtime", "--rate", "1", "--horizon", "30", "--no-figures", "--agents-per-process", "1"],
        );
    // Early, so that the formation has 6 s of sim time to recover from the proxy's stop.
    pause(&f, "simulator", None, 2.0, 1.0);
    let agent3_stopped_s = pause(&f, "agent", Some(3), 3.0, 5.0);
    pause(&f, "chaos", None, 8.5, 5.0);
    pause(&f, "simulator", None, 14.0, 5.0);
    let st = f.wait(Duration::from_secs(120));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    let (wd, stalls) = (&fl["watchdog"], &fl["stalls"]);
    println!(
        "pauses (sim 1 s, agent 3 5 s, proxy 5 s, sim 5 s): outcome {}, formation error at T {} (initial {}); stalls {stalls}; \
         watchdog {wd}; deadline misses {}; agents' brakes {}",
        m["outcome"],
        m["formation_error_final"],
        m["formation_error_initial"],
        fl["deadline_misses"],
        fl["agent_brakes"]
    );
    assert_eq!(m["outcome"], "ok", "{}", m["divergence"]);
    let (fin, init) = (m["formation_error_final"].as_f64().unwrap(), m["formation_error_initial"].as_f64().unwrap());
    assert!(fin.is_finite() && fin < init / 10.0, "formation error {fin} at T against {init} at 0");
    // The simulator's 1 s and 5 s stops: a stall each, resumed, not caught up.
    assert!(stalls["count"].as_u64().unwrap() >= 2, "{stalls}");
    let stalled = stalls["wall_s"].as_f64().unwrap();
    assert!(stalled > 5.6, "the simulator's 1 s and 5 s stops: {stalled} s of stalls");
    // Agent 3's 5 s stop: robot 3 braked for the ticks of 10 ms its agent was stopped (as
    // measured here), less the reflex's age limit (5 ms, one tick at 100 Hz), and until its
    // first fresh torque after waking (measured 498 for 495 expected with the former 5-tick
    // limit, 2026-12-22); its backlog for old measurements refused.
    assert_eq!(wd["after_ticks"], 1);
    let braked3 = wd["braked_ticks"][2].as_u64().unwrap() as f64;
    let expected = agent3_stopped_s * 100.0 - 1.0;
    assert!(
        braked3 >= 0.9 * expected && braked3 <= 1.3 * expected,
        "robot 3 braked {braked3} ticks for its agent's {agent3_stopped_s:.3} s stop ({expected:.0} expected)"
    );
    assert!(wd["engaged"][2].as_u64().unwrap() >= 1);
    // Each stop of the simulator left every agent without a new measurement for 10 and 50
    // times `faults.stale_measurement_s` (0.1 s): each commanded its robot's brake (issue 16,
    // item 5), the resumed plant took it, and the agent's next torque released it.
    let agents = m["agents"].as_array().expect("every agent's counters");
    assert_eq!(agents.len(), 8);
    for a in agents {
        let c = &a["counters"];
        assert!(c["safe_stops"].as_u64().unwrap() >= 2, "agent {}: {c}", a["id"]);
        assert!(c["brake_commands"].as_u64().unwrap() >= c["safe_stops"].as_u64().unwrap(), "agent {}: {c}", a["id"]);
    }
    let brakes = &fl["agent_brakes"];
    assert_eq!(brakes["stale_measurement_s"], 0.1);
    let taken: Vec<u64> = brakes["commands"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect();
    assert!(taken.iter().all(|&c| c >= 1), "the plant took every robot's brake: {brakes}");
    // Agent 3 woke to ~500 queued samples: stale on arrival by their Zenoh timestamps, skipped
    // (before: it stepped the law through them, sent ~500 torques the plant refused, and
    // its θ̂ jumped 12-fold; once the plant went to NaN 0.3 s later). `stale_torques` is not a
    // measure of it: on a loaded machine the watchdog refuses late torques of every robot
    // (242 with two fleets and a build on 2 cores, 6 on its own).
    let a3 = &agents.iter().find(|a| a["id"] == 3).expect("agent 3")["counters"];
    assert!(a3["stale_on_arrival"].as_u64().unwrap() >= 200, "agent 3: {a3}");
}

/// Real time (issue 16): kill -9 of agent 3 once the run passes 5 s, `--restart on-failure`:
/// the watchdog brakes robot 3 while its agent is down, the restarted agent resumes from its
/// checkpoint and takes the sample of the tick under way (more than a second ahead of tick 0),
/// and the run ends `ok` with the formation error near the fault-free one at 60 s (measured
/// 2.6e-4, below 1e-3 from 57.3 s; fault-free real time 1.7e-4 at 60 s). In real time the
/// error at T depends on the machine's pauses: a fresh-clone CI run on 2026-12-17, nothing
/// else running, ended at 7.8e-3 after the actuator watchdog braked 7 of the 8 robots (53 ticks
/// in all: the machine stood still, not the restart). The bound asserted, 2e-2, still tells a
/// resumed controller from a cold one (0.3-0.4 in lockstep) and from a diverged run.
#[test]
fn realtime_fleet_restarts_a_killed_agent_from_its_checkpoint() {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    let scenario = "scenarios/test/h1-100hz.toml";
    let mut f = Fleet::start(
        "rt-kill",
        scenario,
        &["--mode", "realtime", "--rate", "1", "--restart", "on-failure", "--no-figures", "--agents-per-process", "1"],
    );
    wait_until(Duration::from_secs(60), "sim time to pass 5 s", || f.sim_time().filter(|&t| t > 5.0));
    kill(Pid::from_raw(f.child_pid("agent", Some(3))), Signal::SIGKILL).unwrap();
    let st = f.wait(Duration::from_secs(180));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    println!(
        "real time, agent 3 killed: outcome {}, error at T {}; restarts {}; controller loss {}; watchdog {}; recovered from {}",
        m["outcome"],
        m["formation_error_final"],
        fl["restarts"]["events"],
        fl["controller_loss"],
        fl["watchdog"],
        m["agents"][2]["recovered_from"]
    );
    assert_eq!(m["outcome"], "ok", "{}", m["divergence"]);
    assert_eq!(fl["restarts"]["per_process"]["agent-3"], 1);
    assert_eq!(
        (fl["controller_loss"]["losses"][2].as_u64(), fl["controller_loss"]["returns"][2].as_u64()),
        (Some(1), Some(1))
    );
    assert!(
        m["agents"][2]["recovered_from"].as_u64().is_some_and(|k| k >= 400),
        "agent 3 resumed from a checkpoint after 4 s"
    );
    assert!(fl["watchdog"]["engaged"][2].as_u64().unwrap() >= 1, "robot 3 braked while its agent was down");
    // The ticks robot 3 ran without its controller are counted (issue 31: 0 with losses 1),
    // and none of the others'.
    let lost: Vec<u64> =
        fl["controller_loss"]["lost_ticks"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect();
    assert!(lost[2] > 0, "robot 3's ticks without a controller: {lost:?}");
    assert!(lost.iter().enumerate().all(|(i, &l)| i == 2 || l == 0), "{lost:?}");
    // The objective: a resumed controller finishes near the fault-free run (measured 2.6e-4
    // and 4.8e-4; fault-free real time 1.7e-4), a cold one far from it (0.3-0.4 in lockstep).
    // A machine that stood still brakes robots whose agents never died (a CI run on
    // 2026-12-17: 7 of 8 braked, 53 ticks, 7.8e-3 at T); only then is the bound 2e-2.
    let fin = m["formation_error_final"].as_f64().unwrap();
    let others_braked: u64 = fl["watchdog"]["braked_ticks"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 2)
        .map(|(_, b)| b.as_u64().unwrap())
        .sum();
    let bound = if others_braked == 0 { 5e-3 } else { 2e-2 };
    assert!(fin < bound, "formation error {fin} at 60 s (bound {bound}: other robots braked {others_braked} ticks)");
}

/// Real time by default (issue 32, item 1): `fleet up --mode realtime` with no topology flag
/// runs one agent host of the 8 robots and the simulator as the router, and metrics.json says
/// so (`fleet.topology`). Its process faults: the host paused (SIGSTOP) for 2 s at 3 s, and
/// every robot is braked for those ticks by the reflex, then released by its next fresh torque;
/// the host killed (SIGKILL) at 10 s under `--restart on-failure`, and it comes back from its
/// robots' checkpoints and takes the tick under way; the simulator, the router too, paused for
/// 2 s at 16 s: one stall resumed at the wall clock, the host's session carries on, each robot
/// commanded its brake. The run ends `ok` with the formation error at T below a tenth of the
/// initial. There is no router failover in this topology: the router dies with the plant,
/// which ends any run (`--routers 2` is the failover topology, tested below).
#[test]
fn the_realtime_default_survives_pauses_and_a_kill_of_its_agent_host_and_a_pause_of_its_router() {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    let args = ["--mode", "realtime", "--rate", "1", "--horizon", "30", "--restart", "on-failure", "--no-figures"];
    let mut f = Fleet::start("rt-default-faults", "scenarios/test/h1-100hz.toml", &args);
    let host_stopped_s = pause(&f, "agent", None, 3.0, 2.0);
    wait_until(Duration::from_secs(60), "sim time to pass 10 s", || f.sim_time().filter(|&t| t > 10.0));
    kill(Pid::from_raw(f.child_pid("agent", None)), Signal::SIGKILL).unwrap();
    // The restarted host's pid differs: found afresh for the router's pause.
    pause(&f, "simulator", None, 16.0, 2.0);
    let st = f.wait(Duration::from_secs(180));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    println!(
        "real-time default, host paused 2 s, killed, simulator paused 2 s: outcome {}, error at T {} (initial {}); \
         topology {}; restarts {}; controller loss {}; watchdog {}; stalls {}",
        m["outcome"],
        m["formation_error_final"],
        m["formation_error_initial"],
        fl["topology"],
        fl["restarts"]["events"],
        fl["controller_loss"],
        fl["watchdog"],
        fl["stalls"]
    );
    let topo = &fl["topology"];
    assert_eq!(
        (&topo["agents_per_process"], &topo["router"], &topo["wire"], &topo["chosen_by"]),
        (
            &serde_json::json!(8),
            &serde_json::json!("simulator"),
            &serde_json::json!("batched"),
            &serde_json::json!("real-time default")
        ),
        "{topo}"
    );
    assert_eq!(m["outcome"], "ok", "{}", m["divergence"]);
    let (fin, init) = (m["formation_error_final"].as_f64().unwrap(), m["formation_error_initial"].as_f64().unwrap());
    assert!(fin.is_finite() && fin < init / 10.0, "formation error {fin} at T against {init} at 0");
    // The host's pause: every robot braked for about its 200 ticks of 10 ms (less the reflex's
    // one-tick age limit, plus the ticks to its first fresh torque), and released.
    let wd = &fl["watchdog"];
    let expected = host_stopped_s * 100.0 - 1.0;
    for r in 0..8 {
        let braked = wd["braked_ticks"][r].as_u64().unwrap() as f64;
        assert!(
            braked >= 0.9 * expected,
            "robot {} braked {braked} ticks for its host's {host_stopped_s:.3} s stop",
            r + 1
        );
        assert!(wd["engaged"][r].as_u64().unwrap() >= 2, "robot {}: the pause and the kill: {wd}", r + 1);
    }
    // The kill: one restart of the host, every robot's controller lost once and back once,
    // each resumed from a checkpoint taken after the pause.
    assert_eq!(fl["restarts"]["per_process"]["agent-1-8"], 1, "{}", fl["restarts"]);
    assert_eq!(
        fl["controller_loss"]["losses"],
        serde_json::json!([1, 1, 1, 1, 1, 1, 1, 1]),
        "{}",
        fl["controller_loss"]
    );
    assert_eq!(
        fl["controller_loss"]["returns"],
        serde_json::json!([1, 1, 1, 1, 1, 1, 1, 1]),
        "{}",
        fl["controller_loss"]
    );
    let agents = m["agents"].as_array().expect("every agent's counters");
    assert_eq!(agents.len(), 8);
    for a in agents {
        assert!(
            a["recovered_from"].as_u64().is_some_and(|k| k >= 500),
            "agent {} resumed from {}",
            a["id"],
            a["recovered_from"]
        );
    }
    // The simulator's (and router's) pause: a stall resumed, and every agent's brake command
    // for the measurement that stopped coming (faults.stale_measurement_s, 0.1 s).
    assert!(fl["stalls"]["count"].as_u64().unwrap() >= 1, "{}", fl["stalls"]);
    assert!(fl["stalls"]["wall_s"].as_f64().unwrap() > 1.5, "{}", fl["stalls"]);
    for a in agents {
        assert!(a["counters"]["safe_stops"].as_u64().unwrap() >= 1, "agent {}: {}", a["id"], a["counters"]);
    }
}

/// Real time with `--routers 2` (issue 16, item 4): kill -9 of router 1 once the run passes
/// 4 s. Every process moves to router 2 and the run goes on at the wall clock: no agent is
/// counted lost (the liveliness grace), router 1 is restarted, the run ends `ok`. What the
/// failover costs is the torques lost in flight, printed beside the run's own misses
/// (measured 2026-12-17: 30 torques, about 4 ticks of the 8 robots, against 1523 missing in an
/// undisturbed 20 s run on that noisy day: the machine's pauses cost more than the failover).
#[test]
fn realtime_fleet_carries_on_through_the_second_router() {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    let scenario = "scenarios/test/h1-100hz.toml";
    let args = ["--mode", "realtime", "--rate", "1", "--horizon", "12", "--routers", "2", "--no-figures"];
    let mut f = Fleet::start("rt-router-failover", scenario, &args);
    let eps = f.endpoints();
    wait_until(Duration::from_secs(60), "sim time to pass 4 s", || f.sim_time().filter(|&t| t > 4.0));
    kill(Pid::from_raw(f.router_pid(&eps[0])), Signal::SIGKILL).unwrap();
    let st = f.wait(Duration::from_secs(120));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    let lat = &fl["sensor_to_torque_latency_us"];
    println!(
        "router 1 killed at 4 s: {} of {} torques answered, {} missing, {} deadline misses; error at T {}",
        lat["samples"],
        8 * 1200,
        fl["missing_torques"],
        fl["deadline_misses"],
        m["formation_error_final"]
    );
    assert_eq!(m["outcome"], "ok", "{}", m["divergence"]);
    assert_eq!(fl["restarts"]["per_process"]["router-1"], 1, "{}", fl["restarts"]);
    assert_eq!(fl["controller_loss"]["losses"], serde_json::json!([0, 0, 0, 0, 0, 0, 0, 0]), "a failover is no loss");
    let fin = m["formation_error_final"].as_f64().unwrap();
    assert!(fin.is_finite() && fin < m["formation_error_initial"].as_f64().unwrap() / 10.0, "error at T {fin}");
}

/// Real time, planned process faults (`[[process]]` in a `--chaos` plan): agent 3 crashes at
/// 2 s for 1 s and the simulator is paused for 1 s at 4 s. The requests go out at their ticks
/// without holding them: robot 3 runs about 100 ticks of 10 ms without its controller (braked),
/// its agent is started again from its checkpoint, the simulator's stop is one stall resumed at
/// the wall clock, and the run ends `ok` with every fault in metrics.json.
#[test]
fn realtime_fleet_carries_out_its_planned_process_faults() {
    let plan = fleet_tests::out_dir("rt-planned-plan").join("plan.toml");
    std::fs::write(
        &plan,
        "[[process]]\naction = \"crash\"\nprocess = \"agent/3\"\nat_s = 2.0\nfor_s = 1.0\n\
         [[process]]\naction = \"pause\"\nprocess = \"simulator\"\nat_s = 4.0\nfor_s = 1.0\n",
    )
    .unwrap();
    let args = [
        "--mode",
        "realtime",
        "--rate",
        "1",
        "--horizon",
        "8",
        "--no-figures",
        "--agents-per-process",
        "1",
        "--chaos",
        plan.to_str().unwrap(),
    ];
    let mut f = Fleet::start("rt-planned", "scenarios/test/h1-100hz.toml", &args);
    let st = f.wait(Duration::from_secs(120));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    println!(
        "planned in real time: {}; controller loss {}; stalls {}",
        fl["planned"], fl["controller_loss"], fl["stalls"]
    );
    assert_eq!(m["outcome"], "ok", "{}", m["divergence"]);
    assert!(m["formation_error_final"].as_f64().unwrap().is_finite());
    let actions: Vec<&str> = fl["planned"].as_array().unwrap().iter().map(|e| e["action"].as_str().unwrap()).collect();
    assert_eq!(actions, ["crash", "start", "pause"]);
    let lost = fl["controller_loss"]["lost_ticks"][2].as_u64().unwrap();
    let braked = fl["watchdog"]["braked_ticks"][2].as_u64().unwrap();
    assert!((60..=200).contains(&braked), "robot 3 braked {braked} ticks over its 1 s outage (lost {lost})");
    assert_eq!(fl["controller_loss"]["returns"][2], 1);
    assert_eq!(fl["restarts"]["total"], 0, "a planned crash is not a failure");
    assert!(m["agents"][2]["recovered_from"].is_u64(), "resumed from a checkpoint");
    assert!(fl["stalls"]["count"].as_u64().unwrap() >= 1, "{}", fl["stalls"]);
}

/// Real time on an overloaded machine (issue 32, item 4): the paper's H1 / G1 scenario at 1 kHz
/// and rate 2 (0.5 ms of wall time a tick) beside four busy loops on the 2 cores. Before the
/// reflex this run diverged (t = 11.07 s, robot 2, q̇ = -1.0e9 rad/s, exit 3, with 17.6 % of the
/// ticks missing a torque: the plant held torques up to 50 ms old). Now a robot whose torques
/// come too late is braked, and a fleet that stands braked ends `reflex` (exit 4): the run ends
/// `ok` or `reflex`, never `diverged`, while the undisturbed law (in process) converges there.
/// A `reflex` run keeps its outputs: the figures, trajectory.csv up to its end, and why.
#[test]
fn an_overloaded_realtime_fleet_ends_ok_or_in_reflex_never_diverged() {
    use fleet_tests::Reaped;
    let scenario = "scenarios/paper/h1-g1-ft.toml";
    let (reference, _) = fleet_sim_metrics("rt-overload-inprocess", &[scenario, "--horizon", "20"]);
    assert_eq!(reference["outcome"], "ok", "the undisturbed law at 20 s");
    let busy: Vec<Reaped> =
        (0..4).map(|_| Reaped::spawn(std::process::Command::new("sh").args(["-c", "while :; do :; done"]))).collect();
    let mut f = Fleet::start("rt-overload", scenario, &["--mode", "realtime", "--rate", "2", "--horizon", "20"]);
    let st = f.wait(Duration::from_secs(240));
    drop(busy);
    let m = f.metrics();
    let fl = &m["fleet"];
    let wd = &fl["watchdog"];
    println!(
        "overloaded, 1 kHz at rate 2 beside 4 busy loops: outcome {} at {} s (exit {:?}); {} of {} ticks missed a torque; \
         reflex {wd}; error at the end {}",
        m["outcome"],
        m["ended_at_s"],
        st.code(),
        fl["deadline_misses"],
        m["ticks"],
        m["formation_error_final"]
    );
    assert_ne!(m["outcome"], "diverged", "{}: {}", m["divergence"], f.stderr());
    match m["outcome"].as_str() {
        Some("ok") => assert!(st.success(), "{}", f.stderr()),
        Some("reflex") => {
            assert_eq!(st.code(), Some(4), "a reflex stop exits 4: {}", f.stderr());
            assert!(f.stderr().contains("REFLEX"), "{}", f.stderr());
            assert!(m["reflex"].as_str().is_some_and(|r| r.contains("braked")), "{}", m["reflex"]);
            let report = std::fs::read_to_string(f.out.join("report.md")).unwrap();
            assert!(report.contains("Outcome: REFLEX"), "{report}");
            assert!(f.out.join("formation_error.png").exists(), "a reflex run keeps its figures");
            let braked: u64 = wd["braked_ticks"].as_array().unwrap().iter().map(|b| b.as_u64().unwrap()).sum();
            assert!(braked > 0, "{wd}");
        }
        other => panic!("outcome {other:?}: {}", f.stderr()),
    }
    // Every state the plant recorded is finite (a braked arm, never a runaway); the last row
    // has no torque (the state at the end), so only q and q̇ are read.
    let (header, rows) = fleet_tests::read_csv(&f.out.join("trajectory.csv"));
    let states: Vec<usize> =
        (0..header.len()).filter(|&c| header[c].starts_with('q') || header[c].starts_with("dq")).collect();
    assert_eq!(states.len(), 4 * 8, "{header:?}");
    assert!(rows.iter().all(|r| states.iter().all(|&c| r[c].is_finite())), "a non-finite state in trajectory.csv");
}

/// Once the fleet's sim time passes `after_t`, stops `program` (the agent `--id id`) with
/// SIGSTOP for `secs` of wall time, then SIGCONT; how long it was stopped (s).
fn pause(f: &Fleet, program: &str, id: Option<usize>, after_t: f64, secs: f64) -> f64 {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    wait_until(Duration::from_secs(60), "sim time to pass the pause", || f.sim_time().filter(|&t| t > after_t));
    let pid = Pid::from_raw(f.child_pid(program, id));
    kill(pid, Signal::SIGSTOP).unwrap();
    let stopped = std::time::Instant::now();
    std::thread::sleep(Duration::from_secs_f64(secs));
    kill(pid, Signal::SIGCONT).unwrap();
    stopped.elapsed().as_secs_f64()
}
