//! Rerun recording helpers: the one place that names entity paths and archetypes, so every
//! stage's `.rrd` is laid out alike (DESIGN.md §8). Open a recording with the Rerun viewer of
//! the same version as the `rerun` crate (0.36.3): `rerun FILE.rrd`.
//!
//! ## Layout
//! ```text
//! ingest/<session>/
//!   vio/chest, vio/hand         both VIO trajectories in W_c (hand mapped by the anchor)
//!   vio/hand_own_world          the hand trajectory as recorded, in W_h (its own view)
//!   detections/chest|hand       every board pose sample T^{W}_{tag}, in W_c
//!   anchor/chest|hand           the robust anchors T̂^{W_c}_{tag} (axes)
//!   decoupled/base              the chest SE(2) path on the ground (z = 0)
//!   decoupled/base_pose         the base pose over time (axes)
//!   decoupled/chest, …/hand     camera poses over time (axes), each a pinhole with
//!     …/image, …/board          its images (2 Hz) and the board outline it detected
//!   decoupled/rel_hand          the chest-relative hand path T^{C_c}_{C_h}
//!   gripper                     aperture over time (scalar)
//!   metrics/image_offset_ms/…   chest and hand image − grid stamp, and the gate's limit
//!   verdict                     accepted, or rejected with every reason (text log)
//! ```
//! Time is the `time` timeline: the sessions' own stamps (ns since the epoch). The layout
//! the viewer opens with is [`ingest_blueprint`]: a tab per session.
//!
//! ```text
//! train/loss, train/lr        every optimiser step, on the `step` timeline
//! val/loss                    every epoch's validation loss
//! chunks/<i>/sampled|label    sampled and labelled hand paths at each epoch's end (`epoch`)
//! ```
//! Its layout is [`train_blueprint`]: both losses in one plot, the learning rate, and each
//! sampled chunk beside its label in a view of its own.
//!
//! The deploy layout (`deploy/ep<NNN>/…`) is in [`deploy`].
#![warn(missing_docs)]

pub mod deploy;

use std::borrow::Cow;
use std::path::Path;

use mumi_kinematics::{Isometry3, Se2, Trajectory, Vector3};

/// What can go wrong recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The Rerun SDK failed.
    #[error("rerun recording {path:?}: {reason}")]
    Rerun {
        /// What failed.
        reason: String,
        /// The `.rrd` file.
        path: std::path::PathBuf,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The timeline every stage logs on.
pub const TIMELINE: &str = "time";

/// A camera's pinhole intrinsics, px.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length along x, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
}

impl Pinhole {
    /// Where a point in the camera's optical frame (x right, y down, z forward, m) lands in
    /// the image, px (no distortion); `None` behind the camera.
    pub fn project(&self, p: &mumi_kinematics::Vector3<f64>) -> Option<[f32; 2]> {
        (p.z > 1e-3).then(|| {
            [
                (self.fx * p.x / p.z + self.cx) as f32,
                (self.fy * p.y / p.z + self.cy) as f32,
            ]
        })
    }
}

/// A recording written to an `.rrd` file.
pub struct Recorder {
    rec: rerun::RecordingStream,
    path: std::path::PathBuf,
    /// What has been logged once per recording (series styles, a blueprint).
    done: std::sync::Mutex<std::collections::HashSet<&'static str>>,
}

fn position(p: &Isometry3<f64>) -> [f32; 3] {
    let t = p.translation.vector;
    [t.x as f32, t.y as f32, t.z as f32]
}

fn transform(p: &Isometry3<f64>) -> rerun::Transform3D {
    let q = p.rotation;
    rerun::Transform3D::from_translation_rotation(
        position(p),
        rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
    )
}

