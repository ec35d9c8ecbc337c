//! Command-line flags of `fleet`.

use clap::{Args, Parser, Subcommand};
use formation_bus::Mode;
use std::path::PathBuf;

mod chaos;
mod lab;
mod recording;
mod router;
mod sweep;
mod up;
mod view;
pub use chaos::*;
pub use lab::*;
pub use recording::*;
pub use router::*;
pub use sweep::*;
pub use up::*;
pub use view::*;

/// Formation fleet: finite-time formation control of 2-link Lagrange arms on signed digraphs.
///
/// Scenarios are TOML files (see docs/scenarios.md; the paper's are in
/// scenarios/paper/). Robots are numbered from 1.
#[derive(Debug, Parser)]
#[command(name = "fleet", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one scenario in process and write trajectory.csv, metrics.json, figures and report.md.
    Sim(SimArgs),
    /// Run every paper scenario and write one report with all figures and Tables 2 and 3.
    Reproduce(ReproduceArgs),
    /// Write a large generated scenario (ring-plus-chords graph, circle formation) as TOML.
    Generate(GenerateArgs),
    /// Validate scenario files and print what they resolve to, without running them.
    Check(CheckArgs),
    /// Measure simulator performance and print the figures (see BENCHMARKS.md).
    Bench(BenchArgs),
    /// Run a grid over any scenario parameters in process (every core, resumable): per point
    /// the outcome, formation error, settling, peak torque and saturation; CSV, JSON, a report
    /// and a heat map.
    Sweep(SweepArgs),
    /// Start the whole fleet as processes (router, relay, tender-service, agents, simulator).
    Up(Box<UpArgs>),
    /// Run a Zenoh router (the fleet's own; `fleet up` starts one).
    Router(RouterArgs),
    /// Make a certificate authority and a certificate per identity (router, simulator, chaos,
    /// tender, operator, observer, agent-1..N) for mutual TLS (docs/security.md).
    Certs(CertsArgs),
    /// Print the router's access control for a scenario (JSON; what `fleet up --secure` writes
    /// to OUT/access_control.json5), to run a secure fleet by hand.
    Acl(AclArgs),
    /// Query a key expression and pretty-print every reply (like z_get).
    Get(GetArgs),
    /// Subscribe to a key expression and print a line per sample (like z_sub), or rates and
    /// bandwidths per key (--stats).
    Sub(SubArgs),
    /// Record a running fleet's samples and liveliness to an MCAP file (Foxglove, the `mcap`
    /// libraries), until the run ends, --duration or Ctrl-C.
    Record(RecordArgs),
    /// Publish a recording on Zenoh again with its timing, for `fleet sub`, Python clients or
    /// a live view (never onto a prefix where a fleet runs).
    Replay(ReplayArgs),
    /// Rebuild a lockstep run's outputs (trajectory.csv, metrics.json, figures, report.md)
    /// from its recording alone: the plant re-run from the recorded torques, every recorded
    /// state checked against it.
    Report(ReportArgs),
    /// Serve a live view of a running fleet (or of a recording, --play) to a browser: the arms,
    /// their trajectories, the formation error, the signed graph, who tracks J(t), the chaos
    /// proxy's drops.
    View(ViewArgs),
    /// List the keys in use under the prefix, with who publishes, subscribes, answers queries
    /// and holds liveliness tokens there (from the router's admin space).
    Keys(KeysArgs),
    /// Print shell completions for fleet (bash, zsh, fish, elvish, powershell).
    Completions(CompletionsArgs),
    /// Print every command's --help as one Markdown page (docs/cli.md is this output:
    /// `fleet cli-reference > docs/cli.md`).
    CliReference,
    /// Talk to the tender-service.
    Tender(TenderArgs),
    /// The chaos proxy: apply or clear a fault plan at runtime, read its state, check its
    /// accuracy, sweep delay x loss for the robustness margins.
    Chaos(ChaosArgs),
    /// Measure the networked fleet: lockstep ticks per second, real-time latency, and the
    /// router's own round trip (see BENCHMARKS.md).
    NetBench(NetBenchArgs),
    /// Measure this machine's own pauses and what they leave for a real-time loop: spinning
    /// threads record when they did not run, and a paced 1 kHz loop with no network counts its
    /// deadline misses, the floor of any real-time fleet run here (BENCHMARKS.md).
    Hiccup(HiccupArgs),
    /// Lab hosts on this machine: network namespaces with their own addresses on one bridge,
    /// for running a fleet across real network stacks (`fleet up --lab-hosts N`).
    Lab(LabArgs),
}

