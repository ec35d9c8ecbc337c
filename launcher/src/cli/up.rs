//! Flags of `fleet up` (and the topology and security choices `fleet net-bench` shares).

use super::*;

/// `fleet up`.
#[derive(Debug, Args)]
pub struct UpArgs {
    /// Scenario file; default: the paper's H4 / G2 / tender B2 experiment.
    pub scenario: Option<PathBuf>,
    /// Timing mode: lockstep (the simulator waits for every torque) or realtime (paced).
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// Real-time rate (realtime mode): 1.0 = wall clock, 5.0 = five times faster.
    #[arg(long, default_value_t = 1.0, value_parser = formation_bus::positive)]
    pub rate: f64,
    /// Output directory (outputs of the run, the resolved scenario, logs).
    #[arg(long, default_value = "out/fleet")]
    pub out: PathBuf,
    /// Endpoint for our own router to listen on (default: tcp/127.0.0.1 on a free port).
    #[arg(long, conflicts_with = "connect")]
    pub listen: Option<String>,
    /// Use an existing router (e.g. zenohd) at this endpoint instead of starting one
    /// (several, comma-separated: every process gets all of them and fails over).
    #[arg(long)]
    pub connect: Option<String>,
    /// Routers to start: 1, or 2 linked ones on two loopback ports for failover. With 2,
    /// every process gets both endpoints and, when its router dies, carries on through the
    /// other within milliseconds (liveliness is given a grace to come back, 2 s in lockstep,
    /// 200 ms in real time; lockstep re-requests what was lost in flight); a dead router restarts on its
    /// port. The children are `router-1` and `router-2` (`fleet chaos kill router/2`).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    pub routers: u8,
    /// Mutual TLS on every link and the router's access control (default deny, each process
    /// only its job; docs/security.md): certificates from --certs, or made into OUT/certs.
    #[arg(long)]
    pub secure: bool,
    /// The `fleet certs` directory for --secure (default: new certificates in OUT/certs).
    #[arg(long, value_name = "DIR", requires = "secure")]
    pub certs: Option<PathBuf>,
    /// Listen on a non-loopback address without --secure (refused otherwise: anybody who
    /// reaches the port could command every robot).
    #[arg(long, conflicts_with = "secure")]
    pub insecure: bool,
    /// `fleet net-bench --security tls` only (no flag): --secure's mutual TLS without the
    /// router's access control, to measure what each costs apart. Never set from a command
    /// line.
    #[arg(skip)]
    pub without_access_control: bool,
    /// Key prefix, so several fleets can share one router.
    #[arg(long, default_value = formation_core::messages::keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// The run id every process of this run puts on its samples and requires of the samples
    /// it takes (default: a fresh one; written to OUT/run_id). Give it to a process started
    /// by hand to join this run (`--run-id` or FLEET_RUN_ID).
    #[arg(long, value_name = "ID", value_parser = formation_bus::run_id)]
    pub run_id: Option<String>,
    /// Run the fleet over N lab hosts made for this run and removed at its end (`fleet lab`;
    /// needs root and iproute2): the router, simulator, tender-service and chaos proxy on h0,
    /// the agents in blocks over h1..hN, so every agent message crosses a veth link and two
    /// network stacks. The router listens on h0's address (198.18.x.1:7447; QUIC with
    /// --secure, its certificate naming that address); the export line points there, through
    /// this machine's port to the lab.
    #[arg(long, value_name = "N", conflicts_with_all = ["connect", "listen", "lab"], value_parser = clap::value_parser!(u16).range(1..=250))]
    pub lab_hosts: Option<u16>,
    /// MTU of the links of --lab-hosts (bytes).
    #[arg(long, default_value_t = 1500, value_parser = clap::value_parser!(u32).range(576..=65535))]
    pub lab_mtu: u32,
    /// Run over an existing lab (`fleet lab up`), placed as with --lab-hosts; the lab stays.
    #[arg(long, value_name = "NAME", conflicts_with_all = ["connect", "listen"])]
    pub lab: Option<String>,
    /// Start only these robots' agents on this machine (`1-4`, `1,3,5-8`, or `none`); the
    /// others are started by `fleet up --join` on other machines, and the run waits for them
    /// (--startup-timeout-s). With --agents-per-process K, whole hosts of K (1-K, K+1-2K, ...).
    #[arg(long, value_name = "IDS|none", value_parser = parse_agent_set)]
    pub agents: Option<formation_core::Ids>,
    /// Join a run whose router and simulator are elsewhere: start and supervise only the
    /// --agents of this machine (restart policies, progress line, exit codes as a whole
    /// fleet), clients of the router at ENDPOINT, in run --run-id, with the run's scenario file
    /// (its OUT/scenario.toml) and --prefix. Waits for the run's simulator at most
    /// --startup-timeout-s; ends (exit 0) when the run has reached its horizon and the
    /// simulator is gone, exit 1 when it went away before. docs/hosts.md.
    #[arg(long, value_name = "ENDPOINT", requires_all = ["run_id", "agents"],
          conflicts_with_all = ["connect", "listen", "lab_hosts", "lab", "record", "view", "routers", "proxy_hosts_router", "sim_hosts_router"])]
    pub join: Option<String>,
    /// The routers of a lab fleet: `central`, one `fleet router` on h0 that every process is a
    /// client of; `per-host`, a `fleet router` on every host (`router-K+1` on hK), linked to
    /// h0's, and each process a client of its own host's, as robot computers each run one. A
    /// host's router that dies is restarted (`--restart-role router=never` stops the fleet
    /// instead); meanwhile its robots get `faults.on_controller_loss` and its agents rejoin
    /// when it is back.
    #[arg(long, value_enum, default_value_t = LabRouters::Central)]
    pub lab_routers: LabRouters,
    /// The Zenoh links of a lab fleet: `tcp` (reliable: a lost packet is re-sent, the
    /// messages behind it wait) or `udp` (a lost packet loses its message; Zenoh's UDP link
    /// carries messages of up to one datagram). With --secure always QUIC.
    #[arg(long, value_enum, default_value_t = LabTransport::Tcp)]
    pub lab_transport: LabTransport,
    /// Changes to the scenario for this run.
    #[command(flatten)]
    pub overrides: RunOverrides,
    /// The chaos proxy hosts the Zenoh router (`chaos --listen EP --session-mode router`)
    /// instead of a separate `fleet router` process: agent-to-agent data crosses one router
    /// instead of two (BENCHMARKS.md "chaos proxy").
    #[arg(long, conflicts_with = "connect")]
    pub proxy_hosts_router: bool,
    /// The simulator hosts the Zenoh router (`simulator --listen EP --session-mode router`)
    /// instead of a separate `fleet router` process: a tick's samples and torques, the
    /// real-time critical path, go straight between the simulator and the agents, one hop
    /// each instead of two (BENCHMARKS.md "The simulator as the router"). The simulator
    /// starts first; its end ends every session, as it ends the run anyway.
    #[arg(long, conflicts_with_all = ["connect", "proxy_hosts_router"])]
    pub sim_hosts_router: bool,
    /// Zenoh's thread pools in the agents, the simulator and the tender-service: `compact`
    /// runs Zenoh's receive, transmit and network tasks on one thread per process (fewer
    /// wake-ups: lockstep 881 -> 1218 ticks/s on 2 cores, BENCHMARKS.md); `zenoh` keeps
    /// Zenoh's default pools. The router and the chaos proxy always keep Zenoh's pools. A
    /// ZENOH_RUNTIME in the environment overrides both.
    #[arg(long, default_value = "compact", value_parser = ["compact", "zenoh"])]
    pub zenoh_runtime: String,
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
    /// Record every sample of the run (`{prefix}/**`) and the liveliness of its processes to
    /// this MCAP file, with the resolved scenario and the chaos plan as attachments (docs/recording.md;
    /// open it in Foxglove, replay it with `fleet replay`).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the live view of the run (as `fleet view` does) on this address, default
    /// 127.0.0.1:8080 when the flag has no value; the URL is printed at the start.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = DEFAULT_VIEW_LISTEN)]
    pub view: Option<std::net::SocketAddr>,
    /// How long the fleet may take to come alive (s).
    #[arg(long, default_value_t = 60.0, value_parser = formation_bus::positive)]
    pub startup_timeout_s: f64,
    /// Grace period between SIGTERM and SIGKILL when stopping children (s).
    #[arg(long, default_value_t = 3.0, value_parser = formation_bus::non_negative)]
    pub grace_s: f64,
    /// Lockstep: how long the simulator waits for the torque of a live agent (ms) before
    /// holding its previous one and counting a miss (a guard against a stuck agent: a paused
    /// one only slows the run, a dead one is not waited for).
    #[arg(long, default_value_t = simulator::LOCKSTEP_DEADLINE_MS, value_parser = formation_bus::positive)]
    pub lockstep_deadline_ms: f64,
    /// Real time: for this long at the start (plant s; 0: not at all) the plant, still paced
    /// by the wall clock, also waits for every live agent's torque before its next tick (at
    /// most 1 s a tick): the start-up transient has a run's largest torques and fresh
    /// processes their slowest ticks. Reported apart (metrics.json `fleet.settle`).
    #[arg(long, default_value_t = simulator::SETTLE_S, value_parser = formation_bus::non_negative)]
    pub settle_s: f64,
    /// When a child dies before the horizon: `never` stops the fleet naming it (its outputs up
    /// to then are kept, exit code 1); `on-failure` starts an agent that exited non-zero or was
    /// killed by a signal again, after a back-off (0.25 s, doubling, at most 4 s). A restarted
    /// agent resumes from its newest checkpoint (--recover) and rejoins the run at the tick
    /// under way; while it is down its robot gets the scenario's `faults.on_controller_loss` (its torque held, or
    /// zero) and its neighbours see it silent (lockstep does not wait for it). Every restart
    /// is logged with the exit status or signal and recorded in metrics.json
    /// (`fleet.restarts`). Only agents restart: see --restart-role.
    #[arg(long, value_enum, default_value_t = RestartPolicy::Never)]
    pub restart: RestartPolicy,
    /// Per-role restart policy, ROLE=POLICY (repeatable), overriding --restart: agent=never or
    /// agent=on-failure; simulator, chaos and tender accept only `never` (each holds state a
    /// restart would lose; the error says which); router=on-failure (the default for it) only
    /// with --routers 2, router=never stops the fleet when one of the two dies.
    #[arg(long = "restart-role", value_name = "ROLE=POLICY", value_parser = parse_role_policy)]
    pub restart_role: Vec<(String, RestartPolicy)>,
    /// Where a restarted agent's controller state comes from: `checkpoint` (the newest one the
    /// simulator holds: θ̂, s̄ and the torque, at most `faults.checkpoint_every` ticks old) or `cold`
    /// (the scenario's θ̂(0), s̄ = 0: how the adaptive law recovers from a reset).
    #[arg(long, value_name = "checkpoint|cold", default_value = "checkpoint")]
    pub recover: formation_core::faults::Recovery,
    /// More restarts than this of one child within --restart-window-s stop the fleet, naming it.
    #[arg(long, default_value_t = 5)]
    pub restart_limit: u32,
    /// The window of --restart-limit (s).
    #[arg(long, default_value_t = 60.0, value_parser = formation_bus::positive)]
    pub restart_window_s: f64,
    /// Robots per agent process. 1: a process per robot (each its own certificate under
    /// --secure, killed, paused and restarted alone). K > 1: agent hosts of K robots each
    /// (`agent --id 1-K`), one Zenoh session and one thread for all of them, every robot still
    /// on its own keys, state queryable and liveliness token; fewer processes and wake-ups
    /// (BENCHMARKS.md "Agent hosts"). A host's crash, pause or restart is all of its robots'.
    /// Hosts of more than 64 robots keep Zenoh's thread pools whatever --zenoh-runtime says
    /// (one thread wedged a host of 256). Under --secure each host proves one identity,
    /// `agent-host-<first>-<last>`, whose access control allows exactly its robots' keys.
    /// Default: 1, or in real time with no topology flag (--agents-per-process,
    /// --sim-hosts-router, --proxy-hosts-router, --routers, --connect, --join, --agents,
    /// --lab-hosts, --lab, --per-robot-wire) the fastest topology measured: hosts of 8 with the simulator
    /// as the router (docs/timing.md, BENCHMARKS.md "Real time by default").
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub agents_per_process: Option<u32>,
    /// With --agents-per-process K > 1, keep every hot-path message on its robot's own key
    /// instead of batching a host's (docs/hosts.md "Batched ticks"): by default the
    /// simulator sends a host's sensor samples of a tick in one message, the host its torques
    /// of an event in one, the relay a host's bundles of a routing step in one.
    #[arg(long)]
    pub per_robot_wire: bool,
    /// Directory holding the agent, simulator, tender-service and chaos binaries (default:
    /// next to this `fleet` binary).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// No progress bar (for logs and CI).
    #[arg(long)]
    pub quiet: bool,
    /// Print one JSON line at the end (outcome, exit code, out dir, endpoint, run id, final
    /// formation error, wall time) and nothing else on stdout; implies --quiet.
    #[arg(long)]
    pub json: bool,
}

