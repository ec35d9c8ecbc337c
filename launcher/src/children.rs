//! The launcher's child processes: each in its own process group, its output prefixed with its
//! name (and copied to `<out>/logs/<name>.log`), stopped with SIGTERM then SIGKILL after a grace
//! period, and always reaped — also when the launcher fails (the supervisor's `Drop`), as
//! dora's daemon does (STYLE §6).

use anyhow::{Context, Result};
use indicatif::ProgressBar;
use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Lines of each child's output kept for error reports.
const TAIL: usize = 25;

struct Proc {
    name: String,
    /// How it was started (a restart starts it the same way).
    program: PathBuf,
    args: Vec<String>,
    env: Option<(String, String)>,
    child: Child,
    /// The write end of the child's standard input, never written: when the launcher dies
    /// (even by SIGKILL) the kernel closes it and the child shuts down
    /// (`formation_bus::WATCH_PARENT_ENV`).
    _lifeline: Option<std::process::ChildStdin>,
    status: Option<ExitStatus>,
    tail: Arc<Mutex<VecDeque<String>>>,
    /// Its CPU time (user + system, s) when last read, the final one read from the exited
    /// process before it is reaped.
    cpu_s: f64,
    /// Its CPU time when [`Supervisor::mark_cpu`] was called (0 if started after).
    cpu_at_mark_s: f64,
}

impl Proc {
    /// `try_wait`, with the process's final CPU time read first: an exited child that is not
    /// yet reaped keeps its /proc entry, times included.
    fn try_wait(&mut self) -> std::io::Result<Option<ExitStatus>> {
        use nix::sys::wait::{Id, WaitPidFlag, WaitStatus, waitid};
        let flags = WaitPidFlag::WEXITED | WaitPidFlag::WNOHANG | WaitPidFlag::WNOWAIT;
        if !matches!(waitid(Id::Pid(Pid::from_raw(self.child.id() as i32)), flags), Ok(WaitStatus::StillAlive))
            && let Some(c) = cpu_seconds(self.child.id())
        {
            self.cpu_s = c;
        }
        self.child.try_wait()
    }

    /// `wait`, after the final CPU time is read (see [`Self::try_wait`]).
    fn wait(&mut self) -> std::io::Result<ExitStatus> {
        use nix::sys::wait::{Id, WaitPidFlag, waitid};
        if waitid(Id::Pid(Pid::from_raw(self.child.id() as i32)), WaitPidFlag::WEXITED | WaitPidFlag::WNOWAIT).is_ok()
            && let Some(c) = cpu_seconds(self.child.id())
        {
            self.cpu_s = c;
        }
        self.child.wait()
    }
}

/// The CPU time (user + system, s) of process `pid` so far, from /proc/PID/stat.
fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // After the command name in parentheses (which may hold spaces): state is field 3,
    // utime 14 and stime 15, in clock ticks.
    let fields: Vec<&str> = stat.get(stat.rfind(')')? + 1..)?.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    let hz = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK).ok().flatten().unwrap_or(100) as f64;
    Some(ticks / hz)
}

/// Supervises the fleet's processes.
pub struct Supervisor {
    procs: Vec<Proc>,
    bar: ProgressBar,
    log_dir: PathBuf,
    quiet_logs: bool,
    /// The lab host each child runs on (`fleet up --lab-hosts`), by child name: it is started
    /// (and restarted) through `ip netns exec` there. Children not named run here.
    hosts: std::collections::HashMap<String, (crate::lab::Lab, usize)>,
}

/// Describes an exit status for humans.
pub fn describe(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => {
            let name = Signal::try_from(s).map(|s| s.as_str().to_string()).unwrap_or_else(|_| format!("signal {s}"));
            format!("killed by {name}")
        }
        _ => "unknown status".into(),
    }
}

