//! The crate's error: what failed and on which file, table, column or session.

use std::path::PathBuf;

/// What can go wrong loading data, training, saving or loading a run, or predicting.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The catalog failed (a snapshot or label set that does not resolve, I/O).
    #[error(transparent)]
    Catalog(#[from] mumi_catalog::Error),
    /// A training TOML that does not load.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The device asked for is not there.
    #[error(transparent)]
    Device(#[from] crate::device::DeviceError),
    /// A table column that is missing or of the wrong type.
    #[error("column {column:?} of {path:?}: {reason}")]
    Column {
        /// The column.
        column: String,
        /// The table.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A labelled frame whose images are not in the snapshot's frames.
    #[error("session {session}: labelled frame {frame_index} has no row in the frames table")]
    MissingFrame {
        /// The session.
        session: String,
        /// The frame.
        frame_index: i32,
    },
    /// An image that does not decode.
    #[error("session {session}, frame {frame_index}, {camera} image: {reason}")]
    Image {
        /// The session.
        session: String,
        /// The frame.
        frame_index: i32,
        /// `chest` or `hand`.
        camera: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The label set has no valid sample in the training split.
    #[error("label set {label_set:?}: no training sample (sessions {sessions:?})")]
    NoSamples {
        /// The label set.
        label_set: String,
        /// The training sessions.
        sessions: Vec<String>,
    },
    /// A file of a run that could not be read or written.
    #[error("cannot access {path:?}")]
    Io {
        /// The I/O error.
        #[source]
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// A run folder whose files do not fit together (a missing file, a bad `run.json`, a
    /// resume against other data or settings).
    #[error("run {path:?}: {reason}")]
    Run {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// libtorch failed.
    #[error("libtorch, {context}")]
    Torch {
        /// The libtorch error.
        #[source]
        source: tch::TchError,
        /// What was being done.
        context: String,
    },
    /// A DDIM step count the policy cannot sample with.
    #[error("--inference-steps {steps}: {reason}")]
    InferenceSteps {
        /// The steps asked for.
        steps: usize,
        /// Why not.
        reason: String,
    },
    /// The PyTorch reference of `mumi bench policy --compare-pytorch` could not run, or
    /// measured another network.
    #[error("PyTorch reference ({command}): {reason}")]
    Reference {
        /// The command run.
        command: String,
        /// What went wrong (the end of its standard error when it failed).
        reason: String,
    },
    /// A latency budget no inference setting fits, or not a budget.
    #[error("--budget-ms {budget_ms}: {reason}")]
    Budget {
        /// The budget, ms.
        budget_ms: f64,
        /// Why not.
        reason: String,
    },
    /// An observation the policy cannot take.
    #[error("observation: {reason}")]
    Observation {
        /// What is wrong.
        reason: String,
    },
}

impl Error {
    /// A libtorch error with what was being done.
    pub(crate) fn torch(context: impl Into<String>) -> impl FnOnce(tch::TchError) -> Self {
        let context = context.into();
        move |source| Error::Torch { source, context }
    }
}
