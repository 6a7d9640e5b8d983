//! `mumi label`: a label set from a pinned snapshot, written to the catalog's `labels` table.

use std::collections::HashMap;

use mumi_catalog::{At, Catalog, DataFrame, Value};
use mumi_kinematics::{Isometry3, Se2, Translation3, UnitQuaternion};
use nalgebra::Quaternion;

use crate::labels::{FrameInput, SessionLabels, Stats, Variant, label_session};

/// Version of the labeling, stored with every label.
pub const LABELING_VERSION: &str = concat!("mumi-labeling/", env!("CARGO_PKG_VERSION"));

/// Grid period of the frames, s (ingest's 10 Hz).
pub const DT_S: f64 = 0.1;

/// What can go wrong building labels.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The catalog failed (a snapshot that does not resolve, a taken name, I/O).
    #[error(transparent)]
    Catalog(#[from] mumi_catalog::Error),
    /// The snapshot holds no accepted session (of the task asked for).
    #[error("snapshot {snapshot:?} holds no accepted session{} to label", task.as_ref().map(|t| format!(" of task {t:?}")).unwrap_or_default())]
    NoAcceptedSessions {
        /// The snapshot.
        snapshot: String,
        /// The task asked for, if any.
        task: Option<String>,
    },
    /// A frames column that is missing or of the wrong type.
    #[error("frames column {column:?}: {reason}")]
    Column {
        /// The column.
        column: String,
        /// What is wrong.
        reason: String,
    },
}

/// What a label set holds.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelSetSummary {
    /// Its name.
    pub name: String,
    /// The hand frame.
    pub variant: Variant,
    /// The snapshot it was built from.
    pub snapshot: String,
    /// Sessions labelled (the snapshot's accepted ones).
    pub sessions: usize,
    /// Frames labelled.
    pub frames: usize,
    /// The 0.99-quantile over all sessions of the lateral base speed the projection dropped,
    /// m/s (the paper's protocol keeps it under 0.03).
    pub lateral_q99_mps: f64,
    /// Frames whose unknown gripper was filled from a neighbour.
    pub gripper_filled: usize,
    /// The normalisation statistics.
    pub stats: Stats,
    /// The `labels` table version after the write.
    pub labels_version: u64,
}

/// A session's id, its frames' (index, stamp) and its labels.
type Labelled = (String, Vec<(i32, i64)>, SessionLabels);

