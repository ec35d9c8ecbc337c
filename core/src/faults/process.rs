//! Planned process faults: `[[chaos.process]]` in a scenario's `[chaos]`, the process nemesis
//! at a sim time (issue 16, item 6). `fleet up` carries them out on its own processes; the
//! simulator holds the lockstep tick boundary while it does, so a crash of an agent covers
//! exactly the ticks [k, k + d) and the run equals the in-process twin that models the same
//! outage ([`AgentOutage`]).
//!
//! ```toml
//! [[chaos.process]]
//! action = "crash"      # crash | restart | pause
//! process = "agent/3"   # agent/<i>, router, router/<n> (crash); any process (pause)
//! at_s = 5.0            # sim time of the tick boundary it happens at
//! for_s = 2.0           # crash: sim seconds down (absent: the rest of the run);
//!                       # pause: wall seconds stopped (SIGSTOP, then SIGCONT)
//! recover = "checkpoint" # agent crash/restart: checkpoint (default) or cold
//! ```
//!
//! - `crash` of `agent/<i>`: SIGKILL at the boundary of tick k = at_s / T_c; its robot gets
//!   `faults.on_controller_loss` and its neighbours see it silent over [k, k + d); at k + d it
//!   is started again and rejoins, from the checkpoint of the last tick c < k with
//!   (c + 1) % `faults.checkpoint_every` = 0 (or cold, θ̂(0) and s̄ = 0, when there is none or
//!   `recover = "cold"`).
//! - `restart`: a crash with d = 0 (killed and started again at the same boundary: only the
//!   controller state the restart loses changes the run).
//! - `crash` of `router` / `router/<n>` (`fleet up --routers 2`): SIGKILL; `fleet up` starts
//!   it again after its back-off; the fleet carries on through the other router.
//! - `pause`: SIGSTOP of any process (`agent/<i>`, `simulator`, `chaos`, `tender`, `router`),
//!   SIGCONT `for_s` wall seconds later. A lockstep run only slows down (sim time does not pass
//!   while the fleet waits for a stopped process), so its trajectory is unchanged.
//!
//! A crash of the simulator, the chaos proxy or the tender-service is refused: they hold state
//! a restart would lose, so the run would end (`fleet chaos kill` does that at runtime).

use crate::error::ConfigError;
use serde::{Deserialize, Serialize};

/// A pause longer than this is refused: Zenoh's lease (10 s) would end the stopped process's
/// sessions, and the fleet with them.
pub const MAX_PAUSE_S: f64 = 8.0;

/// `[[chaos.process]]` as written.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessFaultFile {
    /// `crash`, `restart` or `pause`.
    pub action: String,
    /// `agent/<i>`, `simulator`, `chaos`, `tender`, `router` or `router/<n>`.
    pub process: String,
    /// Sim time (s) of the tick boundary it happens at.
    pub at_s: f64,
    /// Crash: sim seconds down (absent: the rest of the run). Pause: wall seconds stopped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub for_s: Option<f64>,
    /// Agent crash or restart: `checkpoint` (default) or `cold`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recover: Option<String>,
}

/// Which process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Process {
    /// The agent of robot i (1-based).
    Agent(usize),
    /// The plant.
    Simulator,
    /// The chaos proxy (relay).
    Chaos,
    /// The tender-service.
    Tender,
    /// Router n (1-based; `router` is the first).
    Router(usize),
}

impl Process {
    /// Parses `agent/3` (or `agent-3`, a child's name), `simulator`, `chaos`, `tender`,
    /// `router`, `router/2` (or `router-2`). Robot and router numbers are not range-checked
    /// here (0 is refused).
    pub fn parse(s: &str) -> Option<Self> {
        let s = s.trim();
        if let Some(i) = s.strip_prefix("agent/").or_else(|| s.strip_prefix("agent-")) {
            return i.parse().ok().filter(|&i| i >= 1).map(Self::Agent);
        }
        if let Some(n) = s.strip_prefix("router") {
            return match n {
                "" => Some(Self::Router(1)),
                n => n.strip_prefix(['/', '-'])?.parse().ok().filter(|&n| n >= 1).map(Self::Router),
            };
        }
        match s {
            "simulator" => Some(Self::Simulator),
            "chaos" => Some(Self::Chaos),
            "tender" => Some(Self::Tender),
            _ => None,
        }
    }

