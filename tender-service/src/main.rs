//! `tender-service`: see `tender-service --help` and `tender_service::node`.

use clap::Parser;
use std::process::ExitCode;

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> ExitCode {
    let args = tender_service::node::Args::parse();
    formation_bus::init_tracing("tender-service");
    let shutdown = formation_bus::cancel_on_signals();
    match tender_service::node::run(args, shutdown).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            tracing::error!("{err:#}");
            ExitCode::FAILURE
        }
    }
}
