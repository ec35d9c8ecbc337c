//! The routers `fleet up` starts: one (`router`), or with `--routers 2` two linked ones
//! (`router-1`, `router-2`) for failover.
//!
//! With two, each router listens on its own loopback port and connects to the other (a mesh:
//! whichever comes back after a crash links up again at once), and every process of the fleet
//! gets both endpoints. A Zenoh client holds one session to one router at a time; when that
//! router dies the client opens a session to the other within milliseconds and declares its
//! subscribers, queryables and liveliness tokens there again. The tokens' brief absence is
//! hidden by the liveliness grace (`formation_bus::token_loss_grace`), so nobody counts the others as gone; messages
//! lost in flight are recovered by the lockstep re-requests (`--resend-ms`). A router is
//! stateless, so a dead one is restarted on its port (`--restart-role router=never` stops the
//! fleet instead).

use crate::children::Supervisor;
use crate::cli::{RouterArgs, UpArgs};
use anyhow::{Result, bail};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The routers of a fleet: how many and where.
#[derive(Debug, Clone)]
pub struct Routers {
    /// Every router's endpoint, in order (`router-1` first). Empty when `fleet up --connect`
    /// uses an existing router.
    pub endpoints: Vec<String>,
    /// How they link: every router to every other (`--routers 2`), or a star, every router to
    /// the first (a router per lab host, each linked to h0's).
    pub star: bool,
}

impl Routers {
    /// Checks `--routers` against the other flags and picks the endpoints: `--listen` for
    /// the first, free loopback ports for the others (QUIC with `--secure`); with
    /// `--connect`, the ones given.
    pub fn choose(a: &UpArgs) -> Result<(Self, Vec<String>)> {
        if !(1..=2).contains(&a.routers) {
            bail!("--routers {}: 1 or 2", a.routers);
        }
        if a.routers == 2 {
            let why = if a.connect.is_some() {
                Some("--connect uses an existing router; give all its endpoints with --connect A,B instead")
            } else if a.listen.as_ref().is_some_and(|l| !formation_bus::is_loopback_endpoint(l)) {
                Some(
                    "the second router listens on a free loopback port, so --listen must be on loopback too; on \
                     several hosts, start `fleet router --connect` on each and give them all with --connect A,B",
                )
            } else if a.proxy_hosts_router {
                Some("with --proxy-hosts-router the chaos proxy is the router, and a second proxy would not replay")
            } else if a.sim_hosts_router {
                Some("with --sim-hosts-router the simulator is the router, and there is one simulator")
            } else if a.secure {
                Some(
                    "over QUIC a client whose router died first waits for a handshake with the dead one to time out \
                     before it tries the other, longer than the real-time 200 ms liveliness grace (measured: 4 of 8 agents \
                     counted lost and braked); the two routers' access control does allow their link (`fleet acl`), \
                     so two `fleet router --certs --access-control --connect` joined with --connect A,B work, \
                     without that guarantee",
                )
            } else {
                None
            };
            if let Some(why) = why {
                bail!("--routers 2: {why}");
            }
        }
        if let Some(c) = &a.connect {
            let all: Vec<String> = c.split(',').map(|e| e.trim().to_string()).filter(|e| !e.is_empty()).collect();
            if all.is_empty() {
                bail!("--connect `{c}`: no endpoint");
            }
            return Ok((Self { endpoints: Vec::new(), star: false }, all));
        }
        let mut endpoints = Vec::new();
        for i in 0..a.routers {
            endpoints.push(match (i, &a.listen, a.secure) {
                (0, Some(l), _) => l.clone(),
                (_, _, true) => format!("quic/127.0.0.1:{}", crate::net::free_udp_port()?),
                (_, _, false) => format!("tcp/127.0.0.1:{}", crate::net::free_port()?),
            });
        }
        Ok((Self { endpoints: endpoints.clone(), star: false }, endpoints))
    }

    /// A router on each of a lab's hosts (`fleet up --lab-routers per-host`): `router-1` on h0,
    /// `router-K+1` on hK, each host's linked to h0's.
    pub fn per_host(lab: &crate::lab::Lab, secure: bool, udp: bool) -> Self {
        Self { endpoints: (0..=lab.hosts).map(|k| crate::up::lab_endpoint(lab, k, secure, udp)).collect(), star: true }
    }

    /// The child name of router `i` (0-based).
    pub fn name(&self, i: usize) -> String {
        if self.endpoints.len() == 1 { "router".to_string() } else { format!("router-{}", i + 1) }
    }

    /// Starts every router (each linked to the others) and waits until each listens.
    pub fn start(
        &self,
        sup: &mut Supervisor,
        fleet: &Path,
        secure: Option<&(PathBuf, PathBuf)>,
        insecure: bool,
        without_access_control: bool,
    ) -> Result<()> {
        for (i, ep) in self.endpoints.iter().enumerate() {
            let mut router = RouterArgs::on(ep);
            router.connect = match (self.star, i) {
                (true, 0) => Vec::new(),
                (true, _) => vec![self.endpoints[0].clone()],
                (false, _) => self.endpoints.iter().filter(|e| *e != ep).cloned().collect(),
            };
            if let Some((certs, acl)) = secure {
                router.certs = Some(certs.clone());
                router.access_control = (!without_access_control).then(|| acl.clone());
            }
            router.insecure = insecure;
            let name = self.name(i);
            sup.spawn(&name, fleet, &router.to_args())?;
            match crate::net::tcp_addr(ep) {
                Some(addr) => crate::net::wait_port(addr, Duration::from_secs(15), sup)?,
                // QUIC (UDP): nothing to connect to without a handshake; the router says when
                // it listens.
                None => crate::net::wait_line(sup, &name, "router up", Duration::from_secs(15))?,
            }
        }
        Ok(())
    }
}
