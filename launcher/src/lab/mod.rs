//! `fleet lab`: a network of lab hosts on this machine, each a Linux network namespace with
//! its own network stack and address, so a fleet's messages cross real veth links, a bridge
//! and the kernel's TCP/UDP instead of loopback.
//!
//! A lab named `L` with hosts h0..hN is:
//! - namespaces `fleet-L-h0` … `fleet-L-hN`, each with loopback up and `eth0`, one end of a
//!   veth pair whose other end (`hK`) is a port of the bridge `br0`;
//! - the namespace `fleet-L-sw` holding that bridge (the switch: outside the hosts, and outside
//!   the machine's own namespace, whose firewall, e.g. docker's, never sees the lab's frames);
//! - one veth from the machine's own namespace to the bridge, `fl-L` (the operator's port: the
//!   launcher and the user's shell reach the lab's routers through it).
//!
//! Addresses come from the benchmarking range 198.18.0.0/15 (RFC 2544), one /24 per lab:
//! host K is `.K+1`, the operator's port `.254`. No host has a default route, so nothing in a
//! lab reaches beyond the lab and the operator's port.
//!
//! Every lab is recorded in `/run/fleet-lab/L.json` (its subnet, its owner's pid) before any
//! of it is made, under a lock, so two labs made at once get two subnets and a lab whose
//! owner died (a killed `fleet up --lab-hosts`) is found and removed by `fleet lab down
//! --stale`. Removing a lab deletes its namespaces; with them go their links, addresses,
//! nftables rules and qdiscs, and the operator's port (the peer of a veth that dies).

pub mod cmd;
pub mod faults;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Where the labs are recorded (a tmpfs: gone at reboot, as the namespaces are).
pub const RECORDS: &str = "/run/fleet-lab";
/// The most hosts of one lab (h0..h250: addresses .1 to .251 of its /24).
pub const MAX_HOSTS: usize = 250;
/// Longest lab name: `fl-<name>` must fit Linux's 15-byte interface names.
pub const MAX_NAME: usize = 10;
/// The /24 subnets of 198.18.0.0/15.
const SUBNETS: u16 = 512;

/// One lab, as recorded.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Lab {
    /// Its name (`[a-z0-9]`, at most [`MAX_NAME`]).
    pub name: String,
    /// The index of its /24 in 198.18.0.0/15 (0 is 198.18.0.0/24, 256 is 198.19.0.0/24).
    pub subnet: u16,
    /// N: the hosts are h0..hN.
    pub hosts: usize,
    /// The MTU of every link.
    pub mtu: u32,
    /// The process that removes it when it ends (`fleet up --lab-hosts`); none for a lab
    /// made by `fleet lab up`, which stays until `fleet lab down`.
    pub owner: Option<u32>,
}

impl Lab {
    /// The namespace of host `k`.
    pub fn ns(&self, k: usize) -> String {
        format!("fleet-{}-h{k}", self.name)
    }

    /// The namespace of the bridge.
    pub fn switch_ns(&self) -> String {
        format!("fleet-{}-sw", self.name)
    }

    /// The operator's port in this machine's own namespace.
    pub fn operator_link(&self) -> String {
        format!("fl-{}", self.name)
    }

    fn octets(&self) -> (u8, u8) {
        (18 + (self.subnet / 256) as u8, (self.subnet % 256) as u8)
    }

    /// The address of host `k`.
    pub fn addr(&self, k: usize) -> Ipv4Addr {
        let (b, c) = self.octets();
        Ipv4Addr::new(198, b, c, (k + 1) as u8)
    }

    /// The address of the operator's port.
    pub fn operator_addr(&self) -> Ipv4Addr {
        let (b, c) = self.octets();
        Ipv4Addr::new(198, b, c, 254)
    }

    /// The lab's subnet, e.g. `198.18.3.0/24`.
    pub fn cidr(&self) -> String {
        let (b, c) = self.octets();
        format!("198.{b}.{c}.0/24")
    }

    /// The command line that runs `program args` on host `k` (`ip netns exec` keeps the
    /// process id: it enters the namespace and execs the program in place).
    pub fn wrap(&self, k: usize, program: &Path, args: &[String]) -> (PathBuf, Vec<String>) {
        let mut a = vec!["netns".to_string(), "exec".into(), self.ns(k), program.display().to_string()];
        a.extend(args.iter().cloned());
        (ip_binary(), a)
    }

    fn record_path(name: &str) -> PathBuf {
        Path::new(RECORDS).join(format!("{name}.json"))
    }
}