/// `--agents`: robots, or `none`.
fn parse_agent_set(s: &str) -> Result<formation_core::Ids, String> {
    match s.trim() {
        "none" => Ok(formation_core::Ids(Vec::new())),
        other => other.parse(),
    }
}

/// `fleet up --lab-transport`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LabTransport {
    /// TCP links.
    Tcp,
    /// UDP links.
    Udp,
}

impl UpArgs {
    /// Robots per agent process (see [`Self::agents_per_process`]; 1 until resolved).
    pub fn per(&self) -> usize {
        self.agents_per_process.unwrap_or(1) as usize
    }

    /// Whether a flag of this command line chooses where the router lives or how the agents
    /// are grouped (the real-time default applies only without one).
    pub fn topology_given(&self) -> bool {
        self.agents_per_process.is_some()
            || self.sim_hosts_router
            || self.proxy_hosts_router
            || self.routers != 1
            || self.connect.is_some()
            || self.join.is_some()
            || self.agents.is_some()
            || self.lab_hosts.is_some()
            || self.lab.is_some()
            || self.per_robot_wire
    }
}

/// Robots per agent host of the real-time default topology (docs/timing.md).
pub const REALTIME_AGENTS_PER_PROCESS: u32 = 8;

/// `fleet net-bench --topologies`: where the Zenoh router lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Topology {
    /// A separate `fleet router` process.
    Router,
    /// The simulator hosts the router (`fleet up --sim-hosts-router`).
    SimRouter,
    /// The chaos proxy hosts the router (`fleet up --proxy-hosts-router`).
    ProxyRouter,
}

