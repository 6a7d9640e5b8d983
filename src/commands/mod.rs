//! One module per subcommand; each one's doc comment is its `--help` text.

use clap::{Parser, Subcommand};

mod bench;
mod catalog;
mod deploy;
mod eval;
mod ingest;
mod label;
mod progress;
mod simulate;
mod train;

/// Mobile UMI: robot-free two-camera demonstrations to a mobile-manipulation policy.
#[derive(Debug, Parser)]
#[command(name = "mumi", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    Simulate(simulate::Args),
    Ingest(ingest::Args),
    Catalog(catalog::Args),
    Label(label::Args),
    Train(train::Args),
    Eval(eval::Args),
    Bench(bench::Args),
    Deploy(deploy::Args),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Ingest(args) => ingest::run(args),
        Command::Catalog(args) => catalog::run(args),
        Command::Label(args) => label::run(args),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Deploy(args) => deploy::run(args),
    }
}
