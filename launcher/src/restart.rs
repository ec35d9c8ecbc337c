//! Restart policies of `fleet up` (supervision as dora's daemon, systemd or an Erlang
//! supervisor do it): which children come back when they die, how soon, how often, and the
//! record of every restart that goes into metrics.json.
//!
//! Only agents restart. A restarted agent resumes from its newest checkpoint (`--recover
//! checkpoint`, the default; cold, θ̂(0) and s̄ = 0, under `--recover cold` or without one) and
//! rejoins at the tick under way (it sees the simulator alive: `AgentMachine::rejoin`); while
//! it is down the simulator and the relay, which watch its liveliness token, do not wait for
//! it, its robot gets the scenario's `faults.on_controller_loss` (braked, torque held, or zero) and
//! its neighbours see it silent. With `fleet up --routers 2` a router restarts too (it holds
//! no state; its clients carry on through the other one meanwhile). The other roles hold
//! state a restart would lose, so they stop the fleet, naming themselves. An agent taken down
//! by a `crash` of the nemesis (`fleet chaos crash`, a planned crash) is not restarted here: it
//! stays down until a `start` (`crate::nemesis`).

use anyhow::{Result, bail};
use std::collections::{HashMap, VecDeque};
use std::path::Path;
use std::time::{Duration, Instant};

pub use crate::cli::RestartPolicy;
use crate::cli::{ROLES, cannot_restart, cannot_restart_with};

/// The role of a child (`agent-3` -> `agent`).
fn role_of(child: &str) -> &str {
    child.split_once('-').map_or(child, |(r, _)| r)
}

/// First back-off; it doubles with each restart inside the window, up to [`MAX_BACKOFF`].
const FIRST_BACKOFF: Duration = Duration::from_millis(250);
const MAX_BACKOFF: Duration = Duration::from_secs(4);

/// One restart, as metrics.json records it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RestartEvent {
    /// The child (`agent-3`).
    pub child: String,
    /// How it ended (`exit code 101`, `killed by SIGKILL`).
    pub status: String,
    /// Wall time since the fleet started when it was found dead (s).
    pub died_at_wall_s: f64,
    /// The simulator's last announced sim time then (s).
    pub died_at_sim_s: f64,
    /// Back-off before the restart (s).
    pub backoff_s: f64,
    /// Wall time of the restart (s); None if the fleet stopped first.
    pub restarted_at_wall_s: Option<f64>,
}

/// The supervisor's restart book.
pub struct Restarts {
    default: RestartPolicy,
    per_role: HashMap<String, RestartPolicy>,
    limit: u32,
    window: Duration,
    routers: usize,
    started: Instant,
    recent: HashMap<String, VecDeque<Instant>>,
    first_backoff: Duration,
    pending: Vec<(String, Instant, usize)>,
    /// Every restart decided, in order.
    pub events: Vec<RestartEvent>,
    /// Every action of the process nemesis (`fleet chaos kill|pause|resume`), in order.
    pub nemesis: Vec<serde_json::Value>,
}

/// What to do about a child that just died.
pub enum Decision {
    /// Restart it after the back-off.
    Restart {
        /// Wait before starting it again.
        backoff: Duration,
        /// Its restarts within the window, this one included.
        count: usize,
    },
    /// Its policy is `never`: the fleet stops.
    Stop,
    /// It failed more than `limit` times within the window: the fleet stops.
    LimitReached {
        /// Its failures within the window, this one included.
        count: usize,
    },
}

impl Restarts {
    /// The book for `--restart`, `--restart-role`, `--restart-limit`, `--restart-window-s`
    /// in a fleet of `routers` routers started by `fleet up`.
    pub fn new(
        default: RestartPolicy,
        per_role: &[(String, RestartPolicy)],
        limit: u32,
        window_s: f64,
        routers: usize,
    ) -> Result<Self> {
        if limit == 0 {
            bail!("--restart-limit 0: must be at least 1 (use --restart never for no restarts)");
        }
        for (role, policy) in per_role {
            if *policy == RestartPolicy::OnFailure
                && let Some(why) = cannot_restart_with(role, routers)
            {
                bail!("--restart-role {role}=on-failure: {why}");
            }
        }
        Ok(Self {
            default,
            per_role: per_role.iter().cloned().collect(),
            limit,
            window: Duration::from_secs_f64(window_s),
            routers,
            started: Instant::now(),
            recent: HashMap::new(),
            first_backoff: FIRST_BACKOFF,
            pending: Vec::new(),
            events: Vec::new(),
            nemesis: Vec::new(),
        })
    }

    /// Restarts wait until every process has counted the dead one gone: a token back within
    /// the liveliness `grace` never left (`formation_bus::token_loss_grace`), so a restart
    /// inside it would be a process nobody saw go (in lockstep the simulator would apply no
    /// controller-loss policy and the relay would wait for data of ticks the new agent never
    /// ran). The first back-off is at least the grace and 50 ms (the start-up of a process,
    /// 100 ms or more to open its session, adds to that margin): 250 ms after real time's
    /// 200 ms grace as before, 2.05 s after lockstep's 2 s.
    pub fn after_the_grace(mut self, grace: Duration) -> Self {
        self.first_backoff = FIRST_BACKOFF.max(grace + Duration::from_millis(50));
        self
    }