fn column_f64(df: &DataFrame, name: &str) -> Result<Vec<f64>, Error> {
    let err = |reason: String| Error::Column {
        column: name.into(),
        reason,
    };
    let c = df.column(name).map_err(|e| err(e.to_string()))?;
    let ca = c.f64().map_err(|e| err(e.to_string()))?;
    Ok(ca.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}

fn pose(df: &DataFrame, prefix: &str) -> Result<Vec<Isometry3<f64>>, Error> {
    let cols: Vec<Vec<f64>> = ["x", "y", "z", "qw", "qx", "qy", "qz"]
        .iter()
        .map(|c| column_f64(df, &format!("{prefix}_{c}")))
        .collect::<Result<_, _>>()?;
    Ok((0..df.height())
        .map(|i| {
            Isometry3::from_parts(
                Translation3::new(cols[0][i], cols[1][i], cols[2][i]),
                UnitQuaternion::from_quaternion(Quaternion::new(
                    cols[3][i], cols[4][i], cols[5][i], cols[6][i],
                )),
            )
        })
        .collect())
}

/// The task segment of every session whose record marks one: id → `[start, end]` ns.
fn task_segments(sessions: &DataFrame) -> Result<HashMap<String, [i64; 2]>, Error> {
    let mut out = HashMap::new();
    if sessions.height() == 0 {
        return Ok(out);
    }
    let col = |name: &str| {
        sessions.column(name).map_err(|e| Error::Column {
            column: name.into(),
            reason: e.to_string(),
        })
    };
    let ids = col("session_id")?.str().map_err(|e| Error::Column {
        column: "session_id".into(),
        reason: e.to_string(),
    })?;
    let ends = |name: &str| -> Result<Vec<Option<i64>>, Error> {
        // Catalogs written before the segments were stored have no such column: no segments.
        let Ok(c) = sessions.column(name) else {
            return Ok(vec![None; sessions.height()]);
        };
        Ok(c.i64()
            .map_err(|e| Error::Column {
                column: name.into(),
                reason: e.to_string(),
            })?
            .iter()
            .collect())
    };
    let (start, end) = (ends("task_start_ns")?, ends("task_end_ns")?);
    for (i, id) in ids.iter().enumerate() {
        if let (Some(id), Some(a), Some(b)) = (id, start[i], end[i]) {
            out.insert(id.to_owned(), [a, b]);
        }
    }
    Ok(out)
}

/// Builds label set `name` of `variant` from the accepted sessions of `snapshot` (of `task`
/// only, when given: the paper trains one network per task), each cut to its task segment
/// where its record marks one, writes it to the `labels` table in one commit, and returns
/// what it holds. Refuses a name that exists and a snapshot that does not resolve.
pub fn build_label_set(
    catalog: &Catalog,
    snapshot: &str,
    variant: Variant,
    name: &str,
    task: Option<&str>,
) -> Result<LabelSetSummary, Error> {
    let at = At::Snapshot(snapshot.to_owned());
    let pinned = catalog.snapshot(snapshot)?;
    if catalog.label_sets(&At::Latest)?.iter().any(|s| s == name) {
        return Err(mumi_catalog::Error::LabelSetExists { name: name.into() }.into());
    }
    let sessions = catalog.sessions(&at)?;
    let segments = task_segments(&sessions)?;
    let ids: Vec<String> = if sessions.height() == 0 {
        Vec::new()
    } else {
        let strs = |name: &str| -> Result<Vec<Option<String>>, Error> {
            let err = |e: mumi_catalog::PolarsError| Error::Column {
                column: name.into(),
                reason: e.to_string(),
            };
            Ok(sessions
                .column(name)
                .map_err(err)?
                .str()
                .map_err(err)?
                .iter()
                .map(|v| v.map(str::to_owned))
                .collect())
        };
        let err = |e: mumi_catalog::PolarsError| Error::Column {
            column: "accepted".into(),
            reason: e.to_string(),
        };
        let ok: Vec<bool> = sessions
            .column("accepted")
            .map_err(err)?
            .bool()
            .map_err(err)?
            .iter()
            .map(|a| a.unwrap_or(false))
            .collect();
        let (id, tasks) = (strs("session_id")?, strs("task")?);
        let mut v: Vec<String> = (0..sessions.height())
            .filter(|&i| ok[i] && task.is_none_or(|t| tasks[i].as_deref() == Some(t)))
            .filter_map(|i| id[i].clone())
            .collect();
        v.sort();
        v
    };
    if ids.is_empty() {
        return Err(Error::NoAcceptedSessions {
            snapshot: snapshot.into(),
            task: task.map(str::to_owned),
        });
    }

    let mut per_session: Vec<Labelled> = Vec::new();
    for id in &ids {
        let f = catalog.frames(&at, Some(id), false)?;
        let (chest_base, chest, rel, hand) = (
            (
                column_f64(&f, "base_x")?,
                column_f64(&f, "base_y")?,
                column_f64(&f, "base_yaw")?,
            ),
            pose(&f, "chest")?,
            pose(&f, "rel")?,
            pose(&f, "hand")?,
        );
        let gripper = column_f64(&f, "gripper")?;
        let idx: Vec<(i32, i64)> = {
            let fi = f
                .column("frame_index")
                .and_then(|c| c.i32().cloned())
                .map_err(|e| Error::Column {
                    column: "frame_index".into(),
                    reason: e.to_string(),
                })?;
            let t = f
                .column("t_ns")
                .and_then(|c| c.i64().cloned())
                .map_err(|e| Error::Column {
                    column: "t_ns".into(),
                    reason: e.to_string(),
                })?;
            fi.iter()
                .zip(t.iter())
                .map(|(a, b)| (a.unwrap_or(0), b.unwrap_or(0)))
                .collect()
        };
        // Only the task segment, where the session's record marks one.
        let keep: Vec<usize> = (0..f.height())
            .filter(|&i| {
                segments
                    .get(id)
                    .is_none_or(|&[a, b]| (a..=b).contains(&idx[i].1))
            })
            .collect();
        let inputs: Vec<FrameInput> = keep
            .iter()
            .map(|&i| FrameInput {
                base: Se2::new(chest_base.0[i], chest_base.1[i], chest_base.2[i]),
                chest: chest[i],
                rel: rel[i],
                hand: hand[i],
                gripper: gripper[i],
            })
            .collect();
        if inputs.len() < 2 {
            continue;
        }
        let idx: Vec<(i32, i64)> = keep.iter().map(|&i| idx[i]).collect();
        per_session.push((id.clone(), idx, label_session(&inputs, variant, DT_S)));
    }
    let all: Vec<&SessionLabels> = per_session.iter().map(|(_, _, l)| l).collect();
    let stats = Stats::fit(&all);
    let stats_json = serde_json::to_string(&stats).unwrap_or_default();
    let lateral: Vec<f64> = all
        .iter()
        .flat_map(|l| l.lateral_mps.iter().map(|v| v.abs()))
        .collect();
    let lateral_q99_mps = mumi_kinematics::quantile(&lateral, 0.99).unwrap_or(0.0);

    let mut rows = Vec::new();
    for (id, idx, l) in &per_session {
        for (k, &(frame_index, t_ns)) in idx.iter().enumerate() {
            rows.push(vec![
                Value::Str(name.into()),
                Value::Str(variant.name().into()),
                Value::Str(snapshot.into()),
                Value::I64(pinned.versions.sessions as i64),
                Value::I64(pinned.versions.frames as i64),
                Value::Str(id.clone()),
                Value::I32(frame_index),
                Value::I64(t_ns),
                Value::F64List(l.states[k].to_vec().to_vec()),
                Value::F64List(l.delta_states[k].to_vec().to_vec()),
                Value::F64List(l.actions[k].to_vec().to_vec()),
                Value::Bool(l.valid[k]),
                Value::Str(stats_json.clone()),
                Value::Str(LABELING_VERSION.into()),
            ]);
        }
    }
    let frames = rows.len();
    let labels_version = catalog.append_labels(name, &rows)?;
    Ok(LabelSetSummary {
        name: name.into(),
        variant,
        snapshot: snapshot.into(),
        sessions: per_session.len(),
        frames,
        lateral_q99_mps,
        gripper_filled: all.iter().map(|l| l.gripper_filled).sum(),
        stats,
        labels_version,
    })
}
