//! The study's one error type.

use std::path::PathBuf;

/// What can go wrong in a study.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A study setting that cannot run.
    #[error("study settings: {reason}")]
    Settings {
        /// Why.
        reason: String,
    },
    /// The output folder holds another study, or one that `--resume` must continue.
    #[error("study folder {path:?}: {reason}")]
    Folder {
        /// The folder.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A label set of the study's name that it cannot use.
    #[error("label set {name:?}: {reason}")]
    LabelSet {
        /// The label set.
        name: String,
        /// Why.
        reason: String,
    },
    /// A run folder that holds another training.
    #[error("run folder {path:?}: {reason}")]
    Run {
        /// The folder.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A file the study reads or writes.
    #[error("{path:?}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The bar chart could not be drawn.
    #[error("study chart: {reason}")]
    Chart {
        /// Why.
        reason: String,
    },
    /// The catalog.
    #[error(transparent)]
    Catalog(#[from] mumi_catalog::Error),
    /// Labeling.
    #[error(transparent)]
    Labeling(#[from] mumi_labeling::Error),
    /// Training or loading a network.
    #[error(transparent)]
    Training(#[from] mumi_training::Error),
    /// A trial on the simulated robot.
    #[error(transparent)]
    Deploy(#[from] mumi_deploy::Error),
    /// A Rerun recording.
    #[error(transparent)]
    Viz(#[from] mumi_viz::Error),
}

impl Error {
    /// An I/O or format failure on `path`.
    pub(crate) fn file(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        Error::File {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }
}

/// The study's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
