//! What a crashed ingest can leave: frames committed without their sessions row. mumi's
//! reads never show them (a frame is visible only with its `(session_id, ingest_id)` row),
//! but outside Delta readers (Python `deltalake`, Polars, DuckDB) see every committed file.
//! [`Catalog::orphan_frames`] finds them; [`Catalog::remove_orphan_frames`] removes their
//! files from the table in one Delta commit (the files stay on disk for time travel until a
//! vacuum).

use std::collections::HashSet;
use std::path::PathBuf;

use deltalake_core::kernel::Action;
use deltalake_core::kernel::transaction::CommitBuilder;
use deltalake_core::protocol::DeltaOperation;
use polars::prelude::*;

use crate::catalog::{Catalog, Version, delta, partition_of};
use crate::read::Columns;
use crate::schema::sessions_spec;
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

impl Catalog {
    /// The `frames` files no sessions row makes visible, as of the newest versions.
    pub fn orphan_frames(&self) -> Result<Vec<OrphanFile>> {
        let sessions = self.read_table(
            "sessions",
            &sessions_spec(),
            None,
            Some(&["session_id", "ingest_id"]),
        )?;
        // An empty table reads with untyped columns: nothing is committed then.
        let mut committed: HashSet<(String, String)> = HashSet::new();
        if sessions.height() > 0 {
            let cols = Columns::new(&sessions, "sessions");
            committed.extend(
                cols.strs("session_id")?
                    .into_iter()
                    .zip(cols.strs("ingest_id")?),
            );
        }
        let (files, _) = self.rt.block_on(self.files("frames", None))?;
        let mut out = Vec::new();
        for path in files {
            let session_id = partition_of(&path, "session_id").unwrap_or_default();
            let pe = |source| Error::Polars {
                source,
                path: path.clone(),
            };
            let file = std::fs::File::open(&path).map_err(|source| Error::Io {
                source,
                path: path.clone(),
            })?;
            let df = ParquetReader::new(file)
                .with_columns(Some(vec!["ingest_id".into()]))
                .finish()
                .map_err(pe)?;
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
        let table_dir = self.root().join("frames");
        let version = self.rt.block_on(async {
            let err = delta("frames", self.root());
            let table = self.load("frames", None).await?;
            let snapshot = table.snapshot().map_err(&err)?;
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
                    table.log_store(),
                    DeltaOperation::Delete {
                        predicate: Some(
                            "frames without their sessions row (mumi catalog fsck --repair)".into(),
                        ),
                    },
                )
                .await
                .map_err(&err)?;
            Ok::<_, Error>(commit.version())
        })?;
        Ok(Some((version as Version, orphans)))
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
            },
            frames: (0..frames).map(frame).collect(),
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
            .map(|i| frame(i).values("ghost", "crashed"))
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
    }
}
