//! Chaos integration tests: multi-process lockstep fleets whose agent-to-agent traffic crosses
//! the chaos proxy with a fault plan. Each asserts the control objective (the formation error
//! falls below a bound within a stated time after the last fault clears), that no process died
//! (`fleet up` exits 0 only then), and what the proxy and the agents counted; each prints its
//! figures. The base is scenarios/chaos/base.toml (H4 on G1, finite-time, 1 kHz); the plans
//! are scenarios/chaos/*.toml. Fault-free, the base run reaches 1e-3 rad at 28.2 s. The base
//! is sampled at 500 Hz (one tick = 2 ms): the counts below are in its ticks.

use fleet_tests::{Fleet, bin_dir, fleet_sim_metrics, out_dir, read_csv, root, wait_until};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const BASE: &str = "scenarios/chaos/base.toml";

struct Run {
    metrics: serde_json::Value,
    /// The final trajectory row (t = T).
    last: Vec<f64>,
    /// (t, formation error) per trajectory row.
    error: Vec<(f64, f64)>,
}

fn fleet_run(name: &str, plan: &str, horizon: f64, extra: &[&str]) -> Run {
    let plan_path = root().join(plan);
    let h = horizon.to_string();
    // Two agent hosts of four robots: each robot keeps its keys and its links through the
    // proxy, and the lockstep run is the same to the bit (lockstep::agent_hosts_equal_the_
    // in_process_run); 4 agent processes fewer to wake make these long runs ~1.5x faster.
    let mut args =
        vec!["--chaos", plan_path.to_str().unwrap(), "--horizon", &h, "--no-figures", "--agents-per-process", "4"];
    args.extend_from_slice(extra);
    let mut f = Fleet::start(name, BASE, &args);
    // Not a timing check: bounds a hung run. Two of these share 2 cores (nextest.toml); on
    // 2026-12-16 CI a 40 s run took over 200 s beside another.
    let st = f.wait(Duration::from_secs(60 + 8 * horizon as u64));
    assert!(st.success(), "fleet up under {plan} failed (a process died?): {}", f.stderr());
    let (head, rows) = read_csv(&f.out.join("trajectory.csv"));
    let fe = head.len() - 1;
    assert_eq!(head[fe], "formation_error");
    Run {
        metrics: f.metrics(),
        last: rows.last().unwrap().clone(),
        error: rows.iter().map(|r| (r[0], r[fe])).collect(),
    }
}

/// First time from which the error stays below `bound` to the end (None if it never does).
fn settled_at(error: &[(f64, f64)], bound: f64) -> Option<f64> {
    let last_bad = error.iter().rposition(|&(_, e)| e.is_nan() || e >= bound);
    match last_bad {
        None => error.first().map(|p| p.0),
        Some(k) => error.get(k + 1).map(|p| p.0),
    }
}

/// Asserts the objective: below `bound` within `within` s after `cleared` (the end of the last
/// fault), and stays there to the horizon. The horizon must leave at least 3 s past
/// `cleared + within`, or a run that never settled before its last rows would pass (issue 31:
/// every case had `cleared + within` at the horizon, so the time bound could not fail). The
/// lockstep chaos runs replay bit for bit from their seed, so each case's `within` is its
/// measured recovery time (printed, and stated at the call) plus about 2 s.
fn assert_recovers(name: &str, r: &Run, cleared: f64, bound: f64, within: f64) -> f64 {
    let horizon = r.error.last().unwrap().0;
    assert!(
        horizon - (cleared + within) >= 3.0,
        "{name}: horizon {horizon} s leaves no room past {cleared} + {within} s: this check could not fail"
    );
    let at = settled_at(&r.error, bound);
    let fin = r.error.last().unwrap().1;
    let worst = fleet_tests::max_or_nan(r.error.iter().filter(|p| p.0 >= cleared).map(|p| p.1));
    println!(
        "{name}: formation error below {bound:e} from t = {} s (last fault cleared at {cleared} s, allowed {within} s); \
         at T: {fin:.3e}; worst after clearing: {worst:.3e}",
        at.map_or("never".into(), |t| format!("{t:.2}"))
    );
    let at = at.unwrap_or_else(|| panic!("{name}: the formation error never stays below {bound:e} (final {fin:e})"));
    assert!(
        at - cleared <= within,
        "{name}: below {bound:e} only {:.2} s after the last fault cleared (allowed {within} s)",
        at - cleared
    );
    at
}

