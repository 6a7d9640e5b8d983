//! The simulated mobile manipulator (paper §V-A's robot, in the sim's room): a differential
//! drive base with first-order velocity response, acceleration limits and actuation error
//! (the motors do not quite achieve what is commanded; the wheel encoders see what they did),
//! an arm whose end effector tracks targets with lag, a gripper that grasps objects it closes
//! around, a body camera at the chest mount and a wrist camera, rendered with the rig's
//! renderer; the scene's sub-goals checked as it goes.
//!
//! Frames: the base SE(2) and object poses in the room `G`; the hand pose in the body
//! (chest) camera frame, as the chest-relative labels have it.

use std::collections::VecDeque;

use mumi_kinematics::{Se2, interpolate};
use mumi_session::Node;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::motion::{ChestMount, GRIP_POINT_IN_HAND};
use crate::render::encode_jpeg;
use crate::rig::{Lights, RigConfig, Stage};
use crate::scene::{Goal, SceneSpec, StartJitter};
use crate::task::Task;
use crate::tasks::CARRY;
use crate::world::layout;
use crate::{Error, Result};

/// The simulated robot's dynamics and sensors. Defaults in the field docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimRobotConfig {
    /// Base velocity time constant, s. Default 0.1.
    pub base_tau_s: f64,
    /// Base linear acceleration limit, m/s². Default 1.0.
    pub base_accel_mps2: f64,
    /// Base yaw acceleration limit, rad/s². Default 3.0.
    pub yaw_accel_radps2: f64,
    /// End-effector tracking time constant, s. Default 0.15.
    pub arm_tau_s: f64,
    /// Gripper time constant, s. Default 0.1.
    pub gripper_tau_s: f64,
    /// Delay from a command to the actuators, s (Δ_exe; the paper's robot: 22 ms). Default 0.022.
    pub actuation_delay_s: f64,
    /// Actuation error: the forward speed achieved is the commanded one times `1 + e`, `e`
    /// drawn once per episode with this standard deviation. Default 0.007.
    pub speed_gain_sigma: f64,
    /// Actuation error: a yaw rate of `k · v` is added to what is commanded (unequal wheels),
    /// `k` drawn once per episode with this standard deviation, rad/m. Default 0.013: with
    /// the other errors, the paper's open-loop scatter (Y RMS ≈ 4 cm over 2 m; `mumi bench
    /// open-loop`).
    pub yaw_per_m_sigma_rad: f64,
    /// Actuation error: white noise on the achieved forward speed per physics step, m/s.
    /// Default 0.005.
    pub speed_noise_mps: f64,
    /// Actuation error: white noise on the achieved yaw rate per physics step, rad/s.
    /// Default 0.005.
    pub yaw_rate_noise_radps: f64,
    /// Odometry noise per reading: position, m. Default 0.001.
    pub odom_sigma_m: f64,
    /// Odometry noise per reading: heading, rad. Default 0.002.
    pub odom_sigma_rad: f64,
    /// Start pose randomisation: position, m (uniform in a disc). Default 0.10.
    pub start_jitter_m: f64,
    /// Start pose randomisation: heading, rad (uniform). Default 15°.
    pub start_jitter_rad: f64,
    /// An episode's time limit, s. Default 120.
    pub time_limit_s: f64,
    /// Grasp: the grip point within this of an object's centre when the gripper closes, m.
    /// Default 0.04.
    pub grasp_radius_m: f64,
}

impl SimRobotConfig {
    /// This config without actuation error (speed gain, yaw per metre, speed and yaw-rate
    /// noise all zero): the robot does what it is commanded.
    pub fn without_actuation_error(self) -> Self {
        Self {
            speed_gain_sigma: 0.0,
            yaw_per_m_sigma_rad: 0.0,
            speed_noise_mps: 0.0,
            yaw_rate_noise_radps: 0.0,
            ..self
        }
    }
}

impl Default for SimRobotConfig {
    fn default() -> Self {
        Self {
            base_tau_s: 0.1,
            base_accel_mps2: 1.0,
            yaw_accel_radps2: 3.0,
            arm_tau_s: 0.15,
            gripper_tau_s: 0.1,
            actuation_delay_s: 0.022,
            speed_gain_sigma: 0.007,
            yaw_per_m_sigma_rad: 0.013,
            speed_noise_mps: 0.005,
            yaw_rate_noise_radps: 0.005,
            odom_sigma_m: 0.001,
            odom_sigma_rad: 0.002,
            start_jitter_m: 0.10,
            start_jitter_rad: 15f64.to_radians(),
            time_limit_s: 120.0,
            grasp_radius_m: 0.04,
        }
    }
}

impl SimRobotConfig {
    /// The start jitter as a [`StartJitter`].
    pub fn start_jitter(&self) -> StartJitter {
        StartJitter {
            radius_m: self.start_jitter_m,
            heading_rad: self.start_jitter_rad,
        }
    }
}

/// What the robot is told: base velocities, an end-effector target, a gripper target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotCommand {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s.
    pub omega_radps: f64,
    /// Hand target in the body camera frame.
    pub chest_from_hand: Isometry3<f64>,
    /// Gripper aperture target in `[0, 1]`.
    pub gripper: f64,
}

/// The aperture below which the gripper holds what is within its grasp radius.
pub const GRASP_APERTURE: f64 = 0.5;

