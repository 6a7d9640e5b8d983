use std::path::PathBuf;

use mumi_sim::Task;
use mumi_study::{Recipe, Row, RunState, StudyConfig, StudyEvent, StudyOptions};
use mumi_training::{Consensus, DeviceChoice, Event};

/// The paper's Table I on the simulated robot: for each task, the label sets and networks
/// the rows need (one per task and policy class × label, built from SNAPSHOT and trained with
/// one recipe), then every row's trials from the same seeds; OUT/study.json lists every
/// trial, OUT/study.md and OUT/study.html hold the table with 95 % intervals and the paper's
/// figures beside ours.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Catalog root: a folder or `s3://BUCKET/PREFIX`.
    #[arg(long)]
    catalog: PathBuf,
    /// The snapshot whose accepted sessions are the demonstrations.
    #[arg(long)]
    snapshot: String,
    /// Study folder to write.
    #[arg(long)]
    out: PathBuf,
    /// Tasks (default: all four, in the paper's order).
    #[arg(long, value_enum, value_delimiter = ',')]
    tasks: Vec<Task>,
    /// Rows (default: all seven, in the paper's order).
    #[arg(long, value_enum, value_delimiter = ',')]
    rows: Vec<Row>,
    /// Trials per row and task.
    #[arg(long, default_value_t = 100)]
    trials: usize,
    /// Seed of the first trial (trial i of every row: SEED + i).
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Training recipe: sim (the closed-loop recipe, each task trained and executed as the
    /// README's table of closed-loop results says; ~30–70 min a network on 2 cores) or tiny.
    #[arg(long, value_enum, default_value_t = Recipe::Sim)]
    recipe: Recipe,
    /// Optimiser steps per network, every task (default: the task's).
    #[arg(long)]
    steps: Option<u64>,
    /// End-to-end latency Δ, ms, fixed (the paper's split); 0 or more.
    #[arg(long, default_value_t = 142.0, conflicts_with = "measured_latency")]
    latency_ms: f64,
    /// Chunks take the network's measured time instead of a fixed latency.
    #[arg(long)]
    measured_latency: bool,
    /// Waypoints executed per chunk before the next is due, T_a, every task (default: the
    /// task's: 2 for the light, 8 for the others).
    #[arg(long)]
    executed: Option<usize>,
    /// Episode time limit, s.
    #[arg(long, default_value_t = 120.0)]
    max_s: f64,
    /// Chunks a diffusion row draws per observation, every task (deploy's `--draws`; ACT
    /// rows draw one; default: the task's, 8).
    #[arg(long)]
    draws: Option<usize>,
    /// How the draws become the executed chunk, every task (deploy's `--consensus`;
    /// default: the task's, the mean, or coherent for the household).
    #[arg(long, value_enum)]
    consensus: Option<Consensus>,
    /// Trials at once (default: one per core).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Where the networks train and run.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    device: DeviceChoice,
    /// Continue the study in OUT: finished trainings and trials are skipped.
    #[arg(long)]
    resume: bool,
    /// No Rerun recording of each cell's first trial.
    #[arg(long)]
    no_recordings: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let cfg = StudyConfig {
        tasks: if a.tasks.is_empty() {
            Task::ALL.to_vec()
        } else {
            a.tasks.clone()
        },
        rows: if a.rows.is_empty() {
            Row::ALL.to_vec()
        } else {
            a.rows.clone()
        },
        trials: a.trials,
        seed: a.seed,
        recipe: a.recipe,
        steps: a.steps,
        latency_ms: (!a.measured_latency).then_some(a.latency_ms),
        executed: a.executed,
        max_s: a.max_s,
        draws: a.draws,
        consensus: a.consensus,
    };
    let opts = StudyOptions {
        resume: a.resume,
        device: a.device.resolve()?,
        jobs: a.jobs,
        record: !a.no_recordings,
    };
    let train_bar = super::progress::bar("training", "steps");
    let trial_bar = super::progress::bar("trials", "trials");
    let say = |line: String| {
        if trial_bar.is_hidden() {
            println!("{line}");
        } else {
            trial_bar.println(line);
        }
    };
    let observe = |e: &StudyEvent| match e {
        StudyEvent::Labels(l) if l.built => say(format!(
            "label set {} built, pinned by snapshot {}",
            l.label_set, l.snapshot
        )),
        StudyEvent::Labels(_) => {}
        StudyEvent::Network {
            task,
            network,
            state,
        } => {
            let what = match state {
                RunState::Fresh => "training",
                RunState::Partial => "resuming its training",
                RunState::Finished => "trained",
            };
            say(format!("{task} / {}: {what}", network.name()));
            train_bar.reset();
            train_bar.set_message(format!("training {task} / {}", network.name()));
        }
        StudyEvent::Train(Event::Step { step, total, .. }) => {
            train_bar.set_length(*total);
            train_bar.set_position(*step);
        }
        StudyEvent::Train(_) => {}
        StudyEvent::Cell {
            task,
            row,
            trials,
            done,
        } => {
            train_bar.finish_and_clear();
            trial_bar.reset();
            trial_bar.set_length(*trials as u64);
            trial_bar.set_position(*done as u64);
            trial_bar.set_message(format!("{task} / {row}"));
        }
        StudyEvent::Trial(_) => trial_bar.inc(1),
    };
    let report = mumi_study::run_study(&a.catalog, &a.snapshot, &a.out, &cfg, &opts, &observe)?;
    trial_bar.finish_and_clear();
    for t in &report.table {
        let cells: Vec<String> = report
            .cells
            .iter()
            .filter(|c| c.row == t.row)
            .map(|c| {
                format!(
                    "{} {:.0} % [{:.0}–{:.0}] (paper {:.0})",
                    c.task, c.success_pct, c.ci95_pct[0], c.ci95_pct[1], c.paper_pct
                )
            })
            .collect();
        println!(
            "{:<40} {}; average {:.1} % (paper {:.1})",
            t.row.title(),
            cells.join(", "),
            t.average_pct,
            t.paper_average_pct
        );
    }
    println!(
        "{} trials; table in {}",
        report.trials.len(),
        a.out.join("study.md").display()
    );
    Ok(())
}