fn links(r: &Run) -> Vec<serde_json::Value> {
    r.metrics["chaos"]["links"].as_array().cloned().unwrap_or_default()
}

fn sum(links: &[serde_json::Value], field: &str) -> u64 {
    links.iter().map(|l| l[field].as_u64().unwrap()).sum()
}

fn agent_counter(r: &Run, id: usize, field: &str) -> u64 {
    r.metrics["agents"].as_array().unwrap().iter().find(|a| a["id"] == id).unwrap()["counters"][field].as_u64().unwrap()
}

/// |measured - expected| within 4.5 standard errors of a binomial count.
fn assert_rate(what: &str, count: u64, trials: u64, p: f64) {
    let sd = (trials as f64 * p * (1.0 - p)).sqrt();
    let expected = trials as f64 * p;
    println!("{what}: {count} of {trials} ({:.4}, configured {p})", count as f64 / trials as f64);
    assert!(
        (count as f64 - expected).abs() <= 4.5 * sd,
        "{what}: {count} of {trials}, expected {expected:.0} ± {sd:.0}"
    );
}

/// Ticks per second of the base scenario (control period 2 ms).
const TICKS_PER_S: f64 = 500.0;

/// Ticks of the base scenario in `seconds`.
fn ticks(seconds: f64) -> u64 {
    (seconds * TICKS_PER_S).round() as u64
}

/// Messages each link carries during [from, until) (one per tick of its sender).
const G1_LINKS: u64 = 18;
fn window_messages(from_s: f64, until_s: f64) -> u64 {
    ticks(until_s - from_s) * G1_LINKS
}

#[test]
fn delay_20ms_jitter_5ms_on_every_link() {
    let r = fleet_run("chaos-delay", "scenarios/chaos/delay.toml", 35.0, &[]);
    // Measured 2026-12-22: below 1e-3 from 25.98 s.
    assert_recovers("delay 20 ± 5 ms", &r, 20.0, 1e-3, 8.0);
    let l = links(&r);
    assert_eq!(sum(&l, "delayed"), window_messages(2.0, 20.0), "every message in the window is delayed");
    assert_eq!(sum(&l, "dropped"), 0);
}

#[test]
fn ten_percent_independent_loss() {
    let r = fleet_run("chaos-loss", "scenarios/chaos/loss.toml", 35.0, &[]);
    // Measured 2026-12-22: below 1e-3 from 28.11 s.
    assert_recovers("10 % loss", &r, 20.0, 1e-3, 10.0);
    assert_rate("proxy loss", sum(&links(&r), "dropped"), window_messages(2.0, 20.0), 0.1);
}

#[test]
fn thirty_percent_gilbert_elliott_loss_on_robot_4() {
    let r = fleet_run("chaos-burst", "scenarios/chaos/burst.toml", 35.0, &[]);
    // Measured 2026-12-22: below 1e-3 from 28.07 s.
    assert_recovers("Gilbert-Elliott 30 % on robot 4", &r, 20.0, 1e-3, 10.0);
    let l = links(&r);
    let on4: Vec<_> = l.iter().filter(|x| x["from"] == 4 || x["to"] == 4).cloned().collect();
    let others: Vec<_> = l.iter().filter(|x| x["from"] != 4 && x["to"] != 4).cloned().collect();
    assert_eq!(on4.len(), 4, "robot 4 has 2 in- and 2 out-links in G1");
    assert_eq!(sum(&others, "dropped"), 0, "only robot 4's links lose messages");
    let trials = ticks(18.0) * 4;
    let dropped = sum(&on4, "dropped");
    // Bursty losses are correlated: allow 3x the binomial spread.
    let rate = dropped as f64 / trials as f64;
    println!("robot 4's links lost {dropped} of {trials} ({rate:.4}, stationary rate 0.30)");
    assert!((rate - 0.3).abs() < 0.03, "Gilbert-Elliott loss {rate}");
}

