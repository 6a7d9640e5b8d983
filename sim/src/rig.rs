//! The synthetic capture rig: an operator script played through two camera+IMU nodes, written
//! as the real rig writes sessions (DESIGN.md §5), with the ground truth beside it.
//!
//! Each node's VIO output is its IMU pose in its own gravity-aligned world `W_i` (a random yaw
//! and offset from `G`) with white noise, a random-walk drift and a covariance that grows with
//! it; the IMU sees the true motion plus noise and bias; images are rendered from the true
//! camera poses at their exposure stamps.

use std::f64::consts::PI;
use std::io::Write;
use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use mumi_kinematics::{Se2, quat_to_wxyz};
use mumi_session::msgs::{self, Header, Time};
use mumi_session::{
    BoardSpec, ChunkCompression, Intrinsics, Node, SessionMeta, SessionWriter, Stream, TopicNames,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::Serialize;

use crate::fiducials::marker_texture;
use crate::motion::{ChestMount, Event, GRIP_POINT_IN_HAND, Gait, Motion, OperatorState};
use crate::render::{Quad, Texture, box_quads, encode_jpeg, render};
use crate::scene::{SceneSpec, StartJitter};
use crate::task::Task;
use crate::tasks::{CARRY, Operator, script};
use crate::world::{self, World};
use crate::{Error, Result};

/// A fault to put into a session, each one a way real recordings break.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Fault {
    /// The hand VIO diverges half-way: its covariance blows up and its position jumps.
    VioDiverged,
    /// The board is never in view (it is not in the room).
    NoBoard,
    /// The file is cut in the middle of a chunk, as when a recorder dies.
    Truncated,
    /// The hand node's stamps jump forward by 1.5 s at 40 % of the session.
    TimeJump,
    /// Bursts of image frames are lost on both nodes (about a quarter of them).
    DroppedFrames,
    /// One byte flipped in the middle of the chunk at 20 % of the file, as a bad sector or a
    /// bit error in transfer leaves it: that chunk fails its CRC, the rest of the file and
    /// its index are intact.
    DamagedChunk,
}

impl Fault {
    /// Every fault.
    pub const ALL: [Fault; 6] = [
        Fault::VioDiverged,
        Fault::NoBoard,
        Fault::Truncated,
        Fault::TimeJump,
        Fault::DroppedFrames,
        Fault::DamagedChunk,
    ];

    /// The command-line name, e.g. `vio-diverged`.
    pub fn name(self) -> &'static str {
        match self {
            Fault::VioDiverged => "vio-diverged",
            Fault::NoBoard => "no-board",
            Fault::Truncated => "truncated",
            Fault::TimeJump => "time-jump",
            Fault::DroppedFrames => "dropped-frames",
            Fault::DamagedChunk => "damaged-chunk",
        }
    }
}

/// VIO error model of one node.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VioNoise {
    /// White position noise, m.
    pub position_sigma_m: f64,
    /// White rotation noise, rad.
    pub rotation_sigma_rad: f64,
    /// Position random-walk drift, m/√s.
    pub drift_m_per_sqrt_s: f64,
    /// Yaw random-walk drift, rad/√s.
    pub yaw_drift_rad_per_sqrt_s: f64,
}

impl Default for VioNoise {
    fn default() -> Self {
        Self {
            position_sigma_m: 0.0005,
            rotation_sigma_rad: 0.0004,
            drift_m_per_sqrt_s: 0.0003,
            yaw_drift_rad_per_sqrt_s: 0.00005,
        }
    }
}

/// How the synthetic rig records. Defaults follow the fixtures: 640x400 at 30 Hz, IMU at
/// 200 Hz, VIO at 30 Hz, the hand clock 7 ms behind, the fixtures' board and markers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigConfig {
    /// Image width, px. Default 640.
    pub width: u32,
    /// Image height, px. Default 400.
    pub height: u32,
    /// The chest camera's horizontal focal length at 640 px wide, px; scaled with the
    /// width. Default 380 (an 80° horizontal field of view).
    pub fx_at_640: f64,
    /// The hand camera's, px at 640 px wide. Default 380, as the chest's. A wider view
    /// (UMI's wrist GoPro has a 155° fisheye) shows what an object held in the gripper
    /// hides from a narrow one: the cup below the tea bag it carries. See
    /// [`RigConfig::fx_at_640_for_fov_deg`].
    pub hand_fx_at_640: f64,
    /// Camera rate, Hz. Default 30.
    pub fps: f64,
    /// IMU rate, Hz. Default 200.
    pub imu_hz: f64,
    /// Hand clock offset behind the chest, s. Default 0.007.
    pub hand_offset_s: f64,
    /// JPEG quality. Default 85.
    pub jpeg_quality: i32,
    /// VIO error model. Default [`VioNoise::default`].
    pub vio: VioNoise,
    /// Gyro white noise, rad/s. Default 0.002.
    pub gyro_sigma_radps: f64,
    /// Accelerometer white noise, m/s². Default 0.02.
    pub accel_sigma_mps2: f64,
    /// The board. Default DICT_4X4_50, 5x7 squares of 0.10 m, markers 0.075 m.
    pub board: BoardSpec,
    /// Fingertip marker ids. Default 40, 41.
    pub finger_marker_ids: [i32; 2],
    /// Fingertip marker black-square side, m. Default 0.016.
    pub finger_marker_m: f64,
    /// Fingertip distance open / closed, m. Default 0.100 / 0.030.
    pub gripper_open_m: f64,
    /// See `gripper_open_m`.
    pub gripper_closed_m: f64,
    /// Chunk compression. Default zstd.
    #[serde(skip)]
    pub compression: ChunkCompression,
    /// Session start stamp, ns. Default 2025-12-12T08:00:00Z.
    pub t0_ns: i64,
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            width: 640,
            height: 400,
            fx_at_640: 380.0,
            hand_fx_at_640: 380.0,
            fps: 30.0,
            imu_hz: 200.0,
            hand_offset_s: 0.007,
            jpeg_quality: 85,
            vio: VioNoise::default(),
            gyro_sigma_radps: 0.002,
            accel_sigma_mps2: 0.02,
            board: BoardSpec {
                dictionary: "DICT_4X4_50".into(),
                squares_x: 5,
                squares_y: 7,
                square_m: 0.1,
                marker_m: 0.075,
            },
            finger_marker_ids: [40, 41],
            finger_marker_m: 0.016,
            gripper_open_m: 0.1,
            gripper_closed_m: 0.03,
            compression: ChunkCompression::Zstd,
            t0_ns: 1_765_526_400_000_000_000,
        }
    }
}

