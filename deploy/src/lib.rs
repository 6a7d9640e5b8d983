//! Deployment (paper §IV-C, §IV-D): the asynchronous receding-horizon executor with state
//! matching, safety filters, and the robot backends (sim; AgileX Tracer 2.0 + Piper over
//! SocketCAN).
//!
//! ## Concepts
//!
//! ### Asynchronous receding horizon
//! A fixed-rate control loop executes the current chunk's waypoints while the next chunk is
//! inferred from a newer observation; when it arrives it takes over ([`Executor`]). The
//! request is timed from the measured latency so that a chunk has executed `T_a` waypoints
//! when the next lands, and never runs dry under normal latency; with no waypoint left the
//! base stops at once and the arm holds.
//!
//! ### State matching
//! The new chunk is rolled forward from its observation-time state with the labeling codec,
//! and the current state is matched into it (eq. 6, [`match_index`]); waypoints the robot has
//! already passed are dropped. `time` and `none` are the baselines.
//!
//! ### Hand frames
//! States carry the hand in the frame of the policy's label set ([`policy_hand`],
//! [`chest_hand`]): the body camera's (chest labels) or the episode start's level frame
//! (global labels), so a run deploys with the inputs it was trained on.
//!
//! ### Robots and sources
//! A [`Robot`] observes (odometry, proprioception, two JPEGs) and takes commands: the sim's
//! mobile manipulator ([`SimBackend`]), the AgileX hardware over CAN ([`AgileX`]), or the sim
//! with the CAN frames written to a candump log ([`DryRun`]). A [`ChunkSource`] is a trained
//! run ([`LearnedPolicy`]) or a session's own labels replayed ([`ReplayPolicy`]).
#![warn(missing_docs)]

mod camera;
pub mod can;
mod coherence;
mod config;
mod episode;
mod error;
mod executor;
mod frames;
mod matching;
mod open_loop;
pub mod piper;
mod record;
mod robot;
mod safety;
mod source;
mod trace;
pub mod tracer;
mod trials;

pub use crate::{
    camera::Cameras,
    coherence::{
        coherent_chunk, gripper_coherent_chunk, gripper_deviation, mean_chunk, plan_distance,
    },
    config::{HandAnchor, Latency, Limits, Mount, Pose, RobotConfig, Tracking},
    episode::{
        Aggregate, DeployEvent, EpisodeSummary, LatencyMs, MeanStd, failure_of, hand_pose,
        run_realtime, run_simulated, wilson95,
    },
    error::Error,
    executor::{Chunk, Command, Executor, Splice},
    frames::{chest_hand, policy_hand},
    matching::{Matching, MatchingWeights, match_index},
    open_loop::{OpenLoopReport, OpenLoopSpec, open_loop_scatter},
    record::EpisodeRecorder,
    robot::{AgileX, DryRun, Outcome, Robot, RobotState, SIM_STEP_S, SimBackend, WorldView},
    safety::{BaseCommand, SafetyFilter, Watchdog},
    source::{
        ChunkSource, Inferred, LearnedPolicy, Obs, ReplayLabels, ReplayPolicy, ReplaySession,
        Shadowed, replay_sessions,
    },
    trace::TraceWriter,
    trials::{PlannedEpisode, Setting, SimEpisodes, plan_replays, plan_trials, rig_of_run},
};