#[test]
fn duplication_and_reordering() {
    let r = fleet_run("chaos-dup", "scenarios/chaos/dup-reorder.toml", 35.0, &[]);
    // Measured 2026-12-22: below 1e-3 from 28.01 s.
    assert_recovers("20 % duplication + 20 % reordering", &r, 20.0, 1e-3, 10.0);
    let l = links(&r);
    let n = window_messages(2.0, 20.0);
    assert_rate("proxy duplicated", sum(&l, "duplicated"), n, 0.2);
    assert_rate("proxy reordered", sum(&l, "reordered"), n, 0.2);
    let dup: u64 = (1..=8).map(|i| agent_counter(&r, i, "duplicates")).sum();
    let stale: u64 = (1..=8).map(|i| agent_counter(&r, i, "stale")).sum();
    println!("agents dropped {dup} duplicates and {stale} stale (reordered) samples, never used");
    assert!(dup > n / 10 && stale > n / 10, "agents must see and drop the duplicates and reordered samples");
}

#[test]
fn robot_4_isolated_for_5s_then_healed() {
    let r = fleet_run("chaos-isolate", "scenarios/chaos/isolate.toml", 46.0, &[]);
    // Measured 2026-12-22: below 1e-3 from 40.22 s.
    assert_recovers("robot 4 isolated 5-10 s", &r, 10.0, 1e-3, 32.0);
    // Silence rule: robot 4 holds its neighbours' last data for 0.5 s (the timeout), then
    // leaves them out: 4.5 s of ticks without neighbours, then fresh data after healing.
    let expected = ticks(4.5);
    let band = (expected - 25)..=(expected + 25);
    let silent = agent_counter(&r, 4, "silent_neighbours");
    println!(
        "robot 4 computed {silent} ticks without (some) neighbours: isolation 5 s - timeout 0.5 s = {expected} ticks"
    );
    assert!(band.contains(&silent), "silent ticks of robot 4: {silent}");
    let silent3 = agent_counter(&r, 3, "silent_neighbours");
    assert!(band.contains(&silent3), "robot 3 listens to 4: {silent3}");
    assert_eq!(agent_counter(&r, 1, "silent_neighbours"), 0, "robot 1 does not listen to robot 4");
    let dropped: u64 =
        links(&r).iter().filter(|x| x["from"] == 4 || x["to"] == 4).map(|x| x["dropped"].as_u64().unwrap()).sum();
    assert_eq!(dropped, ticks(5.0) * 4, "every message on robot 4's 4 links for 5 s");
}

#[test]
fn spanning_tree_graph_changes_every_5s() {
    let r = fleet_run("chaos-switches", "scenarios/chaos/spanning-switches.toml", 46.0, &[]);
    // Measured 2026-12-22: below 1e-3 from 40.75 s.
    assert_recovers("a new spanning-tree graph every 5 s, 5-20 s", &r, 20.0, 1e-3, 22.0);
    for i in 1..=8 {
        let v =
            r.metrics["agents"].as_array().unwrap().iter().find(|a| a["id"] == i).unwrap()["topology_version"].clone();
        assert_eq!(v, 5, "robot {i} saw the 4 switches through the relay");
    }
    assert_eq!(r.metrics["chaos"]["topology_version"], 5);
}

#[test]
fn graph_without_spanning_tree_for_5s_and_back() {
    let r = fleet_run("chaos-nospan", "scenarios/chaos/no-spanning-tree.toml", 46.0, &[]);
    // Measured 2026-12-22: below 1e-3 from 40.29 s.
    assert_recovers("two islands 5-10 s", &r, 10.0, 1e-3, 32.0);
}

#[test]
fn switch_from_g1_to_g2_gives_the_mirrored_formation() {
    let r = fleet_run("chaos-g2", "scenarios/chaos/g1-to-g2.toml", 60.0, &["--record-every", "0.1"]);
    // The recorder measures the error under the gauge in force: after the switch, Φ of G2.
    // Measured 2026-12-22: below 1e-3 from 55.30 s.
    assert_recovers("G1 -> G2 at 1 s (mirrored formation)", &r, 1.0, 1e-3, 55.5);
    // Under Φ = diag(-1,-1,-1,1,...,1) an error below 1e-3 means r̄_i = -r̄_j for robots
    // i in {1,2,3}, j in {4..8} (Remark 3): the mirrored formation.
    assert_eq!(r.metrics["chaos"]["topology_version"], 2);
    let h = r.metrics["inputs"]["h"].as_array().unwrap();
    let r_bar = |i: usize| {
        let q = [r.last[1 + 7 * (i - 1)], r.last[2 + 7 * (i - 1)]];
        [q[0] - h[i - 1][0].as_f64().unwrap(), q[1] - h[i - 1][1].as_f64().unwrap()]
    };
    let c = r_bar(8);
    for i in 1..=3 {
        for j in 4..=8 {
            let (a, b) = (r_bar(i), r_bar(j));
            let mirror = ((a[0] + b[0]).powi(2) + (a[1] + b[1]).powi(2)).sqrt();
            assert!(mirror < 2e-3, "robots {i} and {j} are not mirrored: |r_i + r_j| = {mirror:e}");
        }
    }
    println!("mirrored formation: r̄ of robots 4-8 = {c:?}, robots 1-3 at its negative");
}

