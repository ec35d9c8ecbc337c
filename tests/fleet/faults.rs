//! Process faults in lockstep (issue 16): a paused process only slows the run, a killed agent
//! is restarted by `fleet up --restart on-failure` and rejoins, from its checkpoint or cold,
//! while its robot gets `faults.on_controller_loss`.

use fleet_tests::{Fleet, fleet_sim, read_csv, same_trajectory, wait_until};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::time::Duration;

/// SIGSTOP of agent 5 for 5 s mid-run, then SIGCONT: the simulator and the relay wait for a
/// live agent (its liveliness token stays), so the trajectory is exactly the undisturbed
/// in-process run's (the issue measured 2 misses and 5.8e-6 rad off with the 2 s deadline).
#[test]
fn a_paused_agent_only_slows_a_lockstep_run() {
    let scenario = "scenarios/test/switching.toml";
    let mut f = Fleet::start("pause-agent", scenario, &["--record-every", "0.001", "--no-figures"]);
    wait_until(Duration::from_secs(60), "sim time to pass 0.3 s", || f.sim_time().filter(|&t| t > 0.3));
    let pid = Pid::from_raw(f.child_pid("agent", Some(5)));
    kill(pid, Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // The run stands still while agent 5 is paused (the simulator, not paused, answers).
    let held = f.sim_time().expect("the simulator answers while agent 5 is paused");
    std::thread::sleep(Duration::from_secs(3));
    let later = f.sim_time().expect("the simulator answers while agent 5 is paused");
    std::thread::sleep(Duration::from_millis(1500));
    kill(pid, Signal::SIGCONT).unwrap();
    let st = f.wait(Duration::from_secs(120));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    println!("agent 5 paused: sim time {held} s, 3 s later {later} s");
    assert!(held < 3.0, "the run ended before the pause took hold (t = {held} s, horizon 3 s)");
    assert_eq!(held, later, "the run went on without the paused agent");

    let (_, inproc) =
        fleet_sim("pause-agent-inprocess", &[scenario, "--neighbour-data", "previous-tick", "--record-every", "0.001"]);
    assert!(
        same_trajectory(&f.out.join("trajectory.csv"), &inproc.join("trajectory.csv")),
        "a 5 s pause of agent 5 changed the lockstep trajectory"
    );
    let m = f.metrics();
    assert_eq!(m["fleet"]["deadline_misses"], 0);
    assert_eq!(m["fleet"]["controller_loss"]["losses"][4], 0, "a paused agent is not a lost one");
    assert!(m["wall_time_s"].as_f64().unwrap() >= 5.0);
    // The other seven agents had no new measurement for 5 s: in lockstep that is a wait, not
    // a stale measurement, so none commanded its robot's brake.
    let agents = m["agents"].as_array().expect("every agent's counters");
    assert_eq!(agents.len(), 8);
    for a in agents {
        assert_eq!(a["counters"]["brake_commands"], 0, "agent {} braked in lockstep", a["id"]);
    }
    assert_eq!(m["fleet"]["agent_brakes"]["ignored_in_lockstep"], 0);
}

/// Issue 31, bug 1: SIGSTOP of agent 5 for 12 s, past Zenoh's 10 s lease. The router drops
/// its session, so the simulator counts it lost and goes on (its robot braked); on SIGCONT its
/// session and token come back. Before the fix the agent stayed at its old tick, refused every
/// sample of the run as implausible, and the simulator waited its 60 s hang guard on every
/// tick (2 of 2 tries): the run never ended. Now the agent sees from `sim/state` that the run
/// left it behind, rejoins from its checkpoint, and the run ends `ok`.
#[test]
fn an_agent_paused_past_the_lease_rejoins_and_the_lockstep_run_ends() {
    let scenario = "scenarios/chaos/base.toml";
    let horizon = 30.0;
    let mut f = Fleet::start("pause-past-lease", scenario, &["--horizon", "30", "--no-figures"]);
    wait_until(Duration::from_secs(60), "sim time to pass 0.5 s", || f.sim_time().filter(|&t| t > 0.5));
    let pid = Pid::from_raw(f.child_pid("agent", Some(5)));
    kill(pid, Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_secs(12));
    let before = f.sim_time().expect("the simulator answers while agent 5 is paused");
    kill(pid, Signal::SIGCONT).unwrap();
    println!("agent 5 woke at sim time {before} s (horizon {horizon} s)");
    assert!(before < horizon - 5.0, "the run was (nearly) over before agent 5 woke: t = {before} s");
    // Unpaused, the remaining ticks take seconds; 60 s guards each tick when the agent hangs.
    let st = f.wait(Duration::from_secs(180));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let loss = &m["fleet"]["controller_loss"];
    println!("controller loss {loss}; agent 5 {}", m["agents"][4]);
    assert_eq!(m["outcome"], "ok", "{}", m["divergence"]);
    assert_eq!((loss["losses"][4].as_u64(), loss["returns"][4].as_u64()), (Some(1), Some(1)), "{loss}");
    assert!(loss["lost_ticks"][4].as_u64().unwrap() > 0, "robot 5 ran without its controller: {loss}");
    let a5 = m["agents"].as_array().unwrap().iter().find(|a| a["id"] == 5).expect("agent 5 answers at the end");
    assert!(a5["recovered_from"].is_u64(), "agent 5 rejoined from a checkpoint: {a5}");
    let log = std::fs::read_to_string(f.out.join("logs/agent-5.log")).unwrap_or_default();
    assert!(log.contains("rejoining"), "agent 5's log says it rejoined: {log}");
}

/// Runs the chaos base (H4 on G1, 500 Hz) to 35 s with `--restart on-failure` and `extra`,
/// kills agent 3 with SIGKILL once the run passes 5 s, and returns the metrics and the sim
/// time after which the formation error stays below 1e-3.
fn kill_agent_3(name: &str, extra: &[&str]) -> (serde_json::Value, f64) {
    let mut args = vec!["--horizon", "35", "--restart", "on-failure", "--no-figures"];
    args.extend_from_slice(extra);
    let mut f = Fleet::start(name, "scenarios/chaos/base.toml", &args);
    wait_until(Duration::from_secs(120), "sim time to pass 5 s", || f.sim_time().filter(|&t| t > 5.0));
    kill(Pid::from_raw(f.child_pid("agent", Some(3))), Signal::SIGKILL).unwrap();
    let st = f.wait(Duration::from_secs(400));
    assert!(st.success(), "fleet up {name} failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    assert_eq!(fl["restarts"]["total"], 1, "{}", fl["restarts"]);
    assert_eq!(fl["restarts"]["per_process"]["agent-3"], 1);
    assert!(fl["restarts"]["events"][0]["status"].as_str().unwrap().contains("SIGKILL"), "{}", fl["restarts"]);
    let loss = &fl["controller_loss"];
    assert_eq!((loss["losses"][2].as_u64(), loss["returns"][2].as_u64()), (Some(1), Some(1)), "{loss}");
    let lost = loss["lost_ticks"][2].as_u64().unwrap();
    assert!(lost > 0, "robot 3 ran no tick without its controller: {loss}");
    assert_eq!(fl["deadline_misses"], 0, "a dead agent is not waited for, a live one always answered");
    let (head, rows) = read_csv(&f.out.join("trajectory.csv"));
    let col = head.iter().position(|h| h == "formation_error").unwrap();
    let settled = rows.iter().rev().take_while(|r| r[col] < 1e-3).last().map_or(f64::INFINITY, |r| r[0]);
    println!(
        "{name}: agent 3 killed; {lost} ticks without it; recovered from {}; error at T {}, below 1e-3 from {settled} s",
        m["agents"][2]["recovered_from"], m["formation_error_final"]
    );
    (m, settled)
}

/// kill -9 of agent 3 at ~5 s: restarted, it resumes from the newest checkpoint the simulator
/// holds (θ̂, s̄, torque), while robot 3 is braked, and the formation settles as without the
/// fault (fault-free below 1e-3 from 28.2 s; measured with the kill: 28.0 s).
#[test]
fn a_killed_agent_is_restarted_and_resumes_from_its_checkpoint() {
    let (m, settled) = kill_agent_3("kill-checkpoint", &[]);
    assert_eq!(m["fleet"]["controller_loss"]["policy"], "brake", "the default");
    let from = m["agents"][2]["recovered_from"].as_u64().expect("agent 3 resumed from a checkpoint");
    assert!(from >= 2400, "the checkpoint is from just before the kill after 5 s (tick 2500): {from}");
    assert!(settled <= 33.0, "formation error below 1e-3 only from {settled} s");
}

/// The same kill with `--recover cold` and `--on-controller-loss zero`: the agent comes back
/// with θ̂(0) and s̄ = 0 and the run still finishes, but the reset costs the formation: far
/// from settled at 35 s (measured 0.31 rad with hold).
#[test]
fn a_killed_agent_restarted_cold_finishes_the_run_far_from_the_formation() {
    let (m, settled) = kill_agent_3("kill-cold", &["--recover", "cold", "--on-controller-loss", "zero"]);
    assert_eq!(m["fleet"]["controller_loss"]["policy"], "zero");
    assert!(m["agents"][2]["recovered_from"].is_null(), "a cold restart resumes from nothing");
    let fin = m["formation_error_final"].as_f64().unwrap();
    assert!(fin.is_finite() && fin > 1e-2, "a cold restart reached {fin}");
    assert!(settled.is_infinite());
}

/// The process nemesis at runtime (`fleet chaos pause|kill|crash|start`, served by `fleet up`
/// on `{p}/launcher/nemesis`): a timed pause of agent 5, a kill of agent 3 and a crash of
/// agent 2 started again cold a second of sim time later, in a running lockstep fleet; the
/// pause only slows it, the kill is restarted, the crash is not (until the start), all are in
/// metrics.json; a process the fleet does not have is refused, naming the range.
#[test]
fn the_nemesis_pauses_and_kills_processes_of_a_running_fleet() {
    let args = ["--horizon", "12", "--restart", "on-failure", "--no-figures"];
    let mut f = Fleet::start("nemesis", "scenarios/chaos/base.toml", &args);
    wait_until(Duration::from_secs(60), "sim time to pass 1 s", || f.sim_time().filter(|&t| t > 1.0));
    let o = f.cli(&["chaos", "pause", "agent/5", "--for", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("agent-5"));
    let o = f.cli(&["chaos", "kill", "agent/9"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("1..=8"), "agent 9 must be refused");
    wait_until(Duration::from_secs(60), "sim time to pass 4 s", || f.sim_time().filter(|&t| t > 4.0));
    let o = f.cli(&["chaos", "kill", "agent/3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A crash keeps agent 2 down whatever --restart says, until a start brings it back cold.
    let o = f.cli(&["chaos", "start", "agent/2"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("not taken down by a crash"));
    let o = f.cli(&["chaos", "crash", "agent/2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = f.sim_time().unwrap();
    wait_until(Duration::from_secs(60), "sim time to pass the crash by 1 s", || f.sim_time().filter(|&x| x > t + 1.0));
    let o = f.cli(&["chaos", "start", "agent/2", "--recover", "cold"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let st = f.wait(Duration::from_secs(200));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    let m = f.metrics();
    let fl = &m["fleet"];
    let actions: Vec<&str> = fl["nemesis"].as_array().unwrap().iter().map(|e| e["action"].as_str().unwrap()).collect();
    assert_eq!(actions, ["pause", "kill", "crash", "start"], "{}", fl["nemesis"]);
    assert_eq!(fl["restarts"]["per_process"]["agent-3"], 1);
    assert!(fl["restarts"]["per_process"]["agent-2"].is_null(), "a crash is not restarted: {}", fl["restarts"]);
    assert_eq!(
        (fl["controller_loss"]["losses"][1].as_u64(), fl["controller_loss"]["returns"][1].as_u64()),
        (Some(1), Some(1))
    );
    assert!(fl["controller_loss"]["lost_ticks"][1].as_u64().unwrap() >= 400, "down for a second of sim time at 500 Hz");
    assert!(m["agents"][1]["recovered_from"].is_null(), "started cold");
    assert_eq!(fl["controller_loss"]["losses"][4], 0, "a paused agent is not lost");
    assert_eq!(fl["controller_loss"]["returns"][2], 1);
    assert_eq!(fl["deadline_misses"], 0);
    assert!(m["agents"][2]["recovered_from"].is_u64());
}

/// `--routers 2`, kill -9 of router 1 mid-run in lockstep: every process opens a session to
/// router 2 within milliseconds, the liveliness grace hides the tokens' blip, and the lockstep
/// re-requests recover what was in flight, so the trajectory is exactly the undisturbed
/// in-process run's. Router 1 is restarted on its port and used again: router 2 is killed
/// next, everybody moves back to router 1, and the run still equals the in-process one.
#[test]
fn a_killed_router_of_two_changes_nothing_in_lockstep() {
    let scenario = "scenarios/test/switching.toml";
    let args = ["--routers", "2", "--horizon", "6", "--record-every", "0.001", "--no-figures"];
    let mut f = Fleet::start("router-failover", scenario, &args);
    let eps = f.endpoints();
    assert_eq!(eps.len(), 2, "OUT/endpoint: {eps:?}");
    wait_until(Duration::from_secs(60), "sim time to pass 0.5 s", || f.sim_time().filter(|&t| t > 0.5));
    let first = f.router_pid(&eps[0]);
    kill(Pid::from_raw(first), Signal::SIGKILL).unwrap();
    let back = wait_until(Duration::from_secs(30), "router 1 to be restarted", || {
        Some(f.router_pid(&eps[0])).filter(|&p| p != first)
    });
    let t1 = wait_until(Duration::from_secs(60), "the run to go on after router 1", || f.sim_time());
    // Give the restarted router a moment to link with router 2, then take router 2 away.
    std::thread::sleep(Duration::from_millis(500));
    kill(Pid::from_raw(f.router_pid(&eps[1])), Signal::SIGKILL).unwrap();
    let st = f.wait(Duration::from_secs(300));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
    println!("router 1 (pid {first}) killed, back as pid {back}; sim time {t1} s when router 2 was killed");
    assert!(t1 < 5.5, "the run was nearly over before router 2 was killed (t = {t1} s, horizon 6 s)");

    let m = f.metrics();
    let fl = &m["fleet"];
    assert_eq!(fl["restarts"]["per_process"]["router-1"], 1, "{}", fl["restarts"]);
    assert_eq!(fl["restarts"]["per_process"]["router-2"], 1, "{}", fl["restarts"]);
    assert_eq!(fl["controller_loss"]["losses"], serde_json::json!([0, 0, 0, 0, 0, 0, 0, 0]), "a failover is no loss");
    assert_eq!(fl["deadline_misses"], 0);
    let (_, inproc) = fleet_sim(
        "router-failover-inprocess",
        &[scenario, "--horizon", "6", "--neighbour-data", "previous-tick", "--record-every", "0.001"],
    );
    assert!(
        same_trajectory(&f.out.join("trajectory.csv"), &inproc.join("trajectory.csv")),
        "a router failover changed the lockstep trajectory"
    );
}

/// Writes a fault plan (`[[process]]` entries) for test `name` and returns its path.
fn plan_file(name: &str, text: &str) -> String {
    let path = fleet_tests::out_dir(&format!("{name}-plan")).join("plan.toml");
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

/// Runs `fleet up switching.toml --chaos PLAN` with `extra` in lockstep and its twin `fleet
/// sim switching.toml --chaos PLAN` with `twin`; asserts both succeed and returns the fleet's
/// metrics and whether the trajectories are the same (difference 0).
fn planned_run(name: &str, plan: &str, extra: &[&str], twin: &[&str]) -> (serde_json::Value, bool) {
    let scenario = "scenarios/test/switching.toml";
    let plan = plan_file(name, plan);
    let mut args = vec!["--chaos", plan.as_str(), "--record-every", "0.001", "--no-figures"];
    args.extend_from_slice(extra);
    let mut f = Fleet::start(name, scenario, &args);
    let st = f.wait(Duration::from_secs(240));
    assert!(st.success(), "fleet up {name} failed: {}", f.stderr());
    let mut sim = vec![scenario, "--chaos", plan.as_str(), "--record-every", "0.001"];
    sim.extend_from_slice(twin);
    let (o, inproc) = fleet_sim(&format!("{name}-twin"), &sim);
    assert!(o.status.success(), "fleet sim: {}", String::from_utf8_lossy(&o.stderr));
    (f.metrics(), same_trajectory(&f.out.join("trajectory.csv"), &inproc.join("trajectory.csv")))
}

/// A planned crash of agent 3 for 0.5 s at 0.8 s (`hold`, resumed from its checkpoint), a
/// 1 s pause of agent 5 and a cold restart of agent 6: the simulator holds each tick boundary
/// while fleet up acts, so the outage covers exactly ticks [800, 1300) and the lockstep run
/// equals the in-process twin that models it, to 0. None of it is a failure to restart for.
#[test]
fn a_planned_crash_in_lockstep_equals_its_in_process_twin() {
    let plan = "[[process]]\naction = \"crash\"\nprocess = \"agent/3\"\nat_s = 0.8\nfor_s = 0.5\n\
                [[process]]\naction = \"pause\"\nprocess = \"agent/5\"\nat_s = 1.6\nfor_s = 1.0\n\
                [[process]]\naction = \"restart\"\nprocess = \"agent/6\"\nat_s = 2.0\nrecover = \"cold\"\n";
    let hold = ["--on-controller-loss", "hold"];
    let (m, same) = planned_run("planned-crash", plan, &hold, &hold);
    let fl = &m["fleet"];
    println!("planned: {}", fl["planned"]);
    assert!(same, "the lockstep run with planned crashes differs from its twin");
    let loss = &fl["controller_loss"];
    assert_eq!(loss["policy"], "hold");
    assert_eq!(loss["lost_ticks"], serde_json::json!([0, 0, 500, 0, 0, 0, 0, 0]), "exactly [800, 1300)");
    assert_eq!(loss["losses"], serde_json::json!([0, 0, 1, 0, 0, 1, 0, 0]), "{loss}");
    assert_eq!(loss["returns"], loss["losses"]);
    assert_eq!(fl["restarts"]["total"], 0, "a planned crash is not a failure: {}", fl["restarts"]);
    assert_eq!(fl["deadline_misses"], 0);
    let done: Vec<(u64, &str, &str)> = fl["planned"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e["at_tick"].as_u64().unwrap(), e["process"].as_str().unwrap(), e["action"].as_str().unwrap()))
        .collect();
    assert_eq!(
        done,
        [
            (800, "agent/3", "crash"),
            (1300, "agent/3", "start"),
            (1600, "agent/5", "pause"),
            (2000, "agent/6", "crash"),
            (2000, "agent/6", "start")
        ]
    );
    // Checkpoints every 10 ticks: the newest before tick 800 is tick 799's.
    assert_eq!(m["agents"][2]["recovered_from"], 799);
    assert!(m["agents"][5]["recovered_from"].is_null(), "agent 6 restarted cold");
    assert!(m["wall_time_s"].as_f64().unwrap() >= 1.0, "the 1 s pause of agent 5 held the run");
}

/// The same crash under `zero`, restarted cold, with a planned crash of router 1 of two: the
/// fleet carries on through router 2 and the run still equals the twin (which a router's
/// crash leaves unchanged); the twin differs with `hold`, so the policy is what the plant
/// applied.
#[test]
fn a_planned_cold_crash_under_zero_and_a_router_crash_equal_the_twin() {
    let plan = "[[process]]\naction = \"crash\"\nprocess = \"agent/3\"\nat_s = 0.8\nfor_s = 0.5\nrecover = \"cold\"\n\
                [[process]]\naction = \"crash\"\nprocess = \"router/1\"\nat_s = 1.5\n";
    let zero = ["--on-controller-loss", "zero"];
    let (m, same) = planned_run("planned-zero", plan, &["--routers", "2", "--on-controller-loss", "zero"], &zero);
    assert!(same, "the lockstep run with a cold crash under zero differs from its twin");
    let fl = &m["fleet"];
    assert_eq!(fl["controller_loss"]["lost_ticks"][2], 500);
    assert_eq!(fl["restarts"]["per_process"]["router-1"], 1, "{}", fl["restarts"]);
    assert!(m["agents"][2]["recovered_from"].is_null(), "restarted cold");
    // With hold the twin is another run: the policy reached the plant.
    let plan = plan_file("planned-zero-hold", plan);
    let (_, a) = fleet_sim(
        "planned-zero-a",
        &["scenarios/test/switching.toml", "--chaos", &plan, "--on-controller-loss", "zero"],
    );
    let (_, b) = fleet_sim(
        "planned-zero-b",
        &["scenarios/test/switching.toml", "--chaos", &plan, "--on-controller-loss", "hold"],
    );
    assert!(!same_trajectory(&a.join("trajectory.csv"), &b.join("trajectory.csv")));
}

/// Planned process faults the fleet cannot carry out exactly are refused before anything
/// starts, naming the entry: a crash of the simulator, a crash of an agent that shares its
/// process with others, a router the fleet does not have (one router; none when the simulator
/// is the router).
#[test]
fn planned_faults_the_fleet_cannot_carry_out_are_refused_before_it_starts() {
    let cases = [
        ("[[process]]\naction = \"crash\"\nprocess = \"simulator\"\nat_s = 1\n", vec![], "plan a pause instead"),
        (
            "[[process]]\naction = \"crash\"\nprocess = \"agent/3\"\nat_s = 1\n",
            vec!["--agents-per-process", "2"],
            "one robot per process",
        ),
        ("[[process]]\naction = \"crash\"\nprocess = \"router\"\nat_s = 1\n", vec![], "--routers 2"),
        (
            "[[process]]\naction = \"pause\"\nprocess = \"router\"\nat_s = 1\nfor_s = 1\n",
            vec!["--sim-hosts-router"],
            "no router process of its own",
        ),
        ("[[process]]\naction = \"pause\"\nprocess = \"agent/3\"\nat_s = 1\nfor_s = 20\n", vec![], "lease"),
    ];
    for (k, (plan, extra, why)) in cases.into_iter().enumerate() {
        let name = format!("planned-refused-{k}");
        let plan = plan_file(&name, plan);
        let mut args = vec!["--chaos", plan.as_str()];
        args.extend(extra);
        let mut f = Fleet::start(&name, "scenarios/test/switching.toml", &args);
        let st = f.wait(Duration::from_secs(60));
        let err = f.stderr();
        assert!(!st.success(), "case {k} started");
        assert!(err.contains("chaos.process[0]") && err.contains(why), "case {k}: {err}");
        assert!(!err.contains("fleet alive"), "case {k}: refused only after starting: {err}");
    }
}
