//! Ingest: from recorded sessions to catalog rows.
//!
//! ## Concepts
//!
//! ### Session files
//! A session is one ROS 2 MCAP file, or a rosbag2 folder (`metadata.yaml` + `.mcap` files),
//! holding for each node (`chest`, `hand`) JPEG images, camera info, IMU and VIO odometry,
//! plus `/tf_static` (camera-to-IMU extrinsics) and the `mumi.session` metadata record
//! (DESIGN.md §5). [`read_recording`] decodes one into a [`Recording`]; [`SessionWriter`]
//! writes one, as the synthetic rig does.
//!
//! ### Bad input
//! Reading keeps what is good: a file cut short keeps every message before the damage
//! ([`Recording::damage`]); a missing topic, a wrong type, a malformed message or a missing
//! extrinsic each become an [`Error`] in [`Recording::problems`], naming file and topic.
//!
//! ### Modules
//! - [`msgs`]: the ROS 2 message types and their CDR encoding.
//! - [`TopicNames`], [`Node`], [`Stream`]: which topic carries what.
//! - [`SessionMeta`]: the metadata record.
#![warn(missing_docs)]

mod anchor;
mod config;
mod detect;
mod error;
mod meta;
pub mod msgs;
mod process;
mod read;
mod recording;
mod run;
mod topics;
mod write;

pub use crate::{
    anchor::{Anchor, AnchorConfig, mean_pose, robust_anchor},
    config::{AssemblyConfig, IngestConfig, QualityConfig},
    detect::{
        BoardObservation, DetectConfig, Detection, Detector, FingerObservation, camera_matrices,
        charuco_board, decode_gray, dictionary, isometry_from_rvec_tvec,
    },
    error::{Error, Result},
    meta::{BoardSpec, SESSION_RECORD, SessionMeta},
    process::{FrameRow, INGEST_VERSION, Metrics, NodeMetrics, Processed, process},
    read::{SourceKind, find_sessions, read_recording, resolve_static, source_kind},
    recording::{Damage, ImageFrame, ImuSample, Intrinsics, NodeRecording, OdomSample, Recording},
    run::{BATCH_SESSIONS, IngestSummary, ingest, ingest_one, session_id_of, to_batch},
    topics::{Node, Stream, TopicNames},
    write::{ChunkCompression, SessionWriter},
};