impl RigConfig {
    /// The focal length at 640 px wide of a pinhole camera with horizontal field of view
    /// `fov_deg`, px (in `(0, 180)` degrees).
    pub fn fx_at_640_for_fov_deg(fov_deg: f64) -> f64 {
        320.0 / (0.5 * fov_deg.to_radians()).tan()
    }

    /// The intrinsics of a camera.
    pub fn intrinsics(&self, node: Node) -> Intrinsics {
        let fx_at_640 = match node {
            Node::Chest => self.fx_at_640,
            Node::Hand => self.hand_fx_at_640,
        };
        let f = fx_at_640 * f64::from(self.width) / 640.0;
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: f,
            fy: f,
            cx: f64::from(self.width) / 2.0,
            cy: f64::from(self.height) / 2.0,
            distortion: vec![0.0; 5],
            frame_id: format!("{}_color_optical_frame", node.name()),
        }
    }

    /// `T^{I_i}_{C_i}`: the camera-to-IMU extrinsic of a node (as the fixtures': a few
    /// millimetres and under a degree).
    pub fn imu_from_camera(&self, node: Node) -> Isometry3<f64> {
        match node {
            Node::Chest => Isometry3::from_parts(
                Translation3::new(0.012, -0.004, 0.006),
                UnitQuaternion::from_euler_angles(0.0105, -0.0069, 0.0053),
            ),
            Node::Hand => Isometry3::from_parts(
                Translation3::new(-0.01, 0.003, 0.005),
                UnitQuaternion::from_euler_angles(-0.0087, 0.0052, -0.014),
            ),
        }
    }

    /// The session record of a demonstration `duration_s` long: the rig's calibration, and
    /// in `extra` the scene (`scene`, JSON of [`SceneSpec`]) and the task segment's stamps on
    /// the chest clock (`task_start_ns`, `task_end_ns`).
    fn meta(&self, scene: &Scene, duration_s: f64) -> SessionMeta {
        let [a, b] = scene.task_span_s;
        let stamp = |t: f64| (self.t0_ns + (t.min(duration_s) * 1e9).round() as i64).to_string();
        let extra = [
            ("scene".to_owned(), scene.spec.to_json()),
            ("task_start_ns".to_owned(), stamp(a)),
            ("task_end_ns".to_owned(), stamp(b)),
        ]
        .into_iter()
        .collect();
        SessionMeta {
            task: scene.spec.task.name().into(),
            operator: "synthetic".into(),
            board: self.board.clone(),
            finger_marker_ids: self.finger_marker_ids,
            finger_marker_m: self.finger_marker_m,
            gripper_open_m: self.gripper_open_m,
            gripper_closed_m: self.gripper_closed_m,
            rig: "mobile-umi-sim/2".into(),
            extra,
        }
    }
}

/// One session to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSpec {
    /// File stem, e.g. `sim-s0-000-tea_bag_placement`.
    pub name: String,
    /// The task.
    pub task: Task,
    /// The session's own seed.
    pub seed: u64,
    /// Length, s; `None` for the task's nominal length. The script is slowed down or sped up
    /// (at most 2x) to fit, and cut where it is still longer.
    pub seconds: Option<f64>,
    /// A fault to put in.
    pub fault: Option<Fault>,
    /// How the operator aims. Default [`Operator::default`] (on the marks).
    pub operator: Operator,
}

/// What a simulated session wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionOutput {
    /// The session file.
    pub mcap: PathBuf,
    /// Ground truth at 100 Hz (fixture columns).
    pub truth_csv: PathBuf,
    /// Fixed transforms and arguments.
    pub truth_json: PathBuf,
    /// Camera frames written, both nodes.
    pub frames: usize,
    /// Length, s.
    pub seconds: f64,
    /// Bytes of the session file.
    pub bytes: u64,
}

