//! `fleet`: see `fleet --help`.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args = launcher::Cli::parse();
    launcher::init_tracing();
    match launcher::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
