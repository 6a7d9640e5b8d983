//! `mumi label`: a label set from a pinned snapshot, written to the catalog's `labels` table.

use mumi_catalog::{
    At, Catalog, FrameRecord, LabelRecord, LabelSet, LabelSetHeader, SessionRecord, StoredPose,
};
use mumi_kinematics::{Isometry3, Se2, Translation3, UnitQuaternion};
use nalgebra::Quaternion;

use crate::codec::{ACTION_NAMES, STATE_NAMES};
use crate::labels::{FrameInput, SessionLabels, Stats, Variant, label_session};

/// Version of the labeling, stored with every label.
pub const LABELING_VERSION: &str = concat!("mumi-labeling/", env!("CARGO_PKG_VERSION"));

/// The period of a frame grid from its stamps, s: the median step between consecutive
/// stamps (a grid is uniform, so any step is it; the median shrugs off a gap). `None` for
/// fewer than two stamps or no positive step.
pub fn grid_period_s(stamps_ns: &[i64]) -> Option<f64> {
    let steps: Vec<f64> = stamps_ns
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-9)
        .filter(|&d| d > 0.0)
        .collect();
    mumi_kinematics::quantile(&steps, 0.5)
}

/// Grid periods closer than this are one period, s.
const SAME_PERIOD_S: f64 = 1e-6;

/// What can go wrong building labels.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The catalog failed (a snapshot that does not resolve, a taken name, I/O).
    #[error(transparent)]
    Catalog(#[from] mumi_catalog::Error),
    /// The sessions of one label set were resampled on different grids: their actions would
    /// be steps of different lengths.
    #[error("snapshot {snapshot:?} mixes frame grids: {}; label them apart (`--task`, or a snapshot of one rig)", periods.join(", "))]
    MixedGridPeriods {
        /// The snapshot.
        snapshot: String,
        /// `session: period` for the first session of each period.
        periods: Vec<String>,
    },
    /// A session whose grid period neither its record stores nor its stamps give.
    #[error(
        "session {session}: no grid period (no stored grid_period_ns, and fewer than two frame stamps)"
    )]
    NoGridPeriod {
        /// The session.
        session: String,
    },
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
    pub lateral_v_q99_mps: f64,
    /// The frame grid's period every session shares, s (0 for a set without sessions).
    pub grid_period_s: f64,
    /// Frames whose unknown gripper was filled from a neighbour.
    pub gripper_filled: usize,
    /// The normalisation statistics.
    pub stats: Stats,
    /// The `labels` table version after the write.
    pub labels_version: u64,
}

/// A session's id, its frames' (index, stamp), its grid period (s) and its labels.
type Labelled = (String, Vec<(i32, i64)>, f64, SessionLabels);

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
    // As ingest stored it; catalogs written before it was stored: from the stamps.
    let stamps: Vec<i64> = frames.iter().map(|f| f.t_ns).collect();
    let dt_s = session
        .grid_period_ns
        .map(|ns| ns as f64 * 1e-9)
        .or_else(|| grid_period_s(&stamps))
        .ok_or_else(|| Error::NoGridPeriod {
            session: session.session_id.clone(),
        })?;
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
        dt_s,
        label_session(&inputs, variant, dt_s),
    )))
}

/// The grid period all `sessions` share, s; an error listing the periods when they differ.
fn one_grid_period(snapshot: &str, sessions: &[Labelled]) -> Result<f64, Error> {
    let mut periods: Vec<(&str, f64)> = Vec::new();
    for (id, _, dt_s, _) in sessions {
        if !periods
            .iter()
            .any(|(_, p)| (p - dt_s).abs() < SAME_PERIOD_S)
        {
            periods.push((id, *dt_s));
        }
    }
    match periods.as_slice() {
        [] => Ok(0.0),
        [(_, one)] => Ok(*one),
        many => Err(Error::MixedGridPeriods {
            snapshot: snapshot.into(),
            periods: many.iter().map(|(id, p)| format!("{id}: {p} s")).collect(),
        }),
    }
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
    // Before any work: a name outside the rule.
    mumi_catalog::check_name("label set", name)?;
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
    let grid_period_s = one_grid_period(snapshot, &per_session)?;
    let all: Vec<&SessionLabels> = per_session.iter().map(|(_, _, _, l)| l).collect();
    let stats = Stats::fit(&all);
    let lateral: Vec<f64> = all
        .iter()
        .flat_map(|l| l.lateral_mps.iter().copied())
        .collect();
    let lateral_v_q99_mps = mumi_kinematics::lateral_speed_q99_mps(&lateral).unwrap_or(0.0);

    let header = LabelSetHeader {
        name: name.into(),
        variant: variant.name().into(),
        snapshot: snapshot.into(),
        snapshot_sessions_version: pinned.versions.sessions as i64,
        snapshot_frames_version: pinned.versions.frames as i64,
        stats_json: serde_json::to_string(&stats).unwrap_or_default(),
        labeling_version: LABELING_VERSION.into(),
        state_names: STATE_NAMES.iter().map(|n| n.to_string()).collect(),
        action_names: ACTION_NAMES.iter().map(|n| n.to_string()).collect(),
    };
    let rows: Vec<LabelRecord> = per_session
        .iter()
        .flat_map(|(id, idx, _, l)| {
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
        lateral_v_q99_mps,
        grid_period_s,
        gripper_filled: all.iter().map(|l| l.gripper_filled).sum(),
        stats,
        labels_version,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labelled(id: &str, dt_s: f64) -> Labelled {
        let labels = SessionLabels {
            states: Vec::new(),
            delta_states: Vec::new(),
            actions: Vec::new(),
            valid: Vec::new(),
            lateral_mps: Vec::new(),
            gripper_filled: 0,
        };
        (id.into(), Vec::new(), dt_s, labels)
    }

    /// The period from stamps is the step of the grid, a gap in it aside.
    #[test]
    fn grid_period_from_stamps() {
        let ten_hz: Vec<i64> = (0..20).map(|k| 5_000_000 + k * 100_000_000).collect();
        assert!((grid_period_s(&ten_hz).unwrap() - 0.1).abs() < 1e-12);
        let mut gap = ten_hz.clone();
        gap.remove(7);
        assert!((grid_period_s(&gap).unwrap() - 0.1).abs() < 1e-12);
        assert_eq!(grid_period_s(&ten_hz[..1]), None);
    }

    /// One label set, one grid: sessions on two grids are refused, naming both periods.
    #[test]
    fn a_label_set_refuses_sessions_on_two_grids() {
        let same = [labelled("a", 0.1), labelled("b", 0.1)];
        assert_eq!(one_grid_period("s", &same).unwrap(), 0.1);
        let mixed = [labelled("a", 0.1), labelled("b", 0.1), labelled("c", 0.05)];
        let err = one_grid_period("s", &mixed).unwrap_err().to_string();
        assert!(
            err.contains("a: 0.1 s") && err.contains("c: 0.05 s"),
            "{err}"
        );
        assert_eq!(one_grid_period("s", &[]).unwrap(), 0.0);
    }
}
