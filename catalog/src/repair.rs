//! What a crashed writer can leave, and its repair (`mumi catalog fsck [--repair]`).
//!
//! - **Orphan frames**: frames committed without their sessions row (an ingest killed between
//!   its two commits). mumi's reads never show them (a frame is visible only with its
//!   `(session_id, ingest_id)` row), but outside Delta readers (Python `deltalake`, Polars,
//!   DuckDB) see every committed file. [`Catalog::orphan_frames`] finds them;
//!   [`Catalog::remove_orphan_frames`] removes their files from the table in one Delta commit
//!   (the files stay on disk: the versions before the repair, which snapshots may pin, still
//!   read them).
//! - **Orphan label rows**: `labels` rows committed without their set's `label_sets` row (a
//!   `mumi label` killed between its two commits). mumi shows a set only with that row, but
//!   outside readers that skip the join see the rows. [`Catalog::orphan_labels`] finds them;
//!   [`Catalog::remove_orphan_labels`] removes their files in one commit, as for frames; the
//!   next build of any set recovers first.
//! - **Stray files**: data files in a table's folder that no commit of its log names (a writer
//!   killed after writing its Parquet files and before its commit, or one whose commit
//!   failed). No reader ever sees them; they take space. [`Catalog::stray_files`] finds them;
//!   [`Catalog::remove_stray_files`] deletes them under every writer lock, so no writer is
//!   between its files and its commit. Files that a commit removed stay: older versions read
//!   them.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use deltalake_core::kernel::Action;
use deltalake_core::kernel::transaction::CommitBuilder;
use deltalake_core::protocol::DeltaOperation;
use polars::prelude::*;

use crate::catalog::{Catalog, Version, delta, partition_of};
use crate::read::Columns;
use crate::schema::{TableSpec, label_sets_spec, sessions_spec};
use crate::store::Location;
use crate::{Error, Result};

/// A data file of `frames` whose every row belongs to an ingest that never committed its
/// sessions row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OrphanFile {
    /// The file.
    pub path: PathBuf,
    /// Its session.
    pub session_id: String,
    /// The ingest that wrote it.
    pub ingest_id: String,
    /// Its frames.
    pub rows: usize,
}

/// A data file of `labels` whose rows belong to a label-set build that never committed its
/// `label_sets` row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OrphanLabelFile {
    /// The file.
    pub path: PathBuf,
    /// Its label set.
    pub label_set: String,
    /// The build that wrote it.
    pub build_id: String,
    /// Its rows.
    pub rows: usize,
}

/// A file in a table's folder that no commit of the table's Delta log names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StrayFile {
    /// The table (`sessions`, `frames`, `labels`, `label_sets`, `snapshots`).
    pub table: &'static str,
    /// The file.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
}

/// The catalog's Delta tables.
const TABLES: [&str; 5] = ["sessions", "frames", "labels", "label_sets", "snapshots"];

/// Every data file any commit of a table's log adds, removes or names as change data: the
/// paths relative to the table folder, percent-decoded as the log encodes them. A commit file
/// that cannot be read or parsed is an error naming it (deciding what is stray without it
/// could delete committed data).
fn logged_files(
    location: &Location,
    rt: &tokio::runtime::Runtime,
    table: &str,
    log_files: &[(PathBuf, u64)],
    table_dir: &Path,
) -> Result<HashSet<PathBuf>> {
    let mut out = HashSet::new();
    for (name, _) in log_files {
        if name.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let path = table_dir.join("_delta_log").join(name);
        let rel = format!("{table}/_delta_log/{}", name.to_string_lossy());
        let bytes = rt.block_on(location.read_rel(&rel))?;
        let text = String::from_utf8_lossy(&bytes);
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let action: serde_json::Value =
                serde_json::from_str(line).map_err(|e| Error::DeltaLog {
                    reason: e.to_string(),
                    path: path.clone(),
                })?;
            for kind in ["add", "remove", "cdc"] {
                if let Some(p) = action
                    .get(kind)
                    .and_then(|a| a.get("path"))
                    .and_then(|p| p.as_str())
                {
                    let decoded = percent_encoding::percent_decode_str(p).decode_utf8_lossy();
                    out.insert(PathBuf::from(decoded.as_ref()));
                }
            }
        }
    }
    Ok(out)
}

