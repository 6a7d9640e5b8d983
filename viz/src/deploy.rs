//! The deploy layout: every episode in one world frame on a simulated-seconds timeline.
//!
//! ```text
//! deploy/ep<NNN>/
//!   world/goals                 the sub-goals' points, labelled (static)
//!   world/robot/base            the true base pose (axes), z = 0
//!   world/robot/hand            the wrist camera pose (axes)
//!   world/robot/grip            the fingertip point
//!   world/objects/<name>        each object's pose (axes)
//!   world/chunk                 each chunk's waypoints rolled out (base on the floor, hand)
//!   world/chunk_executed        the part from i* on
//!   world/path/base, …/hand     the executed paths (static, at the episode's end)
//!   camera/chest, camera/hand   the images each observation used
//!   command/…                   v, ω, lateral, gripper, stopped (scalars)
//!   splice/…                    i*, dropped, backward (scalars)
//!   latency_ms/…                input, network, dispatch, total, logged after dispatch
//!   goals/<label>               each sub-goal's distance, m
//!   log                         splices and sub-goals reached (text log)
//! ```
//! The layout the viewer opens with is [`deploy_blueprint`]: a tab per episode.
//! Timelines: `sim_time` (episode seconds, [`SIM_TIME`]) and `tick` (control ticks over the
//! whole run, [`TICK`]).

use mumi_kinematics::{Isometry3, Se2, Translation3, UnitQuaternion, Vector3};

use crate::{Recorder, Result};

/// The episode-seconds timeline.
pub const SIM_TIME: &str = "sim_time";
/// The control-tick timeline (over the whole run).
pub const TICK: &str = "tick";

/// The true world at a tick, in the room frame (m, rad).
#[derive(Debug, Clone)]
pub struct WorldNow<'a> {
    /// The base on the floor.
    pub base: Se2,
    /// `T^{room}_{wrist camera}`.
    pub world_from_hand: Isometry3<f64>,
    /// The fingertip point.
    pub grip_m: Vector3<f64>,
    /// Each object's name and pose.
    pub objects: &'a [(String, Isometry3<f64>)],
    /// Each sub-goal's label and current distance, m.
    pub goal_distances_m: Vec<(&'a str, f64)>,
    /// The labels of the sub-goals reached so far.
    pub reached: Vec<&'a str>,
}

/// The command sent at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandNow {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s.
    pub omega_radps: f64,
    /// Lateral speed (clipped by the safety filter), m/s.
    pub lateral_mps: f64,
    /// Gripper aperture in `[0, 1]`.
    pub gripper: f64,
    /// Whether it is a stop.
    pub stopped: bool,
}

/// A chunk spliced in: its waypoints in the room frame, where execution starts, and the
/// latency split, ms.
#[derive(Debug, Clone)]
pub struct SpliceNow {
    /// The base waypoints on the floor, m.
    pub base_m: Vec<[f32; 3]>,
    /// The hand waypoints, m.
    pub hand_m: Vec<[f32; 3]>,
    /// The waypoint execution starts at (eq. 6's i*).
    pub i_star: usize,
    /// Waypoints dropped.
    pub dropped: usize,
    /// Whether matching went back in the chunk.
    pub backward: bool,
    /// Image input, network and dispatch latency, ms.
    pub latency_ms: [f64; 3],
}

/// One episode's entities under `deploy/ep<NNN>`.
pub struct DeployLog<'a> {
    rec: &'a Recorder,
    prefix: String,
    base_path: Vec<[f32; 3]>,
    hand_path: Vec<[f32; 3]>,
    reached: Vec<String>,
}

fn p3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn on_floor(b: &Se2) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(b.x_m, b.y_m, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), b.yaw_rad),
    )
}

impl<'a> DeployLog<'a> {
    /// Episode `episode` of a run into `rec`.
    pub fn new(rec: &'a Recorder, episode: usize) -> Self {
        Self {
            rec,
            prefix: format!("deploy/ep{episode:03}"),
            base_path: Vec::new(),
            hand_path: Vec::new(),
            reached: Vec::new(),
        }
    }

    /// The episode's start: the clock at 0 and the goals' points with their labels (static).
    pub fn start(&self, goals: &[([f32; 3], String)]) -> Result<()> {
        self.rec.set_seconds(SIM_TIME, 0.0);
        if goals.is_empty() {
            return Ok(());
        }
        let (points, labels): (Vec<[f32; 3]>, Vec<String>) = goals.iter().cloned().unzip();
        self.rec.labelled_points(
            &format!("{}/world/goals", self.prefix),
            &points,
            &labels,
            [240, 60, 60],
            0.015,
        )
    }

