//! `fleet up --lab-hosts N` / `--lab NAME`: the fleet over lab hosts (`crate::lab`). The
//! router, the simulator, the tender-service and the chaos proxy run on h0, the agent
//! processes in blocks over h1..hN, so every agent message crosses a veth link, the bridge and
//! two network stacks; the launcher's own sessions (progress, nemesis, recorder, live view)
//! reach h0 through the operator's port.

use crate::cli::{LabRouters, LabTransport, UpArgs};
use crate::lab::{Lab, LabGuard, LabSpec};
use anyhow::{Result, bail};

/// The port the lab's router listens on: every lab host has a network stack of its own, so
/// the well-known Zenoh port is free on each.
pub const LAB_PORT: u16 = 7447;

/// The lab a fleet runs on, removed at the end when the run made it.
pub struct LabRun {
    /// The lab.
    pub lab: Lab,
    _guard: Option<LabGuard>,
}

/// Checks the lab flags against the others and makes (`--lab-hosts`) or finds (`--lab`) the
/// lab; none without those flags.
pub fn prepare(a: &UpArgs) -> Result<Option<LabRun>> {
    if a.lab_hosts.is_none() && a.lab.is_none() {
        return Ok(None);
    }
    let flag = if a.lab.is_some() { "--lab" } else { "--lab-hosts" };
    if a.routers != 1 {
        bail!(
            "{flag} with --routers {}: a lab has one router on h0, or one per host (--lab-routers per-host)",
            a.routers
        );
    }
    if a.lab_routers == LabRouters::PerHost && (a.sim_hosts_router || a.proxy_hosts_router) {
        bail!(
            "--lab-routers per-host with --{}-hosts-router: the hosts' routers link to h0's `fleet router`; drop one",
            if a.sim_hosts_router { "sim" } else { "proxy" }
        );
    }
    if a.secure && a.lab_transport == LabTransport::Udp {
        bail!("--lab-transport udp with --secure: a secure fleet's links are QUIC (TLS 1.3 over UDP); drop one");
    }
    let run = match (&a.lab, a.lab_hosts) {
        (Some(name), _) => {
            let lab = crate::lab::find(name)?;
            crate::lab::check_host()?;
            LabRun { lab, _guard: None }
        }
        (None, Some(n)) => {
            let name = lab_name(a.run_id.as_deref());
            let lab =
                crate::lab::up(&LabSpec { name: Some(name), hosts: usize::from(n), mtu: a.lab_mtu, owned: true })?;
            LabRun { lab: lab.clone(), _guard: Some(LabGuard(lab)) }
        }
        (None, None) => unreachable!("checked above"),
    };
    Ok(Some(run))
}

/// The name of the lab of a run: from its run id when that gives a valid name, else fresh.
fn lab_name(run_id: Option<&str>) -> String {
    let from_id: String = run_id
        .unwrap_or("")
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .map(|c| c.to_ascii_lowercase())
        .take(crate::lab::MAX_NAME - 1)
        .collect();
    match from_id.is_empty() {
        true => crate::lab::fresh_name(),
        // A leading `r` keeps the names of runs apart from `fleet lab up`'s.
        false => format!("r{from_id}"),
    }
}

/// The endpoint of a router on host `k` (QUIC when secure, else TCP or UDP).
pub fn endpoint(lab: &Lab, k: usize, secure: bool, udp: bool) -> String {
    let proto = match (secure, udp) {
        (true, _) => "quic",
        (false, true) => "udp",
        (false, false) => "tcp",
    };
    format!("{proto}/{}:{LAB_PORT}", lab.addr(k))
}

/// The lab host of agent process `j` of `processes`: blocks of consecutive processes over
/// h1..hN, as robots sit on machines (with 8 processes on 3 hosts: 3, 3, 2).
pub fn agent_host(j: usize, processes: usize, hosts: usize) -> usize {
    1 + j * hosts / processes.max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agents_are_spread_in_blocks_over_every_host_but_h0() {
        let hosts: Vec<usize> = (0..8).map(|j| agent_host(j, 8, 3)).collect();
        assert_eq!(hosts, [1, 1, 1, 2, 2, 2, 3, 3]);
        assert_eq!((0..2).map(|j| agent_host(j, 2, 4)).collect::<Vec<_>>(), [1, 3]);
        assert!((0..256).all(|j| (1..=5).contains(&agent_host(j, 256, 5))));
    }

    #[test]
    fn a_run_id_names_its_lab() {
        assert_eq!(lab_name(Some("0123456789abcdef")), "r012345678");
        assert!(crate::lab::check_name(&lab_name(Some("Run-7"))).is_ok());
        assert!(crate::lab::check_name(&lab_name(None)).is_ok());
        assert!(crate::lab::check_name(&lab_name(Some("---"))).is_ok());
    }
}