/// How a sub-goal stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalStatus {
    /// The sub-goal.
    pub goal: Goal,
    /// Its name, e.g. `place book on mat`.
    pub label: String,
    /// When it was reached, s of episode time; `None` if not (yet).
    pub reached_at_s: Option<f64>,
    /// The closest the relevant point came: the grip point to the object (grasp), the
    /// object to its target horizontally (place), the grip point to the switch (press), m.
    pub closest_m: f64,
    /// That distance now (at the end: the final distance), m.
    pub distance_m: f64,
    /// For a grasp: the closest the grip point came to the object while the gripper was
    /// closed (aperture below the grasp threshold), m; `None` if it never closed. Tells a
    /// grasp that closed too far from one that never closed.
    #[serde(default)]
    pub closest_closed_m: Option<f64>,
    /// Where the target lay from the relevant point at the closest approach, in the body
    /// frame then (x forward, y left, z up; a placement's is horizontal: z 0), m: the
    /// object from the grip point (grasp), the target from the object (place), the switch
    /// from the grip point (press). `None` before the first measurement. Tells a reach
    /// that stops short from one that passes aside or above.
    #[serde(default)]
    pub closest_offset_m: Option<[f64; 3]>,
    /// For a placement not yet reached: where its target lay from the object when the
    /// gripper last let the object go, in the body frame then (x forward, y left, z up; z
    /// is the height error: negative when released above the target), m; `None` if the
    /// object was never released. Tells a release beside the target from one above it,
    /// and both from a bag that is never let go.
    #[serde(default)]
    pub released_offset_m: Option<[f64; 3]>,
    /// For a grasp: where the object lay from the grip point when the gripper first closed
    /// without holding it, in the body frame then (x forward, y left, z up), m; `None` if
    /// it never closed or the first close held it. The close a policy times is this one.
    #[serde(default)]
    pub closed_offset_m: Option<[f64; 3]>,
    /// At the goal's gripper event (a grasp's first close, a placement's last release):
    /// the same offset as [`closed_offset_m`](Self::closed_offset_m) or
    /// [`released_offset_m`](Self::released_offset_m), taken from where the arm was
    /// commanded to be instead of where it was (body frame, m). Against the measured
    /// offset it splits a miss into the plan's part (this one) and the arm's lag (the
    /// difference).
    #[serde(default)]
    pub command_offset_m: Option<[f64; 3]>,
    /// Where the base stood at the goal's gripper event (a grasp's first close, or the
    /// close that held when none failed before it; a placement's last release): `G` x, y
    /// (m) and heading (rad). Against the demonstrations' stand it tells a placement missed
    /// by the base (a turn short) from one missed by the hand.
    #[serde(default)]
    pub event_base: Option<[f64; 3]>,
    /// For a grasp: how long the grip point was within the grasp radius of the object
    /// before the grasp held it, s of episode time (0 if it never came within it).
    #[serde(default)]
    pub in_reach_s: f64,
    /// For a grasp: the smallest gripper aperture (of `[0, 1]`) while the grip point was
    /// within the grasp radius of the object and the grasp did not yet hold it; `None` if
    /// it never came within it. At or above [`GRASP_APERTURE`], the hand was at the
    /// object and the gripper did not close far enough (near 1: not at all), which tells
    /// a missed close from a missed reach.
    #[serde(default)]
    pub least_aperture_in_reach: Option<f64>,
    /// Where the base stood at the closest approach: `G` x, y (m) and heading (rad); `None`
    /// before the first measurement. Against the demonstrations' stand it tells a reach
    /// missed by the base (a walk that stops short) from one missed by the arm.
    #[serde(default)]
    pub closest_base: Option<[f64; 3]>,
    /// For a grasp that held: where the object lay from the grip point when the gripper
    /// took hold of it, in the body frame then (x forward, y left, z up), m; `None` until
    /// it holds. The object rides in the hand at this offset until it is let go, so a
    /// placement released high with the hand where the demonstrations release it means a
    /// grasp that took the object low (a demonstration holds it 1 cm below the grip
    /// point).
    #[serde(default)]
    pub held_offset_m: Option<[f64; 3]>,
    /// For a grasp or a press: at the closest approach, where the target lay from the grip
    /// point the arm was commanded to (its target after the actuation delay), in the body
    /// frame then (x forward, y left, z up), m; `None` for a placement and before the first
    /// measurement. Against [`closest_offset_m`](Self::closest_offset_m) it splits a reach
    /// that stops short into the plan's part (this one) and the arm's lag (the difference).
    #[serde(default)]
    pub closest_command_offset_m: Option<[f64; 3]>,
    /// For a grasp: how many times the gripper closed (fell below [`GRASP_APERTURE`])
    /// holding nothing while the grasp was not yet reached. With the grasp reached, the
    /// closes it took to recover from a miss; 0 for a first close that held.
    #[serde(default)]
    pub missed_closes: usize,
}

impl GoalStatus {
    /// `goal` before any measurement: not reached, at no distance yet.
    pub fn pending(goal: Goal) -> Self {
        Self {
            label: goal.label(),
            goal,
            reached_at_s: None,
            closest_m: f64::INFINITY,
            distance_m: f64::INFINITY,
            closest_closed_m: None,
            closest_offset_m: None,
            released_offset_m: None,
            closed_offset_m: None,
            command_offset_m: None,
            event_base: None,
            in_reach_s: 0.0,
            least_aperture_in_reach: None,
            closest_base: None,
            held_offset_m: None,
            closest_command_offset_m: None,
            missed_closes: 0,
        }
    }

    /// Whether it was reached.
    pub fn reached(&self) -> bool {
        self.reached_at_s.is_some()
    }
}

/// The simulated robot in its room.
pub struct SimRobot {
    spec: SceneSpec,
    stage: Stage,
    chest: ChestMount,
    rig: RigConfig,
    cfg: SimRobotConfig,
    rng: ChaCha8Rng,
    t_s: f64,
    base: Se2,
    v_mps: f64,
    omega_radps: f64,
    /// This episode's actuation errors: speed gain − 1, yaw per metre (rad/m).
    speed_error: f64,
    yaw_per_m_rad: f64,
    chest_from_hand: Isometry3<f64>,
    aperture: f64,
    /// The gripper was closed (below the grasp threshold) at the last step.
    was_closed: bool,
    objects: Vec<Isometry3<f64>>,
    attached: Option<(usize, Isometry3<f64>)>,
    goals: Vec<GoalStatus>,
    pending: VecDeque<(f64, RobotCommand)>,
    applied: RobotCommand,
    start: Se2,
}

