//! A label set of a catalog snapshot, out of mumi as a LeRobot v3.0 dataset.
//!
//! ## Concepts
//!
//! ### The layout ([`export_lerobot`])
//! ```text
//! OUT/meta/info.json                          codebase_version "v3.0", fps, features, paths,
//!                                             and "mumi": catalog, snapshot, label set, versions
//! OUT/meta/stats.json                         min/max/mean/std/count per feature (images per
//!                                             channel, (3, 1, 1), in [0, 1])
//! OUT/meta/tasks.parquet                      task string (the pandas index) → task_index
//! OUT/meta/episodes/chunk-000/file-000.parquet  one row per episode: its range in the data,
//!                                             its videos and their time span, flattened stats
//! OUT/data/chunk-000/file-NNN.parquet         one row per frame (rolled at ~100 MB)
//! OUT/videos/observation.images.{chest,hand}/chunk-CCC/file-EEE.mp4
//!                                             one MP4 per episode and camera
//! ```
//! One episode per labelled session, its frames the label set's rows (the task segment) in
//! grid order; a frame's `timestamp` is its position in the episode over the grid rate, which
//! is also its video frame's presentation time, so a reader finds every frame exactly.
//!
//! ### Features
//! `observation.state` (`s_t`), `observation.delta_state` (`Δs_{t-1}`) and `action` (`a_t`)
//! are the label set's 11-D vectors as float32, each dimension named
//! ([`mumi_labeling::STATE_NAMES`], [`mumi_labeling::ACTION_NAMES`]); the hand frame they are
//! in is the label set's variant (`chest` or `global`), recorded beside them.
//! `observation.images.chest` and `observation.images.hand` are the body and wrist cameras'
//! frames (the catalog's JPEGs decoded, encoded as MPEG-4 at the grid rate).
#![warn(missing_docs)]

mod lerobot;

pub use lerobot::{Exported, LeRobotOptions, export_lerobot};

/// What can go wrong exporting.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading the catalog failed.
    #[error(transparent)]
    Catalog(#[from] mumi_catalog::Error),
    /// A file could not be written.
    #[error("cannot write {path:?}")]
    Io {
        /// The I/O error.
        #[source]
        source: std::io::Error,
        /// The file.
        path: std::path::PathBuf,
    },
    /// Arrow or Parquet failed writing a table.
    #[error("writing {path:?}: {reason}")]
    Parquet {
        /// What failed.
        reason: String,
        /// The file.
        path: std::path::PathBuf,
    },
    /// OpenCV failed decoding a frame or encoding a video.
    #[error("{what}: {reason}")]
    Video {
        /// What was being done (the session and frame, or the video file).
        what: String,
        /// What OpenCV said.
        reason: String,
    },
    /// The label set cannot become a LeRobot dataset as it is.
    #[error("label set {label_set:?}: {reason}")]
    Unfit {
        /// The label set.
        label_set: String,
        /// Why.
        reason: String,
    },
    /// The output folder holds something already.
    #[error("{path:?} is not empty: export into a new folder")]
    NotEmpty {
        /// The folder.
        path: std::path::PathBuf,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
