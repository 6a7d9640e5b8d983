//! The session format, at the ground floor: what a capture rig (real or simulated) writes and
//! what ingest reads, with nothing of the catalog above it.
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
//! ### Large sessions
//! A read holds one chunk at a time, never a whole file: the files are hashed as a stream,
//! the summary and each chunk are read at their offsets. [`read_recording_with`] and
//! [`ImageBytes::InFile`] leave the images, nearly all of a session's bytes, in the file:
//! each [`ImageFrame`] then says where it lies ([`ImageAt`]), and an [`ImageReader`] reads
//! the ones a stage needs, a chunk decompressed once for all the images it holds. Only a
//! file without a usable chunk index (cut short, or written unindexed) is read whole, as it
//! must be read from the start.
//!
//! ### Identity
//! A session's id is the first [`SESSION_ID_LEN`] hex digits of the BLAKE3 hash of its files'
//! bytes ([`session_id`], [`session_id_of`]): the same bytes are the same session wherever
//! they lie.
//!
//! ### Bad input
//! Reading keeps what is good: a file cut short keeps every message before the damage, and a
//! damaged chunk of an indexed file is skipped by its index, reading going on with the next
//! ([`Recording::damage`] names each, with the time range lost); a missing topic, a wrong type, a malformed message or a missing
//! extrinsic each become an [`Error`] in [`Recording::problems`], naming file and topic.
//!
//! ### Modules
//! - [`msgs`]: the ROS 2 message types and their CDR encoding.
//! - [`TopicNames`], [`Node`], [`Stream`]: which topic carries what.
//! - [`SessionMeta`], [`BoardSpec`]: the metadata record and the calibration board it names
//!   ([`charuco_board`] builds OpenCV's board of it, for drawing and for detection).
#![warn(missing_docs)]

mod board;
mod error;
mod jpeg;
mod meta;
pub mod msgs;
mod read;
mod recording;
mod topics;
mod write;

pub use crate::{
    board::{charuco_board, dictionary},
    error::{Error, Result},
    jpeg::jpeg_size,
    meta::{BoardSpec, SESSION_RECORD, SessionMeta},
    read::{
        Found, ImageBytes, ImageReader, SESSION_ID_LEN, SourceKind, find_sessions, read_recording,
        read_recording_with, resolve_static, session_id, session_id_of, source_kind,
    },
    recording::{
        Damage, ImageAt, ImageFrame, ImuSample, Intrinsics, LostChunk, NodeRecording, OdomSample,
        Recording,
    },
    topics::{Node, Stream, TopicNames},
    write::{ChunkCompression, SessionWriter},
};