/// Derives the seed of session `index` from a run seed (SplitMix64).
pub fn session_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(index + 1));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The room of a scene as the cameras see it: the world (furniture, board, objects at their
/// initial poses) and the gripper's fingers and fingertip markers, rendered with the hand
/// and the objects wherever the caller has them (an operator's, or the simulated robot's).
pub struct Stage {
    /// The room.
    pub world: World,
    /// Fingertip marker textures and their full side, m.
    markers: [(Texture, f64); 2],
    finger: Texture,
    gripper_open_m: f64,
    gripper_closed_m: f64,
}

impl Stage {
    /// The room of `scene` as the rig `cfg` records it; `board` false leaves the board out
    /// (the `no-board` fault).
    pub fn new(scene: &SceneSpec, cfg: &RigConfig, board: bool) -> Result<Self> {
        let world = world::build(board.then_some(&cfg.board), scene.objects()?)?;
        let marker = |i: usize| {
            marker_texture(
                &cfg.board.dictionary,
                cfg.finger_marker_ids[i],
                cfg.finger_marker_m,
            )
        };
        Ok(Self {
            world,
            markers: [marker(0)?, marker(1)?],
            finger: Texture::solid([90, 90, 95])?,
            gripper_open_m: cfg.gripper_open_m,
            gripper_closed_m: cfg.gripper_closed_m,
        })
    }

    /// The fingertip distance at an aperture, m.
    pub fn finger_distance_m(&self, aperture: f64) -> f64 {
        self.gripper_closed_m + aperture * (self.gripper_open_m - self.gripper_closed_m)
    }

    /// The gripper's quads (fingers and fingertip markers) for a hand pose and aperture.
    fn gripper_quads(&self, world_from_hand: &Isometry3<f64>, aperture: f64) -> Vec<Quad> {
        let d = self.finger_distance_m(aperture);
        let [gx, gy, gz] = GRIP_POINT_IN_HAND;
        let mut quads = Vec::with_capacity(14);
        for (i, side) in [-1.0, 1.0].into_iter().enumerate() {
            let (texture, side_m) = &self.markers[i];
            let centre = Point3::new(gx + side * d / 2.0, gy, gz);
            let local = Quad::facing(
                centre,
                -Vector3::z(),
                -Vector3::y(),
                *side_m,
                *side_m,
                texture.clone(),
            );
            quads.push(
                Quad {
                    world_from_quad: world_from_hand * local.world_from_quad,
                    ..local
                }
                .with_depth_bias(0.15),
            );
            // The finger: a bar outboard of its marker, from the gripper body to the tip.
            let bar = Isometry3::translation(
                gx + side * (d / 2.0 + side_m * 0.5 + 0.008),
                gy,
                gz - 0.035,
            );
            quads.extend(
                box_quads(
                    &(world_from_hand * bar),
                    Vector3::new(0.012, 0.012, 0.07),
                    &[
                        self.finger.clone(),
                        self.finger.clone(),
                        self.finger.clone(),
                    ],
                )
                .into_iter()
                .map(|q| q.with_depth_bias(0.1)),
            );
        }
        quads
    }

    /// Renders a camera with the hand (gripper) and the objects where the caller says; with
    /// `lights` off (the switch pressed) the room is as dark as [`LIGHTS_OFF_GAIN`] makes it.
    pub fn render_with(
        &self,
        k: &Intrinsics,
        world_from_camera: &Isometry3<f64>,
        world_from_hand: &Isometry3<f64>,
        aperture: f64,
        object_poses: &[Isometry3<f64>],
        lights: Lights,
    ) -> Result<opencv::core::Mat> {
        let mut dynamic: Vec<Quad> = self.gripper_quads(world_from_hand, aperture);
        for (object, pose) in self.world.objects.iter().zip(object_poses) {
            dynamic.extend(object.quads_at(pose));
        }
        let all: Vec<&Quad> = self
            .world
            .static_quads
            .iter()
            .chain(dynamic.iter())
            .collect();
        let lit = render(&all, k, world_from_camera, self.world.background)?;
        match lights {
            Lights::On => Ok(lit),
            Lights::Off => {
                let mut dark = opencv::core::Mat::default();
                opencv::prelude::MatTraitConst::convert_to(
                    &lit,
                    &mut dark,
                    -1,
                    LIGHTS_OFF_GAIN,
                    0.0,
                )
                .map_err(|source| Error::OpenCv {
                    what: "lights off",
                    source,
                })?;
                Ok(dark)
            }
        }
    }
}

/// Whether the room's light is on. Turning it off is what pressing the switch does, and the
/// cameras see it: without that, the scene after the press looks exactly as before it, and a
/// policy that sees one frame cannot tell "reach for the switch" from "done, step back".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lights {
    /// The ceiling light is on (every scene starts so).
    On,
    /// The switch has been pressed: only the daylight is left.
    Off,
}

/// Image brightness with the ceiling light off, as a share of the lit image's. 0.6: the room
/// is visibly darker to both cameras, and the ChArUco board of the closing gesture is still
/// detected.
pub const LIGHTS_OFF_GAIN: f64 = 0.6;

/// A demonstration: its scene, the room, the operator's motion, and the objects moving as
/// the script grasps and releases them.
pub struct Scene {
    /// What the demonstration is set in.
    pub spec: SceneSpec,
    /// The room.
    pub stage: Stage,
    /// The operator.
    pub motion: Motion,
    /// When the task starts and ends (the board gestures around it are not the task), s.
    pub task_span_s: [f64; 2],
    /// (object, grasp time, release or drop time, hand_from_object, dropped: back where it
    /// lay at the start after that time)
    carried: Vec<(usize, f64, f64, Isometry3<f64>, bool)>,
}

impl Scene {
    fn new(spec: SceneSpec, stage: Stage, motion: Motion, task_span_s: [f64; 2]) -> Self {
        let objects = &stage.world.objects;
        let mut carried = Vec::new();
        for (t, event) in motion.events() {
            if let Event::Grasp(name) = event
                && let Some(i) = objects.iter().position(|o| &o.name == name)
            {
                let (release, dropped) = motion
                    .events()
                    .iter()
                    .find_map(|(tr, e)| match e {
                        Event::Release(n) if *tr > *t && n == name => Some((*tr, false)),
                        Event::Drop(n) if *tr > *t && n == name => Some((*tr, true)),
                        _ => None,
                    })
                    .unwrap_or((f64::INFINITY, false));
                let hand_from_object =
                    motion.at(*t).world_from_hand.inverse() * objects[i].world_from_object;
                carried.push((i, *t, release, hand_from_object, dropped));
            }
        }
        Self {
            spec,
            stage,
            motion,
            task_span_s,
            carried,
        }
    }

    /// Where each object is at `t`, s.
    pub fn object_poses(&self, t: f64) -> Vec<Isometry3<f64>> {
        let mut poses: Vec<Isometry3<f64>> = self
            .stage
            .world
            .objects
            .iter()
            .map(|o| o.world_from_object)
            .collect();
        for &(i, t_grasp, t_release, hand_from_object, dropped) in &self.carried {
            if dropped && t >= t_release {
                poses[i] = self.stage.world.objects[i].world_from_object;
            } else if t >= t_grasp {
                let t_hand = t.min(t_release);
                poses[i] = self.motion.at(t_hand).world_from_hand * hand_from_object;
            }
        }
        poses
    }

    /// The fingertip distance at an aperture, m.
    pub fn finger_distance_m(&self, aperture: f64) -> f64 {
        self.stage.finger_distance_m(aperture)
    }