/// Column `name` of the Parquet data file at `path`; `None` when the file has no such
/// column (written before the table gained it).
fn file_column(catalog: &Catalog, path: &Path, name: &str) -> Result<Option<DataFrame>> {
    let pe = |source| Error::Polars {
        source,
        path: path.to_path_buf(),
    };
    let bytes = catalog
        .rt
        .block_on(catalog.location.read_columns(path, Some(&[name])))?;
    let mut reader = ParquetReader::new(std::io::Cursor::new(bytes));
    if !reader.schema().map_err(pe)?.contains(name) {
        return Ok(None);
    }
    let df = reader
        .with_columns(Some(vec![name.into()]))
        .finish()
        .map_err(pe)?;
    Ok(Some(df))
}

/// What [`Catalog::recover`] cleared.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recovered {
    /// Orphan frame files removed from the `frames` table (in one commit).
    pub orphans: Vec<OrphanFile>,
    /// Orphan label files removed from the `labels` table (in one commit).
    pub orphan_labels: Vec<OrphanLabelFile>,
    /// Stray files deleted.
    pub strays: Vec<StrayFile>,
}

impl Recovered {
    /// Whether anything was cleared.
    pub fn is_empty(&self) -> bool {
        self.orphans.is_empty() && self.orphan_labels.is_empty() && self.strays.is_empty()
    }
}

impl Catalog {
    /// Clears what writers that died left (orphan frames and labels, stray files), as a database
    /// recovers on open; every ingest begins with it, so a retry after a crash lands once
    /// and leaves nothing an outside reader could see twice. Each part runs under the writer
    /// locks, so only dead writers' leftovers are touched.
    pub fn recover(&self) -> Result<Recovered> {
        let orphans = self
            .remove_orphan_frames()?
            .map(|(_, o)| o)
            .unwrap_or_default();
        let orphan_labels = self
            .remove_orphan_labels()?
            .map(|(_, o)| o)
            .unwrap_or_default();
        let strays = self.remove_stray_files()?;
        Ok(Recovered {
            orphans,
            orphan_labels,
            strays,
        })
    }

    /// The data files of every table that no commit of its log names, sorted by path. A
    /// table whose log holds a checkpoint also counts the files of its newest version.
    pub fn stray_files(&self) -> Result<Vec<StrayFile>> {
        let mut out = Vec::new();
        for table in TABLES {
            let dir = self.root().join(table);
            let all = match self.rt.block_on(self.location.list(table)) {
                Ok(all) => all,
                // No folder: no table.
                Err(Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
                    continue;
                }
                Err(e) => return Err(e),
            };
            let (log, files): (Vec<_>, Vec<_>) = all
                .into_iter()
                .partition(|(rel, _)| rel.starts_with("_delta_log"));
            let log: Vec<(PathBuf, u64)> = log
                .into_iter()
                .filter_map(|(rel, n)| {
                    Some((rel.strip_prefix("_delta_log").ok()?.to_path_buf(), n))
                })
                .collect();
            if log.is_empty() {
                continue;
            }
            let mut logged = logged_files(&self.location, &self.rt, table, &log, &dir)?;
            let checkpointed = log
                .iter()
                .any(|(name, _)| name.to_string_lossy().contains(".checkpoint"));
            if checkpointed {
                let (files, _) = self.rt.block_on(self.files(table, None))?;
                logged.extend(
                    files
                        .into_iter()
                        .filter_map(|f| f.strip_prefix(&dir).ok().map(Path::to_path_buf)),
                );
            }
            out.extend(
                files
                    .into_iter()
                    .filter(|(rel, _)| !logged.contains(rel))
                    .map(|(rel, bytes)| StrayFile {
                        table,
                        path: dir.join(rel),
                        bytes,
                    }),
            );
        }
        out.sort_by(|a, b| a.path.cmp(&b.path));
        Ok(out)
    }

