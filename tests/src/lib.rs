//! Harness of the multi-process tests (STYLE §7): builds the workspace binaries once, finds
//! free loopback ports, starts `fleet up` in its own process group, bounds every wait, and
//! kills every child at the end — also on failure, when it prints the fleet's logs.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a harness failure should panic loudly

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Once;
use std::time::{Duration, Instant};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The fleet's binaries' directory (target/debug or target/release, the test's own profile),
/// built first if need be ([`ensure_binaries`]): a test that runs a binary before any other
/// test of a fresh checkout built them finds them there.
pub fn bin_dir() -> PathBuf {
    ensure_binaries()
}

/// The target profile directory the test runs from.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    // target/<profile>/deps/<test-binary>
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

/// Builds the fleet's binaries once, in the profile of this test binary. Cargo sets
/// `CARGO_BIN_EXE_*` only for the test's own package, so the harness builds them itself.
pub fn ensure_binaries() -> PathBuf {
    static BUILD: Once = Once::new();
    let dir = profile_dir();
    BUILD.call_once(|| {
        let release = dir.file_name().is_some_and(|n| n == "release");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        // `--workspace --bins --tests` selects the same packages and dev-dependencies as
        // `cargo nextest run --workspace`, so feature unification gives the same dependency
        // builds and only our binaries are linked. `-p launcher -p agent ...` unified fewer
        // features and rebuilt zenoh, rustls and clap (over 300 s on 2 cores, inside a test).
        cmd.current_dir(root()).args(["build", "--workspace", "--bins", "--tests"]);
        // The test runs with the variables cargo set for *this* crate (CARGO_MANIFEST_DIR,
        // CARGO_PKG_NAME, ...). Build scripts watch some of them (ring's `rerun-if-env-changed=
        // CARGO_PKG_NAME`), so inheriting them would re-run ring's build script and rebuild
        // rustls and zenoh over it, and the next `cargo nextest run` would rebuild them back.
        for (k, _) in std::env::vars_os() {
            let k = k.to_string_lossy();
            let set_by_cargo_for_this_crate =
                ["CARGO_MANIFEST_", "CARGO_PKG_", "CARGO_CRATE_", "CARGO_BIN_", "CARGO_CFG_", "CARGO_FEATURE_"]
                    .iter()
                    .any(|p| k.starts_with(p))
                    || ["CARGO_PRIMARY_PACKAGE", "CARGO_TARGET_TMPDIR", "OUT_DIR"].contains(&k.as_ref());
            if set_by_cargo_for_this_crate {
                cmd.env_remove(k.as_ref());
            }
        }
        if release {
            cmd.arg("--release");
        }
        let st = cmd.status().expect("running cargo build for the fleet binaries");
        assert!(st.success(), "building the fleet binaries failed");
    });
    for b in ["fleet", "agent", "simulator", "chaos", "tender-service"] {
        assert!(dir.join(b).is_file(), "{} missing", dir.join(b).display());
    }
    dir
}

/// A free UDP port on 127.0.0.1 (QUIC listeners).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A free TCP port on 127.0.0.1.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The Python the interop tests run (the unmodified `eclipse-zenoh` client, zenoh-cli, the
/// MCAP reader): `FLEET_TEST_PYTHON`, else the virtual environment `tools/setup-tests` makes
/// (target/test-venv), else `python3` from PATH.
pub fn python() -> Command {
    if let Some(p) = std::env::var_os("FLEET_TEST_PYTHON") {
        return Command::new(p);
    }
    let venv = root().join("target/test-venv/bin/python3");
    Command::new(if venv.is_file() { venv.into_os_string() } else { "python3".into() })
}

/// A fresh output directory under target/fleet-tests.
pub fn out_dir(name: &str) -> PathBuf {
    let d = profile_dir().join("fleet-tests").join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Polls `f` every 50 ms until it returns Some or the timeout passes.
pub fn wait_until<T>(timeout: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out after {timeout:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Processes whose command line contains `needle` (used to find the fleet's children by their
/// unique prefix, and to check none is left).
pub fn processes_with(needle: &str) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    let me = std::process::id() as i32;
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else { continue };
        if pid == me {
            continue;
        }
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else { continue };
        let cmd = String::from_utf8_lossy(&raw).replace('\0', " ");
        if cmd.contains(needle) {
            out.push((pid, cmd));
        }
    }
    out
}

/// Runs `fleet sim ARGS --no-figures --out out_dir(name)` from the repository root (the
/// in-process run a fleet test compares with); its output and output directory. The caller
/// checks the exit status.
pub fn fleet_sim(name: &str, args: &[&str]) -> (std::process::Output, PathBuf) {
    let out = out_dir(name);
    let o = Command::new(bin_dir().join("fleet"))
        .current_dir(root())
        .arg("sim")
        .args(args)
        .args(["--no-figures", "--out"])
        .arg(&out)
        .output()
        .expect("running fleet sim");
    (o, out)
}

/// Like [`fleet_sim`], which must succeed; its metrics.json.
pub fn fleet_sim_metrics(name: &str, args: &[&str]) -> (serde_json::Value, PathBuf) {
    let (o, out) = fleet_sim(name, args);
    assert!(o.status.success(), "fleet sim {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    let m = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    (m, out)
}

/// `GET path` from the HTTP server at `addr` (`127.0.0.1:PORT`): the body of a 200 reply, None
/// for anything else (no server yet, another status). Bounded by a 5 s read timeout.
pub fn http_get(addr: &str, path: &str) -> Option<String> {
    use std::io::Write;
    let mut s = std::net::TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").ok()?;
    let mut buf = String::new();
    s.read_to_string(&mut buf).ok()?;
    let (head, body) = buf.split_once("\r\n\r\n")?;
    head.starts_with("HTTP/1.1 200").then(|| body.to_string())
}

/// A `fleet up` run in its own process group, killed with its children when dropped.
pub struct Fleet {
    /// The `fleet up` process.
    pub child: Option<Child>,
    /// Its router endpoint.
    pub endpoint: String,
    /// Its unique key prefix.
    pub prefix: String,
    /// Its output directory.
    pub out: PathBuf,
    stdout: PathBuf,
    stderr: PathBuf,
    status: Option<ExitStatus>,
    /// The certificate directory of a `--secure` fleet.
    pub certs: Option<PathBuf>,
    /// The lab of a `--lab-hosts` fleet (removed when dropped, also after a kill).
    pub lab: Option<String>,
}

impl Fleet {
    /// Starts `fleet up <scenario> --out <out> --listen <free port> --prefix <unique> ...extra`.
    pub fn start(name: &str, scenario: &str, extra: &[&str]) -> Self {
        Self::spawn(name, Some(scenario), &root(), extra)
    }

    /// Starts `fleet up` in the directory `cwd`, with `scenario` (relative to the repository)
    /// or with none (the built-in default).
    pub fn spawn(name: &str, scenario: Option<&str>, cwd: &Path, extra: &[&str]) -> Self {
        let bins = ensure_binaries();
        let out = out_dir(name);
        // A secure fleet (`--secure`) runs over QUIC (UDP), with certificates in OUT/certs.
        let secure = extra.contains(&"--secure");
        let endpoint = match secure {
            true => format!("quic/127.0.0.1:{}", free_udp_port()),
            false => format!("tcp/127.0.0.1:{}", free_port()),
        };
        let certs = secure.then(|| out.join("certs"));
        let prefix = format!("t{}x{}", std::process::id(), name.replace(['-', '_'], ""));
        // Over lab hosts the router listens on h0's address, which `fleet up` picks: no
        // --listen; the run id names the lab (`r` and its first nine characters).
        let lab_run = extra.contains(&"--lab-hosts") || extra.contains(&"--lab");
        let run_id = format!("{}{}", std::process::id(), name.replace(['-', '_'], ""));
        // The lab `fleet up --lab-hosts` makes for the run (a `--lab` one is the test's own).
        let lab =
            extra.contains(&"--lab-hosts").then(|| format!("r{}", &run_id.to_ascii_lowercase()[..run_id.len().min(9)]));
        let stdout = out.join("fleet-up.stdout");
        let stderr = out.join("fleet-up.stderr");
        let mut cmd = Command::new(bins.join("fleet"));
        cmd.arg("up").current_dir(cwd);
        if let Some(s) = scenario {
            cmd.arg(root().join(s));
        }
        cmd.args(["--out", out.to_str().unwrap(), "--prefix", &prefix, "--quiet"]);
        match lab_run {
            true => cmd.args(["--run-id", &run_id]),
            false => cmd.args(["--listen", &endpoint]),
        };
        cmd.args(extra)
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(&stdout).unwrap())
            .stderr(std::fs::File::create(&stderr).unwrap());
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        let child = cmd.spawn().expect("starting fleet up");
        let mut f = Self { child: Some(child), endpoint, prefix, out, stdout, stderr, status: None, certs, lab };
        if lab_run {
            f.endpoint = f.endpoints().remove(0);
        }
        f
    }

    /// Runs `fleet up <scenario> --chaos <plan> --horizon 8 --record-every 0.002` (every tick of
    /// the 500 Hz chaos base) to its end (it must succeed) and returns its output directory.
    pub fn run_to_end(name: &str, scenario: &str, plan: &str, extra: &[&str]) -> PathBuf {
        let plan = root().join(plan);
        let mut args =
            vec!["--chaos", plan.to_str().unwrap(), "--horizon", "8", "--record-every", "0.002", "--no-figures"];
        args.extend_from_slice(extra);
        let mut f = Self::start(name, scenario, &args);
        let st = f.wait(Duration::from_secs(240));
        assert!(st.success(), "fleet up {name} failed: {}", f.stderr());
        f.out.clone()
    }

    /// The pid of this fleet's child running `program` (agent, simulator, chaos,
    /// tender-service), for an agent the one with `--id id`; waits for it at most 10 s.
    pub fn child_pid(&self, program: &str, id: Option<usize>) -> i32 {
        let needle = format!("--prefix {}", self.prefix);
        let id = id.map(|i| format!("--id {i} "));
        wait_until(Duration::from_secs(10), &format!("the fleet's {program} process"), || {
            processes_with(&needle).into_iter().find_map(|(pid, cmd)| {
                let exe = cmd.split(' ').next().unwrap_or_default();
                let is = exe.rsplit('/').next() == Some(program);
                (is && id.as_ref().is_none_or(|i| cmd.contains(i.as_str()))).then_some(pid)
            })
        })
    }

    /// Waits for `fleet up` to end, at most `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        if let Some(st) = self.status {
            return st;
        }
        let child = self.child.as_mut().unwrap();
        let st = wait_until(timeout, "fleet up to end", || child.try_wait().unwrap());
        self.status = Some(st);
        st
    }

    /// `fleet up`'s stdout so far.
    pub fn stdout(&self) -> String {
        let mut s = String::new();
        let _ = std::fs::File::open(&self.stdout).and_then(|mut f| f.read_to_string(&mut s));
        s
    }

    /// `fleet up`'s stderr so far.
    pub fn stderr(&self) -> String {
        let mut s = String::new();
        let _ = std::fs::File::open(&self.stderr).and_then(|mut f| f.read_to_string(&mut s));
        s
    }

    /// Runs the `fleet` CLI against this fleet (`fleet get ...`, `fleet tender award ...`); a
    /// secure fleet as the operator (it may command, like the launcher).
    pub fn cli(&self, args: &[&str]) -> std::process::Output {
        self.cli_as("operator", args)
    }

    /// Runs the `fleet` CLI with `identity`'s certificate (ignored for a fleet that is not
    /// secure).
    pub fn cli_as(&self, identity: &str, args: &[&str]) -> std::process::Output {
        let mut cmd = Command::new(bin_dir().join("fleet"));
        cmd.args(args).args(["--connect", &self.endpoint, "--prefix", &self.prefix]);
        if let Some(c) = &self.certs {
            cmd.arg("--certs").arg(c).args(["--identity", identity]);
        }
        cmd.output().expect("running the fleet CLI")
    }

    /// `fleet get <key>` parsed: one JSON value per reply (empty on no reply).
    pub fn get(&self, key: &str) -> Vec<serde_json::Value> {
        let o = self.cli(&["get", &format!("{}/{key}", self.prefix), "--timeout", "3"]);
        parse_replies(&String::from_utf8_lossy(&o.stdout))
    }

    /// The pid of the router listening on `endpoint` (`fleet up --routers 2` writes every
    /// router's endpoint, comma-separated, to OUT/endpoint).
    pub fn router_pid(&self, endpoint: &str) -> i32 {
        let needle = format!("router --listen {endpoint} ");
        wait_until(Duration::from_secs(10), &format!("the router on {endpoint}"), || {
            processes_with(&needle).into_iter().map(|(pid, _)| pid).next()
        })
    }

    /// Every router endpoint of this fleet (OUT/endpoint), waiting up to 30 s for the file.
    pub fn endpoints(&self) -> Vec<String> {
        let path = self.out.join("endpoint");
        wait_until(Duration::from_secs(30), "OUT/endpoint", || {
            std::fs::read_to_string(&path).ok().filter(|s| s.ends_with('\n'))
        })
        .trim()
        .split(',')
        .map(str::to_string)
        .collect()
    }

    /// The pid of `fleet up` (the leader of its process group).
    pub fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    /// Sim time of the running fleet, if the simulator answers.
    pub fn sim_time(&self) -> Option<f64> {
        self.get("sim/state").first().and_then(|v| v["t"].as_f64())
    }

    /// The run id `fleet up` made (OUT/run_id), waiting up to 30 s for the file.
    pub fn run_id(&self) -> String {
        let path = self.out.join("run_id");
        wait_until(Duration::from_secs(30), "OUT/run_id", || {
            std::fs::read_to_string(&path).ok().map(|s| s.trim().to_string()).filter(|s| !s.is_empty())
        })
    }

    /// True when this fleet's trajectory.csv is exactly that of the in-process run of
    /// `scenario` with `--horizon horizon` and the lockstep fleet's information pattern
    /// (previous-tick), run now into `out_dir("<name>-inprocess")`.
    pub fn equals_in_process(&self, name: &str, scenario: &str, horizon: &str) -> bool {
        let args = [scenario, "--horizon", horizon, "--neighbour-data", "previous-tick"];
        let (_, inproc) = fleet_sim_metrics(&format!("{name}-inprocess"), &args);
        same_trajectory(&self.out.join("trajectory.csv"), &inproc.join("trajectory.csv"))
    }

    /// The metrics.json the simulator wrote.
    pub fn metrics(&self) -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(self.out.join("metrics.json")).unwrap()).unwrap()
    }
}

