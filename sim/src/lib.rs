//! The world in software.
//!
//! ## Concepts
//!
//! ### The synthetic capture rig
//! [`simulate`] plays an operator [`Task`] script through two camera+IMU nodes and writes each
//! session exactly as the real rig does (DESIGN.md §5: same topics, types, rates, frame ids,
//! metadata record, `/tf_static`), with the ground truth beside it:
//!
//! ```text
//! DIR/<session>.mcap        the session (ROS 2 MCAP, CDR, zstd chunks)
//! DIR/<session>.truth.csv   100 Hz truth on the chest clock, the fixtures' columns
//! DIR/<session>.truth.json  fixed transforms (G ← board, W_i ← G, I_i ← C_i) and arguments
//! ```
//!
//! ### Scenes
//! A [`SceneSpec`] is what a demonstration or a trial is set in (§V-A): the task's nominal
//! layout with the objects reset by hand (±2 cm, ±5°), the start drawn within 10 cm and ±15°,
//! and the sub-goals ([`Goal`]) the layout defines. Sessions record theirs in the metadata
//! (`scene`, with the task segment's stamps `task_start_ns` / `task_end_ns`), so a replay or
//! an evaluation rebuilds exactly that scene; every scene is in the same room.
//!
//! ### The simulated robot
//! [`SimRobot`] is the paper's mobile manipulator in a scene: differential drive with lag,
//! acceleration limits and actuation error (seen by its odometry), an arm with lag, a
//! gripper that grasps, rendered body and wrist cameras, and every sub-goal tracked
//! ([`GoalStatus`]: reached when, closest and final distance).
//!
//! ### Frames
//! `G` is the generator's gravity-aligned world (z up); each node's VIO output lives in its own
//! world `W_i`, a random yaw and offset from `G`. Truth poses are camera optical frames in `G`.
//!
//! ### Modules
//! - [`render`]: an OpenCV renderer of textured planar quads.
//! - [`world`]: the room, tables, board, switch and task objects.
//! - [`motion`]: operator scripts compiled into smooth trajectories.
//! - [`tasks`]: the paper's four tasks as operator scripts.
//! - [`scene`]: scenes, start jitter, sub-goals.
//! - [`Fault`]: the ways recordings break, on request.
#![warn(missing_docs)]

mod error;
mod fiducials;
pub mod motion;
pub mod render;
mod rig;
pub mod robot;
pub mod scene;
mod task;
pub mod tasks;
pub mod world;

pub use crate::{
    error::{Error, Result},
    fiducials::{board_quad, marker_texture},
    rig::{
        Fault, LIGHTS_OFF_GAIN, Lights, RigConfig, Scene, SessionOutput, SessionSpec, Stage,
        TRUTH_COLUMNS, VioNoise, plan, scene, session_seed, simulate, simulate_session,
    },
    robot::{GRASP_APERTURE, GoalStatus, RobotCommand, SimRobot, SimRobotConfig},
    scene::{Goal, Placement, SceneSpec, StartJitter},
    task::Task,
    tasks::Operator,
};
