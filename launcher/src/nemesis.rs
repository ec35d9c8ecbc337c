//! The process nemesis of `fleet up` (issue 16, item 6, at runtime): `{p}/launcher/nemesis`
//! takes `{"action": "kill" | "pause" | "resume", "process": "agent/3", "for_s": 2.0}` and
//! acts on one of the fleet's own processes (`fleet chaos kill|pause|resume PROCESS`). A kill
//! is SIGKILL: the restart policy then decides (an agent under `--restart on-failure` comes
//! back, anything else stops the fleet naming it); a pause is SIGSTOP, with `for_s` a SIGCONT
//! after that long; a resume is SIGCONT. Every action is recorded in metrics.json
//! (`fleet.nemesis`).

use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// What the nemesis does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// SIGKILL.
    Kill,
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
    /// The child name of `process` in a fleet of `robots` robots and `routers` routers
    /// started by `fleet up` (`router` is the first of two: `router-1`), or why it names none.
    pub fn child(&self, robots: usize, routers: usize) -> Result<String, String> {
        let p = self.process.trim();
        if let Some(id) = p.strip_prefix("agent/").or_else(|| p.strip_prefix("agent-")) {
            return match id.parse::<usize>() {
                Ok(i) if (1..=robots).contains(&i) => Ok(format!("agent-{i}")),
                _ => Err(format!("process `{p}`: the fleet has agents 1..={robots}")),
            };
        }
        if let Some(n) = p.strip_prefix("router") {
            let n = match n.trim_start_matches(['/', '-']) {
                "" => 1,
                n => n.parse::<usize>().map_err(|_| format!("process `{p}`: expected router or router/<n>"))?,
            };
            return match (routers, n) {
                (0, _) => Err("this fleet uses an existing router (fleet up --connect): it did not start one".into()),
                (1, 1) => Ok("router".into()),
                (r, n) if (1..=r).contains(&n) => Ok(format!("router-{n}")),
                (r, _) => Err(format!("process `{p}`: the fleet has router(s) 1..={r}")),
            };
        }
        match p {
            "simulator" | "chaos" | "tender" => Ok(p.to_string()),
            _ => Err(format!("process `{p}`: expected agent/<i>, simulator, chaos, tender, router or router/<n>")),
        }
    }

    /// Checks the request as a whole (the child, a positive finite `for_s` only with a pause).
    pub fn check(&self, robots: usize, routers: usize) -> Result<String, String> {
        match (self.action, self.for_s) {
            (Action::Pause, Some(s)) if !(s.is_finite() && s > 0.0 && s <= 3600.0) => {
                return Err(format!("for_s {s}: must be a positive number of seconds, at most 3600"));
            }
            (Action::Kill | Action::Resume, Some(_)) => return Err("for_s goes with a pause only".into()),
            _ => {}
        }
        self.child(robots, routers)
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