impl Recorder {
    /// A recording of application `app` saved to `path`.
    ///
    /// Rows are batched into chunks for up to 5 s (or 2 MiB) before they are written, not
    /// the SDK's 200 ms: a training logs a few steps a second, and one chunk per step made
    /// a recording 35× larger than its compacted form and slow for the viewer to load
    /// (BENCHMARKS.md).
    pub fn to_file(app: &'static str, path: &Path) -> Result<Self> {
        let rec = rerun::RecordingStreamBuilder::new(app)
            .batcher_config(rerun::log::ChunkBatcherConfig {
                flush_tick: std::time::Duration::from_secs(5),
                ..rerun::log::ChunkBatcherConfig::DEFAULT
            })
            .save(path)
            .map_err(|e| Error::Rerun {
                reason: e.to_string(),
                path: path.to_path_buf(),
            })?;
        Ok(Self {
            rec,
            path: path.to_path_buf(),
            done: Default::default(),
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> Error {
        Error::Rerun {
            reason: e.to_string(),
            path: self.path.clone(),
        }
    }

    /// Whether `what` is asked for the first time in this recording (then it is marked).
    pub fn first(&self, what: &'static str) -> bool {
        self.done.lock().map_or(true, |mut done| done.insert(what))
    }

    /// Sets the time of what is logged next, ns since the epoch.
    pub fn set_time_ns(&self, t_ns: i64) {
        self.rec.set_timestamp_nanos_since_epoch(TIMELINE, t_ns);
    }

    /// Sets a duration timeline (e.g. simulated seconds) for what is logged next, s.
    pub fn set_seconds(&self, timeline: &'static str, t_s: f64) {
        self.rec.set_duration_secs(timeline, t_s);
    }

    /// Points at the current time with a radius, m.
    pub fn points_now(
        &self,
        entity: &str,
        points: &[[f32; 3]],
        rgb: [u8; 3],
        radius_m: f32,
    ) -> Result<()> {
        self.rec
            .log(
                entity,
                &rerun::Points3D::new(points.iter().copied())
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                    .with_radii([radius_m]),
            )
            .map_err(|e| self.err(e))
    }

    /// Labelled static points (e.g. goals), m.
    pub fn labelled_points(
        &self,
        entity: &str,
        points: &[[f32; 3]],
        labels: &[String],
        rgb: [u8; 3],
        radius_m: f32,
    ) -> Result<()> {
        self.rec
            .log_static(
                entity,
                &rerun::Points3D::new(points.iter().copied())
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                    .with_radii([radius_m])
                    .with_labels(labels.iter().map(String::as_str)),
            )
            .map_err(|e| self.err(e))
    }

    /// A pose at the current time drawn with axes of `length_m`.
    pub fn pose_axes(&self, entity: &str, pose: &Isometry3<f64>, length_m: f32) -> Result<()> {
        self.rec
            .log(entity, &transform(pose))
            .map_err(|e| self.err(e))?;
        self.rec
            .log(entity, &rerun::TransformAxes3D::new(length_m))
            .map_err(|e| self.err(e))
    }

    /// Sets a sequence timeline (e.g. `step`, `tick`) for what is logged next.
    pub fn set_sequence(&self, timeline: &'static str, index: i64) {
        self.rec.set_time_sequence(timeline, index);
    }

    /// A 3D line strip at the current time, m.
    pub fn strip(&self, entity: &str, points: &[[f32; 3]], rgb: [u8; 3]) -> Result<()> {
        self.rec
            .log(
                entity,
                &rerun::LineStrips3D::new([points.to_vec()])
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                    .with_radii([0.003]),
            )
            .map_err(|e| self.err(e))
    }

    /// A static 3D path through poses' positions, m.
    pub fn path(&self, entity: &str, poses: &[Isometry3<f64>], rgb: [u8; 3]) -> Result<()> {
        let strip: Vec<[f32; 3]> = poses.iter().map(position).collect();
        self.rec
            .log_static(
                entity,
                &rerun::LineStrips3D::new([strip])
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                    .with_radii([0.004]),
            )
            .map_err(|e| self.err(e))
    }

    /// A static 3D path through points, m.
    pub fn path_points(&self, entity: &str, points: &[[f32; 3]], rgb: [u8; 3]) -> Result<()> {
        self.rec
            .log_static(
                entity,
                &rerun::LineStrips3D::new([points.to_vec()])
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                    .with_radii([0.004]),
            )
            .map_err(|e| self.err(e))
    }

    /// Static points, m.
    pub fn points(&self, entity: &str, points: &[[f32; 3]], rgb: [u8; 3]) -> Result<()> {
        self.rec
            .log_static(
                entity,
                &rerun::Points3D::new(points.iter().copied())
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                    .with_radii([0.006]),
            )
            .map_err(|e| self.err(e))
    }

    /// A static pose (e.g. an anchor) as a transform with 15 cm axes.
    pub fn static_pose(&self, entity: &str, pose: &Isometry3<f64>) -> Result<()> {
        self.rec
            .log_static(entity, &transform(pose))
            .map_err(|e| self.err(e))?;
        self.rec
            .log_static(entity, &rerun::TransformAxes3D::new(0.15))
            .map_err(|e| self.err(e))
    }

    /// A pose at the current time.
    pub fn pose(&self, entity: &str, pose: &Isometry3<f64>) -> Result<()> {
        self.rec
            .log(entity, &transform(pose))
            .map_err(|e| self.err(e))
    }

    /// A scalar at the current time.
    pub fn scalar(&self, entity: &str, value: f64) -> Result<()> {
        if !value.is_finite() {
            return Ok(());
        }
        self.rec
            .log(entity, &rerun::Scalars::new([value]))
            .map_err(|e| self.err(e))
    }

    /// A JPEG image at the current time.
    pub fn jpeg(&self, entity: &str, bytes: &[u8]) -> Result<()> {
        self.rec
            .log(
                entity,
                &rerun::EncodedImage::from_file_contents(bytes.to_vec()),
            )
            .map_err(|e| self.err(e))
    }

    /// Sends `blueprint` as the layout the viewer opens the recording with (active and the
    /// default); the last one sent wins.
    pub fn blueprint(&self, blueprint: &rerun::blueprint::Blueprint) -> Result<()> {
        blueprint
            .send(
                &self.rec,
                rerun::blueprint::BlueprintActivation {
                    make_active: true,
                    make_default: true,
                },
            )
            .map_err(|e| self.err(e))
    }

    /// A text-log line at the current time; `warn` marks it as a warning.
    pub fn text(&self, entity: &str, text: &str, warn: bool) -> Result<()> {
        let level = if warn {
            rerun::TextLogLevel::WARN
        } else {
            rerun::TextLogLevel::INFO
        };
        self.rec
            .log(entity, &rerun::TextLog::new(text).with_level(level))
            .map_err(|e| self.err(e))
    }

    /// A static pinhole camera at `entity` (its images and 2D drawings go under it), from
    /// its intrinsics in px; the image plane drawn `plane_m` in front of the camera.
    pub fn pinhole(&self, entity: &str, k: &Pinhole, plane_m: f32) -> Result<()> {
        self.rec
            .log_static(
                entity,
                &rerun::Pinhole::from_focal_length_and_resolution(
                    [k.fx as f32, k.fy as f32],
                    [k.width as f32, k.height as f32],
                )
                .with_principal_point([k.cx as f32, k.cy as f32])
                .with_image_plane_distance(plane_m),
            )
            .map_err(|e| self.err(e))
    }

    /// 2D line strips at the current time (px; empty clears the entity).
    pub fn strips_2d(&self, entity: &str, strips: &[Vec<[f32; 2]>], rgb: [u8; 3]) -> Result<()> {
        self.rec
            .log(
                entity,
                &rerun::LineStrips2D::new(strips.iter().cloned())
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                    .with_radii([1.5]),
            )
            .map_err(|e| self.err(e))
    }

    /// A series' display name and colour (static).
    pub fn series_style(&self, entity: &str, name: &str, rgb: [u8; 3]) -> Result<()> {
        self.rec
            .log_static(
                entity,
                &rerun::SeriesLines::new()
                    .with_names([name])
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])]),
            )
            .map_err(|e| self.err(e))
    }

    /// Flushes everything to the file.
    pub fn flush(&self) -> Result<()> {
        self.rec.flush_blocking().map_err(|e| self.err(e))
    }
}

