//! The simulated mobile manipulator (paper §V-A's robot, in the sim's room): a differential
//! drive base with first-order velocity response and acceleration limits, an arm whose end
//! effector tracks targets with lag, a gripper that grasps objects it closes around, a body
//! camera at the chest mount and a wrist camera, rendered with the rig's renderer; the task's
//! sub-goals (what the demonstration achieved) checked as it goes.
//!
//! Frames: the base SE(2) and object poses in the room `G`; the hand pose in the body
//! (chest) camera frame, as the chest-relative labels have it.

use std::collections::VecDeque;
use std::f64::consts::PI;

use mumi_ingest::Node;
use mumi_kinematics::{Se2, interpolate};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::Result;
use crate::motion::{Event, GRIP_POINT_IN_HAND};
use crate::render::encode_jpeg;
use crate::rig::{RigConfig, Scene, SessionSpec, scene};
use crate::tasks::Task;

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
    /// Placement sub-goal: horizontal tolerance, m. Default 0.05.
    pub place_tolerance_m: f64,
    /// Press sub-goal: the grip point within this of the switch, m. Default 0.025.
    pub press_tolerance_m: f64,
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
            odom_sigma_m: 0.001,
            odom_sigma_rad: 0.002,
            start_jitter_m: 0.10,
            start_jitter_rad: 15f64.to_radians(),
            time_limit_s: 120.0,
            grasp_radius_m: 0.04,
            place_tolerance_m: 0.05,
            press_tolerance_m: 0.025,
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

/// A sub-goal of a task.
#[derive(Debug, Clone, PartialEq)]
pub enum Goal {
    /// Object `name` released within tolerance of `at` (G, m).
    Place {
        /// The object.
        name: &'static str,
        /// Where the demonstration put it.
        at: Vector3<f64>,
    },
    /// The grip point brought within tolerance of `at` (G, m).
    Press {
        /// What is pressed.
        name: &'static str,
        /// Where.
        at: Vector3<f64>,
    },
}

/// The simulated robot in its room.
pub struct SimRobot {
    scene: Scene,
    rig: RigConfig,
    cfg: SimRobotConfig,
    rng: ChaCha8Rng,
    t_s: f64,
    base: Se2,
    v_mps: f64,
    omega_radps: f64,
    chest_from_hand: Isometry3<f64>,
    aperture: f64,
    objects: Vec<Isometry3<f64>>,
    attached: Option<(usize, Isometry3<f64>)>,
    goals: Vec<(Goal, bool)>,
    pending: VecDeque<(f64, RobotCommand)>,
    applied: RobotCommand,
    start: Se2,
}

/// Where the fingertips meet, in the hand camera frame.
fn grip_point() -> Point3<f64> {
    Point3::from(GRIP_POINT_IN_HAND)
}

