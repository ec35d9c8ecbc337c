//! Every Zenoh key expression of the fleet, in one place. `prefix` is `fleet` by default
//! (`--prefix`), so several fleets can share one router. Robots are numbered from 1.
//!
//! | key | kind | payload | publisher -> subscriber |
//! |---|---|---|---|
//! | `{p}/agent/{i}/sensor` | put | binary [`crate::messages::sim_to_agent::SensorSample`] | simulator -> agent i |
//! | `{p}/agent/{i}/torque` | put | binary [`crate::messages::agent_to_sim::TorqueCommand`] | agent i -> simulator |
//! | `{p}/agent/{i}/shared` | put | binary [`crate::messages::agent_to_agent::SharedData`] | agent i -> relay |
//! | `{p}/agent/{i}/inbox` | put | binary [`crate::messages::agent_to_agent::Bundle`] | relay -> agent i |
//! | `{p}/host/{set}/sensor` | put | binary [`crate::messages::batch::SENSOR_BATCH`] of the robots of `{set}` | simulator -> agent host (`--host`) |
//! | `{p}/host/{set}/torque` | put | binary [`crate::messages::batch::TORQUE_BATCH`] of the robots of `{set}` | agent host (`--batch`) -> simulator |
//! | `{p}/host/{set}/shared` | put | binary [`crate::messages::batch::SHARED_BATCH`] of the robots of `{set}` | agent host (`--batch`) -> relay |
//! | `{p}/host/{set}/inbox` | put | binary [`crate::messages::batch::BUNDLE_BATCH`] of the robots of `{set}` | relay (`--host`) -> agent host |
//! | `{p}/agent/{i}/state` | queryable | JSON [`crate::messages::state::AgentState`] | agent i |
//! | `{p}/sim/state` | queryable | JSON [`crate::messages::state::SimState`] | simulator |
//! | `{p}/sim/progress` | put | JSON [`crate::messages::state::SimProgress`] | simulator -> launcher, tender-service |
//! | `{p}/tender/state` | queryable | JSON [`crate::messages::tender::TenderState`] | tender-service |
//! | `{p}/tender/schedule` | put | JSON [`crate::messages::tender::TenderState`] | tender-service -> agents |
//! | `{p}/tender/award` | queryable | JSON [`crate::messages::tender::AwardRequest`] in, [`crate::messages::tender::AwardReply`] out | CLI -> tender-service |
//! | `{p}/chaos/state` | queryable | JSON [`crate::messages::state::RelayState`] | relay (chaos) |
//! | `{p}/chaos/plan` | queryable | plan TOML in (none: read), JSON `{ok, plan_version, t, plan}` out or an error reply | CLI -> relay |
//! | `{p}/chaos/clear` | queryable | JSON `{ok, plan_version, t}` | CLI -> relay |
//! | `{p}/chaos/topology/{i}` | queryable | JSON list of [`crate::messages::agent_to_agent::InNeighbours`] (every graph of the timeline) | relay |
//! | `{p}/alive/{role}/{id}` | liveliness | — | every process (`agent/1`.., `simulator/0`, `tender/0`, `chaos/0`) |

/// The default prefix.
pub const DEFAULT_PREFIX: &str = "fleet";

/// Roles that declare liveliness tokens.
pub mod role {
    /// One robot's controller (`id` = robot number).
    pub const AGENT: &str = "agent";
    /// The plant.
    pub const SIMULATOR: &str = "simulator";
    /// The tender-service.
    pub const TENDER: &str = "tender";
    /// The relay / chaos proxy.
    pub const CHAOS: &str = "chaos";
    /// A `fleet up` that joined a shared router (`--connect`): its claim on the prefix.
    pub const LAUNCHER: &str = "launcher";
}

/// Checks a prefix: non-empty Zenoh key made of plain chunks (no wildcards, no `$`, no leading
/// or trailing `/`).
pub fn check_prefix(prefix: &str) -> Result<(), String> {
    if prefix.is_empty() {
        return Err("the prefix is empty".into());
    }
    for chunk in prefix.split('/') {
        if chunk.is_empty() {
            return Err(format!("\"{prefix}\" has an empty chunk (leading, trailing or double '/')"));
        }
        if chunk.contains(['*', '$', '?', '#']) {
            return Err(format!("\"{prefix}\" contains a wildcard or reserved character"));
        }
    }
    Ok(())
}

