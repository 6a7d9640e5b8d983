use std::path::PathBuf;

use anyhow::Context;
use mumi_catalog::Catalog;
use mumi_labeling::Variant;

/// Build a label set from a pinned snapshot: for each accepted session, the base path
/// projected onto unicycle motion, states, one-step motion history and 11-D actions, with
/// normalisation statistics over the snapshot's accepted sessions. Snapshot afterwards
/// (`mumi catalog snapshot create`) to pin the labels for training.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Catalog root: a folder or `s3://BUCKET/PREFIX`.
    #[arg(long)]
    catalog: PathBuf,
    /// The snapshot to label.
    #[arg(long)]
    snapshot: String,
    /// The hand's frame: `chest` (the paper's chest-relative pose) or `global` (in the level
    /// frame of the session's first frame, the ablation baseline).
    #[arg(long, value_enum, default_value_t = Variant::Chest)]
    frame: Variant,
    /// The label set's name (refused if it exists).
    #[arg(long)]
    name: String,
    /// Label only the sessions of this task (the paper trains one network per task).
    #[arg(long)]
    task: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let variant = args.frame;
    let catalog = Catalog::open_existing(&args.catalog)
        .with_context(|| format!("opening catalog {:?}", args.catalog))?;
    let s = mumi_labeling::build_label_set(
        &catalog,
        &args.snapshot,
        variant,
        &args.name,
        args.task.as_deref(),
    )?;
    println!(
        "label set {} ({} frame) from snapshot {}: {} sessions, {} frames; labels v{}",
        s.name,
        s.variant.name(),
        s.snapshot,
        s.sessions,
        s.frames,
        s.labels_version
    );
    if s.grid_period_s > 0.0 {
        println!(
            "frame grid: {:.0} ms ({:.0} Hz), the step of every action",
            s.grid_period_s * 1e3,
            1.0 / s.grid_period_s
        );
    }
    let verdict = if s.lateral_v_q99_mps < 0.03 {
        "under"
    } else {
        "OVER"
    };
    println!(
        "lateral speed dropped by the non-holonomic projection: q0.99 = {:.4} m/s ({verdict} 0.03)",
        s.lateral_v_q99_mps
    );
    if s.gripper_filled > 0 {
        println!(
            "gripper unknown in {} frames, filled from neighbours",
            s.gripper_filled
        );
    }
    println!(
        "pin it for training: mumi catalog --catalog {} snapshot create NAME",
        args.catalog.display()
    );
    Ok(())
}
