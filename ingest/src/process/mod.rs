//! From a [`Recording`] to 10 Hz frames and quality metrics, as a pipeline of stages:
//! [`stamps`] (stream health, VIO), [`grid`] (the frame grid and the images it picks),
//! [`detection`] (board and fingertips on those images), [`anchoring`] (each VIO world to the
//! board), [`assembly`] (decoupling, paper eq. 4, and §III-F's smoothing) and [`metrics`]
//! (what the frames say, and the gate of DESIGN.md §7). Processing never fails: whatever is
//! wrong with a session becomes a named reject reason, and what could be computed is kept.

mod anchoring;
mod assembly;
mod detection;
mod grid;
mod metrics;
mod stamps;

use std::sync::Arc;

use nalgebra::Isometry3;

use mumi_catalog::{Metric, Quality};
use mumi_kinematics::{Se2, Trajectory};
use mumi_session::{BoardSpec, ImageFrame, ImageReader, Intrinsics, Node, Recording, SessionMeta};

use crate::anchor::Anchor;
use crate::config::IngestConfig;
use crate::detect::BoardObservation;

/// The version of the processing, stored with every session.
pub const INGEST_VERSION: &str = concat!("mumi-ingest/", env!("CARGO_PKG_VERSION"), "+p1");

/// One 10 Hz step of a session, all poses in the chest VIO world `W_c`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    /// Index on the grid, from 0.
    pub frame_index: u32,
    /// Grid stamp, ns.
    pub t_ns: i64,
    /// `T^{W_c}_{C_c}`: chest camera, smoothed.
    pub chest: Isometry3<f64>,
    /// `T^{W_c}_{C_h}`: hand camera, smoothed.
    pub hand: Isometry3<f64>,
    /// `T^{C_c}_{C_h}`: the chest-relative hand pose.
    pub rel: Isometry3<f64>,
    /// The chest camera's SE(2) projection in `W_c`.
    pub base: Se2,
    /// Gripper aperture in `[0, 1]`.
    pub gripper: f64,
    /// The chest image nearest the grid stamp: its bytes, or for a session read with its
    /// images left in the file, where it lies ([`Processed::jpegs`] reads it).
    pub chest_image: ImageFrame,
    /// The hand image nearest the grid stamp, as `chest_image`.
    pub hand_image: ImageFrame,
    /// Chest image stamp minus grid stamp, ms.
    pub chest_image_dt_ms: f64,
    /// Hand image stamp minus grid stamp, ms.
    pub hand_image_dt_ms: f64,
}

/// A processed session: identity, frames, metrics, verdict, and what the recording viewer
/// shows (VIO trajectories, detections, anchors).
#[derive(Debug, Clone)]
pub struct Processed {
    /// Content hash of the source (first 20 hex digits of BLAKE3).
    pub session_id: String,
    /// The source path.
    pub source: std::path::PathBuf,
    /// Task from the metadata (empty when missing).
    pub task: String,
    /// Operator from the metadata.
    pub operator: String,
    /// The 10 Hz frames.
    pub frames: Vec<FrameRow>,
    /// Every quality metric ([`mumi_catalog::METRICS`]).
    pub quality: Quality,
    /// Every reason the session fails the gate, `metric=value>threshold` or a name.
    pub reject_reasons: Vec<String>,
    /// Gripper calibration: fingertip distance open, closed, m.
    pub gripper_calibration_m: [f64; 2],
    /// Per node: the VIO trajectory `T^{W_i}_{I_i}` as recorded (sorted, finite).
    pub vio: [Trajectory; 2],
    /// Per node: (image stamp, board observation) for each detection.
    pub detections: [Vec<(i64, BoardObservation)>; 2],
    /// Per node: the anchor.
    pub anchors: [Option<Anchor>; 2],
    /// `T^{W_c}_{W_h}`.
    pub chest_world_from_hand_world: Option<Isometry3<f64>>,
    /// Per node: `T^{I_i}_{C_i}`, when the recording had it.
    pub imu_from_camera: [Option<Isometry3<f64>>; 2],
    /// The task segment the record marks (`task_start_ns`, `task_end_ns`), chest clock, ns.
    pub task_segment_ns: Option<[i64; 2]>,
    /// The scene the record holds (`scene`, JSON), kept verbatim.
    pub scene: Option<String>,
    /// The frame grid's period, ns (`None` for a session that could not be read).
    pub grid_period_ns: Option<i64>,
    /// Per node: the camera's intrinsics (its first `CameraInfo`), for the viewer's pinholes.
    pub intrinsics: [Option<Intrinsics>; 2],
    /// The ChArUco board from the metadata, when it was readable.
    pub board: Option<BoardSpec>,
    /// Reads the frames' images that stayed in the session's files: `None` when none did
    /// (a session read with its images in memory, or not read at all) or the files could not
    /// be opened again.
    pub images: Option<Arc<ImageReader>>,
}