/// True when two trajectory.csv files hold exactly the same header and numbers (NaN equal to
/// NaN): "the fleet equals the in-process run" means this, a difference of 0.
pub fn same_trajectory(a: &Path, b: &Path) -> bool {
    trajectory_difference(a, b) == 0.0
}

/// Largest |x - y| over every cell of two trajectory.csv files, compared strictly: the headers
/// must be equal and the rows as many and as wide (else the difference is infinite, and the
/// mismatch is printed); a cell that is empty (NaN) on one side only is an infinite difference,
/// NaN on both sides is no difference. `f64::max` would ignore the NaN and count such a cell as 0.
pub fn trajectory_difference(a: &Path, b: &Path) -> f64 {
    let ((ha, ra), (hb, rb)) = (read_csv(a), read_csv(b));
    if ha != hb {
        eprintln!("headers differ: {} has {} columns, {} has {}", a.display(), ha.len(), b.display(), hb.len());
        return f64::INFINITY;
    }
    rows_difference(&ra, &rb)
}

/// [`trajectory_difference`] of rows already read.
pub fn rows_difference(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    if a.len() != b.len() {
        eprintln!("{} rows against {}", a.len(), b.len());
        return f64::INFINITY;
    }
    let mut worst = 0.0f64;
    let mut first = None;
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        if x.len() != y.len() {
            eprintln!("row {k}: {} cells against {}", x.len(), y.len());
            return f64::INFINITY;
        }
        for (c, (p, q)) in x.iter().zip(y).enumerate() {
            let d = match (p.is_nan(), q.is_nan()) {
                (true, true) => 0.0,
                (false, false) => (p - q).abs(),
                _ => f64::INFINITY,
            };
            if d != 0.0 && first.is_none() {
                first = Some((k, c, *p, *q));
            }
            worst = worst.max(d);
        }
    }
    if let Some((k, c, p, q)) = first {
        eprintln!("first difference: row {k} (t = {}), column {c}: {p} against {q}; largest {worst}", a[k][0]);
    }
    worst
}