/// The in-process twin of `Fleet::run_to_end` (same plan, horizon and rows); its output dir.
fn twin_run(name: &str, plan: &str) -> PathBuf {
    fleet_sim_metrics(name, &[BASE, "--chaos", plan, "--horizon", "8", "--record-every", "0.002"]).1
}

/// Largest |difference| over every cell of two runs' trajectory.csv (same header and shape,
/// NaN only against NaN: `fleet_tests::trajectory_difference`).
fn max_difference(a: &Path, b: &Path) -> f64 {
    fleet_tests::trajectory_difference(&a.join("trajectory.csv"), &b.join("trajectory.csv"))
}

/// The seed is the run: two lockstep runs of one plan are bit-identical, another seed gives
/// another run, and the multi-process run equals its in-process twin (same fault engine,
/// relay routing and agent inbox) bit for bit.
#[test]
fn a_chaos_run_replays_from_its_seed() {
    let plan = "scenarios/chaos/replay.toml";
    let a = Fleet::run_to_end("chaos-replay-a", BASE, plan, &[]);
    let b = Fleet::run_to_end("chaos-replay-b", BASE, plan, &[]);
    let c = Fleet::run_to_end("chaos-replay-c", BASE, plan, &["--seed", "99"]);
    // The same run with the proxy hosting the Zenoh router (11 processes).
    let d = Fleet::run_to_end("chaos-replay-d", BASE, plan, &["--proxy-hosts-router"]);
    let twin = twin_run("chaos-replay-twin", plan);
    let ra = read_csv(&a.join("trajectory.csv")).1;
    let diff = |p: &Path| max_difference(&a, p);
    let (same, other, inproc, hosted) = (diff(&b), diff(&c), diff(&twin), diff(&d));
    println!(
        "same seed: max |difference| {same:e}; seed 99: {other:e}; in-process twin: {inproc:e}; proxy hosting the \
         router: {hosted:e}; over {} rows",
        ra.len()
    );
    assert_eq!(hosted, 0.0, "the layout of the processes must not change the run");
    assert_eq!(same, 0.0, "two runs with one seed must be bit-identical");
    assert_eq!(inproc, 0.0, "the fleet must equal its in-process twin");
    assert!(other > 1e-9, "another seed must give another run");
}