/// One 10 Hz frame of an ingested session, as the viewer shows it.
#[derive(Debug, Clone)]
pub struct IngestFrame<'a> {
    /// Grid stamp, ns.
    pub t_ns: i64,
    /// `T^{W_c}_{C_c}`.
    pub chest: Isometry3<f64>,
    /// `T^{W_c}_{C_h}`.
    pub hand: Isometry3<f64>,
    /// `T^{C_c}_{C_h}`.
    pub rel: Isometry3<f64>,
    /// Base SE(2) in `W_c`.
    pub base: Se2,
    /// Gripper aperture.
    pub gripper: f64,
    /// Chest JPEG (needed only on the frames the view shows images of, every
    /// `image_every`-th; may be empty on the others).
    pub chest_jpeg: Cow<'a, [u8]>,
    /// Hand JPEG, as `chest_jpeg`.
    pub hand_jpeg: Cow<'a, [u8]>,
    /// Each camera's image stamp minus the grid stamp (chest, hand), ms.
    pub image_dt_ms: [f64; 2],
}

/// A session's verdict, as the viewer's text log shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Whether every check passed.
    pub accepted: bool,
    /// The reasons it was rejected (`metric=value>limit` or a name).
    pub reasons: Vec<String>,
}

/// Everything ingest shows of one session.
#[derive(Debug, Clone)]
pub struct IngestView<'a> {
    /// Entity name of the session (file stem).
    pub name: String,
    /// `T^{W_c}_{I_c}(t)`.
    pub chest_vio: &'a Trajectory,
    /// `T^{W_h}_{I_h}(t)`.
    pub hand_vio: &'a Trajectory,
    /// `T^{W_c}_{W_h}`, when both nodes anchored.
    pub chest_world_from_hand_world: Option<Isometry3<f64>>,
    /// Board pose samples per node, each in its own VIO world.
    pub detections: [Vec<Isometry3<f64>>; 2],
    /// Per node: (image stamp ns, `T^{C}_{board}`) of each board detection, drawn over the
    /// images.
    pub board_in_camera: [Vec<(i64, Isometry3<f64>)>; 2],
    /// The board's outline in its own frame (its four outer corners), m.
    pub board_outline_m: Option<[[f64; 3]; 4]>,
    /// Per node: the camera's intrinsics, when the recording had them.
    pub intrinsics: [Option<Pinhole>; 2],
    /// Anchors `T̂^{W_i}_{tag}` per node.
    pub anchors: [Option<Isometry3<f64>>; 2],
    /// The 10 Hz frames.
    pub frames: Vec<IngestFrame<'a>>,
    /// Log every n-th frame's images (1: all). Default 5 (2 Hz).
    pub image_every: usize,
    /// The verdict and its reasons.
    pub verdict: Verdict,
    /// The largest image-to-grid offset the gate allows, ms (drawn beside the offsets).
    pub sync_limit_ms: f64,
}

