use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;
use mumi_catalog::{At, Catalog, DataFrame, SessionFilter};
use polars::prelude::*;

/// Browse the catalog and manage snapshots.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Catalog root: a folder or `s3://BUCKET/PREFIX`.
    #[arg(long, global = true, default_value = "catalog")]
    catalog: PathBuf,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List sessions: id, task, verdict, length, reasons.
    Ls {
        /// Only accepted sessions.
        #[arg(long, conflicts_with = "rejected")]
        accepted: bool,
        /// Only rejected sessions.
        #[arg(long)]
        rejected: bool,
        /// Only sessions of this task.
        #[arg(long)]
        task: Option<String>,
        /// Read the catalog as a snapshot pinned it.
        #[arg(long)]
        snapshot: Option<String>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Show one session: every metric, and a summary of its frames.
    Show {
        /// Session id (a unique prefix is enough).
        session: String,
        /// Read the catalog as a snapshot pinned it.
        #[arg(long)]
        snapshot: Option<String>,
        /// Print JSON instead of tables.
        #[arg(long)]
        json: bool,
    },
    /// Write the data-quality report: one self-contained HTML page.
    Report {
        /// The HTML file to write.
        #[arg(long)]
        out: PathBuf,
        /// Rig configuration giving the limits of sessions ingested before the catalog stored
        /// them (every session since is shown against the limits it was judged by). Default:
        /// built-in defaults.
        #[arg(long)]
        rig: Option<PathBuf>,
        /// Report the catalog as a snapshot pinned it.
        #[arg(long)]
        snapshot: Option<String>,
    },
    /// List the label sets (built with `mumi label`): name, hand frame, the snapshot each was
    /// built from, sessions and frames.
    Labels {
        /// Read the catalog as a snapshot pinned it.
        #[arg(long)]
        snapshot: Option<String>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Check the tables for what a crashed writer leaves: frames committed without their
    /// sessions row and label rows committed without their `label_sets` row (mumi never
    /// shows them; outside Delta readers do), and stray files no commit names (no reader
    /// sees them; they take space). Without --repair a dry run: nothing changes.
    ///
    /// With --repair, remove the orphan frames and label rows (one commit per table) and
    /// delete the stray files (under the writer locks: a writer in flight keeps its files).
    Fsck {
        /// Remove what was found (otherwise only report it).
        #[arg(long)]
        repair: bool,
    },
    /// Named snapshots: the versions of every table bound to a name.
    Snapshot {
        #[command(subcommand)]
        command: SnapshotCommand,
    },
}

#[derive(Debug, Subcommand)]
enum SnapshotCommand {
    /// Bind the current version of every table to NAME (refuses an existing NAME).
    Create {
        /// The snapshot's name.
        name: String,
    },
    /// List snapshots: name, the table versions it pins, when it was made (UTC).
    Ls {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// A time in ms since the epoch as `2026-12-17 01:37:14 UTC`.
fn utc(ms: i64) -> String {
    chrono::DateTime::from_timestamp_millis(ms).map_or_else(
        || format!("{ms} ms"),
        |t| t.format("%Y-%m-%d %H:%M:%S UTC").to_string(),
    )
}

fn at(snapshot: &Option<String>) -> At {
    snapshot.clone().map_or(At::Latest, At::Snapshot)
}

/// A frame as JSON rows (JPEG columns never included).
fn json_rows(df: &DataFrame) -> serde_json::Value {
    let cols = df.columns();
    let rows: Vec<serde_json::Value> = (0..df.height())
        .map(|i| {
            let obj = cols
                .iter()
                .map(|c| {
                    let v = match c.get(i) {
                        Ok(AnyValue::Null) | Err(_) => serde_json::Value::Null,
                        Ok(AnyValue::Boolean(b)) => b.into(),
                        Ok(AnyValue::String(s)) => s.into(),
                        Ok(AnyValue::StringOwned(s)) => s.as_str().into(),
                        Ok(AnyValue::Int32(x)) => x.into(),
                        Ok(AnyValue::Int64(x)) => x.into(),
                        Ok(AnyValue::UInt32(x)) => x.into(),
                        Ok(AnyValue::Float64(x)) => serde_json::Number::from_f64(x)
                            .map_or(serde_json::Value::Null, Into::into),
                        Ok(AnyValue::List(s)) => s
                            .str()
                            .map(|ca| {
                                ca.iter()
                                    .map(|x| x.unwrap_or_default().into())
                                    .collect::<Vec<serde_json::Value>>()
                                    .into()
                            })
                            .unwrap_or(serde_json::Value::Null),
                        Ok(other) => other.to_string().into(),
                    };
                    (c.name().to_string(), v)
                })
                .collect::<serde_json::Map<_, _>>();
            serde_json::Value::Object(obj)
        })
        .collect();
    rows.into()
}

/// Prints a frame as an aligned plain-text table (lists joined with `; `).
fn print_table(df: &DataFrame) {
    let cols = df.columns();
    let cell = |c: &Column, i: usize| -> String {
        match c.get(i) {
            Ok(AnyValue::Null) | Err(_) => String::new(),
            Ok(AnyValue::String(s)) => s.to_owned(),
            Ok(AnyValue::StringOwned(s)) => s.to_string(),
            Ok(AnyValue::Float64(x)) => format!("{x:.2}"),
            Ok(AnyValue::List(s)) => s
                .str()
                .map(|ca| ca.iter().flatten().collect::<Vec<_>>().join("; "))
                .unwrap_or_default(),
            Ok(other) => other.to_string(),
        }
    };
    let table: Vec<Vec<String>> = (0..df.height())
        .map(|i| cols.iter().map(|c| cell(c, i)).collect())
        .collect();
    let widths: Vec<usize> = cols
        .iter()
        .enumerate()
        .map(|(j, c)| {
            table
                .iter()
                .map(|r| r[j].chars().count())
                .chain([c.name().len()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let line = |cells: Vec<String>| {
        cells
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:<w$}"))
            .collect::<Vec<_>>()
            .join("  ")
            .trim_end()
            .to_owned()
    };
    println!(
        "{}",
        line(cols.iter().map(|c| c.name().to_string()).collect())
    );
    for row in table {
        println!("{}", line(row));
    }
}

fn ls(catalog: &Catalog, at: &At, filter: &SessionFilter, json: bool) -> anyhow::Result<()> {
    let out = catalog.list_sessions(at, filter)?;
    if out.height() == 0 {
        println!("no sessions in {}", catalog.root().display());
    } else if json {
        println!("{}", serde_json::to_string_pretty(&json_rows(&out))?);
    } else {
        print_table(&out);
    }
    Ok(())
}

fn show(catalog: &Catalog, at: &At, session: &str, json: bool) -> anyhow::Result<()> {
    let o = catalog.session_overview(at, session, 10)?;
    if json {
        let out = serde_json::json!({
            "session": json_rows(&o.row).get(0).cloned().unwrap_or_default(),
            "frames": json_rows(&o.summary).get(0).cloned().unwrap_or_default(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    let names = o.row.get_column_names_owned();
    let values: Vec<String> = o
        .row
        .columns()
        .iter()
        .map(|c| c.get(0).map(|v| v.to_string()).unwrap_or_default())
        .collect();
    let kv = DataFrame::new_infer_height(vec![
        Column::new(
            "metric".into(),
            names.iter().map(|n| n.to_string()).collect::<Vec<_>>(),
        ),
        Column::new("value".into(), values),
    ])?;
    print_table(&kv);
    println!();
    print_table(&o.summary);
    println!();
    print_table(&o.head);
    Ok(())
}

/// One label set as `catalog labels` lists it.
#[derive(serde::Serialize)]
struct LabelSetRow {
    name: String,
    variant: String,
    /// The snapshot it was built from.
    snapshot: String,
    sessions: usize,
    frames: usize,
    valid_frames: usize,
    /// When it was built (UTC), where the catalog knows it.
    built_at: Option<String>,
}

fn labels(catalog: &Catalog, at: &At, json: bool) -> anyhow::Result<()> {
    let rows: Vec<LabelSetRow> = catalog
        .label_set_infos(at)?
        .into_iter()
        .map(|i| LabelSetRow {
            name: i.header.name,
            variant: i.header.variant,
            snapshot: i.header.snapshot,
            sessions: i.sessions,
            frames: i.frames,
            valid_frames: i.valid_frames,
            built_at: i.created_at_ms.map(utc),
        })
        .collect();
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    if rows.is_empty() {
        println!("no label sets in {}", catalog.root().display());
        return Ok(());
    }
    let column = |name: &str, f: &dyn Fn(&LabelSetRow) -> String| {
        Column::new(name.into(), rows.iter().map(f).collect::<Vec<String>>())
    };
    let table = DataFrame::new_infer_height(vec![
        column("name", &|r| r.name.clone()),
        column("variant", &|r| r.variant.clone()),
        column("built_from", &|r| r.snapshot.clone()),
        column("sessions", &|r| r.sessions.to_string()),
        column("frames", &|r| r.frames.to_string()),
        column("valid", &|r| r.valid_frames.to_string()),
        column("built_at", &|r| {
            r.built_at.clone().unwrap_or_else(|| "-".into())
        }),
    ])?;
    print_table(&table);
    Ok(())
}

fn fsck(catalog: &Catalog, repair: bool) -> anyhow::Result<()> {
    let say = |o: &mumi_catalog::OrphanFile| {
        println!(
            "orphan frames: session {} ingest {}: {} rows in {}",
            o.session_id,
            o.ingest_id,
            o.rows,
            o.path.display()
        );
    };
    let say_labels = |o: &mumi_catalog::OrphanLabelFile| {
        println!(
            "orphan label rows: label set {} build {}: {} rows in {}",
            o.label_set,
            o.build_id,
            o.rows,
            o.path.display()
        );
    };
    let say_stray = |s: &mumi_catalog::StrayFile| {
        println!(
            "stray file: table {}: {} bytes, {}",
            s.table,
            s.bytes,
            s.path.display()
        );
    };
    let bytes = |s: &[mumi_catalog::StrayFile]| s.iter().map(|s| s.bytes).sum::<u64>();
    let root = catalog.root().display();
    if repair {
        match catalog.remove_orphan_frames()? {
            None => println!("no orphan frames in {root}"),
            Some((version, removed)) => {
                removed.iter().for_each(say);
                println!(
                    "removed {} orphan file(s) from frames (version {version})",
                    removed.len()
                );
            }
        }
        match catalog.remove_orphan_labels()? {
            None => println!("no orphan label rows in {root}"),
            Some((version, removed)) => {
                removed.iter().for_each(say_labels);
                println!(
                    "removed {} orphan file(s) from labels (version {version})",
                    removed.len()
                );
            }
        }
        let strays = catalog.remove_stray_files()?;
        strays.iter().for_each(say_stray);
        match strays.len() {
            0 => println!("no stray files in {root}"),
            n => println!("deleted {n} stray file(s), {} bytes", bytes(&strays)),
        }
        return Ok(());
    }
    let orphans = catalog.orphan_frames()?;
    orphans.iter().for_each(say);
    let orphan_labels = catalog.orphan_labels()?;
    orphan_labels.iter().for_each(say_labels);
    let strays = catalog.stray_files()?;
    strays.iter().for_each(say_stray);
    let found = |n: usize, what: &str, fix: &str| match n {
        0 => println!("no {what} in {root}"),
        n => println!("{n} {what} file(s): `mumi catalog fsck --repair` {fix}"),
    };
    found(orphans.len(), "orphan frames", "removes them");
    found(orphan_labels.len(), "orphan label rows", "removes them");
    if strays.is_empty() {
        println!("no stray files in {root}");
    } else {
        println!(
            "{} stray file(s), {} bytes: `mumi catalog fsck --repair` deletes them",
            strays.len(),
            bytes(&strays)
        );
    }
    Ok(())
}

fn snapshot(catalog: &Catalog, command: SnapshotCommand) -> anyhow::Result<()> {
    match command {
        SnapshotCommand::Create { name } => {
            let s = catalog.create_snapshot(&name)?;
            println!(
                "snapshot {} = sessions v{}, frames v{}, labels v{}, label_sets v{}",
                s.name,
                s.versions.sessions,
                s.versions.frames,
                s.versions.labels.unwrap_or(0),
                s.versions.label_sets.unwrap_or(0)
            );
        }
        SnapshotCommand::Ls { json } => {
            let snaps = catalog.snapshots()?;
            if json {
                let rows: Vec<serde_json::Value> = snaps
                    .iter()
                    .map(|s| {
                        serde_json::json!({
                            "name": s.name,
                            "sessions_version": s.versions.sessions,
                            "frames_version": s.versions.frames,
                            "labels_version": s.versions.labels,
                            "label_sets_version": s.versions.label_sets,
                            "created_at_ms": s.created_at_ms,
                            "created_utc": utc(s.created_at_ms),
                        })
                    })
                    .collect();
                println!("{}", serde_json::to_string_pretty(&rows)?);
                return Ok(());
            }
            if snaps.is_empty() {
                println!("no snapshots in {}", catalog.root().display());
                return Ok(());
            }
            let col = |name: &str, v: Vec<String>| Column::new(name.into(), v);
            let table = DataFrame::new_infer_height(vec![
                col("name", snaps.iter().map(|s| s.name.clone()).collect()),
                col(
                    "sessions",
                    snaps
                        .iter()
                        .map(|s| format!("v{}", s.versions.sessions))
                        .collect(),
                ),
                col(
                    "frames",
                    snaps
                        .iter()
                        .map(|s| format!("v{}", s.versions.frames))
                        .collect(),
                ),
                col(
                    "labels",
                    snaps
                        .iter()
                        .map(|s| s.versions.labels.map_or("-".into(), |v| format!("v{v}")))
                        .collect(),
                ),
                col(
                    "label_sets",
                    snaps
                        .iter()
                        .map(|s| {
                            s.versions
                                .label_sets
                                .map_or("-".into(), |v| format!("v{v}"))
                        })
                        .collect(),
                ),
                col(
                    "created",
                    snaps.iter().map(|s| utc(s.created_at_ms)).collect(),
                ),
            ])?;
            print_table(&table);
        }
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = Catalog::open_existing(&args.catalog)
        .with_context(|| format!("opening catalog {:?}", args.catalog))?;
    match args.command {
        Command::Ls {
            accepted,
            rejected,
            task,
            snapshot,
            json,
        } => {
            let filter = SessionFilter {
                accepted,
                rejected,
                task,
            };
            ls(&catalog, &at(&snapshot), &filter, json)
        }
        Command::Show {
            session,
            snapshot,
            json,
        } => show(&catalog, &at(&snapshot), &session, json),
        Command::Report { out, rig, snapshot } => {
            let cfg = match &rig {
                Some(path) => mumi_ingest::IngestConfig::from_file(path)?,
                None => mumi_ingest::IngestConfig::default(),
            };
            let html = mumi_catalog::report(&catalog, &at(&snapshot), &cfg.quality.thresholds())?;
            std::fs::write(&out, html).with_context(|| format!("writing {out:?}"))?;
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::Labels { snapshot, json } => labels(&catalog, &at(&snapshot), json),
        Command::Fsck { repair } => fsck(&catalog, repair),
        Command::Snapshot { command } => snapshot(&catalog, command),
    }
}
