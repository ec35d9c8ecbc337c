//! The fleet over lab hosts (`fleet lab`, `fleet up --lab-hosts N`): network namespaces of
//! their own, with addresses from 198.18.0.0/15, joined by veth links to a bridge. Every agent
//! message crosses a veth link and two network stacks, and the lockstep run is still the
//! in-process run bit for bit; nothing of a lab is left after it, also after a kill.

use fleet_tests::{Fleet, bin_dir, processes_with, wait_until};
use std::process::Command;
use std::time::Duration;

/// `ip ARGS`, its standard output (panics naming the command when it fails).
fn ip(args: &[&str]) -> String {
    let o = Command::new("ip").args(args).output().expect("running ip");
    assert!(o.status.success(), "ip {}: {}", args.join(" "), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The lab namespace process `pid` runs in (`ip netns identify`), or "" for this machine's.
fn namespace_of(pid: i32) -> String {
    ip(&["netns", "identify", &pid.to_string()]).trim().to_string()
}

/// What is left of lab `name` on this machine: its namespaces and its port here.
fn leftovers(name: &str) -> Vec<String> {
    let mut left: Vec<String> = ip(&["netns", "list"])
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| n.starts_with(&format!("fleet-{name}-")))
        .map(str::to_string)
        .collect();
    if ip(&["-o", "link", "show"]).contains(&format!(" fl-{name}@")) {
        left.push(format!("fl-{name}"));
    }
    if std::path::Path::new(&format!("/run/fleet-lab/{name}.json")).exists() {
        left.push(format!("/run/fleet-lab/{name}.json"));
    }
    left
}

fn fleet(args: &[&str]) -> std::process::Output {
    Command::new(bin_dir().join("fleet")).args(args).output().expect("running fleet")
}

/// Removes a lab made by a test when the test ends, also on failure.
struct LabDown(String);

impl Drop for LabDown {
    fn drop(&mut self) {
        fleet_tests::remove_lab(&self.0);
    }
}

/// Runs `fleet up --lab-hosts 3` and checks where every process runs, that a tool on this
/// machine reads the fleet through the operator's port, that the run equals the in-process
/// run, and that the lab is gone at the end.
fn lockstep_over_lab_hosts(name: &str, extra: &[&str]) -> String {
    let _ = fleet_tests::ensure_binaries();
    let scenario = "scenarios/test/switching.toml";
    let mut args = vec!["--lab-hosts", "3", "--horizon", "2", "--no-figures"];
    args.extend_from_slice(extra);
    let per_host = extra.contains(&"per-host");
    let mut f = Fleet::start(name, scenario, &args);
    let lab = f.lab.clone().expect("a lab fleet names its lab");
    let _down = LabDown(lab.clone());
    assert!(f.endpoint.contains("198.1") && f.endpoint.ends_with(":7447"), "the router on h0: {}", f.endpoint);
    wait_until(Duration::from_secs(90), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
    // Where every child runs: services on h0, the agents in blocks over h1..h3.
    let children = processes_with(&format!("--prefix {}", f.prefix));
    let mut agents = Vec::new();
    for (pid, cmd) in &children {
        let exe =
            cmd.split(' ').find(|w| !["ip", "netns", "exec"].contains(w) && !w.starts_with("fleet-")).unwrap_or("");
        let ns = namespace_of(*pid);
        if exe.ends_with("/agent") {
            let id: usize = cmd.split("--id ").nth(1).and_then(|r| r.split(' ').next()).unwrap().parse().unwrap();
            let connect = cmd.split("--connect ").nth(1).and_then(|r| r.split(' ').next()).unwrap().to_string();
            let k: usize = ns.rsplit("-h").next().unwrap().parse().unwrap();
            // Every agent is a client of h0's router, or with a router per host of its own host's.
            let router_host = if per_host { k } else { 0 };
            let (base, _) = f.endpoint.rsplit_once(".1:").unwrap();
            assert_eq!(connect, format!("{base}.{}:7447", router_host + 1), "{cmd}");
            agents.push((id, ns));
        } else if exe.ends_with("/simulator") || exe.ends_with("/chaos") || exe.ends_with("/tender-service") {
            assert_eq!(ns, format!("fleet-{lab}-h0"), "{cmd}");
        }
    }
    let router = processes_with(&format!("router --listen {}", f.endpoint));
    assert_eq!(router.len(), 1, "{router:?}");
    assert_eq!(namespace_of(router[0].0), format!("fleet-{lab}-h0"));
    let routers: Vec<String> = processes_with(" router --listen ")
        .into_iter()
        .filter(|(_, c)| c.contains(&format!("--connect {} ", f.endpoint)))
        .map(|(pid, _)| namespace_of(pid))
        .collect();
    let expected: Vec<String> = match per_host {
        true => (1..=3).map(|k| format!("fleet-{lab}-h{k}")).collect(),
        false => Vec::new(),
    };
    let mut sorted = routers.clone();
    sorted.sort();
    assert_eq!(sorted, expected, "the hosts' routers, linked to h0's");
    agents.sort();
    let hosts: Vec<String> = agents.iter().map(|(_, ns)| ns.rsplit('-').next().unwrap().to_string()).collect();
    assert_eq!(hosts, ["h1", "h1", "h1", "h2", "h2", "h2", "h3", "h3"], "agents 1-8 over h1..h3: {agents:?}");
    // A tool on this machine reaches every robot through the operator's port.
    let states = f.get("agent/*/state");
    assert_eq!(states.len(), 8, "{states:?}");
    assert!(f.wait(Duration::from_secs(240)).success(), "{}", f.stderr());
    assert!(processes_with(&format!("--prefix {}", f.prefix)).is_empty(), "children left after fleet up ended");
    assert!(f.equals_in_process(name, scenario, "2"), "the fleet over lab hosts changed the run");
    assert_eq!(f.metrics()["fleet"]["deadline_misses"], 0);
    assert_eq!(leftovers(&lab), Vec::<String>::new(), "fleet up removes its lab");
    f.endpoint.clone()
}

#[test]
fn a_lockstep_fleet_over_three_lab_hosts_equals_the_in_process_run() {
    lockstep_over_lab_hosts("lab", &[]);
}

/// Secure over lab hosts: QUIC to h0's address, the router's certificate naming it.
#[test]
fn a_secure_lockstep_fleet_over_three_lab_hosts_equals_the_in_process_run() {
    let endpoint = lockstep_over_lab_hosts("labsec", &["--secure"]);
    // rustls checks the router's certificate against the address dialled: the run itself
    // shows the certificate names h0's address.
    assert!(endpoint.starts_with("quic/198.1"), "{endpoint}");
}

/// Over Zenoh's UDP links (`--lab-transport udp`): a lost datagram would lose its message,
/// none is lost on a quiet lab, and the run is the same bit for bit.
#[test]
fn a_lockstep_fleet_over_udp_links_equals_the_in_process_run() {
    let endpoint = lockstep_over_lab_hosts("labudp", &["--lab-transport", "udp"]);
    assert!(endpoint.starts_with("udp/198.1"), "{endpoint}");
}

/// A router on every lab host (`--lab-routers per-host`), each linked to h0's, every agent a
/// client of its own host's: the same run, bit for bit.
#[test]
fn a_fleet_with_a_router_per_lab_host_equals_the_in_process_run() {
    lockstep_over_lab_hosts("labph", &["--lab-routers", "per-host"]);
}

/// The same, secure: every router proves the router identity to the others over QUIC.
#[test]
fn a_secure_fleet_with_a_router_per_lab_host_equals_the_in_process_run() {
    lockstep_over_lab_hosts("labphsec", &["--lab-routers", "per-host", "--secure"]);
}

/// The loss of one host's router is survived like a dead agent host: its robots brake, the
/// launcher restarts the router, its agents rejoin, the run ends `ok`; the other hosts' robots
/// never lose their controller.
#[test]
fn the_loss_of_a_hosts_router_brakes_its_robots_and_its_agents_rejoin() {
    let _ = fleet_tests::ensure_binaries();
    let scenario = "scenarios/test/switching.toml";
    let args = ["--lab-hosts", "3", "--lab-routers", "per-host", "--horizon", "6", "--no-figures"];
    let mut f = Fleet::start("labrouterloss", scenario, &args);
    let lab = f.lab.clone().unwrap();
    let _down = LabDown(lab.clone());
    wait_until(Duration::from_secs(90), "the fleet to run", || f.sim_time().filter(|&t| t > 0.5));
    // router/3 is h2's (router-K+1 runs on hK), the router of robots 4-6.
    let o = f.cli(&["chaos", "kill", "router/3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(f.wait(Duration::from_secs(240)).success(), "{}", f.stderr());
    let m = f.metrics();
    assert_eq!(m["outcome"], "ok", "{m}");
    let loss = &m["fleet"]["controller_loss"];
    assert_eq!(
        loss["losses"],
        serde_json::json!([0, 0, 0, 1, 1, 1, 0, 0]),
        "h2's robots lost their controller once: {loss}"
    );
    assert_eq!(loss["returns"], loss["losses"], "and got it back: {loss}");
    for i in 3..6 {
        assert!(loss["lost_ticks"][i].as_u64().unwrap() > 0, "{loss}");
    }
    assert_eq!(m["fleet"]["restarts"]["per_process"]["router-3"], 1, "{}", m["fleet"]["restarts"]);
    let log = std::fs::read_to_string(f.out.join("logs/agent-5.log")).unwrap();
    assert!(log.contains("rejoining"), "agent 5 says it rejoined: {log}");
    assert_eq!(leftovers(&lab), Vec::<String>::new());
}

/// `fleet lab up` makes the hosts it says (addresses, MTU, no route out), `fleet lab down`
/// removes all of it and says so again without failing.
#[test]
fn lab_up_makes_isolated_hosts_and_lab_down_removes_everything_twice() {
    let _ = fleet_tests::ensure_binaries();
    let name = format!("u{}", std::process::id() % 1_000_000);
    let _down = LabDown(name.clone());
    let o = fleet(&["lab", "up", "--hosts", "2", "--name", &name, "--mtu", "1400", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lab: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let hosts = lab["hosts"].as_array().unwrap();
    assert_eq!(hosts.len(), 3, "h0..h2: {lab}");
    let subnet = lab["subnet"].as_str().unwrap();
    assert!(subnet.starts_with("198.18.") || subnet.starts_with("198.19."), "{subnet}");
    for h in hosts {
        let ns = h["namespace"].as_str().unwrap();
        let addr = ip(&["-n", ns, "-4", "-o", "addr", "show", "dev", "eth0"]);
        assert!(addr.contains(&format!("inet {}/24", h["address"].as_str().unwrap())), "{addr}");
        assert!(ip(&["-n", ns, "link", "show", "eth0"]).contains("mtu 1400"), "{ns}");
        assert!(ip(&["-n", ns, "link", "show", "lo"]).contains("UP"), "{ns}: loopback up");
        let routes = ip(&["-n", ns, "-4", "route"]);
        assert!(!routes.contains("default"), "{ns} has no way out: {routes}");
    }
    // A second lab gets its own subnet.
    let other = format!("v{}", std::process::id() % 1_000_000);
    let _down2 = LabDown(other.clone());
    let o2 = fleet(&["lab", "up", "--hosts", "1", "--name", &other, "--json"]);
    assert!(o2.status.success(), "{}", String::from_utf8_lossy(&o2.stderr));
    let lab2: serde_json::Value = serde_json::from_slice(&o2.stdout).unwrap();
    assert_ne!(lab2["subnet"], lab["subnet"]);
    // A name in use is refused.
    let again = fleet(&["lab", "up", "--hosts", "1", "--name", &name]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("exists"), "{}", String::from_utf8_lossy(&again.stderr));
    let list = String::from_utf8_lossy(&fleet(&["lab", "list"]).stdout).into_owned();
    assert!(list.contains(&format!("lab {name}:")) && list.contains(&format!("lab {other}:")), "{list}");
    for n in [&name, &other] {
        let d = fleet(&["lab", "down", n]);
        assert!(d.status.success(), "{}", String::from_utf8_lossy(&d.stderr));
        assert!(String::from_utf8_lossy(&d.stdout).contains("removed"), "{}", String::from_utf8_lossy(&d.stdout));
        assert_eq!(leftovers(n), Vec::<String>::new());
        let d = fleet(&["lab", "down", n]);
        assert!(d.status.success());
        assert!(String::from_utf8_lossy(&d.stdout).contains("nothing left"), "{}", String::from_utf8_lossy(&d.stdout));
    }
}

/// A `fleet up --lab-hosts` killed with SIGKILL cannot remove its lab; `fleet lab down
/// --stale` finds it by its dead owner and removes it, and leaves a live one alone.
#[test]
fn the_lab_of_a_killed_fleet_is_found_and_removed_by_lab_down_stale() {
    let _ = fleet_tests::ensure_binaries();
    let live = format!("w{}", std::process::id() % 1_000_000);
    let _down = LabDown(live.clone());
    assert!(fleet(&["lab", "up", "--hosts", "1", "--name", &live]).status.success());
    let mut f = Fleet::start("labkill", "scenarios/test/switching.toml", &["--lab-hosts", "2", "--no-figures"]);
    let lab = f.lab.clone().unwrap();
    wait_until(Duration::from_secs(90), "the fleet to run", || f.sim_time().filter(|&t| t > 0.05));
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(f.pid()), nix::sys::signal::Signal::SIGKILL);
    let _ = f.wait(Duration::from_secs(10));
    // Its children see their lifeline close and end.
    wait_until(Duration::from_secs(30), "the children of the killed launcher to end", || {
        processes_with(&format!("--prefix {}", f.prefix)).is_empty().then_some(())
    });
    assert!(!leftovers(&lab).is_empty(), "a SIGKILL leaves the lab behind");
    let list = String::from_utf8_lossy(&fleet(&["lab", "list"]).stdout).into_owned();
    assert!(list.contains(&format!("lab {lab}:")), "{list}");
    let d = fleet(&["lab", "down", "--stale"]);
    assert!(d.status.success(), "{}", String::from_utf8_lossy(&d.stderr));
    assert_eq!(leftovers(&lab), Vec::<String>::new(), "{}", String::from_utf8_lossy(&d.stdout));
    assert!(!leftovers(&live).is_empty(), "a lab with no dead owner stays");
}

/// Without root, a lab is refused with the reason and nothing is made.
#[test]
fn a_lab_needs_root_and_says_so() {
    let _ = fleet_tests::ensure_binaries();
    let o = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(bin_dir().join("fleet"))
        .args(["lab", "up", "--hosts", "1", "--name", "nobody1"])
        .output()
        .expect("setpriv (util-linux)");
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("only root can make"), "{err}");
    assert_eq!(leftovers("nobody1"), Vec::<String>::new());
}

/// A `fleet up` process of the join recipe, in a lab host, killed (with its children, which
/// follow their launcher's lifeline) when dropped.
struct Launcher {
    child: fleet_tests::Reaped,
    log: std::path::PathBuf,
}

impl Launcher {
    fn start(ns: &str, wrap: &[&str], args: &[&str], log: std::path::PathBuf) -> Self {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", ns]).args(wrap).arg(bin_dir().join("fleet")).arg("up").args(args);
        let out = std::fs::File::create(&log).unwrap();
        let child =
            cmd.stdin(std::process::Stdio::null()).stdout(out.try_clone().unwrap()).stderr(out).spawn().unwrap();
        Self { child: fleet_tests::Reaped(child), log }
    }

    fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let st = wait_until(timeout, "a launcher to end", || self.child.0.try_wait().unwrap());
        if !st.success() {
            eprintln!("---- {} ----\n{}", self.log.display(), std::fs::read_to_string(&self.log).unwrap_or_default());
        }
        st
    }
}

/// The README's recipe for machines that join a run, one launcher per lab host: h0 runs the
/// router, simulator, tender-service and proxy (`--agents none`), h1..h3 each `fleet up
/// --join` with their robots. h2's launcher runs in a time namespace whose monotonic clock is
/// 1000 s ahead of everybody else's: no decision compares two hosts' clocks, so the run is
/// still the in-process run bit for bit. Every launcher exits 0 when the run ends.
#[test]
fn machines_that_join_a_run_each_with_a_launcher_of_its_own_equal_the_in_process_run() {
    let _ = fleet_tests::ensure_binaries();
    let name = format!("j{}", std::process::id() % 1_000_000);
    let _down = LabDown(name.clone());
    let o = fleet(&["lab", "up", "--hosts", "3", "--name", &name, "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lab: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let addr = |k: usize| lab["hosts"][k]["address"].as_str().unwrap().to_string();
    let router = format!("tcp/{}:7447", addr(0));
    let dir = fleet_tests::out_dir("join");
    let run_id = format!("join{}", std::process::id());
    let prefix = format!("t{}xjoin", std::process::id());
    let scenario = fleet_tests::root().join("scenarios/test/switching.toml");
    let main_out = dir.join("h0");
    let main_args = [
        scenario.to_str().unwrap(),
        "--horizon",
        "2",
        "--no-figures",
        "--quiet",
        "--listen",
        &router,
        "--insecure",
        "--agents",
        "none",
        "--run-id",
        &run_id,
        "--prefix",
        &prefix,
        "--out",
        main_out.to_str().unwrap(),
    ];
    let mut main = Launcher::start(&format!("fleet-{name}-h0"), &[], &main_args, dir.join("h0.log"));
    // The other machines run the run's own resolved scenario (OUT/scenario.toml), copied there.
    let resolved = wait_until(Duration::from_secs(30), "h0's OUT/scenario.toml", || {
        std::fs::read_to_string(main_out.join("scenario.toml")).ok().filter(|t| t.contains("[simulation]"))
    });
    let copy = dir.join("scenario.toml");
    std::fs::write(&copy, resolved).unwrap();
    let mut joiners = Vec::new();
    for (k, ids) in [(1, "1-3"), (2, "4-6"), (3, "7-8")] {
        let out = dir.join(format!("h{k}"));
        let args = [
            copy.to_str().unwrap(),
            "--join",
            &router,
            "--run-id",
            &run_id,
            "--agents",
            ids,
            "--prefix",
            &prefix,
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ];
        let wrap: &[&str] = if k == 2 { &["unshare", "--time", "--monotonic", "1000"] } else { &[] };
        let launcher = Launcher::start(&format!("fleet-{name}-h{k}"), wrap, &args, dir.join(format!("h{k}.log")));
        joiners.push((out, launcher));
    }
    // h2's agents run on a monotonic clock 1000 s ahead.
    let pid = wait_until(Duration::from_secs(60), "agent 5 to start", || {
        processes_with(&format!("--prefix {prefix}"))
            .into_iter()
            .find(|(_, c)| c.contains("/agent ") && c.contains("--id 5 "))
            .map(|(p, _)| p)
    });
    let offsets = std::fs::read_to_string(format!("/proc/{pid}/timens_offsets")).unwrap();
    assert!(offsets.lines().any(|l| l.starts_with("monotonic") && l.contains("1000")), "{offsets}");
    assert!(main.wait(Duration::from_secs(240)).success(), "h0's launcher");
    for (out, mut j) in joiners {
        assert!(j.wait(Duration::from_secs(90)).success(), "a joining launcher");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("join.json")).unwrap()).unwrap();
        assert_eq!(summary["exit_code"], 0, "{summary}");
        assert!(summary["outcome"].as_str().unwrap().contains("reached its horizon"), "{summary}");
    }
    assert!(processes_with(&format!("--prefix {prefix}")).is_empty(), "children left after the launchers ended");
    let (_, inproc) = fleet_tests::fleet_sim_metrics(
        "join-inprocess",
        &["scenarios/test/switching.toml", "--horizon", "2", "--neighbour-data", "previous-tick"],
    );
    let d = fleet_tests::trajectory_difference(&main_out.join("trajectory.csv"), &inproc.join("trajectory.csv"));
    assert_eq!(d, 0.0, "the joined fleet differs from the in-process run by {d:e}");
}

/// A machine that joins a run that is not there says so and exits 1 within its start-up
/// timeout, leaving no process behind.
#[test]
fn joining_a_run_that_is_not_there_fails_naming_what_to_check() {
    let _ = fleet_tests::ensure_binaries();
    let port = fleet_tests::free_port();
    let router = format!("tcp/127.0.0.1:{port}");
    let _r = fleet_tests::Reaped::spawn(Command::new(bin_dir().join("fleet")).args(["router", "--listen", &router]));
    let out = fleet_tests::out_dir("join-nothing");
    let prefix = format!("t{}xjoinnothing", std::process::id());
    let scenario = fleet_tests::root().join("scenarios/test/switching.toml");
    let t0 = std::time::Instant::now();
    let o = fleet(&[
        "up",
        scenario.to_str().unwrap(),
        "--join",
        &router,
        "--run-id",
        "nothere",
        "--agents",
        "1-2",
        "--prefix",
        &prefix,
        "--startup-timeout-s",
        "3",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no simulator of prefix") && err.contains(&router), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(30), "bounded by --startup-timeout-s: {:?}", t0.elapsed());
    assert!(processes_with(&format!("--prefix {prefix}")).is_empty());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("join.json")).unwrap()).unwrap();
    assert_eq!(summary["exit_code"], 1, "{summary}");
}

/// Kernel faults (`layer = "kernel"`) follow the plan's timeline on the lab's links: each is
/// applied when the run reaches its start and cleared at its end, with what the kernel dropped
/// counted in metrics.json; a delay, which needs the kernel's netem, is skipped with the reason
/// where the kernel has none.
#[test]
fn kernel_faults_follow_the_plan_on_the_lab_links_and_are_counted() {
    let _ = fleet_tests::ensure_binaries();
    let plan = fleet_tests::root().join("scenarios/lab/kernel-faults.toml");
    let args = [
        "--lab-hosts",
        "3",
        "--mode",
        "realtime",
        "--rate",
        "0.5",
        "--horizon",
        "4",
        "--no-figures",
        "--chaos",
        plan.to_str().unwrap(),
    ];
    let mut f = Fleet::start("labkernel", "scenarios/chaos/base.toml", &args);
    let lab = f.lab.clone().unwrap();
    let _down = LabDown(lab.clone());
    // While h2 is cut off (sim 2.0-2.5 s), its namespace holds the drop rules.
    wait_until(Duration::from_secs(90), "the partition of h2", || f.sim_time().filter(|&t| t > 2.1 && t < 2.4));
    let tables = ip(&["netns", "exec", &format!("fleet-{lab}-h2"), "nft", "list", "tables"]);
    assert!(tables.contains("fleetchaos1"), "the partition's rules on h2: {tables}");
    assert!(f.wait(Duration::from_secs(240)).success(), "{}", f.stderr());
    let m = f.metrics();
    let k = &m["fleet"]["kernel_faults"];
    let applied = k["applied"].as_array().unwrap();
    assert_eq!(applied.len(), 5, "{k}");
    let plan: Vec<(f64, f64)> = vec![(1.0, 2.0), (2.0, 2.5), (1.0, 3.0), (3.0, 3.3), (3.2, 3.6)];
    for a in applied {
        let i = a["fault"].as_u64().unwrap() as usize;
        let (from, until) = plan[i];
        if a["kind"] == "delay" && k["netem"] == false {
            assert!(a["skipped"].as_str().unwrap().contains("no netem"), "{a}");
            assert!(a["applied_at_s"].is_null(), "{a}");
            continue;
        }
        let (at, cleared) = (a["applied_at_s"].as_f64().unwrap(), a["cleared_at_s"].as_f64().unwrap());
        assert!(at >= from && at < from + 0.5, "fault {i} applied at {at}, planned from {from}: {a}");
        assert!(
            cleared >= until && cleared < until + 0.5,
            "fault {i} cleared at {cleared}, planned until {until}: {a}"
        );
    }
    for kind in ["loss", "partition"] {
        let a = applied.iter().find(|a| a["kind"] == kind).unwrap();
        assert!(a["dropped_packets"].as_u64().unwrap() > 0, "the kernel dropped packets for the {kind}: {a}");
    }
    // Over TCP the packets dropped on their way into h1 are re-sent by h0's stack.
    let loss = applied.iter().find(|a| a["kind"] == "loss").unwrap();
    assert!(loss["tcp_retransmits"].as_u64().unwrap() > 0, "TCP re-sent what the loss dropped: {loss}");
    assert_eq!(leftovers(&lab), Vec::<String>::new());
}

/// A run stopped in the middle of a kernel fault clears it: on a lab made with `fleet lab up`
/// (which outlives the run) no rule is left in the host's namespace.
#[test]
fn a_kernel_fault_is_cleared_when_the_run_is_stopped_in_its_middle() {
    let _ = fleet_tests::ensure_binaries();
    let name = format!("k{}", std::process::id() % 1_000_000);
    let _down = LabDown(name.clone());
    assert!(fleet(&["lab", "up", "--hosts", "2", "--name", &name]).status.success());
    let dir = fleet_tests::out_dir("labkernelstop-plan");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        "[[fault]]\nlayer = \"kernel\"\nkind = \"loss\"\nhosts = [1]\nrate = 0.01\nfrom_s = 0.2\n\n\
         [[fault]]\nlayer = \"kernel\"\nkind = \"bandwidth\"\nhosts = [2]\nkbit = 50000.0\nfrom_s = 0.2\n",
    )
    .unwrap();
    let args = ["--lab", name.as_str(), "--mode", "realtime", "--rate", "0.5", "--chaos", plan.to_str().unwrap()];
    let mut f = Fleet::start("labkernelstop", "scenarios/chaos/base.toml", &args);
    wait_until(Duration::from_secs(90), "the faults to be applied", || f.sim_time().filter(|&t| t > 0.8));
    let h1 = format!("fleet-{name}-h1");
    assert!(ip(&["netns", "exec", &h1, "nft", "list", "tables"]).contains("fleetchaos0"));
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(f.pid()), nix::sys::signal::Signal::SIGTERM);
    let st = f.wait(Duration::from_secs(60));
    assert_eq!(st.code(), Some(143), "stopped by SIGTERM: {}", f.stderr());
    assert_eq!(ip(&["netns", "exec", &h1, "nft", "list", "tables"]).trim(), "", "no rule left on h1");
    let qdisc = ip(&["netns", "exec", &format!("fleet-{name}-h2"), "tc", "qdisc", "show", "dev", "eth0"]);
    assert!(!qdisc.contains("tbf"), "no token bucket left on h2: {qdisc}");
    assert!(!leftovers(&name).is_empty(), "the lab itself stays (fleet lab up made it)");
    let m = f.metrics();
    let loss = &m["fleet"]["kernel_faults"]["applied"][0];
    assert!(loss["applied_at_s"].is_f64() && loss["cleared_at_s"].is_null(), "applied, cleared at the stop: {loss}");
}
