//! Rerun recording helpers: the one place that names entity paths and archetypes, so every
//! stage's `.rrd` is laid out alike (DESIGN.md §8). Open a recording with the Rerun viewer of
//! the same version as the `rerun` crate (0.36.3): `rerun FILE.rrd`.
//!
//! ## Layout
//! ```text
//! ingest/<session>/
//!   vio/chest, vio/hand         both VIO trajectories in W_c (hand mapped by the anchor)
//!   vio/hand_own_world          the hand trajectory as recorded, in W_h
//!   detections/chest|hand       every board pose sample T^{W}_{tag}, in W_c
//!   anchor/chest|hand           the robust anchors T̂^{W_c}_{tag}
//!   decoupled/base              the chest SE(2) path on the ground (z = 0)
//!   decoupled/chest, …/hand     camera poses over time, with their 10 Hz images
//!   decoupled/rel_hand          the chest-relative hand path T^{C_c}_{C_h}
//!   gripper                     aperture over time (scalar)
//! ```
//! Time is the `time` timeline: the sessions' own stamps (ns since the epoch).
//!
//! ```text
//! train/loss, train/lr        every optimiser step, on the `step` timeline
//! val/loss                    every epoch's validation loss
//! chunks/<i>/sampled|label    sampled and labelled hand paths at each epoch's end (`epoch`)
//! ```
//!
//! The deploy layout (`deploy/ep<NNN>/…`) is in [`deploy`].
#![warn(missing_docs)]

pub mod deploy;

use std::path::Path;

use mumi_kinematics::{Isometry3, Se2, Trajectory};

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

/// A recording written to an `.rrd` file.
pub struct Recorder {
    rec: rerun::RecordingStream,
    path: std::path::PathBuf,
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
    pub fn to_file(app: &'static str, path: &Path) -> Result<Self> {
        let rec = rerun::RecordingStreamBuilder::new(app)
            .save(path)
            .map_err(|e| Error::Rerun {
                reason: e.to_string(),
                path: path.to_path_buf(),
            })?;
        Ok(Self {
            rec,
            path: path.to_path_buf(),
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> Error {
        Error::Rerun {
            reason: e.to_string(),
            path: self.path.clone(),
        }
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

    /// A static pose (e.g. an anchor) as a transform with axes.
    pub fn static_pose(&self, entity: &str, pose: &Isometry3<f64>) -> Result<()> {
        self.rec
            .log_static(entity, &transform(pose))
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
    /// Chest JPEG.
    pub chest_jpeg: &'a [u8],
    /// Hand JPEG.
    pub hand_jpeg: &'a [u8],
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
    /// Anchors `T̂^{W_i}_{tag}` per node.
    pub anchors: [Option<Isometry3<f64>>; 2],
    /// The 10 Hz frames.
    pub frames: Vec<IngestFrame<'a>>,
    /// Log every n-th frame's images (1: all). Default 5 (2 Hz).
    pub image_every: usize,
}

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
    for (i, node) in ["chest", "hand"].into_iter().enumerate() {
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
    let ground: Vec<Isometry3<f64>> = v
        .frames
        .iter()
        .map(|f| Isometry3::translation(f.base.x_m, f.base.y_m, 0.0))
        .collect();
    rec.path(&format!("{root}/decoupled/base"), &ground, [40, 200, 80])?;
    let rel: Vec<Isometry3<f64>> = v.frames.iter().map(|f| f.rel).collect();
    rec.path(&format!("{root}/decoupled/rel_hand"), &rel, [200, 40, 200])?;
    for (k, f) in v.frames.iter().enumerate() {
        rec.set_time_ns(f.t_ns);
        rec.pose(&format!("{root}/decoupled/chest"), &f.chest)?;
        rec.pose(&format!("{root}/decoupled/hand"), &f.hand)?;
        rec.pose(
            &format!("{root}/decoupled/base_pose"),
            &Isometry3::from_parts(
                mumi_kinematics::Translation3::new(f.base.x_m, f.base.y_m, 0.0),
                mumi_kinematics::UnitQuaternion::from_axis_angle(
                    &mumi_kinematics::Vector3::z_axis(),
                    f.base.yaw_rad,
                ),
            ),
        )?;
        rec.scalar(&format!("{root}/gripper"), f.gripper)?;
        if k % v.image_every.max(1) == 0 {
            rec.jpeg(&format!("{root}/images/chest"), f.chest_jpeg)?;
            rec.jpeg(&format!("{root}/images/hand"), f.hand_jpeg)?;
        }
    }
    Ok(())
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
/// `chunks/<i>/label`.
pub fn log_train(rec: &Recorder, v: &TrainView) -> Result<()> {
    match *v {
        TrainView::Step { step, loss, lr } => {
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