    /// Renders a camera at `world_from_camera` at time `t`.
    pub fn render(
        &self,
        k: &Intrinsics,
        world_from_camera: &Isometry3<f64>,
        t: f64,
        state: &OperatorState,
    ) -> Result<opencv::core::Mat> {
        self.stage.render_with(
            k,
            world_from_camera,
            &state.world_from_hand,
            state.aperture,
            &self.object_poses(t),
            self.lights(t),
        )
    }

    /// The room's light at `t`, s: off from the operator's press of the switch on.
    pub fn lights(&self, t: f64) -> Lights {
        let pressed = self
            .motion
            .events()
            .iter()
            .any(|(tp, e)| *tp <= t && matches!(e, Event::Press(_)));
        if pressed { Lights::Off } else { Lights::On }
    }
}

/// Builds the demonstration of a session spec: the scene drawn by the paper's protocol
/// (objects reset by hand, the start within 10 cm and ±15°), the operator's script in it,
/// and the rest of the session's random stream.
pub fn scene(spec: &SessionSpec, cfg: &RigConfig) -> Result<(Scene, ChaCha8Rng)> {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let scene_spec = SceneSpec::draw(spec.task, spec.seed, StartJitter::PAPER, &mut rng);
    let task = script(&scene_spec, &spec.operator, &mut rng)?;
    let stage = Stage::new(&scene_spec, cfg, spec.fault != Some(Fault::NoBoard))?;
    let nominal = task.nominal_duration_s();
    // Slower or faster to fit the length asked for, but not more than twice as fast: a
    // shorter session is the start of a demonstration.
    let scale = spec.seconds.map(|s| (s / nominal).max(0.5)).unwrap_or(1.0);
    let gait = Gait {
        phase_rad: [0.0; 4].map(|_: f64| rng.random_range(0.0..2.0 * PI)),
        ..Gait::default()
    };
    let motion = Motion::compile(
        task.start,
        &task.steps,
        scale,
        ChestMount::default(),
        gait,
        CARRY,
        1.0,
    );
    let span = task.task_span_s().map(|t| t * scale);
    Ok((Scene::new(scene_spec, stage, motion, span), rng))
}

/// Per-node sampling: the node's stamps are `t0 + offset + k / rate`, in the common clock.
#[derive(Debug, Clone, Copy)]
struct Clock {
    offset_s: f64,
    /// Stamps after `jump_at_s` are shifted by `jump_s` (the time-jump fault).
    jump_at_s: f64,
    jump_s: f64,
}

impl Clock {
    fn stamp_ns(&self, t0_ns: i64, t: f64) -> i64 {
        let shift = if t >= self.jump_at_s {
            self.jump_s
        } else {
            0.0
        };
        t0_ns + ((t + shift) * 1e9).round() as i64
    }
}

fn times(offset_s: f64, rate_hz: f64, duration_s: f64) -> Vec<f64> {
    let n = ((duration_s - offset_s) * rate_hz).floor().max(0.0) as usize + 1;
    (0..n)
        .map(|k| offset_s + k as f64 / rate_hz)
        .filter(|&t| t <= duration_s)
        .collect()
}

/// A message to write, with its log time.
enum Out {
    Image(Node, usize),
    Imu(Node, msgs::Imu),
    Odom(Node, Box<msgs::Odometry>),
    Info(Node, msgs::CameraInfo),
    Tf(msgs::TfMessage),
}

