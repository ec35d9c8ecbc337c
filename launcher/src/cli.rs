//! Command-line flags of `fleet`.

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

/// Formation fleet: finite-time formation control of 2-link Lagrange arms on signed digraphs.
///
/// Scenarios are TOML files (see README "Writing a scenario"; the paper's are in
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
}

/// `fleet sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Output directory (created if missing).
    #[arg(long, default_value = "out/sim")]
    pub out: PathBuf,
    /// Override the integrator: rk4 (fixed step) or dopri5 (adaptive, accurate mode).
    #[arg(long, value_parser = ["rk4", "dopri5"])]
    pub integrator: Option<String>,
    /// Override the information pattern: same-tick or previous-tick (the lockstep fleet's).
    #[arg(long, value_parser = ["same-tick", "previous-tick"])]
    pub neighbour_data: Option<String>,
    /// Override the horizon (s).
    #[arg(long)]
    pub horizon: Option<f64>,
    /// Skip the PNG/SVG figures (metrics.json, trajectory.csv and report.md are still written).
    #[arg(long)]
    pub no_figures: bool,
    /// Also run the accurate mode (dopri5, rtol 1e-10) and report the largest state difference.
    #[arg(long)]
    pub compare_accurate: bool,
}

/// `fleet reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Output directory: one sub-directory per scenario plus report.md.
    #[arg(long, default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Directory holding the paper scenarios.
    #[arg(long, default_value = "scenarios/paper")]
    pub scenarios: PathBuf,
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
}

/// `fleet generate`.
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Number of robots.
    #[arg(long)]
    pub robots: usize,
    /// Horizon (s).
    #[arg(long, default_value_t = 10.0)]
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
    #[arg(long, value_delimiter = ',', default_value = "8,64,512,1024,4096")]
    pub robots: Vec<usize>,
    /// Simulated seconds per generated fleet.
    #[arg(long, default_value_t = 2.0)]
    pub sim_seconds: f64,
    /// Repetitions of the paper scenario (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
}
