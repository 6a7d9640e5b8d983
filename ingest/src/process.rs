//! From a [`Recording`] to 10 Hz frames and quality metrics: detection on the images the grid
//! needs, anchoring, decoupling (paper eq. 4), assembly (§III-F) and the quality gate (§7).
//! Processing never fails: whatever is wrong with a session becomes a named reject reason,
//! and what could be computed is kept.

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use mumi_kinematics::{SavitzkyGolay, Se2, Trajectory};

use crate::anchor::{Anchor, robust_anchor_weighted};

/// Anchor samples are weighted by `corners / distance^ANCHOR_WEIGHT_POW`: a board pose's
/// error grows with distance and shrinks with the corners seen.
const ANCHOR_WEIGHT_POW: f64 = 2.0;
use crate::config::IngestConfig;
use crate::detect::{BoardObservation, Detector};
use mumi_session::Node;
use mumi_session::{ImageFrame, OdomSample, Recording};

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
    /// The chest image nearest the grid stamp.
    pub chest_jpeg: Vec<u8>,
    /// The hand image nearest the grid stamp.
    pub hand_jpeg: Vec<u8>,
    /// Chest image stamp minus grid stamp, ms.
    pub chest_image_dt_ms: f64,
    /// Hand image stamp minus grid stamp, ms.
    pub hand_image_dt_ms: f64,
}

/// Per-node metrics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NodeMetrics {
    /// Board detections among the images looked at.
    pub board_detections: usize,
    /// Anchor residual RMS, mm (NaN without an anchor).
    pub anchor_rms_mm: f64,
    /// Anchor residual RMS, degrees.
    pub anchor_rms_deg: f64,
    /// Anchor samples rejected as outliers.
    pub anchor_outliers: usize,
    /// Largest VIO position sigma, mm.
    pub vio_sigma_max_mm: f64,
    /// 95th percentile of the VIO position sigma, mm.
    pub vio_sigma_p95_mm: f64,
    /// Largest stamp gap beyond the stream's period, over images, IMU and VIO, ms.
    pub stamp_jump_max_ms: f64,
    /// Stamps that ran backwards, over all streams.
    pub stamps_backwards: usize,
    /// Camera frames missing against the median rate, %.
    pub dropped_frames_pct: f64,
    /// Images that did not decode.
    pub bad_images: usize,
    /// VIO poses that were not finite.
    pub nan_poses: usize,
}

/// Every quality metric of a session (DESIGN.md §7).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Metrics {
    /// Chest node.
    pub chest: NodeMetrics,
    /// Hand node.
    pub hand: NodeMetrics,
    /// Largest base distance from the first frame, m.
    pub displacement_m: f64,
    /// Largest hand distance from the arm base, m.
    pub hand_reach_max_m: f64,
    /// 0.99-quantile of the base's lateral speed, m/s.
    pub lateral_v_q99_mps: f64,
    /// Largest image-to-grid offset, ms.
    pub sync_max_ms: f64,
    /// Fingertip detections among the hand images looked at.
    pub gripper_detections: usize,
}

impl Metrics {
    /// One node's metrics.
    pub fn node(&self, node: Node) -> &NodeMetrics {
        match node {
            Node::Chest => &self.chest,
            Node::Hand => &self.hand,
        }
    }
    fn node_mut(&mut self, node: Node) -> &mut NodeMetrics {
        match node {
            Node::Chest => &mut self.chest,
            Node::Hand => &mut self.hand,
        }
    }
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
    /// Span of the 10 Hz grid, s.
    pub duration_s: f64,
    /// The 10 Hz frames.
    pub frames: Vec<FrameRow>,
    /// Quality metrics.
    pub metrics: Metrics,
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
}

impl Processed {
    /// Whether the session passed every check.
    pub fn accepted(&self) -> bool {
        self.reject_reasons.is_empty()
    }

    /// A session that could not be read at all: no frames, the error as its reason.
    pub fn unreadable(source: &std::path::Path, session_id: String, reason: String) -> Self {
        Self {
            session_id,
            source: source.to_path_buf(),
            task: String::new(),
            operator: String::new(),
            duration_s: 0.0,
            frames: Vec::new(),
            metrics: Metrics::default(),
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
        }
    }
}