/// The two nodes, in the order of every per-node array.
const NODES: [&str; 2] = ["chest", "hand"];

/// Logs one ingested session under `ingest/<name>/`.
pub fn log_ingest(rec: &Recorder, v: &IngestView) -> Result<()> {
    let root = format!("ingest/{}", v.name);
    let wc_from_wh = v.chest_world_from_hand_world;
    rec.path(
        &format!("{root}/vio/chest"),
        v.chest_vio.poses(),
        [30, 120, 255],
    )?;
    rec.path(
        &format!("{root}/vio/hand_own_world"),
        v.hand_vio.poses(),
        [160, 160, 160],
    )?;
    if let Some(a) = wc_from_wh {
        let mapped: Vec<Isometry3<f64>> = v.hand_vio.poses().iter().map(|p| a * p).collect();
        rec.path(&format!("{root}/vio/hand"), &mapped, [255, 120, 30])?;
    }
    for (i, node) in NODES.into_iter().enumerate() {
        let to_wc = if i == 0 {
            Some(Isometry3::identity())
        } else {
            wc_from_wh
        };
        let Some(to_wc) = to_wc else { continue };
        let pts: Vec<[f32; 3]> = v.detections[i]
            .iter()
            .map(|p| position(&(to_wc * p)))
            .collect();
        rec.points(
            &format!("{root}/detections/{node}"),
            &pts,
            if i == 0 {
                [30, 200, 255]
            } else {
                [255, 200, 30]
            },
        )?;
        if let Some(anchor) = v.anchors[i] {
            rec.static_pose(&format!("{root}/anchor/{node}"), &(to_wc * anchor))?;
        }
    }
    for (i, node) in NODES.into_iter().enumerate() {
        if let Some(k) = &v.intrinsics[i] {
            rec.pinhole(&format!("{root}/decoupled/{node}"), k, 0.25)?;
        }
    }
    let ground: Vec<Isometry3<f64>> = v
        .frames
        .iter()
        .map(|f| Isometry3::translation(f.base.x_m, f.base.y_m, 0.0))
        .collect();
    rec.path(&format!("{root}/decoupled/base"), &ground, [40, 200, 80])?;
    let rel: Vec<Isometry3<f64>> = v.frames.iter().map(|f| f.rel).collect();
    rec.path(&format!("{root}/decoupled/rel_hand"), &rel, [200, 40, 200])?;
    for (node, rgb) in [("chest", [30, 120, 255]), ("hand", [255, 120, 30])] {
        rec.series_style(
            &format!("{root}/metrics/image_offset_ms/{node}"),
            &format!("{node} image − grid (ms)"),
            rgb,
        )?;
    }
    rec.series_style(
        &format!("{root}/metrics/image_offset_ms/limit"),
        "limit (sync_max_ms)",
        [220, 40, 40],
    )?;
    rec.series_style(&format!("{root}/gripper"), "gripper aperture", [20, 20, 20])?;
    let period_ns = match v.frames.as_slice() {
        [a, b, ..] => (b.t_ns - a.t_ns).max(1),
        _ => 100_000_000,
    };
    for (k, f) in v.frames.iter().enumerate() {
        rec.set_time_ns(f.t_ns);
        if k == 0 {
            log_verdict(rec, &root, &v.verdict)?;
        }
        rec.pose_axes(&format!("{root}/decoupled/chest"), &f.chest, 0.1)?;
        rec.pose_axes(&format!("{root}/decoupled/hand"), &f.hand, 0.06)?;
        rec.pose_axes(
            &format!("{root}/decoupled/base_pose"),
            &Isometry3::from_parts(
                mumi_kinematics::Translation3::new(f.base.x_m, f.base.y_m, 0.0),
                mumi_kinematics::UnitQuaternion::from_axis_angle(
                    &mumi_kinematics::Vector3::z_axis(),
                    f.base.yaw_rad,
                ),
            ),
            0.2,
        )?;
        rec.scalar(&format!("{root}/gripper"), f.gripper)?;
        for (i, node) in NODES.into_iter().enumerate() {
            rec.scalar(
                &format!("{root}/metrics/image_offset_ms/{node}"),
                f.image_dt_ms[i],
            )?;
        }
        if k == 0 || k + 1 == v.frames.len() {
            rec.scalar(
                &format!("{root}/metrics/image_offset_ms/limit"),
                v.sync_limit_ms,
            )?;
        }
        if k % v.image_every.max(1) == 0 {
            for (i, (node, jpeg)) in [("chest", &f.chest_jpeg), ("hand", &f.hand_jpeg)]
                .into_iter()
                .enumerate()
            {
                rec.jpeg(&format!("{root}/decoupled/{node}/image"), jpeg)?;
                let outline = board_outline_at(v, i, f.t_ns, period_ns);
                rec.strips_2d(
                    &format!("{root}/decoupled/{node}/board"),
                    &outline,
                    [40, 230, 60],
                )?;
            }
        }
    }
    Ok(())
}

