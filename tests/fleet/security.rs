//! Security (issue "Security"): `fleet up --secure` runs every link over mutual TLS (QUIC) and
//! the router enforces the access control generated from the scenario. The unmodified Python
//! client is the attacker; the lockstep run must still be the in-process run, exactly.

use fleet_tests::{Fleet, ensure_binaries, out_dir, root, wait_until};
use std::process::Command;
use std::time::Duration;

fn fleet(args: &[&str]) -> std::process::Output {
    Command::new(ensure_binaries().join("fleet")).args(args).output().expect("running fleet")
}

#[test]
fn every_attack_on_a_secure_fleet_is_refused_and_the_run_is_the_in_process_run() {
    let scenario = "scenarios/paper/h4-g2-b2.toml";
    let horizon = "10";
    let mut f = Fleet::start("secure", scenario, &["--secure", "--horizon", horizon, "--no-figures"]);
    wait_until(Duration::from_secs(60), "the secure fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let certs = f.certs.clone().unwrap();
    // A certificate of another CA, for the same identity names.
    let other = out_dir("secure-other-ca");
    let o = fleet(&["certs", "--out", other.to_str().unwrap(), "--robots", "8"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let o = fleet_tests::python()
        .arg(root().join("tests/python/secure_attacks.py"))
        .args(["--connect", &f.endpoint, "--prefix", &f.prefix, "--run-id", &f.run_id()])
        .arg("--certs")
        .arg(&certs)
        .arg("--other-ca")
        .arg(&other)
        .output()
        .expect("python3 with eclipse-zenoh");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    println!("attacks: {r}");
    assert_eq!(r["no_certificate"][0], false, "a session without a certificate: {r}");
    assert_eq!(r["other_ca"][0], false, "a session with another CA's certificate: {r}");
    assert_eq!(r["observer_reads_sensor"], true, "the observer reads: {r}");
    assert_eq!(r["observer_states"], 8, "the observer reads every agent's state: {r}");
    assert_eq!(r["observer_award_ok"], 0, "an observer's award was accepted: {r}");
    assert_eq!(r["observer_plan_ok"], 0, "an observer's chaos plan was accepted: {r}");
    assert_eq!(r["observer_clear_ok"], 0, "an observer's chaos clear was accepted: {r}");
    assert_eq!(r["observer_token_seen"], false, "a rogue liveliness token was accepted: {r}");
    assert_eq!(r["alive_seen_by_operator"].as_array().unwrap().len(), 11, "the fleet's own tokens are seen: {r}");

    let agents = f.get("agent/*/state");
    let tender = f.get("tender/state");
    let st = f.wait(Duration::from_secs(240));
    assert!(st.success(), "the secure fleet failed: {}", f.stderr());
    let m = f.metrics();
    assert_eq!(m["fleet"]["deadline_misses"], 0);
    assert_eq!(m["fleet"]["dropped_torques"], 0, "a forged torque reached the simulator");
    assert_eq!(m["fleet"]["stray_total"], 0, "{}", m["fleet"]);
    if let Some(a3) = agents.iter().find(|a| a["id"] == 3) {
        assert_eq!(a3["counters"]["implausible_sensor"], 0, "a forged sensor sample reached robot 3: {a3}");
    }
    if let Some(t) = tender.first() {
        assert_eq!(t["refused_progress"], 0, "forged progress reached the tender-service: {t}");
        assert_eq!(t["version"], 1, "an award was installed (1 is the scenario's schedule): {t}");
    }
    assert!(f.out.join("access_control.json5").is_file(), "the access control is shipped with the run");

    assert!(
        f.equals_in_process("secure", scenario, horizon),
        "the secure fleet under attack is not the in-process run"
    );
}

/// Issue 32, item 2: `--secure` with agent hosts (`agent-host-1-4`, `agent-host-5-8`) and the
/// router in the simulator, which loads the same generated access control as `fleet router`.
/// The unmodified Python client holds host 1-4's certificate: it gets a session and its own
/// host's sensor batches, and nothing it puts for robot 6 (its torque on its key or in host
/// 5-8's batch, its shared data, a sensor sample) reaches anyone; host 5-8's samples never
/// reach it. The lockstep run is the in-process run, bit for bit.
#[test]
fn a_secure_fleet_of_agent_hosts_routed_by_the_simulator_lets_each_host_act_for_its_robots_only() {
    secure_hosts_under_attack("secure-hosts", "--sim-hosts-router");
}

/// The same with the router in the chaos proxy (`--proxy-hosts-router`): the proxy loads the
/// generated access control too, so a host's stolen certificate gets no further there.
#[test]
fn a_secure_fleet_of_agent_hosts_routed_by_the_proxy_lets_each_host_act_for_its_robots_only() {
    secure_hosts_under_attack("secure-hosts-proxy", "--proxy-hosts-router");
}

/// A secure lockstep fleet of two agent hosts routed by `router_flag`'s process, attacked with
/// host 1-4's certificate (see the tests above).
fn secure_hosts_under_attack(name: &str, router_flag: &str) {
    let scenario = "scenarios/paper/h4-g2-b2.toml";
    let horizon = "10";
    let args = ["--secure", "--agents-per-process", "4", router_flag, "--horizon", horizon, "--no-figures"];
    let mut f = Fleet::start(name, scenario, &args);
    wait_until(Duration::from_secs(60), "the secure fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let certs = f.certs.clone().unwrap();
    for id in ["agent-host-1-4", "agent-host-5-8"] {
        assert!(certs.join(format!("{id}.pem")).is_file(), "{id}'s certificate");
    }
    assert!(!certs.join("agent-1.pem").exists(), "no per-robot identities for a fleet of hosts");
    let o = fleet_tests::python()
        .arg(root().join("tests/python/host_attacks.py"))
        .args(["--connect", &f.endpoint, "--prefix", &f.prefix, "--run-id", &f.run_id()])
        .arg("--certs")
        .arg(&certs)
        .args(["--identity", "agent-host-1-4", "--own", "1-4", "--victim", "5-8", "--robot", "6"])
        .output()
        .expect("python3 with eclipse-zenoh");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    println!("host 1-4's certificate against hosts 5-8: {r}");
    assert!(r["own_sensor_batches"].as_u64().unwrap() > 0, "the stolen identity has a session: {r}");
    assert_eq!(r["victim_sensor_batches"], 0, "host 5-8's samples reached host 1-4's identity: {r}");
    assert!(r["sent"].as_u64().unwrap() >= 100, "{r}");
    let st = f.wait(Duration::from_secs(240));
    assert!(st.success(), "the secure fleet failed: {}", f.stderr());
    let m = f.metrics();
    assert_eq!(m["fleet"]["dropped_torques"], 0, "a forged torque reached the simulator");
    assert_eq!(m["fleet"]["stray_total"], 0, "{}", m["fleet"]);
    assert!(m["fleet"]["batches"]["commands_in_torque_batches"].as_u64().unwrap() > 0, "{}", m["fleet"]["batches"]);
    assert!(
        f.equals_in_process(name, scenario, horizon),
        "the secure fleet of hosts under attack ({router_flag}) is not the in-process run"
    );
}

#[test]
fn the_operator_may_award_and_the_observer_may_not() {
    // Lockstep with a long horizon: the test ends it once the award is checked.
    let f =
        Fleet::start("secure-award", "scenarios/paper/h4-g2-b2.toml", &["--secure", "--horizon", "60", "--no-figures"]);
    wait_until(Duration::from_secs(60), "the secure fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let award = ["tender", "award", "--robots", "4,5", "--from", "40", "--until", "50"];
    let o = f.cli_as("observer", &award);
    assert!(!o.status.success(), "the observer's award was accepted: {}", String::from_utf8_lossy(&o.stdout));
    // It says why (issue 31: "is the tender-service running?"): the service is alive, the
    // router's access control refused the observer's query.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("access control refused") && err.contains("`observer`"), "{err}");
    let o = f.cli_as("operator", &award);
    assert!(o.status.success(), "the operator's award was refused: {}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("award accepted"));
    let t = f.get("tender/state");
    assert_eq!(t[0]["version"], 2, "the scenario's schedule is version 1: {t:?}");
    // Reads work for both; a wrong identity name is refused before anything connects.
    let o = f.cli_as("observer", &["get", &format!("{}/sim/state", f.prefix), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = f.cli_as("root", &["get", &format!("{}/sim/state", f.prefix)]);
    assert_eq!(o.status.code(), Some(2), "an unknown identity is a usage error");
    // Stopped (SIGTERM to fleet up), the fleet shuts down without an alarm in any log (issue
    // 31: the router logged `ERROR Unknown subscriber` at every secure shutdown: it was
    // stopped with its clients; now after them).
    let mut f = f;
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(f.pid()), nix::sys::signal::Signal::SIGTERM).unwrap();
    let st = f.wait(Duration::from_secs(60));
    assert_eq!(st.code(), Some(143), "{}", f.stderr());
    // The router is checked for the lines of the cause fixed (every unbatched agent's two
    // refused host subscriptions: 16 `Unknown subscriber` lines at each stop); a client whose
    // undeclarations race the router's own shutdown can still give a few (1 of 3 runs beside
    // two busy loops, 2026-12-22: 3 lines), which is printed, not asserted.
    for e in std::fs::read_dir(f.out.join("logs")).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let text = std::fs::read_to_string(e.path()).unwrap_or_default();
        let errors: Vec<&str> = text.lines().filter(|l| l.contains(" ERROR ")).collect();
        if name.starts_with("router") {
            println!("{name} at a clean stop: {errors:?}");
            assert!(errors.len() < 8, "{name} at a clean stop: {errors:?}");
        } else {
            assert!(errors.is_empty(), "{name} at a clean stop: {errors:?}");
        }
    }
}

#[test]
fn open_listeners_are_refused_without_secure_and_certificates_are_not_overwritten() {
    let o = fleet(&["up", "--listen", "tcp/0.0.0.0:7", "--horizon", "0.1"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--secure") && err.contains("--insecure"), "{err}");
    let o = fleet(&["router", "--listen", "tcp/0.0.0.0:7"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("without TLS"));
    let o = fleet(&["up", "--secure", "--listen", "tls/127.0.0.1:7", "--horizon", "0.1"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("eclipse-zenoh/zenoh#2557"), "tls/ is refused with the reason");

    let dir = out_dir("certs-twice");
    let d = dir.to_str().unwrap();
    assert!(fleet(&["certs", "--out", d, "--robots", "2"]).status.success());
    let before = std::fs::read(dir.join("agent-2.pem")).unwrap();
    let o = fleet(&["certs", "--out", d, "--robots", "2"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    assert_eq!(std::fs::read(dir.join("agent-2.pem")).unwrap(), before, "nothing was overwritten");
    assert!(fleet(&["certs", "--out", d, "--robots", "2", "--force"]).status.success());
    assert_ne!(std::fs::read(dir.join("agent-2.pem")).unwrap(), before);
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(dir.join("agent-2.key")).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "keys are private");
    let acl = fleet(&["acl", "--prefix", "p9"]);
    let v: serde_json::Value = serde_json::from_slice(&acl.stdout).unwrap();
    assert_eq!(v["default_permission"], "deny");
    // 8 agents, simulator, chaos, tender, operator, observer and the router (the link between two).
    assert_eq!(v["subjects"].as_array().unwrap().len(), 8 + 6);
}