/// Where the fingertips meet, in the hand camera frame.
fn grip_point() -> Point3<f64> {
    Point3::from(GRIP_POINT_IN_HAND)
}

/// Mixed into a trial's seed so its scene differs from the session of the same seed.
const TRIAL_SALT: u64 = 0x7219_1A15;

fn normal(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    Normal::new(0.0, sigma.max(1e-15)).map_or(0.0, |d| d.sample(rng))
}

impl SimRobot {
    /// A trial of `task` (§V-A): a scene drawn by the protocol from `seed` (objects reset by
    /// hand, ±2 cm and ±5°), the robot at the nominal start moved by the config's start
    /// jitter.
    pub fn trial(task: Task, seed: u64, rig: &RigConfig, cfg: &SimRobotConfig) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ TRIAL_SALT);
        let scene = SceneSpec::draw(task, seed, StartJitter::NONE, &mut rng);
        Self::new(&scene, seed, rig, cfg)
    }

    /// The robot in `scene` (e.g. a recorded session's, to replay it), at the scene's start
    /// moved by the config's start jitter; `seed` draws the jitter, the actuation errors and
    /// the sensor noise.
    pub fn new(
        scene: &SceneSpec,
        seed: u64,
        rig: &RigConfig,
        cfg: &SimRobotConfig,
    ) -> Result<Self> {
        let stage = Stage::new(scene, rig, true)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xDE_9107);
        let start = cfg.start_jitter().draw(scene.start, &mut rng);
        let speed_error = normal(&mut rng, cfg.speed_gain_sigma);
        let yaw_per_m_rad = normal(&mut rng, cfg.yaw_per_m_sigma_rad);
        let chest = ChestMount::default();
        let hand = chest
            .chest_from_body_target(CARRY)
            .ok_or_else(|| Error::Scene {
                reason: "the carry pose is not a body target".into(),
            })?;
        let objects = stage
            .world
            .objects
            .iter()
            .map(|o| o.world_from_object)
            .collect();
        let hold = RobotCommand {
            v_mps: 0.0,
            omega_radps: 0.0,
            chest_from_hand: hand,
            gripper: 1.0,
        };
        let mut robot = Self {
            goals: scene
                .goals
                .iter()
                .cloned()
                .map(GoalStatus::pending)
                .collect(),
            spec: scene.clone(),
            stage,
            chest,
            rig: rig.clone(),
            cfg: cfg.clone(),
            rng,
            t_s: 0.0,
            base: start,
            v_mps: 0.0,
            omega_radps: 0.0,
            speed_error,
            yaw_per_m_rad,
            chest_from_hand: hand,
            aperture: 1.0,
            was_closed: false,
            objects,
            attached: None,
            pending: VecDeque::new(),
            applied: hold,
            start,
        };
        robot.measure_goals(0.0);
        Ok(robot)
    }

    /// The scene.
    pub fn scene(&self) -> &SceneSpec {
        &self.spec
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// The start pose (G).
    pub fn start(&self) -> Se2 {
        self.start
    }

    /// The true base pose (G).
    pub fn base(&self) -> Se2 {
        self.base
    }

    /// The true base velocities (forward m/s, yaw rad/s).
    pub fn base_velocity(&self) -> (f64, f64) {
        (self.v_mps, self.omega_radps)
    }

    /// The settings.
    pub fn config(&self) -> &SimRobotConfig {
        &self.cfg
    }

    /// Odometry: the base pose the wheel encoders measure, with sensor noise (G).
    pub fn odometry(&mut self) -> Se2 {
        Se2::new(
            self.base.x_m + normal(&mut self.rng, self.cfg.odom_sigma_m),
            self.base.y_m + normal(&mut self.rng, self.cfg.odom_sigma_m),
            self.base.yaw_rad + normal(&mut self.rng, self.cfg.odom_sigma_rad),
        )
    }

    /// Arm proprioception: the hand in the body camera frame.
    pub fn chest_from_hand(&self) -> Isometry3<f64> {
        self.chest_from_hand
    }

    /// The gripper aperture.
    pub fn gripper(&self) -> f64 {
        self.aperture
    }

    /// `G ← body camera`.
    pub fn world_from_chest(&self) -> Isometry3<f64> {
        self.world_from_body() * self.chest.body_from_chest()
    }

    /// `G ← body` (x forward, y left, z up at the body camera's centre).
    fn world_from_body(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            nalgebra::Translation3::new(self.base.x_m, self.base.y_m, self.chest.height_m),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.base.yaw_rad),
        )
    }

    /// `level body ← body camera`: the body camera's pitch (the global label's frame is
    /// the level body frame at the episode's start).
    pub fn body_from_chest(&self) -> Isometry3<f64> {
        self.chest.body_from_chest()
    }

    /// `G ← hand camera`.
    pub fn world_from_hand(&self) -> Isometry3<f64> {
        self.world_from_chest() * self.chest_from_hand
    }

    /// The fingertip point, `G`, m.
    pub fn grip_point_m(&self) -> Vector3<f64> {
        (self.world_from_hand() * grip_point()).coords
    }

    /// Queues a command; it reaches the actuators after the actuation delay.
    pub fn command(&mut self, cmd: RobotCommand) {
        self.pending
            .push_back((self.t_s + self.cfg.actuation_delay_s, cmd));
    }

    /// Stops at once (emergency): zero base velocity, the arm and gripper held where they are.
    pub fn emergency_stop(&mut self) {
        self.pending.clear();
        self.v_mps = 0.0;
        self.omega_radps = 0.0;
        self.applied = RobotCommand {
            v_mps: 0.0,
            omega_radps: 0.0,
            chest_from_hand: self.chest_from_hand,
            gripper: self.aperture,
        };
    }

    /// Advances the world by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let end = self.t_s + dt_s;
        while let Some((at, cmd)) = self.pending.front().copied() {
            if at > end {
                break;
            }
            self.pending.pop_front();
            self.applied = cmd;
        }
        let c = &self.cfg;
        let follow = |x: f64, target: f64, tau: f64, max_rate: f64| {
            let want = (target - x) * (1.0 - (-dt_s / tau.max(1e-6)).exp());
            x + want.clamp(-max_rate * dt_s, max_rate * dt_s)
        };
        self.v_mps = follow(
            self.v_mps,
            self.applied.v_mps,
            c.base_tau_s,
            c.base_accel_mps2,
        );
        self.omega_radps = follow(
            self.omega_radps,
            self.applied.omega_radps,
            c.base_tau_s,
            c.yaw_accel_radps2,
        );
        // What the motors achieve: the commanded response with this episode's gain and
        // wheel-mismatch errors and per-step noise.
        let (speed_noise, yaw_noise) = (c.speed_noise_mps, c.yaw_rate_noise_radps);
        let moving = self.v_mps.abs() > 1e-4 || self.omega_radps.abs() > 1e-4;
        let (nv, nw) = if moving {
            (
                normal(&mut self.rng, speed_noise),
                normal(&mut self.rng, yaw_noise),
            )
        } else {
            (0.0, 0.0)
        };
        let v = self.v_mps * (1.0 + self.speed_error) + nv;
        let w = self.omega_radps + self.yaw_per_m_rad * v + nw;
        // Unicycle: move along the heading at mid-step yaw.
        let yaw_mid = self.base.yaw_rad + 0.5 * w * dt_s;
        self.base = Se2::new(
            self.base.x_m + v * dt_s * yaw_mid.cos(),
            self.base.y_m + v * dt_s * yaw_mid.sin(),
            self.base.yaw_rad + w * dt_s,
        );
        let k = 1.0 - (-dt_s / c.arm_tau_s.max(1e-6)).exp();
        self.chest_from_hand = interpolate(&self.chest_from_hand, &self.applied.chest_from_hand, k);
        let kg = 1.0 - (-dt_s / c.gripper_tau_s.max(1e-6)).exp();
        self.aperture += (self.applied.gripper.clamp(0.0, 1.0) - self.aperture) * kg;
        self.t_s = end;
        self.interact(dt_s);
    }

    fn object_index(&self, name: &str) -> Option<usize> {
        self.stage.world.objects.iter().position(|o| o.name == name)
    }

    /// Where a released object comes to rest: on the table under it, in the cup, or on the
    /// floor.
    fn settle(&self, i: usize) -> Isometry3<f64> {
        let mut pose = self.objects[i];
        let p = pose.translation.vector;
        let half = self.stage.world.objects[i].size_m.z / 2.0;
        let over = |(x, y, top): ([f64; 2], [f64; 2], f64)| {
            (x[0]..=x[1]).contains(&p.x) && (y[0]..=y[1]).contains(&p.y) && p.z >= top
        };
        let in_cup = self.object_index("cup").filter(|&c| c != i).and_then(|c| {
            let cup = self.objects[c].translation.vector;
            ((p.xy() - cup.xy()).norm() < 0.04 && p.z >= cup.z).then_some(cup.z)
        });
        let rest = if let Some(cup_z) = in_cup {
            cup_z
        } else if over(layout::TABLE_A) {
            layout::TABLE_A.2 + half
        } else if over(layout::TABLE_B) {
            layout::TABLE_B.2 + half
        } else {
            half
        };
        pose.translation.vector.z = rest.min(p.z);
        // Resting upright: only the heading stays.
        let yaw = pose.rotation.euler_angles().2;
        pose.rotation = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        pose
    }

    /// Grasps, releases, presses, and the sub-goals they reach, after a step of `dt_s`.
    fn interact(&mut self, dt_s: f64) {
        let hand = self.world_from_hand();
        let grip = (hand * grip_point()).coords;
        // Where the arm is commanded to hold the hand (its target, after the actuation delay).
        let commanded_hand = self.world_from_chest() * self.applied.chest_from_hand;
        let base = [self.base.x_m, self.base.y_m, self.base.yaw_rad];
        let t = self.t_s;
        match self.attached {
            Some((i, hand_from_object)) => {
                self.objects[i] = hand * hand_from_object;
                if self.aperture > 0.6 {
                    self.attached = None;
                    let name = self.stage.world.objects[i].name.clone();
                    let at = self.objects[i].translation.vector;
                    let body_from_world = self.world_from_body().rotation.inverse();
                    for g in &mut self.goals {
                        if let Goal::Place {
                            object,
                            at_m,
                            tolerance_m,
                            height_tolerance_m,
                            ..
                        } = &g.goal
                            && *object == name
                            && g.reached_at_s.is_none()
                        {
                            let offset = Vector3::from(*at_m) - at;
                            g.released_offset_m = Some((body_from_world * offset).into());
                            let commanded = (commanded_hand * hand_from_object).translation;
                            let command_offset = Vector3::from(*at_m) - commanded.vector;
                            g.command_offset_m = Some((body_from_world * command_offset).into());
                            g.event_base = Some(base);
                            if offset.xy().norm() < *tolerance_m
                                && offset.z.abs() < *height_tolerance_m
                            {
                                g.reached_at_s = Some(t);
                            }
                        }
                    }
                    self.objects[i] = self.settle(i);
                }
            }
            None if self.aperture < GRASP_APERTURE => {
                let near = self
                    .objects
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i, (p.translation.vector - grip).norm()))
                    .filter(|(_, d)| *d < self.cfg.grasp_radius_m)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((i, _)) = near {
                    self.attached = Some((i, hand.inverse() * self.objects[i]));
                    let name = self.stage.world.objects[i].name.clone();
                    let body_from_world = self.world_from_body().rotation.inverse();
                    let held = body_from_world * (self.objects[i].translation.vector - grip);
                    for g in &mut self.goals {
                        if matches!(&g.goal, Goal::Grasp { object } if *object == name)
                            && g.reached_at_s.is_none()
                        {
                            g.reached_at_s = Some(t);
                            g.held_offset_m = Some(held.into());
                            g.event_base.get_or_insert(base);
                        }
                    }
                } else if !self.was_closed {
                    // A close that holds nothing: where each wanted object lay, from the
                    // grip point and from the commanded one.
                    let body_from_world = self.world_from_body().rotation.inverse();
                    let commanded_grip = (commanded_hand * grip_point()).coords;
                    for k in 0..self.goals.len() {
                        let Goal::Grasp { object } = &self.goals[k].goal else {
                            continue;
                        };
                        let Some(i) = self.object_index(object) else {
                            continue;
                        };
                        let at = self.objects[i].translation.vector;
                        let g = &mut self.goals[k];
                        if g.reached_at_s.is_some() {
                            continue;
                        }
                        g.missed_closes += 1;
                        if g.closed_offset_m.is_none() {
                            g.closed_offset_m = Some((body_from_world * (at - grip)).into());
                            g.command_offset_m =
                                Some((body_from_world * (at - commanded_grip)).into());
                            g.event_base = Some(base);
                        }
                    }
                }
            }
            None => {}
        }
        for g in &mut self.goals {
            if let Goal::Press {
                at_m, tolerance_m, ..
            } = &g.goal
                && g.reached_at_s.is_none()
                && (grip - Vector3::from(*at_m)).norm() < *tolerance_m
            {
                g.reached_at_s = Some(t);
            }
        }
        self.was_closed = self.aperture < GRASP_APERTURE;
        self.measure_goals(dt_s);
    }

    /// Updates every goal's distance and closest approach, and a grasp's time in reach, after
    /// a step of `dt_s`.
    fn measure_goals(&mut self, dt_s: f64) {
        let grip = self.grip_point_m();
        let commanded_grip =
            (self.world_from_chest() * self.applied.chest_from_hand * grip_point()).coords;
        let base = [self.base.x_m, self.base.y_m, self.base.yaw_rad];
        let body_from_world = self.world_from_body().rotation.inverse();
        let closed = self.aperture < GRASP_APERTURE;
        for k in 0..self.goals.len() {
            // The target from the relevant point, G (zero once a grasp holds its object).
            let offset = match &self.goals[k].goal {
                Goal::Grasp { object } => match self.object_index(object) {
                    Some(i) if self.attached.is_some_and(|(a, _)| a == i) => Some(Vector3::zeros()),
                    Some(i) => Some(self.objects[i].translation.vector - grip),
                    None => None,
                },
                Goal::Place { object, at_m, .. } => self.object_index(object).map(|i| {
                    let d = Vector3::from(*at_m) - self.objects[i].translation.vector;
                    Vector3::new(d.x, d.y, 0.0)
                }),
                Goal::Press { at_m, .. } => Some(Vector3::from(*at_m) - grip),
            };
            // The same from the commanded grip point, for the goals whose point is the grip.
            let command_offset = match &self.goals[k].goal {
                Goal::Grasp { .. } => offset.map(|o| o + grip - commanded_grip),
                Goal::Press { at_m, .. } => Some(Vector3::from(*at_m) - commanded_grip),
                Goal::Place { .. } => None,
            };
            let d = offset.map_or(f64::INFINITY, |o| o.norm());
            let g = &mut self.goals[k];
            g.distance_m = d;
            if d < g.closest_m {
                g.closest_m = d;
                g.closest_offset_m = offset.map(|o| (body_from_world * o).into());
                g.closest_command_offset_m = command_offset.map(|o| (body_from_world * o).into());
                g.closest_base = Some(base);
            }
            let open_grasp = matches!(g.goal, Goal::Grasp { .. }) && g.reached_at_s.is_none();
            if closed && open_grasp {
                g.closest_closed_m = Some(g.closest_closed_m.map_or(d, |c| c.min(d)));
            }
            if open_grasp && d < self.cfg.grasp_radius_m {
                g.in_reach_s += dt_s;
                let a = self.aperture;
                g.least_aperture_in_reach = Some(g.least_aperture_in_reach.map_or(a, |l| l.min(a)));
            }
        }
    }

    /// The sub-goals and how each stands.
    pub fn goals(&self) -> &[GoalStatus] {
        &self.goals
    }

    /// Every sub-goal reached.
    pub fn success(&self) -> bool {
        !self.goals.is_empty() && self.goals.iter().all(GoalStatus::reached)
    }

    /// The first sub-goal not reached, if any.
    pub fn first_missed(&self) -> Option<&GoalStatus> {
        self.goals.iter().find(|g| !g.reached())
    }

    /// Past the time limit.
    pub fn timed_out(&self) -> bool {
        self.t_s >= self.cfg.time_limit_s
    }

    /// The room's light: off once a switch has been pressed.
    pub fn lights(&self) -> Lights {
        let pressed = self
            .goals
            .iter()
            .any(|g| matches!(g.goal, Goal::Press { .. }) && g.reached());
        if pressed { Lights::Off } else { Lights::On }
    }

    /// The body (chest) and wrist (hand) camera images as JPEGs, at the rig's resolution and
    /// quality.
    pub fn render(&self) -> Result<[Vec<u8>; 2]> {
        let hand = self.world_from_hand();
        let mut out = [Vec::new(), Vec::new()];
        for (slot, (node, pose)) in out
            .iter_mut()
            .zip([(Node::Chest, self.world_from_chest()), (Node::Hand, hand)])
        {
            let img = self.stage.render_with(
                &self.rig.intrinsics(node),
                &pose,
                &hand,
                self.aperture,
                &self.objects,
                self.lights(),
            )?;
            *slot = encode_jpeg(&img, self.rig.jpeg_quality)?;
        }
        Ok(out)
    }

    /// Object names, in the order of [`objects`](Self::objects).
    pub fn object_names(&self) -> Vec<&str> {
        self.stage
            .world
            .objects
            .iter()
            .map(|o| o.name.as_str())
            .collect()
    }

    /// Object poses (G).
    pub fn objects(&self) -> &[Isometry3<f64>] {
        &self.objects
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(task: Task) -> SimRobot {
        SimRobot::trial(task, 3, &RigConfig::default(), &SimRobotConfig::default()).unwrap()
    }

    fn exact() -> SimRobotConfig {
        SimRobotConfig::default().without_actuation_error()
    }

    fn drive(r: &mut SimRobot, v_mps: f64, seconds: f64) {
        let hand = r.chest_from_hand();
        r.command(RobotCommand {
            v_mps,
            omega_radps: 0.0,
            chest_from_hand: hand,
            gripper: 1.0,
        });
        for _ in 0..(seconds / 0.01).round() as usize {
            r.step(0.01);
        }
    }

    #[test]
    fn base_follows_commands_with_lag_and_limits() {
        let mut r =
            SimRobot::trial(Task::TurnOffTheLight, 3, &RigConfig::default(), &exact()).unwrap();
        let start = r.base();
        drive(&mut r, 0.3, 0.01);
        // Not yet: the actuation delay.
        assert!(r.base_velocity().0 < 1e-9);
        drive(&mut r, 0.3, 2.0);
        let (v, _) = r.base_velocity();
        assert!((v - 0.3).abs() < 1e-3, "{v}");
        let moved = start.between(&r.base());
        assert!(
            (moved.x_m - 0.3 * 2.0).abs() < 0.08 && moved.y_m.abs() < 1e-6,
            "{moved:?}"
        );
        r.emergency_stop();
        assert_eq!(r.base_velocity(), (0.0, 0.0));
    }

    #[test]
    fn actuation_errors_move_the_base_off_the_command_and_odometry_sees_it() {
        let rig = RigConfig::default();
        let ends: Vec<Se2> = (0..8)
            .map(|seed| {
                let mut r = SimRobot::trial(
                    Task::TurnOffTheLight,
                    seed,
                    &rig,
                    &SimRobotConfig::default(),
                )
                .unwrap();
                let start = r.base();
                drive(&mut r, 0.3, 5.0);
                let odom = r.odometry();
                assert!((odom.translation() - r.base().translation()).norm() < 0.01);
                start.between(&r.base())
            })
            .collect();
        let lateral: Vec<f64> = ends.iter().map(|e| e.y_m.abs()).collect();
        assert!(lateral.iter().any(|y| *y > 0.002), "{lateral:?}");
        assert!(lateral.iter().all(|y| *y < 0.2), "{lateral:?}");
    }

    #[test]
    fn start_is_randomised_within_bounds() {
        let rig = RigConfig::default();
        let cfg = SimRobotConfig::default();
        let a = SimRobot::trial(Task::BookPlacement, 1, &rig, &cfg).unwrap();
        let b = SimRobot::trial(Task::BookPlacement, 2, &rig, &cfg).unwrap();
        assert_ne!(a.start(), b.start());
        assert_ne!(a.scene().objects, b.scene().objects);
        for r in [&a, &b] {
            let nominal = r.scene().start;
            let d = nominal.between(&r.start());
            assert!(d.translation().norm() <= 0.1 + 1e-9);
            assert!((r.start().yaw_rad - nominal.yaw_rad).abs() <= 15f64.to_radians() + 1e-9);
        }
        // A recorded scene with no jitter: exactly its start.
        let still = SimRobotConfig {
            start_jitter_m: 0.0,
            start_jitter_rad: 0.0,
            ..cfg
        };
        let c = SimRobot::new(a.scene(), 5, &rig, &still).unwrap();
        assert_eq!(c.start(), a.scene().start);
    }

    #[test]
    fn tasks_have_sub_goals_and_cameras_render() {
        assert_eq!(robot(Task::TeaBagPlacement).goals().len(), 2);
        assert_eq!(robot(Task::TurnOffTheLight).goals().len(), 1);
        assert_eq!(robot(Task::BookPlacement).goals().len(), 2);
        assert_eq!(robot(Task::HouseholdManipulation).goals().len(), 3);
        let r = robot(Task::TeaBagPlacement);
        assert!(!r.success());
        assert_eq!(r.first_missed().unwrap().label, "grasp tea_bag");
        assert!(r.goals()[0].distance_m.is_finite());
        let [c, h] = r.render().unwrap();
        assert!(c.starts_with(&[0xFF, 0xD8]) && h.starts_with(&[0xFF, 0xD8]));
    }

    /// The hand target that puts the fingertip point at `at` (G) with the hand's current
    /// orientation.
    fn reach(r: &SimRobot, at: Vector3<f64>) -> Isometry3<f64> {
        let chest = r.world_from_chest();
        let hand_rot = r.chest_from_hand().rotation;
        let grip_in_chest = chest.inverse() * Point3::from(at);
        let offset = hand_rot * grip_point().coords;
        Isometry3::from_parts((grip_in_chest.coords - offset).into(), hand_rot)
    }

    fn hold(r: &mut SimRobot, hand: Isometry3<f64>, gripper: f64, seconds: f64) {
        r.command(RobotCommand {
            v_mps: 0.0,
            omega_radps: 0.0,
            chest_from_hand: hand,
            gripper,
        });
        for _ in 0..(seconds / 0.01).round() as usize {
            r.step(0.01);
        }
    }

    #[test]
    fn pressing_the_switch_reaches_the_goal() {
        let mut r = robot(Task::TurnOffTheLight);
        let Goal::Press { at_m, .. } = r.goals()[0].goal.clone() else {
            panic!("not a press");
        };
        let mean_grey = |jpeg: &[u8]| {
            let img = opencv::imgcodecs::imdecode(
                &opencv::core::Vector::<u8>::from_slice(jpeg),
                opencv::imgcodecs::IMREAD_GRAYSCALE,
            )
            .unwrap();
            opencv::core::mean_def(&img).unwrap()[0]
        };
        assert_eq!(r.lights(), Lights::On);
        let lit = r.render().unwrap();
        let target = reach(&r, Vector3::from(at_m));
        hold(&mut r, target, 0.0, 3.0);
        assert!(r.success(), "{:?}", r.goals());
        assert!(r.goals()[0].closest_m < 0.025);
        // The press turns the light off, and the body camera (which has not moved) sees the
        // room darken.
        assert_eq!(r.lights(), Lights::Off);
        let dark = r.render().unwrap();
        let ratio = mean_grey(&dark[0]) / mean_grey(&lit[0]);
        assert!((0.5..0.7).contains(&ratio), "{ratio}");
    }

    /// A press that stops 6 cm before the switch is missed, and its closest approach says
    /// so: the switch 6 cm ahead of the grip point, the same from the commanded one (the plan
    /// stopped short, not the arm), and the base where it stood. Caught early, the same reach
    /// commanded onto the switch is all lag: far from the grip point, none from the command.
    #[test]
    fn a_press_short_of_the_switch_names_the_plan_or_the_lag() {
        let mut r = robot(Task::TurnOffTheLight);
        let Goal::Press { at_m, .. } = r.goals()[0].goal.clone() else {
            panic!("not a press");
        };
        let ahead = r.world_from_body().rotation * Vector3::x();
        let short = Vector3::from(at_m) - 0.06 * ahead;
        let h = reach(&r, short);
        hold(&mut r, h, 0.0, 3.0);
        let g = &r.goals()[0];
        assert!(!g.reached(), "{g:?}");
        let [x, y, z] = g.closest_offset_m.expect("measured");
        assert!(
            (x - 0.06).abs() < 0.01 && y.abs() < 0.01 && z.abs() < 0.01,
            "{g:?}"
        );
        let [cx, cy, cz] = g.closest_command_offset_m.expect("a press has one");
        assert!(
            (cx - 0.06).abs() < 0.005 && cy.abs() < 0.005 && cz.abs() < 0.005,
            "{g:?}"
        );
        let [bx, by, byaw] = g.closest_base.expect("measured");
        let s = r.start();
        assert!(
            (bx - s.x_m).abs() < 1e-9
                && (by - s.y_m).abs() < 1e-9
                && (byaw - s.yaw_rad).abs() < 1e-9,
            "{g:?} {s:?}"
        );
        let mut early = robot(Task::TurnOffTheLight);
        let start = (early.grip_point_m() - Vector3::from(at_m)).norm();
        let h = reach(&early, Vector3::from(at_m));
        hold(&mut early, h, 0.0, 0.05);
        let g = &early.goals()[0];
        let measured = Vector3::from(g.closest_offset_m.expect("measured"));
        let commanded = Vector3::from(g.closest_command_offset_m.expect("a press has one"));
        assert!(measured.norm() > 0.5 * start, "{start} {g:?}");
        assert!(commanded.norm() < 0.005, "{g:?}");
    }

    /// A close commanded with a long reach comes before the lagging arm arrives: the first
    /// close's offset from the grip point is the whole reach, from the commanded grip point
    /// none of it (the plan was right, the arm late).
    #[test]
    fn the_first_close_splits_a_miss_into_plan_and_lag() {
        let mut r = robot(Task::BookPlacement);
        let book = Vector3::from(r.scene().placement("book").unwrap().xyz_m);
        let start = (r.grip_point_m() - book).norm();
        let h = reach(&r, book);
        hold(&mut r, h, 0.0, 1.0);
        let g = &r.goals()[0];
        let measured = Vector3::from(g.closed_offset_m.expect("it closed"));
        let commanded = Vector3::from(g.command_offset_m.expect("it closed"));
        assert!(measured.norm() > 0.5 * start, "{start} {g:?}");
        assert!(commanded.norm() < 0.005, "{g:?}");
        // The base had not moved: the event's base is the start.
        let [x, y, yaw] = g.event_base.expect("it closed");
        let s = r.start();
        assert!(
            (x - s.x_m).abs() < 1e-9 && (y - s.y_m).abs() < 1e-9,
            "{g:?}"
        );
        assert!((yaw - s.yaw_rad).abs() < 1e-9, "{g:?}");
    }

    /// Held open at the book, the grasp is in reach with the gripper at its widest; closed
    /// part of the way (above the threshold), that is its least aperture and it holds
    /// nothing; closed, it holds, and the time in reach stops there.
    #[test]
    fn a_grasp_in_reach_records_how_far_the_gripper_closed() {
        let mut r = robot(Task::BookPlacement);
        let book = Vector3::from(r.scene().placement("book").unwrap().xyz_m);
        assert_eq!(
            r.goals()[0].least_aperture_in_reach,
            None,
            "not in reach at the start"
        );
        let h = reach(&r, book);
        hold(&mut r, h, 1.0, 2.0);
        let g = &r.goals()[0];
        // The arm (0.15 s time constant) takes part of the first second to get there.
        assert!((1.0..=2.0 + 1e-9).contains(&g.in_reach_s), "{g:?}");
        assert!(g.least_aperture_in_reach.expect("in reach") > 0.99, "{g:?}");
        hold(&mut r, h, 0.6, 1.0);
        let g = &r.goals()[0];
        assert!(!g.reached(), "{g:?}");
        let least = g.least_aperture_in_reach.expect("in reach");
        assert!((least - 0.6).abs() < 0.01, "{g:?}");
        hold(&mut r, h, 0.0, 1.0);
        let held_after_s = r.goals()[0].in_reach_s;
        assert!(r.goals()[0].reached(), "{:?}", r.goals());
        hold(&mut r, h, 0.0, 1.0);
        let g = &r.goals()[0];
        assert_eq!(g.in_reach_s, held_after_s, "{g:?}");
        assert!(g.least_aperture_in_reach.expect("in reach") >= GRASP_APERTURE - 0.02);
    }

    #[test]
    fn grasping_and_placing_the_book_reaches_both_goals() {
        let mut r = robot(Task::BookPlacement);
        let book = Vector3::from(r.scene().placement("book").unwrap().xyz_m);
        let Goal::Place { at_m, .. } = r.goals()[1].goal.clone() else {
            panic!("not a place");
        };
        // Closed 10 cm above the book: not grasped, and the failure says how far it closed.
        let mut above = robot(Task::BookPlacement);
        let h = reach(&above, book + Vector3::new(0.0, 0.0, 0.10));
        hold(&mut above, h, 1.0, 2.0);
        assert_eq!(above.goals()[0].closest_closed_m, None, "open so far");
        let h = reach(&above, book + Vector3::new(0.0, 0.0, 0.10));
        hold(&mut above, h, 0.0, 1.0);
        let g = &above.goals()[0];
        assert!(!g.reached());
        let closed = g.closest_closed_m.expect("it closed");
        assert!((closed - 0.10).abs() < 0.03, "{g:?}");
        // At the closest approach the book lay below the fingertips, not ahead or aside.
        let [ahead, left, up] = g.closest_offset_m.expect("measured");
        assert!(
            (up + 0.10).abs() < 0.03 && ahead.abs() < 0.02 && left.abs() < 0.02,
            "{g:?}"
        );
        assert_eq!(g.missed_closes, 1, "{g:?}");
        // Opened, taken down onto the book and closed again: it holds, after one miss.
        hold(&mut above, h, 1.0, 1.0);
        let h = reach(&above, book);
        hold(&mut above, h, 1.0, 1.5);
        hold(&mut above, h, 0.0, 1.0);
        let g = &above.goals()[0];
        assert!(g.reached() && g.missed_closes == 1, "{g:?}");
        let h = reach(&r, book);
        hold(&mut r, h, 1.0, 2.0);
        let h = reach(&r, book);
        hold(&mut r, h, 0.0, 1.0);
        assert!(r.goals()[0].reached(), "{:?}", r.goals());
        assert_eq!(r.goals()[0].missed_closes, 0, "the first close held");
        let held = Vector3::from(r.goals()[0].held_offset_m.expect("held"));
        assert!(held.norm() < 0.01, "{held:?}");
        // Taken 3 cm below the grip point, the book rides there.
        let mut low = robot(Task::BookPlacement);
        let h = reach(&low, book + Vector3::new(0.0, 0.0, 0.03));
        hold(&mut low, h, 1.0, 2.0);
        assert_eq!(low.goals()[0].held_offset_m, None, "open");
        let h = reach(&low, book + Vector3::new(0.0, 0.0, 0.03));
        hold(&mut low, h, 0.0, 1.0);
        let [ahead, left, up] = low.goals()[0].held_offset_m.expect("held");
        assert!(
            (up + 0.03).abs() < 0.01 && ahead.abs() < 0.01 && left.abs() < 0.01,
            "{:?}",
            low.goals()
        );
        // Released 5 cm off the mat: not placed; then placed on it.
        let off = Vector3::new(at_m[0] + 0.08, at_m[1], at_m[2] + 0.01);
        let mut r2 = robot(Task::BookPlacement);
        let h = reach(&r2, book);
        hold(&mut r2, h, 1.0, 2.0);
        let h = reach(&r2, book);
        hold(&mut r2, h, 0.0, 1.0);
        let h = reach(&r2, off);
        hold(&mut r2, h, 0.0, 3.0);
        let h = reach(&r2, off);
        hold(&mut r2, h, 1.0, 1.0);
        assert!(!r2.success());
        assert_eq!(r2.first_missed().unwrap().label, "place book on mat");
        // The release is recorded: the target 8 cm off horizontally, about level.
        let [x, y, z] = r2.goals()[1].released_offset_m.expect("released");
        assert!(
            (x.hypot(y) - 0.08).abs() < 0.02 && z.abs() < 0.03,
            "{:?}",
            r2.goals()
        );
        assert_eq!(r.goals()[1].released_offset_m, None, "not released yet");
        assert!(
            (r2.goals()[1].distance_m - 0.08).abs() < 0.02,
            "{:?}",
            r2.goals()
        );
        let on = Vector3::new(at_m[0], at_m[1], at_m[2] + 0.01);
        let h = reach(&r, on);
        hold(&mut r, h, 0.0, 3.0);
        let h = reach(&r, on);
        hold(&mut r, h, 1.0, 1.0);
        assert!(r.success(), "{:?}", r.goals());
        // It rests on table B.
        let z = r.objects()[0].translation.vector.z;
        assert!((z - (layout::TABLE_B.2 + 0.015)).abs() < 1e-6, "{z}");
    }
}
