//! The deploy recording: the executor's events turned into the viz deploy layout
//! ([`mumi_viz::deploy`], which names the entities): the goals' points from the sim's
//! sub-goals, the true world at each tick, each chunk's waypoints rolled out into the room
//! frame, the latency split, the cameras. Chunk waypoints are in the policy's frame relative
//! to the first odometry pose; they are drawn through it (in simulation the odometry frame is
//! the room's).

use mumi_kinematics::{Isometry3, Se2, Translation3, UnitQuaternion, Vector3};
use mumi_labeling::{State, Variant};
use mumi_viz::Recorder;
use mumi_viz::deploy::{CommandNow, DeployLog, SpliceNow, WorldNow};

use crate::config::Mount;
use crate::episode::{DeployEvent, hand_pose};
use crate::executor::{Command, Splice};
use crate::frames::chest_hand;
use crate::robot::WorldView;

/// Writes one episode's events into a recording.
pub struct EpisodeRecorder<'a> {
    log: DeployLog<'a>,
    mount: Mount,
    odom_start: Se2,
    variant: Variant,
    chest_height_m: f64,
    tick: &'a mut i64,
    warned: bool,
}

fn p3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Each sub-goal's point in the room frame with its label (a grasp's is its object's).
fn goal_points(w: &WorldView) -> Vec<([f32; 3], String)> {
    w.goals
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
        .collect()
}

impl<'a> EpisodeRecorder<'a> {
    /// Episode `episode` of a run into `rec`; `tick` counts ticks across episodes.
    pub fn new(rec: &'a Recorder, episode: usize, mount: &Mount, tick: &'a mut i64) -> Self {
        Self {
            log: DeployLog::new(rec, episode),
            mount: mount.clone(),
            odom_start: Se2::identity(),
            variant: Variant::Chest,
            chest_height_m: 1.35,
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
        if let Some(w) = world {
            self.chest_height_m = w.world_from_chest.translation.vector.z;
        }
        self.log.start(&world.map(goal_points).unwrap_or_default())
    }

    /// One control tick: the true world (robot, objects, goal distances) and the command.
    fn tick(&mut self, t_s: f64, c: &Command, world: Option<&WorldView>) -> mumi_viz::Result<()> {
        let now = world.map(|w| WorldNow {
            base: w.base,
            world_from_hand: w.world_from_hand,
            grip_m: w.grip_m,
            objects: &w.objects,
            goal_distances_m: w
                .goals
                .iter()
                .map(|g| (g.label.as_str(), g.distance_m))
                .collect(),
            reached: w
                .goals
                .iter()
                .filter(|g| g.reached())
                .map(|g| g.label.as_str())
                .collect(),
        });
        let command = CommandNow {
            v_mps: c.base.v_mps,
            omega_radps: c.base.omega_radps,
            lateral_mps: c.base.lateral_mps,
            gripper: c.gripper,
            stopped: c.is_stop(),
        };
        let tick = *self.tick;
        *self.tick += 1;
        self.log.tick(t_s, tick, now.as_ref(), &command)
    }

    /// A splice: the chunk rolled out into the room frame, i*, and the latency split.
    fn splice(&self, t_s: f64, splice: &Splice, rolled: &[State]) -> mumi_viz::Result<()> {
        let base_m = rolled
            .iter()
            .map(|s| {
                let b = self.odom_start * s.base;
                [b.x_m as f32, b.y_m as f32, 0.01]
            })
            .collect();
        let hand_m = rolled
            .iter()
            .map(|s| p3(&self.waypoint_hand(s).translation.vector))
            .collect();
        self.log.splice(
            t_s,
            &SpliceNow {
                base_m,
                hand_m,
                i_star: splice.i_star,
                dropped: splice.dropped,
                backward: splice.backward,
                latency_ms: [splice.input_ms, splice.network_ms, splice.dispatch_ms],
            },
        )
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
            DeployEvent::Images { t_s, jpegs } => self.log.images(*t_s, jpegs),
        };
        self.warn_once(result);
    }

    /// Logs the executed paths, once the episode is over (best effort, as [`Self::log`]).
    pub fn finish(&mut self) {
        let result = self.log.finish();
        self.warn_once(result);
    }

    fn warn_once(&mut self, result: mumi_viz::Result<()>) {
        if let Err(err) = result
            && !self.warned
        {
            tracing::warn!("deploy recording: {err} (later failures not repeated)");
            self.warned = true;
        }
    }
}
