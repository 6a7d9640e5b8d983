//! One module per subcommand; each one's doc comment is its `--help` text.

use std::path::Path;

use anyhow::Context;
use clap::{Parser, Subcommand};
use mumi_training::{Consensus, DeviceChoice, Policy, Precision};

mod bench;
mod bench_ingest;
mod catalog;
mod deploy;
mod eval;
mod export;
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
    Export(export::Args),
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
        Command::Export(args) => export::run(args),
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
    /// Latency budget of the network (encoder and every DDIM step) on this machine, ms:
    /// measure the settings from the most faithful down (f32, mixed, int8 at the run's
    /// steps, then int8 with fewer steps) and take the first whose median fits. Replaces
    /// --precision and --inference-steps.
    #[arg(long, conflicts_with_all = ["precision", "inference_steps"])]
    pub budget_ms: Option<f64>,
    /// Chunks drawn per observation, in one denoiser batch, reduced to one by --consensus
    /// (diffusion policy; 1, the default, is the plain draw). A budget is measured with them.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub draws: u16,
    /// How the --draws chunks become one.
    #[arg(long, value_enum, default_value_t = Consensus::Medoid)]
    pub consensus: Consensus,
}

impl NetworkArgs {
    /// The run's policy as these arguments ask.
    pub fn load(&self, run: &Path) -> anyhow::Result<Policy> {
        let device = self.device.resolve()?;
        let precision = match self.budget_ms {
            Some(_) => Precision::F32,
            None => self.precision,
        };
        let policy =
            Policy::load(run, device, precision).with_context(|| format!("loading run {run:?}"))?;
        self.fit(policy)
    }

    /// `policy` (loaded in f32 when a budget is given) at the setting these arguments ask:
    /// the budget's choice, printed on stderr, or `--inference-steps`.
    pub fn fit(&self, mut policy: Policy) -> anyhow::Result<Policy> {
        policy.set_draws(usize::from(self.draws), self.consensus);
        let Some(budget_ms) = self.budget_ms else {
            return self.steps(policy);
        };
        let (chosen, report) = mumi_training::fit_budget(&policy, budget_ms, 5)?;
        if let Some(t) = report.chosen() {
            eprintln!(
                "budget {budget_ms} ms: {:?} weights, {} DDIM steps (network p50 {:.1} ms; chunk max |Δ| {:.4} from f32 at the run's steps; {} settings measured)",
                t.precision,
                t.inference_steps,
                t.p50_ms,
                t.max_abs_diff_vs_f32,
                report.tried.len()
            );
        }
        Ok(chosen)
    }

    /// `policy` with `--inference-steps` applied.
    pub fn steps(&self, policy: Policy) -> anyhow::Result<Policy> {
        Ok(match self.inference_steps {
            Some(k) => policy.with_inference_steps(k)?,
            None => policy,
        })
    }
}
