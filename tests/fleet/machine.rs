//! The launcher gives each child the Zenoh thread pools of its role, and `fleet hiccup`
//! measures the machine's own floor for real-time runs.

use fleet_tests::{Fleet, bin_dir, processes_with, root, wait_until};
use std::process::Command;
use std::time::Duration;

fn zenoh_runtime_of(pid: i32) -> Option<String> {
    let raw = std::fs::read(format!("/proc/{pid}/environ")).ok()?;
    raw.split(|b| *b == 0)
        .find_map(|kv| kv.strip_prefix(b"ZENOH_RUNTIME=").map(|v| String::from_utf8_lossy(v).into_owned()))
}

#[test]
fn agents_simulator_and_tender_run_zenoh_on_one_thread_the_router_and_proxy_keep_its_pools() {
    let mut f = Fleet::start("zenohruntime", "scenarios/paper/h4-g2-b2.toml", &["--horizon", "3", "--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.1));
    let needle = format!("--prefix {}", f.prefix);
    let procs = processes_with(&needle);
    let role = |p: &'static str| {
        procs.iter().filter(move |(_, c)| c.split_whitespace().next().is_some_and(|b| b.ends_with(p)))
    };
    let mut compact = 0;
    for name in ["/agent", "/simulator", "/tender-service"] {
        for (pid, cmd) in role(name) {
            let z = zenoh_runtime_of(*pid).unwrap_or_default();
            assert!(z.contains("tx: (handover: app)") && z.contains("worker_threads: 1"), "{cmd}: ZENOH_RUNTIME={z:?}");
            compact += 1;
        }
    }
    assert_eq!(compact, 10, "8 agents, the simulator and the tender-service: {procs:?}");
    for (pid, cmd) in role("/chaos") {
        assert_eq!(zenoh_runtime_of(*pid), None, "the chaos proxy keeps Zenoh's pools: {cmd}");
    }
    let st = f.wait(Duration::from_secs(60));
    assert!(st.success(), "fleet up failed: {}", f.stderr());
}

/// `fleet hiccup` sees a stall it is given (issue 31: the test asserted a share in [0, 1),
/// which no output can miss): stopped with SIGSTOP for 300 ms in the middle of its 2 s spin
/// phase, it must report a gap of at least 200 ms and at least that share of time lost. The
/// bound is a ratio to the stall injected (2/3 of it), not a wall-clock figure of the machine.
#[test]
fn hiccup_reports_a_stall_it_was_given() {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    fleet_tests::ensure_binaries();
    let child = Command::new(bin_dir().join("fleet"))
        .args(["hiccup", "--seconds", "2", "--threads", "1", "--chain-threads", "0", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = Pid::from_raw(child.id() as i32);
    std::thread::sleep(Duration::from_millis(800));
    kill(pid, Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    kill(pid, Signal::SIGCONT).unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (lost, longest) = (r["spin"]["lost_share"].as_f64().unwrap(), r["spin"]["longest_gap_us"].as_f64().unwrap());
    println!("a 300 ms stop: longest gap {longest} µs, lost share {lost}");
    assert!(longest >= 200_000.0, "the 300 ms stop shows as a gap of {longest} µs");
    assert!(lost >= 0.1, "300 ms of 2 s stopped, lost share {lost}");
}

#[test]
fn hiccup_measures_the_machine_and_refuses_a_loop_that_cannot_fit() {
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(root())
        .args(["hiccup", "--seconds", "0.2", "--threads", "1", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["spin"]["threads"], 1);
    let lost = r["spin"]["lost_share"].as_f64().unwrap();
    let longest = r["spin"]["longest_gap_us"].as_f64().unwrap();
    // A gap is time lost: the share holds at least the longest one.
    assert!(lost >= longest / 0.2e6 - 1e-9 && lost <= 1.0, "lost share {lost}, longest gap {longest} µs of 0.2 s");
    let gaps: Vec<f64> =
        r["spin"]["gaps_per_s_over_us"].as_array().unwrap().iter().map(|g| g[1].as_f64().unwrap()).collect();
    assert!(gaps.windows(2).all(|w| w[0] >= w[1]), "fewer gaps over a lower threshold: {gaps:?}");
    let p = &r["paced"];
    assert_eq!(p["ticks"], 200);
    assert!(p["deadline_misses"].as_u64().unwrap() <= 200);
    let late = p["wake_late_us"].as_array().unwrap();
    assert!(late.windows(2).all(|w| w[0].as_u64() <= w[1].as_u64()), "percentiles must rise: {late:?}");
    // The chain phase (default: two threads) runs as many ticks, each back no sooner than its work.
    let c = &r["chain"];
    assert_eq!((c["threads"].as_u64(), c["ticks"].as_u64()), (Some(2), Some(200)), "{c}");
    assert!(c["deadline_misses"].as_u64().unwrap() <= 200);
    let back = c["round_trip_us"].as_array().unwrap();
    assert!(back[0].as_u64().unwrap() >= 100, "a tick is back before its 100 µs of work: {back:?}");
    assert!(back.windows(2).all(|w| w[0].as_u64() <= w[1].as_u64()), "percentiles must rise: {back:?}");

    let bad = Command::new(bin_dir().join("fleet")).args(["hiccup", "--work-us", "1500"]).output().unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--work-us 1500") && err.contains("--period-us"), "{err}");
    let bad = Command::new(bin_dir().join("fleet")).args(["hiccup", "--chain-threads", "1"]).output().unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--chain-threads 1"), "{err}");
}
