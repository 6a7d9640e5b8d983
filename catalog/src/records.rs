//! Typed rows of the tables: sessions and frames as ingest writes them, label sets as
//! labeling writes them; `crate::read` reads them back.

use std::collections::BTreeMap;

use crate::quality::{Kind, Metric, Quality};
use crate::schema::Value;

/// A pose as stored: position (m) then quaternion `(w, x, y, z)`.
pub type StoredPose = [f64; 7];

/// One row of `sessions`. Metrics are NaN (stored null) where they could not be computed.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionRecord {
    /// Content hash of the source.
    pub session_id: String,
    /// The `.mcap` file or rosbag2 folder.
    pub source: String,
    /// Task from the metadata record.
    pub task: String,
    /// Operator from the metadata record.
    pub operator: String,
    /// Whether every quality check passed.
    pub accepted: bool,
    /// `metric=value>threshold` or a name, for every failed check.
    pub reject_reasons: Vec<String>,
    /// Every quality metric ([`crate::METRICS`]), the grid's span (`duration_s`) among them.
    pub quality: Quality,
    /// Gripper calibration: fingertip distance open, closed, m.
    pub gripper_calibration_m: [f64; 2],
    /// Version of the processing.
    pub ingest_version: String,
    /// The ingest run that wrote this row (its frames carry the same id).
    pub ingest_id: String,
    /// When, ms since the epoch.
    pub ingested_at_ms: i64,
    /// Where the task starts and ends on the chest clock, ns, when the session's record
    /// marks it (the calibration gesture around it is not a training target).
    pub task_segment_ns: Option<[i64; 2]>,
    /// The scene the session was recorded in, JSON (`mumi_sim::SceneSpec` for the
    /// synthetic rig), when the record holds one.
    pub scene: Option<String>,
    /// The period of the session's frame grid, ns (ingest's `assembly.rate_hz`: 10 Hz is
    /// 100 000 000). `None` in catalogs written before it was stored: the frames' stamps
    /// give it then.
    pub grid_period_ns: Option<i64>,
    /// The limit of every checked quality metric this session was judged against, by its
    /// `sessions` column (the rig's `[quality]` at ingest, else the built-in default; the
    /// side that fails is the metric's [`crate::Check`]). Stored as a JSON object; `None` in
    /// catalogs written before it was stored.
    pub quality_limits: Option<BTreeMap<String, f64>>,
    /// The chest and hand cameras' horizontal focal lengths at their images' width, px
    /// (each node's first `CameraInfo`): what a simulated robot renders its cameras with to
    /// see as the demonstrations did. `None` when the recording lacks either, and in
    /// catalogs written before it was stored.
    pub focal_length_px: Option<[f64; 2]>,
}

impl SessionRecord {
    /// Span of the frame grid, s.
    pub fn duration_s(&self) -> f64 {
        self.quality.get(Metric::Duration)
    }

    /// The row's values in `sessions_spec` order.
    pub fn values(&self, n_frames: usize) -> Vec<Value> {
        let f = Value::F64;
        let mut v = vec![
            Value::Str(self.session_id.clone()),
            Value::Str(self.source.clone()),
            Value::Str(self.task.clone()),
            Value::Str(self.operator.clone()),
            Value::I64(n_frames as i64),
            Value::Bool(self.accepted),
            Value::StrList(self.reject_reasons.clone()),
        ];
        // The quality table's columns: a count as an integer, a NaN as null.
        v.extend(self.quality.columns().into_iter().map(|(_, m, _, x)| {
            match (m.spec().kind, x.is_finite()) {
                (_, false) => Value::Null,
                (Kind::Real, true) => Value::F64(x),
                (Kind::Count, true) => Value::I64(x as i64),
            }
        }));
        v.extend([
            f(self.gripper_calibration_m[0]),
            f(self.gripper_calibration_m[1]),
            Value::Str(self.ingest_version.clone()),
            Value::Str(self.ingest_id.clone()),
            Value::I64(self.ingested_at_ms),
        ]);
        match self.task_segment_ns {
            Some([a, b]) => v.extend([Value::I64(a), Value::I64(b)]),
            None => v.extend([Value::Null, Value::Null]),
        }
        v.push(self.scene.clone().map_or(Value::Null, Value::Str));
        v.push(self.grid_period_ns.map_or(Value::Null, Value::I64));
        v.push(self.quality_limits.as_ref().map_or(Value::Null, |l| {
            // A map of finite floats always serialises.
            Value::Str(serde_json::to_string(l).unwrap_or_default())
        }));
        match self.focal_length_px {
            Some([chest, hand]) => v.extend([f(chest), f(hand)]),
            None => v.extend([Value::Null, Value::Null]),
        }
        v
    }
}