impl Supervisor {
    /// A supervisor writing logs under `log_dir`; lines are printed through `bar` so the
    /// progress bar stays intact. With `quiet_logs`, only warnings and errors are echoed.
    pub fn new(log_dir: &Path, bar: ProgressBar, quiet_logs: bool) -> Result<Self> {
        std::fs::create_dir_all(log_dir).with_context(|| format!("creating {}", log_dir.display()))?;
        Ok(Self { procs: Vec::new(), bar, log_dir: log_dir.into(), quiet_logs, hosts: Default::default() })
    }

    /// Runs child `name` (when it is started, and at every restart) on host `k` of `lab`.
    pub fn place(&mut self, name: &str, lab: &crate::lab::Lab, k: usize) {
        self.hosts.insert(name.to_string(), (lab.clone(), k));
    }

    /// The lab namespace child `name` runs in, if any.
    pub fn namespace(&self, name: &str) -> Option<String> {
        self.hosts.get(name).map(|(lab, k)| lab.ns(*k))
    }

    /// Starts a child in its own process group.
    pub fn spawn(&mut self, name: &str, program: &Path, args: &[String]) -> Result<()> {
        self.spawn_env(name, program, args, None)
    }

    /// Starts a child with one more environment variable (and without the session variables
    /// of the caller's shell, `formation_bus::SESSION_ENV`).
    pub fn spawn_env(&mut self, name: &str, program: &Path, args: &[String], env: Option<(&str, &str)>) -> Result<()> {
        let env = env.map(|(k, v)| (k.to_string(), v.to_string()));
        let p = self.start(name, program, args, env, false)?;
        self.procs.push(p);
        Ok(())
    }

    /// Starts an exited child again, the same way (its log goes on, after a marker line).
    /// Returns its new process id.
    pub fn restart(&mut self, name: &str, why: &str) -> Result<u32> {
        self.restart_with(name, why, &[])
    }

    /// [`Self::restart`] with flag `set[0]` given the value `set[1]` for this start only
    /// (replacing it on the command line, or added), e.g. `["--recover", "cold"]`.
    pub fn restart_with(&mut self, name: &str, why: &str, set: &[&str]) -> Result<u32> {
        let i = self
            .procs
            .iter()
            .position(|p| p.name == name && p.status.is_some())
            .with_context(|| format!("no exited child named {name}"))?;
        let (program, mut args, env) =
            (self.procs[i].program.clone(), self.procs[i].args.clone(), self.procs[i].env.clone());
        if let [flag, value] = set {
            match args.iter().position(|a| a == flag) {
                Some(x) if x + 1 < args.len() => args[x + 1] = value.to_string(),
                _ => args.extend([flag.to_string(), value.to_string()]),
            }
        }
        let kept = self.procs[i].args.clone();
        if let Ok(mut f) = std::fs::OpenOptions::new().append(true).open(self.log_dir.join(format!("{name}.log"))) {
            let _ = writeln!(f, "---- restarted by fleet up: {why} ----");
        }
        let mut p = self.start(name, &program, &args, env, true)?;
        // A later restart starts it as it was first started.
        p.args = kept;
        let pid = p.child.id();
        self.procs[i] = p;
        Ok(pid)
    }

