use std::path::PathBuf;

/// Everything reading or writing a session can report, each naming the file (last) and, where
/// there is one, the topic or field.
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
    /// Neither an `.mcap` file nor a rosbag2 folder (nor a folder holding some).
    #[error("not a session (.mcap file or rosbag2 folder): {path:?}")]
    NotASession {
        /// The path given.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("not an MCAP file (bad magic): {path:?}")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The MCAP library failed.
    #[error("MCAP error in {path:?}")]
    Mcap {
        /// The MCAP error.
        #[source]
        source: mcap::McapError,
        /// The file.
        path: PathBuf,
    },
    /// An image a read left in its file ([`ImageAt`](crate::ImageAt)) could not be read
    /// back from it.
    #[error("image in the chunk at byte {chunk_offset}: {reason}: {path:?}")]
    Image {
        /// The chunk record's offset, bytes.
        chunk_offset: u64,
        /// What went wrong (the chunk unreadable, or the image no longer where the read
        /// found it: the file changed).
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// A rosbag2 `metadata.yaml` that cannot be used.
    #[error("rosbag2 metadata: {reason}: {path:?}")]
    Rosbag2 {
        /// What is wrong.
        reason: String,
        /// The `metadata.yaml`.
        path: PathBuf,
    },
    /// The `mumi.session` record is missing or one of its fields is bad.
    #[error("session metadata field {field:?}: {reason}: {path:?}")]
    Metadata {
        /// The record or field.
        field: String,
        /// What is wrong.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// A topic the session needs has no messages.
    #[error("topic {topic} is missing: {path:?}")]
    MissingTopic {
        /// The topic.
        topic: String,
        /// The session.
        path: PathBuf,
    },
    /// A topic carries another message type than the session needs.
    #[error("topic {topic} has type {found}, expected {expected}: {path:?}")]
    WrongType {
        /// The topic.
        topic: String,
        /// The type it must have.
        expected: String,
        /// The type it has.
        found: String,
        /// The file.
        path: PathBuf,
    },
    /// A message that does not decode as its type.
    #[error("topic {topic} message #{index} is malformed: {reason}: {path:?}")]
    Malformed {
        /// The topic.
        topic: String,
        /// Index of the message on its topic.
        index: usize,
        /// What the CDR decoder said (kept in the message: a session's problems are read
        /// as text).
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// A message on a channel that was never declared.
    #[error("message on undeclared channel {channel_id}: {path:?}")]
    UnknownChannel {
        /// The channel id.
        channel_id: u16,
        /// The file.
        path: PathBuf,
    },
    /// No static transform links a node's camera to its IMU.
    #[error("topic {topic} has no transform {parent} <- {child}: {path:?}")]
    MissingExtrinsic {
        /// The static transform topic.
        topic: String,
        /// The IMU frame.
        parent: String,
        /// The camera frame.
        child: String,
        /// The session.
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
    /// A board dictionary name OpenCV does not predefine.
    #[error("unknown ArUco dictionary {name:?}")]
    UnknownDictionary {
        /// The name.
        name: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