/// One row of `frames`: a 10 Hz step, poses in the chest VIO world `W_c`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// Index on the session's grid.
    pub frame_index: i32,
    /// Grid stamp, ns.
    pub t_ns: i64,
    /// Chest camera in `W_c`.
    pub chest: StoredPose,
    /// Hand camera in `W_c`.
    pub hand: StoredPose,
    /// `T^{C_c}_{C_h}`.
    pub rel: StoredPose,
    /// Base SE(2) in `W_c`: x, y (m), yaw (rad).
    pub base: [f64; 3],
    /// Gripper aperture in `[0, 1]` (NaN: stored null).
    pub gripper: f64,
    /// Chest JPEG.
    pub chest_jpeg: Vec<u8>,
    /// Hand JPEG.
    pub hand_jpeg: Vec<u8>,
    /// Chest image stamp minus grid stamp, ms.
    pub chest_image_dt_ms: f64,
    /// Hand image stamp minus grid stamp, ms.
    pub hand_image_dt_ms: f64,
}

impl FrameRecord {
    /// The row's values in `frames_spec` order; `accepted` is its session's verdict, copied
    /// onto every frame for readers that do not join `sessions`.
    pub fn values(&self, session_id: &str, ingest_id: &str, accepted: bool) -> Vec<Value> {
        let jpegs = [self.chest_jpeg.clone(), self.hand_jpeg.clone()];
        self.values_with(session_id, ingest_id, accepted, jpegs)
    }

    /// [`values`](Self::values) with the chest and hand JPEGs given (moved in, not copied).
    pub fn values_with(
        &self,
        session_id: &str,
        ingest_id: &str,
        accepted: bool,
        [chest_jpeg, hand_jpeg]: [Vec<u8>; 2],
    ) -> Vec<Value> {
        let mut v = vec![
            Value::Str(session_id.into()),
            Value::Str(ingest_id.into()),
            Value::I32(self.frame_index),
            Value::I64(self.t_ns),
        ];
        for pose in [&self.chest, &self.hand, &self.rel] {
            v.extend(pose.iter().map(|&x| Value::F64(x)));
        }
        v.extend(self.base.iter().map(|&x| Value::F64(x)));
        v.extend([
            Value::F64(self.gripper),
            Value::Bin(chest_jpeg),
            Value::Bin(hand_jpeg),
            Value::F64(self.chest_image_dt_ms),
            Value::F64(self.hand_image_dt_ms),
            Value::Bool(accepted),
        ]);
        v
    }
}

/// A session and its frames, written together.
#[derive(Debug, Clone)]
pub struct SessionBatch {
    /// The session row.
    pub session: SessionRecord,
    /// Its frames.
    pub frames: Vec<FrameRecord>,
    /// Where the frames' JPEGs come from when the records leave them empty: read one row
    /// group at a time while the frames are written, so an append holds one group's images
    /// however long its sessions. `None`: the records carry them.
    pub images: Option<std::sync::Arc<dyn FrameImages>>,
}

/// The JPEGs of a batch's frames, read on demand (from the session files they were recorded
/// in, for ingest).
pub trait FrameImages: Send + Sync + std::fmt::Debug {
    /// The chest and hand JPEG of each of the batch's frames `range` (indices into
    /// [`SessionBatch::frames`]), in order; an error says what could not be read, naming the
    /// file.
    fn load(&self, range: std::ops::Range<usize>)
    -> std::result::Result<Vec<[Vec<u8>; 2]>, String>;
}

/// What every row of one label set shares: its name, how and from what it was built. Stored
/// once, as the set's row of `label_sets`.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelSetHeader {
    /// The set's name.
    pub name: String,
    /// The hand frame of its states and actions (`chest` or `global`).
    pub variant: String,
    /// The snapshot it was built from.
    pub snapshot: String,
    /// That snapshot's `sessions` version.
    pub snapshot_sessions_version: i64,
    /// That snapshot's `frames` version.
    pub snapshot_frames_version: i64,
    /// The normalisation statistics, JSON (`mumi_labeling::Stats`).
    pub stats_json: String,
    /// Version of the labeling.
    pub labeling_version: String,
    /// The name (with its unit) of each position of a row's `state`; empty for a set written
    /// before `label_sets` existed.
    pub state_names: Vec<String>,
    /// The same for `action` and `delta_state`.
    pub action_names: Vec<String>,
}

