use std::path::PathBuf;

use anyhow::{Context, bail};
use mumi_catalog::Catalog;
use mumi_training::{OfflineMetrics, RunInfo};

use super::NetworkArgs;

/// Evaluate a trained policy.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// Action error of DDIM chunks against the labels of the run's validation sessions
    /// (decoded to poses from each frame's state), from the run's own snapshot.
    Offline(OfflineArgs),
}

#[derive(Debug, clap::Args)]
struct OfflineArgs {
    /// The run folder.
    #[arg(long)]
    run: PathBuf,
    /// Catalog root, if it moved since training (default: the one in run.json).
    #[arg(long)]
    catalog: Option<PathBuf>,
    /// Chunks to evaluate at most (evenly spaced over the validation frames).
    #[arg(long, default_value_t = 256)]
    samples: usize,
    #[command(flatten)]
    network: NetworkArgs,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Prints offline metrics as text.
pub fn print_offline(m: &OfflineMetrics) {
    println!(
        "offline evaluation ({} chunks): normalised L1 {}; base {:.1} mm {:.2}°; hand {:.1} mm {:.2}° (endpoint {:.1} mm, mean offset {:+.1} / {:+.1} / {:+.1} mm); gripper {:.3}",
        m.samples,
        if m.normalised_l1.is_finite() {
            format!("{:.4}", m.normalised_l1)
        } else {
            "–".into()
        },
        m.base_mm,
        m.base_deg,
        m.hand_mm,
        m.hand_deg,
        m.hand_endpoint_mm,
        m.hand_endpoint_bias_mm[0],
        m.hand_endpoint_bias_mm[1],
        m.hand_endpoint_bias_mm[2],
        m.gripper
    );
    if let Some(e) = &m.gripper_events {
        println!(
            "  at the labels' gripper events ({} chunks, {} without the event in the sample): hand {:.1} mm at the label's step (mean offset {:+.1} / {:+.1} / {:+.1} mm){}",
            e.chunks,
            e.missed,
            e.hand_mm,
            e.hand_bias_mm[0],
            e.hand_bias_mm[1],
            e.hand_bias_mm[2],
            match (e.timing_steps, e.hand_at_sampled_event_mm) {
                (Some(t), Some(h)) => format!(
                    "; the sampled event {t:.2} steps off, its hand {h:.1} mm from the label's event point"
                ),
                _ => "; no sample has the event".into(),
            }
        );
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let What::Offline(a) = args.what;
    let info = RunInfo::read(&a.run)?;
    let device = a.network.device.resolve()?;
    let root = a
        .catalog
        .clone()
        .unwrap_or_else(|| info.data.catalog.clone());
    let catalog =
        Catalog::open_existing(&root).with_context(|| format!("opening catalog {root:?}"))?;
    let data = mumi_training::Dataset::load(
        &catalog,
        &info.data.snapshot,
        &info.data.label_set,
        info.config.image_resize,
        info.config.policy.horizon as usize,
        &catalog.local_cache_dir().join("images"),
        &|_, _| {},
    )?;
    if data.source != info.data {
        bail!(
            "catalog {root:?} resolves snapshot {:?} to other data than run {:?} was trained on",
            info.data.snapshot,
            a.run
        );
    }
    let policy = a.network.load(&a.run)?;
    let split = if info.split.val.is_empty() {
        &info.split.train
    } else {
        &info.split.val
    };
    let all = data.samples_of(split);
    let n = all.len().min(a.samples);
    let rows: Vec<usize> = (0..n).map(|i| all[i * all.len() / n.max(1)]).collect();
    let m = mumi_training::evaluate(policy.network(), &data, &rows, policy.config(), device);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&m)?);
    } else {
        println!(
            "run {} on {} {} sessions of snapshot {}",
            a.run.display(),
            split.len(),
            if info.split.val.is_empty() {
                "training (no validation)"
            } else {
                "validation"
            },
            info.data.snapshot
        );
        print_offline(&m);
    }
    Ok(())
}
