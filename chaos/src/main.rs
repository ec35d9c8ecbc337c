//! `chaos`: see `chaos --help` and `chaos::relay`.

use clap::Parser;
use std::process::ExitCode;

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> ExitCode {
    let args = chaos::relay::Args::parse();
    formation_bus::init_tracing("chaos");
    let shutdown = formation_bus::cancel_on_signals();
    match chaos::relay::run(args, shutdown).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            tracing::error!("{err:#}");
            ExitCode::FAILURE
        }
    }
}
