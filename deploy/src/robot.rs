//! Robots: what the runners observe and command. [`SimBackend`] is the sim's mobile
//! manipulator; [`AgileX`] drives a Tracer 2.0 base and a Piper arm over two CAN buses;
//! [`DryRun`] closes the loop on the sim while encoding every command as the AgileX frames it
//! would send (to a candump log).
//!
//! Frames: the base pose is odometry in the robot's odometry frame (the executor makes it
//! relative to the episode's first pose); the hand pose is the wrist camera in the body
//! (chest) camera frame, mapped to and from the arm with the mount calibration.

use std::time::{Duration, Instant};

use mumi_kinematics::{Isometry3, Se2, Vector3};
use mumi_sim::{GoalStatus, RigConfig, RobotCommand, SceneSpec, SimRobot, SimRobotConfig, Task};

use crate::camera::Cameras;
use crate::can::CanBus;
use crate::config::Mount;
use crate::error::Error;
use crate::executor::Command;
use crate::piper::{self, EndPose, EndPoseAssembler, GripperCommand};
use crate::tracer::{self, MotionCommand};

/// What the robot reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Base odometry pose.
    pub base: Se2,
    /// Wrist camera in the body camera frame.
    pub chest_from_hand: Isometry3<f64>,
    /// Gripper aperture in `[0, 1]`.
    pub gripper: f64,
}

/// How an episode stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Still going.
    Running,
    /// Every sub-goal reached.
    Success,
    /// Out of time.
    TimedOut,
    /// Stopped by the operator (emergency stop).
    Stopped,
}

/// What a simulator knows that a robot does not: the world as it truly is, for recordings
/// and diagnostics. All in the room frame `G`.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldView {
    /// The true base pose.
    pub base: Se2,
    /// `G ← body camera`.
    pub world_from_chest: Isometry3<f64>,
    /// `G ← wrist camera`.
    pub world_from_hand: Isometry3<f64>,
    /// The gripper's fingertip point, m.
    pub grip_m: Vector3<f64>,
    /// The objects, by name.
    pub objects: Vec<(String, Isometry3<f64>)>,
    /// The sub-goals and how each stands.
    pub goals: Vec<GoalStatus>,
}

/// A robot.
pub trait Robot {
    /// Odometry and proprioception.
    fn state(&mut self) -> Result<RobotState, Error>;
    /// The body and wrist camera JPEGs, and how long acquiring them took, s.
    fn images(&mut self) -> Result<([Vec<u8>; 2], f64), Error>;
    /// The image acquisition time Δ_in the robot's cameras take, s (reported for sources
    /// that need no images).
    fn input_s(&self) -> f64;
    /// Sends a command; returns the dispatch time Δ_exe, s.
    fn send(&mut self, cmd: &Command) -> Result<f64, Error>;
    /// Between control ticks: hardware whose base stops without fresh commands (the Tracer
    /// wants ≥ 50 Hz) repeats the last one, or zero once it is older than `watchdog_s`.
    fn keepalive(&mut self, _watchdog_s: f64) -> Result<(), Error> {
        Ok(())
    }
    /// Emergency stop: base to zero, arm stopped.
    fn emergency_stop(&mut self) -> Result<(), Error>;
    /// Lets `dt_s` pass: the simulator steps its physics; hardware reads its feedback.
    fn advance(&mut self, dt_s: f64) -> Result<(), Error>;
    /// How the episode stands (hardware: always running).
    fn outcome(&self) -> Outcome;
    /// The true world, where the robot is simulated (hardware: `None`).
    fn world(&self) -> Option<WorldView> {
        None
    }
}

/// The simulated robot.
pub struct SimBackend {
    robot: SimRobot,
    /// Time to render both cameras is real; this is the acquisition time reported (Δ_in), s.
    input_s: f64,
}

/// Physics substep of the simulated robot, s.
pub const SIM_STEP_S: f64 = 0.005;

impl SimBackend {
    /// A trial of `task` (§V-A: the scene drawn from `seed`, the start randomised by `cfg`);
    /// images are reported as taking `input_s` to acquire.
    pub fn trial(
        task: Task,
        seed: u64,
        rig: &RigConfig,
        cfg: &SimRobotConfig,
        input_s: f64,
    ) -> Result<Self, Error> {
        Ok(Self {
            robot: SimRobot::trial(task, seed, rig, cfg)?,
            input_s,
        })
    }

