//! The `fleet` command line: runs scenarios in process, reproduces the paper's Section 4,
//! generates large scenarios and measures performance.

mod bench;
mod cli;
mod report;
mod reproduce;
mod sim;

pub use cli::{Cli, Command};

use anyhow::{Context, Result};
use formation_core::scenario::Scenario;
use std::path::Path;

/// Logs to stderr; `RUST_LOG` overrides the default `info` level.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ =
        tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).try_init();
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sim(a) => sim::run(a),
        Command::Reproduce(a) => reproduce::run(a),
        Command::Generate(a) => sim::generate(a),
        Command::Check(a) => sim::check(a),
        Command::Bench(a) => bench::run(a),
    }
}

/// Reads and validates a scenario file; the error names the file, the field and the reason.
pub fn load_scenario(path: &Path) -> Result<Scenario> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading scenario {}", path.display()))?;
    Scenario::from_toml(&text).with_context(|| format!("invalid scenario {}", path.display()))
}