/// The task segment a session record marks: `task_start_ns` and `task_end_ns`, both or
/// neither, integers with start before end; anything else is a reason to reject.
fn task_segment(meta: Option<&mumi_session::SessionMeta>) -> Result<Option<[i64; 2]>, String> {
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

/// Stamp health of one stream: (largest gap beyond the median period ms, backwards count).
fn stamp_health(stamps: &[i64]) -> (f64, usize) {
    if stamps.len() < 3 {
        return (0.0, 0);
    }
    let backwards = stamps.windows(2).filter(|w| w[1] < w[0]).count();
    let mut d: Vec<i64> = stamps
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&d| d > 0)
        .collect();
    if d.is_empty() {
        return (0.0, backwards);
    }
    d.sort_unstable();
    let period = d[d.len() / 2];
    let max_gap = *d.last().unwrap_or(&period);
    (((max_gap - period) as f64 * 1e-6).max(0.0), backwards)
}

/// A VIO trajectory from odometry: finite samples, sorted by stamp, duplicates dropped.
fn vio_trajectory(odom: &[OdomSample]) -> (Trajectory, usize) {
    let mut samples: Vec<(i64, Isometry3<f64>)> = Vec::with_capacity(odom.len());
    let mut nan = 0;
    for o in odom {
        let p = &o.world_from_imu;
        if p.translation
            .vector
            .iter()
            .chain(p.rotation.coords.iter())
            .all(|v| v.is_finite())
        {
            samples.push((o.stamp_ns, *p));
        } else {
            nan += 1;
        }
    }
    samples.sort_by_key(|s| s.0);
    samples.dedup_by_key(|s| s.0);
    let (t, p): (Vec<i64>, Vec<Isometry3<f64>>) = samples.into_iter().unzip();
    (Trajectory::new(t, p).unwrap_or_default(), nan)
}

/// The image nearest each grid stamp: (index into images, offset ms).
fn nearest_images(
    images: &[ImageFrame],
    order: &[usize],
    grid: &[i64],
) -> Vec<Option<(usize, f64)>> {
    let stamps: Vec<i64> = order.iter().map(|&i| images[i].stamp_ns).collect();
    grid.iter()
        .map(|&t| {
            let j = stamps.partition_point(|&s| s < t);
            let best = [j.checked_sub(1), (j < stamps.len()).then_some(j)]
                .into_iter()
                .flatten()
                .min_by_key(|&k| (stamps[k] - t).abs())?;
            Some((order[best], (stamps[best] - t) as f64 * 1e-6))
        })
        .collect()
}

/// One grid stamp with both cameras' poses in `W_c` and the images picked for it
/// (index, offset ms).
struct Aligned {
    t_ns: i64,
    chest: Isometry3<f64>,
    hand: Isometry3<f64>,
    chest_image: (usize, f64),
    hand_image: (usize, f64),
}