/// Connection flags of the inspection tools. `fleet up` prints the line that sets the
/// environment for them (`export FLEET_CONNECT=... FLEET_PREFIX=... FLEET_RUN_ID=...`) and
/// writes the endpoint to OUT/endpoint.
#[derive(Debug, Clone, Args)]
pub struct ToolBus {
    /// Router endpoint (repeatable, or comma-separated in FLEET_CONNECT; default
    /// tcp/127.0.0.1:7447 unless --zenoh-config names one).
    #[arg(long, value_name = "ENDPOINT", env = formation_bus::ENV_CONNECT, value_delimiter = ',')]
    pub connect: Vec<String>,
    /// Key prefix of the fleet.
    #[arg(long, env = formation_bus::ENV_PREFIX, default_value = formation_core::messages::keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// The run's id (OUT/run_id of `fleet up`). With it, `fleet sub` shows only that run's
    /// samples; without it, every sample.
    #[arg(long = "run-id", env = formation_bus::ENV_RUN_ID, value_name = "ID", value_parser = formation_bus::run_id)]
    pub run_id: Option<String>,
    /// A Zenoh configuration file (JSON5); --connect still wins.
    #[arg(long = "zenoh-config", value_name = "FILE", env = formation_bus::ENV_ZENOH_CONFIG)]
    pub zenoh_config: Option<PathBuf>,
    /// Mutual TLS with a `fleet certs` directory (a secure fleet: `quic/` endpoints).
    #[arg(long, value_name = "DIR", env = formation_bus::ENV_CERTS, requires = "identity")]
    pub certs: Option<PathBuf>,
    /// The identity to prove with --certs: `observer` reads, `operator` also commands.
    #[arg(long, value_name = "NAME", env = formation_bus::ENV_IDENTITY, requires = "certs", value_parser = formation_bus::identity)]
    pub identity: Option<String>,
}

impl ToolBus {
    /// The router a tool connects to when nothing else says.
    pub const DEFAULT_CONNECT: &str = "tcp/127.0.0.1:7447";

    /// The endpoints: --connect / FLEET_CONNECT, else the config file's, else the default.
    fn endpoints(&self) -> Vec<String> {
        match (self.connect.is_empty(), &self.zenoh_config) {
            (false, _) => self.connect.clone(),
            (true, Some(_)) => Vec::new(),
            (true, None) => vec![Self::DEFAULT_CONNECT.to_string()],
        }
    }

    /// The session flags of a tool.
    pub fn bus_args(&self) -> formation_bus::BusArgs {
        formation_bus::BusArgs {
            connect: self.endpoints(),
            prefix: self.prefix.clone(),
            run_id: self.run_id.clone(),
            zenoh_config: self.zenoh_config.clone(),
            certs: self.certs.clone(),
            identity: self.identity.clone(),
            ..Default::default()
        }
    }

    /// Where the tool looked, for error messages.
    pub fn describe(&self) -> String {
        let at = match (&self.zenoh_config, self.connect.is_empty()) {
            (Some(f), true) => format!("the endpoints of {}", f.display()),
            _ => self.endpoints().join(","),
        };
        format!("{at} with prefix `{}`", self.prefix)
    }
}

/// A state query: `fleet tender state`, `fleet chaos state`.
#[derive(Debug, Clone, Args)]
pub struct StateArgs {
    /// One JSON object on one line instead of pretty JSON.
    #[arg(long)]
    pub json: bool,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// Changes to a scenario for one run, shared by `fleet up` and `fleet sim` (applied to the
/// file before validation, so an override is validated like the field it replaces).
#[derive(Debug, Clone, Default, Args)]
pub struct RunOverrides {
    /// Override the scenario's horizon (s).
    #[arg(long, value_parser = formation_bus::positive)]
    pub horizon: Option<f64>,
    /// Override the trajectory.csv row period (s).
    #[arg(long, value_parser = formation_bus::positive)]
    pub record_every: Option<f64>,
    /// Replace the scenario's `[chaos]` with this fault plan (`seed`, `[[fault]]`, `[[switch]]`:
    /// the format of `fleet chaos apply`; and `[[process]]`, planned crashes, restarts and
    /// pauses of the fleet's own processes, which `fleet up` carries out). In process the run
    /// then goes through the relay's fault engine with the lockstep fleet's information
    /// pattern, and models the planned agent crashes as the fleet lives them.
    #[arg(long)]
    pub chaos: Option<PathBuf>,
    /// Override the seed of the fault plan (replay a chaos run with it).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override `faults.on_controller_loss`: what the plant applies to a robot whose agent
    /// is gone (fleet runs; an in-process run has no processes to lose).
    #[arg(long, value_enum)]
    pub on_controller_loss: Option<ControllerLossArg>,
    /// Override `faults.checkpoint_every`: every agent puts its controller state on
    /// `{p}/agent/{i}/checkpoint` after every this many ticks (0: never, so a restart is
    /// cold). The in-process twin of a planned crash resumes from the same checkpoint.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
}

/// `--on-controller-loss`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerLossArg {
    /// Brake the robot (τ = -D q̇, `plant.brake_damping`): the default.
    Brake,
    /// Keep applying the robot's last torque.
    Hold,
    /// Apply zero torque.
    Zero,
}