/// How to make a lab.
#[derive(Debug, Clone)]
pub struct LabSpec {
    /// Name (default: a fresh one).
    pub name: Option<String>,
    /// N: hosts h0..hN.
    pub hosts: usize,
    /// MTU of every link.
    pub mtu: u32,
    /// Removed by whoever holds it (`fleet up`), or left for `fleet lab down`.
    pub owned: bool,
}

/// Checks a lab name.
pub fn check_name(name: &str) -> Result<()> {
    if name.is_empty() || name.len() > MAX_NAME || !name.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit()) {
        bail!(
            "lab name `{name}`: 1 to {MAX_NAME} lower-case letters and digits (it names namespaces fleet-<name>-hK and \
             the link fl-<name>, which Linux limits to 15 bytes)"
        );
    }
    Ok(())
}

/// A fresh lab name (from the clock and the process id).
pub fn fresh_name() -> String {
    let id = formation_bus::new_run_id();
    format!("l{}", &id[..7])
}

/// `ip`, from PATH or the system directories (root's PATH may lack /usr/sbin under sudo).
fn ip_binary() -> PathBuf {
    let dirs = std::env::var_os("PATH").map(|p| std::env::split_paths(&p).collect::<Vec<_>>()).unwrap_or_default();
    dirs.into_iter()
        .chain(["/usr/sbin", "/sbin", "/usr/bin", "/bin"].map(PathBuf::from))
        .map(|d| d.join("ip"))
        .find(|p| p.is_file())
        .unwrap_or_else(|| PathBuf::from("ip"))
}

/// Refuses, with the reason, where labs cannot be made: not root, or no iproute2.
pub fn check_host() -> Result<()> {
    if !nix::unistd::geteuid().is_root() {
        bail!(
            "lab hosts are network namespaces, which only root can make (run as root, or under sudo); \
             nothing was changed"
        );
    }
    let ip = ip_binary();
    let ok = Command::new(&ip).arg("-V").output().map(|o| o.status.success()).unwrap_or(false);
    if !ok {
        bail!("lab hosts need iproute2's `ip` (Debian: apt-get install iproute2); {} did not run", ip.display());
    }
    Ok(())
}

