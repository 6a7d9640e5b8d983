//! `mumi bench ingest`: ingest throughput of N concurrent shard workers into one catalog.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, bail};

use super::ingest::IngestSummaryJson;

#[derive(Debug, clap::Args)]
pub struct IngestBenchArgs {
    /// Where the benchmark's catalogs go: a folder or `s3://BUCKET/PREFIX`. Each worker count
    /// ingests into a fresh catalog under it, `w{N}-{stamp}`, left there for inspection.
    #[arg(long)]
    catalog: PathBuf,
    /// Worker counts to measure, one after the other; each runs `mumi ingest --shard i/N` as
    /// N processes at once, as a Slurm array or a Kubernetes indexed Job would.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    workers: Vec<usize>,
    /// Rig configuration TOML passed to every worker. Default: built-in defaults.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Sessions or folders of sessions, the same for every worker count.
    #[arg(required = true)]
    sources: Vec<PathBuf>,
}

/// One worker count's measurement.
#[derive(Debug, serde::Serialize)]
struct Row {
    workers: usize,
    /// The catalog it wrote.
    catalog: String,
    /// Wall time from the first worker's start to the last one's exit, s.
    wall_s: f64,
    /// Sessions written by all workers together (each exactly once, checked).
    sessions: usize,
    frames: usize,
    sessions_per_s: f64,
    frames_per_s: f64,
    /// Delta commits, commits retried after a concurrent writer, writer-lock wait (s),
    /// summed over the workers.
    commits: mumi_catalog::CommitStats,
}

/// The root of one worker count's catalog under `base` (a folder or a URL).
fn catalog_under(base: &Path, name: &str) -> PathBuf {
    let base = base.to_string_lossy();
    PathBuf::from(format!("{}/{name}", base.trim_end_matches('/')))
}

fn measure(a: &IngestBenchArgs, workers: usize, logs: &Path, stamp: &str) -> anyhow::Result<Row> {
    let exe = std::env::current_exe().context("finding the mumi binary")?;
    let root = catalog_under(&a.catalog, &format!("w{workers}-{stamp}"));
    let started = Instant::now();
    let mut children = Vec::new();
    for i in 0..workers {
        let summary = logs.join(format!("w{workers}-{i}.json"));
        let log = logs.join(format!("w{workers}-{i}.log"));
        let mut cmd = Command::new(&exe);
        cmd.arg("ingest")
            .arg("--catalog")
            .arg(&root)
            .arg("--shard")
            .arg(format!("{i}/{workers}"))
            .arg("--summary-json")
            .arg(&summary);
        if let Some(rig) = &a.rig {
            cmd.arg("--rig").arg(rig);
        }
        let out = std::fs::File::create(&log).with_context(|| format!("creating {log:?}"))?;
        let child = cmd
            .args(&a.sources)
            .stdin(Stdio::null())
            .stdout(out.try_clone()?)
            .stderr(out)
            .spawn()
            .with_context(|| format!("starting worker {i}/{workers}"))?;
        children.push((child, summary, log));
    }
    let mut row = Row {
        workers,
        catalog: root.display().to_string(),
        wall_s: 0.0,
        sessions: 0,
        frames: 0,
        sessions_per_s: 0.0,
        frames_per_s: 0.0,
        commits: mumi_catalog::CommitStats::default(),
    };
    let mut failed = Vec::new();
    let mut summaries = Vec::new();
    for (i, (mut child, summary, log)) in children.into_iter().enumerate() {
        let status = child.wait()?;
        if !status.success() {
            let text = std::fs::read_to_string(&log).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(5).collect();
            failed.push(format!(
                "worker {i}/{workers} {status} ({}): {}",
                log.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
            ));
            continue;
        }
        let text =
            std::fs::read_to_string(&summary).with_context(|| format!("reading {summary:?}"))?;
        summaries.push(serde_json::from_str::<IngestSummaryJson>(&text)?);
    }
    row.wall_s = started.elapsed().as_secs_f64();
    if !failed.is_empty() {
        bail!("{}", failed.join("\n"));
    }
    for s in &summaries {
        row.sessions += s.written;
        row.frames += s.frames;
        row.commits.add(&s.commits);
    }
    // Every session once between the workers, as the catalog itself holds them.
    let found = summaries.first().map_or(0, |s| s.found);
    let stored = mumi_catalog::Catalog::open_existing(&root)?
        .session_ids(&mumi_catalog::At::Latest)?
        .len();
    if row.sessions != found || stored != found {
        bail!(
            "{workers} worker(s) wrote {} session(s), the catalog holds {stored}, {found} were found",
            row.sessions
        );
    }
    row.sessions_per_s = row.sessions as f64 / row.wall_s;
    row.frames_per_s = row.frames as f64 / row.wall_s;
    Ok(row)
}

pub fn run(a: IngestBenchArgs) -> anyhow::Result<()> {
    if a.workers.is_empty() || a.workers.contains(&0) {
        bail!("--workers must list positive counts");
    }
    if let Some(missing) = a.sources.iter().find(|s| !s.exists()) {
        bail!("source {missing:?} does not exist");
    }
    let stamp = format!("{:x}", mumi_catalog::now_ms());
    // The workers' logs and summaries, kept for a look at a slow or failed worker.
    let logs = std::env::temp_dir().join(format!("mumi-bench-ingest-{stamp}"));
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {logs:?}"))?;
    let mut rows = Vec::new();
    for &n in &a.workers {
        let row = measure(&a, n, &logs, &stamp)?;
        if !a.json {
            println!(
                "{} worker(s): {} sessions ({} frames) in {:.1} s = {:.2} sessions/s, {:.0} frames/s; \
                 {} commits, {} retried, {:.1} s waiting for the writer lock (all workers); {}",
                row.workers,
                row.sessions,
                row.frames,
                row.wall_s,
                row.sessions_per_s,
                row.frames_per_s,
                row.commits.commits,
                row.commits.retries,
                row.commits.lock_wait_s,
                row.catalog
            );
        }
        rows.push(row);
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    Ok(())
}
