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
    /// Catalog root: a folder (created if missing) or `s3://BUCKET/PREFIX` (the `AWS_*`
    /// variables configure it; README "A catalog on object storage").
    #[arg(long)]
    catalog: PathBuf,
    /// Rig configuration TOML (topics, detection, thresholds). Default: built-in defaults.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Write a Rerun recording of every session ingested: both VIO trajectories, board
    /// detections and anchors, the decoupled trajectories, gripper and images.
    #[arg(long)]
    rrd: Option<PathBuf>,
    /// Ingest only shard I of N (`I/N`, 0 ≤ I < N) of the sessions found: a split by
    /// content hash, the same on every machine, so N workers given the same sources (a Slurm
    /// array, a Kubernetes indexed Job; docs/ has both) ingest every session once between
    /// them. Default: all.
    #[arg(long, default_value = "0/1")]
    shard: mumi_ingest::Shard,
    /// Also write the run's counts, its wall time and its commits (made, retried after a
    /// concurrent writer took the version, writer-lock wait) as JSON to this file, for
    /// scripts and `mumi bench ingest`.
    #[arg(long)]
    summary_json: Option<PathBuf>,
    /// Sessions or folders of sessions.
    #[arg(required = true)]
    sources: Vec<PathBuf>,
}

/// What `--summary-json` writes.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct IngestSummaryJson {
    /// Sessions found under the sources (all shards).
    pub found: usize,
    /// Sessions this run wrote.
    pub written: usize,
    /// Of those, accepted.
    pub accepted: usize,
    /// Already in the catalog.
    pub skipped: usize,
    /// Left to the other shards.
    pub other_shards: usize,
    /// 10 Hz frames written.
    pub frames: usize,
    /// Wall time of the run, s.
    pub seconds: f64,
    /// Its commits.
    pub commits: mumi_catalog::CommitStats,
}