    /// Deletes the stray files; returns them. They are found again under every writer lock
    /// (sessions, labels, snapshots: each writer holds its lock from its first file to its
    /// commit), so a writer in flight never loses a file it is about to commit.
    pub fn remove_stray_files(&self) -> Result<Vec<StrayFile>> {
        let _locks = [
            self.writer_lock("sessions")?,
            self.writer_lock("labels")?,
            self.writer_lock("snapshots")?,
        ];
        let strays = self.stray_files()?;
        for s in &strays {
            self.rt.block_on(self.location.remove(&s.path))?;
        }
        Ok(strays)
    }

    /// The `frames` files no sessions row makes visible, as of the newest versions.
    pub fn orphan_frames(&self) -> Result<Vec<OrphanFile>> {
        let committed = self.pairs("sessions", &sessions_spec(), ["session_id", "ingest_id"])?;
        let (files, _) = self.rt.block_on(self.files("frames", None))?;
        let mut out = Vec::new();
        for path in files {
            let session_id = partition_of(&path, "session_id").unwrap_or_default();
            let Some(df) = file_column(self, &path, "ingest_id")? else {
                continue;
            };
            let ids = Columns::new(&df, "frames").strs("ingest_id")?;
            let visible = ids
                .iter()
                .any(|id| committed.contains(&(session_id.clone(), id.clone())));
            if !visible && !ids.is_empty() {
                out.push(OrphanFile {
                    path,
                    session_id,
                    ingest_id: ids[0].clone(),
                    rows: ids.len(),
                });
            }
        }
        Ok(out)
    }

    /// The `(a, b)` values of two string columns of `table` at its newest version (none for
    /// an empty table, which reads with untyped columns).
    fn pairs(
        &self,
        table: &'static str,
        spec: &TableSpec,
        [a, b]: [&str; 2],
    ) -> Result<HashSet<(String, String)>> {
        let df = self.read_table(table, spec, None, Some(&[a, b]))?;
        if df.height() == 0 {
            return Ok(HashSet::new());
        }
        let cols = Columns::new(&df, table);
        Ok(cols.strs(a)?.into_iter().zip(cols.strs(b)?).collect())
    }

    /// Removes the orphan frame files from the `frames` table in one commit; returns its
    /// version (`None`: nothing to remove). The orphans are found again under the sessions
    /// writer lock, which an ingest holds from its frames commit to its sessions commit, so
    /// an ingest in flight never loses its frames.
    pub fn remove_orphan_frames(&self) -> Result<Option<(Version, Vec<OrphanFile>)>> {
        let _lock = self.writer_lock("sessions")?;
        let orphans = self.orphan_frames()?;
        if orphans.is_empty() {
            return Ok(None);
        }
        let wanted: HashSet<&PathBuf> = orphans.iter().map(|o| &o.path).collect();
        let version = self.remove_files(
            "frames",
            &wanted,
            "frames without their sessions row (mumi catalog fsck --repair)",
        )?;
        Ok(Some((version, orphans)))
    }

    /// The `labels` files of builds that never committed their `label_sets` row, as of the
    /// newest versions. Rows written before `label_sets` existed (a null `build_id`) are
    /// visible as they are: never orphans.
    pub fn orphan_labels(&self) -> Result<Vec<OrphanLabelFile>> {
        let committed = self.pairs("label_sets", &label_sets_spec(), ["label_set", "build_id"])?;
        let (files, _) = self.rt.block_on(self.files("labels", None))?;
        let mut out = Vec::new();
        for path in files {
            let label_set = partition_of(&path, "label_set").unwrap_or_default();
            // A file written before `build_id` existed is a legacy set's: visible.
            let Some(df) = file_column(self, &path, "build_id")? else {
                continue;
            };
            let builds = Columns::new(&df, "labels").opt_strs("build_id")?;
            let visible = builds.iter().any(|b| match b {
                None => true,
                Some(b) => committed.contains(&(label_set.clone(), b.clone())),
            });
            if let (false, Some(Some(build_id))) = (visible, builds.first()) {
                out.push(OrphanLabelFile {
                    path,
                    label_set,
                    build_id: build_id.clone(),
                    rows: builds.len(),
                });
            }
        }
        Ok(out)
    }

