//! `fleet up` supervises its children: a dead agent stops the fleet and is named, a bad
//! scenario starts nothing, and no child is ever left behind.

use fleet_tests::{Fleet, bin_dir, processes_with, root, wait_until};
use std::process::Command;
use std::time::Duration;

#[test]
fn killing_one_agent_stops_the_fleet_and_names_it() {
    let mut f = Fleet::start("killagent", "scenarios/paper/h4-g2-b2.toml", &["--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
    let needle = format!("--prefix {}", f.prefix);
    let victim = wait_until(Duration::from_secs(5), "agent 3's process", || {
        processes_with(&needle).into_iter().find(|(_, cmd)| cmd.contains("agent ") && cmd.contains("--id 3"))
    });
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(victim.0), nix::sys::signal::Signal::SIGKILL).unwrap();
    let st = f.wait(Duration::from_secs(30));
    assert!(!st.success(), "fleet up must fail when an agent dies");
    let err = f.stderr();
    assert!(err.contains("agent-3") && err.contains("SIGKILL"), "the error must name agent-3 and why: {err}");
    assert!(processes_with(&needle).is_empty(), "children left: {:?}", processes_with(&needle));
}

#[test]
fn an_invalid_scenario_starts_nothing_and_names_the_field() {
    let dir = fleet_tests::out_dir("badscenario");
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(root().join("scenarios/paper/h1-g1-ft.toml"))
        .unwrap()
        .replace("alpha = 0.333", "alpha = 1.5");
    std::fs::write(&bad, text).unwrap();
    let o = Command::new(bin_dir().join("fleet"))
        .args(["up"])
        .arg(&bad)
        .args(["--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("gains.alpha") && err.contains("(0, 1)"), "{err}");
    assert!(!dir.join("out/logs").exists(), "no process may start on an invalid scenario");
}

#[test]
fn an_invalid_fault_plan_starts_nothing_and_the_error_names_the_plan_file() {
    fleet_tests::ensure_binaries();
    let dir = fleet_tests::out_dir("badplan");
    let plan = dir.join("plan.toml");
    // A process name that is not one of the fleet's: the plan parses, validation refuses it.
    std::fs::write(
        &plan,
        "seed = 1\n[[process]]\naction = \"pause\"\nprocess = \"tender-service\"\nat_s = 1.0\nfor_s = 1.0\n",
    )
    .unwrap();
    for cmd in ["up", "sim"] {
        let o = Command::new(bin_dir().join("fleet"))
            .args([cmd, "scenarios/paper/h4-g2-b2.toml", "--chaos"])
            .arg(&plan)
            .args(["--out"])
            .arg(dir.join("out"))
            .current_dir(root())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "fleet {cmd}: {err}");
        assert!(err.contains(&format!("with fault plan {}", plan.display())), "fleet {cmd} names the plan: {err}");
        assert!(err.contains("chaos.process[0].process") && err.contains("tender"), "fleet {cmd}: the field: {err}");
    }
    assert!(!dir.join("out").exists(), "nothing may start or be written");
}

#[test]
fn non_finite_or_non_positive_number_flags_are_refused_before_anything_starts() {
    fleet_tests::ensure_binaries();
    let dir = fleet_tests::out_dir("badflags");
    let out = dir.join("out").display().to_string();
    for (bin, mut args, flag) in [
        ("fleet", vec!["up", "--startup-timeout-s", "nan"], "--startup-timeout-s"),
        ("fleet", vec!["up", "--rate", "0"], "--rate"),
        ("fleet", vec!["up", "--lockstep-deadline-ms", "inf"], "--lockstep-deadline-ms"),
        ("fleet", vec!["sim", "--horizon", "nan"], "--horizon"),
        ("simulator", vec!["--scenario", "s.toml", "--wait-fleet-s", "NaN"], "--wait-fleet-s"),
        ("agent", vec!["--id", "1", "--scenario", "s.toml", "--neighbour-timeout-s", "0"], "--neighbour-timeout-s"),
        ("tender-service", vec!["--scenario", "s.toml", "--min-lead-s=-inf"], "--min-lead-s"),
    ] {
        if bin == "fleet" {
            args.extend(["--out", &out]);
        }
        let o = Command::new(bin_dir().join(bin)).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bin} {args:?}: clap refuses the value: {err}");
        assert!(err.contains(flag) && err.contains("invalid value"), "{bin} {args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!dir.join("out/logs").exists(), "nothing may start");
}

#[test]
fn ctrl_c_stops_the_whole_fleet_and_exits_non_zero() {
    let mut f = Fleet::start("ctrlc", "scenarios/paper/h4-g2-b2.toml", &["--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
    let pid = f.child.as_ref().unwrap().id() as i32;
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGINT).unwrap();
    let st = f.wait(Duration::from_secs(30));
    assert!(!st.success(), "Ctrl-C must make fleet up exit non-zero");
    assert!(f.stderr().contains("Ctrl-C"), "{}", f.stderr());
    let needle = format!("--prefix {}", f.prefix);
    assert!(processes_with(&needle).is_empty(), "children left after Ctrl-C: {:?}", processes_with(&needle));
}

/// Only agents restart: under `--restart on-failure` a dead chaos proxy still stops the fleet,
/// naming it, and the simulator writes the run up to then (outcome `aborted`).
#[test]
fn a_dead_relay_stops_a_fleet_that_restarts_agents_and_names_it() {
    let mut f =
        Fleet::start("killrelay", "scenarios/paper/h4-g2-b2.toml", &["--no-figures", "--restart", "on-failure"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
    let needle = format!("--prefix {}", f.prefix);
    let pid = f.child_pid("chaos", None);
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL).unwrap();
    let st = f.wait(Duration::from_secs(30));
    assert!(!st.success(), "fleet up must fail when the relay dies");
    let err = f.stderr();
    assert!(err.contains("chaos") && err.contains("SIGKILL"), "the error must name the proxy and why: {err}");
    let m = f.metrics();
    assert_eq!(m["outcome"], "aborted", "{m}");
    assert!(processes_with(&needle).is_empty(), "children left: {:?}", processes_with(&needle));
}
