//! `mumi label`: a label set from a pinned snapshot, written to the catalog's `labels` table.

use mumi_catalog::{
    At, Catalog, FrameRecord, LabelRecord, LabelSet, LabelSetHeader, SessionRecord, StoredPose,
};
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

/// A stored pose `[x, y, z, qw, qx, qy, qz]` as an isometry.
fn isometry(p: &StoredPose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6])),
    )
}

/// The accepted sessions of `at` (of `task` only, when given), in id order.
fn accepted_sessions(
    catalog: &Catalog,
    at: &At,
    task: Option<&str>,
) -> Result<Vec<SessionRecord>, Error> {
    let mut sessions: Vec<SessionRecord> = catalog
        .session_records(at)?
        .into_iter()
        .filter(|s| s.accepted && task.is_none_or(|t| s.task == t))
        .collect();
    sessions.sort_by(|a, b| a.session_id.cmp(&b.session_id));
    Ok(sessions)
}

/// One session's labels, cut to its task segment where its record marks one: `None` when
/// fewer than two frames remain.
fn label_one(
    catalog: &Catalog,
    at: &At,
    session: &SessionRecord,
    variant: Variant,
) -> Result<Option<Labelled>, Error> {
    let frames = catalog.frame_records(at, &session.session_id, false)?;
    let kept: Vec<&FrameRecord> = frames
        .iter()
        .filter(|f| {
            session
                .task_segment_ns
                .is_none_or(|[a, b]| (a..=b).contains(&f.t_ns))
        })
        .collect();
    if kept.len() < 2 {
        return Ok(None);
    }
    let inputs: Vec<FrameInput> = kept
        .iter()
        .map(|f| FrameInput {
            base: Se2::new(f.base[0], f.base[1], f.base[2]),
            chest: isometry(&f.chest),
            rel: isometry(&f.rel),
            hand: isometry(&f.hand),
            gripper: f.gripper,
        })
        .collect();
    let idx = kept.iter().map(|f| (f.frame_index, f.t_ns)).collect();
    Ok(Some((
        session.session_id.clone(),
        idx,
        label_session(&inputs, variant, DT_S),
    )))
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
    let sessions = accepted_sessions(catalog, &at, task)?;
    if sessions.is_empty() {
        return Err(Error::NoAcceptedSessions {
            snapshot: snapshot.into(),
            task: task.map(str::to_owned),
        });
    }
    let mut per_session: Vec<Labelled> = Vec::new();
    for session in &sessions {
        per_session.extend(label_one(catalog, &at, session, variant)?);
    }
    let all: Vec<&SessionLabels> = per_session.iter().map(|(_, _, l)| l).collect();
    let stats = Stats::fit(&all);
    let lateral: Vec<f64> = all
        .iter()
        .flat_map(|l| l.lateral_mps.iter().map(|v| v.abs()))
        .collect();
    let lateral_q99_mps = mumi_kinematics::quantile(&lateral, 0.99).unwrap_or(0.0);

    let header = LabelSetHeader {
        name: name.into(),
        variant: variant.name().into(),
        snapshot: snapshot.into(),
        snapshot_sessions_version: pinned.versions.sessions as i64,
        snapshot_frames_version: pinned.versions.frames as i64,
        stats_json: serde_json::to_string(&stats).unwrap_or_default(),
        labeling_version: LABELING_VERSION.into(),
    };
    let rows: Vec<LabelRecord> = per_session
        .iter()
        .flat_map(|(id, idx, l)| {
            idx.iter()
                .enumerate()
                .map(move |(k, &(frame_index, t_ns))| LabelRecord {
                    session_id: id.clone(),
                    frame_index,
                    t_ns,
                    state: l.states[k].to_vec().to_vec(),
                    delta_state: l.delta_states[k].to_vec().to_vec(),
                    action: l.actions[k].to_vec().to_vec(),
                    valid: l.valid[k],
                })
        })
        .collect();
    let frames = rows.len();
    let labels_version = catalog.append_label_set(&LabelSet { header, rows })?;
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