fn ros_quat(q: &UnitQuaternion<f64>) -> msgs::Quaternion {
    msgs::Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn ros_vec(v: &Vector3<f64>) -> msgs::Vector3 {
    msgs::Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn header(stamp_ns: i64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: frame.into(),
    }
}

/// The IMU reading of a node at `t`: angular velocity and specific force in the IMU frame,
/// by central differences of the true IMU pose.
fn imu_truth(
    scene: &Scene,
    node: Node,
    imu_from_camera: &Isometry3<f64>,
    t: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let pose = |t: f64| {
        let s = scene.motion.at(t);
        let cam = match node {
            Node::Chest => s.world_from_chest,
            Node::Hand => s.world_from_hand,
        };
        cam * imu_from_camera.inverse()
    };
    let h = 2e-3;
    let (a, b, c) = (pose(t - h), pose(t), pose(t + h));
    let omega = (a.rotation.inverse() * c.rotation).scaled_axis() / (2.0 * h);
    let acc = (a.translation.vector - 2.0 * b.translation.vector + c.translation.vector) / (h * h);
    let gravity_up = Vector3::new(0.0, 0.0, 9.81);
    (omega, b.rotation.inverse() * (acc + gravity_up))
}

/// Simulates one session into `out_dir`, ticking `progress` once per camera frame rendered:
/// the clocks, the VIO worlds, the camera frames (rendered in parallel), the IMU and VIO
/// streams, the session file, and the truth beside it. The random draws follow one order, so
/// one seed gives the same files.
pub fn simulate_session(
    spec: &SessionSpec,
    cfg: &RigConfig,
    out_dir: &Path,
    progress: &ProgressBar,
) -> Result<SessionOutput> {
    opencv::core::set_num_threads(1).map_err(|source| Error::OpenCv {
        what: "set_num_threads",
        source,
    })?;
    let (scene, mut rng) = scene(spec, cfg)?;
    let duration = spec.seconds.map_or(scene.motion.duration_s(), |s| {
        s.min(scene.motion.duration_s())
    });
    let clocks = clocks(cfg, spec.fault, duration);
    let vio_from_g = vio_worlds(&mut rng);
    let frames = frame_times(cfg, spec.fault, duration, &clocks, &mut rng);
    progress.inc_length(frames.len() as u64);
    let jpegs = render_frames(&scene, cfg, &frames, progress)?;

    // Everything else, with log times.
    let t0 = cfg.t0_ns;
    let extrinsics = Node::ALL.map(|node| cfg.imu_from_camera(node));
    let mut out: Vec<(i64, Out)> = vec![(t0, static_tf(&extrinsics, t0))];
    for node in Node::ALL {
        let rig = NodeRig {
            node,
            clock: clocks[node as usize],
            imu_from_camera: extrinsics[node as usize],
            t0_ns: t0,
            duration_s: duration,
        };
        let intrinsics = cfg.intrinsics(node);
        for t in times(0.0, 1.0, duration) {
            let stamp = rig.clock.stamp_ns(t0, t + 1e-6);
            out.push((stamp, Out::Info(node, intrinsics.to_camera_info(stamp))));
        }
        imu_stream(&scene, cfg, &rig, &mut rng, &mut out);
        let diverge_at_s = if spec.fault == Some(Fault::VioDiverged) && node == Node::Hand {
            0.5 * duration
        } else {
            f64::INFINITY
        };
        let vio_from_g = vio_from_g[node as usize];
        vio_stream(
            &scene,
            cfg,
            &rig,
            vio_from_g,
            diverge_at_s,
            &mut rng,
            &mut out,
        );
    }
    for (i, &(node, t)) in frames.iter().enumerate() {
        let stamp = clocks[node as usize].stamp_ns(t0, t);
        out.push((stamp + 2_000_000, Out::Image(node, i)));
    }
    out.sort_by_key(|(log, _)| *log);

    std::fs::create_dir_all(out_dir).map_err(|source| Error::Io {
        source,
        path: out_dir.to_path_buf(),
    })?;
    let mcap = out_dir.join(format!("{}.mcap", spec.name));
    let meta = cfg.meta(&scene, duration);
    write_session(&mcap, cfg, &meta, &out, &frames, &jpegs, &clocks)?;
    match spec.fault {
        Some(Fault::Truncated) => truncate_mid_chunk(&mcap, 0.6)?,
        Some(Fault::DamagedChunk) => flip_mid_chunk(&mcap, 0.2)?,
        _ => {}
    }
    let truth = Truth {
        scene: &scene,
        vio_from_g: &vio_from_g,
        extrinsics: &extrinsics,
        duration_s: duration,
    };
    let (truth_csv, truth_json) = write_truth(out_dir, spec, cfg, &truth)?;
    let bytes = std::fs::metadata(&mcap).map(|m| m.len()).unwrap_or(0);
    Ok(SessionOutput {
        mcap,
        truth_csv,
        truth_json,
        frames: frames.len(),
        seconds: duration,
        bytes,
    })
}

/// The nodes' clocks: the chest's is the reference, the hand's is offset (and jumps with the
/// time-jump fault).
fn clocks(cfg: &RigConfig, fault: Option<Fault>, duration_s: f64) -> [Clock; 2] {
    [
        Clock {
            offset_s: 0.0,
            jump_at_s: f64::INFINITY,
            jump_s: 0.0,
        },
        Clock {
            offset_s: cfg.hand_offset_s,
            jump_at_s: if fault == Some(Fault::TimeJump) {
                0.4 * duration_s
            } else {
                f64::INFINITY
            },
            jump_s: 1.5,
        },
    ]
}

/// Each node's VIO world `T^{V_i}_G`: gravity-aligned, a random yaw and offset from G.
fn vio_worlds(rng: &mut ChaCha8Rng) -> [Isometry3<f64>; 2] {
    [(); 2].map(|_| {
        Isometry3::from_parts(
            Translation3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-0.2..0.2),
            ),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-PI..PI)),
        )
    })
}

/// The camera frames to render, (node, time s); the dropped-frames fault loses bursts of
/// 8-20 frames every 1-2 s of recording (about a quarter).
fn frame_times(
    cfg: &RigConfig,
    fault: Option<Fault>,
    duration_s: f64,
    clocks: &[Clock; 2],
    rng: &mut ChaCha8Rng,
) -> Vec<(Node, f64)> {
    let mut frames: Vec<(Node, f64)> = Vec::new();
    for node in Node::ALL {
        let mut drop_until = -1.0;
        let mut next_burst = rng.random_range(0.5..1.5);
        for t in times(clocks[node as usize].offset_s, cfg.fps, duration_s) {
            if fault == Some(Fault::DroppedFrames) {
                if t < drop_until {
                    continue;
                }
                if t >= next_burst {
                    drop_until = t + rng.random_range(8.0..20.0) / cfg.fps;
                    next_burst = drop_until + rng.random_range(1.0..2.0);
                    continue;
                }
            }
            frames.push((node, t));
        }
    }
    frames
}

/// Every frame rendered and JPEG-encoded, in parallel, in `frames`' order.
fn render_frames(
    scene: &Scene,
    cfg: &RigConfig,
    frames: &[(Node, f64)],
    progress: &ProgressBar,
) -> Result<Vec<Vec<u8>>> {
    let intrinsics = Node::ALL.map(|node| cfg.intrinsics(node));
    frames
        .par_iter()
        .map(|&(node, t)| {
            let state = scene.motion.at(t);
            let camera = match node {
                Node::Chest => state.world_from_chest,
                Node::Hand => state.world_from_hand,
            };
            let image = scene.render(&intrinsics[node as usize], &camera, t, &state)?;
            let jpeg = encode_jpeg(&image, cfg.jpeg_quality)?;
            progress.inc(1);
            Ok(jpeg)
        })
        .collect()
}

/// The static transforms: each node's camera in its IMU frame.
fn static_tf(extrinsics: &[Isometry3<f64>; 2], t0_ns: i64) -> Out {
    Out::Tf(msgs::TfMessage {
        transforms: Node::ALL
            .into_iter()
            .map(|node| msgs::TransformStamped {
                header: header(t0_ns, &format!("{node}_imu")),
                child_frame_id: format!("{node}_color_optical_frame"),
                transform: msgs::Transform {
                    translation: ros_vec(&extrinsics[node as usize].translation.vector),
                    rotation: ros_quat(&extrinsics[node as usize].rotation),
                },
            })
            .collect(),
    })
}

/// One node of the rig as the streams need it.
struct NodeRig {
    node: Node,
    clock: Clock,
    imu_from_camera: Isometry3<f64>,
    t0_ns: i64,
    duration_s: f64,
}

