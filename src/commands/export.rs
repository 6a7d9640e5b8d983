use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;
use mumi_catalog::Catalog;

/// Take a catalog snapshot's label set out of mumi in another tool's format.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    format: Format,
}

#[derive(Debug, Subcommand)]
enum Format {
    /// A LeRobot v3.0 dataset (meta/info.json, stats, tasks, episodes, data Parquet, an MP4
    /// per episode and camera): one episode per labelled session, the label set's states,
    /// motion histories and actions as named float32 features at the grid rate. Load it with
    /// `LeRobotDataset(repo_id, root=OUT)`.
    Lerobot {
        /// Catalog root: a folder or `s3://BUCKET/PREFIX`.
        #[arg(long)]
        catalog: PathBuf,
        /// The snapshot that pins the label set.
        #[arg(long)]
        snapshot: String,
        /// The label set to export.
        #[arg(long)]
        labels: String,
        /// The dataset folder (new or empty).
        #[arg(long)]
        out: PathBuf,
        /// `info.json`'s robot_type.
        #[arg(long, default_value = "mobile_umi")]
        robot_type: String,
    },
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.format {
        Format::Lerobot {
            catalog,
            snapshot,
            labels,
            out,
            robot_type,
        } => {
            let cat = Catalog::open_existing(&catalog)
                .with_context(|| format!("opening catalog {catalog:?}"))?;
            let bar = super::progress::bar("export", "episodes");
            let opts = mumi_export::LeRobotOptions {
                robot_type,
                ..mumi_export::LeRobotOptions::default()
            };
            let started = std::time::Instant::now();
            let done =
                mumi_export::export_lerobot(&cat, &snapshot, &labels, &out, &opts, &mut |i, n| {
                    bar.set_length(n as u64);
                    bar.set_position(i as u64);
                })?;
            bar.finish_and_clear();
            println!(
                "LeRobot v3.0 dataset in {}: {} episodes, {} frames at {} Hz, tasks {:?}; {:.1} MB in {:.1} s",
                done.out.display(),
                done.episodes,
                done.frames,
                done.fps,
                done.tasks,
                done.bytes as f64 / 1e6,
                started.elapsed().as_secs_f64()
            );
            Ok(())
        }
    }
}
