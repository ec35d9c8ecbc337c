//! The process nemesis of `fleet up` (issue 16, item 6): `{p}/launcher/nemesis` takes
//! `{"action": "kill" | "crash" | "start" | "pause" | "resume", "process": "agent/3",
//! "for_s": 2.0, "recover": "cold"}` and acts on one of the fleet's own processes, asked by
//! an operator (`fleet chaos kill|crash|start|pause|resume PROCESS`) or by the simulator at
//! the tick boundary of a planned process fault (`[[chaos.process]]`). A kill is SIGKILL and
//! the restart policy then decides (an agent under `--restart on-failure` comes back,
//! anything else stops the fleet naming it); a crash is SIGKILL of an agent that then stays
//! down, whatever the policy, until a start (with `recover`, where its state comes from); a
//! pause is SIGSTOP, with `for_s` a SIGCONT after that long; a resume is SIGCONT. Every action
//! is recorded in metrics.json (`fleet.nemesis`).

use crate::children::Supervisor;
use crate::restart::Restarts;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::time::{Duration, Instant};

/// What the nemesis does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// SIGKILL (the restart policy decides what follows).
    Kill,
    /// SIGKILL of an agent, which stays down until a `start`.
    Crash,
    /// Start an agent a `crash` took down.
    Start,
    /// SIGSTOP (and SIGCONT after `for_s`, if given).
    Pause,
    /// SIGCONT.
    Resume,
}

/// The payload of a `{p}/launcher/nemesis` query.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    /// What to do.
    pub action: Action,
    /// Which process: `agent/<i>` (or `agent-<i>`), `simulator`, `chaos`, `tender`, `router`
    /// (the first), `router/<n>` (`fleet up --routers 2`).
    pub process: String,
    /// Pause only: resume after this many seconds (wall clock).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub for_s: Option<f64>,
    /// Start only: where the agent's controller state comes from (default: `fleet up
    /// --recover`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recover: Option<formation_core::faults::Recovery>,
}

/// One action taken, as metrics.json records it.
#[derive(Debug, Clone, Serialize)]
pub struct Event {
    /// The request.
    #[serde(flatten)]
    pub request: Request,
    /// The child's name and pid.
    pub child: String,
    /// Process id acted on.
    pub pid: u32,
    /// Wall time since the fleet started (s).
    pub at_wall_s: f64,
    /// The simulator's last announced sim time then (s).
    pub at_sim_s: f64,
}

impl Request {
    /// `action` on `process`, no other field.
    pub fn new(action: Action, process: impl Into<String>) -> Self {
        Self { action, process: process.into(), for_s: None, recover: None }
    }

    /// The child name of `process` in a fleet of `robots` robots and `routers` routers
    /// started by `fleet up` (`router` is the first of two: `router-1`), or why it names none.
    pub fn child(&self, robots: usize, routers: usize) -> Result<String, String> {
        use formation_core::faults::Process;
        let p = self.process.trim();
        let expected = || format!("process `{p}`: expected agent/<i>, simulator, chaos, tender, router or router/<n>");
        match Process::parse(p) {
            Some(Process::Agent(i)) if i <= robots => Ok(format!("agent-{i}")),
            Some(Process::Agent(_)) => Err(format!("process `{p}`: the fleet has agents 1..={robots}")),
            Some(Process::Router(n)) => match (routers, n) {
                (0, _) => Err("this fleet started no router process (fleet up --connect uses an existing one; with \
                               --proxy-hosts-router or --sim-hosts-router the proxy or the simulator routes)"
                    .into()),
                (1, 1) => Ok("router".into()),
                (r, n) if n <= r => Ok(format!("router-{n}")),
                (r, _) => Err(format!("process `{p}`: the fleet has router(s) 1..={r}")),
            },
            Some(other) => Ok(other.name()),
            // `agent/0`, `agent/x`: an agent the fleet cannot have.
            None if p.starts_with("agent") => Err(format!("process `{p}`: the fleet has agents 1..={robots}")),
            None => Err(expected()),
        }
    }

    /// Checks the request as a whole (the child, a positive finite `for_s` only with a pause).
    pub fn check(&self, robots: usize, routers: usize) -> Result<String, String> {
        match (self.action, self.for_s) {
            (Action::Pause, Some(s)) if !(s.is_finite() && s > 0.0 && s <= 3600.0) => {
                return Err(format!("for_s {s}: must be a positive number of seconds, at most 3600"));
            }
            (Action::Kill | Action::Resume | Action::Crash | Action::Start, Some(_)) => {
                return Err("for_s goes with a pause only".into());
            }
            _ => {}
        }
        if self.recover.is_some() && self.action != Action::Start {
            return Err("recover goes with a start only".into());
        }
        let child = self.child(robots, routers)?;
        if matches!(self.action, Action::Crash | Action::Start) && !child.starts_with("agent-") {
            return Err(format!(
                "{}: only an agent is crashed and started again (kill a router: fleet up restarts it)",
                self.process
            ));
        }
        Ok(child)
    }
}