impl Topology {
    /// The name in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Router => "router",
            Self::SimRouter => "sim-router",
            Self::ProxyRouter => "proxy-router",
        }
    }
}

/// `fleet net-bench --security`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Security {
    /// Plain TCP on loopback.
    Plain,
    /// Profile: Zenoh's reliable UDP link, which is QUIC without TLS (`udp/...?rel=1`): what
    /// QUIC itself costs, apart from the encryption and the access control.
    Quic,
    /// Profile: `--secure`'s mutual TLS over QUIC without the router's access control.
    Tls,
    /// `fleet up --secure`: mutual TLS over QUIC and the access control.
    Secure,
}

impl Security {
    /// The name in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Plain => "plain",
            Self::Quic => "QUIC, no TLS",
            Self::Tls => "QUIC+TLS, no ACL",
            Self::Secure => "QUIC+TLS+ACL",
        }
    }
}

/// `fleet up --lab-routers`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LabRouters {
    /// One router on h0.
    Central,
    /// A router on every lab host, linked to h0's.
    PerHost,
}

/// What to do when a child dies before the horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Stop the fleet, naming the child (the outputs up to then are kept).
    Never,
    /// Start it again after a back-off, when it exited non-zero or was killed by a signal.
    OnFailure,
}

impl RestartPolicy {
    pub(crate) fn as_str(self) -> &'static str {
        match self {
            Self::Never => "never",
            Self::OnFailure => "on-failure",
        }
    }
}