/// The text log's verdict line: `accepted`, or `rejected: reason, reason`.
fn log_verdict(rec: &Recorder, root: &str, v: &Verdict) -> Result<()> {
    let line = if v.accepted {
        "accepted".to_owned()
    } else {
        format!("rejected: {}", v.reasons.join(", "))
    };
    rec.text(&format!("{root}/verdict"), &line, !v.accepted)
}

/// The board outline node `node` saw in the image nearest `t_ns` (within half a grid
/// period), projected with its pinhole; empty when it saw none then.
fn board_outline_at(v: &IngestView, node: usize, t_ns: i64, period_ns: i64) -> Vec<Vec<[f32; 2]>> {
    let (Some(k), Some(outline)) = (&v.intrinsics[node], &v.board_outline_m) else {
        return Vec::new();
    };
    let Some((_, camera_from_board)) = v.board_in_camera[node]
        .iter()
        .filter(|(t, _)| (t - t_ns).abs() <= period_ns / 2)
        .min_by_key(|(t, _)| (t - t_ns).abs())
    else {
        return Vec::new();
    };
    let corners: Option<Vec<[f32; 2]>> = outline
        .iter()
        .chain(outline.first())
        .map(|c| {
            let p = camera_from_board * mumi_kinematics::Point3::from(Vector3::from(*c));
            k.project(&p.coords)
        })
        .collect();
    corners.map(|c| vec![c]).unwrap_or_default()
}