/// `fleet chaos apply` / `clear` at runtime: an invalid plan is refused with the field and the
/// reason, a valid one takes effect (the proxy counts drops), clear makes it transparent.
#[test]
fn runtime_plans_are_validated_applied_and_cleared() {
    let f = Fleet::start("chaos-runtime", BASE, &["--horizon", "12", "--no-figures"]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.5));
    let dir = out_dir("chaos-runtime-plans");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let bad = write("bad.toml", "[[fault]]\nkind = \"loss\"\nrate = 1.5\n");
    let o = f.cli(&["chaos", "apply", &bad]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("fault[0].rate") && err.contains("probability"), "{err}");
    let robot = write("robot.toml", "[[fault]]\nkind = \"partition\"\nagents = [9]\n");
    let o = f.cli(&["chaos", "apply", &robot]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("robot 9"), "robot 9 must be refused");
    let switch = write("switch.toml", "[[switch]]\nat_s = 5.0\nedges = [{ from = 1, to = 2, weight = 1.0 }]\n");
    let o = f.cli(&["chaos", "apply", &switch]);
    assert!(
        !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("scenario"),
        "runtime switches are refused"
    );

    let good = write("good.toml", "seed = 5\n[[fault]]\nkind = \"loss\"\nrate = 0.5\n");
    let o = f.cli(&["chaos", "apply", &good]);
    assert!(o.status.success(), "valid plan refused: {}", String::from_utf8_lossy(&o.stderr));
    let dropped = |f: &Fleet| -> u64 {
        f.get("chaos/state")
            .first()
            .map_or(0, |s| s["links"].as_array().unwrap().iter().map(|l| l["dropped"].as_u64().unwrap()).sum())
    };
    wait_until(Duration::from_secs(30), "the proxy to drop messages", || (dropped(&f) > 1000).then_some(()));
    let st = f.get("chaos/state");
    assert_eq!(st[0]["faults"][0]["active"], true, "{}", st[0]);
    assert_eq!(st[0]["seed"], 5);
    let o = f.cli(&["chaos", "clear"]);
    assert!(o.status.success());
    let after = dropped(&f);
    let t0 = f.sim_time().unwrap();
    wait_until(Duration::from_secs(30), "sim time to move on", || f.sim_time().filter(|&t| t > t0 + 0.5));
    assert_eq!(dropped(&f), after, "no drop after clear");
    assert!(f.get("chaos/state")[0]["faults"].as_array().unwrap().is_empty());
    let mut f = f;
    assert!(f.wait(Duration::from_secs(120)).success(), "{}", f.stderr());
}

