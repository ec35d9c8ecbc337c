//! Flags of `fleet router`, `fleet certs` and `fleet acl`.

use super::*;

/// `fleet router`.
#[derive(Debug, Clone, PartialEq, Args)]
pub struct RouterArgs {
    /// Endpoint to listen on (`tls/HOST:PORT` with --certs).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub listen: Vec<String>,
    /// Other routers to link with (repeatable): the routers form one Zenoh network, and a
    /// client of either reaches everything (`fleet up --routers 2`). Retried in the
    /// background until the other router is up.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh configuration file (JSON5) instead of the defaults.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Mutual TLS with the `router` certificate of this `fleet certs` directory: only
    /// processes with a certificate of its CA get a session.
    #[arg(long, value_name = "DIR")]
    pub certs: Option<PathBuf>,
    /// Enforce this access control (the `access_control` object of a Zenoh configuration, as
    /// `fleet acl` prints it and `fleet up --secure` writes to OUT/access_control.json5).
    #[arg(long, value_name = "FILE", requires = "certs")]
    pub access_control: Option<PathBuf>,
    /// Listen on a non-loopback address without TLS and access control (refused otherwise:
    /// anybody who reaches the port could command every robot).
    #[arg(long)]
    pub insecure: bool,
}

impl RouterArgs {
    /// A router listening on `endpoint`.
    pub fn on(endpoint: &str) -> Self {
        Self {
            listen: vec![endpoint.into()],
            connect: Vec::new(),
            zenoh_config: None,
            certs: None,
            access_control: None,
            insecure: false,
        }
    }

    /// `router` and its flags, for starting `fleet router` as a child.
    pub fn to_args(&self) -> Vec<String> {
        let mut a = vec!["router".to_string()];
        for l in &self.listen {
            formation_bus::push_flag(&mut a, "listen", l);
        }
        for c in &self.connect {
            formation_bus::push_flag(&mut a, "connect", c);
        }
        formation_bus::push_opt(&mut a, "zenoh-config", self.zenoh_config.as_ref().map(|p| p.display()));
        formation_bus::push_opt(&mut a, "certs", self.certs.as_ref().map(|p| p.display()));
        formation_bus::push_opt(&mut a, "access-control", self.access_control.as_ref().map(|p| p.display()));
        formation_bus::push_switch(&mut a, "insecure", self.insecure);
        a
    }
}

/// `fleet certs`.
#[derive(Debug, Clone, Args)]
pub struct CertsArgs {
    /// Directory to write ca.pem, ca.key and <identity>.pem / .key into.
    #[arg(long)]
    pub out: PathBuf,
    /// Agents to make identities for (agent-1..agent-N).
    #[arg(long, default_value_t = 8)]
    pub robots: usize,
    /// Robots per agent process, as `fleet up --agents-per-process K` starts them: K > 1 makes
    /// one identity per agent host (`agent-host-1-K`, `agent-host-K+1-2K`, ...) instead of one
    /// per robot.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=32768))]
    pub agents_per_process: u64,
    /// Host names or addresses the router is reached at from other machines (repeatable or
    /// comma-separated), besides localhost, 127.0.0.1 and ::1.
    #[arg(long, value_delimiter = ',')]
    pub hosts: Vec<String>,
    /// Validity (days).
    #[arg(long, default_value_t = 365)]
    pub days: u32,
    /// Overwrite existing certificates and keys.
    #[arg(long)]
    pub force: bool,
}

/// `fleet acl`.
#[derive(Debug, Clone, Args)]
pub struct AclArgs {
    /// Scenario file (its robot count); default: the built-in paper scenario.
    pub scenario: Option<PathBuf>,
    /// Key prefix of the fleet.
    #[arg(long, default_value = formation_core::messages::keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Print the rules as the Markdown table of docs/security.md (prefix `P`, agent `i`) instead of
    /// the JSON the router loads.
    #[arg(long)]
    pub table: bool,
    /// Robots per agent process (`fleet up --agents-per-process K`): K > 1 gives each agent
    /// host one identity (`agent-host-1-K`, ...) allowed exactly its robots' keys.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=32768))]
    pub agents_per_process: u64,
}