/// The ingest recording's layout: one tab per session (`names` as [`IngestView::name`]),
/// each with the session in the chest world `W_c` (chest, hand and base poses with axes,
/// both VIO trajectories, board detections and anchors, camera frustums with their images),
/// both cameras with the board outline drawn over the images, the hand trajectory in its own
/// VIO world `W_h`, the image offsets against their limit and the gripper, and the verdict.
pub fn ingest_blueprint(names: &[String]) -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        ContainerLike, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextLogView, TimeSeriesView,
        Vertical,
    };
    let tabs: Vec<ContainerLike> = names
        .iter()
        .map(|name| {
            let root = format!("ingest/{name}");
            let world = Spatial3DView::new(format!("{name}: chest world W_c"))
                .with_origin(root.clone())
                .with_contents([
                    format!("+ {root}/**"),
                    format!("- {root}/vio/hand_own_world"),
                    format!("- {root}/gripper"),
                    format!("- {root}/metrics/**"),
                    format!("- {root}/verdict"),
                ]);
            let camera = |node: &str| {
                Spatial2DView::new(format!("{node} camera"))
                    .with_origin(format!("{root}/decoupled/{node}"))
            };
            let own = Spatial3DView::new("hand VIO, its own world W_h")
                .with_origin(format!("{root}/vio/hand_own_world"));
            let offsets = TimeSeriesView::new("image − grid offset (ms) and limit")
                .with_origin(format!("{root}/metrics"));
            let gripper =
                TimeSeriesView::new("gripper aperture").with_origin(format!("{root}/gripper"));
            let verdict = TextLogView::new("verdict").with_origin(format!("{root}/verdict"));
            Horizontal::new([
                world.into(),
                Vertical::new([camera("chest").into(), camera("hand").into()]).into(),
                Vertical::new([own.into(), offsets.into(), gripper.into(), verdict.into()]).into(),
            ])
            .with_column_shares([2.0, 1.2, 1.0])
            .with_name(name.clone())
            .into()
        })
        .collect();
    rerun::blueprint::Blueprint::new(Tabs::new(tabs))
        .with_auto_views(false)
        .with_time_panel(rerun::blueprint::TimePanel::new().with_timeline(TIMELINE))
}