/// `fleet get`.
#[derive(Debug, Args)]
pub struct GetArgs {
    /// Key expression, e.g. fleet/agent/*/state.
    pub key_expr: String,
    /// JSON payload to send with the query.
    #[arg(long)]
    pub payload: Option<String>,
    /// Query timeout (s).
    #[arg(long, default_value_t = 5.0, value_parser = formation_bus::positive)]
    pub timeout: f64,
    /// JSON Lines: one object per reply, `{"key", "ok", "encoding", "value"}` (binary messages
    /// decoded into objects, docs/inspect.md).
    #[arg(long)]
    pub json: bool,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet sub`.
#[derive(Debug, Args)]
pub struct SubArgs {
    /// Key expression, e.g. fleet/agent/3/*.
    pub key_expr: String,
    /// Stop after this many samples.
    #[arg(long)]
    pub count: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long, value_parser = formation_bus::positive)]
    pub duration: Option<f64>,
    /// JSON Lines: one object per sample, `{"key", "kind", "encoding", "bytes", "value"}`.
    #[arg(long)]
    pub json: bool,
    /// Instead of the samples, print every second each key's rate (messages/s) and bandwidth
    /// (bytes/s), like `ros2 topic hz` and `bw`, and a total at the end.
    #[arg(long)]
    pub stats: bool,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet keys`.
#[derive(Debug, Args)]
pub struct KeysArgs {
    /// How long to wait for the router's admin space and the liveliness tokens (s).
    #[arg(long, default_value_t = 3.0, value_parser = formation_bus::positive)]
    pub timeout: f64,
    /// JSON Lines: one object per key, `{"key", "publishers", "subscribers", "queryables", "tokens"}`.
    #[arg(long)]
    pub json: bool,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet completions`.
#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell, e.g. `fleet completions bash > /etc/bash_completion.d/fleet`, or
    /// `source <(fleet completions bash)`.
    pub shell: clap_complete::Shell,
}

/// `fleet tender`.
#[derive(Debug, Args)]
pub struct TenderArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: TenderAction,
}

/// `fleet tender ...`.
#[derive(Debug, Subcommand)]
pub enum TenderAction {
    /// Award tracking to robots from a sim time (refused with a reason when invalid).
    Award(AwardArgs),
    /// Print the tender-service's state (schedule, B and J now).
    State(StateArgs),
}

/// `fleet tender award`.
#[derive(Debug, Args)]
pub struct AwardArgs {
    /// Robots that track, e.g. 2,3.
    #[arg(long, value_delimiter = ',', required = true)]
    pub robots: Vec<usize>,
    /// Sim time from which they track (s).
    #[arg(long = "from", value_parser = formation_bus::non_negative)]
    pub from_s: f64,
    /// Sim time until which they track (s); default: the horizon.
    #[arg(long = "until", value_parser = formation_bus::non_negative)]
    pub until_s: Option<f64>,
    /// Tender value b (default 1).
    #[arg(long, value_parser = formation_bus::non_negative)]
    pub b: Option<f64>,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet net-bench`.
#[derive(Debug, Args)]
pub struct NetBenchArgs {
    /// Scenario for the fleet runs.
    #[arg(long, default_value = "scenarios/paper/h4-g2-b2.toml")]
    pub scenario: PathBuf,
    /// Horizon of the lockstep and real-time runs (s).
    #[arg(long, default_value_t = 50.0, value_parser = formation_bus::positive)]
    pub horizon: f64,
    /// Round trips of the ping-pong.
    #[arg(long, default_value_t = 20000)]
    pub pings: usize,
    /// Output directory for the fleet runs.
    #[arg(long, default_value = "out/net-bench")]
    pub out: PathBuf,
    /// Zenoh's thread pools in the fleet's agents, simulator and tender-service (as `fleet up`).
    #[arg(long, default_value = "compact", value_parser = ["compact", "zenoh"])]
    pub zenoh_runtime: String,
    /// Seconds of each `fleet hiccup` phase run before each real-time run, its paced loop at
    /// that run's control period (the machine's own floor, measured beside it); 0 skips it.
    #[arg(long, default_value_t = 10.0, value_parser = formation_bus::non_negative)]
    pub hiccup_s: f64,
    /// Control rates of the real-time runs (Hz, comma-separated): the scenario's dt and
    /// control period are set to 1/rate (its gains unchanged).
    #[arg(long, value_delimiter = ',', default_value = "1000", value_parser = formation_bus::positive)]
    pub rates_hz: Vec<f64>,
    /// Robots per agent process of the runs (comma-separated; as `fleet up
    /// --agents-per-process`): each real-time rate runs once per value, the lockstep run with
    /// the first.
    #[arg(long, value_delimiter = ',', default_value = "1", value_parser = clap::value_parser!(u32).range(1..))]
    pub agents_per_process: Vec<u32>,
    /// The hosts' runs keep every message on its robot's key (`fleet up --per-robot-wire`),
    /// to compare with the batched wire.
    #[arg(long)]
    pub per_robot_wire: bool,
    /// Every run with the chaos proxy as the Zenoh router (`fleet up --proxy-hosts-router`):
    /// a tick's messages cross one process fewer. The ping-pong stays through `fleet router`.
    #[arg(long, conflicts_with = "sim_hosts_router")]
    pub proxy_hosts_router: bool,
    /// Every run with the simulator as the Zenoh router (`fleet up --sim-hosts-router`): the
    /// samples and torques cross no other process. The ping-pong stays through `fleet router`.
    #[arg(long)]
    pub sim_hosts_router: bool,
    /// Where the Zenoh router of the real-time runs lives (comma-separated; each rate and K
    /// runs once per value, in this order, so neighbours in the table were measured one after
    /// the other): `router` (a separate `fleet router`), `sim-router` (`--sim-hosts-router`),
    /// `proxy-router` (`--proxy-hosts-router`). Default: what --sim-hosts-router or
    /// --proxy-hosts-router says, else `router`.
    #[arg(long, value_delimiter = ',', value_enum)]
    pub topologies: Vec<Topology>,
    /// Plain and/or secure runs (comma-separated: `plain`, `secure` = `fleet up --secure`,
    /// mutual TLS over QUIC and the access control); each rate, K and topology runs once per
    /// value, one after the other. To see where a secure run's time goes, two steps between:
    /// `quic` (QUIC without TLS: Zenoh's reliable UDP link) and `tls` (mutual TLS over QUIC
    /// without the access control).
    #[arg(long, value_delimiter = ',', value_enum, default_value = "plain")]
    pub security: Vec<Security>,
    /// Times the whole real-time plan is run (pass 1 of every row, then pass 2, ...): the
    /// alternating pairs a ratio to a neighbour needs.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=20))]
    pub passes: u32,
    /// Horizon of the real-time runs (s); default --horizon.
    #[arg(long, value_parser = formation_bus::positive)]
    pub realtime_horizon: Option<f64>,
    /// Every fleet run over N lab hosts (`fleet up --lab-hosts N`: namespaces with their own
    /// network stacks; needs root); the ping-pong stays on loopback.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=250))]
    pub lab_hosts: Option<u16>,
    /// The lab runs' routers (as `fleet up --lab-routers`).
    #[arg(long, value_enum, default_value_t = LabRouters::Central, requires = "lab_hosts")]
    pub lab_routers: LabRouters,
}

/// `fleet hiccup`.
#[derive(Debug, Args)]
pub struct HiccupArgs {
    /// Seconds of each phase (spin, paced, then chain).
    #[arg(long, default_value_t = 10.0, value_parser = formation_bus::positive)]
    pub seconds: f64,
    /// Spinning threads (default: one per CPU).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Shortest gap between two clock readings that counts as a pause (µs).
    #[arg(long, default_value_t = 50)]
    pub gap_us: u64,
    /// Period of the paced loop (µs; 1000 = the paper's 1 kHz).
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// Work per tick of the paced loop (µs, spinning).
    #[arg(long, default_value_t = 100)]
    pub work_us: u64,
    /// Threads of the chain phase: the paced loop's tick handed from thread to thread and back
    /// before its deadline (the same total work, split evenly), as a fleet tick goes simulator
    /// -> controller -> simulator; 0 skips the phase.
    #[arg(long, default_value_t = 2)]
    pub chain_threads: usize,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `fleet sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Scenario file (TOML); default: the paper's H4 / G2 / tender B2 experiment (the one
    /// `fleet up` runs).
    pub scenario: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long, default_value = "out/sim")]
    pub out: PathBuf,
    /// Override the controller: sampled (once per control period, torque held: a robot's
    /// controller) or continuous (the paper's law inside the integrator, θ̂ and s̄ states of the
    /// ODE, Dormand-Prince at the file's rtol/atol; in process only).
    #[arg(long, value_parser = ["sampled", "continuous"])]
    pub controller: Option<String>,
    /// Override the integrator: rk4 (fixed step) or dopri5 (adaptive, accurate mode).
    #[arg(long, value_parser = ["rk4", "dopri5"])]
    pub integrator: Option<String>,
    /// Override dopri5's relative tolerance (`simulation.rtol`).
    #[arg(long, value_parser = formation_bus::positive)]
    pub rtol: Option<f64>,
    /// Override dopri5's absolute tolerance (`simulation.atol`).
    #[arg(long, value_parser = formation_bus::positive)]
    pub atol: Option<f64>,
    /// Override the information pattern: same-tick or previous-tick (the lockstep fleet's).
    #[arg(long, value_parser = ["same-tick", "previous-tick"])]
    pub neighbour_data: Option<String>,
    /// Changes to the scenario for this run.
    #[command(flatten)]
    pub overrides: RunOverrides,
    /// Skip the PNG/SVG figures (metrics.json, trajectory.csv and report.md are still written).
    #[arg(long)]
    pub no_figures: bool,
    /// Also run the accurate mode (dopri5, rtol 1e-10) and report the largest state difference.
    #[arg(long)]
    pub compare_accurate: bool,
    /// Threads of the sampled run (0: every core for fleets of 128 robots or more, else one).
    /// Any count gives the same run bit for bit; runs with `[chaos]` faults and the
    /// continuous controller use one. The extra threads stay busy (standing by between a
    /// tick's phases) until the run ends.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// `fleet reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Output directory: one sub-directory per scenario plus report.md.
    #[arg(long, default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Directory holding the paper scenarios (`<name>.toml` each); default: the copies built
    /// into this binary (so it runs from any directory).
    #[arg(long)]
    pub scenarios: Option<PathBuf>,
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
    /// Which controllers to run: both (sampled and continuous side by side, plus the accurate
    /// sampled mode and the sampling study: minutes), sampled (the paper's figures, seconds) or
    /// continuous.
    #[arg(long, default_value = "both", value_parser = ["both", "sampled", "continuous"])]
    pub controller: String,
    /// dopri5 relative tolerance of the continuous runs.
    #[arg(long, default_value_t = 1e-8, value_parser = formation_bus::positive)]
    pub continuous_rtol: f64,
    /// dopri5 absolute tolerance of the continuous runs.
    #[arg(long, default_value_t = 1e-10, value_parser = formation_bus::positive)]
    pub continuous_atol: f64,
    /// Skip the sampling study (control periods 1, 0.5, 0.1 ms against the continuous law).
    #[arg(long)]
    pub no_study: bool,
    /// Window of the sampling study, from t = 0 (s).
    #[arg(long, default_value_t = 5.0, value_parser = formation_bus::positive)]
    pub study_window: f64,
    /// Rewrite the agreement table of this Markdown file (docs/results.md) (between `<!-- agreement:begin -->` and
    /// `<!-- agreement:end -->`) from this run; needs --controller both.
    #[arg(long)]
    pub readme: Option<PathBuf>,
    /// Runs at a time (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
}

/// `fleet generate`.
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Number of robots.
    #[arg(long)]
    pub robots: usize,
    /// Horizon (s).
    #[arg(long, default_value_t = 10.0, value_parser = formation_bus::positive)]
    pub horizon: f64,
    /// Output file; standard output if absent.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `fleet check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Scenario files.
    #[arg(required = true)]
    pub scenarios: Vec<PathBuf>,
}

/// `fleet bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Paper scenario timed for the 8-robot figure.
    #[arg(long, default_value = "scenarios/paper/h4-g2-b2.toml")]
    pub scenario: PathBuf,
    /// Generated fleet sizes for the sim-seconds-per-wall-second figure.
    #[arg(long, value_delimiter = ',', default_value = "8,64,512,1024,4096,16384")]
    pub robots: Vec<usize>,
    /// Simulated seconds per generated fleet.
    #[arg(long, default_value_t = 2.0, value_parser = formation_bus::positive)]
    pub sim_seconds: f64,
    /// Repetitions of the paper scenario (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Thread counts each generated fleet is timed with (its figures side by side, and whether
    /// the runs are identical).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Messages pushed through the flight recorder's writer (decode, JSON, zstd, file) as fast
    /// as it takes them, for its throughput (0: skip).
    #[arg(long, default_value_t = 400_000)]
    pub recorder_messages: u64,
}