    /// The robot in a given scene (a recorded session's, to replay it), its start moved by
    /// `cfg`'s jitter drawn from `seed`.
    pub fn in_scene(
        scene: &SceneSpec,
        seed: u64,
        rig: &RigConfig,
        cfg: &SimRobotConfig,
        input_s: f64,
    ) -> Result<Self, Error> {
        Ok(Self {
            robot: SimRobot::new(scene, seed, rig, cfg)?,
            input_s,
        })
    }

    /// The simulated robot.
    pub fn sim(&self) -> &SimRobot {
        &self.robot
    }
}

impl Robot for SimBackend {
    fn input_s(&self) -> f64 {
        self.input_s
    }

    fn state(&mut self) -> Result<RobotState, Error> {
        Ok(RobotState {
            base: self.robot.odometry(),
            chest_from_hand: self.robot.chest_from_hand(),
            gripper: self.robot.gripper(),
        })
    }

    fn images(&mut self) -> Result<([Vec<u8>; 2], f64), Error> {
        Ok((self.robot.render()?, self.input_s))
    }

    fn send(&mut self, cmd: &Command) -> Result<f64, Error> {
        self.robot.command(RobotCommand {
            v_mps: cmd.base.v_mps,
            omega_radps: cmd.base.omega_radps,
            chest_from_hand: cmd.chest_from_hand,
            gripper: cmd.gripper,
        });
        Ok(self.robot.config().actuation_delay_s)
    }

    fn emergency_stop(&mut self) -> Result<(), Error> {
        self.robot.emergency_stop();
        Ok(())
    }

    fn advance(&mut self, dt_s: f64) -> Result<(), Error> {
        let n = (dt_s / SIM_STEP_S).round().max(1.0) as usize;
        for _ in 0..n {
            self.robot.step(dt_s / n as f64);
        }
        Ok(())
    }

    fn outcome(&self) -> Outcome {
        if self.robot.success() {
            Outcome::Success
        } else if self.robot.timed_out() {
            Outcome::TimedOut
        } else {
            Outcome::Running
        }
    }

    fn world(&self) -> Option<WorldView> {
        let r = &self.robot;
        Some(WorldView {
            base: r.base(),
            world_from_chest: r.world_from_chest(),
            world_from_hand: r.world_from_hand(),
            grip_m: r.grip_point_m(),
            objects: r
                .object_names()
                .into_iter()
                .map(str::to_owned)
                .zip(r.objects().iter().copied())
                .collect(),
            goals: r.goals().to_vec(),
        })
    }
}

/// The AgileX Tracer 2.0 base and Piper arm over CAN.
pub struct AgileX {
    link: Link,
    odom: Se2,
    velocity: (f64, f64),
    arm: Option<EndPose>,
    assembler: EndPoseAssembler,
    gripper: f64,
    fault: Option<String>,
    last_feedback: Instant,
    cameras: Option<Cameras>,
}

/// The two AgileX buses, the mount calibration, and the last base command (for the 50 Hz
/// keep-alive): what the hardware robot and the dry run share.
struct Link {
    base_bus: Box<dyn CanBus>,
    arm_bus: Box<dyn CanBus>,
    mount: Mount,
    last_base: Option<(Instant, MotionCommand)>,
}

impl Link {
    /// Puts the base under CAN command, enables the arm's motors, end-pose mode: the frames
    /// every AgileX session starts with (3).
    fn start(
        mut base_bus: Box<dyn CanBus>,
        mut arm_bus: Box<dyn CanBus>,
        mount: &Mount,
    ) -> Result<Self, Error> {
        base_bus.send(&tracer::enable_can_control())?;
        arm_bus.send(&piper::motor_enable(true))?;
        arm_bus.send(&piper::end_pose_mode(50))?;
        Ok(Self {
            base_bus,
            arm_bus,
            mount: mount.clone(),
            last_base: None,
        })
    }