/// One training record, as the viewer shows it.
#[derive(Debug, Clone, Copy)]
pub enum TrainView<'a> {
    /// An optimiser step: its ε-prediction loss and learning rate, on the `step` timeline.
    Step {
        /// Steps done.
        step: u64,
        /// Loss.
        loss: f64,
        /// Learning rate.
        lr: f64,
    },
    /// An epoch's validation loss (EMA weights), at the step it ended.
    Validation {
        /// Loss.
        loss: f64,
    },
    /// Chunks sampled at an epoch's end beside their labels, hand positions in the frame the
    /// labels use, m, on the `epoch` timeline.
    Chunks {
        /// The epoch.
        epoch: usize,
        /// Sampled chunks' hand positions.
        sampled: &'a [Vec<[f64; 3]>],
        /// The labels' hand positions.
        label: &'a [Vec<[f64; 3]>],
    },
}

/// Logs a training record: `train/loss`, `train/lr`, `val/loss`, `chunks/<i>/sampled` and
/// `chunks/<i>/label`; with the first chunks, the layout ([`train_blueprint`]).
pub fn log_train(rec: &Recorder, v: &TrainView) -> Result<()> {
    match *v {
        TrainView::Step { step, loss, lr } => {
            if rec.first("train styles") {
                rec.series_style("train/loss", "train loss (ε-prediction)", [40, 110, 220])?;
                rec.series_style("val/loss", "validation loss (EMA)", [230, 120, 40])?;
                rec.series_style("train/lr", "learning rate", [90, 90, 90])?;
            }
            rec.set_sequence("step", step as i64);
            rec.scalar("train/loss", loss)?;
            rec.scalar("train/lr", lr)
        }
        TrainView::Validation { loss } => rec.scalar("val/loss", loss),
        TrainView::Chunks {
            epoch,
            sampled,
            label,
        } => {
            if rec.first("train blueprint") {
                rec.blueprint(&train_blueprint(sampled.len().min(label.len())))?;
            }
            rec.set_sequence("epoch", epoch as i64);
            let f = |v: &[[f64; 3]]| -> Vec<[f32; 3]> {
                v.iter().map(|p| p.map(|x| x as f32)).collect()
            };
            for (i, (s, l)) in sampled.iter().zip(label).enumerate() {
                rec.strip(&format!("chunks/{i}/sampled"), &f(s), [230, 120, 40])?;
                rec.strip(&format!("chunks/{i}/label"), &f(l), [60, 160, 230])?;
            }
            Ok(())
        }
    }
}

/// The training recording's layout: train and validation loss in one plot, the learning
/// rate below, and each of the `chunks` sampled chunks beside its label in its own view.
pub fn train_blueprint(chunks: usize) -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{Grid, Horizontal, Spatial3DView, TimeSeriesView, Vertical};
    let losses = TimeSeriesView::new("loss: train and validation")
        .with_origin("/")
        .with_contents(["+ /train/loss", "+ /val/loss"]);
    let lr = TimeSeriesView::new("learning rate")
        .with_origin("/")
        .with_contents(["+ /train/lr"]);
    let views = (0..chunks).map(|i| {
        Spatial3DView::new(format!("chunk {i}: sampled (orange) vs label (blue)"))
            .with_origin(format!("chunks/{i}"))
            .into()
    });
    rerun::blueprint::Blueprint::new(Horizontal::new([
        Vertical::new([losses.into(), lr.into()])
            .with_row_shares([2.0, 1.0])
            .into(),
        Grid::new(views).into(),
    ]))
    .with_auto_views(false)
    .with_time_panel(rerun::blueprint::TimePanel::new().with_timeline("step"))
}
