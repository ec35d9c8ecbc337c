//! Flags of `fleet record`, `fleet replay` and `fleet report` (the flight recorder).

use super::ToolBus;
use clap::Args;
use std::path::PathBuf;

/// `fleet record`.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Key expression to record; default: `{prefix}/**` (every sample of the fleet).
    pub key_expr: Option<String>,
    /// The MCAP file to write.
    #[arg(long, short, value_name = "FILE.mcap")]
    pub out: PathBuf,
    /// Stop after this many seconds (default: when the run ends, or on Ctrl-C / SIGTERM).
    #[arg(long, value_parser = formation_bus::positive)]
    pub duration: Option<f64>,
    /// Keep recording after the simulator says the run is done (its last progress message).
    #[arg(long)]
    pub keep_going: bool,
    /// Attach this scenario file to the recording (`fleet up --record` attaches the resolved
    /// one itself).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Connection.
    #[command(flatten)]
    pub bus: ToolBus,
}

/// `fleet report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The MCAP file of a lockstep run (`fleet up --record`, or `fleet record --scenario FILE`
    /// started before the run).
    pub file: PathBuf,
    /// Output directory.
    #[arg(long, default_value = "out/report")]
    pub out: PathBuf,
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
}

/// `fleet replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The MCAP file (`fleet record`, `fleet up --record`; a file cut short is replayed up to
    /// its last complete chunk).
    pub file: PathBuf,
    /// Speed: 1 = as recorded, 10 = ten times faster, 0 = as fast as possible.
    #[arg(long, default_value_t = 1.0, value_parser = formation_bus::non_negative)]
    pub rate: f64,
    /// Publish under this prefix instead of the recorded one (FLEET_PREFIX is not read here:
    /// the default is the recording's own).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Carry this run id (default: the recorded run's, so `fleet sub --run-id` of the
    /// recording sees the replay).
    #[arg(long = "run-id", value_name = "ID", value_parser = formation_bus::run_id)]
    pub run_id: Option<String>,
    /// Router endpoint (repeatable; default tcp/127.0.0.1:7447).
    #[arg(long, value_name = "ENDPOINT", env = formation_bus::ENV_CONNECT, value_delimiter = ',')]
    pub connect: Vec<String>,
    /// A Zenoh configuration file (JSON5); --connect still wins.
    #[arg(long = "zenoh-config", value_name = "FILE", env = formation_bus::ENV_ZENOH_CONFIG)]
    pub zenoh_config: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}
