use std::path::PathBuf;

use anyhow::Context;
use mumi_catalog::Catalog;
use mumi_training::{DeviceChoice, Event, Preset, TrainConfig, TrainOptions};
use mumi_viz::TrainView;

/// Train the cross-view diffusion policy on a pinned snapshot's label set. Everything the run
/// is made of lands in OUT/run.json beside the EMA weights (model.safetensors) and the
/// checkpoint for --resume; one snapshot and seed on one CPU give bit-identical weights.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Catalog root: a folder or `s3://BUCKET/PREFIX`.
    #[arg(long)]
    catalog: PathBuf,
    /// The snapshot that pins the frames and the label set.
    #[arg(long)]
    snapshot: String,
    /// The label set (`mumi label --name`).
    #[arg(long)]
    labels: String,
    /// Run folder to write.
    #[arg(long)]
    out: PathBuf,
    /// Training TOML (every field optional; the ones not given are --preset's, or the
    /// paper's without one): `--preset sim --config c.toml` is the sim recipe with c.toml's
    /// fields changed.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A named preset (sim learns the simulated tasks on a CPU; act is the ACT baseline).
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Overrides the config's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Overrides the config's optimiser-step budget (whole epochs of at least this many
    /// steps). The `sim` preset's is 5000; 8000 is the light task's better recipe on 100
    /// demonstrations (BENCHMARKS.md), ~27 minutes on 2 cores.
    #[arg(long)]
    steps: Option<u64>,
    /// Where the network runs.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    device: DeviceChoice,
    /// Continue the checkpoint in OUT (the one its run.json names; a run killed before its
    /// first epoch committed starts afresh), so a retry after any crash is the same command.
    #[arg(long)]
    resume: bool,
    /// Stop after this many more epochs (the schedule stays the config's; --resume later).
    #[arg(long)]
    stop_after_epochs: Option<usize>,
    /// Image cache folder. Default: CATALOG/_cache/images (a catalog on object storage:
    /// ~/.cache/mumi/catalogs/BUCKET/PREFIX/_cache/images).
    #[arg(long)]
    cache: Option<PathBuf>,
    /// Write a Rerun recording of the losses, learning rate and sampled chunks.
    #[arg(long)]
    rrd: Option<PathBuf>,
}

/// The config of `--preset` (default: the paper's) with `--config`'s fields over it, then
/// `--seed` and `--steps`.
pub fn config(
    path: Option<&PathBuf>,
    preset: Option<Preset>,
    seed: Option<u64>,
    steps: Option<u64>,
) -> anyhow::Result<TrainConfig> {
    let base = preset.map_or_else(TrainConfig::default, Preset::config);
    let mut cfg = match path {
        Some(p) => TrainConfig::from_file_over(p, &base)?,
        None => base,
    };
    if let Some(s) = seed {
        cfg.seed = s;
    }
    if let Some(n) = steps {
        anyhow::ensure!(n > 0, "--steps must be at least 1");
        cfg.steps = Some(n);
    }
    Ok(cfg)
}

/// What a finished (or stopped) run is: its size, progress, split and offline figures.
fn print_run(out: &std::path::Path, cfg: &TrainConfig, info: &mumi_training::RunInfo) {
    println!(
        "run {}: {} parameters, {}/{} epochs, {} steps; train sessions {}, validation {:?}",
        out.display(),
        info.parameters,
        info.progress.epochs_done,
        cfg.epochs_for(info.progress.steps_per_epoch),
        info.progress.steps_done,
        info.split.train.len(),
        info.split.val
    );
    if let Some(m) = &info.offline {
        super::eval::print_offline(m);
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = config(args.config.as_ref(), args.preset, args.seed, args.steps)?;
    let device = args.device.resolve()?;
    let catalog = Catalog::open_existing(&args.catalog)
        .with_context(|| format!("opening catalog {:?}", args.catalog))?;
    let cache = args
        .cache
        .clone()
        .unwrap_or_else(|| catalog.local_cache_dir().join("images"));
    let bar = super::progress::bar("decoding images", "frames");
    let data = mumi_training::Dataset::load(
        &catalog,
        &args.snapshot,
        &args.labels,
        cfg.image_resize,
        cfg.policy.horizon as usize,
        &cache,
        &|done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )?;
    bar.finish_and_clear();
    println!(
        "{} frames of {} sessions from snapshot {} (label set {}, {} frame)",
        data.len(),
        data.sessions.len(),
        data.source.snapshot,
        data.source.label_set,
        data.source.variant
    );
    let rec = match &args.rrd {
        Some(p) => Some(mumi_viz::Recorder::to_file("mumi-train", p)?),
        None => None,
    };
    // The recording's first failure is reported once; training goes on without it.
    let failed = std::cell::Cell::new(false);
    let record = |v: &TrainView| {
        if let Some(r) = &rec
            && !failed.get()
            && let Err(e) = mumi_viz::log_train(r, v)
        {
            tracing::warn!("training recording: {e}; no more records");
            failed.set(true);
        }
    };
    let bar = super::progress::bar("training", "steps");
    // Epoch lines above the bar on a terminal, plain lines otherwise.
    let say = |line: String| {
        if bar.is_hidden() {
            println!("{line}");
        } else {
            bar.println(line);
        }
    };
    let mut observe = |e: &Event| match e {
        Event::Step {
            epoch,
            step,
            total,
            loss,
            lr,
            samples_per_s,
        } => {
            bar.set_length(*total);
            bar.set_position(*step);
            bar.set_message(format!(
                "epoch {epoch} loss {loss:.4} lr {lr:.1e} {samples_per_s:.1} samples/s"
            ));
            record(&TrainView::Step {
                step: *step,
                loss: *loss,
                lr: *lr,
            });
        }
        Event::Epoch(m) => {
            say(format!(
                "epoch {:>3}: train loss {:.4}, val loss {}, {:.1} samples/s, {:.1} s",
                m.epoch,
                m.train_loss,
                m.val_loss.map_or("-".into(), |v| format!("{v:.4}")),
                m.samples_per_s,
                m.seconds
            ));
            if let Some(loss) = m.val_loss {
                record(&TrainView::Validation { loss });
            }
        }
        Event::Chunks {
            epoch,
            sampled,
            label,
        } => record(&TrainView::Chunks {
            epoch: *epoch,
            sampled,
            label,
        }),
        Event::Offline(_) => {}
    };
    let opts = TrainOptions {
        device,
        resume: args.resume,
        stop_after_epochs: args.stop_after_epochs,
        ..TrainOptions::default()
    };
    let info = mumi_training::train(&data, &cfg, &args.out, &opts, &mut observe)?;
    bar.finish_and_clear();
    if let Some(r) = &rec {
        r.flush()?;
    }
    print_run(&args.out, &cfg, &info);
    Ok(())
}