/// `{p}/agent/{i}/sensor`.
pub fn sensor(p: &str, robot: usize) -> String {
    format!("{p}/agent/{robot}/sensor")
}
/// `{p}/agent/{i}/torque`.
pub fn torque(p: &str, robot: usize) -> String {
    format!("{p}/agent/{robot}/torque")
}
/// `{p}/agent/*/torque` (the simulator's subscription).
pub fn all_torques(p: &str) -> String {
    format!("{p}/agent/*/torque")
}
/// `{p}/agent/{i}/shared`.
pub fn shared(p: &str, robot: usize) -> String {
    format!("{p}/agent/{robot}/shared")
}
/// `{p}/agent/*/shared` (the relay's subscription).
pub fn all_shared(p: &str) -> String {
    format!("{p}/agent/*/shared")
}
/// `{p}/agent/{i}/inbox`.
pub fn inbox(p: &str, robot: usize) -> String {
    format!("{p}/agent/{robot}/inbox")
}
/// `{p}/host/{set}/sensor`: the sensor batches of the agent host of robots `set`
/// ([`crate::Ids::key_chunk`], e.g. `1-4`). Its robots' own sensor keys carry only resends.
pub fn host_sensor(p: &str, set: &crate::Ids) -> String {
    format!("{p}/host/{}/sensor", set.key_chunk())
}
/// `{p}/host/{set}/torque`: the torque batches of a host.
pub fn host_torque(p: &str, set: &crate::Ids) -> String {
    format!("{p}/host/{}/torque", set.key_chunk())
}
/// `{p}/host/*/torque` (the simulator's subscription to every host's torques).
pub fn all_host_torques(p: &str) -> String {
    format!("{p}/host/*/torque")
}
/// `{p}/host/{set}/shared`: the shared-data batches of a host.
pub fn host_shared(p: &str, set: &crate::Ids) -> String {
    format!("{p}/host/{}/shared", set.key_chunk())
}
/// `{p}/host/*/shared` (the relay's subscription to every host's shared data).
pub fn all_host_shared(p: &str) -> String {
    format!("{p}/host/*/shared")
}
/// `{p}/host/{set}/inbox`: the bundle batches of a host.
pub fn host_inbox(p: &str, set: &crate::Ids) -> String {
    format!("{p}/host/{}/inbox", set.key_chunk())
}
/// The `{set}` chunk of a host key `{p}/host/{set}/...`, if the key has that shape (test a
/// robot against it with [`crate::ids::chunk_contains`]).
pub fn host_of<'a>(p: &str, key: &'a str) -> Option<&'a str> {
    let rest = key.strip_prefix(p)?.strip_prefix("/host/")?;
    let (set, _) = rest.split_once('/')?;
    (!set.is_empty()).then_some(set)
}
/// `{p}/agent/{i}/state`.
pub fn agent_state(p: &str, robot: usize) -> String {
    format!("{p}/agent/{robot}/state")
}
/// `{p}/agent/*/state` (what a user queries).
pub fn all_agent_states(p: &str) -> String {
    format!("{p}/agent/*/state")
}
/// `{p}/sim/state`.
pub fn sim_state(p: &str) -> String {
    format!("{p}/sim/state")
}
/// `{p}/sim/progress`.
pub fn sim_progress(p: &str) -> String {
    format!("{p}/sim/progress")
}
/// `{p}/tender/state`.
pub fn tender_state(p: &str) -> String {
    format!("{p}/tender/state")
}
/// `{p}/tender/schedule`.
pub fn tender_schedule(p: &str) -> String {
    format!("{p}/tender/schedule")
}
/// `{p}/tender/award`.
pub fn tender_award(p: &str) -> String {
    format!("{p}/tender/award")
}
/// `{p}/chaos/state`.
pub fn chaos_state(p: &str) -> String {
    format!("{p}/chaos/state")
}
/// `{p}/chaos/plan`.
pub fn chaos_plan(p: &str) -> String {
    format!("{p}/chaos/plan")
}
/// `{p}/chaos/clear`.
pub fn chaos_clear(p: &str) -> String {
    format!("{p}/chaos/clear")
}
/// `{p}/chaos/topology/{i}`.
pub fn chaos_topology(p: &str, robot: usize) -> String {
    format!("{p}/chaos/topology/{robot}")
}
/// `{p}/alive/{role}/{id}`.
pub fn alive(p: &str, role: &str, id: usize) -> String {
    format!("{p}/alive/{role}/{id}")
}
/// `{p}/alive/**`.
pub fn all_alive(p: &str) -> String {
    format!("{p}/alive/**")
}
/// `{p}/agent/{i}/checkpoint`: agent i's controller state to resume from (JSON, put by the
/// agent, kept and served by the simulator).
pub fn checkpoint(p: &str, i: usize) -> String {
    format!("{p}/agent/{i}/checkpoint")
}
/// `{p}/agent/*/checkpoint`.
pub fn all_checkpoints(p: &str) -> String {
    format!("{p}/agent/*/checkpoint")
}

