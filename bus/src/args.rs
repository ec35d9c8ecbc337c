//! Flags shared by every fleet process.

use clap::{Args, ValueEnum};
pub use formation_core::messages::state::Mode;
use std::path::PathBuf;

/// Where to find the fleet (endpoints, comma-separated): read by every process and tool.
pub const ENV_CONNECT: &str = "FLEET_CONNECT";
/// The fleet's key prefix.
pub const ENV_PREFIX: &str = "FLEET_PREFIX";
/// The run id (see [`BusArgs::run_id`]).
pub const ENV_RUN_ID: &str = "FLEET_RUN_ID";
/// A Zenoh configuration file, as every Zenoh tool reads it.
pub const ENV_ZENOH_CONFIG: &str = "ZENOH_CONFIG";
/// The certificate directory (see [`BusArgs::certs`]).
pub const ENV_CERTS: &str = "FLEET_CERTS";
/// The identity (see [`BusArgs::identity`]).
pub const ENV_IDENTITY: &str = "FLEET_IDENTITY";
/// The variables above: `fleet up` removes them from its children's environment, since it
/// gives every child its session on the command line (a `ZENOH_CONFIG` meant for a tool must
/// not turn a fleet child into a peer that bypasses the relay).
pub const SESSION_ENV: [&str; 6] = [ENV_CONNECT, ENV_PREFIX, ENV_RUN_ID, ENV_ZENOH_CONFIG, ENV_CERTS, ENV_IDENTITY];

/// How a process joins the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SessionMode {
    /// Connects to a router; cannot route around it (the default for fleet processes).
    Client,
    /// A peer (not used by the fleet: peers could bypass the relay).
    Peer,
    /// A router (the `fleet router` process).
    Router,
}

impl SessionMode {
    /// Zenoh's spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Client => "client",
            Self::Peer => "peer",
            Self::Router => "router",
        }
    }
}

/// Zenoh connection flags.
#[derive(Debug, Clone, PartialEq, Args)]
pub struct BusArgs {
    /// Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable, or comma-separated
    /// in FLEET_CONNECT, which `fleet up` prints ready to export).
    #[arg(long = "connect", value_name = "ENDPOINT", env = ENV_CONNECT, value_delimiter = ',')]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; routers).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A Zenoh configuration file (JSON5), or ZENOH_CONFIG as every Zenoh tool reads it;
    /// --connect, --listen and --session-mode override it.
    #[arg(long = "zenoh-config", value_name = "FILE", env = ENV_ZENOH_CONFIG)]
    pub zenoh_config: Option<PathBuf>,
    /// Session mode (default: client, or router for `fleet router`).
    #[arg(long = "session-mode", value_enum)]
    pub session_mode: Option<SessionMode>,
    /// Key prefix of this fleet, so several fleets can share one router.
    #[arg(long, env = ENV_PREFIX, default_value = formation_core::messages::keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// The id of the run this process belongs to (`fleet up` makes one per run and writes it to
    /// OUT/run_id). Every sample this process puts carries it as its Zenoh attachment, and
    /// samples that carry another id, or none, are dropped and counted as stray (`stray` in
    /// the process's state). Without it the process puts no attachment and takes every sample.
    #[arg(long = "run-id", env = ENV_RUN_ID, value_name = "ID", value_parser = run_id)]
    pub run_id: Option<String>,
    /// Mutual TLS: the directory `fleet certs` wrote (`ca.pem`, `<identity>.pem`, `<identity>.key`).
    /// The session then trusts only that CA and proves `--identity` with its certificate; the
    /// endpoints must be `quic/HOST:PORT` (docs/security.md says why not `tls/`). The router's
    /// access control decides by that identity. Keys a --zenoh-config file sets win.
    #[arg(long, value_name = "DIR", env = ENV_CERTS, requires = "identity")]
    pub certs: Option<PathBuf>,
    /// Who this process is, with --certs: router, simulator, chaos, tender, operator, observer,
    /// `agent-<i>` or an agent host's `agent-host-<first>-<last>` (the common name of its
    /// certificate).
    #[arg(long, value_name = "NAME", env = ENV_IDENTITY, requires = "certs", value_parser = identity)]
    pub identity: Option<String>,
    /// A process that hosts the router (`--session-mode router`: the simulator or the chaos
    /// proxy in place of `fleet router`): Zenoh's access control to enforce on every session
    /// that connects, the JSON5 `fleet acl` prints and `fleet up --secure` writes to
    /// OUT/access_control.json5 (docs/security.md).
    #[arg(long = "access-control", value_name = "FILE")]
    pub access_control: Option<PathBuf>,
}