    /// Waits up to `timeout` for child `name` to exit and records its status (true: it has
    /// exited, now or before).
    pub fn reap(&mut self, name: &str, timeout: Duration) -> bool {
        let deadline = std::time::Instant::now() + timeout;
        let Some(p) = self.procs.iter_mut().find(|p| p.name == name) else { return false };
        loop {
            if p.status.is_some() {
                return true;
            }
            if let Ok(Some(st)) = p.try_wait() {
                p.status = Some(st);
                return true;
            }
            if std::time::Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn start(
        &mut self,
        name: &str,
        program: &Path,
        args: &[String],
        env: Option<(String, String)>,
        append: bool,
    ) -> Result<Proc> {
        let (run, run_args) = match self.hosts.get(name) {
            Some((lab, k)) => lab.wrap(*k, program, args),
            None => (program.to_path_buf(), args.to_vec()),
        };
        let mut cmd = Command::new(&run);
        cmd.args(&run_args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).process_group(0);
        cmd.env("NO_COLOR", "1").env(formation_bus::WATCH_PARENT_ENV, "1");
        // Every child's session is on its command line, nothing from the caller's shell.
        for var in formation_bus::SESSION_ENV {
            cmd.env_remove(var);
        }
        if let Some((k, v)) = &env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().with_context(|| format!("starting {name} ({})", program.display()))?;
        let lifeline = child.stdin.take();
        let tail = Arc::new(Mutex::new(VecDeque::with_capacity(TAIL)));
        let log_path = self.log_dir.join(format!("{name}.log"));
        let log = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(&log_path)
            .with_context(|| format!("creating the log of {name}"))?;
        let log = Arc::new(Mutex::new(log));
        let streams: [Option<Box<dyn std::io::Read + Send>>; 2] = [
            child.stdout.take().map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
            child.stderr.take().map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
        ];
        for stream in streams.into_iter().flatten() {
            let (name, bar, tail, log, quiet) =
                (name.to_string(), self.bar.clone(), tail.clone(), log.clone(), self.quiet_logs);
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(|l| l.ok()) {
                    if let Ok(mut f) = log.lock() {
                        let _ = writeln!(f, "{line}");
                    }
                    let important = line.contains("WARN") || line.contains("ERROR") || line.contains("panicked");
                    if !quiet || important {
                        // suspend() redraws the bar after the line, and still prints when the
                        // bar is hidden (stderr not a terminal), unlike println().
                        bar.suspend(|| eprintln!("{name:>12} | {line}"));
                    }
                    if let Ok(mut t) = tail.lock() {
                        if t.len() == TAIL {
                            t.pop_front();
                        }
                        t.push_back(line);
                    }
                }
            });
        }
        tracing::debug!(child = name, pid = child.id(), "started");
        Ok(Proc {
            name: name.into(),
            program: program.into(),
            args: args.to_vec(),
            env,
            child,
            _lifeline: lifeline,
            status: None,
            cpu_s: 0.0,
            cpu_at_mark_s: 0.0,
            tail,
        })
    }

    /// The first child (in start order) that has exited since the last call, with its status.
    pub fn poll(&mut self) -> Option<(String, ExitStatus)> {
        for p in &mut self.procs {
            if p.status.is_none()
                && let Ok(Some(st)) = p.try_wait()
            {
                p.status = Some(st);
                return Some((p.name.clone(), st));
            }
        }
        None
    }

    /// True while `name` runs.
    pub fn is_running(&mut self, name: &str) -> bool {
        self.procs.iter_mut().any(|p| p.name == name && p.status.is_none() && matches!(p.try_wait(), Ok(None)))
    }

    /// The last lines `name` printed.
    pub fn tail(&self, name: &str) -> Vec<String> {
        self.procs
            .iter()
            .find(|p| p.name == name)
            .and_then(|p| p.tail.lock().ok().map(|t| t.iter().cloned().collect()))
            .unwrap_or_default()
    }

    /// Sends `signal` to the running child `name` (its process group); its pid.
    pub fn signal(&mut self, name: &str, signal: Signal) -> Result<u32> {
        let p = self
            .procs
            .iter_mut()
            .find(|p| p.name == name && p.status.is_none())
            .with_context(|| format!("no running child named {name}"))?;
        let pid = p.child.id();
        killpg(Pid::from_raw(pid as i32), signal).with_context(|| format!("sending {signal} to {name} ({pid})"))?;
        Ok(pid)
    }

    /// Process ids of every child started.
    pub fn pids(&self) -> Vec<u32> {
        self.procs.iter().map(|p| p.child.id()).collect()
    }

    /// Reads every running child's CPU time, and remembers it as where the accounting of
    /// [`Self::cpu_since_mark`] starts (`fleet up`: when the fleet is alive, so that start-up
    /// is not counted).
    pub fn mark_cpu(&mut self) {
        self.sample_cpu();
        for p in &mut self.procs {
            p.cpu_at_mark_s = p.cpu_s;
        }
    }