    /// One control tick `tick` of the run at `t_s`: the true world (when known) and the
    /// command; the world's base and hand join the executed paths.
    pub fn tick(
        &mut self,
        t_s: f64,
        tick: i64,
        world: Option<&WorldNow>,
        c: &CommandNow,
    ) -> Result<()> {
        let (p, r) = (&self.prefix, self.rec);
        r.set_seconds(SIM_TIME, t_s);
        r.set_sequence(TICK, tick);
        if let Some(w) = world {
            r.pose_axes(&format!("{p}/world/robot/base"), &on_floor(&w.base), 0.2)?;
            r.pose_axes(&format!("{p}/world/robot/hand"), &w.world_from_hand, 0.06)?;
            r.points_now(
                &format!("{p}/world/robot/grip"),
                &[p3(&w.grip_m)],
                [250, 200, 30],
                0.008,
            )?;
            for (name, pose) in w.objects {
                r.pose_axes(&format!("{p}/world/objects/{name}"), pose, 0.05)?;
            }
            for (label, d) in &w.goal_distances_m {
                r.scalar(&format!("{p}/goals/{}", label.replace(' ', "_")), *d)?;
            }
            for label in &w.reached {
                if !self.reached.iter().any(|l| l == label) {
                    r.text(
                        &format!("{p}/log"),
                        &format!("reached {label} at {t_s:.1} s"),
                        false,
                    )?;
                    self.reached.push((*label).to_owned());
                }
            }
            self.base_path
                .push([w.base.x_m as f32, w.base.y_m as f32, 0.0]);
            self.hand_path
                .push(p3(&w.world_from_hand.translation.vector));
        }
        for (name, v) in [
            ("v_mps", c.v_mps),
            ("omega_radps", c.omega_radps),
            ("lateral_mps", c.lateral_mps),
            ("gripper", c.gripper),
            ("stopped", if c.stopped { 1.0 } else { 0.0 }),
        ] {
            r.scalar(&format!("{p}/command/{name}"), v)?;
        }
        Ok(())
    }

    /// A splice at `t_s`: the chunk rolled out, the part executed, i*, the latency split.
    pub fn splice(&self, t_s: f64, s: &SpliceNow) -> Result<()> {
        let (p, r) = (&self.prefix, self.rec);
        r.set_seconds(SIM_TIME, t_s);
        r.strip(&format!("{p}/world/chunk/base"), &s.base_m, [230, 140, 40])?;
        r.strip(&format!("{p}/world/chunk/hand"), &s.hand_m, [230, 140, 40])?;
        for (part, points) in [("base", &s.base_m), ("hand", &s.hand_m)] {
            let from = s.i_star.min(points.len());
            r.strip(
                &format!("{p}/world/chunk_executed/{part}"),
                &points[from..],
                [60, 200, 90],
            )?;
        }
        for (name, v) in [
            ("i_star", s.i_star as f64),
            ("dropped", s.dropped as f64),
            ("backward", if s.backward { 1.0 } else { 0.0 }),
        ] {
            r.scalar(&format!("{p}/splice/{name}"), v)?;
        }
        let [input, network, dispatch] = s.latency_ms;
        r.text(
            &format!("{p}/log"),
            &format!(
                "splice at {t_s:.2} s: i* = {}, {} dropped{}, latency {:.0} ms",
                s.i_star,
                s.dropped,
                if s.backward { ", backward" } else { "" },
                input + network + dispatch
            ),
            false,
        )?;
        for (name, v) in [
            ("input", input),
            ("network", network),
            ("dispatch", dispatch),
            ("total", input + network + dispatch),
        ] {
            r.scalar(&format!("{p}/latency_ms/{name}"), v)?;
        }
        Ok(())
    }

    /// The chest and hand images an observation at `t_s` used.
    pub fn images(&self, t_s: f64, jpegs: &[Vec<u8>; 2]) -> Result<()> {
        self.rec.set_seconds(SIM_TIME, t_s);
        self.rec
            .jpeg(&format!("{}/camera/chest", self.prefix), &jpegs[0])?;
        self.rec
            .jpeg(&format!("{}/camera/hand", self.prefix), &jpegs[1])
    }

    /// The executed paths, once the episode is over (static).
    pub fn finish(&self) -> Result<()> {
        let p = &self.prefix;
        self.rec.path_points(
            &format!("{p}/world/path/base"),
            &self.base_path,
            [40, 120, 230],
        )?;
        self.rec.path_points(
            &format!("{p}/world/path/hand"),
            &self.hand_path,
            [150, 60, 200],
        )
    }
}

/// The deploy recording's layout: one tab per episode (`episodes` of them), each with the
/// world (base, hand and grip point, objects, goals, the current chunk, the executed paths),
/// both cameras, the splice's i* and drops, the latency split, the commands, the goals'
/// distances, and the text log of splices and sub-goals, on the `sim_time` timeline.
pub fn deploy_blueprint(episodes: usize) -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        ContainerLike, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextLogView, TimePanel,
        TimeSeriesView, Vertical,
    };
    let tabs: Vec<ContainerLike> = (0..episodes)
        .map(|i| {
            let p = format!("deploy/ep{i:03}");
            let plot = |name: &str, what: &str| {
                TimeSeriesView::new(name.to_owned()).with_origin(format!("{p}/{what}"))
            };
            Horizontal::new([
                Spatial3DView::new(format!("episode {i}: world"))
                    .with_origin(format!("{p}/world"))
                    .into(),
                Vertical::new([
                    Spatial2DView::new("chest camera")
                        .with_origin(format!("{p}/camera/chest"))
                        .into(),
                    Spatial2DView::new("hand camera")
                        .with_origin(format!("{p}/camera/hand"))
                        .into(),
                ])
                .into(),
                Vertical::new([
                    plot("splice: i*, dropped, backward", "splice").into(),
                    plot("latency (ms)", "latency_ms").into(),
                    plot("command", "command").into(),
                    plot("distance to each sub-goal (m)", "goals").into(),
                    TextLogView::new("splices and sub-goals")
                        .with_origin(format!("{p}/log"))
                        .into(),
                ])
                .into(),
            ])
            .with_column_shares([2.0, 1.0, 1.2])
            .with_name(format!("episode {i}"))
            .into()
        })
        .collect();
    rerun::blueprint::Blueprint::new(Tabs::new(tabs))
        .with_auto_views(false)
        .with_time_panel(TimePanel::new().with_timeline(SIM_TIME))
}
