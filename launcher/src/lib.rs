//! The `fleet` command line: runs scenarios in process, reproduces the paper's Section 4,
//! generates large scenarios and measures performance.

mod bench;
mod certs;
mod chaos;
pub mod children;
mod cli;
mod clidoc;
mod hiccup;
mod hosts;
pub mod lab;
mod live;
pub mod nemesis;
mod net;
mod netbench;
mod outputs;
mod paper;
mod record;
pub mod recording;
mod report;
mod reproduce;
pub mod restart;
mod sim;
mod sweep;
mod tools;
pub mod up;
mod view;

pub use cli::{Cli, Command, UpArgs};

use anyhow::Result;
use formation_core::scenario::Scenario;
use std::path::Path;

/// An error that ends `fleet` with a specific exit code (docs/outputs.md "Outcomes, exit codes and refusals"): 3 when the run
/// diverged, 4 when the plant's reflex stopped a real-time fleet, 128 + signal when a signal
/// stopped it. Every other error exits 1, usage errors 2.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct ExitWith {
    /// The exit code.
    pub code: u8,
    /// What to print.
    pub message: String,
}

impl ExitWith {
    /// The run diverged.
    pub fn diverged(message: String) -> anyhow::Error {
        anyhow::Error::new(Self { code: formation_bus::EXIT_DIVERGED, message })
    }

    /// The plant's reflex stopped the fleet (real time).
    pub fn reflex(message: String) -> anyhow::Error {
        anyhow::Error::new(Self { code: formation_bus::EXIT_REFLEX, message })
    }

    /// The run ended with an outcome of its own (diverged, reflex), outputs complete.
    pub fn is_outcome(err: &anyhow::Error) -> bool {
        err.downcast_ref::<Self>()
            .is_some_and(|x| x.code == formation_bus::EXIT_DIVERGED || x.code == formation_bus::EXIT_REFLEX)
    }
}

/// The exit code of a failed command (docs/outputs.md "Outcomes, exit codes and refusals").
pub fn exit_code(err: &anyhow::Error) -> u8 {
    err.downcast_ref::<ExitWith>().map_or(1, |e| e.code)
}

/// Logs to stderr (`RUST_LOG` overrides the default `info`, Zenoh at `warn`).
pub fn init_tracing() {
    formation_bus::init_tracing("fleet");
}

/// Runs one parsed command line.
pub async fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sim(a) => sim::run(a),
        Command::Reproduce(a) => reproduce::run(a),
        Command::Generate(a) => sim::generate(a),
        Command::Check(a) => sim::check(a),
        Command::Bench(a) => bench::run(a),
        Command::Up(a) => {
            let (json, out) = (a.json, a.out.clone());
            let result = up::run(*a).await;
            if json {
                println!("{}", up::summary(&out, result.as_ref().err()));
            }
            result.map(|_| ())
        }
        Command::Router(a) => tools::router(a).await,
        Command::Certs(a) => tools::certs(a),
        Command::Acl(a) => tools::acl(a),
        Command::Get(a) => tools::get(a).await,
        Command::Sub(a) => tools::sub(a).await,
        Command::Record(a) => record::record(a).await,
        Command::Replay(a) => record::replay(a).await,
        Command::Report(a) => report::run(a),
        Command::View(a) => live::run(a).await,
        Command::Keys(a) => tools::keys_in_use(a).await,
        Command::Completions(a) => tools::completions(a),
        Command::Sweep(a) => sweep::run(&a).map(|_| ()),
        Command::CliReference => {
            print!("{}", clidoc::reference());
            Ok(())
        }
        Command::Tender(a) => tools::tender(a).await,
        Command::Chaos(a) => chaos::run(a).await,
        Command::NetBench(a) => netbench::run(a).await,
        Command::Hiccup(a) => hiccup::run(a),
        Command::Lab(a) => lab::cmd::run(a),
    }
}

/// Reads and validates a scenario file; the error names the file, the field and the reason.
pub fn load_scenario(path: &Path) -> Result<Scenario> {
    Ok(formation_bus::read_scenario(path)?)
}
