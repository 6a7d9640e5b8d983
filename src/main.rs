//! `mumi`: the Mobile UMI command line. It parses arguments and calls the crates; no logic
//! lives here.

use std::process::ExitCode;

use clap::Parser;

mod commands;

/// A listing piped into `head` meets a closed pipe: stop quietly, as `cat` and `rg` do,
/// instead of panicking with a backtrace; a panic a dependency catches itself stays silent
/// (below); every other panic reports as before.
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
        // delta-rs aborts a Parquet upload that failed (a full disk) inside `catch_unwind`,
        // and object_store's writer panics "Already shut down" there: caught, and turned into
        // the error mumi reports. Its message would only precede that error as noise.
        let in_object_store = info
            .location()
            .is_some_and(|l| l.file().contains("object_store"));
        if in_object_store && msg == "Already shut down" {
            return;
        }
        default(info);
    }));
}

/// mumi's own crates, which `MUMI_LOG=LEVEL` turns up.
const OWN_CRATES: [&str; 12] = [
    "mumi",
    "mumi_catalog",
    "mumi_deploy",
    "mumi_export",
    "mumi_ingest",
    "mumi_kinematics",
    "mumi_labeling",
    "mumi_session",
    "mumi_sim",
    "mumi_study",
    "mumi_training",
    "mumi_viz",
];

/// The log filter from `MUMI_LOG`: unset, warnings (delta-rs logs benign misses — a table
/// not created yet, binary columns without statistics — at warn and error level: only its
/// real errors); a bare level (`info`, `debug`) for mumi's own crates, the dependencies kept
/// as unset; anything else an `EnvFilter` directive list as it is.
fn log_filter(var: Option<&str>) -> tracing_subscriber::EnvFilter {
    const QUIET: &str = "warn,deltalake_core=error,buoyant_kernel=off";
    let directives = match var.map(str::trim) {
        None | Some("") => QUIET.to_owned(),
        Some(level) if !level.contains(['=', ',']) => {
            let ours: Vec<String> = OWN_CRATES.iter().map(|c| format!("{c}={level}")).collect();
            format!("{QUIET},{}", ours.join(","))
        }
        Some(custom) => custom.to_owned(),
    };
    tracing_subscriber::EnvFilter::try_new(&directives)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(QUIET))
}

fn main() -> ExitCode {
    quiet_on_closed_pipe();
    tracing_subscriber::fmt()
        .with_env_filter(log_filter(std::env::var("MUMI_LOG").ok().as_deref()))
        .with_writer(std::io::stderr)
        // Colour codes only for a person at a terminal, not into a log file or a pipe.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match commands::run(commands::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bare level turns up mumi's crates only; a directive list is taken as it is; unset
    /// or unparsable is the quiet default.
    #[test]
    fn mumi_log_levels_apply_to_mumi_and_directives_pass_through() {
        let info = log_filter(Some("info")).to_string();
        assert!(info.contains("mumi_catalog=info") && info.contains("mumi_training=info"));
        assert!(info.contains("deltalake_core=error") && info.contains("buoyant_kernel=off"));
        let custom = log_filter(Some("deltalake_core=debug")).to_string();
        assert!(custom.contains("deltalake_core=debug") && !custom.contains("mumi"));
        assert_eq!(
            log_filter(None).to_string(),
            log_filter(Some(" ")).to_string()
        );
    }

    /// Every subcommand's arguments are consistent (unique names, valid defaults and
    /// relations): clap checks a subcommand only when it is parsed, so a clash would
    /// otherwise surface as a panic the first time a user runs that one.
    #[test]
    fn every_subcommand_is_well_formed() {
        use clap::CommandFactory;
        commands::Cli::command().debug_assert();
    }
}