    /// Why a restart of this process would lose what the run needs (None: it can restart): the
    /// reason `fleet up --restart-role` and a planned crash are refused with.
    pub fn restart_loses(self) -> Option<&'static str> {
        match self {
            Self::Simulator => Some("the simulator holds the plant's state and the recording: its crash ends the run"),
            Self::Chaos => Some(
                "the chaos proxy holds the bundles in flight and the seeded fault engine's state: a restarted proxy \
                 would not replay",
            ),
            Self::Tender => Some("the tender-service holds the runtime awards, which are not durable"),
            Self::Agent(_) | Self::Router(_) => None,
        }
    }

    /// The name `fleet chaos` and the nemesis take (`agent/3`, `router/2`).
    pub fn name(self) -> String {
        match self {
            Self::Agent(i) => format!("agent/{i}"),
            Self::Simulator => "simulator".into(),
            Self::Chaos => "chaos".into(),
            Self::Tender => "tender".into(),
            Self::Router(n) => format!("router/{n}"),
        }
    }
}

/// Where a restarted agent's controller state comes from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Recovery {
    /// The newest checkpoint the simulator holds (cold if there is none).
    #[default]
    Checkpoint,
    /// θ̂(0), s̄ = 0.
    Cold,
}

impl std::str::FromStr for Recovery {
    type Err = String;

    /// `checkpoint` or `cold` (the `--recover` flags of the agent, `fleet up` and `fleet chaos
    /// start`).
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "checkpoint" => Ok(Self::Checkpoint),
            "cold" => Ok(Self::Cold),
            o => Err(format!("`{o}`: expected checkpoint or cold")),
        }
    }
}

impl Recovery {
    /// The name used in files and flags.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Checkpoint => "checkpoint",
            Self::Cold => "cold",
        }
    }
}

/// What a planned process fault does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "action", rename_all = "lowercase")]
pub enum ProcessAction {
    /// SIGKILL; an agent is started again after `down_ticks` (None: never), a router after its
    /// back-off.
    Crash {
        /// Ticks down (agents).
        down_ticks: Option<u64>,
        /// Agents: where the restarted controller's state comes from.
        recover: Recovery,
    },
    /// SIGSTOP, SIGCONT after `wall_s`.
    Pause {
        /// Wall seconds stopped.
        wall_s: f64,
    },
}

/// One validated planned process fault.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProcessFault {
    /// The tick boundary it happens at (before tick `at_tick` is sensed).
    pub at_tick: u64,
    /// Which process.
    pub process: Process,
    /// What happens to it.
    pub action: ProcessAction,
}

impl ProcessFault {
    /// The agent outage this fault causes, if it is a crash of an agent.
    pub fn outage(&self) -> Option<AgentOutage> {
        match (self.process, self.action) {
            (Process::Agent(i), ProcessAction::Crash { down_ticks, recover }) => Some(AgentOutage {
                robot: i,
                from_tick: self.at_tick,
                until_tick: down_ticks.map(|d| self.at_tick + d),
                recover,
            }),
            _ => None,
        }
    }
}

/// Robot `robot`'s controller is down over ticks [from_tick, until_tick) (None: to the end).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AgentOutage {
    /// Robot (1-based).
    pub robot: usize,
    /// First tick without the controller.
    pub from_tick: u64,
    /// The tick it rejoins at (None: never).
    pub until_tick: Option<u64>,
    /// Where its state comes from when it rejoins.
    pub recover: Recovery,
}

/// One thing that happens at a tick boundary ([`boundary`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Boundary {
    /// The agent of this outage is started again (it rejoins at this tick).
    Start(AgentOutage),
    /// This fault happens.
    Fault(ProcessFault),
}

/// What happens at the boundary of tick k, in the order every runner carries it out: agents
/// whose outage ends here are started, then the faults of tick k in plan order (a restart's
/// start right after its crash).
pub fn boundary(faults: &[ProcessFault], k: u64) -> impl Iterator<Item = Boundary> + '_ {
    let starts = faults
        .iter()
        .filter_map(ProcessFault::outage)
        .filter(move |o| o.until_tick == Some(k) && o.from_tick < k)
        .map(Boundary::Start);
    let here = faults.iter().filter(move |f| f.at_tick == k).flat_map(|f| {
        let again = f.outage().filter(|o| o.until_tick == Some(o.from_tick)).map(Boundary::Start);
        std::iter::once(Boundary::Fault(*f)).chain(again)
    });
    starts.chain(here)
}