    /// Reads every running child's CPU time (a child that exits is read once more before it
    /// is reaped).
    pub fn sample_cpu(&mut self) {
        for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
            if let Some(c) = cpu_seconds(p.child.id()) {
                p.cpu_s = c;
            }
        }
    }

    /// The CPU time (s) each child used since [`Self::mark_cpu`], by child name (a restarted
    /// child's runs added up), in the order they were started.
    pub fn cpu_since_mark(&self) -> Vec<(String, f64)> {
        let mut out: Vec<(String, f64)> = Vec::new();
        for p in &self.procs {
            let used = (p.cpu_s - p.cpu_at_mark_s).max(0.0);
            match out.iter_mut().find(|(n, _)| *n == p.name) {
                Some((_, c)) => *c += used,
                None => out.push((p.name.clone(), used)),
            }
        }
        out
    }

    /// Stops one child (SIGTERM to its process group, SIGKILL after `grace`) and reaps it;
    /// true when it stopped on SIGTERM (or had already exited).
    pub fn stop_one(&mut self, name: &str, grace: Duration) -> bool {
        let Some(p) = self.procs.iter_mut().find(|p| p.name == name) else { return true };
        if p.status.is_some() {
            return true;
        }
        let _ = killpg(Pid::from_raw(p.child.id() as i32), Signal::SIGTERM);
        // A paused child (SIGSTOP, `fleet chaos pause`) acts on SIGTERM only once continued.
        let _ = killpg(Pid::from_raw(p.child.id() as i32), Signal::SIGCONT);
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Ok(Some(st)) = p.try_wait() {
                p.status = Some(st);
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = killpg(Pid::from_raw(p.child.id() as i32), Signal::SIGKILL);
        p.status = p.wait().ok();
        false
    }

    /// Stops every child: SIGTERM to its process group, SIGKILL after `grace`, then reaps all.
    /// Returns the names of children that had to be killed.
    pub fn stop_all(&mut self, grace: Duration) -> Vec<String> {
        // The routers last: a router stopped with its clients tears its tables down while their
        // undeclarations arrive, and logs `ERROR Unknown subscriber` for each (issue 31: at
        // every secure or view shutdown). Each group has the whole grace period.
        let mut killed = self.stop_group(|name| !name.starts_with("router"), grace);
        killed.extend(self.stop_group(|_| true, grace));
        killed
    }

    /// SIGTERM (and SIGCONT, for a paused one) to the running children `pick` names, SIGKILL
    /// to those still running after `grace`; returns the names killed.
    fn stop_group(&mut self, pick: impl Fn(&str) -> bool, grace: Duration) -> Vec<String> {
        let chosen = |p: &&mut Proc| p.status.is_none() && pick(&p.name);
        for p in self.procs.iter_mut().filter(chosen) {
            let _ = killpg(Pid::from_raw(p.child.id() as i32), Signal::SIGTERM);
            let _ = killpg(Pid::from_raw(p.child.id() as i32), Signal::SIGCONT);
        }
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            let mut alive = false;
            for p in self.procs.iter_mut().filter(chosen) {
                match p.try_wait() {
                    Ok(Some(st)) => p.status = Some(st),
                    _ => alive = true,
                }
            }
            if !alive {
                return Vec::new();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let mut killed = Vec::new();
        for p in self.procs.iter_mut().filter(chosen) {
            let _ = killpg(Pid::from_raw(p.child.id() as i32), Signal::SIGKILL);
            let _ = p.child.kill();
            p.status = p.wait().ok();
            killed.push(p.name.clone());
        }
        killed
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        let killed = self.stop_all(Duration::from_secs(2));
        if !killed.is_empty() {
            tracing::warn!(?killed, "children did not stop on SIGTERM and were killed");
        }
    }
}