    /// The stop every stop path sends, hardware and dry run alike: the base commanded to zero
    /// (and kept there by the keep-alives), then the arm's emergency stop. Returns the frames
    /// sent (2).
    fn stop(&mut self) -> Result<usize, Error> {
        let zero = MotionCommand {
            v_mps: 0.0,
            omega_radps: 0.0,
        };
        self.last_base = Some((Instant::now(), zero));
        self.base_bus.send(&zero.encode())?;
        self.arm_bus.send(&piper::emergency_stop(true))?;
        Ok(2)
    }

    /// Sends one command's frames; returns how many and the time it took, s.
    fn send(&mut self, cmd: &Command) -> Result<(usize, f64), Error> {
        let t = Instant::now();
        let (base, arm) = agilex_frames(&self.mount, cmd);
        self.last_base = Some((t, base));
        self.base_bus.send(&base.encode())?;
        for f in &arm {
            self.arm_bus.send(f)?;
        }
        Ok((1 + arm.len(), t.elapsed().as_secs_f64()))
    }

    /// The base's keep-alive: the last command while fresh, zero after `watchdog_s`.
    fn keepalive(&mut self, watchdog_s: f64) -> Result<(), Error> {
        let frame = match self.last_base {
            Some((at, cmd)) if at.elapsed().as_secs_f64() <= watchdog_s => cmd.encode(),
            _ => MotionCommand {
                v_mps: 0.0,
                omega_radps: 0.0,
            }
            .encode(),
        };
        self.base_bus.send(&frame)
    }
}

/// The AgileX frames of one command: the base's motion command, and the arm's end pose
/// (0x152-0x154, through the mount calibration) and gripper.
pub fn agilex_frames(mount: &Mount, cmd: &Command) -> (MotionCommand, Vec<crate::can::CanFrame>) {
    let base = MotionCommand {
        v_mps: cmd.base.v_mps,
        omega_radps: cmd.base.omega_radps,
    };
    let pose = EndPose::from_isometry(&mount.arm_target(&cmd.chest_from_hand));
    let mut arm: Vec<_> = pose.encode().into();
    arm.push(
        GripperCommand {
            stroke_m: cmd.gripper.clamp(0.0, 1.0) * mount.gripper_stroke_m,
            effort_nm: 1.0,
            enable: true,
        }
        .encode(),
    );
    (base, arm)
}

impl AgileX {
    /// Takes the buses, puts the base under CAN command, enables the arm's motors and puts
    /// the arm in end-pose mode.
    pub fn connect(
        base_bus: Box<dyn CanBus>,
        arm_bus: Box<dyn CanBus>,
        mount: &Mount,
    ) -> Result<Self, Error> {
        Ok(Self {
            link: Link::start(base_bus, arm_bus, mount)?,
            odom: Se2::identity(),
            velocity: (0.0, 0.0),
            arm: None,
            assembler: EndPoseAssembler::default(),
            gripper: 1.0,
            fault: None,
            last_feedback: Instant::now(),
            cameras: None,
        })
    }

    /// With the body and wrist cameras (without them only image-free sources run).
    pub fn with_cameras(mut self, cameras: Cameras) -> Self {
        self.cameras = Some(cameras);
        self
    }

    fn read_feedback(&mut self) -> Result<(), Error> {
        while let Some(f) = self.link.base_bus.recv(Duration::ZERO)? {
            self.last_feedback = Instant::now();
            match tracer::Feedback::decode(&f) {
                Some(tracer::Feedback::Motion { v_mps, omega_radps }) => {
                    self.velocity = (v_mps, omega_radps);
                }
                Some(tracer::Feedback::System {
                    vehicle_state,
                    error_code,
                    ..
                }) if vehicle_state != 0 || error_code != 0 => {
                    self.fault = Some(format!(
                        "Tracer reports state {vehicle_state}, error {error_code:#06x}"
                    ));
                }
                _ => {}
            }
        }
        while let Some(f) = self.link.arm_bus.recv(Duration::ZERO)? {
            match piper::Feedback::decode(&f) {
                Some(piper::Feedback::EndPosePart { part, raw }) => {
                    if let Some(p) = self.assembler.push(part, raw) {
                        self.arm = Some(p);
                    }
                }
                Some(piper::Feedback::Gripper { stroke_m, .. }) => {
                    self.gripper = (stroke_m / self.link.mount.gripper_stroke_m).clamp(0.0, 1.0);
                }
                Some(piper::Feedback::Status {
                    arm_status,
                    error_code,
                    ..
                }) if arm_status != 0 || error_code != 0 => {
                    self.fault = Some(format!(
                        "Piper reports status {arm_status}, error {error_code:#06x}"
                    ));
                }
                _ => {}
            }
        }
        Ok(())
    }
}