/// The node's IMU: the true angular velocity and specific force, a constant bias and white
/// noise.
fn imu_stream(
    scene: &Scene,
    cfg: &RigConfig,
    rig: &NodeRig,
    rng: &mut ChaCha8Rng,
    out: &mut Vec<(i64, Out)>,
) {
    let node = rig.node;
    let imu_frame = format!("{node}_imu");
    let (gn, an) = (normal(cfg.gyro_sigma_radps), normal(cfg.accel_sigma_mps2));
    let gyro_bias = Vector3::from_fn(|_, _| rng.random_range(-0.002..0.002));
    let accel_bias = Vector3::from_fn(|_, _| rng.random_range(-0.02..0.02));
    for t in times(rig.clock.offset_s, cfg.imu_hz, rig.duration_s) {
        let (w, f) = imu_truth(scene, node, &rig.imu_from_camera, t);
        let w = w + gyro_bias + Vector3::from_fn(|_, _| gn.sample(rng));
        let f = f + accel_bias + Vector3::from_fn(|_, _| an.sample(rng));
        let stamp = rig.clock.stamp_ns(rig.t0_ns, t);
        let msg = msgs::Imu {
            header: header(stamp, &imu_frame),
            orientation: msgs::Quaternion::default(),
            orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            angular_velocity: ros_vec(&w),
            angular_velocity_covariance: diag3(cfg.gyro_sigma_radps.powi(2)),
            linear_acceleration: ros_vec(&f),
            linear_acceleration_covariance: diag3(cfg.accel_sigma_mps2.powi(2)),
        };
        out.push((stamp + 500_000, Out::Imu(node, msg)));
    }
}

/// The node's VIO at the camera rate, in its own world `vio_from_g`: a drift random walk,
/// white noise and a growing covariance; from `diverge_at_s` on, a jump and a blow-up (the
/// VIO-diverged fault).
fn vio_stream(
    scene: &Scene,
    cfg: &RigConfig,
    rig: &NodeRig,
    vio_from_g: Isometry3<f64>,
    diverge_at_s: f64,
    rng: &mut ChaCha8Rng,
    out: &mut Vec<(i64, Out)>,
) {
    let (node, v, offset_s) = (rig.node, cfg.vio, rig.clock.offset_s);
    let mut drift = Vector3::zeros();
    let mut yaw_drift = 0.0;
    let mut last_t = offset_s;
    let world_frame = format!("{node}_vio_world");
    for t in times(offset_s, cfg.fps, rig.duration_s) {
        let dt = (t - last_t).max(0.0);
        last_t = t;
        let mut step_sigma = v.drift_m_per_sqrt_s * dt.sqrt();
        let mut cov_pos =
            v.position_sigma_m.powi(2) + v.drift_m_per_sqrt_s.powi(2) * (t - offset_s);
        if t >= diverge_at_s {
            let since = t - diverge_at_s;
            if since < dt + 1e-9 {
                drift += Vector3::new(0.25, -0.15, 0.08); // the jump
            }
            step_sigma = 0.2 * dt.sqrt();
            cov_pos = (v.position_sigma_m * (since / 0.5).exp()).min(1.0).powi(2) + 0.04 * since;
        }
        drift += Vector3::from_fn(|_, _| normal(step_sigma).sample(rng));
        yaw_drift += normal(v.yaw_drift_rad_per_sqrt_s * dt.sqrt()).sample(rng);
        let s = scene.motion.at(t);
        let cam = if node == Node::Chest {
            s.world_from_chest
        } else {
            s.world_from_hand
        };
        let g_from_imu = cam * rig.imu_from_camera.inverse();
        let noise_t = Vector3::from_fn(|_, _| normal(v.position_sigma_m).sample(rng));
        let noise_r = Vector3::from_fn(|_, _| normal(v.rotation_sigma_rad).sample(rng));
        let drifted = Isometry3::from_parts(
            Translation3::from(drift),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_drift),
        );
        let est = vio_from_g
            * drifted
            * g_from_imu
            * Isometry3::from_parts(
                Translation3::from(noise_t),
                UnitQuaternion::from_scaled_axis(noise_r),
            );
        let cov_rot =
            v.rotation_sigma_rad.powi(2) + v.yaw_drift_rad_per_sqrt_s.powi(2) * (t - offset_s);
        let mut covariance = [0.0; 36];
        for i in 0..3 {
            covariance[i * 7] = cov_pos;
            covariance[(i + 3) * 7] = cov_rot;
        }
        let stamp = rig.clock.stamp_ns(rig.t0_ns, t);
        let msg = msgs::Odometry {
            header: header(stamp, &world_frame),
            child_frame_id: format!("{node}_imu"),
            pose: msgs::PoseWithCovariance {
                pose: msgs::Pose {
                    position: ros_vec(&est.translation.vector),
                    orientation: ros_quat(&est.rotation),
                },
                covariance,
            },
            twist: Default::default(),
        };
        out.push((stamp + 4_000_000, Out::Odom(node, Box::new(msg))));
    }
}

/// A zero-mean normal of standard deviation `sigma` (0 for a negative one).
fn normal(sigma: f64) -> Normal<f64> {
    Normal::new(0.0, sigma.max(0.0)).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero sigma"))
}

/// The session file: every message in log-time order.
fn write_session(
    mcap: &Path,
    cfg: &RigConfig,
    meta: &SessionMeta,
    out: &[(i64, Out)],
    frames: &[(Node, f64)],
    jpegs: &[Vec<u8>],
    clocks: &[Clock; 2],
) -> Result<()> {
    let topics = TopicNames::default();
    let mut writer = SessionWriter::create(mcap, &topics, cfg.compression, meta)?;
    for (log, msg) in out {
        match msg {
            Out::Image(node, i) => {
                let (_, t) = frames[*i];
                let stamp = clocks[*node as usize].stamp_ns(cfg.t0_ns, t);
                let m = msgs::CompressedImage {
                    header: header(stamp, &format!("{node}_color_optical_frame")),
                    format: "jpeg".into(),
                    data: jpegs[*i].clone(),
                };
                writer.write(Stream::Image(*node), *log, &m)?;
            }
            Out::Imu(node, m) => writer.write(Stream::Imu(*node), *log, m)?,
            Out::Odom(node, m) => writer.write(Stream::Odometry(*node), *log, m.as_ref())?,
            Out::Info(node, m) => writer.write(Stream::CameraInfo(*node), *log, m)?,
            Out::Tf(m) => writer.write(Stream::TfStatic, *log, m)?,
        }
    }
    writer.finish()?;
    Ok(())
}