/// A label set as `label_sets` lists it, without reading its rows.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelSetInfo {
    /// What its rows share.
    pub header: LabelSetHeader,
    /// Its build (`None` for a set written before `label_sets` existed, whose rows carry
    /// the header themselves).
    pub build_id: Option<String>,
    /// Sessions labelled.
    pub sessions: usize,
    /// Rows.
    pub frames: usize,
    /// Rows whose action is a real step.
    pub valid_frames: usize,
    /// When it was committed, ms since the epoch (`None` for an older set).
    pub created_at_ms: Option<i64>,
}

/// One row of `labels`: a frame's 11-D state, history and action (labeling's codec).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelRecord {
    /// The session.
    pub session_id: String,
    /// The frame's index on the session's grid.
    pub frame_index: i32,
    /// The frame's grid stamp, ns.
    pub t_ns: i64,
    /// `s_t`, 11 numbers.
    pub state: Vec<f64>,
    /// `Δs_{t-1}`, 11 numbers.
    pub delta_state: Vec<f64>,
    /// `a_t`, 11 numbers.
    pub action: Vec<f64>,
    /// Whether the action is a real step (false for a session's last frame).
    pub valid: bool,
}

impl LabelRecord {
    /// The row's values in `labels_spec` order, for build `build_id` of its set `header`;
    /// `stats_on_row` for a table written before `label_sets` existed, whose `stats` column
    /// may not be null.
    pub(crate) fn values(
        &self,
        header: &LabelSetHeader,
        build_id: &str,
        stats_on_row: bool,
    ) -> Vec<Value> {
        vec![
            Value::Str(header.name.clone()),
            Value::Str(header.variant.clone()),
            Value::Str(header.snapshot.clone()),
            Value::I64(header.snapshot_sessions_version),
            Value::I64(header.snapshot_frames_version),
            Value::Str(self.session_id.clone()),
            Value::I32(self.frame_index),
            Value::I64(self.t_ns),
            Value::F64List(self.state.clone()),
            Value::F64List(self.delta_state.clone()),
            Value::F64List(self.action.clone()),
            Value::Bool(self.valid),
            if stats_on_row {
                Value::Str(header.stats_json.clone())
            } else {
                Value::Null
            },
            Value::Str(header.labeling_version.clone()),
            Value::Str(build_id.to_owned()),
        ]
    }
}

impl LabelSetInfo {
    /// The set's `label_sets` row in `label_sets_spec` order.
    pub(crate) fn values(&self, build_id: &str, created_at_ms: i64) -> Vec<Value> {
        let h = &self.header;
        let n = |x: usize| Value::I64(x as i64);
        vec![
            Value::Str(h.name.clone()),
            Value::Str(build_id.to_owned()),
            Value::Str(h.variant.clone()),
            Value::Str(h.snapshot.clone()),
            Value::I64(h.snapshot_sessions_version),
            Value::I64(h.snapshot_frames_version),
            Value::Str(h.labeling_version.clone()),
            Value::Str(h.stats_json.clone()),
            Value::StrList(h.state_names.clone()),
            Value::StrList(h.action_names.clone()),
            n(self.sessions),
            n(self.frames),
            n(self.valid_frames),
            Value::I64(created_at_ms),
        ]
    }
}

/// A label set: its header and its rows, ordered by session and frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelSet {
    /// What the rows share.
    pub header: LabelSetHeader,
    /// The rows.
    pub rows: Vec<LabelRecord>,
}

impl LabelSet {
    /// What `label_sets` will list of it (no build yet).
    pub(crate) fn info(&self) -> LabelSetInfo {
        let mut sessions: Vec<&str> = self.rows.iter().map(|r| r.session_id.as_str()).collect();
        sessions.sort_unstable();
        sessions.dedup();
        LabelSetInfo {
            header: self.header.clone(),
            build_id: None,
            sessions: sessions.len(),
            frames: self.rows.len(),
            valid_frames: self.rows.iter().filter(|r| r.valid).count(),
            created_at_ms: None,
        }
    }
}
