//! Which robots run in which agent process: the hosts of `--agents-per-process`, the robots a
//! machine starts (`--agents`), and the process names (`agent-3`, `agent-1-4`).

use crate::cli::UpArgs;
use anyhow::{Result, bail};

/// The robots whose agents this machine starts: `--agents` (checked against the fleet and
/// its hosts of `per`), else all of them.
pub(crate) fn local_robots(agents: Option<&formation_core::Ids>, robots: usize, per: usize) -> Result<Vec<usize>> {
    let Some(set) = agents else { return Ok((1..=robots).collect()) };
    if let Some(i) = set.0.iter().find(|&&i| i > robots) {
        bail!("--agents {set}: robot {i} is not in the fleet (robots 1..={robots})");
    }
    for first in (1..=robots).step_by(per) {
        let host = host_robots(first, per, robots);
        let here = host.iter().filter(|i| set.0.contains(i)).count();
        if here != 0 && here != host.len() {
            bail!(
                "--agents {set}: with --agents-per-process {per} robots {} share one process; give all of them or none",
                formation_core::Ids(host)
            );
        }
    }
    let mut v = set.0.clone();
    v.sort_unstable();
    Ok(v)
}

/// The robots of the agent host whose first robot is `first` (hosts of `per`).
pub(crate) fn host_robots(first: usize, per: usize, robots: usize) -> Vec<usize> {
    (first..=(first + per - 1).min(robots)).collect()
}

/// The agent hosts whose messages are batched: every host of more than one robot, unless
/// `--per-robot-wire`.
pub(crate) fn batched_hosts(a: &UpArgs, robots: usize) -> Vec<formation_core::Ids> {
    let per = a.per();
    match per > 1 && !a.per_robot_wire {
        true => (1..=robots).step_by(per).map(|f| formation_core::Ids(host_robots(f, per, robots))).collect(),
        false => Vec::new(),
    }
}

/// The name of the agent process that runs robot `i`: `agent-3`, or for a host of `per`
/// robots `agent-1-4`.
pub fn agent_process(i: usize, per: usize, robots: usize) -> String {
    let first = (i - 1) / per * per + 1;
    let last = (first + per - 1).min(robots);
    if first == last { format!("agent-{first}") } else { format!("agent-{first}-{last}") }
}

#[cfg(test)]
mod tests {
    use super::{agent_process, local_robots};
    use formation_core::Ids;

    #[test]
    fn the_agents_of_a_machine_are_whole_hosts_of_the_fleet() {
        assert_eq!(local_robots(None, 3, 1).unwrap(), [1, 2, 3]);
        assert_eq!(local_robots(Some(&Ids(vec![7, 5, 6])), 8, 1).unwrap(), [5, 6, 7]);
        assert!(local_robots(Some(&Ids(Vec::new())), 8, 1).unwrap().is_empty(), "--agents none");
        assert!(local_robots(Some(&Ids(vec![9])), 8, 1).unwrap_err().to_string().contains("not in the fleet"));
        assert_eq!(local_robots(Some(&Ids(vec![4, 5, 6])), 8, 3).unwrap(), [4, 5, 6]);
        let e = local_robots(Some(&Ids(vec![3, 4])), 8, 3).unwrap_err().to_string();
        assert!(e.contains("robots 1-3 share one process"), "{e}");
    }

    #[test]
    fn each_robot_is_in_the_process_of_its_host() {
        assert_eq!(agent_process(3, 1, 8), "agent-3");
        assert_eq!(agent_process(3, 3, 8), "agent-1-3");
        assert_eq!(agent_process(4, 3, 8), "agent-4-6");
        assert_eq!(agent_process(8, 3, 8), "agent-7-8");
        assert_eq!(agent_process(7, 3, 7), "agent-7");
        assert_eq!(agent_process(5, 8, 8), "agent-1-8");
    }
}