/// The roles `fleet up` starts, by child-name prefix.
pub(crate) const ROLES: [&str; 5] = ["agent", "simulator", "chaos", "tender", "router"];

/// Why a role cannot restart (None: it can).
pub(crate) fn cannot_restart(role: &str) -> Option<&'static str> {
    match role {
        "agent" => None,
        "router" => {
            Some("the router is the fleet's only one: its clients' sessions end with it (--routers 2 starts two)")
        }
        // simulator, chaos, tender: what a restart would lose (the reason a planned crash of
        // them is refused with too).
        r => formation_core::faults::Process::parse(r).and_then(formation_core::faults::Process::restart_loses),
    }
}

/// Why `role` cannot restart in a fleet of `routers` routers (None: it can).
pub(crate) fn cannot_restart_with(role: &str, routers: usize) -> Option<&'static str> {
    if role == "router" && routers >= 2 { None } else { cannot_restart(role) }
}

/// `--restart-role ROLE=POLICY`.
pub fn parse_role_policy(s: &str) -> std::result::Result<(String, RestartPolicy), String> {
    let (role, policy) =
        s.split_once('=').ok_or_else(|| format!("`{s}`: expected ROLE=POLICY, e.g. agent=on-failure"))?;
    let role = role.trim();
    if !ROLES.contains(&role) {
        return Err(format!("`{role}`: unknown role (one of {})", ROLES.join(", ")));
    }
    let policy = match policy.trim() {
        "never" => RestartPolicy::Never,
        "on-failure" => RestartPolicy::OnFailure,
        p => return Err(format!("`{p}`: unknown policy (never or on-failure)")),
    };
    // A router's restart is checked against --routers when the fleet starts (Restarts::new).
    if policy == RestartPolicy::OnFailure
        && role != "router"
        && let Some(why) = cannot_restart(role)
    {
        return Err(format!("{role}=on-failure: {why}; only agents restart"));
    }
    Ok((role.to_string(), policy))
}