    /// The policy of a child: its role's override, else `--restart` for agents, `on-failure`
    /// for one of two routers (surviving a router is what `--routers 2` is for), else `never`.
    pub fn policy(&self, child: &str) -> RestartPolicy {
        let role = role_of(child);
        match self.per_role.get(role) {
            Some(p) => *p,
            None if role == "router" && self.routers >= 2 => RestartPolicy::OnFailure,
            None if cannot_restart(role).is_none() => self.default,
            None => RestartPolicy::Never,
        }
    }

    /// How many routers `fleet up` started (0 with `--connect`).
    pub fn routers(&self) -> usize {
        self.routers
    }

    /// A child died (`failed`: non-zero exit or a signal) at sim time `sim_s`.
    pub fn died(&mut self, child: &str, failed: bool, status: &str, sim_s: f64) -> Decision {
        if !failed || self.policy(child) == RestartPolicy::Never {
            return Decision::Stop;
        }
        let now = Instant::now();
        let recent = self.recent.entry(child.to_string()).or_default();
        while recent.front().is_some_and(|t| now.duration_since(*t) > self.window) {
            recent.pop_front();
        }
        if recent.len() >= self.limit as usize {
            return Decision::LimitReached { count: recent.len() + 1 };
        }
        let backoff =
            self.first_backoff.saturating_mul(1 << recent.len().min(8)).min(MAX_BACKOFF.max(self.first_backoff));
        recent.push_back(now);
        let count = recent.len();
        self.events.push(RestartEvent {
            child: child.to_string(),
            status: status.to_string(),
            died_at_wall_s: now.duration_since(self.started).as_secs_f64(),
            died_at_sim_s: sim_s,
            backoff_s: backoff.as_secs_f64(),
            restarted_at_wall_s: None,
        });
        self.pending.push((child.to_string(), now + backoff, self.events.len() - 1));
        Decision::Restart { backoff, count }
    }

    /// The children whose back-off has passed (taken out of the pending list).
    pub fn due(&mut self) -> Vec<String> {
        let now = Instant::now();
        let (due, wait): (Vec<_>, Vec<_>) = self.pending.drain(..).partition(|(_, at, _)| *at <= now);
        self.pending = wait;
        due.into_iter()
            .map(|(child, _, event)| {
                self.events[event].restarted_at_wall_s = Some(now.duration_since(self.started).as_secs_f64());
                child
            })
            .collect()
    }

