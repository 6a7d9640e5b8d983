use std::path::PathBuf;

use anyhow::Context;
use mumi_catalog::Catalog;
use mumi_ingest::IngestConfig;

/// Ingest sessions into the catalog: each SOURCE is an `.mcap` file, a rosbag2 folder, or a
/// folder of either (searched recursively). Sessions are detected, anchored, decoupled,
/// resampled to 10 Hz and quality-checked in parallel; those that fail are stored rejected
/// with every reason. A source already in the catalog (same content) adds nothing.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Catalog root folder (created if missing).
    #[arg(long)]
    catalog: PathBuf,
    /// Rig configuration TOML (topics, detection, thresholds). Default: built-in defaults.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Sessions or folders of sessions.
    #[arg(required = true)]
    sources: Vec<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = match &args.rig {
        Some(path) => IngestConfig::from_file(path)?,
        None => IngestConfig::default(),
    };
    let catalog = Catalog::open(&args.catalog)
        .with_context(|| format!("opening catalog {:?}", args.catalog))?;
    let bar = super::progress::bar("ingest", "sessions");
    let started = std::time::Instant::now();
    let summary = mumi_ingest::ingest(&args.sources, &cfg, &catalog, &bar)?;
    bar.finish_and_clear();
    for e in &summary.not_sessions {
        eprintln!("warning: {e}");
    }
    let mut accepted = 0;
    for p in &summary.written {
        if p.accepted() {
            accepted += 1;
            println!(
                "accepted  {}  {:>4} frames  {}",
                p.session_id,
                p.frames.len(),
                p.source.display()
            );
        } else {
            println!(
                "rejected  {}  {:>4} frames  {}  [{}]",
                p.session_id,
                p.frames.len(),
                p.source.display(),
                p.reject_reasons.join(", ")
            );
        }
    }
    for s in &summary.skipped {
        println!("skipped   (already in the catalog)  {}", s.display());
    }
    let versions = catalog.versions()?;
    println!(
        "{} session(s) found, {} written ({} accepted, {} rejected), {} skipped in {:.1} s; catalog {} at sessions v{}, frames v{}",
        summary.found,
        summary.written.len(),
        accepted,
        summary.written.len() - accepted,
        summary.skipped.len(),
        started.elapsed().as_secs_f64(),
        catalog.root().display(),
        versions.sessions,
        versions.frames
    );
    if summary.found == 0 {
        anyhow::bail!("no sessions under {:?}", args.sources);
    }
    Ok(())
}