/// Processes a recording with a rig configuration; the session id is its content hash.
pub fn process(mut rec: Recording, cfg: &IngestConfig) -> Processed {
    let session_id = mumi_session::session_id(&rec.content_hash);
    let mut reasons: Vec<String> = Vec::new();
    if rec.damage.is_some() {
        reasons.push("truncated".into());
    }
    for p in &rec.problems {
        let r = problem_reason(p);
        if !reasons.contains(&r) {
            reasons.push(r);
        }
    }
    let mut metrics = Metrics::default();
    let (task, operator) = rec
        .meta
        .as_ref()
        .map(|m| (m.task.clone(), m.operator.clone()))
        .unwrap_or_default();
    let calibration = rec
        .meta
        .as_ref()
        .map(|m| [m.gripper_open_m, m.gripper_closed_m])
        .unwrap_or([f64::NAN; 2]);
    let task_segment_ns = task_segment(rec.meta.as_ref()).unwrap_or_else(|reason| {
        reasons.push(reason);
        None
    });
    let scene = rec
        .meta
        .as_ref()
        .and_then(|m| m.extra.get("scene").cloned());

    // Stamp health and VIO per node.
    let mut vio: [Trajectory; 2] = [Trajectory::default(), Trajectory::default()];
    for node in Node::ALL {
        let n = rec.node(node);
        let streams: [Vec<i64>; 3] = [
            n.images.iter().map(|i| i.stamp_ns).collect(),
            n.imu.iter().map(|i| i.stamp_ns).collect(),
            n.odometry.iter().map(|o| o.stamp_ns).collect(),
        ];
        let m = metrics.node_mut(node);
        for s in &streams {
            let (gap, back) = stamp_health(s);
            m.stamp_jump_max_ms = m.stamp_jump_max_ms.max(gap);
            m.stamps_backwards += back;
        }
        let sigmas: Vec<f64> = n
            .odometry
            .iter()
            .map(|o| o.position_sigma_m() * 1e3)
            .collect();
        m.vio_sigma_max_mm = sigmas.iter().copied().fold(0.0, f64::max);
        m.vio_sigma_p95_mm = percentile(&sigmas, 0.95);
        // Dropped frames: frames expected at the median rate over the span, against those seen.
        if let (Some(first), Some(last)) = (streams[0].iter().min(), streams[0].iter().max()) {
            let mut d: Vec<i64> = streams[0]
                .windows(2)
                .map(|w| w[1] - w[0])
                .filter(|&d| d > 0)
                .collect();
            d.sort_unstable();
            if let Some(&period) = d.get(d.len() / 2) {
                let expected = ((last - first) as f64 / period as f64).round() + 1.0;
                m.dropped_frames_pct =
                    (100.0 * (1.0 - streams[0].len() as f64 / expected)).max(0.0);
            }
        }
        let (traj, nan) = vio_trajectory(&n.odometry);
        m.nan_poses = nan;
        vio[node as usize] = traj;
    }

    let grid = {
        let span = |node: Node| -> Option<(i64, i64)> {
            let n = rec.node(node);
            let (v0, v1) = vio[node as usize].span_ns()?;
            let i0 = n.images.iter().map(|i| i.stamp_ns).min()?;
            let i1 = n.images.iter().map(|i| i.stamp_ns).max()?;
            Some((v0.max(i0), v1.min(i1)))
        };
        match (span(Node::Chest), span(Node::Hand)) {
            (Some((a0, a1)), Some((b0, b1))) if a0.max(b0) < a1.min(b1) => {
                let period = (1e9 / cfg.assembly.rate_hz).round() as i64;
                let (t0, t1) = (a0.max(b0), a1.min(b1));
                // Anchored at absolute multiples of the period.
                let first = t0.div_euclid(period) * period
                    + if t0.rem_euclid(period) == 0 {
                        0
                    } else {
                        period
                    };
                (0..)
                    .map(|k| first + k * period)
                    .take_while(|&t| t <= t1)
                    .collect::<Vec<i64>>()
            }
            _ => Vec::new(),
        }
    };
    let duration_s = match (grid.first(), grid.last()) {
        (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
        _ => 0.0,
    };

    // The images each grid stamp needs, per node.
    let mut picks: [Vec<Option<(usize, f64)>>; 2] = [Vec::new(), Vec::new()];
    for node in Node::ALL {
        let images = &rec.node(node).images;
        let mut order: Vec<usize> = (0..images.len()).collect();
        order.sort_by_key(|&i| images[i].stamp_ns);
        picks[node as usize] = nearest_images(images, &order, &grid);
    }
    metrics.sync_max_ms = picks
        .iter()
        .flatten()
        .flatten()
        .map(|(_, dt)| dt.abs())
        .fold(0.0, f64::max);

    // Detection on the picked images, in parallel.
    let mut detections: [Vec<(i64, BoardObservation)>; 2] = [Vec::new(), Vec::new()];
    let mut fingers: Vec<(i64, f64)> = Vec::new();
    if let Some(meta) = rec.meta.clone() {
        for node in Node::ALL {
            let n = rec.node(node);
            let Some(k) = n.intrinsics.clone().filter(|k| k.is_valid()) else {
                continue;
            };
            let mut wanted: Vec<usize> = picks[node as usize]
                .iter()
                .flatten()
                .map(|(i, _)| *i)
                .collect();
            wanted.sort_unstable();
            wanted.dedup();
            let want_fingers = node == Node::Hand;
            let detect =
                |indices: &[usize],
                 fingers_too: bool|
                 -> Vec<(i64, std::result::Result<crate::detect::Detection, ()>)> {
                    indices
                        .par_iter()
                        .map_init(
                            || Detector::new(&meta, &cfg.detect).ok(),
                            |det, &i| {
                                let img = &n.images[i];
                                let r = match det {
                                    Some(d) => {
                                        d.detect_jpeg(&img.data, &k, fingers_too).map_err(|_| ())
                                    }
                                    None => Err(()),
                                };
                                (img.stamp_ns, r)
                            },
                        )
                        .collect()
                };
            let mut results = detect(&wanted, want_fingers);
            // Too few anchor samples on the grid's frames: look in the others too.
            let found = results
                .iter()
                .filter(|(_, r)| r.as_ref().is_ok_and(|d| d.board.is_some()))
                .count();
            if found < cfg.detect.anchor_samples_min {
                let rest: Vec<usize> = (0..n.images.len())
                    .filter(|i| wanted.binary_search(i).is_err())
                    .collect();
                results.extend(detect(&rest, false));
            }
            let m = metrics.node_mut(node);
            for (stamp, r) in results {
                match r {
                    Ok(d) => {
                        if let Some(b) = d.board {
                            detections[node as usize].push((stamp, b));
                        }
                        if let Some(f) = d.fingers {
                            fingers.push((stamp, f.distance_m));
                        }
                    }
                    Err(()) => m.bad_images += 1,
                }
            }
            m.board_detections = detections[node as usize].len();
        }
    }
    metrics.gripper_detections = fingers.len();

    // Anchoring.
    let mut anchors: [Option<Anchor>; 2] = [None, None];
    for node in Node::ALL {
        let Some(imu_from_camera) = rec.node(node).imu_from_camera else {
            continue;
        };
        // Weighted by the board pose's expected precision: more corners, nearer, better.
        let samples: Vec<(Isometry3<f64>, f64)> = detections[node as usize]
            .iter()
            .filter_map(|(t, b)| {
                let z = b.camera_from_board.translation.vector.norm().max(0.1);
                let w = b.corners as f64 / z.powf(ANCHOR_WEIGHT_POW);
                Some((
                    vio[node as usize].at(*t)? * imu_from_camera * b.camera_from_board,
                    w,
                ))
            })
            .collect();
        anchors[node as usize] = robust_anchor_weighted(&samples, &cfg.anchor);
        let m = metrics.node_mut(node);
        match &anchors[node as usize] {
            Some(a) => {
                m.anchor_rms_mm = a.rms_mm;
                m.anchor_rms_deg = a.rms_deg;
                m.anchor_outliers = a.outliers;
            }
            None => {
                m.anchor_rms_mm = f64::NAN;
                m.anchor_rms_deg = f64::NAN;
            }
        }
    }
    let chest_world_from_hand_world = match (&anchors[0], &anchors[1]) {
        (Some(c), Some(h)) => Some(c.world_from_tag * h.world_from_tag.inverse()),
        _ => None,
    };

    // Decoupling and assembly.
    let mut frames = Vec::new();
    if let (Some(wc_from_wh), Some(ic_from_cc), Some(ih_from_ch)) = (
        chest_world_from_hand_world,
        rec.chest.imu_from_camera,
        rec.hand.imu_from_camera,
    ) {
        let mut rows: Vec<Aligned> = Vec::new();
        for (k, &t) in grid.iter().enumerate() {
            let (Some(ci), Some(hi)) = (picks[0][k], picks[1][k]) else {
                continue;
            };
            let (Some(wc_from_ic), Some(wh_from_ih)) = (vio[0].at(t), vio[1].at(t)) else {
                continue;
            };
            let chest = wc_from_ic * ic_from_cc;
            let hand = wc_from_wh * wh_from_ih * ih_from_ch;
            rows.push(Aligned {
                t_ns: t,
                chest,
                hand,
                chest_image: ci,
                hand_image: hi,
            });
        }
        let stamps: Vec<i64> = rows.iter().map(|r| r.t_ns).collect();
        let chest_traj = Trajectory::new(stamps.clone(), rows.iter().map(|r| r.chest).collect())
            .unwrap_or_default();
        // The pose sequences the labels use are smoothed: the chest (base) and the
        // chest-relative hand, whose motion is free of the walking the world-frame hand has.
        let rel_traj = Trajectory::new(
            stamps.clone(),
            rows.iter().map(|r| r.chest.inverse() * r.hand).collect(),
        )
        .unwrap_or_default();
        let (chest_s, rel_s) =
            match SavitzkyGolay::new(cfg.assembly.savgol_window, cfg.assembly.savgol_order) {
                Ok(sg) => (
                    sg.smooth_trajectory(&chest_traj),
                    sg.smooth_trajectory(&rel_traj),
                ),
                Err(_) => (chest_traj, rel_traj),
            };
        let gripper = gripper_series(&fingers, &stamps, rec.meta.as_ref());
        let mut chest_images = std::mem::take(&mut rec.chest.images);
        let mut hand_images = std::mem::take(&mut rec.hand.images);
        let take = |imgs: &mut Vec<ImageFrame>, i: usize, next_same: bool| {
            if next_same {
                imgs[i].data.clone()
            } else {
                std::mem::take(&mut imgs[i].data)
            }
        };
        for (k, r) in rows.iter().enumerate() {
            let chest = chest_s.poses()[k];
            let rel = rel_s.poses()[k];
            let hand = chest * rel;
            let next_c = rows
                .get(k + 1)
                .is_some_and(|n| n.chest_image.0 == r.chest_image.0);
            let next_h = rows
                .get(k + 1)
                .is_some_and(|n| n.hand_image.0 == r.hand_image.0);
            frames.push(FrameRow {
                frame_index: k as u32,
                t_ns: r.t_ns,
                chest,
                hand,
                rel,
                base: Se2::from_camera_pose(&chest),
                gripper: gripper[k],
                chest_jpeg: take(&mut chest_images, r.chest_image.0, next_c),
                hand_jpeg: take(&mut hand_images, r.hand_image.0, next_h),
                chest_image_dt_ms: r.chest_image.1,
                hand_image_dt_ms: r.hand_image.1,
            });
        }
    }

    // Session metrics over the frames.
    if let Some(first) = frames.first() {
        let b0 = first.base;
        metrics.displacement_m = frames
            .iter()
            .map(|f| (f.base.translation() - b0.translation()).norm())
            .fold(0.0, f64::max);
        let arm = Point3::from(Vector3::from(cfg.quality.arm_base_in_chest_m));
        metrics.hand_reach_max_m = frames
            .iter()
            .map(|f| (Point3::from(f.rel.translation.vector) - arm).norm())
            .fold(0.0, f64::max);
        let dt = 1.0 / cfg.assembly.rate_hz;
        let lateral: Vec<f64> = frames
            .windows(3)
            .map(|w| {
                let (vx, vy) = (
                    (w[2].base.x_m - w[0].base.x_m) / (2.0 * dt),
                    (w[2].base.y_m - w[0].base.y_m) / (2.0 * dt),
                );
                let th = w[1].base.yaw_rad;
                (-vx * th.sin() + vy * th.cos()).abs()
            })
            .collect();
        metrics.lateral_v_q99_mps = percentile(&lateral, 0.99);
    }

    gate(&metrics, cfg, duration_s, frames.is_empty(), &mut reasons);
    Processed {
        session_id,
        source: rec.source.clone(),
        task,
        operator,
        duration_s,
        frames,
        metrics,
        reject_reasons: reasons,
        gripper_calibration_m: calibration,
        vio,
        detections,
        anchors,
        chest_world_from_hand_world,
        imu_from_camera: [rec.chest.imu_from_camera, rec.hand.imu_from_camera],
        task_segment_ns,
        scene,
        grid_period_ns: Some((1e9 / cfg.assembly.rate_hz).round() as i64),
    }
}

/// Gripper aperture at each stamp: fingertip distances interpolated between detections (held
/// at the ends), mapped by the calibration, clamped to `[0, 1]`; NaN without any detection.
fn gripper_series(
    fingers: &[(i64, f64)],
    stamps: &[i64],
    meta: Option<&mumi_session::SessionMeta>,
) -> Vec<f64> {
    let Some(meta) = meta else {
        return vec![f64::NAN; stamps.len()];
    };
    let mut f: Vec<(i64, f64)> = fingers
        .iter()
        .copied()
        .filter(|(_, d)| d.is_finite())
        .collect();
    f.sort_by_key(|x| x.0);
    if f.is_empty() {
        return vec![f64::NAN; stamps.len()];
    }
    stamps
        .iter()
        .map(|&t| {
            let j = f.partition_point(|x| x.0 < t);
            let d = match (j.checked_sub(1).map(|i| f[i]), f.get(j)) {
                (Some(a), Some(b)) if b.0 > a.0 => {
                    a.1 + (b.1 - a.1) * (t - a.0) as f64 / (b.0 - a.0) as f64
                }
                (Some(a), _) => a.1,
                (None, Some(b)) => b.1,
                (None, None) => f64::NAN,
            };
            meta.aperture(d)
        })
        .collect()
}

fn check_max(reasons: &mut Vec<String>, name: String, value: f64, max: f64) {
    if value > max {
        reasons.push(format!("{name}={value:.3}>{max}"));
    }
}

/// The quality gate: appends `metric=value>threshold` for each failed check.
fn gate(
    m: &Metrics,
    cfg: &IngestConfig,
    duration_s: f64,
    no_frames: bool,
    reasons: &mut Vec<String>,
) {
    let q = &cfg.quality;
    for node in Node::ALL {
        let n = m.node(node);
        check_max(
            reasons,
            format!("vio_sigma_max_mm_{node}"),
            n.vio_sigma_max_mm,
            q.vio_sigma_max_mm,
        );
        check_max(
            reasons,
            format!("anchor_rms_mm_{node}"),
            n.anchor_rms_mm,
            q.anchor_rms_max_mm,
        );
        check_max(
            reasons,
            format!("anchor_rms_deg_{node}"),
            n.anchor_rms_deg,
            q.anchor_rms_max_deg,
        );
        check_max(
            reasons,
            format!("stamp_jump_ms_{node}"),
            n.stamp_jump_max_ms,
            q.stamp_jump_max_ms,
        );
        check_max(
            reasons,
            format!("dropped_frames_pct_{node}"),
            n.dropped_frames_pct,
            q.dropped_frames_max_pct,
        );
        if n.board_detections < q.board_detections_min {
            reasons.push(format!(
                "board_detections_{node}={}<{}",
                n.board_detections, q.board_detections_min
            ));
        }
        for (name, count) in [
            ("stamps_backwards", n.stamps_backwards),
            ("nan_poses", n.nan_poses),
            ("bad_images", n.bad_images),
        ] {
            if count > 0 {
                reasons.push(format!("{name}_{node}={count}>0"));
            }
        }
    }
    check_max(
        reasons,
        "displacement_m".into(),
        m.displacement_m,
        q.displacement_max_m,
    );
    check_max(
        reasons,
        "hand_reach_max_m".into(),
        m.hand_reach_max_m,
        q.hand_reach_max_m,
    );
    check_max(
        reasons,
        "lateral_v_q99_mps".into(),
        m.lateral_v_q99_mps,
        q.lateral_v_q99_max_mps,
    );
    check_max(reasons, "sync_max_ms".into(), m.sync_max_ms, q.sync_max_ms);
    if duration_s < q.duration_min_s {
        reasons.push(format!("duration_s={duration_s:.3}<{}", q.duration_min_s));
    }
    if no_frames {
        reasons.push("no_frames".into());
    }
}
