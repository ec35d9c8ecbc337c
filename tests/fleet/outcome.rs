//! Fail loudly (issue "Fail loudly and refuse the implausible"): a diverged run is an outcome
//! with its own exit code, a run that ends early keeps its outputs, every stop signal stops the
//! whole fleet with 128 + signal, the fleet dies with its launcher, and reading the key space
//! never changes anything.

use fleet_tests::{Fleet, bin_dir, fleet_sim, out_dir, processes_with, read_csv, root, wait_until};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::process::Command;
use std::time::{Duration, Instant};

const DIVERGES: &str = "scenarios/test/diverges.toml";

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

#[test]
fn a_diverged_run_exits_3_and_says_when_which_robot_and_what_in_process_and_as_a_fleet() {
    let (o, inproc) = fleet_sim("diverges-inprocess", &[DIVERGES]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "fleet sim of a diverging run must exit 3: {err}");
    assert!(err.contains("DIVERGED"), "{err}");
    let m = json(&inproc.join("metrics.json"));
    assert_eq!(m["outcome"], "diverged", "{m}");
    let d = &m["divergence"];
    assert!(d["t_s"].as_f64().unwrap() < 10.0 && d["robot"].as_u64().is_some() && d["what"].is_string(), "{d}");
    assert!(m["formation_error_final"].is_null(), "a non-finite final error must not be reported as a number: {m}");
    let report = std::fs::read_to_string(inproc.join("report.md")).unwrap();
    assert!(report.lines().nth(2).is_some_and(|l| l.contains("Outcome: DIVERGED")), "{report}");

    // The same scenario as a lockstep fleet: the same divergence, the same trajectory up to it.
    let mut f = Fleet::start("diverges", DIVERGES, &["--no-figures"]);
    let st = f.wait(Duration::from_secs(120));
    assert_eq!(st.code(), Some(3), "fleet up of a diverging run must exit 3: {}", f.stderr());
    assert!(f.stderr().contains("DIVERGED"), "{}", f.stderr());
    let fm = f.metrics();
    assert_eq!(fm["outcome"], "diverged");
    assert_eq!(fm["divergence"], m["divergence"], "the fleet diverges exactly where the in-process twin does");
    let (_, rows) = read_csv(&f.out.join("trajectory.csv"));
    assert!(rows.last().is_some_and(|r| r[0] < 10.0), "the fleet records up to the divergence, not to T");
    assert!(
        fleet_tests::same_trajectory(&f.out.join("trajectory.csv"), &inproc.join("trajectory.csv")),
        "fleet and in-process trajectories differ"
    );
    assert!(processes_with(&format!("--prefix {}", f.prefix)).is_empty(), "children left");
}

