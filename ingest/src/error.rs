use std::path::PathBuf;

/// Everything ingest can report, each naming the file (last) and, where there is one, the
/// topic or field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("cannot access {path:?}")]
    Io {
        /// The I/O error.
        #[source]
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// OpenCV failed.
    #[error("OpenCV {what}")]
    OpenCv {
        /// What was being done.
        what: &'static str,
        /// The OpenCV error.
        #[source]
        source: opencv::Error,
    },
    /// Image bytes that do not decode.
    #[error("bad image: {reason}")]
    BadImage {
        /// What is wrong.
        reason: String,
    },
    /// A rig configuration that does not parse.
    #[error("rig config: {reason}: {path:?}")]
    Rig {
        /// What is wrong.
        reason: String,
        /// The TOML file.
        path: PathBuf,
    },
    /// A `--shard` spec that is not `I/N` with 0 ≤ I < N.
    #[error("shard {spec:?}: {reason}")]
    Shard {
        /// The spec as given.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// A session that cannot be read or is broken.
    #[error(transparent)]
    Session(#[from] mumi_session::Error),
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
