//! `simulator`: see `simulator --help` and `simulator`.

use clap::Parser;
use std::process::ExitCode;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = simulator::Args::parse();
    formation_bus::init_tracing("simulator");
    let shutdown = formation_bus::cancel_on_signals();
    // Exit codes (docs/outputs.md "Outcomes, exit codes and refusals"): 0 the horizon was reached, 3 the plant diverged, 4
    // the reflex stopped the fleet, 128 + signal when stopped early (outputs kept), 1 an error.
    match simulator::run(args, shutdown).await {
        Ok(simulator::RunEnd::Complete) => ExitCode::SUCCESS,
        Ok(simulator::RunEnd::Diverged) => ExitCode::from(formation_bus::EXIT_DIVERGED),
        Ok(simulator::RunEnd::Reflex) => ExitCode::from(formation_bus::EXIT_REFLEX),
        Ok(simulator::RunEnd::Aborted) => ExitCode::from(formation_bus::signal_exit_code()),
        Err(err) => {
            tracing::error!("{err:#}");
            ExitCode::FAILURE
        }
    }
}