/// Every agent outage of `faults`.
pub fn agent_outages(faults: &[ProcessFault]) -> impl Iterator<Item = AgentOutage> + '_ {
    faults.iter().filter_map(ProcessFault::outage)
}

/// The tick of the newest checkpoint robot `robot`'s agent has put before the boundary of
/// tick `k`, one every `every` ticks (after tick c when (c + 1) % every = 0) while it was up
/// (not within one of `outages`, which are in time order). None: it has put none.
pub fn newest_checkpoint(outages: &[AgentOutage], robot: usize, every: u64, k: u64) -> Option<u64> {
    if every == 0 || k == 0 {
        return None;
    }
    let down =
        |c: u64| outages.iter().any(|o| o.robot == robot && o.from_tick <= c && o.until_tick.is_none_or(|u| c < u));
    // Candidates c = m·every - 1 < k, newest first.
    let mut m = k / every;
    while m > 0 {
        let c = m * every - 1;
        if !down(c) {
            return Some(c);
        }
        m -= 1;
    }
    None
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid { field: field.into(), reason: reason.into() }
}

/// Validates `[[chaos.process]]` for `n` robots, control period `period` and `ticks` ticks;
/// `prefix` is prepended to field names (`chaos.`).
pub fn validate_processes(
    files: &[ProcessFaultFile],
    n: usize,
    period: f64,
    ticks: u64,
    prefix: &str,
) -> Result<Vec<ProcessFault>, ConfigError> {
    let mut out: Vec<ProcessFault> = Vec::with_capacity(files.len());
    for (x, f) in files.iter().enumerate() {
        let field = |name: &str| format!("{prefix}process[{x}].{name}");
        let process = Process::parse(&f.process).ok_or_else(|| {
            invalid(
                field("process"),
                format!("\"{}\": expected agent/<i>, simulator, chaos, tender, router or router/<n>", f.process),
            )
        })?;
        if let Process::Agent(i) = process
            && i > n
        {
            return Err(invalid(field("process"), format!("robot {i} is not in 1..={n}")));
        }
        // The fleet starts with every process alive and runs tick 0 first; a restarted agent
        // knows a run is under way from the simulator's state once a tick after 0 is done.
        let at_tick = (f.at_s / period - 1e-9).ceil();
        if !f.at_s.is_finite() || at_tick < 2.0 || at_tick >= ticks as f64 {
            return Err(invalid(
                field("at_s"),
                format!(
                    "{} must lie in [{}, {}) s: after the first two control periods and before the horizon",
                    f.at_s,
                    2.0 * period,
                    ticks as f64 * period
                ),
            ));
        }
        let at_tick = at_tick as u64;
        let agent = matches!(process, Process::Agent(_));
        if f.recover.is_some() && !(agent && f.action != "pause") {
            return Err(invalid(field("recover"), "applies to a crash or restart of an agent only"));
        }
        let recover = match f.recover.as_deref() {
            None => Recovery::Checkpoint,
            Some(r) => r.parse().map_err(|e: String| invalid(field("recover"), e))?,
        };
        let action = match f.action.as_str() {
            "crash" | "restart" => {
                if let Some(why) = process.restart_loses() {
                    return Err(invalid(
                        field("process"),
                        format!("a {} of {} would end the run ({why}): plan a pause instead", f.action, f.process),
                    ));
                }
                let down_ticks = match (f.action.as_str(), f.for_s) {
                    ("restart", Some(_)) => {
                        return Err(invalid(field("for_s"), "a restart is a crash with no time down: no for_s"));
                    }
                    ("restart", None) => Some(0),
                    (_, Some(d)) if !agent => {
                        return Err(invalid(
                            field("for_s"),
                            format!("{d}: a killed router is started again after its back-off; no for_s"),
                        ));
                    }
                    (_, Some(d)) if d.is_finite() && d >= 0.0 => Some((d / period - 1e-9).ceil().max(0.0) as u64),
                    (_, Some(d)) => return Err(invalid(field("for_s"), format!("{d} must be a finite time >= 0"))),
                    (_, None) => None,
                };
                ProcessAction::Crash { down_ticks: if agent { down_ticks } else { None }, recover }
            }
            "pause" => match f.for_s {
                Some(w) if w.is_finite() && w > 0.0 && w <= MAX_PAUSE_S => ProcessAction::Pause { wall_s: w },
                Some(w) => {
                    return Err(invalid(
                        field("for_s"),
                        format!(
                            "{w} must lie in (0, {MAX_PAUSE_S}] wall seconds (past Zenoh's 10 s lease the \
                             stopped process loses its sessions)"
                        ),
                    ));
                }
                None => return Err(invalid(field("for_s"), "required for a pause (wall seconds stopped)")),
            },
            o => return Err(invalid(field("action"), format!("\"{o}\": expected crash, restart or pause"))),
        };
        let fault = ProcessFault { at_tick, process, action };
        if let Some(new) = fault.outage()
            && let Some(old) = agent_outages(&out).find(|o| {
                o.robot == new.robot
                    && o.from_tick <= new.from_tick
                    && o.until_tick.is_none_or(|u| new.from_tick < u || (u == new.from_tick && o.from_tick == u))
            })
        {
            return Err(invalid(
                field("at_s"),
                format!(
                    "agent/{} is already down from tick {} (an earlier [[chaos.process]]): crashes of one agent \
                     must not overlap; list them in time order",
                    old.robot, old.from_tick
                ),
            ));
        }
        if out.iter().any(|o| o.at_tick > at_tick) {
            return Err(invalid(field("at_s"), "list [[chaos.process]] in time order"));
        }
        out.push(fault);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<ProcessFault>, ConfigError> {
        #[derive(Deserialize)]
        struct F {
            process: Vec<ProcessFaultFile>,
        }
        let f: F = toml::from_str(text).unwrap();
        // 8 robots, 1 kHz, 10 s.
        validate_processes(&f.process, 8, 1e-3, 10_000, "chaos.")
    }

    #[test]
    fn crash_restart_and_pause_become_ticks() {
        let p = parse(
            r#"
            [[process]]
            action = "crash"
            process = "agent/3"
            at_s = 5.0
            for_s = 2.0
            [[process]]
            action = "pause"
            process = "simulator"
            at_s = 6.0
            for_s = 1.5
            [[process]]
            action = "restart"
            process = "agent/3"
            at_s = 8.0
            recover = "cold"
            [[process]]
            action = "crash"
            process = "router/2"
            at_s = 9.0
            "#,
        )
        .unwrap();
        assert_eq!(
            p[0],
            ProcessFault {
                at_tick: 5000,
                process: Process::Agent(3),
                action: ProcessAction::Crash { down_ticks: Some(2000), recover: Recovery::Checkpoint }
            }
        );
        assert_eq!(p[1].action, ProcessAction::Pause { wall_s: 1.5 });
        assert_eq!(p[1].process, Process::Simulator);
        assert_eq!(
            p[2].outage(),
            Some(AgentOutage { robot: 3, from_tick: 8000, until_tick: Some(8000), recover: Recovery::Cold })
        );
        assert_eq!(p[3].process, Process::Router(2));
        assert_eq!(p[3].outage(), None);
        let outages: Vec<_> = agent_outages(&p).collect();
        assert_eq!(outages.len(), 2);
        assert_eq!(outages[0].until_tick, Some(7000));
        assert_eq!(boundary(&p, 5000).collect::<Vec<_>>(), [Boundary::Fault(p[0])]);
        assert_eq!(boundary(&p, 7000).collect::<Vec<_>>(), [Boundary::Start(outages[0])]);
        assert_eq!(
            boundary(&p, 8000).collect::<Vec<_>>(),
            [Boundary::Fault(p[2]), Boundary::Start(outages[1])],
            "a restart: killed, then started"
        );
        assert_eq!(boundary(&p, 5001).count(), 0);
    }

    #[test]
    fn the_newest_checkpoint_skips_the_ticks_its_agent_was_down() {
        let o = [AgentOutage { robot: 3, from_tick: 25, until_tick: Some(47), recover: Recovery::Checkpoint }];
        // Every 10 ticks: after ticks 9, 19, 29, ...
        assert_eq!(newest_checkpoint(&o, 3, 10, 9), None, "tick 9's comes at the boundary of 10");
        assert_eq!(newest_checkpoint(&o, 3, 10, 10), Some(9));
        assert_eq!(newest_checkpoint(&o, 3, 10, 25), Some(19), "crashed at 25");
        assert_eq!(newest_checkpoint(&o, 3, 10, 47), Some(19), "29 and 39 fell in the outage");
        assert_eq!(newest_checkpoint(&o, 3, 10, 50), Some(49));
        assert_eq!(newest_checkpoint(&o, 2, 10, 47), Some(39), "another robot");
        assert_eq!(newest_checkpoint(&o, 3, 0, 47), None, "never");
    }

    #[test]
    fn bad_process_faults_name_the_field() {
        let field = |text: &str| parse(text).unwrap_err().field().map(str::to_owned);
        let one = |body: &str| format!("[[process]]\n{body}");
        assert_eq!(
            field(&one("action = \"crash\"\nprocess = \"agent/9\"\nat_s = 1")),
            Some("chaos.process[0].process".into())
        );
        assert_eq!(
            field(&one("action = \"crash\"\nprocess = \"robot/1\"\nat_s = 1")),
            Some("chaos.process[0].process".into())
        );
        assert_eq!(
            field(&one("action = \"crash\"\nprocess = \"simulator\"\nat_s = 1")),
            Some("chaos.process[0].process".into())
        );
        assert_eq!(
            field(&one("action = \"crash\"\nprocess = \"agent/1\"\nat_s = 0.001")),
            Some("chaos.process[0].at_s".into())
        );
        assert_eq!(
            field(&one("action = \"crash\"\nprocess = \"agent/1\"\nat_s = 10")),
            Some("chaos.process[0].at_s".into())
        );
        assert_eq!(
            field(&one("action = \"pause\"\nprocess = \"chaos\"\nat_s = 1")),
            Some("chaos.process[0].for_s".into())
        );
        assert_eq!(
            field(&one("action = \"pause\"\nprocess = \"chaos\"\nat_s = 1\nfor_s = 12")),
            Some("chaos.process[0].for_s".into())
        );
        assert_eq!(
            field(&one("action = \"restart\"\nprocess = \"agent/1\"\nat_s = 1\nfor_s = 1")),
            Some("chaos.process[0].for_s".into())
        );
        assert_eq!(
            field(&one("action = \"crash\"\nprocess = \"router\"\nat_s = 1\nfor_s = 1")),
            Some("chaos.process[0].for_s".into())
        );
        assert_eq!(
            field(&one("action = \"pause\"\nprocess = \"agent/1\"\nat_s = 1\nfor_s = 1\nrecover = \"cold\"")),
            Some("chaos.process[0].recover".into())
        );
        assert_eq!(
            field(&one("action = \"crash\"\nprocess = \"agent/1\"\nat_s = 1\nrecover = \"warm\"")),
            Some("chaos.process[0].recover".into())
        );
        assert_eq!(
            field(&one("action = \"explode\"\nprocess = \"agent/1\"\nat_s = 1")),
            Some("chaos.process[0].action".into())
        );
        let overlap = "[[process]]\naction = \"crash\"\nprocess = \"agent/2\"\nat_s = 1\nfor_s = 2\n\
                       [[process]]\naction = \"crash\"\nprocess = \"agent/2\"\nat_s = 2\nfor_s = 1";
        assert_eq!(field(overlap), Some("chaos.process[1].at_s".into()));
        let after = "[[process]]\naction = \"crash\"\nprocess = \"agent/2\"\nat_s = 1\nfor_s = 2\n\
                     [[process]]\naction = \"crash\"\nprocess = \"agent/2\"\nat_s = 3\nfor_s = 1";
        assert!(parse(after).is_ok(), "back at 3 s, down again at 3 s: fine");
        let order = "[[process]]\naction = \"pause\"\nprocess = \"chaos\"\nat_s = 3\nfor_s = 1\n\
                     [[process]]\naction = \"pause\"\nprocess = \"tender\"\nat_s = 2\nfor_s = 1";
        assert_eq!(field(order), Some("chaos.process[1].at_s".into()));
    }
}
