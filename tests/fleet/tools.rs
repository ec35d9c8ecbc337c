//! The fleet with the standard Zenoh tools and the scriptable CLI (issue "standard Zenoh
//! tools"): the unmodified zenoh-cli (PyPI 0.7.0, run as `python3 -m zenoh_cli`) with our
//! decoder package, the router's admin space, FLEET_CONNECT / ZENOH_CONFIG, `--json` on every
//! reading command, `fleet sub --stats`, `fleet keys`, completions, and `fleet up` from any
//! directory with a one-line JSON summary.

use fleet_tests::{Fleet, bin_dir, ensure_binaries, out_dir, wait_until};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs `cmd` to its end, killing it after `timeout` (its output so far is returned).
fn bounded(mut cmd: Command, timeout: Duration) -> Output {
    let child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("starting a tool");
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(timeout) {
        Ok(o) => o.expect("waiting for a tool"),
        Err(_) => {
            let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), nix::sys::signal::Signal::SIGKILL);
            rx.recv_timeout(Duration::from_secs(5)).expect("a killed tool ends").expect("its output")
        }
    }
}

/// Runs a streaming tool until it printed `lines` lines (or `timeout`), then kills it and
/// returns those lines.
fn first_lines(mut cmd: Command, lines: usize, timeout: Duration, file: &Path) -> Vec<String> {
    let mut child = cmd
        .stdout(std::fs::File::create(file).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting a streaming tool");
    let deadline = Instant::now() + timeout;
    let read = || std::fs::read_to_string(file).unwrap_or_default();
    while Instant::now() < deadline && read().lines().count() < lines && matches!(child.try_wait(), Ok(None)) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    read().lines().take(lines).map(String::from).collect()
}

fn zenoh_cli(endpoint: &str) -> Command {
    let mut c = fleet_tests::python();
    c.args(["-m", "zenoh_cli", "--mode", "client", "--connect", endpoint]);
    c.args(["--cfg", "scouting/multicast/enabled:false"]);
    c
}

fn json_lines(o: &Output) -> Vec<Value> {
    let text = String::from_utf8_lossy(&o.stdout);
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not one JSON object per line ({e}): {l}")))
        .collect()
}

/// `fleet <args>` with the fleet found through the environment only (no --connect/--prefix).
fn fleet_env(f: &Fleet, args: &[&str]) -> Command {
    let mut c = Command::new(bin_dir().join("fleet"));
    c.args(args).env("FLEET_CONNECT", &f.endpoint).env("FLEET_PREFIX", &f.prefix).env_remove("ZENOH_CONFIG");
    c
}

#[test]
fn standard_zenoh_tools_and_the_scriptable_cli_read_a_running_fleet() {
    let f = Fleet::start(
        "tools",
        "scenarios/paper/h4-g2-b2.toml",
        // A tenth of the wall clock: the tools need a fleet that runs, not one that keeps a
        // 1 kHz pace (12 processes on 2 cores miss most 1 kHz deadlines on a busy day, and
        // this high-gain law diverges on torques held that long).
        // A process per robot through `fleet router` (the sessions and keys asserted below).
        &["--mode", "realtime", "--rate", "0.1", "--horizon", "120", "--no-figures", "--agents-per-process", "1"],
    );
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let p = f.prefix.clone();
    let ep = f.endpoint.clone();
    let wait = Duration::from_secs(30);

    // Finding the fleet: OUT/endpoint and the export line on stdout.
    assert_eq!(std::fs::read_to_string(f.out.join("endpoint")).unwrap().trim(), ep);
    let export = format!("export FLEET_CONNECT={ep} FLEET_PREFIX={p} FLEET_RUN_ID={}", f.run_id());
    assert!(f.stdout().contains(&export), "no `{export}` in {}", f.stdout());

    // The router's admin space answers the unmodified zenoh-cli.
    let o = bounded(
        {
            let mut c = zenoh_cli(&ep);
            c.args(["get", "-s", "@/*/router", "--decoder", "json"]);
            c
        },
        wait,
    );
    let routers = json_lines(&o);
    assert_eq!(routers.len(), 1, "{}", String::from_utf8_lossy(&o.stderr));
    assert!(routers[0]["locators"].as_array().unwrap().iter().any(|l| l == &Value::String(ep.clone())), "{routers:?}");
    assert!(routers[0]["sessions"].as_array().unwrap().len() >= 12, "router, simulator, proxy, tender, 8 agents");

    // zenoh-cli with our decoder: every binary message of robot 1 as JSON (and its JSON
    // checkpoints as they are).
    let file = f.out.join("zenoh-cli-sub.txt");
    let lines = first_lines(
        {
            let mut c = zenoh_cli(&ep);
            c.args(["subscribe", "-k", &format!("{p}/agent/1/**"), "--decoder", "formation"]);
            c
        },
        40,
        wait,
        &file,
    );
    assert_eq!(lines.len(), 40, "zenoh-cli printed {lines:?}");
    let mut schemas = BTreeMap::<String, BTreeSet<String>>::new();
    let is_checkpoint = |v: &Value| v["robot"] == 1 && v["theta_hat"].is_array() && v["s_bar"].is_array();
    for l in &lines {
        let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"));
        if v.get("schema").is_none() && is_checkpoint(&v) {
            continue;
        }
        let schema = v["schema"].as_str().unwrap_or_else(|| panic!("no schema: {l}")).to_string();
        let who = if schema.ends_with("bundle/v1") { &v["to"] } else { &v["robot"] };
        assert_eq!(who, 1, "{l}");
        schemas.entry(schema).or_default().extend(v.as_object().unwrap().keys().cloned());
    }
    let want = ["formation/bundle/v1", "formation/sensor/v1", "formation/shared/v1", "formation/torque/v1"];
    assert_eq!(schemas.keys().map(String::as_str).collect::<Vec<_>>(), want, "{lines:?}");

    // `fleet sub --json` (found through FLEET_CONNECT / FLEET_PREFIX) prints the same objects.
    let o = bounded(fleet_env(&f, &["sub", &format!("{p}/agent/1/**"), "--json", "--count", "60"]), wait);
    let ours = json_lines(&o);
    assert_eq!(ours.len(), 60, "{}", String::from_utf8_lossy(&o.stderr));
    let mut our_schemas = BTreeMap::<String, BTreeSet<String>>::new();
    for s in &ours {
        assert!(s["key"].as_str().unwrap().starts_with(&format!("{p}/agent/1/")), "{s}");
        assert_eq!(s["kind"], "put");
        let v = &s["value"];
        if s["key"].as_str().unwrap().ends_with("/checkpoint") {
            assert!(is_checkpoint(v), "{s}");
            continue;
        }
        our_schemas
            .entry(v["schema"].as_str().unwrap().to_string())
            .or_default()
            .extend(v.as_object().unwrap().keys().cloned());
    }
    for (schema, fields) in &schemas {
        assert_eq!(our_schemas.get(schema), Some(fields), "fleet sub --json and zenoh-cli disagree on {schema}");
    }

    // JSON state with zenoh-cli, and liveliness.
    let o = bounded(
        {
            let mut c = zenoh_cli(&ep);
            c.args(["get", "-s", &format!("{p}/agent/*/state"), "--decoder", "json"]);
            c
        },
        wait,
    );
    let mut ids: Vec<u64> = json_lines(&o).iter().map(|s| s["id"].as_u64().unwrap()).collect();
    ids.sort();
    assert_eq!(ids, (1..=8).collect::<Vec<_>>());
    let o = bounded(
        {
            let mut c = zenoh_cli(&ep);
            c.args(["liveliness", "get", "-k", &format!("{p}/alive/**"), "-t", "3"]);
            c
        },
        wait,
    );
    assert_eq!(json_lines(&o).len(), 11, "8 agents, simulator, proxy, tender: {}", String::from_utf8_lossy(&o.stdout));

    // `fleet get --json`: one object per reply.
    let o = bounded(fleet_env(&f, &["get", &format!("{p}/agent/*/state"), "--json"]), wait);
    let replies = json_lines(&o);
    assert_eq!(replies.len(), 8, "{}", String::from_utf8_lossy(&o.stderr));
    assert!(replies.iter().all(|r| r["ok"] == true && r["value"]["counters"].is_object()), "{replies:?}");

    // ZENOH_CONFIG alone finds the fleet too (a Zenoh JSON5 file naming the endpoint).
    let conf = f.out.join("client.json5");
    std::fs::write(
        &conf,
        format!("{{ mode: \"client\", connect: {{ endpoints: [\"{ep}\"] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"),
    )
    .unwrap();
    let mut c = Command::new(bin_dir().join("fleet"));
    c.args(["get", &format!("{p}/sim/state"), "--json"]).env("ZENOH_CONFIG", &conf).env_remove("FLEET_CONNECT");
    let o = bounded(c, wait);
    assert_eq!(json_lines(&o)[0]["value"]["robots"], 8, "{}", String::from_utf8_lossy(&o.stderr));

    // `fleet tender state --json`, `fleet chaos state --json`: one line each.
    for what in ["tender", "chaos"] {
        let o = bounded(fleet_env(&f, &[what, "state", "--json"]), wait);
        let v = json_lines(&o);
        assert_eq!(v.len(), 1, "{what}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(v[0].is_object());
    }

    // `fleet sub --stats`: rate and bandwidth per key.
    let o = bounded(
        fleet_env(&f, &["sub", &format!("{p}/agent/*/sensor"), "--stats", "--json", "--duration", "2.5"]),
        wait,
    );
    let stats = json_lines(&o);
    let total: Vec<&Value> = stats.iter().filter(|s| s["window"] == "total").collect();
    assert_eq!(total.len(), 8, "one total per robot's sensor key: {stats:?}");
    for s in &total {
        assert!(s["messages"].as_u64().unwrap() > 0 && s["rate_hz"].as_f64().unwrap() > 0.0, "{s}");
        assert_eq!(s["bytes"].as_u64().unwrap(), 64 * s["messages"].as_u64().unwrap(), "a sensor sample is 64 bytes");
    }
    assert!(stats.iter().any(|s| s["window"] == "1s"), "per-second lines: {stats:?}");
    // A clean end says nothing alarming (issue 31: 24 `ERROR Received Data for unknown
    // key_expr` lines when the session closed with samples in flight; 3 of 5 tries before the
    // fix, 0 of 10 after).
    for _ in 0..3 {
        let o = bounded(fleet_env(&f, &["sub", &format!("{p}/**"), "--stats", "--duration", "1"]), wait);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("ERROR"), "fleet sub --stats logged errors at its end: {err}");
    }

    // `fleet keys`: the keys in use, from the admin space.
    let o = bounded(fleet_env(&f, &["keys", "--json"]), wait);
    let keys: BTreeMap<String, Value> =
        json_lines(&o).into_iter().map(|k| (k["key"].as_str().unwrap().to_string(), k)).collect();
    let sensor3 = &keys[&format!("{p}/agent/3/sensor")];
    assert!(sensor3["publishers"].as_u64().unwrap() >= 1 && sensor3["subscribers"].as_u64().unwrap() >= 1, "{sensor3}");
    assert_eq!(keys[&format!("{p}/agent/3/state")]["queryables"], 1);
    assert_eq!(keys[&format!("{p}/alive/agent/3")]["tokens"], 1);
    assert!(keys.keys().all(|k| k.starts_with(&format!("{p}/"))), "only this prefix: {:?}", keys.keys());

    drop(f);
}

/// An agent host's batches read by third parties: zenoh-cli with our decoder and `fleet sub
/// --json` show each of the four batches as its entries, every entry of a robot of the host.
#[test]
fn a_hosts_batches_are_read_entry_by_entry_by_zenoh_cli_and_fleet_sub() {
    let f = Fleet::start(
        "tools-batches",
        "scenarios/paper/h4-g2-b2.toml",
        &["--agents-per-process", "4", "--horizon", "20", "--no-figures"],
    );
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.05));
    let (p, wait) = (f.prefix.clone(), Duration::from_secs(30));
    let check = |v: &Value, schemas: &mut BTreeSet<String>| {
        let schema = v["schema"].as_str().unwrap_or_else(|| panic!("no schema: {v}"));
        schemas.insert(schema.to_string());
        let entries = v["entries"].as_array().unwrap_or_else(|| panic!("no entries: {v}"));
        assert!(!entries.is_empty(), "{v}");
        for e in entries {
            let robot = e.get("robot").or_else(|| e.get("to")).and_then(Value::as_u64).unwrap();
            assert!((1..=4).contains(&robot), "robot {robot} in host 1-4's batch: {v}");
        }
    };
    let file = f.out.join("zenoh-cli-host.txt");
    let lines = first_lines(
        {
            let mut c = zenoh_cli(&f.endpoint);
            c.args(["subscribe", "-k", &format!("{p}/host/1-4/*"), "--decoder", "formation"]);
            c
        },
        40,
        wait,
        &file,
    );
    assert_eq!(lines.len(), 40, "zenoh-cli printed {lines:?}");
    let mut schemas = BTreeSet::new();
    for l in &lines {
        check(&serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")), &mut schemas);
    }
    let want = [
        "formation/bundle-batch/v1",
        "formation/sensor-batch/v1",
        "formation/shared-batch/v1",
        "formation/torque-batch/v1",
    ];
    assert_eq!(schemas.iter().map(String::as_str).collect::<Vec<_>>(), want, "{lines:?}");
    let o = bounded(fleet_env(&f, &["sub", &format!("{p}/host/1-4/*"), "--json", "--count", "40"]), wait);
    let ours = json_lines(&o);
    assert_eq!(ours.len(), 40, "{}", String::from_utf8_lossy(&o.stderr));
    let mut our_schemas = BTreeSet::new();
    for s in &ours {
        check(&s["value"], &mut our_schemas);
    }
    assert_eq!(our_schemas, schemas, "fleet sub and zenoh-cli see the same schemas");
}