/// Pauses to end later: (when, child).
#[derive(Debug, Default)]
pub struct Resumes {
    due: Vec<(Instant, String)>,
}

impl Resumes {
    /// Resume `child` after `after`.
    pub fn push(&mut self, child: String, after: Duration) {
        self.due.push((Instant::now() + after, child));
    }

    /// The children whose pause has ended (taken out).
    pub fn take_due(&mut self) -> Vec<String> {
        let now = Instant::now();
        let (due, wait): (Vec<_>, Vec<_>) = self.due.drain(..).partition(|(at, _)| *at <= now);
        self.due = wait;
        due.into_iter().map(|(_, c)| c).collect()
    }
}

/// Checks a scenario's planned process faults against the fleet `fleet up` is about to start
/// (`per` robots per agent process, `routers` routers started: 0 with `--connect`).
pub fn check_plan(plan: &[formation_core::faults::ProcessFault], per: usize, routers: usize) -> anyhow::Result<()> {
    use formation_core::faults::{Process, ProcessAction};
    for (x, f) in plan.iter().enumerate() {
        let at = format!("chaos.process[{x}]");
        match (f.process, f.action) {
            (Process::Agent(i), ProcessAction::Crash { .. }) if per > 1 => anyhow::bail!(
                "{at}: a crash of agent/{i} with --agents-per-process {per} would take down its host's other robots \
                 too, which the plan and its in-process twin do not; run one robot per process (--agents-per-process 1; real \
                 time without a topology flag runs hosts of 8)"
            ),
            (Process::Router(n), action) => {
                if routers == 0 {
                    anyhow::bail!(
                        "{at}: router/{n}: this fleet has no router process of its own (--connect uses an existing one; with \
                         --proxy-hosts-router or --sim-hosts-router the proxy or the simulator routes)"
                    );
                }
                if n > routers {
                    anyhow::bail!("{at}: router/{n}: the fleet starts {routers} router(s) (--routers)");
                }
                if matches!(action, ProcessAction::Crash { .. }) && routers < 2 {
                    anyhow::bail!(
                        "{at}: a crash of the fleet's only router ends every session with it: start two (--routers 2)"
                    );
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// The agents a crash took down, until a start.
#[derive(Debug, Default)]
pub struct Crashed(HashSet<String>);

impl Crashed {
    /// Whether `child`'s death was asked for by a crash (not a failure to act on).
    pub fn contains(&self, child: &str) -> bool {
        self.0.contains(child)
    }
}

/// The fleet `fleet up` started, as the nemesis needs it.
pub struct Fleet<'a> {
    /// Robots.
    pub robots: usize,
    /// Robots per agent process.
    pub per: usize,
    /// The children.
    pub sup: &'a mut Supervisor,
    /// Restart book (routers, the record).
    pub restarts: &'a mut Restarts,
    /// Pauses to end.
    pub resumes: &'a mut Resumes,
    /// Agents down by a crash.
    pub crashed: &'a mut Crashed,
    /// `fleet up --recover`.
    pub recover: formation_core::faults::Recovery,
}

/// Acts on a nemesis request: the signal (or the start) to the child, the timed resume, the
/// record.
pub fn act(req: Request, f: &mut Fleet<'_>, sim_t: f64) -> Result<serde_json::Value, String> {
    use nix::sys::signal::Signal;
    let mut child = req.check(f.robots, f.restarts.routers())?;
    // `agent-3` is the process that runs robot 3: its host, with --agents-per-process.
    if let Some(i) = child.strip_prefix("agent-").and_then(|i| i.parse::<usize>().ok()) {
        child = crate::hosts::agent_process(i, f.per, f.robots);
    }
    let signal = match req.action {
        Action::Kill | Action::Crash => Some(Signal::SIGKILL),
        Action::Pause => Some(Signal::SIGSTOP),
        Action::Resume => Some(Signal::SIGCONT),
        Action::Start => None,
    };
    let pid = match signal {
        Some(signal) => {
            if req.action == Action::Crash {
                // Marked first: its death must never be taken for a failure.
                f.crashed.0.insert(child.clone());
            }
            let pid = f.sup.signal(&child, signal).map_err(|e| format!("{e:#}"));
            if pid.is_err() && req.action == Action::Crash {
                f.crashed.0.remove(&child);
            }
            let pid = pid?;
            tracing::warn!(%child, pid, action = ?req.action, for_s = ?req.for_s, sim_time_s = sim_t, "nemesis: {signal}");
            pid
        }
        None => {
            if !f.crashed.0.contains(&child) {
                return Err(format!("{child} was not taken down by a crash: nothing to start"));
            }
            // The crash's SIGKILL is delivered at once; the supervisor reaps it here.
            if !f.sup.reap(&child, Duration::from_secs(5)) {
                return Err(format!("{child} is still running 5 s after its crash"));
            }
            let recover = req.recover.unwrap_or(f.recover);
            let pid = f
                .sup
                .restart_with(&child, "planned start after a crash", &["--recover", recover.as_str()])
                .map_err(|e| format!("{e:#}"))?;
            f.crashed.0.remove(&child);
            tracing::warn!(%child, pid, recover = recover.as_str(), sim_time_s = sim_t, "nemesis: started again");
            pid
        }
    };
    if let (Action::Pause, Some(s)) = (req.action, req.for_s) {
        f.resumes.push(child.clone(), Duration::from_secs_f64(s));
    }
    let reply = serde_json::json!({
        "ok": true, "action": req.action, "process": req.process, "child": child, "pid": pid, "sim_time_s": sim_t,
    });
    let event = Event { request: req, child, pid, at_wall_s: f.restarts.elapsed_s(), at_sim_s: sim_t };
    f.restarts.record_nemesis(serde_json::to_value(&event).unwrap_or_default());
    Ok(reply)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(text: &str) -> Request {
        serde_json::from_str(text).unwrap()
    }

    #[test]
    fn requests_name_a_process_of_the_fleet_and_say_why_not() {
        assert_eq!(req(r#"{"action":"kill","process":"agent/3"}"#).check(8, 1).unwrap(), "agent-3");
        assert_eq!(req(r#"{"action":"pause","process":"agent-8","for_s":2}"#).check(8, 1).unwrap(), "agent-8");
        assert_eq!(req(r#"{"action":"resume","process":"chaos"}"#).check(8, 1).unwrap(), "chaos");
        assert!(req(r#"{"action":"kill","process":"agent/9"}"#).check(8, 1).unwrap_err().contains("1..=8"));
        assert!(req(r#"{"action":"kill","process":"robot"}"#).check(8, 1).unwrap_err().contains("expected"));
        assert!(req(r#"{"action":"pause","process":"agent/1","for_s":-1}"#).check(8, 1).unwrap_err().contains("for_s"));
        assert!(
            req(r#"{"action":"kill","process":"agent/1","for_s":1}"#).check(8, 1).unwrap_err().contains("pause only")
        );
        let kill = |p: &str, routers| req(&format!(r#"{{"action":"kill","process":"{p}"}}"#)).check(8, routers);
        assert_eq!(kill("router", 1).unwrap(), "router");
        assert_eq!(kill("router/1", 1).unwrap(), "router");
        assert!(kill("router/2", 1).unwrap_err().contains("1..=1"));
        assert_eq!(kill("router", 2).unwrap(), "router-1");
        assert_eq!(kill("router-2", 2).unwrap(), "router-2");
        assert_eq!(kill("router/2", 2).unwrap(), "router-2");
        assert!(kill("router/3", 2).unwrap_err().contains("1..=2"));
        assert!(kill("router/x", 2).unwrap_err().contains("expected"));
        assert!(kill("router", 0).unwrap_err().contains("--connect"));
        assert!(serde_json::from_str::<Request>(r#"{"action":"explode","process":"agent/1"}"#).is_err());
        assert!(serde_json::from_str::<Request>(r#"{"action":"kill","process":"agent/1","x":1}"#).is_err());
        assert_eq!(req(r#"{"action":"crash","process":"agent/2"}"#).check(8, 1).unwrap(), "agent-2");
        assert_eq!(req(r#"{"action":"start","process":"agent/2","recover":"cold"}"#).check(8, 1).unwrap(), "agent-2");
        assert!(req(r#"{"action":"crash","process":"tender"}"#).check(8, 1).unwrap_err().contains("only an agent"));
        assert!(
            req(r#"{"action":"kill","process":"agent/2","recover":"cold"}"#)
                .check(8, 1)
                .unwrap_err()
                .contains("start only")
        );
        assert!(serde_json::from_str::<Request>(r#"{"action":"start","process":"agent/1","recover":"warm"}"#).is_err());
    }

    #[test]
    fn a_timed_pause_is_due_after_its_time() {
        let mut r = Resumes::default();
        r.push("agent-2".into(), Duration::from_millis(30));
        assert!(r.take_due().is_empty());
        std::thread::sleep(Duration::from_millis(40));
        assert_eq!(r.take_due(), ["agent-2"]);
        assert!(r.take_due().is_empty());
    }
}