/// What the truth files say besides the scene's own motion.
struct Truth<'a> {
    scene: &'a Scene,
    vio_from_g: &'a [Isometry3<f64>; 2],
    extrinsics: &'a [Isometry3<f64>; 2],
    duration_s: f64,
}

/// The truth beside the session: `NAME.truth.csv` (100 Hz poses) and `NAME.truth.json` (the
/// fixed transforms, the arguments, the scene and its events).
fn write_truth(
    out_dir: &Path,
    spec: &SessionSpec,
    cfg: &RigConfig,
    truth: &Truth,
) -> Result<(PathBuf, PathBuf)> {
    let (scene, duration, fault, t0) = (truth.scene, truth.duration_s, spec.fault, cfg.t0_ns);
    let truth_csv = out_dir.join(format!("{}.truth.csv", spec.name));
    write_truth_csv(&truth_csv, scene, t0, duration)?;
    let truth_json = out_dir.join(format!("{}.truth.json", spec.name));
    let json = serde_json::json!({
        "g_from_board": scene.stage.world.world_from_board.map(|p| matrix(&p)),
        "chest_vio_from_g": matrix(&truth.vio_from_g[0]),
        "hand_vio_from_g": matrix(&truth.vio_from_g[1]),
        "chest_imu_from_cam": matrix(&truth.extrinsics[0]),
        "hand_imu_from_cam": matrix(&truth.extrinsics[1]),
        "truth_frame": "G: gravity-aligned world of the generator; base pose = chest camera centre and optical-axis heading in G",
        "args": {
            "name": spec.name, "task": spec.task.name(), "seed": spec.seed, "seconds": duration,
            "fault": spec.fault.map(Fault::name), "rig": cfg, "t0_ns": t0.to_string(),
            "vio_diverges_at_s": if fault == Some(Fault::VioDiverged) { Some(0.5 * duration) } else { None },
            "hand_time_jump_at_s": if fault == Some(Fault::TimeJump) { Some(0.4 * duration) } else { None },
            "scene": scene.spec,
            "task_span_s": scene.task_span_s,
            "events": scene.motion.events().iter().map(|(t, e)| serde_json::json!({"t_s": t, "event": format!("{e:?}")})).collect::<Vec<_>>(),
        },
    });
    std::fs::write(
        &truth_json,
        serde_json::to_vec_pretty(&json).unwrap_or_default(),
    )
    .map_err(|source| Error::Io {
        source,
        path: truth_json.clone(),
    })?;
    Ok((truth_csv, truth_json))
}

fn diag3(v: f64) -> [f64; 9] {
    [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v]
}

fn matrix(p: &Isometry3<f64>) -> Vec<Vec<f64>> {
    let m = p.to_homogeneous();
    (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect()
}

/// The truth columns, exactly as the fixtures' `*.truth.csv`.
pub const TRUTH_COLUMNS: &str = "t_ns,chest_x,chest_y,chest_z,chest_qw,chest_qx,chest_qy,chest_qz,hand_x,hand_y,hand_z,hand_qw,hand_qx,hand_qy,hand_qz,rel_x,rel_y,rel_z,rel_qw,rel_qx,rel_qy,rel_qz,base_x,base_y,base_yaw,gripper,finger_distance_m";

fn write_truth_csv(path: &Path, scene: &Scene, t0_ns: i64, duration_s: f64) -> Result<()> {
    let io = |source| Error::Io {
        source,
        path: path.to_path_buf(),
    };
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    writeln!(w, "{TRUTH_COLUMNS}").map_err(io)?;
    for k in 0..=((duration_s * 100.0).floor() as i64) {
        let t = k as f64 / 100.0;
        let s = scene.motion.at(t);
        let rel = s.chest_from_hand();
        let base = Se2::from_camera_pose(&s.world_from_chest);
        let mut row = vec![(t0_ns + k * 10_000_000).to_string()];
        for pose in [&s.world_from_chest, &s.world_from_hand, &rel] {
            let p = pose.translation.vector;
            row.extend([p.x, p.y, p.z].map(|v| format!("{v:.9}")));
            row.extend(quat_to_wxyz(&pose.rotation).map(|v| format!("{v:.9}")));
        }
        row.extend(
            [
                base.x_m,
                base.y_m,
                base.yaw_rad,
                s.aperture,
                scene.finger_distance_m(s.aperture),
            ]
            .map(|v| format!("{v:.9}")),
        );
        writeln!(w, "{}", row.join(",")).map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Cuts an MCAP file in the middle of the chunk that holds `fraction` of its length.
fn truncate_mid_chunk(path: &Path, fraction: f64) -> Result<()> {
    let (_, cut) = mid_chunk(path, fraction)?;
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(|source| Error::Io {
            source,
            path: path.to_path_buf(),
        })?;
    file.set_len(cut).map_err(|source| Error::Io {
        source,
        path: path.to_path_buf(),
    })
}

/// Flips every bit of the byte in the middle of the chunk at `fraction` of the file.
fn flip_mid_chunk(path: &Path, fraction: f64) -> Result<()> {
    let (mut bytes, at) = mid_chunk(path, fraction)?;
    if let Some(b) = bytes.get_mut(at as usize) {
        *b = !*b;
    }
    std::fs::write(path, bytes).map_err(|source| Error::Io {
        source,
        path: path.to_path_buf(),
    })
}

/// The file's bytes, and the offset of the middle of the chunk that holds `fraction` of the
/// way into it (that offset itself if the file has no chunk index).
fn mid_chunk(path: &Path, fraction: f64) -> Result<(Vec<u8>, u64)> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        source,
        path: path.to_path_buf(),
    })?;
    let target = (bytes.len() as f64 * fraction) as u64;
    let summary = mcap::read::Summary::read(&bytes).ok().flatten();
    let at = summary
        .and_then(|s| {
            s.chunk_indexes
                .iter()
                .find(|c| {
                    c.chunk_start_offset <= target && target < c.chunk_start_offset + c.chunk_length
                })
                .map(|c| c.chunk_start_offset + c.chunk_length / 2)
        })
        .unwrap_or(target);
    Ok((bytes, at))
}

