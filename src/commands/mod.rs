//! One module per subcommand; each one's doc comment is its `--help` text.

use std::path::Path;

use anyhow::Context;
use clap::{Parser, Subcommand};
use mumi_training::{DeviceChoice, Policy, Precision};

mod bench;
mod catalog;
mod deploy;
mod eval;
mod ingest;
mod label;
mod progress;
mod simulate;
mod study;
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
    Study(study::Args),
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
        Command::Study(args) => study::run(args),
    }
}

/// How a trained network is loaded: its number format, its device and its DDIM steps.
#[derive(Debug, Clone, clap::Args)]
pub struct NetworkArgs {
    /// Weights' number format.
    #[arg(long, value_enum, default_value_t = Precision::F32)]
    pub precision: Precision,
    /// Where the network runs.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,
    /// DDIM steps per chunk (default: the run's, 10 unless it was trained with another):
    /// fewer denoising passes, coarser samples; any count in 1..=K samples the same weights.
    #[arg(long)]
    pub inference_steps: Option<usize>,
}

impl NetworkArgs {
    /// The run's policy as these arguments ask.
    pub fn load(&self, run: &Path) -> anyhow::Result<Policy> {
        let device = self.device.resolve()?;
        let policy = Policy::load(run, device, self.precision)
            .with_context(|| format!("loading run {run:?}"))?;
        self.steps(policy)
    }

    /// `policy` with `--inference-steps` applied.
    pub fn steps(&self, policy: Policy) -> anyhow::Result<Policy> {
        Ok(match self.inference_steps {
            Some(k) => policy.with_inference_steps(k)?,
            None => policy,
        })
    }
}