#[test]
fn fleet_up_runs_from_any_directory_and_ends_with_one_json_line() {
    let elsewhere = out_dir("elsewhere-cwd");
    let mut f = Fleet::spawn("up-json", None, &elsewhere, &["--horizon", "0.3", "--no-figures", "--json"]);
    let st = f.wait(Duration::from_secs(120));
    assert!(
        st.success(),
        "fleet up with the built-in default scenario, run from {}: {}",
        elsewhere.display(),
        f.stderr()
    );
    let stdout = f.stdout();
    let lines: Vec<&str> = stdout.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "--json prints one line on stdout: {stdout}");
    let v: Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(v["outcome"], "ok", "{v}");
    assert_eq!(v["exit_code"], 0);
    assert_eq!(v["scenario"], "h4-g2-b2");
    assert_eq!(v["endpoint"].as_str(), Some(f.endpoint.as_str()));
    assert_eq!(v["run_id"].as_str(), Some(f.run_id().as_str()));
    assert!(v["formation_error_final"].as_f64().unwrap().is_finite());
    assert!(f.stderr().contains("export FLEET_CONNECT="), "the export line goes to stderr with --json");
}

/// Issue 31: `fleet reproduce` and `fleet chaos sweep` failed outside the repository (their
/// scenarios were repo-relative paths); the paper scenarios are built in, so both run from a
/// directory with no scenarios/ in it and write only under --out.
#[test]
fn reproduce_and_the_sweep_run_from_any_directory() {
    fleet_tests::ensure_binaries();
    let elsewhere = out_dir("elsewhere-tools");
    assert!(!elsewhere.join("scenarios").exists());
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(&elsewhere)
        .args(["chaos", "sweep", "--delays-ms", "0", "--losses", "0", "--horizon", "2", "--out", "sweep"])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "fleet chaos sweep from {}: {}",
        elsewhere.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(elsewhere.join("sweep/sweep.csv").is_file());
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(&elsewhere)
        .args(["reproduce", "--controller", "sampled", "--no-figures", "--out", "repro"])
        .output()
        .unwrap();
    assert!(o.status.success(), "fleet reproduce from {}: {}", elsewhere.display(), String::from_utf8_lossy(&o.stderr));
    assert!(elsewhere.join("repro/report.md").is_file() && elsewhere.join("repro/h4-g2-b2/metrics.json").is_file());
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(&elsewhere)
        .args(["reproduce", "--controller", "sampled", "--scenarios", "nowhere", "--out", "repro2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("nowhere"), "a --scenarios directory given is read: {err}");
}

#[test]
fn fleet_up_json_reports_a_failed_run_with_its_exit_code() {
    let mut f = Fleet::start("up-json-diverged", "scenarios/test/diverges.toml", &["--no-figures", "--json"]);
    let st = f.wait(Duration::from_secs(120));
    assert_eq!(st.code(), Some(3), "{}", f.stderr());
    let v: Value = serde_json::from_str(f.stdout().trim()).unwrap_or_else(|e| panic!("{e}: {}", f.stdout()));
    assert_eq!(v["outcome"], "diverged", "{v}");
    assert_eq!(v["exit_code"], 3);
    assert!(v["error"].as_str().unwrap().contains("diverged"), "{v}");
}

#[test]
fn completions_for_bash_zsh_and_fish() {
    let bins = ensure_binaries();
    for (shell, mark) in [("bash", "_fleet()"), ("zsh", "#compdef fleet"), ("fish", "complete -c fleet")] {
        let o = Command::new(bins.join("fleet")).args(["completions", shell]).output().unwrap();
        assert!(o.status.success(), "{shell}");
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains(mark), "{shell}: no {mark:?}");
        assert!(text.contains("net-bench") && text.contains("keys"), "{shell}: subcommands missing");
    }
    let o = Command::new(bins.join("fleet")).args(["completions", "tcsh"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "an unknown shell is a usage error");
}