/// True when a Zenoh endpoint (`tcp/HOST:PORT`, `tls/[::1]:PORT#...`) listens or connects on
/// a loopback address only (127.0.0.0/8, ::1, localhost).
pub fn is_loopback_endpoint(endpoint: &str) -> bool {
    let addr = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let addr = addr.split(['#', '?']).next().unwrap_or(addr);
    let host = match addr.rsplit_once(':') {
        Some((h, _)) => h.trim_start_matches('[').trim_end_matches(']'),
        None => addr,
    };
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Command-line value parser for `--identity`.
pub fn identity(s: &str) -> Result<String, String> {
    if crate::acl::is_identity(s) {
        Ok(s.to_string())
    } else {
        Err(format!(
            "{s:?}: an identity is router, simulator, chaos, tender, operator, observer, agent-<i> or \
             agent-host-<first>-<last>"
        ))
    }
}

/// Command-line value parser for a run id: 1 to 64 characters from `A-Z a-z 0-9 . _ -`.
pub fn run_id(s: &str) -> Result<String, String> {
    let ok = (1..=64).contains(&s.len()) && s.bytes().all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b));
    if ok { Ok(s.to_string()) } else { Err(format!("{s:?}: a run id is 1 to 64 characters from A-Z a-z 0-9 . _ -")) }
}

/// A fresh run id: 16 hex digits from the time, the process id and the standard library's
/// per-process random hash keys (no dependency, and no two runs on one machine collide).
pub fn new_run_id() -> String {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    h.write_u128(now.as_nanos());
    h.write_u32(std::process::id());
    format!("{:016x}", h.finish())
}

impl Default for BusArgs {
    fn default() -> Self {
        Self {
            connect: Vec::new(),
            listen: Vec::new(),
            zenoh_config: None,
            session_mode: None,
            prefix: formation_core::messages::keys::DEFAULT_PREFIX.into(),
            run_id: None,
            certs: None,
            identity: None,
            access_control: None,
        }
    }
}

impl BusArgs {
    /// Flags for a client connecting to `endpoint` under `prefix`.
    pub fn client(endpoint: &str, prefix: &str) -> Self {
        Self { connect: vec![endpoint.into()], prefix: prefix.into(), ..Default::default() }
    }

    /// The flags as command-line arguments (for the launcher's children).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        for c in &self.connect {
            a.extend(["--connect".into(), c.clone()]);
        }
        for l in &self.listen {
            a.extend(["--listen".into(), l.clone()]);
        }
        if let Some(f) = &self.zenoh_config {
            a.extend(["--zenoh-config".into(), f.display().to_string()]);
        }
        if let Some(m) = self.session_mode {
            a.extend(["--session-mode".into(), m.as_str().into()]);
        }
        a.extend(["--prefix".into(), self.prefix.clone()]);
        push_opt(&mut a, "run-id", self.run_id.as_deref());
        push_opt(&mut a, "certs", self.certs.as_ref().map(|d| d.display()));
        push_opt(&mut a, "identity", self.identity.as_deref());
        push_opt(&mut a, "access-control", self.access_control.as_ref().map(|d| d.display()));
        a
    }
}

/// The timing-mode flag every fleet process takes (it must be the same across the fleet).
#[derive(Debug, Clone, PartialEq, Args)]
pub struct ModeArgs {
    /// Timing mode: lockstep (the simulator waits for every torque) or realtime (paced by the
    /// wall clock); see docs/timing.md.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
}

impl ModeArgs {
    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The flag as command-line arguments.
    pub fn to_args(&self) -> Vec<String> {
        vec!["--mode".into(), self.mode.as_str().into()]
    }
}

/// A process's parsed flags written back as command-line arguments, so the launcher starts
/// each child from its typed `Args` and never assembles flag strings by hand. The flag names
/// live beside the fields they belong to; each crate's round-trip test
/// (`Args::try_parse_from(args.to_args()) == args`) keeps the two in step.
pub trait ToArgs {
    /// The arguments, without the program name.
    fn to_args(&self) -> Vec<String>;
}

/// Appends `--name value`.
pub fn push_flag(out: &mut Vec<String>, name: &str, value: impl ToString) {
    out.push(format!("--{name}"));
    out.push(value.to_string());
}

