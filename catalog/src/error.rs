use std::path::PathBuf;

/// What can go wrong with the catalog.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A Delta Lake operation on a table failed.
    #[error("Delta table {table} at {path:?}")]
    Delta {
        /// The table.
        table: &'static str,
        /// The Delta error.
        #[source]
        source: Box<deltalake_core::DeltaTableError>,
        /// The table folder.
        path: PathBuf,
    },
    /// The file system under a table is full. Nothing was committed: the tables read as
    /// before, and the next write (an ingest's recovery, `catalog fsck --repair`) deletes the
    /// partial files.
    #[error(
        "no space left on the device of {path:?}: nothing was committed; free space and run again (the partial files are cleared then)"
    )]
    DiskFull {
        /// The table folder being written.
        path: PathBuf,
    },
    /// Polars failed reading or querying a file.
    #[error("Polars, reading {path:?}")]
    Polars {
        /// The Polars error.
        #[source]
        source: polars::prelude::PolarsError,
        /// The file or table.
        path: PathBuf,
    },
    /// A file or folder could not be used.
    #[error("cannot access {path:?}")]
    Io {
        /// The I/O error.
        #[source]
        source: std::io::Error,
        /// The path.
        path: PathBuf,
    },
    /// A session's frame images could not be read from where its batch said they are
    /// ([`FrameImages`](crate::FrameImages)). Nothing of the append was committed.
    #[error("the images of session {session}: {reason}; nothing was committed")]
    Images {
        /// The session id.
        session: String,
        /// What went wrong, naming the file.
        reason: String,
    },
    /// A value that does not fit its column.
    #[error("table {table} column {column}: {reason}")]
    Schema {
        /// The table.
        table: &'static str,
        /// The column.
        column: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A snapshot name that is taken.
    #[error("snapshot {name:?} exists; snapshots are immutable, choose another name")]
    SnapshotExists {
        /// The name.
        name: String,
    },
    /// A snapshot name that does not resolve.
    #[error("no snapshot {name:?} in the catalog at {path:?} (see `mumi catalog snapshot ls`)")]
    NoSnapshot {
        /// The name.
        name: String,
        /// The catalog root.
        path: PathBuf,
    },
    /// No session id starts with a prefix.
    #[error("no session {prefix:?} in the catalog at {path:?} (see `mumi catalog ls`)")]
    NoSession {
        /// The id or prefix given.
        prefix: String,
        /// The catalog root.
        path: PathBuf,
    },
    /// Several session ids start with a prefix.
    #[error("{prefix:?} matches {} sessions: {}", matches.len(), matches.join(", "))]
    AmbiguousSession {
        /// The prefix given.
        prefix: String,
        /// The ids it matches.
        matches: Vec<String>,
    },
    /// No catalog at a root (for commands that only read).
    #[error("no catalog at {path:?} (create one with `mumi ingest --catalog`)")]
    NoCatalog {
        /// The root given.
        path: PathBuf,
    },
    /// A label set name that is taken.
    #[error("label set {name:?} exists; label sets are immutable, choose another name")]
    LabelSetExists {
        /// The name.
        name: String,
    },
    /// A label set that exists, but was built after the snapshot it was asked of.
    #[error(
        "label set {name:?} was built after snapshot {snapshot:?}, which does not pin it; pin it with a new snapshot (`mumi catalog snapshot create NAME`){}",
        if pinned_by.is_empty() { String::new() } else { format!(" or read it as of {}", pinned_by.join(", ")) }
    )]
    LabelSetAfterSnapshot {
        /// The name.
        name: String,
        /// The snapshot asked of.
        snapshot: String,
        /// The snapshots that pin it.
        pinned_by: Vec<String>,
    },
    /// A label set that does not resolve.
    #[error("no label set {name:?} at {path:?} (see `mumi label` to build one)")]
    NoLabelSet {
        /// The name.
        name: String,
        /// The labels table.
        path: PathBuf,
    },
    /// Drawing the report failed.
    #[error("report: {reason}")]
    Report {
        /// What failed.
        reason: String,
    },
    /// A commit file of a table's Delta log that does not parse.
    #[error("Delta log commit does not parse: {reason}: {path:?}")]
    DeltaLog {
        /// What is wrong.
        reason: String,
        /// The commit file.
        path: PathBuf,
    },
    /// A snapshot or label-set name outside the name rule.
    #[error("{kind} name {name:?}: expected {rule}")]
    BadName {
        /// What it names (`snapshot`, `label set`).
        kind: &'static str,
        /// The name.
        name: String,
        /// The rule it breaks (`NAME_RULE`).
        rule: &'static str,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