impl Processed {
    /// Whether the session passed every check.
    pub fn accepted(&self) -> bool {
        self.reject_reasons.is_empty()
    }

    /// Node `node`'s anchor samples `T^{W_i}_{tag}`, one per board sighting inside its VIO
    /// span (none without its camera extrinsic): what the anchor averaged.
    pub fn tag_samples(&self, node: usize) -> Vec<Isometry3<f64>> {
        let Some(imu_from_camera) = self.imu_from_camera[node] else {
            return Vec::new();
        };
        anchoring::tag_samples(&self.vio[node], &imu_from_camera, &self.detections[node])
            .into_iter()
            .map(|(pose, _)| pose)
            .collect()
    }

    /// The chest and hand JPEGs of the frames at `indices`, in order, read from the
    /// session's files where they stayed there: what the catalog writes and the viewer shows,
    /// a few at a time.
    pub fn jpegs(&self, indices: &[usize]) -> mumi_session::Result<Vec<[Vec<u8>; 2]>> {
        let error = |chunk_offset: u64, reason: String| mumi_session::Error::Image {
            chunk_offset,
            reason,
            path: self.source.clone(),
        };
        let pairs = indices
            .iter()
            .map(|&i| {
                let f = self
                    .frames
                    .get(i)
                    .ok_or_else(|| error(0, format!("no frame {i} of {}", self.frames.len())))?;
                Ok([&f.chest_image, &f.hand_image])
            })
            .collect::<mumi_session::Result<Vec<_>>>()?;
        match &self.images {
            Some(reader) => reader.read_pairs(&pairs),
            // Without a reader every image is in memory (or its files could not be opened).
            None => pairs
                .iter()
                .map(|pair| {
                    let bytes = |f: &ImageFrame| match f.at {
                        None => Ok(f.data.clone()),
                        Some(at) => Err(error(
                            at.chunk_offset,
                            "the session's files are not open".into(),
                        )),
                    };
                    Ok([bytes(pair[0])?, bytes(pair[1])?])
                })
                .collect(),
        }
    }

    /// Span of the frame grid, s.
    pub fn duration_s(&self) -> f64 {
        self.quality.get(Metric::Duration)
    }

    /// A session that could not be read at all: no frames, the error as its reason.
    pub fn unreadable(source: &std::path::Path, session_id: String, reason: String) -> Self {
        Self {
            session_id,
            source: source.to_path_buf(),
            task: String::new(),
            operator: String::new(),
            frames: Vec::new(),
            quality: Quality::default(),
            reject_reasons: vec![reason],
            gripper_calibration_m: [f64::NAN; 2],
            vio: [Trajectory::default(), Trajectory::default()],
            detections: [Vec::new(), Vec::new()],
            anchors: [None, None],
            chest_world_from_hand_world: None,
            imu_from_camera: [None, None],
            task_segment_ns: None,
            scene: None,
            grid_period_ns: None,
            intrinsics: [None, None],
            board: None,
            images: None,
        }
    }
}

/// The task segment a session record marks: `task_start_ns` and `task_end_ns`, both or
/// neither, integers with start before end; anything else is a reason to reject.
fn task_segment(meta: Option<&SessionMeta>) -> Result<Option<[i64; 2]>, String> {
    let Some(meta) = meta else {
        return Ok(None);
    };
    let get = |k: &'static str| meta.extra.get(k).map(|v| (k, v.trim().parse::<i64>()));
    match (get("task_start_ns"), get("task_end_ns")) {
        (None, None) => Ok(None),
        (Some((_, Ok(a))), Some((_, Ok(b)))) if a < b => Ok(Some([a, b])),
        (Some((_, Ok(_))), Some((_, Ok(_)))) => Err("bad_metadata:task_end_ns".into()),
        (Some((k, Err(_))), _) | (_, Some((k, Err(_)))) => Err(format!("bad_metadata:{k}")),
        (None, Some(_)) => Err("bad_metadata:task_start_ns".into()),
        (Some(_), None) => Err("bad_metadata:task_end_ns".into()),
    }
}

/// Short, stable reason names for problems the reader met.
fn problem_reason(e: &mumi_session::Error) -> String {
    use mumi_session::Error as E;
    match e {
        E::MissingTopic { topic, .. } => format!("missing_topic:{topic}"),
        E::WrongType { topic, .. } => format!("wrong_type:{topic}"),
        E::Malformed { topic, .. } => format!("malformed:{topic}"),
        E::MissingExtrinsic { child, .. } => format!("missing_extrinsic:{child}"),
        E::Metadata { field, .. } => format!("bad_metadata:{field}"),
        E::UnknownChannel { .. } => "unknown_channel".into(),
        other => format!("error:{other}"),
    }
}