/// Appends `--name value` when there is a value.
pub fn push_opt(out: &mut Vec<String>, name: &str, value: Option<impl ToString>) {
    if let Some(v) = value {
        push_flag(out, name, v);
    }
}

/// Appends `--name` when `on`.
pub fn push_switch(out: &mut Vec<String>, name: &str, on: bool) {
    if on {
        out.push(format!("--{name}"));
    }
}

/// Why a scenario file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioLoadError {
    /// The file could not be read.
    #[error("reading {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error (in the message, not a separate cause: `{:#}` would print it twice).
        reason: std::io::Error,
    },
    /// The file was refused by validation (the error names the field and the reason).
    #[error("invalid scenario {path}: {reason}")]
    Invalid {
        /// The file.
        path: String,
        /// The validation error (in the message, not a separate cause).
        reason: formation_core::scenario::ConfigError,
    },
}

/// Reads and validates the scenario file every fleet process takes with `--scenario` (a
/// continuous-time controller is refused: the fleet's agents are sampled-data controllers).
pub fn load_scenario(path: &std::path::Path) -> Result<formation_core::scenario::Scenario, ScenarioLoadError> {
    let s = read_scenario(path)?;
    s.require_sampled("the fleet")
        .map_err(|reason| ScenarioLoadError::Invalid { path: path.display().to_string(), reason })?;
    Ok(s)
}

/// Reads and validates a scenario file, for in-process runs (any controller).
pub fn read_scenario(path: &std::path::Path) -> Result<formation_core::scenario::Scenario, ScenarioLoadError> {
    let shown = path.display().to_string();
    let text =
        std::fs::read_to_string(path).map_err(|reason| ScenarioLoadError::Read { path: shown.clone(), reason })?;
    formation_core::scenario::Scenario::from_toml(&text)
        .map_err(|reason| ScenarioLoadError::Invalid { path: shown, reason })
}

/// Command-line value parser: a positive, finite number (durations, rates, horizons). Refuses
/// `nan`, `inf`, 0 and negatives with the value in the message, before anything starts.
pub fn positive(s: &str) -> Result<f64, String> {
    let x = number(s)?;
    if x > 0.0 { Ok(x) } else { Err(format!("{s} must be positive")) }
}

/// Command-line value parser: a finite number ≥ 0 (sim times, grace periods, fractions).
pub fn non_negative(s: &str) -> Result<f64, String> {
    let x = number(s)?;
    if x >= 0.0 { Ok(x) } else { Err(format!("{s} must not be negative")) }
}

fn number(s: &str) -> Result<f64, String> {
    let x: f64 = s.trim().parse().map_err(|_| format!("{s:?} is not a number"))?;
    if x.is_finite() { Ok(x) } else { Err(format!("{s} is not a finite number")) }
}

#[cfg(test)]
mod value_tests {
    use super::*;

    #[test]
    fn loopback_endpoints_are_told_from_the_others() {
        for ep in ["tcp/127.0.0.1:7447", "tls/localhost:1", "tcp/[::1]:7447", "tls/127.0.0.2:9#iface=lo"] {
            assert!(is_loopback_endpoint(ep), "{ep}");
        }
        for ep in ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "tls/10.0.0.1:7447", "tcp/robot.example:7447"] {
            assert!(!is_loopback_endpoint(ep), "{ep}");
        }
    }

    #[test]
    fn run_ids_are_checked_and_fresh_ones_differ() {
        assert_eq!(run_id("a1.b_c-D"), Ok("a1.b_c-D".into()));
        for bad in ["", "a b", "x/y", "é", &"x".repeat(65)] {
            assert!(run_id(bad).is_err(), "{bad}");
        }
        let (a, b) = (new_run_id(), new_run_id());
        assert_ne!(a, b);
        assert!(run_id(&a).is_ok() && a.len() == 16, "{a}");
    }

    #[test]
    fn number_flags_refuse_non_finite_and_out_of_range_values() {
        assert_eq!(positive("2.5"), Ok(2.5));
        for bad in ["0", "-1", "nan", "inf", "-inf", "x", ""] {
            assert!(positive(bad).is_err(), "{bad}");
        }
        assert_eq!(non_negative("0"), Ok(0.0));
        for bad in ["-0.1", "NaN", "infinity"] {
            assert!(non_negative(bad).is_err(), "{bad}");
        }
    }
}
