//! `simulator`: see `simulator --help` and `simulator`.

use clap::Parser;
use std::process::ExitCode;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = simulator::Args::parse();
    formation_bus::init_tracing("simulator");
    let shutdown = formation_bus::cancel_on_signals();
    match simulator::run(args, shutdown).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            tracing::error!("{err:#}");
            ExitCode::FAILURE
        }
    }
}
