//! Ingest: from recorded sessions to catalog rows.
//!
//! ## Concepts
//!
//! ### Sessions in, rows out
//! [`mumi_session::read_recording`] decodes a session file; [`process`] turns the
//! [`mumi_session::Recording`] into 10 Hz frames: the ChArUco board detected in both cameras
//! ([`Detector`]), each node's VIO anchored to the board's frame ([`robust_anchor`]), the hand
//! made chest-relative, the base projected to SE(2), the gripper read from the fingertip
//! markers, and the quality metrics the gate checks (the table of them is
//! [`mumi_catalog::METRICS`]; the rig sets their limits in [`QualityConfig`]). [`ingest`] does that for every session
//! under a path, in parallel, and commits the rows to the catalog in batches; a [`Shard`] of
//! the sessions (by content hash) lets many workers split one set of sources between them.
//!
//! ### Bad input
//! A session that cannot be read, or fails the quality gate, is stored rejected with its
//! reasons (each naming file and topic or field); the other sessions of the run land.
#![warn(missing_docs)]

mod anchor;
mod config;
mod detect;
mod error;
mod process;
mod run;
mod shard;

pub use crate::{
    anchor::{Anchor, AnchorConfig, mean_pose, robust_anchor},
    config::{AssemblyConfig, IngestConfig, QualityConfig},
    detect::{
        BoardObservation, DetectConfig, Detection, Detector, FingerObservation, camera_matrices,
        decode_gray, isometry_from_rvec_tvec,
    },
    error::{Error, Result},
    process::{FrameRow, INGEST_VERSION, Processed, process},
    run::{BATCH_SESSIONS, IngestSummary, ingest, ingest_one, to_batch},
    shard::Shard,
};
