//! Flags of `fleet chaos` (runtime plans, the process nemesis, the probe, the sweep).

use super::*;

/// `fleet chaos`.
#[derive(Debug, Args)]
pub struct ChaosArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: ChaosAction,
}

/// `fleet chaos ...`.
#[derive(Debug, Subcommand)]
pub enum ChaosAction {
    /// Replace the running proxy's fault plan with a plan file (`seed` and `[[fault]]`, times
    /// in sim seconds); an invalid plan is refused with the field and the reason.
    Apply(ChaosApplyArgs),
    /// Remove every fault: the proxy becomes transparent.
    Clear(ToolBus),
    /// Print the proxy's state: plan, active faults, topology, per-link counters.
    State(StateArgs),
    /// Check the proxy itself: start a router and a realtime proxy with a plan, send shared
    /// data through it and measure delay, loss and the per-message overhead against a direct
    /// path through the same router.
    Probe(ChaosProbeArgs),
    /// Robustness margins: a preset of `fleet sweep` over delay x loss on every link (the
    /// scenario's [chaos] replaced by a delay and a loss fault, previous-tick neighbour data
    /// as the lockstep fleet), with `fleet sweep`'s outputs and the largest delay / loss that
    /// converge.
    Sweep(ChaosSweepArgs),
    /// Kill one process of a running `fleet up` (SIGKILL): under `--restart on-failure` an
    /// agent comes back (from its checkpoint); a router of `--routers 2` or `--lab-routers
    /// per-host` is restarted (`router/K+1` is lab host hK's); any other process stops the
    /// fleet, naming it.
    Kill(NemesisArgs),
    /// Pause one process of a running `fleet up` (SIGSTOP), for `--for` seconds or until
    /// `fleet chaos resume`. In lockstep a pause only slows the run.
    Pause(NemesisPauseArgs),
    /// Resume a paused process (SIGCONT).
    Resume(NemesisArgs),
    /// Crash an agent of a running `fleet up` (SIGKILL): it stays down, whatever --restart
    /// says, until `fleet chaos start` (its robot gets `faults.on_controller_loss` meanwhile).
    Crash(NemesisArgs),
    /// Start an agent that `fleet chaos crash` took down; it rejoins the run under way.
    Start(NemesisStartArgs),
}

/// `fleet chaos start agent/<i> [--recover checkpoint|cold]`.
#[derive(Debug, Args)]
pub struct NemesisStartArgs {
    /// `agent/<i>`.
    pub process: String,
    /// Where its controller state comes from: `checkpoint` (the newest the simulator holds)
    /// or `cold` (θ̂(0), s̄ = 0); default: `fleet up --recover`.
    #[arg(long, value_name = "checkpoint|cold")]
    pub recover: Option<formation_core::faults::Recovery>,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet chaos kill|resume PROCESS`.
#[derive(Debug, Args)]
pub struct NemesisArgs {
    /// `agent/<i>`, `simulator`, `chaos`, `tender`, `router` or `router/<n>` (`--routers 2`).
    pub process: String,
    /// Connection (as the operator: the launcher serves `{p}/launcher/nemesis`).
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet chaos pause PROCESS [--for S]`.
#[derive(Debug, Args)]
pub struct NemesisPauseArgs {
    /// `agent/<i>`, `simulator`, `chaos`, `tender`, `router` or `router/<n>` (`--routers 2`).
    pub process: String,
    /// Resume after this many seconds (wall clock); without it, until `fleet chaos resume`.
    /// Past Zenoh's 10 s lease the router drops the stopped process's session: an agent
    /// rejoins the run when it wakes (lockstep: the plant goes on without it meanwhile, by
    /// `faults.controller_loss`), so unlike a planned pause (at most 8 s, replayed bit for bit
    /// in process) such a run is not its in-process twin. Said on stderr when it applies.
    #[arg(long = "for", value_parser = formation_bus::positive)]
    pub for_s: Option<f64>,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet chaos apply`.
#[derive(Debug, Args)]
pub struct ChaosApplyArgs {
    /// Plan file (TOML).
    pub plan: PathBuf,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet chaos probe`.
#[derive(Debug, Args)]
pub struct ChaosProbeArgs {
    /// Plan file for the proxy (default: transparent).
    #[arg(long)]
    pub plan: Option<PathBuf>,
    /// Messages to send through the proxy (and as many on the direct path).
    #[arg(long, default_value_t = 2000)]
    pub samples: usize,
    /// Send rate (messages per second).
    #[arg(long, default_value_t = 500.0, value_parser = formation_bus::positive)]
    pub rate_hz: f64,
    /// Directory holding the chaos binary (default: next to this `fleet` binary).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// The proxy hosts the Zenoh router itself (`chaos --listen EP --session-mode router`)
    /// instead of being a client of `fleet router`: one routed hop less per message.
    #[arg(long)]
    pub proxy_hosts_router: bool,
    /// Print the result as JSON (for scripts and tests).
    #[arg(long)]
    pub json: bool,
}

/// `fleet chaos sweep`.
#[derive(Debug, Args)]
pub struct ChaosSweepArgs {
    /// Scenario (formation; its own `[chaos]` is replaced at every grid point); default: the
    /// paper's h4-g1-ft, built into this binary.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Fixed delays of the grid (ms), on every link.
    #[arg(long, value_delimiter = ',', default_value = "0,20,50,100,200,300,400,500,600,800")]
    pub delays_ms: Vec<f64>,
    /// Jitter as a fraction of each delay (uniform).
    #[arg(long, default_value_t = 0.25, value_parser = formation_bus::non_negative)]
    pub jitter_fraction: f64,
    /// Independent loss rates of the grid, on every link.
    #[arg(long, value_delimiter = ',', default_value = "0,0.1,0.3,0.5,0.7,0.9,0.95,0.99")]
    pub losses: Vec<f64>,
    /// Faults end at this sim time (s); default: they last the whole run, so a point
    /// converges only if the fleet reaches its formation under the faults.
    #[arg(long, value_parser = formation_bus::non_negative)]
    pub until_s: Option<f64>,
    /// Horizon (s).
    #[arg(long, default_value_t = 60.0, value_parser = formation_bus::positive)]
    pub horizon: f64,
    /// A grid point converges when its final formation error is below this (rad). Under
    /// persistent delay the law reaches a small ball, not the exact formation: 1e-2 rad
    /// (0.6 degrees) is "in formation" here.
    #[arg(long, default_value_t = 1e-2, value_parser = formation_bus::positive)]
    pub tolerance: f64,
    /// Seed of every grid point's plan.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Override the agents' silence timeout (`simulation.neighbour_timeout_s`, s): data older
    /// than this is not used, so it caps the delay the fleet can use at all.
    #[arg(long, value_parser = formation_bus::positive)]
    pub neighbour_timeout_s: Option<f64>,
    /// Output folder: base.toml (the scenario swept: `fleet sweep base.toml --param
    /// chaos.fault.0.fixed_ms=... --param chaos.fault.1.rate=...` runs the same points,
    /// the jitter then set by hand), and `fleet sweep`'s sweep.csv, sweep.json, report.md
    /// (with the margins), heatmap.png/svg, line.png/svg and points/. Points already there
    /// are not run again.
    #[arg(long, default_value = "out/sweep")]
    pub out: PathBuf,
    /// Points run at once (default: every core; each point on one thread).
    #[arg(long)]
    pub jobs: Option<usize>,
}