    /// Wall time since the fleet started (s).
    pub fn elapsed_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Records an action of the process nemesis (`crate::nemesis::Event`, as metrics.json
    /// `fleet.nemesis` lists it).
    pub fn record_nemesis(&mut self, event: serde_json::Value) {
        self.nemesis.push(event);
    }

    /// Restarts so far.
    pub fn total(&self) -> usize {
        self.events.len()
    }

    /// The `fleet.restarts` object of metrics.json.
    pub fn to_json(&self) -> serde_json::Value {
        let mut per: std::collections::BTreeMap<&str, usize> = Default::default();
        for e in &self.events {
            *per.entry(e.child.as_str()).or_default() += 1;
        }
        let mut policies: std::collections::BTreeMap<&str, &str> = Default::default();
        for role in ROLES {
            policies.insert(role, self.policy(role).as_str());
        }
        serde_json::json!({
            "policy": policies,
            "limit": self.limit,
            "window_s": self.window.as_secs_f64(),
            "total": self.total(),
            "per_process": per,
            "events": self.events,
        })
    }

    /// Writes `fleet.restarts` into the run's metrics.json (the simulator wrote the rest).
    pub fn amend(&self, out: &Path) {
        let Some(m) = crate::outputs::amend_fleet_metrics(out, |fleet| {
            fleet["restarts"] = self.to_json();
            fleet["nemesis"] = serde_json::to_value(&self.nemesis).unwrap_or_default();
        }) else {
            return;
        };
        // report.md's "Fleet" section came from the simulator, before the launcher knew.
        let report = out.join("report.md");
        if let Ok(mut md) = std::fs::read_to_string(&report) {
            let per: Vec<String> = m["fleet"]["restarts"]["per_process"]
                .as_object()
                .map(|o| o.iter().map(|(k, v)| format!("{k} × {v}")).collect())
                .unwrap_or_default();
            md.push_str(&format!(
                "## Restarts\n\nThe launcher restarted {} process(es){}; {} nemesis action(s) (metrics.json \
                 `fleet.restarts`, `fleet.nemesis`).\n",
                self.total(),
                if per.is_empty() { String::new() } else { format!(": {}", per.join(", ")) },
                self.nemesis.len()
            ));
            let _ = std::fs::write(&report, md);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::parse_role_policy;

    #[test]
    fn only_agents_restart_and_the_others_say_why() {
        assert_eq!(parse_role_policy("agent=on-failure").unwrap().1, RestartPolicy::OnFailure);
        assert_eq!(parse_role_policy("simulator=never").unwrap().1, RestartPolicy::Never);
        for role in ["simulator", "chaos", "tender"] {
            let e = parse_role_policy(&format!("{role}=on-failure")).unwrap_err();
            assert!(e.contains(role) && e.contains("only agents restart"), "{e}");
        }
        // A router restarts only when it has a twin.
        let router = [parse_role_policy("router=on-failure").unwrap()];
        let e = Restarts::new(RestartPolicy::Never, &router, 5, 60.0, 1).err().unwrap().to_string();
        assert!(e.contains("--routers 2"), "{e}");
        let r = Restarts::new(RestartPolicy::Never, &router, 5, 60.0, 2).unwrap();
        assert_eq!(r.policy("router-1"), RestartPolicy::OnFailure);
        let r = Restarts::new(RestartPolicy::Never, &[], 5, 60.0, 2).unwrap();
        assert_eq!((r.policy("router-2"), r.policy("agent-1")), (RestartPolicy::OnFailure, RestartPolicy::Never));
        let r = Restarts::new(RestartPolicy::Never, &[], 5, 60.0, 1).unwrap();
        assert_eq!(r.policy("router"), RestartPolicy::Never);
        let never = [("router".to_string(), RestartPolicy::Never)];
        assert_eq!(
            Restarts::new(RestartPolicy::Never, &never, 5, 60.0, 2).unwrap().policy("router-1"),
            RestartPolicy::Never
        );
        assert!(parse_role_policy("robot=never").unwrap_err().contains("unknown role"));
        assert!(parse_role_policy("agent=always").unwrap_err().contains("unknown policy"));
        assert!(parse_role_policy("agent").unwrap_err().contains("ROLE=POLICY"));
        let r = Restarts::new(RestartPolicy::OnFailure, &[], 5, 60.0, 1).unwrap();
        assert_eq!(r.policy("agent-3"), RestartPolicy::OnFailure);
        assert_eq!(r.policy("simulator"), RestartPolicy::Never);
        let r = Restarts::new(RestartPolicy::OnFailure, &[("agent".into(), RestartPolicy::Never)], 5, 60.0, 1).unwrap();
        assert_eq!(r.policy("agent-3"), RestartPolicy::Never);
        assert!(Restarts::new(RestartPolicy::OnFailure, &[], 0, 60.0, 1).is_err());
    }

    #[test]
    fn back_off_doubles_and_the_limit_stops_the_fleet() {
        let mut r = Restarts::new(RestartPolicy::OnFailure, &[], 3, 60.0, 1).unwrap();
        assert!(matches!(r.died("agent-1", false, "exit code 0", 1.0), Decision::Stop), "a clean exit is no failure");
        assert!(matches!(r.died("simulator", true, "killed by SIGKILL", 1.0), Decision::Stop));
        let mut backoffs = Vec::new();
        for _ in 0..3 {
            match r.died("agent-2", true, "killed by SIGKILL", 2.0) {
                Decision::Restart { backoff, .. } => backoffs.push(backoff.as_millis()),
                _ => panic!("restart expected"),
            }
        }
        assert_eq!(backoffs, [250, 500, 1000]);
        // After a grace of 2 s (lockstep's) the first restart waits 2.05 s, doubling up to 4 s;
        // after real time's 200 ms the back-off is as without a grace.
        let mut g =
            Restarts::new(RestartPolicy::OnFailure, &[], 3, 60.0, 1).unwrap().after_the_grace(Duration::from_secs(2));
        let waits: Vec<u128> = (0..3)
            .map(|_| match g.died("agent-2", true, "killed by SIGKILL", 2.0) {
                Decision::Restart { backoff, .. } => backoff.as_millis(),
                _ => panic!("restart expected"),
            })
            .collect();
        assert_eq!(waits, [2050, 4000, 4000]);
        let mut g = Restarts::new(RestartPolicy::OnFailure, &[], 3, 60.0, 1)
            .unwrap()
            .after_the_grace(Duration::from_millis(200));
        assert!(
            matches!(g.died("agent-2", true, "killed by SIGKILL", 2.0), Decision::Restart { backoff, .. } if backoff.as_millis() == 250)
        );
        assert!(matches!(r.died("agent-2", true, "killed by SIGKILL", 3.0), Decision::LimitReached { count: 4 }));
        // Another agent has its own budget.
        assert!(matches!(r.died("agent-5", true, "exit code 1", 3.0), Decision::Restart { count: 1, .. }));
        assert_eq!(r.total(), 4);
        assert!(r.due().is_empty(), "nothing is due before its back-off");
        std::thread::sleep(Duration::from_millis(300));
        let mut due = r.due();
        due.sort();
        assert_eq!(due, ["agent-2", "agent-5"]);
        let j = r.to_json();
        assert_eq!(j["per_process"]["agent-2"], 3);
        assert_eq!(j["policy"]["agent"], "on-failure");
        assert_eq!(j["policy"]["simulator"], "never");
        assert!(j["events"][0]["restarted_at_wall_s"].is_number());
        assert!(j["events"][1]["restarted_at_wall_s"].is_null(), "agent-2's second restart waits 0.5 s");
    }
}