#[test]
fn a_run_whose_agent_is_killed_keeps_its_outputs_and_says_why() {
    let mut f = Fleet::start("aborted", "scenarios/paper/h4-g2-b2.toml", &["--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.3));
    let needle = format!("--prefix {}", f.prefix);
    let victim = wait_until(Duration::from_secs(5), "agent 3's process", || {
        processes_with(&needle).into_iter().find(|(_, cmd)| cmd.contains("agent ") && cmd.contains("--id 3 "))
    });
    kill(Pid::from_raw(victim.0), Signal::SIGKILL).unwrap();
    let st = f.wait(Duration::from_secs(60));
    assert_eq!(st.code(), Some(1), "a dead child is an error: {}", f.stderr());
    let m = f.metrics();
    assert_eq!(m["outcome"], "aborted", "{m}");
    assert!(m["aborted"].as_str().is_some_and(|r| r.contains("agent-3") && r.contains("SIGKILL")), "{}", m["aborted"]);
    let ended = m["ended_at_s"].as_f64().unwrap();
    assert!(ended > 0.3 && ended < 50.0, "ended at {ended}");
    let (_, rows) = read_csv(&f.out.join("trajectory.csv"));
    let last_t = rows.last().unwrap()[0];
    assert!((last_t - ended).abs() < 1e-9, "the trajectory runs up to the last complete tick ({last_t} vs {ended})");
    let report = std::fs::read_to_string(f.out.join("report.md")).unwrap();
    assert!(report.starts_with("> **Why the run stopped**") && report.contains("ABORTED"), "{report}");
    assert!(processes_with(&needle).is_empty(), "children left");
}

#[test]
fn sigterm_and_sighup_stop_the_fleet_with_128_plus_the_signal() {
    for (sig, code) in [(Signal::SIGTERM, 143), (Signal::SIGHUP, 129), (Signal::SIGINT, 130)] {
        let name = format!("signal{}", sig as i32);
        let mut f = Fleet::start(&name, "scenarios/paper/h4-g2-b2.toml", &["--no-figures"]);
        wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
        kill(Pid::from_raw(f.child.as_ref().unwrap().id() as i32), sig).unwrap();
        let st = f.wait(Duration::from_secs(30));
        assert_eq!(st.code(), Some(code), "{sig:?}: {}", f.stderr());
        let needle = format!("--prefix {}", f.prefix);
        assert!(processes_with(&needle).is_empty(), "{sig:?}: children left: {:?}", processes_with(&needle));
        assert_eq!(f.metrics()["outcome"], "aborted", "{sig:?}: the partial run is kept");
    }
}

#[test]
fn the_fleet_dies_with_its_launcher_even_on_sigkill() {
    let mut f = Fleet::start("launcherkilled", "scenarios/paper/h4-g2-b2.toml", &["--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
    let needle = format!("--prefix {}", f.prefix);
    let children = processes_with(&needle).len();
    assert!(children >= 12, "{children} children");
    kill(Pid::from_raw(f.child.as_ref().unwrap().id() as i32), Signal::SIGKILL).unwrap();
    let killed = Instant::now();
    let _ = f.wait(Duration::from_secs(5));
    wait_until(Duration::from_secs(2), "every child to go within 2 s of the launcher's SIGKILL", || {
        processes_with(&needle).is_empty().then_some(())
    });
    println!("{children} children gone {:?} after the launcher's SIGKILL", killed.elapsed());
}

#[test]
fn a_wildcard_query_reaches_no_command() {
    let plan = root().join("scenarios/chaos/loss.toml");
    let f = Fleet::start("wildcard", "scenarios/chaos/base.toml", &["--chaos", plan.to_str().unwrap(), "--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.5));
    let before = f.get("chaos/state");
    assert_eq!(before[0]["plan_version"], 1, "{}", before[0]);
    // Every key of the fleet, as a browsing client would ask (and with a payload, too).
    for args in [vec!["get", "PFX/**"], vec!["get", "PFX/**", "--payload", "{}"], vec!["get", "PFX/chaos/*"]] {
        let args: Vec<String> = args.iter().map(|a| a.replace("PFX", &f.prefix)).collect();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = f.cli(&args);
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let after = f.get("chaos/state");
    assert_eq!(after[0]["plan_version"], 1, "a wildcard query changed the plan: {}", after[0]);
    assert!(!after[0]["faults"].as_array().unwrap().is_empty(), "the fault plan is still there");
    // The command itself still works when asked by its exact key.
    let o = f.cli(&["chaos", "clear"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(f.get("chaos/state")[0]["plan_version"], 2);
}

#[test]
fn a_second_run_on_a_prefix_in_use_is_refused_and_the_first_is_unharmed() {
    let mut f = Fleet::start("prefixinuse", "scenarios/paper/h4-g2-b2.toml", &["--horizon", "8", "--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
    let dir = out_dir("prefixinuse-second");
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(root())
        .args(["up", "scenarios/paper/h1-g1-ft.toml", "--connect", &f.endpoint, "--prefix", &f.prefix, "--quiet"])
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("is in use") && err.contains("--prefix"), "{err}");
    let st = f.wait(Duration::from_secs(120));
    assert!(st.success(), "the first run must be unharmed: {}", f.stderr());
    assert_eq!(f.metrics()["agents"].as_array().unwrap().len(), 8, "the first run's metrics list only its own agents");
}

/// Issue 31, bug 3: two `fleet up` on one shared router and one prefix, started together
/// (1 of 3 tries, both ran when they started within ~40 ms). Each claims the prefix with a
/// liveliness token and waits for the other's: exactly one runs, the later claim is refused.
#[test]
fn two_runs_started_together_on_one_prefix_one_runs_and_the_other_is_refused() {
    // A fleet whose router the two share (on another prefix).
    let mut host =
        Fleet::start("prefixrace-host", "scenarios/paper/h4-g2-b2.toml", &["--horizon", "30", "--no-figures"]);
    wait_until(Duration::from_secs(60), "the host fleet to run", || host.sim_time().filter(|&t| t > 0.1));
    let prefix = format!("{}race", host.prefix);
    let start = |k: usize| {
        let dir = out_dir(&format!("prefixrace-{k}"));
        let mut c = Command::new(bin_dir().join("fleet"));
        c.current_dir(root())
            .args(["up", "scenarios/paper/h4-g2-b2.toml", "--horizon", "2", "--no-figures", "--quiet"])
            .args(["--connect", &host.endpoint, "--prefix", &prefix])
            .arg("--out")
            .arg(dir.join("out"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped());
        std::os::unix::process::CommandExt::process_group(&mut c, 0);
        c.spawn().unwrap()
    };
    let (a, b) = (start(1), start(2));
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    let said = |o: &std::process::Output| String::from_utf8_lossy(&o.stderr).into_owned();
    println!("first: {:?} {}\nsecond: {:?} {}", a.status.code(), said(&a), b.status.code(), said(&b));
    let mut codes = [a.status.code(), b.status.code()];
    codes.sort();
    assert_eq!(codes, [Some(0), Some(1)], "exactly one of the two runs: {} / {}", said(&a), said(&b));
    let refused = if a.status.code() == Some(1) { said(&a) } else { said(&b) };
    assert!(refused.contains("is in use"), "{refused}");
    assert!(processes_with(&format!("--prefix {prefix}")).is_empty(), "children of the race left behind");
    // The host fleet is unharmed: still running, and it stops cleanly (no need to wait for its
    // horizon, which only had to outlast the race).
    assert!(host.sim_time().is_some_and(|t| t < 30.0), "the host fleet still runs");
    kill(Pid::from_raw(host.pid()), Signal::SIGTERM).unwrap();
    let st = host.wait(Duration::from_secs(60));
    assert_eq!(st.code(), Some(143), "the host fleet must be unharmed: {}", host.stderr());
}

#[test]
fn fleet_up_refuses_more_robots_than_it_can_start_before_starting_anything() {
    fleet_tests::ensure_binaries();
    let dir = out_dir("toomany");
    let file = dir.join("300.toml");
    let o = Command::new(bin_dir().join("fleet"))
        .args(["generate", "--robots", "300", "--horizon", "1", "--out"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success());
    let o =
        Command::new(bin_dir().join("fleet")).arg("up").arg(&file).arg("--out").arg(dir.join("out")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("robots") && err.contains("at most 256"), "{err}");
    assert!(!dir.join("out/logs").exists(), "nothing may start");
}

#[test]
fn the_fleet_refuses_the_continuous_time_controller_before_starting_anything() {
    // `simulation.controller = "continuous"` exists in process only: `fleet up` and each fleet
    // process refuse it naming the field, and `fleet sim` runs it.
    fleet_tests::ensure_binaries();
    let dir = out_dir("continuous");
    let paper = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/h1-g1-nft.toml");
    let text = std::fs::read_to_string(paper).unwrap().replace("integrator = \"rk4\"", "controller = \"continuous\"");
    let file = dir.join("continuous.toml");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(&file, text).unwrap();
    let o =
        Command::new(bin_dir().join("fleet")).arg("up").arg(&file).arg("--out").arg(dir.join("out")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("simulation.controller") && err.contains("in-process run"), "{err}");
    assert!(!dir.join("out/logs").exists(), "nothing may start");
    for process in ["simulator", "agent"] {
        let mut c = Command::new(bin_dir().join(process));
        c.arg("--scenario").arg(&file);
        if process == "agent" {
            c.args(["--id", "1"]);
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("simulation.controller"), "{process}: {err}");
    }
    let o = Command::new(bin_dir().join("fleet"))
        .args(["sim", "--horizon", "0.5", "--no-figures", "--out"])
        .arg(dir.join("sim"))
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = json(&dir.join("sim/metrics.json"));
    assert_eq!(m["controller"], "continuous");
    assert_eq!(m["integrator"], "dopri5");
}

/// Issue 31, bug 2: the 16 MiB scenario limit held only for `fleet check`; `fleet up` and
/// `fleet sim` parsed a 51 MB file. A valid scenario padded with comments past the limit is
/// refused by every command that reads one, naming the file and the limit, before anything
/// starts.
#[test]
fn a_scenario_over_the_size_limit_is_refused_by_every_command_before_anything_starts() {
    fleet_tests::ensure_binaries();
    let dir = out_dir("oversize");
    std::fs::create_dir_all(&dir).unwrap();
    let paper = root().join("scenarios/paper/h1-g1-nft.toml");
    let mut text = std::fs::read_to_string(paper).unwrap();
    let limit = formation_core::scenario::bounds::MAX_SCENARIO_BYTES;
    let pad = "# padding\n".repeat(limit / 10 + 1);
    text.push_str(&pad);
    let file = dir.join("big.toml");
    std::fs::write(&file, &text).unwrap();
    assert!(text.len() > limit);
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let commands: [&[&str]; 3] =
        [&["check"], &["sim", "--no-figures", "--horizon", "0.1", "--out", out], &["up", "--no-figures", "--out", out]];
    for args in commands {
        let o = Command::new(bin_dir().join("fleet")).args(args).arg(&file).output().unwrap();
        // `fleet check` reports each file on stdout, the others on stderr.
        let said = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert_eq!(o.status.code(), Some(1), "fleet {args:?} on a {} byte file: {said}", text.len());
        assert!(said.contains("big.toml") && said.contains(&format!("at most {limit}")), "fleet {args:?}: {said}");
        assert!(!dir.join("out").exists(), "fleet {args:?}: nothing may start");
    }
}