/// Runs `ip ARGS`; the error names the command and what it printed.
fn ip(args: &[&str]) -> Result<()> {
    let out =
        Command::new(ip_binary()).args(args).output().with_context(|| format!("running ip {}", args.join(" ")))?;
    if !out.status.success() {
        bail!("ip {} failed: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(())
}

fn ip_output(args: &[&str]) -> Result<String> {
    let out =
        Command::new(ip_binary()).args(args).output().with_context(|| format!("running ip {}", args.join(" ")))?;
    if !out.status.success() {
        bail!("ip {} failed: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Every lab recorded.
pub fn recorded() -> Vec<Lab> {
    let Ok(dir) = std::fs::read_dir(RECORDS) else { return Vec::new() };
    let mut labs: Vec<Lab> = dir
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| std::fs::read_to_string(e.path()).ok())
        .filter_map(|t| serde_json::from_str(&t).ok())
        .collect();
    labs.sort_by(|a, b| a.name.cmp(&b.name));
    labs
}

/// A recorded lab by name.
pub fn find(name: &str) -> Result<Lab> {
    check_name(name)?;
    let text = std::fs::read_to_string(Lab::record_path(name))
        .with_context(|| format!("no lab `{name}` (`fleet lab list` shows the labs; `fleet lab up` makes one)"))?;
    serde_json::from_str(&text).with_context(|| format!("reading {}", Lab::record_path(name).display()))
}

/// The lab names that have namespaces or an operator's port on this machine, recorded or not
/// (leftovers of a crash are found by name).
fn present() -> Result<std::collections::BTreeSet<String>> {
    let mut names = std::collections::BTreeSet::new();
    for line in ip_output(&["netns", "list"])?.lines() {
        let ns = line.split_whitespace().next().unwrap_or("");
        if let Some(rest) = ns.strip_prefix("fleet-")
            && let Some((name, host)) = rest.rsplit_once('-')
            && (host == "sw" || host.strip_prefix('h').is_some_and(|k| k.parse::<usize>().is_ok()))
        {
            names.insert(name.to_string());
        }
    }
    for line in ip_output(&["-o", "link", "show"])?.lines() {
        // `7: fl-abc@if3: <...>`
        if let Some(name) =
            line.split(": ").nth(1).and_then(|l| l.split('@').next()).and_then(|l| l.strip_prefix("fl-"))
        {
            names.insert(name.to_string());
        }
    }
    Ok(names)
}

/// An exclusive lock on the records while a lab is chosen and recorded.
struct RecordsLock(#[allow(dead_code)] nix::fcntl::Flock<std::fs::File>);

impl RecordsLock {
    fn take() -> Result<Self> {
        std::fs::create_dir_all(RECORDS).with_context(|| format!("creating {RECORDS}"))?;
        let path = Path::new(RECORDS).join(".lock");
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        nix::fcntl::Flock::lock(f, nix::fcntl::FlockArg::LockExclusive)
            .map(Self)
            .map_err(|(_, e)| anyhow::anyhow!("locking {}: {e}", path.display()))
    }
}

/// Makes a lab: records it, then its namespaces, bridge, links and addresses. On any failure
/// what was made is removed again.
pub fn up(spec: &LabSpec) -> Result<Lab> {
    check_host()?;
    if spec.hosts == 0 || spec.hosts > MAX_HOSTS {
        bail!("--hosts {}: 1 to {MAX_HOSTS} (the lab has hosts h0..hN)", spec.hosts);
    }
    if !(576..=65535).contains(&spec.mtu) {
        bail!("--mtu {}: 576 to 65535 bytes", spec.mtu);
    }
    let lab = {
        let _lock = RecordsLock::take()?;
        let name = spec.name.clone().unwrap_or_else(fresh_name);
        check_name(&name)?;
        let present = present()?;
        if present.contains(&name) || Lab::record_path(&name).exists() {
            bail!("a lab named `{name}` exists (`fleet lab down {name}` removes it)");
        }
        let used: std::collections::HashSet<u16> = recorded().iter().map(|l| l.subnet).collect();
        let own = ip_output(&["-4", "-o", "addr", "show"])?;
        let subnet = (0..SUBNETS)
            .find(|i| {
                let probe = Lab { name: String::new(), subnet: *i, hosts: 0, mtu: 0, owner: None };
                let prefix = probe.cidr();
                let prefix = prefix.trim_end_matches("0/24");
                !used.contains(i) && !own.contains(&format!(" {prefix}"))
            })
            .context("every /24 of 198.18.0.0/15 is in use on this machine")?;
        let lab = Lab { name, subnet, hosts: spec.hosts, mtu: spec.mtu, owner: spec.owned.then(std::process::id) };
        std::fs::write(Lab::record_path(&lab.name), serde_json::to_vec_pretty(&lab)?)
            .with_context(|| format!("writing {}", Lab::record_path(&lab.name).display()))?;
        lab
    };
    if let Err(e) = build(&lab) {
        let _ = down(&lab.name);
        return Err(e.context(format!("making lab `{}`", lab.name)));
    }
    tracing::info!(lab = %lab.name, subnet = %lab.cidr(), hosts = lab.hosts + 1, mtu = lab.mtu, "lab up");
    Ok(lab)
}

fn build(lab: &Lab) -> Result<()> {
    let sw = lab.switch_ns();
    let mtu = lab.mtu.to_string();
    ip(&["netns", "add", &sw])?;
    ip(&["-n", &sw, "link", "set", "lo", "up"])?;
    ip(&["-n", &sw, "link", "add", "br0", "mtu", &mtu, "type", "bridge"])?;
    ip(&["-n", &sw, "link", "set", "br0", "up"])?;
    for k in 0..=lab.hosts {
        let ns = lab.ns(k);
        let port = format!("h{k}");
        ip(&["netns", "add", &ns])?;
        ip(&["-n", &ns, "link", "set", "lo", "up"])?;
        ip(&["-n", &sw, "link", "add", &port, "mtu", &mtu, "type", "veth", "peer", "name", "eth0", "netns", &ns])?;
        ip(&["-n", &sw, "link", "set", &port, "master", "br0", "up"])?;
        let addr = format!("{}/24", lab.addr(k));
        ip(&["-n", &ns, "addr", "add", &addr, "dev", "eth0"])?;
        ip(&["-n", &ns, "link", "set", "eth0", "mtu", &mtu, "up"])?;
    }
    let op = lab.operator_link();
    ip(&["link", "add", &op, "mtu", &mtu, "type", "veth", "peer", "name", "op", "netns", &sw])?;
    ip(&["-n", &sw, "link", "set", "op", "master", "br0", "up"])?;
    ip(&["addr", "add", &format!("{}/24", lab.operator_addr()), "dev", &op])?;
    ip(&["link", "set", &op, "up"])?;
    Ok(())
}

/// What `down` removed.
#[derive(Debug, Default)]
pub struct Removed {
    /// Namespaces deleted.
    pub namespaces: Vec<String>,
    /// Links deleted in this machine's own namespace.
    pub links: Vec<String>,
    /// Whether a record was removed.
    pub record: bool,
}

/// Removes lab `name`: every namespace `fleet-<name>-*`, its operator's port and its record.
/// Idempotent: what is already gone is skipped.
pub fn down(name: &str) -> Result<Removed> {
    check_name(name)?;
    let mut removed = Removed::default();
    for line in ip_output(&["netns", "list"])?.lines() {
        let ns = line.split_whitespace().next().unwrap_or("");
        let Some(rest) = ns.strip_prefix(&format!("fleet-{name}-")) else { continue };
        if rest == "sw" || rest.strip_prefix('h').is_some_and(|k| k.parse::<usize>().is_ok()) {
            ip(&["netns", "del", ns])?;
            removed.namespaces.push(ns.to_string());
        }
    }
    let op = format!("fl-{name}");
    if ip_output(&["-o", "link", "show", "dev", &op]).is_ok() {
        // Normally gone with the switch's namespace (its veth peer); a leftover of a crash
        // between the two is deleted here.
        if ip(&["link", "del", &op]).is_ok() {
            removed.links.push(op);
        }
    }
    let record = Lab::record_path(name);
    if record.exists() {
        std::fs::remove_file(&record).with_context(|| format!("removing {}", record.display()))?;
        removed.record = true;
    }
    Ok(removed)
}

/// The labs to remove for `fleet lab down --stale`: recorded labs whose owner is no longer
/// running, and namespaces or ports of labs with no record.
pub fn stale() -> Result<Vec<String>> {
    // A lab being made is recorded first (under the lock), so one without a record is left over.
    let _lock = RecordsLock::take()?;
    let recorded = recorded();
    let known: std::collections::HashSet<&str> = recorded.iter().map(|l| l.name.as_str()).collect();
    let mut names: Vec<String> = recorded
        .iter()
        .filter(|l| l.owner.is_some_and(|pid| !Path::new(&format!("/proc/{pid}")).exists()))
        .map(|l| l.name.clone())
        .collect();
    names.extend(present()?.into_iter().filter(|n| !known.contains(n.as_str())));
    names.sort();
    names.dedup();
    Ok(names)
}

/// Every lab on this machine, recorded or left over.
pub fn all() -> Result<Vec<String>> {
    let mut names: Vec<String> = recorded().into_iter().map(|l| l.name).collect();
    names.extend(present()?);
    names.sort();
    names.dedup();
    Ok(names)
}

/// A lab removed when dropped (`fleet up --lab-hosts`: on every exit path but SIGKILL, after
/// which `fleet lab down --stale` finds it).
pub struct LabGuard(pub Lab);

impl Drop for LabGuard {
    fn drop(&mut self) {
        match down(&self.0.name) {
            Ok(r) => tracing::info!(lab = %self.0.name, namespaces = r.namespaces.len(), "lab removed"),
            Err(e) => tracing::error!(lab = %self.0.name, "removing the lab: {e:#} (`fleet lab down {}`)", self.0.name),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_in_the_benchmarking_range_and_apart_per_lab() {
        let lab = |subnet| Lab { name: "a".into(), subnet, hosts: 3, mtu: 1500, owner: None };
        assert_eq!(lab(0).addr(0), Ipv4Addr::new(198, 18, 0, 1));
        assert_eq!(lab(0).addr(3), Ipv4Addr::new(198, 18, 0, 4));
        assert_eq!(lab(0).operator_addr(), Ipv4Addr::new(198, 18, 0, 254));
        assert_eq!(lab(7).cidr(), "198.18.7.0/24");
        assert_eq!(lab(256).addr(0), Ipv4Addr::new(198, 19, 0, 1));
        assert_eq!(lab(511).cidr(), "198.19.255.0/24");
        assert_eq!(lab(3).ns(2), "fleet-a-h2");
        assert_eq!(lab(3).operator_link(), "fl-a");
    }

    #[test]
    fn names_fit_linux_interface_names() {
        assert!(check_name("abc123").is_ok());
        assert!(check_name(&fresh_name()).is_ok());
        for bad in ["", "ABC", "a-b", "a/b", "abcdefghijk"] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
        assert!(format!("fl-{}", "a".repeat(MAX_NAME)).len() <= 15);
    }
}