/// Simulates sessions in parallel into `out_dir`; one progress bar counts their frames.
/// Each session's result is returned in order: one failing does not stop the others.
pub fn simulate(
    specs: &[SessionSpec],
    cfg: &RigConfig,
    out_dir: &Path,
    progress: &ProgressBar,
) -> Vec<Result<SessionOutput>> {
    specs
        .par_iter()
        .map(|spec| simulate_session(spec, cfg, out_dir, progress))
        .collect()
}

/// The specs of a run: `sessions` sessions seeded from `seed`, named
/// `sim-s{seed}-{index:03}-{task}`; with no task given they cycle through the four.
pub fn plan(
    sessions: usize,
    seed: u64,
    task: Option<Task>,
    seconds: Option<f64>,
    fault: Option<Fault>,
) -> Vec<SessionSpec> {
    (0..sessions)
        .map(|i| {
            let task = task.unwrap_or(Task::ALL[i % Task::ALL.len()]);
            let suffix = fault.map(|f| format!("-{}", f.name())).unwrap_or_default();
            SessionSpec {
                name: format!("sim-s{seed}-{i:03}-{}{suffix}", task.name()),
                task,
                seed: session_seed(seed, i as u64),
                seconds,
                fault,
                operator: Operator::default(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hand_camera_can_see_wider_than_the_chest_camera() {
        let default = RigConfig::default();
        assert_eq!(
            default.intrinsics(Node::Hand).fx,
            default.intrinsics(Node::Chest).fx
        );
        // 80° is the default's lens, to a third of a degree; 120° about half its focal length.
        assert!((RigConfig::fx_at_640_for_fov_deg(80.3) - 380.0).abs() < 1.0);
        let wide = RigConfig {
            width: 320,
            height: 200,
            hand_fx_at_640: RigConfig::fx_at_640_for_fov_deg(120.0),
            ..default
        };
        let (chest, hand) = (wide.intrinsics(Node::Chest), wide.intrinsics(Node::Hand));
        assert_eq!(chest.fx, 190.0);
        assert!((hand.fx - 92.376).abs() < 1e-3, "{}", hand.fx);
        assert_eq!((hand.fy, hand.cx, hand.cy), (hand.fx, 160.0, 100.0));
        // The half-width sees 60° off the axis.
        assert!(((hand.cx / hand.fx).atan().to_degrees() - 60.0).abs() < 1e-9);
    }

    #[test]
    fn the_light_goes_off_at_the_operators_press_and_only_then() {
        let cfg = RigConfig::default();
        for task in Task::ALL {
            let spec = &plan(1, 7, Some(task), None, None)[0];
            let (scene, _) = scene(spec, &cfg).unwrap();
            let press = scene
                .motion
                .events()
                .iter()
                .find(|(_, e)| matches!(e, Event::Press(_)))
                .map(|(t, _)| *t);
            let [t0, t1] = scene.task_span_s;
            assert_eq!(scene.lights(t0), Lights::On, "{task:?}");
            match press {
                // The two tasks that end at the switch: dark from the press to the end.
                Some(t) => {
                    assert!(t0 < t && t < t1, "{task:?}: press at {t} s");
                    assert_eq!(scene.lights(t - 0.01), Lights::On);
                    assert_eq!(scene.lights(t), Lights::Off);
                    assert_eq!(scene.lights(t1 + 1.0), Lights::Off);
                }
                None => assert_eq!(scene.lights(t1 + 1.0), Lights::On, "{task:?}"),
            }
        }
    }

    /// A grasp that slips carries its object until the drop, then leaves it where it lay
    /// at the start until the second grasp takes it away with the hand.
    #[test]
    fn a_dropped_object_lies_where_it_lay_until_it_is_grasped_again() {
        let cfg = RigConfig::default();
        let spec = SessionSpec {
            operator: Operator {
                regrasp_share: 1.0,
                ..Operator::default()
            },
            ..plan(1, 3, Some(Task::TeaBagPlacement), None, None)[0].clone()
        };
        let (scene, _) = scene(&spec, &cfg).unwrap();
        let i = scene
            .stage
            .world
            .objects
            .iter()
            .position(|o| o.name == "tea_bag")
            .unwrap();
        let at = |t: f64| scene.object_poses(t)[i].translation.vector;
        let rest = scene.stage.world.objects[i]
            .world_from_object
            .translation
            .vector;
        let when = |f: fn(&Event) -> bool| -> Vec<f64> {
            let events = scene.motion.events().iter();
            events.filter(|(_, e)| f(e)).map(|(t, _)| *t).collect()
        };
        let grasps = when(|e| matches!(e, Event::Grasp(_)));
        let [drop] = when(|e| matches!(e, Event::Drop(_)))[..] else {
            panic!("one drop")
        };
        assert!(
            grasps.len() == 2 && grasps[0] < drop && drop < grasps[1],
            "{grasps:?}"
        );
        // Lifted a few centimetres before the drop, back on the table from it on.
        let carried = at(drop - 1e-3) - rest;
        assert!((0.01..0.1).contains(&carried.norm()), "{carried:?}");
        for t in [drop, 0.5 * (drop + grasps[1]), grasps[1] - 1e-3] {
            assert_eq!(at(t), rest, "at {t} s");
        }
        // Taken up again after the second grasp.
        assert!((at(grasps[1] + 0.9) - rest).norm() > 0.02);
    }
}
