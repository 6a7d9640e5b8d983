//! The deploy recording: every episode in one world frame on a simulated-seconds timeline.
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
//! ```
//! Timelines: `sim_time` (episode seconds) and `tick` (control ticks over the whole run).
//! Chunk waypoints are in the policy's frame relative to the first odometry pose; they are
//! drawn through it (in simulation the odometry frame is the room's).

use mumi_kinematics::{Isometry3, Se2, Translation3, UnitQuaternion, Vector3};
use mumi_labeling::{State, Variant};
use mumi_viz::Recorder;

use crate::config::Mount;
use crate::episode::{DeployEvent, hand_pose};
use crate::executor::{Command, Splice};
use crate::frames::chest_hand;
use crate::robot::WorldView;

/// Writes one episode's events into a recording.
pub struct EpisodeRecorder<'a> {
    rec: &'a Recorder,
    prefix: String,
    mount: Mount,
    odom_start: Se2,
    variant: Variant,
    chest_height_m: f64,
    base_path: Vec<[f32; 3]>,
    hand_path: Vec<[f32; 3]>,
    tick: &'a mut i64,
    warned: bool,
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

impl<'a> EpisodeRecorder<'a> {
    /// Episode `episode` of a run into `rec`; `tick` counts ticks across episodes.
    pub fn new(rec: &'a Recorder, episode: usize, mount: &Mount, tick: &'a mut i64) -> Self {
        Self {
            rec,
            prefix: format!("deploy/ep{episode:03}"),
            mount: mount.clone(),
            odom_start: Se2::identity(),
            variant: Variant::Chest,
            chest_height_m: 1.35,
            base_path: Vec::new(),
            hand_path: Vec::new(),
            tick,
            warned: false,
        }
    }

    /// The episode's start: the odometry origin, the label variant, the goals (static).
    fn start(
        &mut self,
        odom_start: Se2,
        variant: Variant,
        world: Option<&WorldView>,
    ) -> mumi_viz::Result<()> {
        self.odom_start = odom_start;
        self.variant = variant;
        self.rec.set_seconds("sim_time", 0.0);
        let Some(w) = world else {
            return Ok(());
        };
        self.chest_height_m = w.world_from_chest.translation.vector.z;
        let (points, labels): (Vec<[f32; 3]>, Vec<String>) = w
            .goals
            .iter()
            .filter_map(|g| {
                let at = match &g.goal {
                    mumi_sim::Goal::Place { at_m, .. } | mumi_sim::Goal::Press { at_m, .. } => {
                        Some(*at_m)
                    }
                    mumi_sim::Goal::Grasp { object } => w
                        .objects
                        .iter()
                        .find(|(n, _)| n == object)
                        .map(|(_, pose)| pose.translation.vector.into()),
                }?;
                Some((at.map(|x| x as f32), g.label.clone()))
            })
            .unzip();
        self.rec.labelled_points(
            &format!("{}/world/goals", self.prefix),
            &points,
            &labels,
            [240, 60, 60],
            0.015,
        )
    }

    /// One control tick: the true world (robot, objects, goal distances) and the command.
    fn tick(&mut self, t_s: f64, c: &Command, world: Option<&WorldView>) -> mumi_viz::Result<()> {
        let (p, r) = (&self.prefix, self.rec);
        r.set_seconds("sim_time", t_s);
        r.set_sequence("tick", *self.tick);
        *self.tick += 1;
        if let Some(w) = world {
            r.pose_axes(&format!("{p}/world/robot/base"), &on_floor(&w.base), 0.2)?;
            r.pose_axes(&format!("{p}/world/robot/hand"), &w.world_from_hand, 0.06)?;
            r.points_now(
                &format!("{p}/world/robot/grip"),
                &[p3(&w.grip_m)],
                [250, 200, 30],
                0.008,
            )?;
            for (name, pose) in &w.objects {
                r.pose_axes(&format!("{p}/world/objects/{name}"), pose, 0.05)?;
            }
            for g in &w.goals {
                r.scalar(
                    &format!("{p}/goals/{}", g.label.replace(' ', "_")),
                    g.distance_m,
                )?;
            }
            self.base_path
                .push([w.base.x_m as f32, w.base.y_m as f32, 0.0]);
            self.hand_path
                .push(p3(&w.world_from_hand.translation.vector));
        }
        for (name, v) in [
            ("v_mps", c.base.v_mps),
            ("omega_radps", c.base.omega_radps),
            ("lateral_mps", c.base.lateral_mps),
            ("gripper", c.gripper),
            ("stopped", if c.is_stop() { 1.0 } else { 0.0 }),
        ] {
            r.scalar(&format!("{p}/command/{name}"), v)?;
        }
        Ok(())
    }