/// The `q`-quantile of `values` ([`mumi_kinematics::quantile`]): 0 for no values, NaN for no
/// finite one (a metric that could not be computed).
fn percentile(values: &[f64], q: f64) -> f64 {
    let none = if values.is_empty() { 0.0 } else { f64::NAN };
    mumi_kinematics::quantile(values, q).unwrap_or(none)
}

/// What the session's record says: (task, operator, gripper calibration, task segment, scene)
/// and the reasons to reject it that the reader or the record gave.
struct Header {
    task: String,
    operator: String,
    calibration_m: [f64; 2],
    task_segment_ns: Option<[i64; 2]>,
    scene: Option<String>,
    reasons: Vec<String>,
}

fn header(rec: &Recording) -> Header {
    let mut reasons: Vec<String> = Vec::new();
    if rec.truncated() {
        reasons.push("truncated".into());
    }
    // A skipped chunk's messages are lost: named by file, chunk and time range; a broken
    // record outside the chunks by file.
    for d in &rec.damage {
        let file = d.file.file_name().unwrap_or_default().to_string_lossy();
        match &d.chunk {
            Some(c) => reasons.push(format!(
                "damaged_chunk:{file}#{}/{}@{:.2}-{:.2}s",
                c.index, c.chunks, c.span_s[0], c.span_s[1]
            )),
            None if !d.stopped() => reasons.push(format!("damaged_record:{file}")),
            None => {}
        }
    }
    for p in &rec.problems {
        let r = problem_reason(p);
        if !reasons.contains(&r) {
            reasons.push(r);
        }
    }
    let meta = rec.meta.as_ref();
    let task_segment_ns = task_segment(meta).unwrap_or_else(|reason| {
        reasons.push(reason);
        None
    });
    Header {
        task: meta.map(|m| m.task.clone()).unwrap_or_default(),
        operator: meta.map(|m| m.operator.clone()).unwrap_or_default(),
        calibration_m: meta.map_or([f64::NAN; 2], |m| [m.gripper_open_m, m.gripper_closed_m]),
        task_segment_ns,
        scene: meta.and_then(|m| m.extra.get("scene").cloned()),
        reasons,
    }
}

/// Processes a recording with a rig configuration; the session id is its content hash.
pub fn process(mut rec: Recording, cfg: &IngestConfig) -> Processed {
    let session_id = mumi_session::session_id(&rec.content_hash);
    let head = header(&rec);
    let mut quality = Quality::default();
    let vio = stamps::measure(&rec, &mut quality);
    let period_ns = (1e9 / cfg.assembly.rate_hz).round() as i64;
    let grid = grid::grid(&rec, &vio, period_ns);
    let picks = grid::pick_images(&rec, &grid, &mut quality);
    // The images a read left in the files are read back a few at a time, when needed.
    let in_file = Node::ALL
        .iter()
        .any(|&n| rec.node(n).images.iter().any(|i| i.at.is_some()));
    let images = ImageReader::open(&rec).ok().map(Arc::new);
    let found = detection::detect(&rec, images.as_deref(), &picks, cfg, &mut quality);
    let anchors = anchoring::anchor(&rec, &vio, &found.boards, cfg, &mut quality);
    let chest_world_from_hand_world = anchoring::chest_world_from_hand_world(&anchors);
    let inputs = assembly::Inputs {
        grid: &grid,
        picks: &picks,
        vio: &vio,
        chest_world_from_hand_world,
        fingers: &found.fingers,
    };
    let frames = assembly::assemble(&mut rec, &inputs, &cfg.assembly);
    let span_s = match (grid.first(), grid.last()) {
        (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
        _ => 0.0,
    };
    metrics::measure(&frames, span_s, cfg, &mut quality);
    let mut reject_reasons = head.reasons;
    reject_reasons.extend(metrics::gate(&quality, frames.is_empty(), cfg));
    Processed {
        session_id,
        source: rec.source.clone(),
        task: head.task,
        operator: head.operator,
        frames,
        quality,
        reject_reasons,
        gripper_calibration_m: head.calibration_m,
        vio,
        detections: found.boards,
        anchors,
        chest_world_from_hand_world,
        imu_from_camera: [rec.chest.imu_from_camera, rec.hand.imu_from_camera],
        task_segment_ns: head.task_segment_ns,
        scene: head.scene,
        grid_period_ns: Some(period_ns),
        intrinsics: [rec.chest.intrinsics.clone(), rec.hand.intrinsics.clone()],
        board: rec.meta.as_ref().map(|m| m.board.clone()),
        images: images.filter(|_| in_file),
    }
}