    /// Removes the orphan label files from the `labels` table in one commit; returns its
    /// version (`None`: nothing to remove). Under the labels writer lock, which a build holds
    /// from its rows commit to its `label_sets` commit, so a build in flight loses nothing.
    pub fn remove_orphan_labels(&self) -> Result<Option<(Version, Vec<OrphanLabelFile>)>> {
        let _lock = self.writer_lock("labels")?;
        let orphans = self.orphan_labels()?;
        if orphans.is_empty() {
            return Ok(None);
        }
        let wanted: HashSet<&PathBuf> = orphans.iter().map(|o| &o.path).collect();
        let version = self.remove_files(
            "labels",
            &wanted,
            "label rows without their label_sets row (mumi catalog fsck --repair)",
        )?;
        Ok(Some((version, orphans)))
    }

    /// Removes `wanted` (absolute paths of data files) from `table` in one Delta commit
    /// saying `why`; returns its version. The files stay on disk: older versions read them.
    fn remove_files(
        &self,
        table: &'static str,
        wanted: &HashSet<&PathBuf>,
        why: &str,
    ) -> Result<Version> {
        let table_dir = self.root().join(table);
        let version = self.rt.block_on(async {
            let err = delta(table, self.root());
            let t = self.load(table, None).await?;
            let snapshot = t.snapshot().map_err(&err)?;
            let removes: Vec<Action> = snapshot
                .log_data()
                .into_iter()
                .filter(|f| wanted.contains(&table_dir.join(&*f.path())))
                .map(|f| Action::Remove(f.remove_action(true)))
                .collect();
            let commit = CommitBuilder::default()
                .with_actions(removes)
                .build(
                    Some(snapshot),
                    t.log_store(),
                    DeltaOperation::Delete {
                        predicate: Some(why.into()),
                    },
                )
                .await
                .map_err(&err)?;
            Ok::<_, Error>(commit.version())
        })?;
        Ok(version as Version)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalog::At;
    use crate::records::{FrameRecord, SessionBatch, SessionRecord};
    use crate::schema::frames_spec;

    fn frame(i: usize) -> FrameRecord {
        FrameRecord {
            frame_index: i as i32,
            t_ns: i as i64 * 100_000_000,
            chest: [0.0, 0.0, 1.3, 1.0, 0.0, 0.0, 0.0],
            hand: [0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0],
            rel: [0.1, 0.2, 0.4, 1.0, 0.0, 0.0, 0.0],
            base: [0.0, 0.0, 0.0],
            gripper: 0.5,
            chest_jpeg: vec![0xff, 0xd8],
            hand_jpeg: vec![0xff, 0xd8],
            chest_image_dt_ms: 1.0,
            hand_image_dt_ms: 1.0,
        }
    }

    fn session(id: &str, frames: usize) -> SessionBatch {
        let mut quality = crate::Quality::default();
        quality.set(crate::Metric::Duration, 1.0);
        SessionBatch {
            session: SessionRecord {
                session_id: id.into(),
                source: format!("/data/{id}.mcap"),
                task: "turn_off_the_light".into(),
                operator: "op".into(),
                accepted: true,
                reject_reasons: vec![],
                quality,
                gripper_calibration_m: [0.1, 0.03],
                ingest_version: "test".into(),
                ingest_id: "good".into(),
                ingested_at_ms: 1,
                task_segment_ns: None,
                scene: None,
                grid_period_ns: None,
                quality_limits: None,
                focal_length_px: None,
            },
            frames: (0..frames).map(frame).collect(),
            images: None,
        }
    }

    /// An ingest killed between its frames commit and its sessions commit leaves frames
    /// that outside readers see; the repair finds exactly those and removes them in one
    /// commit, leaving every visible session whole.
    #[test]
    fn orphan_frames_are_found_and_removed_and_nothing_else_is() {
        let dir = tempfile::tempdir().unwrap();
        let cat = Catalog::open(dir.path()).unwrap();
        cat.append(&[session("kept", 3)]).unwrap();
        let crashed: Vec<_> = (0..4)
            .map(|i| frame(i).values("ghost", "crashed", true))
            .collect();
        cat.rt
            .block_on(cat.append_rows(&frames_spec(), &crashed, "test"))
            .unwrap();
        let raw = |cat: &Catalog| {
            cat.read_table("frames", &frames_spec(), None, Some(&["frame_index"]))
                .unwrap()
                .height()
        };
        assert_eq!(raw(&cat), 7, "an outside reader sees the orphans");
        assert_eq!(cat.frames(&At::Latest, None, false).unwrap().height(), 3);
        let orphans = cat.orphan_frames().unwrap();
        assert_eq!(orphans.len(), 1);
        assert_eq!(
            (
                orphans[0].session_id.as_str(),
                orphans[0].ingest_id.as_str(),
                orphans[0].rows
            ),
            ("ghost", "crashed", 4)
        );
        let before = cat.versions().unwrap().frames;
        let (v, removed) = cat.remove_orphan_frames().unwrap().unwrap();
        assert_eq!((v, removed.len()), (before + 1, 1));
        assert_eq!(raw(&cat), 3);
        assert!(cat.orphan_frames().unwrap().is_empty());
        assert!(cat.remove_orphan_frames().unwrap().is_none());
        assert_eq!(
            cat.frame_records(&At::Latest, "kept", false).unwrap().len(),
            3
        );
        // The removed file stays on disk for the versions before the repair: not stray.
        assert!(cat.stray_files().unwrap().is_empty());
    }

    /// Files a writer left without committing (a kill between its Parquet files and its
    /// commit) are found in every table, partition folders included, and deleted; committed
    /// files, removed ones included, and the log stay.
    #[test]
    fn stray_files_are_found_and_deleted_and_committed_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        let cat = Catalog::open(dir.path()).unwrap();
        cat.append(&[session("kept", 3), session("other", 2)])
            .unwrap();
        cat.create_snapshot("v1").unwrap();
        assert_eq!(cat.stray_files().unwrap(), vec![]);
        let committed = cat.frames(&At::Latest, None, false).unwrap().height();
        let stray = [
            dir.path()
                .join("frames/session_id=kept/part-00000-dead-c000.snappy.parquet"),
            dir.path()
                .join("frames/session_id=ghost/part-00000-dead-c000.snappy.parquet"),
            dir.path()
                .join("sessions/part-00000-dead-c000.snappy.parquet"),
        ];
        for (i, p) in stray.iter().enumerate() {
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, vec![0u8; 10 + i]).unwrap();
        }
        let found = cat.stray_files().unwrap();
        let mut want: Vec<PathBuf> = stray.to_vec();
        want.sort();
        assert_eq!(
            found.iter().map(|s| s.path.clone()).collect::<Vec<_>>(),
            want
        );
        assert_eq!(found.iter().map(|s| s.bytes).sum::<u64>(), 10 + 11 + 12);
        assert_eq!(found[0].table, "frames");
        let removed = cat.remove_stray_files().unwrap();
        assert_eq!(removed, found);
        assert!(stray.iter().all(|p| !p.exists()));
        assert!(cat.stray_files().unwrap().is_empty());
        assert_eq!(
            cat.frames(&At::Latest, None, false).unwrap().height(),
            committed
        );
        assert_eq!(
            cat.frames(&At::Snapshot("v1".into()), None, false)
                .unwrap()
                .height(),
            committed
        );
    }
}