    /// A splice: the chunk rolled out and the part executed, i*, and the latency split.
    fn splice(&self, t_s: f64, splice: &Splice, rolled: &[State]) -> mumi_viz::Result<()> {
        let (p, r) = (&self.prefix, self.rec);
        r.set_seconds("sim_time", t_s);
        let base: Vec<[f32; 3]> = rolled
            .iter()
            .map(|s| {
                let b = self.odom_start * s.base;
                [b.x_m as f32, b.y_m as f32, 0.01]
            })
            .collect();
        let hand: Vec<[f32; 3]> = rolled
            .iter()
            .map(|s| p3(&self.waypoint_hand(s).translation.vector))
            .collect();
        r.strip(&format!("{p}/world/chunk/base"), &base, [230, 140, 40])?;
        r.strip(&format!("{p}/world/chunk/hand"), &hand, [230, 140, 40])?;
        let from = splice.i_star.min(rolled.len());
        for (part, points) in [("base", &base), ("hand", &hand)] {
            r.strip(
                &format!("{p}/world/chunk_executed/{part}"),
                &points[from..],
                [60, 200, 90],
            )?;
        }
        for (name, v) in [
            ("i_star", splice.i_star as f64),
            ("dropped", splice.dropped as f64),
            ("backward", if splice.backward { 1.0 } else { 0.0 }),
        ] {
            r.scalar(&format!("{p}/splice/{name}"), v)?;
        }
        for (name, v) in [
            ("input", splice.input_ms),
            ("network", splice.network_ms),
            ("dispatch", splice.dispatch_ms),
            ("total", splice.total_ms()),
        ] {
            r.scalar(&format!("{p}/latency_ms/{name}"), v)?;
        }
        Ok(())
    }

    /// The two images an observation used.
    fn images(&self, t_s: f64, jpegs: &[Vec<u8>; 2]) -> mumi_viz::Result<()> {
        self.rec.set_seconds("sim_time", t_s);
        self.rec
            .jpeg(&format!("{}/camera/chest", self.prefix), &jpegs[0])?;
        self.rec
            .jpeg(&format!("{}/camera/hand", self.prefix), &jpegs[1])
    }

    /// The world pose of a waypoint's hand.
    fn waypoint_hand(&self, s: &State) -> Isometry3<f64> {
        let base = self.odom_start * s.base;
        let level = Isometry3::from_parts(
            Translation3::new(base.x_m, base.y_m, self.chest_height_m),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), base.yaw_rad),
        );
        let chest_from_hand = chest_hand(self.variant, &s.base, &hand_pose(s), &self.mount);
        level * self.mount.level_from_chest.isometry() * chest_from_hand
    }

    /// Logs one event. Recording is best effort: a failed write loses the rest of that
    /// event's entities, and the first failure of an episode is warned about (they are
    /// systematic: a closed sink, a full disk), not returned.
    pub fn log(&mut self, e: &DeployEvent) {
        let result = match e {
            DeployEvent::Start {
                odom_start,
                variant,
                world,
            } => self.start(*odom_start, *variant, world.as_deref()),
            DeployEvent::Tick {
                t_s,
                command,
                world,
                ..
            } => self.tick(*t_s, command, world.as_deref()),
            DeployEvent::Splice {
                t_s,
                splice,
                rolled,
            } => self.splice(*t_s, splice, rolled),
            DeployEvent::Images { t_s, jpegs } => self.images(*t_s, jpegs),
        };
        if let Err(err) = result
            && !self.warned
        {
            tracing::warn!("deploy recording: {err} (later failures not repeated)");
            self.warned = true;
        }
    }

    /// Logs the executed paths, once the episode is over (best effort, as [`Self::log`]).
    pub fn finish(&self) {
        let p = &self.prefix;
        let result = self
            .rec
            .path_points(
                &format!("{p}/world/path/base"),
                &self.base_path,
                [40, 120, 230],
            )
            .and_then(|()| {
                self.rec.path_points(
                    &format!("{p}/world/path/hand"),
                    &self.hand_path,
                    [150, 60, 200],
                )
            });
        if let Err(err) = result
            && !self.warned
        {
            tracing::warn!("deploy recording: {err}");
        }
    }
}