/// What the viewer shows of a processed session, judged against `sync_limit_ms`: the images
/// of every fifth frame, read from the session's files.
fn view(
    p: &mumi_ingest::Processed,
    sync_limit_ms: f64,
) -> mumi_session::Result<mumi_viz::IngestView<'_>> {
    let image_every = 5;
    let shown: Vec<usize> = (0..p.frames.len()).step_by(image_every).collect();
    let mut images = p.jpegs(&shown)?.into_iter();
    let name = p
        .source
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.session_id.clone());
    Ok(mumi_viz::IngestView {
        name,
        chest_vio: &p.vio[0],
        hand_vio: &p.vio[1],
        chest_world_from_hand_world: p.chest_world_from_hand_world,
        detections: [p.tag_samples(0), p.tag_samples(1)],
        board_in_camera: [0, 1].map(|n| {
            p.detections[n]
                .iter()
                .map(|(t, o)| (*t, o.camera_from_board))
                .collect()
        }),
        board_outline_m: p.board.as_ref().map(|b| {
            let (w, h) = (
                f64::from(b.squares_x) * b.square_m,
                f64::from(b.squares_y) * b.square_m,
            );
            [[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0]]
        }),
        intrinsics: [0, 1].map(|n| {
            p.intrinsics[n].as_ref().map(|k| mumi_viz::Pinhole {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
                width: k.width,
                height: k.height,
            })
        }),
        anchors: [
            p.anchors[0].as_ref().map(|a| a.world_from_tag),
            p.anchors[1].as_ref().map(|a| a.world_from_tag),
        ],
        frames: p
            .frames
            .iter()
            .enumerate()
            .map(|(k, f)| {
                let [chest, hand] = if k % image_every == 0 {
                    images.next().unwrap_or_default()
                } else {
                    Default::default()
                };
                mumi_viz::IngestFrame {
                    t_ns: f.t_ns,
                    chest: f.chest,
                    hand: f.hand,
                    rel: f.rel,
                    base: f.base,
                    gripper: f.gripper,
                    chest_jpeg: chest.into(),
                    hand_jpeg: hand.into(),
                    image_dt_ms: [f.chest_image_dt_ms, f.hand_image_dt_ms],
                }
            })
            .collect(),
        image_every,
        verdict: mumi_viz::Verdict {
            accepted: p.accepted(),
            reasons: p.reject_reasons.clone(),
        },
        sync_limit_ms,
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // A mistyped source is an error before anything is created.
    if let Some(missing) = args.sources.iter().find(|s| !s.exists()) {
        anyhow::bail!("source {missing:?} does not exist; nothing was ingested");
    }
    let cfg = match &args.rig {
        Some(path) => IngestConfig::from_file(path)?,
        None => IngestConfig::default(),
    };
    let catalog = Catalog::open(&args.catalog)
        .with_context(|| format!("opening catalog {:?}", args.catalog))?;
    let bar = super::progress::bar("ingest", "sessions");
    let started = std::time::Instant::now();
    let recorder = args
        .rrd
        .as_deref()
        .map(|p| mumi_viz::Recorder::to_file("mumi_ingest", p))
        .transpose()?;
    let mut rrd_error = None;
    let mut recorded: Vec<String> = Vec::new();
    let sync_limit_ms = cfg.quality.limit(mumi_catalog::Metric::SyncMax);
    let mut observe = |p: &mumi_ingest::Processed| {
        if let (Some(rec), None) = (&recorder, &rrd_error) {
            let logged = view(p, sync_limit_ms)
                .map_err(anyhow::Error::from)
                .and_then(|v| Ok(mumi_viz::log_ingest(rec, &v).map(|()| v.name)?));
            match logged {
                Ok(name) => recorded.push(name),
                Err(e) => rrd_error = Some(e.context("writing the ingest recording")),
            }
        }
    };
    // Each verdict as its session lands (above the bar on a terminal, line by line into a
    // pipe or a log), not all at the end.
    let mut accepted = 0;
    let mut say = |p: &mumi_ingest::Processed| {
        let line = if p.accepted() {
            accepted += 1;
            format!(
                "accepted  {}  {:>4} frames  {}",
                p.session_id,
                p.frames.len(),
                p.source.display()
            )
        } else {
            format!(
                "rejected  {}  {:>4} frames  {}  [{}]",
                p.session_id,
                p.frames.len(),
                p.source.display(),
                p.reject_reasons.join(", ")
            )
        };
        bar.suspend(|| println!("{line}"));
    };
    let summary = mumi_ingest::ingest(
        &args.sources,
        args.shard,
        &cfg,
        &catalog,
        &bar,
        &mut observe,
        &mut say,
    )?;
    if let Some(e) = rrd_error {
        return Err(e);
    }
    if let Some(rec) = &recorder {
        rec.blueprint(&mumi_viz::ingest_blueprint(&recorded))?;
        rec.flush()?;
    }
    bar.finish_and_clear();
    let r = &summary.recovered;
    if !r.is_empty() {
        println!(
            "recovered: {} orphan frame file(s), {} orphan label file(s) and {} stray file(s) a crashed writer left, cleared",
            r.orphans.len(),
            r.orphan_labels.len(),
            r.strays.len()
        );
    }
    for e in &summary.not_sessions {
        eprintln!("warning: {e}");
    }
    for s in &summary.skipped {
        println!("skipped   (already in the catalog)  {}", s.display());
    }
    if summary.other_shards > 0 {
        println!(
            "shard {}: {} session(s) left to the other shards",
            args.shard, summary.other_shards
        );
    }
    let versions = catalog.versions()?;
    let seconds = started.elapsed().as_secs_f64();
    let c = &summary.commits;
    println!(
        "{} session(s) found, {} written ({} accepted, {} rejected), {} skipped in {:.1} s; catalog {} at sessions v{}, frames v{}; {} commit(s), {} retried, {:.1} s waiting for the writer lock",
        summary.found,
        summary.written.len(),
        accepted,
        summary.written.len() - accepted,
        summary.skipped.len(),
        seconds,
        catalog.root().display(),
        versions.sessions,
        versions.frames,
        c.commits,
        c.retries,
        c.lock_wait_s,
    );
    if let Some(path) = &args.summary_json {
        let json = IngestSummaryJson {
            found: summary.found,
            written: summary.written.len(),
            accepted,
            skipped: summary.skipped.len(),
            other_shards: summary.other_shards,
            frames: summary.written.iter().map(|p| p.frames.len()).sum(),
            seconds,
            commits: summary.commits,
        };
        std::fs::write(path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {path:?}"))?;
    }
    if summary.found == 0 {
        anyhow::bail!("no sessions under {:?}", args.sources);
    }
    Ok(())
}