impl SimRobot {
    /// The robot at the start of `task`'s room (objects as seed `seed` places them), its
    /// base randomised around the demonstration's start.
    pub fn new(task: Task, seed: u64, rig: &RigConfig, cfg: &SimRobotConfig) -> Result<Self> {
        let spec = SessionSpec {
            name: format!("deploy-{task}-{seed}"),
            task,
            seed,
            seconds: None,
            fault: None,
        };
        let (scene, _) = scene(&spec, rig)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xDE_9107);
        let demo_start = scene.motion.base_at(0.0);
        let r = cfg.start_jitter_m * rng.random::<f64>().sqrt();
        let a = rng.random_range(0.0..2.0 * PI);
        let start = Se2::new(
            demo_start.x_m + r * a.cos(),
            demo_start.y_m + r * a.sin(),
            demo_start.yaw_rad + rng.random_range(-1.0..=1.0) * cfg.start_jitter_rad,
        );
        let first = scene.motion.at(0.0);
        let goals = Self::goals_of(&scene);
        let objects = scene
            .world
            .objects
            .iter()
            .map(|o| o.world_from_object)
            .collect();
        let hold = RobotCommand {
            v_mps: 0.0,
            omega_radps: 0.0,
            chest_from_hand: first.chest_from_hand(),
            gripper: first.aperture,
        };
        Ok(Self {
            rig: rig.clone(),
            cfg: cfg.clone(),
            rng,
            t_s: 0.0,
            base: start,
            v_mps: 0.0,
            omega_radps: 0.0,
            chest_from_hand: first.chest_from_hand(),
            aperture: first.aperture,
            objects,
            attached: None,
            goals,
            pending: VecDeque::new(),
            applied: hold,
            start,
            scene,
        })
    }

    /// The demonstration's sub-goals: every release places an object where the demonstration
    /// left it; every press is a press of the point it touched.
    fn goals_of(scene: &Scene) -> Vec<(Goal, bool)> {
        let names: Vec<&'static str> = scene.world.objects.iter().map(|o| o.name).collect();
        scene
            .motion
            .events()
            .iter()
            .filter_map(|(t, e)| match e {
                Event::Release(name) => {
                    let i = names.iter().position(|n| n == name)?;
                    let at = scene.object_poses(*t)[i].translation.vector;
                    Some((Goal::Place { name, at }, false))
                }
                Event::Press(name) => {
                    let s = scene.motion.at(*t);
                    let at = (s.world_from_hand * grip_point()).coords;
                    Some((Goal::Press { name, at }, false))
                }
                Event::Grasp(_) => None,
            })
            .collect()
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

    /// Odometry: the base pose with sensor noise (G).
    pub fn odometry(&mut self) -> Se2 {
        let n = |rng: &mut ChaCha8Rng, s: f64| {
            Normal::new(0.0, s.max(1e-12)).map_or(0.0, |d| d.sample(rng))
        };
        Se2::new(
            self.base.x_m + n(&mut self.rng, self.cfg.odom_sigma_m),
            self.base.y_m + n(&mut self.rng, self.cfg.odom_sigma_m),
            self.base.yaw_rad + n(&mut self.rng, self.cfg.odom_sigma_rad),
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
        self.scene.motion.chest_at(self.base)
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
        // Unicycle: move along the heading at mid-step yaw.
        let yaw_mid = self.base.yaw_rad + 0.5 * self.omega_radps * dt_s;
        self.base = Se2::new(
            self.base.x_m + self.v_mps * dt_s * yaw_mid.cos(),
            self.base.y_m + self.v_mps * dt_s * yaw_mid.sin(),
            self.base.yaw_rad + self.omega_radps * dt_s,
        );
        let k = 1.0 - (-dt_s / c.arm_tau_s.max(1e-6)).exp();
        self.chest_from_hand = interpolate(&self.chest_from_hand, &self.applied.chest_from_hand, k);
        let kg = 1.0 - (-dt_s / c.gripper_tau_s.max(1e-6)).exp();
        self.aperture += (self.applied.gripper.clamp(0.0, 1.0) - self.aperture) * kg;
        self.t_s = end;
        self.interact();
    }

    fn world_from_hand(&self) -> Isometry3<f64> {
        self.world_from_chest() * self.chest_from_hand
    }

    /// Grasps, releases, presses, and the sub-goals they reach.
    fn interact(&mut self) {
        let hand = self.world_from_hand();
        let grip = (hand * grip_point()).coords;
        match self.attached {
            Some((i, hand_from_object)) => {
                self.objects[i] = hand * hand_from_object;
                if self.aperture > 0.6 {
                    self.attached = None;
                    let name = self.scene.world.objects[i].name;
                    let at = self.objects[i].translation.vector;
                    let tol = self.cfg.place_tolerance_m;
                    for (goal, done) in &mut self.goals {
                        if let Goal::Place { name: n, at: want } = goal
                            && *n == name
                            && (at.xy() - want.xy()).norm() < tol
                            && (at.z - want.z).abs() < 0.05
                        {
                            *done = true;
                        }
                    }
                }
            }
            None if self.aperture < 0.5 => {
                let near = self
                    .objects
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i, (p.translation.vector - grip).norm()))
                    .filter(|(_, d)| *d < self.cfg.grasp_radius_m)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((i, _)) = near {
                    self.attached = Some((i, hand.inverse() * self.objects[i]));
                }
            }
            None => {}
        }
        let tol = self.cfg.press_tolerance_m;
        for (goal, done) in &mut self.goals {
            if let Goal::Press { at, .. } = goal
                && (grip - *at).norm() < tol
            {
                *done = true;
            }
        }
    }

    /// The sub-goals and whether each is reached.
    pub fn goals(&self) -> &[(Goal, bool)] {
        &self.goals
    }

    /// Every sub-goal reached.
    pub fn success(&self) -> bool {
        !self.goals.is_empty() && self.goals.iter().all(|(_, d)| *d)
    }

    /// Past the time limit.
    pub fn timed_out(&self) -> bool {
        self.t_s >= self.cfg.time_limit_s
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
            let img = self.scene.render_with(
                &self.rig.intrinsics(node),
                &pose,
                &hand,
                self.aperture,
                &self.objects,
            )?;
            *slot = encode_jpeg(&img, self.rig.jpeg_quality)?;
        }
        Ok(out)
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
        SimRobot::new(task, 3, &RigConfig::default(), &SimRobotConfig::default()).unwrap()
    }

    #[test]
    fn base_follows_commands_with_lag_and_limits() {
        let mut r = robot(Task::TurnOffTheLight);
        let start = r.base();
        let hand = r.chest_from_hand();
        r.command(RobotCommand {
            v_mps: 0.3,
            omega_radps: 0.0,
            chest_from_hand: hand,
            gripper: 1.0,
        });
        r.step(0.01);
        // Not yet: the actuation delay.
        assert!(r.base_velocity().0 < 1e-9);
        for _ in 0..200 {
            r.step(0.01);
        }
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
    fn start_is_randomised_within_bounds() {
        let rig = RigConfig::default();
        let cfg = SimRobotConfig::default();
        let a = SimRobot::new(Task::BookPlacement, 1, &rig, &cfg).unwrap();
        let b = SimRobot::new(Task::BookPlacement, 2, &rig, &cfg).unwrap();
        assert_ne!(a.start(), b.start());
        for r in [&a, &b] {
            let demo = r.scene.motion.base_at(0.0);
            let d = demo.between(&r.start());
            assert!(d.translation().norm() <= 0.1 + 1e-9);
            assert!((r.start().yaw_rad - demo.yaw_rad).abs() <= 15f64.to_radians() + 1e-9);
        }
    }

    #[test]
    fn tasks_have_sub_goals_and_cameras_render() {
        assert_eq!(robot(Task::TeaBagPlacement).goals().len(), 1);
        assert_eq!(robot(Task::TurnOffTheLight).goals().len(), 1);
        assert_eq!(robot(Task::HouseholdManipulation).goals().len(), 2);
        let r = robot(Task::TeaBagPlacement);
        assert!(!r.success());
        let [c, h] = r.render().unwrap();
        assert!(c.starts_with(&[0xFF, 0xD8]) && h.starts_with(&[0xFF, 0xD8]));
    }

    #[test]
    fn pressing_the_switch_reaches_the_goal() {
        let mut r = robot(Task::TurnOffTheLight);
        let Goal::Press { at, .. } = r.goals()[0].0.clone() else {
            panic!("not a press");
        };
        // Put the grip point on the switch: the hand target in the body frame.
        let chest = r.world_from_chest();
        let hand_rot = r.chest_from_hand().rotation;
        let grip_in_chest = chest.inverse() * Point3::from(at);
        let offset = hand_rot * grip_point().coords;
        let target = Isometry3::from_parts((grip_in_chest.coords - offset).into(), hand_rot);
        r.command(RobotCommand {
            v_mps: 0.0,
            omega_radps: 0.0,
            chest_from_hand: target,
            gripper: 0.0,
        });
        for _ in 0..300 {
            r.step(0.01);
        }
        assert!(r.success(), "{:?}", r.goals());
    }
}