impl Robot for AgileX {
    fn input_s(&self) -> f64 {
        0.0
    }

    fn state(&mut self) -> Result<RobotState, Error> {
        if let Some(reason) = self.fault.take() {
            return Err(Error::Robot { reason });
        }
        let arm = self.arm.ok_or_else(|| Error::Robot {
            reason: "no end-pose feedback (0x2A2-0x2A4) from the arm yet".into(),
        })?;
        Ok(RobotState {
            base: self.odom,
            chest_from_hand: self.link.mount.hand_of(&arm.to_isometry()),
            gripper: self.gripper,
        })
    }

    fn images(&mut self) -> Result<([Vec<u8>; 2], f64), Error> {
        match &mut self.cameras {
            Some(c) => c.read(),
            None => Err(Error::Robot {
                reason: "the AgileX robot was set up without cameras".into(),
            }),
        }
    }

    fn keepalive(&mut self, watchdog_s: f64) -> Result<(), Error> {
        self.link.keepalive(watchdog_s)
    }

    fn send(&mut self, cmd: &Command) -> Result<f64, Error> {
        Ok(self.link.send(cmd)?.1)
    }

    fn emergency_stop(&mut self) -> Result<(), Error> {
        self.link.stop().map(|_| ())
    }

    fn advance(&mut self, dt_s: f64) -> Result<(), Error> {
        self.read_feedback()?;
        // Integrate the reported velocities (unicycle, mid-step heading).
        let (v, w) = self.velocity;
        let yaw = self.odom.yaw_rad + 0.5 * w * dt_s;
        self.odom = Se2::new(
            self.odom.x_m + v * dt_s * yaw.cos(),
            self.odom.y_m + v * dt_s * yaw.sin(),
            self.odom.yaw_rad + w * dt_s,
        );
        if self.last_feedback.elapsed() > Duration::from_secs(1) {
            return Err(Error::Robot {
                reason: format!(
                    "no feedback from the base on {} for 1 s",
                    self.link.base_bus.name()
                ),
            });
        }
        Ok(())
    }

    fn outcome(&self) -> Outcome {
        Outcome::Running
    }
}

/// The sim in the loop, with every command also encoded as AgileX frames on (dry-run) buses.
pub struct DryRun {
    sim: SimBackend,
    link: Link,
    frames_sent: usize,
}

impl DryRun {
    /// Sends the AgileX set-up frames to the buses and wraps the simulated robot.
    pub fn new(
        sim: SimBackend,
        base_bus: Box<dyn CanBus>,
        arm_bus: Box<dyn CanBus>,
        mount: &Mount,
    ) -> Result<Self, Error> {
        Ok(Self {
            sim,
            link: Link::start(base_bus, arm_bus, mount)?,
            frames_sent: 3,
        })
    }

    /// Frames written so far.
    pub fn frames_sent(&self) -> usize {
        self.frames_sent
    }

    /// The simulated robot.
    pub fn sim(&self) -> &SimBackend {
        &self.sim
    }
}

impl Robot for DryRun {
    fn input_s(&self) -> f64 {
        self.sim.input_s()
    }

    fn state(&mut self) -> Result<RobotState, Error> {
        self.sim.state()
    }

    fn images(&mut self) -> Result<([Vec<u8>; 2], f64), Error> {
        self.sim.images()
    }

    fn keepalive(&mut self, watchdog_s: f64) -> Result<(), Error> {
        self.frames_sent += 1;
        self.link.keepalive(watchdog_s)
    }