/// `{p}/launcher/nemesis`: a command queryable of `fleet up` (payload JSON `{action, process,
/// for_s?}`): kill, pause or resume one of its processes.
pub fn nemesis(p: &str) -> String {
    format!("{p}/launcher/nemesis")
}

/// `{p}/alive/launcher/{claim}`: the liveliness token by which a `fleet up` on a shared router
/// claims the prefix; `claim` is `<start time, ms since 1970, 13 digits>-<run id>`, so claims
/// sort by when they were made and the earliest runs (one run per prefix, also when two
/// launchers start at once).
pub fn launcher_claim(p: &str, claim: &str) -> String {
    format!("{p}/alive/{}/{claim}", role::LAUNCHER)
}

/// `{p}/alive/launcher/*`: every launcher's claim on the prefix.
pub fn launcher_claims(p: &str) -> String {
    format!("{p}/alive/{}/*", role::LAUNCHER)
}

/// `{p}/alive/agent/*`: every agent's liveliness token.
pub fn alive_agents(p: &str) -> String {
    format!("{p}/alive/{}/*", role::AGENT)
}
/// `{p}/alive/*/0`: the liveliness tokens of the simulator, the relay and the tender-service.
pub fn alive_services(p: &str) -> String {
    format!("{p}/alive/*/0")
}

/// The robot of an agent's liveliness token `{p}/alive/agent/{i}`, if the key has that shape.
pub fn agent_of_alive(p: &str, key: &str) -> Option<crate::ids::RobotId> {
    let id = key.strip_prefix(p)?.strip_prefix("/alive/")?.strip_prefix(role::AGENT)?.strip_prefix('/')?;
    crate::ids::RobotId::new(id.parse().ok()?)
}

/// The robot number in a key `{p}/agent/{i}/...`, if the key has that shape.
pub fn robot_of(p: &str, key: &str) -> Option<crate::ids::RobotId> {
    let rest = key.strip_prefix(p)?.strip_prefix("/agent/")?;
    let (id, _) = rest.split_once('/')?;
    crate::ids::RobotId::new(id.parse().ok()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_have_the_documented_shape() {
        assert_eq!(sensor("fleet", 3), "fleet/agent/3/sensor");
        assert_eq!(agent_state("a/b", 12), "a/b/agent/12/state");
        assert_eq!(alive("fleet", role::AGENT, 4), "fleet/alive/agent/4");
        assert_eq!(robot_of("fleet", "fleet/agent/7/torque").map(|r| r.get()), Some(7));
        assert_eq!(robot_of("fleet", "fleet/agent/0/torque"), None);
        assert_eq!(robot_of("fleet", "fleet/agent/x/torque"), None);
        assert_eq!(agent_of_alive("fleet", &alive("fleet", role::AGENT, 4)).map(|r| r.get()), Some(4));
        assert_eq!(agent_of_alive("fleet", "fleet/alive/agent/0"), None);
        assert_eq!(agent_of_alive("fleet", "fleet/alive/chaos/0"), None);
        assert_eq!(agent_of_alive("fleet", "fleet/alive/agentx/3"), None);
        assert_eq!(robot_of("fleet", "other/agent/7/torque"), None);
        let host = crate::ids::parse_ids("4,1-3").unwrap();
        assert_eq!(host_sensor("fleet", &host), "fleet/host/1-4/sensor");
        assert_eq!(host_of("fleet", &host_torque("fleet", &host)), Some("1-4"));
        assert_eq!(host_of("fleet", "fleet/agent/1/torque"), None);
        assert_eq!(host_of("fleet", "fleet/host//torque"), None);
    }

    #[test]
    fn prefixes_are_checked() {
        assert!(check_prefix("fleet").is_ok());
        assert!(check_prefix("lab/fleet2").is_ok());
        assert!(check_prefix("").is_err());
        assert!(check_prefix("/fleet").is_err());
        assert!(check_prefix("fleet/*").is_err());
        assert!(check_prefix("a//b").is_err());
    }
}
