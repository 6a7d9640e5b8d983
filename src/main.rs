//! `mumi`: the Mobile UMI command line. It parses arguments and calls the crates; no logic
//! lives here.

use std::process::ExitCode;

use clap::Parser;

mod commands;

/// A listing piped into `head` meets a closed pipe: stop quietly, as `cat` and `rg` do,
/// instead of panicking with a backtrace; every other panic reports as before.
fn quiet_on_closed_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.contains("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        default(info);
    }));
}

fn main() -> ExitCode {
    quiet_on_closed_pipe();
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