/// The proxy checks itself (as Toxiproxy's tests do): through a realtime proxy with a plan of
/// 20 ms ± 5 ms delay and 10 % loss, the measured median one-way delay is the configured one
/// plus what the path adds, and the measured loss rate's 99 % interval holds 0.1.
/// What the path adds is measured in the same run: the proxy path crosses the router twice
/// (sender → router → proxy → router → receiver), the direct path (interleaved, same router)
/// once, and the delay line reports how late it woke after each due instant. The proxy never
/// hands a message on early, so the lower bound is tight (1 ms); the upper bound leaves 5 ms
/// for the machine's scheduling latency beyond what the delay line sees (two CI runs on
/// 2026-12-17: 23.5 and 24.0 ms against 21.7 ms, idle here 0.2-0.8 ms over), which still
/// tells the configured delay from none (~1 ms), from twice it (~40 ms) and from a unit slip.
#[test]
fn the_proxy_delays_and_loses_what_its_plan_says() {
    fleet_tests::ensure_binaries();
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(root())
        .args(["chaos", "probe", "--plan", "scenarios/chaos/probe.toml", "--samples", "3000", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f = |a: &str, b: &str| r[a][b].as_f64().unwrap();
    let (p50, direct, late) = (f("proxy_ms", "p50"), f("direct_ms", "p50"), f("delay_line_late_us", "p50") * 1e-3);
    let ci = [r["loss_ci99"][0].as_f64().unwrap(), r["loss_ci99"][1].as_f64().unwrap()];
    let expected = 20.0 + 2.0 * direct + late;
    println!(
        "probe: median delay {p50:.3} ms (configured 20 + 2 x direct {direct:.3} + delay line late {late:.3} = \
         {expected:.3}), loss {:.4} (99 % CI {:.4}..{:.4}, configured 0.1), proxy processing {}, delay line late {}",
        r["loss_rate"], ci[0], ci[1], r["processing_us"], r["delay_line_late_us"]
    );
    assert!(f("delay_line_late_us", "count") > 2000.0, "every delivered message went through the delay line");
    // The upper side is the machine's: 5 ms, plus the spread the direct path showed in the same
    // run (p99 - p50), so a busy machine widens it by what it measurably did to an
    // undelayed message (issue 31: the fixed +5 ms failed a CI run).
    let spread = f("direct_ms", "p99") - direct;
    let upper = expected + 5.0 + spread;
    assert!(
        expected - 1.0 < p50 && p50 < upper,
        "median delay {p50} ms, expected {expected} ms (-1, +5 + the direct path's spread {spread:.3} ms)"
    );
    assert!(f("proxy_ms", "min") >= 15.0 - 0.5, "uniform jitter of 5 ms never delays less than 15 ms");
    assert!(ci[0] <= 0.1 && 0.1 <= ci[1], "loss {} with 99 % interval {ci:?}", r["loss_rate"]);
    assert_eq!(r["sent"], 3000);
}

/// `fleet chaos sweep` end to end on a small grid, as the preset of `fleet sweep` it is: the
/// base scenario it sweeps, the CSV and report of `fleet sweep` with the margins it adds, the
/// jitter following the delay in every point's own scenario file, and the heat map (the
/// fault-free corner converges, a delay past the silence timeout does not).
#[test]
fn the_sweep_writes_its_table_heat_map_and_margins() {
    fleet_tests::ensure_binaries();
    let out = out_dir("chaos-sweep");
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(root())
        .args(["chaos", "sweep", "--delays-ms", "0,800", "--losses", "0,0.5", "--horizon", "35", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{stdout}");
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&head[..4], ["index", "chaos.fault.0.fixed_ms", "chaos.fault.1.rate", "status"]);
    let dir = head.iter().position(|h| *h == "dir").unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4);
    let point = |d: &str, l: &str| rows.iter().find(|r| r[1] == d && r[2] == l).unwrap().clone();
    assert_eq!(point("0", "0")[3], "ok", "the fault-free fleet converges");
    assert_eq!(point("800", "0")[3], "not converged", "800 ms is past the 0.5 s silence timeout");
    assert!(stdout.contains("largest delay that converges without loss: 0 ms"), "{stdout}");
    // The jitter follows the delay in the point's own scenario: 0.25 × 800 ms.
    let text = std::fs::read_to_string(out.join(point("800", "0.5")[dir]).join("scenario.toml")).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    let fault = &v["chaos"]["fault"];
    assert_eq!((fault[0]["fixed_ms"].as_float(), fault[0]["jitter_ms"].as_float()), (Some(800.0), Some(200.0)));
    assert_eq!(fault[1]["rate"].as_float(), Some(0.5));
    assert!(out.join("base.toml").is_file(), "the scenario the preset sweeps is kept");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Margins of") && md.contains("| `chaos.fault.0.fixed_ms` |"), "{md}");
    if md.contains("heatmap.png") {
        assert!(std::fs::metadata(out.join("heatmap.png")).unwrap().len() > 1000);
    }
}

/// Sensor and actuator faults: the agent holds its last measurement, the plant its last
/// torque; the lockstep fleet equals its in-process twin bit for bit and the simulator counts
/// what its links did. Realtime refuses them before starting the plant.
#[test]
fn sensor_and_actuator_faults_replay_in_the_fleet_and_in_process() {
    let plan = "scenarios/chaos/plant-links.toml";
    let a = Fleet::run_to_end("chaos-plant-links", BASE, plan, &[]);
    let twin = twin_run("chaos-plant-links-twin", plan);
    let worst = max_difference(&a, &twin);
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(a.join("metrics.json")).unwrap()).unwrap();
    let links = m["plant_links"].as_array().unwrap();
    let get = |from: u64, to: u64, f: &str| {
        links.iter().find(|l| l["from"] == from && l["to"] == to).map_or(0, |l| l[f].as_u64().unwrap())
    };
    println!(
        "plant links: fleet vs in-process max |difference| {worst:e}; sensor 0->2 delayed {}, sensor 0->1 dropped {}, \
         actuator 5->0 dropped {}, actuator 1->0 dropped {}",
        get(0, 2, "delayed"),
        get(0, 1, "dropped"),
        get(5, 0, "dropped"),
        get(1, 0, "dropped")
    );
    assert_eq!(worst, 0.0, "the fleet must equal its in-process twin");
    assert_eq!(
        get(0, 2, "delayed") + get(0, 2, "dropped"),
        ticks(8.0) + 1,
        "robot 2's every sample (ticks 0..=4000) is delayed, unless lost"
    );
    assert_rate("sensor 0->1 loss", get(0, 1, "dropped"), ticks(5.0), 0.2);
    assert!(get(5, 0, "dropped") >= ticks(0.2), "robot 5's actuator cut for 0.2 s");

    let mut f =
        Fleet::start("chaos-plant-rt", BASE, &["--chaos", root().join(plan).to_str().unwrap(), "--mode", "realtime"]);
    let st = f.wait(Duration::from_secs(60));
    assert!(!st.success());
    assert!(f.stderr().contains("lockstep only"), "{}", f.stderr());
}
