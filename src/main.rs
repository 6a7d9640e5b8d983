//! `mumi`: the Mobile UMI command line. It parses arguments and calls the crates; no logic
//! lives here.

use std::process::ExitCode;

use clap::Parser;

mod commands;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("MUMI_LOG")
                // delta-rs logs benign misses (a table not created yet, binary columns
                // without statistics) at warn and error level: keep its real errors only.
                .unwrap_or_else(|_| "warn,deltalake_core=error,buoyant_kernel=off".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match commands::run(commands::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