/// The largest of `values`, where a NaN is the largest of all (`f64::max` drops it).
pub fn max_or_nan(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().fold(0.0, |m: f64, v| if v.is_nan() || m.is_nan() { f64::NAN } else { m.max(v) })
}

/// Splits `fleet get` output ("key:\n{json}\n" per reply) into JSON values.
pub fn parse_replies(text: &str) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(start) = rest.find(":\n{") {
        let body = &rest[start + 2..];
        let mut it = serde_json::Deserializer::from_str(body).into_iter::<serde_json::Value>();
        match it.next() {
            Some(Ok(v)) => {
                out.push(v);
                rest = &body[it.byte_offset()..];
            }
            _ => break,
        }
    }
    out
}

impl Drop for Fleet {
    fn drop(&mut self) {
        if let Some(child) = &mut self.child
            && matches!(child.try_wait(), Ok(None))
        {
            let _ = nix::sys::signal::killpg(
                nix::unistd::Pid::from_raw(child.id() as i32),
                nix::sys::signal::Signal::SIGTERM,
            );
            let deadline = Instant::now() + Duration::from_secs(5);
            while Instant::now() < deadline && matches!(child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        // Children of `fleet up` live in their own process groups: kill any left behind (the
        // router is started with the fleet's endpoint, the second of `--routers 2` linked to
        // it, every other child with its prefix).
        let mut left = processes_with(&format!("--prefix {}", self.prefix));
        left.extend(processes_with(&format!("--listen {} ", self.endpoint)));
        left.extend(processes_with(&format!("--connect {} ", self.endpoint)));
        for (pid, _) in left {
            let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL);
        }
        if let Some(lab) = &self.lab {
            remove_lab(lab);
        }
        if std::thread::panicking() {
            eprintln!("---- fleet up stdout ----\n{}", std::fs::read_to_string(&self.stdout).unwrap_or_default());
            eprintln!("---- fleet up stderr ----\n{}", self.stderr());
            if let Ok(dir) = std::fs::read_dir(self.out.join("logs")) {
                for e in dir.flatten() {
                    let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                    let tail: Vec<&str> = text.lines().rev().take(15).collect();
                    eprintln!("---- {} (last lines) ----", e.file_name().to_string_lossy());
                    for l in tail.iter().rev() {
                        eprintln!("{l}");
                    }
                }
            }
        }
    }
}

/// Removes lab `name` (`fleet lab down`, idempotent) and says so when something was left.
pub fn remove_lab(name: &str) {
    match Command::new(bin_dir().join("fleet")).args(["lab", "down", name]).output() {
        Ok(o) if !String::from_utf8_lossy(&o.stdout).contains("nothing left") => {
            eprintln!("lab {name} was left behind: {}", String::from_utf8_lossy(&o.stdout).trim())
        }
        Ok(_) => {}
        Err(e) => eprintln!("fleet lab down {name}: {e}"),
    }
}

/// Reads a trajectory.csv into rows of numbers (empty cells as NaN).
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(|c| if c.is_empty() { f64::NAN } else { c.parse().unwrap() }).collect())
        .collect();
    (header, rows)
}

