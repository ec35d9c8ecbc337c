//! `agent`: see `agent --help` and `agent::node`.

use clap::Parser;
use std::process::ExitCode;

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> ExitCode {
    let args = agent::node::Args::parse();
    formation_bus::init_tracing("agent");
    let shutdown = formation_bus::cancel_on_signals();
    match agent::node::run(args, shutdown).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            tracing::error!("{err:#}");
            ExitCode::FAILURE
        }
    }
}
