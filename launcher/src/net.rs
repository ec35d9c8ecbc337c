//! Ports, endpoints and waits of the processes `fleet` starts: free loopback ports, an
//! endpoint's address, a sibling binary, and the bounded waits for a router to accept
//! connections (a child that exits meanwhile ends the wait, naming it).

use crate::children::{Supervisor, describe};
use anyhow::{Context, Result, bail};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A free UDP port on 127.0.0.1 (for a QUIC listener).
pub fn free_udp_port() -> Result<u16> {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").context("finding a free UDP port on 127.0.0.1")?;
    Ok(s.local_addr()?.port())
}

/// A free TCP port on 127.0.0.1.
pub fn free_port() -> Result<u16> {
    let l = TcpListener::bind("127.0.0.1:0").context("finding a free port on 127.0.0.1")?;
    Ok(l.local_addr()?.port())
}

pub(crate) fn tcp_addr(endpoint: &str) -> Option<SocketAddr> {
    let addr = endpoint.strip_prefix("tcp/").or_else(|| endpoint.strip_prefix("tls/"))?;
    addr.split('#').next()?.parse().ok()
}

/// The host of an endpoint (`quic/198.18.0.1:7447` gives `198.18.0.1`), unless it is on loopback.
pub(crate) fn endpoint_host(endpoint: &str) -> Option<String> {
    let addr = endpoint.split_once('/')?.1.split('#').next()?;
    let host = addr.rsplit_once(':')?.0.trim_start_matches('[').trim_end_matches(']');
    (!formation_bus::is_loopback_endpoint(endpoint)).then(|| host.to_string())
}

pub(crate) fn sibling_binary(dir: &Path, name: &str) -> Result<PathBuf> {
    let p = dir.join(name);
    if p.is_file() {
        Ok(p)
    } else {
        bail!(
            "binary `{name}` not found in {} (build the workspace: cargo build --release --workspace, or pass --bin-dir)",
            dir.display()
        )
    }
}

/// Waits until child `name` has printed a line containing `needle` (bounded; fails if it exits).
pub(crate) fn wait_line(sup: &mut Supervisor, name: &str, needle: &str, timeout: Duration) -> Result<()> {
    let deadline = Instant::now() + timeout;
    while !sup.tail(name).iter().any(|l| l.contains(needle)) {
        if let Some((who, st)) = sup.poll() {
            bail!("{who} exited ({}) before the router listened:\n{}", describe(&st), sup.tail(&who).join("\n"));
        }
        if Instant::now() >= deadline {
            bail!("{name} did not say `{needle}` within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// Waits until child `name`, which hosts the router on `endpoint`, accepts connections: a TCP
/// port to connect to, or (QUIC, UDP) its log line saying it listens.
pub(crate) fn wait_router(sup: &mut Supervisor, name: &str, endpoint: &str) -> Result<()> {
    match tcp_addr(endpoint) {
        Some(addr) => wait_port(addr, Duration::from_secs(15), sup),
        None => wait_line(sup, name, formation_bus::ROUTER_LISTENING, Duration::from_secs(15)),
    }
}

pub(crate) fn wait_port(addr: SocketAddr, timeout: Duration, sup: &mut Supervisor) -> Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        if TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
            return Ok(());
        }
        if let Some((name, st)) = sup.poll() {
            bail!(
                "{name} exited ({}) before the router accepted connections:\n{}",
                describe(&st),
                sup.tail(&name).join("\n")
            );
        }
        if Instant::now() >= deadline {
            bail!("the router did not accept connections on {addr} within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