/// A child process killed (SIGKILL) and reaped when dropped, also when a test fails.
pub struct Reaped(pub Child);

impl Reaped {
    /// Starts `cmd` with stdin, stdout and stderr closed.
    pub fn spawn(cmd: &mut Command) -> Self {
        Self(cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("starting a child"))
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_on_one_side_only_is_an_infinite_difference() {
        let nan = f64::NAN;
        assert_eq!(rows_difference(&[vec![1.0, nan]], &[vec![1.0, nan]]), 0.0);
        assert_eq!(rows_difference(&[vec![1.0, nan]], &[vec![1.0, 2.0]]), f64::INFINITY);
        assert_eq!(rows_difference(&[vec![1.0, 2.0]], &[vec![1.0, nan]]), f64::INFINITY);
        assert_eq!(rows_difference(&[vec![1.0, 2.5]], &[vec![1.0, 2.0]]), 0.5);
    }

    #[test]
    fn rows_of_another_count_or_width_are_an_infinite_difference() {
        assert_eq!(rows_difference(&[vec![1.0]], &[vec![1.0], vec![2.0]]), f64::INFINITY);
        assert_eq!(rows_difference(&[vec![1.0, 2.0]], &[vec![1.0]]), f64::INFINITY);
    }

    #[test]
    fn different_headers_are_an_infinite_difference() {
        let dir = std::env::temp_dir().join(format!("fleet-tests-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (a, b) = (dir.join("a.csv"), dir.join("b.csv"));
        std::fs::write(&a, "t,x\n0,1\n").unwrap();
        std::fs::write(&b, "t,y\n0,1\n").unwrap();
        assert_eq!(trajectory_difference(&a, &b), f64::INFINITY);
        assert!(same_trajectory(&a, &a));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_max_of_values_with_a_nan_is_nan() {
        assert!(max_or_nan([1.0, f64::NAN, 3.0]).is_nan());
        assert_eq!(max_or_nan([1.0, 3.0]), 3.0);
    }
}
