//! `fleet`: see `fleet --help`.

use clap::Parser;
use std::process::ExitCode;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = launcher::Cli::parse();
    launcher::init_tracing();
    match launcher::run(args).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(launcher::exit_code(&err))
        }
    }
}
