use std::path::PathBuf;

/// What can go wrong simulating.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// OpenCV failed while rendering or encoding.
    #[error("OpenCV {what}")]
    OpenCv {
        /// What was being done.
        what: &'static str,
        /// The OpenCV error.
        #[source]
        source: opencv::Error,
    },
    /// Writing a session failed.
    #[error(transparent)]
    Session(#[from] mumi_session::Error),
    /// A file could not be written.
    #[error("cannot write {path:?}")]
    Io {
        /// The I/O error.
        #[source]
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// A task name that is not one of the four.
    #[error(
        "unknown task {name:?} (tea_bag_placement, turn_off_the_light, book_placement, household_manipulation)"
    )]
    UnknownTask {
        /// The name given.
        name: String,
    },
    /// A scene that cannot be built (an unknown object, a script missing a target, a scene
    /// record that does not parse).
    #[error("scene: {reason}")]
    Scene {
        /// What is wrong.
        reason: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