    fn send(&mut self, cmd: &Command) -> Result<f64, Error> {
        let (frames, dispatch_s) = self.link.send(cmd)?;
        self.frames_sent += frames;
        Ok(dispatch_s + self.sim.send(cmd)?)
    }

    fn emergency_stop(&mut self) -> Result<(), Error> {
        self.frames_sent += self.link.stop()?;
        self.sim.emergency_stop()
    }

    fn advance(&mut self, dt_s: f64) -> Result<(), Error> {
        self.sim.advance(dt_s)
    }

    fn outcome(&self) -> Outcome {
        self.sim.outcome()
    }

    fn world(&self) -> Option<WorldView> {
        self.sim.world()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{CanFrame, MemoryBus};
    use crate::safety::BaseCommand;
    use mumi_kinematics::{Translation3, UnitQuaternion};

    #[test]
    fn agilex_starts_up_sends_commands_and_reads_feedback() {
        let (base, arm) = (MemoryBus::new("can0"), MemoryBus::new("can1"));
        let mount = Mount::default();
        let mut robot =
            AgileX::connect(Box::new(base.clone()), Box::new(arm.clone()), &mount).unwrap();
        let ids = |b: &MemoryBus| b.sent().iter().map(|f| f.id).collect::<Vec<_>>();
        assert_eq!(ids(&base), vec![0x421]);
        assert_eq!(ids(&arm), vec![0x471, 0x151]);
        // No arm feedback yet: the state says so.
        assert!(robot.state().unwrap_err().to_string().contains("0x2A2"));

        let hand = Isometry3::from_parts(
            Translation3::new(0.1, 0.25, 0.45),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        );
        let cmd = Command {
            base: BaseCommand {
                v_mps: 0.3,
                omega_radps: -0.2,
                lateral_mps: 0.0,
            },
            chest_from_hand: hand,
            gripper: 0.5,
            target: None,
        };
        robot.send(&cmd).unwrap();
        assert_eq!(
            base.sent()[1].data,
            vec![0x01, 0x2C, 0xFF, 0x38, 0, 0, 0, 0]
        );
        assert_eq!(ids(&arm)[2..], [0x152, 0x153, 0x154, 0x159]);
        let g = GripperCommand::decode(&arm.sent()[5]).unwrap();
        assert!((g.stroke_m - 0.035).abs() < 1e-9);
        // Keep-alives repeat the command while fresh, zero once stale.
        robot.keepalive(10.0).unwrap();
        assert_eq!(base.sent()[2], base.sent()[1]);
        robot.keepalive(0.0).unwrap();
        assert_eq!(base.sent()[3].data, vec![0; 8]);

        // Feedback: the arm where the command put it, the base moving at 0.5 m/s.
        let pose = EndPose::from_isometry(&mount.arm_target(&hand));
        for f in pose.frames(0x2A2) {
            arm.push(f);
        }
        arm.push(CanFrame::new(0x2A8, [0, 0, 0x36, 0xB0, 0, 0, 0, 0])); // 14 mm
        base.push(
            tracer::Feedback::Motion {
                v_mps: 0.5,
                omega_radps: 0.0,
            }
            .encode(),
        );
        robot.advance(0.1).unwrap();
        robot.advance(0.1).unwrap();
        let s = robot.state().unwrap();
        assert!((s.chest_from_hand.translation.vector - hand.translation.vector).norm() < 1e-5);
        assert!((s.gripper - 0.2).abs() < 1e-9);
        assert!((s.base.x_m - 0.1).abs() < 1e-9, "{:?}", s.base);
        // A fault report surfaces as an error.
        base.push(CanFrame::new(0x211, [1, 1, 1, 0, 0, 0, 0, 0]));
        robot.advance(0.1).unwrap();
        assert!(robot.state().unwrap_err().to_string().contains("Tracer"));
        robot.emergency_stop().unwrap();
        assert_eq!(arm.sent().last().unwrap().id, 0x150);
        let last = base.sent().last().unwrap().clone();
        assert_eq!((last.id, last.data), (0x111, vec![0; 8]));
        // The keep-alives after a stop hold the base at zero.
        robot.keepalive(10.0).unwrap();
        assert_eq!(base.sent().last().unwrap().data, vec![0; 8]);
    }
}
