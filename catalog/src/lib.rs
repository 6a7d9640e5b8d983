//! The catalog: Delta Lake tables under one root, their versions and named snapshots, and
//! Polars reads of any of them at any version (DESIGN.md §7).
//!
//! ## Concepts
//!
//! ### Tables
//! ```text
//! ROOT/sessions/   one row per session: identity, metrics, verdict     (sessions_spec)
//! ROOT/frames/     one row per 10 Hz step, partitioned by session_id   (frames_spec)
//! ROOT/labels/     one row per frame and label set, partitioned by set (labels_spec)
//! ROOT/label_sets/ one row per label set: its build, statistics, names (label_sets_spec)
//! ROOT/snapshots/  name → versions of the other tables                 (snapshots_spec)
//! ```
//! Plain Delta tables (deltalake-core, no DataFusion): DuckDB, Spark, Polars and the Python
//! `deltalake` package read them as they are.
//!
//! ### Atomicity
//! Each table write is one Delta commit. An append commits the frames first, then the
//! sessions; readers only see frames whose `(session_id, ingest_id)` has a session row, so a
//! crash between the two commits leaves nothing visible, and every table stays readable at
//! its previous version. A label set commits its rows, then its `label_sets` row, the same
//! way: its rows are visible only with that row (same `label_set` and `build_id`).
//! Concurrent appends are retried by the Delta commit protocol; a writer that checks a name
//! before it appends (a session id, a label set, a snapshot) holds an advisory lock
//! (`ROOT/_locks/*.lock`, released by the system when its process ends) over the check and
//! the commit, so two processes at once write it once.
//!
//! ### Typed reads
//! Rows come back as the records that were written ([`Catalog::session_records`],
//! [`Catalog::frame_records`], [`Catalog::label_set`]), with one null policy: NaN for a null
//! float, `None` for a null optional, an error naming table, column and row for a null where
//! none may be. No other crate names a column; Polars stays the query engine in here.
//!
//! ### Names
//! Snapshot and label-set names follow one rule ([`NAME_RULE`], [`check_name`]): nothing a
//! path could be built from escapes the root, and a name reads back as written.
//!
//! ### Snapshots
//! A snapshot binds a name to the current version of every table; reading [`At::Snapshot`]
//! time-travels each table to its pinned version, so rows added later change nothing.
#![warn(missing_docs)]

mod browse;
mod catalog;
mod error;
mod label_build;
mod names;
mod quality;
mod read;
mod records;
mod repair;
mod report;
mod schema;
mod store;

pub use crate::{
    browse::{SessionFilter, SessionOverview},
    catalog::{
        AppendOutcome, At, Catalog, CommitStats, ROWS_PER_GROUP, Snapshot, TableVersions, Version,
        now_ms,
    },
    error::{Error, Result},
    names::{NAME_MAX_LEN, NAME_RULE, check_name, partition_value},
    quality::{Check, Kind, METRICS, Metric, MetricSpec, NODES, Quality, Scope, quality_columns},
    records::{
        FrameImages, FrameRecord, LabelRecord, LabelSet, LabelSetHeader, LabelSetInfo,
        SessionBatch, SessionRecord, StoredPose,
    },
    repair::{OrphanFile, OrphanLabelFile, Recovered, StrayFile},
    report::{Threshold, report},
    schema::{
        ColumnType, TableSpec, Value, frames_spec, label_sets_spec, labels_spec, sessions_spec,
        snapshots_spec,
    },
    store::{REMOTE_LOCK_LEASE_S, is_remote},
};
pub use polars::prelude::{Column, DataFrame, PolarsError};
