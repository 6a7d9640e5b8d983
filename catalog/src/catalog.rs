//! The catalog root: opening and creating its Delta tables, appending sessions, snapshots,
//! reading any table at any version (time travel) into Polars.

use std::borrow::Borrow;
use std::path::{Path, PathBuf};

use deltalake_core::kernel::Action;
use deltalake_core::kernel::transaction::{CommitBuilder, CommitProperties};
use deltalake_core::parquet::basic::Compression;
use deltalake_core::parquet::file::properties::WriterProperties;
use deltalake_core::protocol::{DeltaOperation, SaveMode};
use deltalake_core::writer::{DeltaWriter, RecordBatchWriter};
use deltalake_core::{DeltaTable, DeltaTableError};
use polars::prelude::*;
use tokio::runtime::Runtime;

use crate::names::{check_name, partition_value};
use crate::records::SessionBatch;
use crate::schema::{
    ColumnType, TableSpec, Value, frames_spec, label_sets_spec, labels_spec, sessions_spec,
    snapshots_spec,
};
use crate::store::{Held, Location, REMOTE_LOCK_LOST_PUTS_MAX, WriterLock, lock_body};
use crate::{Error, Result};

/// A table's version.
pub type Version = u64;

/// The versions of the catalog's tables at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TableVersions {
    /// `sessions`.
    pub sessions: Version,
    /// `frames`.
    pub frames: Version,
    /// `labels`, once it exists.
    pub labels: Option<Version>,
    /// `label_sets`, once it exists (`None` in snapshots taken before).
    #[serde(default)]
    pub label_sets: Option<Version>,
}

/// A snapshot: a name bound to table versions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Snapshot {
    /// The name.
    pub name: String,
    /// When it was made, ms since the epoch.
    pub created_at_ms: i64,
    /// The versions it pins.
    pub versions: TableVersions,
}

/// Which state of the catalog to read.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum At {
    /// The newest versions.
    #[default]
    Latest,
    /// The versions a snapshot pins.
    Snapshot(String),
}

/// Rows per Parquet row group (and per record batch built) when a table is written: 64, so
/// a `frames` group with its two JPEG columns is about a megabyte at training resolution and
/// a write never holds more than one group's rows beyond what it was given.
pub const ROWS_PER_GROUP: usize = 64;

/// The most bytes a Parquet row group holds before it is closed, whatever its row count:
/// 16 MiB, so full-resolution images (hundreds of kilobytes a frame) still give bounded
/// groups.
pub const ROW_GROUP_BYTES: usize = 16 << 20;

/// One Delta commit: the version it made and how many times its put was retried because
/// another writer had taken that version first (a commit that starts behind reads the newer
/// versions and checks them for conflicts first; only a lost race counts).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Commit {
    pub version: Version,
    pub retries: u64,
}

/// What the commits of a writer cost, summed over its appends.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct CommitStats {
    /// Delta commits made.
    pub commits: u64,
    /// Commit puts retried because another writer had committed that version first, as
    /// delta-rs counts them (it retries against the new log); the catalog's writer locks
    /// serialize its own writers, so this counts races with other tools' writers.
    pub retries: u64,
    /// Time spent waiting for the catalog's writer lock, s.
    pub lock_wait_s: f64,
}

impl CommitStats {
    /// Counts one commit.
    fn record(&mut self, commit: &Commit) {
        self.commits += 1;
        self.retries += commit.retries;
    }

    /// Adds another writer's or append's counts.
    pub fn add(&mut self, other: &CommitStats) {
        self.commits += other.commits;
        self.retries += other.retries;
        self.lock_wait_s += other.lock_wait_s;
    }
}

/// What one append did.
#[derive(Debug, Clone, PartialEq)]
pub struct AppendOutcome {
    /// Sessions written.
    pub added: Vec<String>,
    /// Sessions already in the catalog, skipped.
    pub skipped: Vec<String>,
    /// Versions after the write.
    pub versions: TableVersions,
    /// The commits it made and the lock wait before them.
    pub stats: CommitStats,
}

/// A catalog root holding the `sessions`, `frames` and `snapshots` Delta tables: a local
/// folder or an object-store prefix (`s3://bucket/prefix`).
pub struct Catalog {
    /// The root as shown (a local folder made absolute, or the URL).
    root: PathBuf,
    pub(crate) location: Location,
    pub(crate) rt: Runtime,
}

/// The Polars type a column of `ty` reads as.
fn polars_type(ty: ColumnType) -> polars::prelude::DataType {
    use polars::prelude::DataType as P;
    match ty {
        ColumnType::Str => P::String,
        ColumnType::I64 => P::Int64,
        ColumnType::I32 => P::Int32,
        ColumnType::F64 => P::Float64,
        ColumnType::Bool => P::Boolean,
        ColumnType::Bin => P::Binary,
        ColumnType::StrList => P::List(Box::new(P::String)),
        ColumnType::F64List => P::List(Box::new(P::Float64)),
    }
}

pub(crate) fn delta<'a>(
    table: &'static str,
    root: &'a Path,
) -> impl Fn(DeltaTableError) -> Error + 'a {
    move |source| {
        if disk_full(&source) {
            return Error::DiskFull {
                path: root.join(table),
            };
        }
        Error::Delta {
            table,
            source: Box::new(source),
            path: root.join(table),
        }
    }
}

/// Whether a Delta error comes from a full file system: an `io::Error` of kind `StorageFull`
/// (`ENOSPC`) anywhere in its source chain, or its words where a layer kept only the text.
fn disk_full(e: &DeltaTableError) -> bool {
    let mut next: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(err) = next {
        if let Some(io) = err.downcast_ref::<std::io::Error>()
            && io.kind() == std::io::ErrorKind::StorageFull
        {
            return true;
        }
        if err.to_string().contains("No space left on device") {
            return true;
        }
        next = err.source();
    }
    false
}

/// The value of partition column `part` in a data file's path (`…/part=value/…`), decoded.
pub(crate) fn partition_of(path: &Path, part: &str) -> Option<String> {
    let prefix = format!("{part}=");
    path.components()
        .filter_map(|c| c.as_os_str().to_str())
        .find_map(|c| c.strip_prefix(&prefix).map(partition_value))
}

impl Catalog {
    /// Opens an existing catalog; an error naming `root` when there is none (a mistyped
    /// path should not silently become an empty catalog).
    pub fn open_existing(root: &Path) -> Result<Self> {
        let catalog = Self::at(root, false).map_err(|e| match e {
            Error::Io { .. } if !crate::store::is_remote(root) => Error::NoCatalog {
                path: root.to_path_buf(),
            },
            e => e,
        })?;
        if !catalog.exists(&sessions_spec())? {
            return Err(Error::NoCatalog {
                path: root.to_path_buf(),
            });
        }
        catalog.create_tables()
    }

    /// Opens the catalog at `root`, creating it and its tables when missing.
    pub fn open(root: &Path) -> Result<Self> {
        Self::at(root, true)?.create_tables()
    }

    /// The catalog at `root` (a folder, created when `create`; or an `s3://` URL), tables
    /// not checked.
    fn at(root: &Path, create: bool) -> Result<Self> {
        let (location, shown) = Location::parse(root, create)?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|source| Error::Io {
                source,
                path: shown.clone(),
            })?;
        Ok(Self {
            root: shown,
            location,
            rt,
        })
    }

    /// Creates the tables that are missing.
    fn create_tables(self) -> Result<Self> {
        let catalog = self;
        let specs = [
            sessions_spec(),
            frames_spec(),
            snapshots_spec(),
            labels_spec(),
            label_sets_spec(),
        ];
        let mut all = true;
        for spec in &specs {
            all &= catalog.exists(spec)?;
        }
        if all {
            return Ok(catalog);
        }
        // Creation is serialised: two processes creating one table at once would both
        // commit a create, delta-rs retrying the second as version 1 (a table with two
        // metadata commits, whose versions no longer match a lone creator's).
        {
            let _lock = catalog.writer_lock("create")?;
            for spec in &specs {
                catalog.ensure(spec)?;
            }
        }
        Ok(catalog)
    }

    /// Whether the table of `spec` has a Delta log (its first commit).
    fn exists(&self, spec: &TableSpec) -> Result<bool> {
        self.rt
            .block_on(self.location.exists(&first_commit(spec.name)))
    }

    /// The root: a local folder (absolute), or the object-store URL.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Whether the catalog is on object storage.
    pub fn is_remote(&self) -> bool {
        matches!(self.location, Location::S3 { .. })
    }

    /// The local folder for what is derived from this catalog and kept beside it (decoded
    /// images, keyed by table version): `ROOT/_cache` for a local catalog; for one on object
    /// storage, `$MUMI_CACHE_DIR` (default `$XDG_CACHE_HOME/mumi`, else `~/.cache/mumi`)
    /// `/catalogs/BUCKET/PREFIX/_cache`.
    pub fn local_cache_dir(&self) -> PathBuf {
        match &self.location {
            Location::Local(root) => root.join("_cache"),
            Location::S3 { url, .. } => {
                let base = std::env::var_os("MUMI_CACHE_DIR")
                    .map(PathBuf::from)
                    .or_else(|| {
                        std::env::var_os("XDG_CACHE_HOME").map(|d| PathBuf::from(d).join("mumi"))
                    })
                    .or_else(|| {
                        std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/mumi"))
                    })
                    .unwrap_or_else(|| std::env::temp_dir().join("mumi"));
                let mut dir = base
                    .join("catalogs")
                    .join(url.host_str().unwrap_or("bucket"));
                for part in url
                    .path()
                    .split('/')
                    .filter(|p| !p.is_empty() && *p != "..")
                {
                    dir.push(part);
                }
                dir.join("_cache")
            }
        }
    }

    fn url(&self, table: &str) -> Result<url::Url> {
        self.location.table_url(table)
    }

    /// Creates the table of `spec` when it has no log; the caller holds the `create` lock.
    fn ensure(&self, spec: &TableSpec) -> Result<()> {
        let path = self.root.join(spec.name);
        if self.exists(spec)? {
            return Ok(());
        }
        if let Location::Local(_) = self.location {
            std::fs::create_dir_all(&path).map_err(|source| Error::Io {
                source,
                path: path.clone(),
            })?;
        }
        let url = self.url(spec.name)?;
        let err = delta(spec.name, &self.root);
        self.rt.block_on(async {
            let table = DeltaTable::try_from_url(url).await.map_err(&err)?;
            let result = table
                .create()
                .with_table_name(spec.name)
                .with_columns(spec.delta_fields())
                .with_partition_columns(spec.partition_by.iter().map(|s| s.to_string()))
                .await;
            match result {
                Ok(_) => Ok(()),
                // Another process created it first.
                Err(_) if self.location.exists(&first_commit(spec.name)).await? => Ok(()),
                Err(e) => Err(err(e)),
            }
        })
    }

    /// The table of `spec` as the next write should see it: with the nullable columns `spec`
    /// has and the table does not (a catalog written before they existed) added in a commit
    /// of their own; older rows read them as null (reads never write: a catalog on read-only
    /// storage stays readable). A missing column that may not be null cannot be added: an
    /// error naming it.
    async fn table_for_write(&self, spec: &TableSpec) -> Result<DeltaTable> {
        let err = delta(spec.name, &self.root);
        let table = self.load(spec.name, None).await?;
        let schema = table.snapshot().map_err(&err)?.schema();
        let missing: Vec<_> = spec
            .delta_fields()
            .into_iter()
            .filter(|f| !schema.contains(f.name()))
            .collect();
        if missing.is_empty() {
            return Ok(table);
        }
        if let Some(f) = missing.iter().find(|f| !f.is_nullable()) {
            return Err(Error::Schema {
                table: spec.name,
                column: spec
                    .names()
                    .into_iter()
                    .find(|n| *n == f.name())
                    .unwrap_or("?"),
                reason: "missing from an existing table and not nullable".into(),
            });
        }
        match table.add_columns().with_fields(missing).await {
            Ok(table) => Ok(table),
            // Another process added them first.
            Err(e) => {
                let table = self.load(spec.name, None).await?;
                let schema = table.snapshot().map_err(&err)?.schema();
                if spec.names().iter().all(|n| schema.contains(n)) {
                    Ok(table)
                } else {
                    Err(err(e))
                }
            }
        }
    }

    /// Whether `column` of `table` may not be null in the table as stored (`false` for a
    /// column the table does not have yet).
    pub(crate) async fn column_required(&self, table: &'static str, column: &str) -> Result<bool> {
        let t = self.load(table, None).await?;
        let schema = t.snapshot().map_err(delta(table, &self.root))?.schema();
        Ok(schema.field(column).is_some_and(|f| !f.is_nullable()))
    }

    pub(crate) async fn load(
        &self,
        spec_name: &'static str,
        version: Option<Version>,
    ) -> Result<DeltaTable> {
        let url = self.url(spec_name)?;
        let err = delta(spec_name, &self.root);
        match version {
            None => deltalake_core::open_table(url).await.map_err(err),
            Some(v) => deltalake_core::open_table_with_version(url, v)
                .await
                .map_err(err),
        }
    }

    /// The newest versions of every table. Each commit point is read before the table it
    /// makes visible (`sessions` before `frames`, `label_sets` before `labels`), so the
    /// versions never pin a session or label set without its rows.
    pub fn versions(&self) -> Result<TableVersions> {
        self.rt.block_on(async {
            let s = self.load("sessions", None).await?.version().unwrap_or(0);
            let f = self.load("frames", None).await?.version().unwrap_or(0);
            let ls = self.load("label_sets", None).await?.version().unwrap_or(0);
            let l = self.load("labels", None).await?.version().unwrap_or(0);
            Ok(TableVersions {
                sessions: s,
                frames: f,
                labels: Some(l),
                label_sets: Some(ls),
            })
        })
    }

    pub(crate) async fn append_rows(
        &self,
        spec: &TableSpec,
        rows: &[Vec<Value>],
        what: &str,
    ) -> Result<Version> {
        let groups = rows.chunks(ROWS_PER_GROUP).map(Ok);
        Ok(self.append_groups(spec, groups, what).await?.version)
    }

    /// Appends `groups` of rows to `spec`'s table in one commit. Each group becomes one
    /// record batch, streamed into the open data file (a row group of at most
    /// [`ROWS_PER_GROUP`] rows) and dropped before the next is built, so a write holds one
    /// group's values at a time, however many rows it commits. A group that fails to build
    /// fails the append before anything is committed.
    pub(crate) async fn append_groups<G: Borrow<[Vec<Value>]>>(
        &self,
        spec: &TableSpec,
        groups: impl Iterator<Item = Result<G>>,
        what: &str,
    ) -> Result<Commit> {
        let table = self.table_for_write(spec).await?;
        self.commit_groups(table, spec, groups, what).await
    }

    /// [`append_groups`](Self::append_groups) onto `table` as loaded: a newer version that
    /// another writer committed since is not lost, the commit lands above it.
    async fn commit_groups<G: Borrow<[Vec<Value>]>>(
        &self,
        mut table: DeltaTable,
        spec: &TableSpec,
        groups: impl Iterator<Item = Result<G>>,
        what: &str,
    ) -> Result<Commit> {
        let err = delta(spec.name, &self.root);
        let props = WriterProperties::builder()
            .set_created_by(format!("mumi {}", env!("CARGO_PKG_VERSION")))
            .set_compression(Compression::SNAPPY)
            .set_max_row_group_row_count(Some(ROWS_PER_GROUP))
            .set_max_row_group_bytes(Some(ROW_GROUP_BYTES))
            .build();
        let mut writer = RecordBatchWriter::for_table(&table)
            .map_err(&err)?
            .with_writer_properties(props);
        let mut rows = 0;
        for group in groups {
            let group = group?;
            let group = group.borrow();
            rows += group.len();
            let batch = spec.batch(group, writer.arrow_schema())?;
            writer.write(batch).await.map_err(&err)?;
        }
        let adds: Vec<Action> = writer
            .flush()
            .await
            .map_err(&err)?
            .into_iter()
            .map(Action::Add)
            .collect();
        let snapshot = table.snapshot().map_err(&err)?;
        let partition_by = (!spec.partition_by.is_empty())
            .then(|| spec.partition_by.iter().map(|s| s.to_string()).collect());
        // A conflicting commit (another writer took the version) is retried inside, with the
        // count in the finalized commit's metrics; blind appends never conflict logically.
        let finalized = CommitBuilder::from(
            CommitProperties::default()
                .with_metadata([("mumi".to_string(), serde_json::json!(what))]),
        )
        .with_actions(adds)
        .build(
            Some(snapshot),
            table.log_store(),
            DeltaOperation::Write {
                mode: SaveMode::Append,
                partition_by,
                predicate: None,
            },
        )
        .await
        .map_err(&err)?;
        table.state = Some(finalized.snapshot());
        let commit = Commit {
            version: finalized.version(),
            retries: finalized.metrics.num_retries,
        };
        tracing::info!(
            table = spec.name,
            version = commit.version,
            retries = commit.retries,
            rows,
            what,
            "committed"
        );
        Ok(commit)
    }

    /// Holds the catalog's writer lock for `what` (`sessions`, `labels`, `snapshots`) until
    /// the returned file is dropped: an exclusive advisory lock on `ROOT/_locks/WHAT.lock`,
    /// which the system releases when the process ends however it ends. Writers that check
    /// before they append (is this session, label set or snapshot name new?) hold it across
    /// the check and the commit, so two processes cannot both find a name free and both
    /// write it.
    ///
    /// On object storage the lock is the object `ROOT/_locks/WHAT.lock`, created by a
    /// conditional put (one creator wins) and deleted when the guard drops; a holder that died
    /// leaves it until its lease ([`REMOTE_LOCK_LEASE_S`](crate::REMOTE_LOCK_LEASE_S)) runs
    /// out, when one waiter takes it over by a conditional overwrite.
    pub(crate) fn writer_lock(&self, what: &str) -> Result<WriterLock<'_>> {
        if let Location::S3 { .. } = self.location {
            return self.remote_lock(what);
        }
        let dir = self.root.join("_locks");
        let path = dir.join(format!("{what}.lock"));
        let io = |source| Error::Io {
            source,
            path: path.clone(),
        };
        std::fs::create_dir_all(&dir).map_err(io)?;
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(io)?;
        file.lock().map_err(io)?;
        Ok(WriterLock::Local(file))
    }

    /// [`writer_lock`](Self::writer_lock) on object storage.
    fn remote_lock(&self, what: &str) -> Result<WriterLock<'_>> {
        let rel = format!("_locks/{what}.lock");
        let mut wait_ms = 20u64;
        let mut lost = 0u32;
        self.rt.block_on(async {
            loop {
                let body = lock_body(what);
                let put = self.location.create(&rel, body.clone()).await;
                if self.settle_lock_put(&rel, put, &body, &mut lost).await? {
                    return Ok(());
                }
                let held: Option<Held> = self.location.held(&rel).await?;
                if let Some(h) = held
                    && h.expired()
                {
                    let body = lock_body(what);
                    let put = self.location.replace(&rel, &h, body.clone()).await;
                    if self.settle_lock_put(&rel, put, &body, &mut lost).await? {
                        tracing::warn!(lock = %rel, "took over a writer lock past its lease");
                        return Ok(());
                    }
                }
                // Jittered back-off, up to a second.
                let jitter = u64::from(std::process::id()) % 17 + (now_ms() as u64 % 13);
                tokio::time::sleep(std::time::Duration::from_millis(wait_ms + jitter)).await;
                wait_ms = (wait_ms * 2).min(1000);
            }
        })?;
        Ok(WriterLock::Remote { catalog: self, rel })
    }

    /// A lock put's answer (`true`: this attempt holds the lock), or, when the answer was
    /// lost, whether the object now holds this attempt's `body` (the put landed) or not
    /// (another holds the lock, or it is still free: the caller tries again). More than
    /// [`REMOTE_LOCK_LOST_PUTS_MAX`] lost answers end it with the last one's error.
    async fn settle_lock_put(
        &self,
        rel: &str,
        put: Result<bool>,
        body: &[u8],
        lost: &mut u32,
    ) -> Result<bool> {
        let e = match put {
            Ok(won) => return Ok(won),
            Err(e) => e,
        };
        if self.location.holds(rel, body).await? {
            return Ok(true);
        }
        *lost += 1;
        if *lost > REMOTE_LOCK_LOST_PUTS_MAX {
            return Err(e);
        }
        tracing::warn!(lock = %rel, error = %e, "a writer-lock put lost its answer and did not land; trying again");
        Ok(false)
    }

    /// Appends sessions with their frames. Sessions whose id is already in the catalog are
    /// skipped (checked under the sessions writer lock, so two ingests of one session at once
    /// write it once). Frames commit first, then sessions: a session appears only with its frames,
    /// and frames of a session whose row never committed (a crash between) are ignored by
    /// readers, which join on `(session_id, ingest_id)`.
    pub fn append(&self, batches: &[SessionBatch]) -> Result<AppendOutcome> {
        let waited = std::time::Instant::now();
        let _lock = self.writer_lock("sessions")?;
        let mut stats = CommitStats {
            lock_wait_s: waited.elapsed().as_secs_f64(),
            ..CommitStats::default()
        };
        let known = self.session_ids(&At::Latest)?;
        let mut seen = std::collections::HashSet::new();
        let (fresh, stale): (Vec<&SessionBatch>, Vec<&SessionBatch>) =
            batches.iter().partition(|b| {
                !known.contains(&b.session.session_id) && seen.insert(b.session.session_id.clone())
            });
        let skipped = stale.iter().map(|b| b.session.session_id.clone()).collect();
        if fresh.is_empty() {
            return Ok(AppendOutcome {
                added: vec![],
                skipped,
                versions: self.versions()?,
                stats,
            });
        }
        // Frames go in row groups built one at a time from the sessions' records, each
        // group's images read then (where the batch reads them on demand) and moved in.
        let frame_groups = fresh.iter().flat_map(|b| {
            b.frames
                .chunks(ROWS_PER_GROUP)
                .enumerate()
                .map(move |(g, group)| {
                    let s = &b.session;
                    let start = g * ROWS_PER_GROUP;
                    let Some(source) = &b.images else {
                        return Ok(group
                            .iter()
                            .map(|f| f.values(&s.session_id, &s.ingest_id, s.accepted))
                            .collect::<Vec<_>>());
                    };
                    let images = source.load(start..start + group.len()).map_err(|reason| {
                        Error::Images {
                            session: s.session_id.clone(),
                            reason,
                        }
                    })?;
                    if images.len() != group.len() {
                        return Err(Error::Images {
                            session: s.session_id.clone(),
                            reason: format!(
                                "{} images read for {} frames",
                                images.len(),
                                group.len()
                            ),
                        });
                    }
                    Ok(group
                        .iter()
                        .zip(images)
                        .map(|(f, jpegs)| {
                            f.values_with(&s.session_id, &s.ingest_id, s.accepted, jpegs)
                        })
                        .collect::<Vec<_>>())
                })
        });
        let any_frames = fresh.iter().any(|b| !b.frames.is_empty());
        let session_rows: Vec<Vec<Value>> = fresh
            .iter()
            .map(|b| b.session.values(b.frames.len()))
            .collect();
        let (fv, sv) = self.rt.block_on(async {
            let fv = if any_frames {
                let c = self
                    .append_groups(&frames_spec(), frame_groups, "ingest frames")
                    .await?;
                stats.record(&c);
                c.version
            } else {
                self.load("frames", None).await?.version().unwrap_or(0)
            };
            let groups = std::iter::once(Ok(session_rows));
            let c = self
                .append_groups(&sessions_spec(), groups, "ingest sessions")
                .await?;
            stats.record(&c);
            Ok::<_, Error>((fv, c.version))
        })?;
        Ok(AppendOutcome {
            added: fresh.iter().map(|b| b.session.session_id.clone()).collect(),
            skipped,
            versions: TableVersions {
                sessions: sv,
                frames: fv,
                labels: None,
                label_sets: None,
            },
            stats,
        })
    }

    /// The parquet files of a table at a version, with their partition values.
    pub(crate) async fn files(
        &self,
        table: &'static str,
        version: Option<Version>,
    ) -> Result<(Vec<PathBuf>, Version)> {
        let t = self.load(table, version).await?;
        let v = t.version().unwrap_or(0);
        let uris: Vec<String> = t
            .get_file_uris()
            .map_err(delta(table, &self.root))?
            .collect();
        let paths = uris
            .into_iter()
            .map(|u| match url::Url::parse(&u) {
                Ok(url) if url.scheme() == "file" => url
                    .to_file_path()
                    .unwrap_or_else(|()| PathBuf::from(u.clone())),
                _ => PathBuf::from(u),
            })
            .collect();
        Ok((paths, v))
    }

    /// Resolves what to read into per-table versions (`None`: newest).
    pub fn resolve(&self, at: &At) -> Result<(Option<Version>, Option<Version>)> {
        match at {
            At::Latest => Ok((None, None)),
            At::Snapshot(name) => {
                let s = self.snapshot(name)?;
                Ok((Some(s.versions.sessions), Some(s.versions.frames)))
            }
        }
    }

    /// The `(labels, label_sets)` versions to read (`None`: newest). A snapshot made before
    /// a table existed pins its empty first version.
    pub(crate) fn resolve_labels(&self, at: &At) -> Result<(Option<Version>, Option<Version>)> {
        match at {
            At::Latest => Ok((None, None)),
            At::Snapshot(name) => {
                let s = self.snapshot(name)?;
                Ok((
                    Some(s.versions.labels.unwrap_or(0)),
                    Some(s.versions.label_sets.unwrap_or(0)),
                ))
            }
        }
    }

    /// Reads a table's files into one frame, with Hive partition columns added back.
    pub(crate) fn read_table(
        &self,
        table: &'static str,
        spec: &TableSpec,
        version: Option<Version>,
        columns: Option<&[&str]>,
    ) -> Result<DataFrame> {
        self.read_partition(table, spec, version, columns, None)
    }

    /// [`read_table`](Self::read_table) of the files of one partition, `(column, value)`,
    /// alone (when given): the others are not opened.
    pub(crate) fn read_partition(
        &self,
        table: &'static str,
        spec: &TableSpec,
        version: Option<Version>,
        columns: Option<&[&str]>,
        only: Option<(&str, &str)>,
    ) -> Result<DataFrame> {
        let (mut files, _) = self.rt.block_on(self.files(table, version))?;
        if let Some((part, value)) = only {
            files.retain(|path| partition_of(path, part).as_deref() == Some(value));
        }
        // The stored columns asked for (all of them by default), in the spec's order.
        let wanted: Vec<(&str, ColumnType)> = spec
            .columns
            .iter()
            .filter(|(n, _, _)| !spec.partition_by.contains(n))
            .filter(|(n, _, _)| columns.is_none_or(|c| c.contains(n)))
            .map(|&(n, ty, _)| (n, ty))
            .collect();
        let mut out: Option<DataFrame> = None;
        for path in files {
            let pe = |source| Error::Polars {
                source,
                path: path.clone(),
            };
            let mut reader = match &self.location {
                Location::Local(_) => {
                    let file = std::fs::File::open(&path).map_err(|source| Error::Io {
                        source,
                        path: path.clone(),
                    })?;
                    ParquetReader::new(Box::new(file) as Box<dyn polars::io::mmap::MmapBytesReader>)
                }
                Location::S3 { .. } => {
                    // Only the wanted columns (and the partition columns' absence is fine:
                    // they are in the path).
                    let names: Vec<&str> = wanted.iter().map(|(n, _)| *n).collect();
                    let bytes = self
                        .rt
                        .block_on(self.location.read_columns(&path, Some(&names)))?;
                    ParquetReader::new(Box::new(std::io::Cursor::new(bytes))
                        as Box<dyn polars::io::mmap::MmapBytesReader>)
                }
            };
            let stored = reader.schema().map_err(pe)?;
            // A file written before a column was added lacks it: read what it has, then
            // fill the rest with nulls of the column's type.
            let present: Vec<String> = wanted
                .iter()
                .filter(|(n, _)| stored.contains(n))
                .map(|(n, _)| n.to_string())
                .collect();
            let mut df = reader.with_columns(Some(present)).finish().map_err(pe)?;
            for &(name, ty) in &wanted {
                if !stored.contains(name) {
                    let null = Column::full_null(name.into(), df.height(), &polars_type(ty));
                    df.with_column(null).map_err(pe)?;
                }
            }
            for part in &spec.partition_by {
                if columns.is_some_and(|c| !c.contains(part)) {
                    continue;
                }
                let value = partition_of(&path, part).unwrap_or_default();
                let col = Column::new((*part).into(), vec![value; df.height()]);
                df.with_column(col).map_err(|source| Error::Polars {
                    source,
                    path: path.clone(),
                })?;
            }
            out = Some(match out {
                None => df,
                Some(mut acc) => {
                    acc.vstack_mut_owned(df.select(acc.get_column_names_owned()).map_err(
                        |source| Error::Polars {
                            source,
                            path: path.clone(),
                        },
                    )?)
                    .map_err(|source| Error::Polars {
                        source,
                        path: path.clone(),
                    })?;
                    acc
                }
            });
        }
        match out {
            Some(df) => Ok(df),
            None => {
                // No files yet: an empty frame with the table's columns.
                let names: Vec<&str> = columns.map(|c| c.to_vec()).unwrap_or_else(|| spec.names());
                let cols: Vec<Column> = names
                    .iter()
                    .map(|n| Column::new_empty((*n).into(), &polars::prelude::DataType::Null))
                    .collect();
                DataFrame::new_infer_height(cols).map_err(|source| Error::Polars {
                    source,
                    path: self.root.join(table),
                })
            }
        }
    }

    /// The `sessions` table as of `at`, one row per session id (the first written wins).
    pub fn sessions(&self, at: &At) -> Result<DataFrame> {
        let (sv, _) = self.resolve(at)?;
        let df = self.read_table("sessions", &sessions_spec(), sv, None)?;
        if df.height() == 0 {
            return Ok(df);
        }
        df.unique_stable(
            Some(&["session_id".to_string()]),
            UniqueKeepStrategy::First,
            None,
        )
        .map_err(|source| Error::Polars {
            source,
            path: self.root.join("sessions"),
        })
    }

    /// Session ids as of `at`.
    pub fn session_ids(&self, at: &At) -> Result<std::collections::HashSet<String>> {
        let (sv, _) = self.resolve(at)?;
        let df = self.read_table("sessions", &sessions_spec(), sv, Some(&["session_id"]))?;
        let mut ids = std::collections::HashSet::new();
        if df.height() == 0 {
            return Ok(ids);
        }
        let col = df
            .column("session_id")
            .and_then(|c| c.str().cloned())
            .map_err(|source| Error::Polars {
                source,
                path: self.root.join("sessions"),
            })?;
        ids.extend(col.iter().flatten().map(str::to_owned));
        Ok(ids)
    }

    /// The frames of one session (or all) as of `at`, in frame order, without the JPEG
    /// columns unless `with_images`.
    pub fn frames(
        &self,
        at: &At,
        session_id: Option<&str>,
        with_images: bool,
    ) -> Result<DataFrame> {
        let (sv, fv) = self.resolve(at)?;
        let spec = frames_spec();
        let columns: Vec<&str> = spec
            .names()
            .into_iter()
            .filter(|c| with_images || !c.ends_with("_jpeg"))
            .collect();
        // One session's frames: only its partition's files are opened.
        let only = session_id.map(|id| ("session_id", id));
        let frames = self.read_partition("frames", &spec, fv, Some(&columns), only)?;
        let sessions = self.read_table(
            "sessions",
            &sessions_spec(),
            sv,
            Some(&["session_id", "ingest_id"]),
        )?;
        if frames.height() == 0 || sessions.height() == 0 {
            return Ok(frames.head(Some(0)));
        }
        let pe = |source| Error::Polars {
            source,
            path: self.root.join("frames"),
        };
        // Only the frames written with the session row that committed.
        let mut lf = frames.lazy().join(
            sessions
                .lazy()
                .unique_stable(Some(cols(["session_id"])), UniqueKeepStrategy::First),
            [col("session_id"), col("ingest_id")],
            [col("session_id"), col("ingest_id")],
            JoinArgs::new(JoinType::Inner),
        );
        if let Some(id) = session_id {
            lf = lf.filter(col("session_id").eq(lit(id)));
        }
        lf.sort(["session_id", "frame_index"], Default::default())
            .collect()
            .map_err(pe)
    }

    /// Binds the newest version of every table to `name`; refuses a name that exists.
    pub fn create_snapshot(&self, name: &str) -> Result<Snapshot> {
        check_name("snapshot", name)?;
        let _lock = self.writer_lock("snapshots")?;
        if self.snapshots()?.iter().any(|s| s.name == name) {
            return Err(Error::SnapshotExists { name: name.into() });
        }
        let versions = self.versions()?;
        let created_at_ms = now_ms();
        let row = vec![
            Value::Str(name.into()),
            Value::I64(created_at_ms),
            Value::I64(versions.sessions as i64),
            Value::I64(versions.frames as i64),
            versions
                .labels
                .map_or(Value::Null, |v| Value::I64(v as i64)),
            versions
                .label_sets
                .map_or(Value::Null, |v| Value::I64(v as i64)),
        ];
        self.rt
            .block_on(self.append_rows(&snapshots_spec(), &[row], "snapshot"))?;
        Ok(Snapshot {
            name: name.into(),
            created_at_ms,
            versions,
        })
    }

    /// Every snapshot, oldest first.
    pub fn snapshots(&self) -> Result<Vec<Snapshot>> {
        let df = self.read_table("snapshots", &snapshots_spec(), None, None)?;
        let pe = |source| Error::Polars {
            source,
            path: self.root.join("snapshots"),
        };
        if df.height() == 0 {
            return Ok(Vec::new());
        }
        let names = df
            .column("name")
            .and_then(|c| c.str().cloned())
            .map_err(pe)?;
        let i64col = |n: &str| df.column(n).and_then(|c| c.i64().cloned()).map_err(pe);
        // A column the table gained later reads as nulls of its type (`read_table`).
        let (created, sv, fv, lv, lsv) = (
            i64col("created_at_ms")?,
            i64col("sessions_version")?,
            i64col("frames_version")?,
            i64col("labels_version")?,
            i64col("label_sets_version")?,
        );
        let mut out: Vec<Snapshot> = (0..df.height())
            .map(|i| Snapshot {
                name: names.get(i).unwrap_or_default().to_owned(),
                created_at_ms: created.get(i).unwrap_or(0),
                versions: TableVersions {
                    sessions: sv.get(i).unwrap_or(0).max(0) as Version,
                    frames: fv.get(i).unwrap_or(0).max(0) as Version,
                    labels: lv.get(i).map(|v| v.max(0) as Version),
                    label_sets: lsv.get(i).map(|v| v.max(0) as Version),
                },
            })
            .collect();
        out.sort_by_key(|s| s.created_at_ms);
        // Two creators racing on one name: the first committed wins.
        let mut seen = std::collections::HashSet::new();
        out.retain(|s| seen.insert(s.name.clone()));
        Ok(out)
    }

    /// The snapshot of a name; an error naming it when it does not resolve.
    pub fn snapshot(&self, name: &str) -> Result<Snapshot> {
        self.snapshots()?
            .into_iter()
            .find(|s| s.name == name)
            .ok_or_else(|| Error::NoSnapshot {
                name: name.into(),
                path: self.root.clone(),
            })
    }
}

/// The object of a table's first commit, under the root.
fn first_commit(table: &str) -> String {
    format!("{table}/_delta_log/00000000000000000000.json")
}

/// Milliseconds since the epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::{SessionBatch, SessionRecord};

    /// A full disk, however deep delta-rs wraps it (an `io::Error`, or only its words inside
    /// a Parquet error, as a failed upload leaves it), is one clean error naming the table;
    /// any other Delta error stays a Delta error.
    #[test]
    fn a_full_disk_is_named_as_such() {
        let root = Path::new("/cat");
        let full = DeltaTableError::Io {
            source: std::io::Error::from(std::io::ErrorKind::StorageFull),
        };
        let words = DeltaTableError::Parquet {
            source: deltalake_core::parquet::errors::ParquetError::External(Box::new(
                std::io::Error::other(
                    "Unable to copy data to file: No space left on device (os error 28)",
                ),
            )),
        };
        for e in [full, words] {
            let e = delta("frames", root)(e);
            assert!(
                matches!(&e, Error::DiskFull { path } if path == Path::new("/cat/frames")),
                "{e:?}"
            );
            assert!(e.to_string().contains("no space left"), "{e}");
        }
        let other = delta("frames", root)(DeltaTableError::Generic("boom".into()));
        assert!(matches!(other, Error::Delta { .. }), "{other:?}");
    }

    /// Eight openers of one fresh root at once create each table once: every table is at
    /// version 0 (a raced create would leave a second metadata commit, version 1).
    #[test]
    fn concurrent_openers_create_each_table_once() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("cat");
        let barrier = std::sync::Barrier::new(8);
        std::thread::scope(|s| {
            for _ in 0..8 {
                s.spawn(|| {
                    barrier.wait();
                    Catalog::open(&root).unwrap();
                });
            }
        });
        let v = Catalog::open(&root).unwrap().versions().unwrap();
        assert_eq!(
            (v.sessions, v.frames, v.labels, v.label_sets),
            (0, 0, Some(0), Some(0))
        );
        let snapshots = Catalog::open(&root).unwrap();
        let version = snapshots
            .rt
            .block_on(snapshots.load("snapshots", None))
            .unwrap()
            .version();
        assert_eq!(version, Some(0));
    }

    /// A session of 150 frames lands as one data file of row groups of 64, 64 and 22 rows,
    /// in two commits (frames, then sessions) that no other writer made retry, and reads back
    /// whole and in order.
    #[test]
    fn frames_are_written_in_bounded_row_groups() {
        use deltalake_core::parquet::file::reader::{FileReader, SerializedFileReader};
        let dir = tempfile::tempdir().unwrap();
        let cat = Catalog::open(dir.path()).unwrap();
        let frames: Vec<_> = bare_frames(150)
            .into_iter()
            .map(|f| crate::FrameRecord {
                chest_jpeg: vec![0xff, 0xd8, f.frame_index as u8],
                hand_jpeg: vec![0xff, 0xd8],
                ..f
            })
            .collect();
        let out = cat
            .append(&[SessionBatch {
                session: record("long", Some(100_000_000)),
                frames,
                images: None,
            }])
            .unwrap();
        assert_eq!((out.stats.commits, out.stats.retries), (2, 0));
        let (files, _) = cat.rt.block_on(cat.files("frames", None)).unwrap();
        assert_eq!(files.len(), 1, "{files:?}");
        let reader = SerializedFileReader::new(std::fs::File::open(&files[0]).unwrap()).unwrap();
        let groups: Vec<i64> = reader
            .metadata()
            .row_groups()
            .iter()
            .map(|g| g.num_rows())
            .collect();
        assert_eq!(groups, [64, 64, 22]);
        let df = cat.frames(&At::Latest, Some("long"), true).unwrap();
        let index: Vec<i32> = df
            .column("frame_index")
            .unwrap()
            .i32()
            .unwrap()
            .into_no_null_iter()
            .collect();
        assert_eq!(index, (0..150).collect::<Vec<_>>());
    }

    /// Frame JPEGs a batch reads on demand: asked for once per row group, in order, while
    /// the frames are written.
    #[derive(Debug, Default)]
    struct OnDemand {
        asked: std::sync::Mutex<Vec<std::ops::Range<usize>>>,
        /// Fail from this frame on.
        fail_from: Option<usize>,
    }

    impl crate::FrameImages for OnDemand {
        fn load(
            &self,
            range: std::ops::Range<usize>,
        ) -> std::result::Result<Vec<[Vec<u8>; 2]>, String> {
            self.asked.lock().unwrap().push(range.clone());
            if self.fail_from.is_some_and(|f| range.end > f) {
                return Err("session.mcap: the chunk at byte 8 is gone".into());
            }
            Ok(range
                .map(|i| [vec![0xff, 0xd8, i as u8], vec![0xff]])
                .collect())
        }
    }

    fn bare_frames(n: i32) -> Vec<crate::FrameRecord> {
        (0..n)
            .map(|i| crate::FrameRecord {
                frame_index: i,
                t_ns: i64::from(i) * 100_000_000,
                chest: [0.0, 0.0, 1.3, 1.0, 0.0, 0.0, 0.0],
                hand: [0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0],
                rel: [0.1, 0.2, 0.4, 1.0, 0.0, 0.0, 0.0],
                base: [0.0, 0.0, 0.0],
                gripper: 0.5,
                chest_jpeg: Vec::new(),
                hand_jpeg: Vec::new(),
                chest_image_dt_ms: 1.0,
                hand_image_dt_ms: 1.0,
            })
            .collect()
    }

    /// A batch whose images stay where they were recorded is written with them, read a row
    /// group at a time (64, 64, 22 frames); one whose images cannot be read commits nothing
    /// and says which session.
    #[test]
    fn images_read_on_demand_are_read_a_row_group_at_a_time() {
        let dir = tempfile::tempdir().unwrap();
        let cat = Catalog::open(dir.path()).unwrap();
        let source = std::sync::Arc::new(OnDemand::default());
        cat.append(&[SessionBatch {
            session: record("long", Some(100_000_000)),
            frames: bare_frames(150),
            images: Some(source.clone()),
        }])
        .unwrap();
        assert_eq!(*source.asked.lock().unwrap(), [0..64, 64..128, 128..150]);
        let df = cat.frames(&At::Latest, Some("long"), true).unwrap();
        let chest: Vec<Vec<u8>> = df
            .column("chest_jpeg")
            .unwrap()
            .binary()
            .unwrap()
            .iter()
            .map(|v| v.unwrap().to_vec())
            .collect();
        assert_eq!(chest.len(), 150);
        assert_eq!(chest[100], [0xff, 0xd8, 100]);

        let before = cat.versions().unwrap();
        let broken = std::sync::Arc::new(OnDemand {
            fail_from: Some(70),
            ..OnDemand::default()
        });
        let e = cat
            .append(&[SessionBatch {
                session: record("broken", Some(100_000_000)),
                frames: bare_frames(150),
                images: Some(broken),
            }])
            .unwrap_err();
        assert!(matches!(e, Error::Images { .. }), "{e:?}");
        let text = e.to_string();
        assert!(
            text.contains("broken") && text.contains("session.mcap"),
            "{text}"
        );
        assert_eq!(cat.versions().unwrap(), before);
        assert!(!cat.session_ids(&At::Latest).unwrap().contains("broken"));
    }

    /// A writer whose table is one version behind (another writer committed after it
    /// loaded) lands its rows above the other's, losing neither: delta-rs reads the newer
    /// commit and checks it for conflicts before its put, so that is not a retry (a retry is
    /// a put that lost a race for the same version).
    #[test]
    fn a_commit_behind_another_writer_lands_above_it() {
        let dir = tempfile::tempdir().unwrap();
        let cat = Catalog::open(dir.path()).unwrap();
        let spec = sessions_spec();
        let stale = cat.rt.block_on(cat.table_for_write(&spec)).unwrap();
        let other = cat
            .rt
            .block_on(cat.append_rows(&spec, &[record("first", None).values(0)], "test"))
            .unwrap();
        let rows = vec![vec![record("second", None).values(0)]];
        let commit = cat
            .rt
            .block_on(cat.commit_groups(stale, &spec, rows.into_iter().map(Ok), "test"))
            .unwrap();
        assert_eq!((other, commit.version, commit.retries), (1, 2, 0));
        let mut ids: Vec<_> = cat.session_ids(&At::Latest).unwrap().into_iter().collect();
        ids.sort();
        assert_eq!(ids, ["first", "second"]);
    }

    fn record(id: &str, period: Option<i64>) -> SessionRecord {
        SessionRecord {
            session_id: id.into(),
            source: format!("/data/{id}.mcap"),
            task: "turn_off_the_light".into(),
            operator: "op".into(),
            accepted: true,
            reject_reasons: vec![],
            quality: {
                let mut q = crate::Quality::default();
                q.set(crate::Metric::Duration, 1.0);
                q
            },
            gripper_calibration_m: [0.1, 0.03],
            ingest_version: "test".into(),
            ingest_id: "run".into(),
            ingested_at_ms: 1,
            task_segment_ns: None,
            scene: None,
            grid_period_ns: period,
            quality_limits: None,
            focal_length_px: None,
        }
    }

    /// A catalog written before the sessions had their scene, grid period and stamp counts,
    /// with its columns in another order: it stays readable as it is (the new columns read as
    /// None or NaN), and the next write adds the columns, keeping the old rows and landing the
    /// new one with its values in the right columns.
    #[test]
    fn an_older_table_gains_new_nullable_columns_at_its_next_write() {
        let dir = tempfile::tempdir().unwrap();
        // The layout before the quality table: no scene, grid period or stamp counts, and
        // `duration_s` after the identity columns.
        let spec = sessions_spec();
        let mut old = spec.clone();
        // Nor the grid period, the quality limits and the cameras' focal lengths.
        old.columns.truncate(old.columns.len() - 4);
        old.columns.retain(|c| !c.0.starts_with("stamps_backwards"));
        let d = old
            .columns
            .iter()
            .position(|c| c.0 == "duration_s")
            .unwrap();
        let duration = old.columns.remove(d);
        old.columns.insert(4, duration);
        {
            let cat = bare_catalog(dir.path());
            for spec in [old.clone(), frames_spec(), snapshots_spec(), labels_spec()] {
                cat.ensure(&spec).unwrap();
            }
            let new_row = record("old", None).values(0);
            let row: Vec<_> = old
                .names()
                .iter()
                .map(|n| new_row[spec.names().iter().position(|m| m == n).unwrap()].clone())
                .collect();
            cat.rt
                .block_on(cat.append_rows(&old, &[row], "test"))
                .unwrap();
        }
        let cat = Catalog::open(dir.path()).unwrap();
        let before = cat.session_records(&At::Latest).unwrap();
        assert_eq!(before.len(), 1);
        assert_eq!((before[0].grid_period_ns, &before[0].scene), (None, &None));
        let v = cat.versions().unwrap().sessions;

        let mut new = record("new", Some(100_000_000));
        new.focal_length_px = Some([190.0, 92.4]);
        cat.append(&[SessionBatch {
            session: new,
            frames: vec![],
            images: None,
        }])
        .unwrap();
        let mut after = cat.session_records(&At::Latest).unwrap();
        after.sort_by(|a, b| a.session_id.cmp(&b.session_id));
        let periods: Vec<_> = after
            .iter()
            .map(|r| (r.session_id.as_str(), r.grid_period_ns))
            .collect();
        assert_eq!(periods, [("new", Some(100_000_000)), ("old", None)]);
        let focal: Vec<_> = after.iter().map(|r| r.focal_length_px).collect();
        assert_eq!(focal, [Some([190.0, 92.4]), None]);
        // Columns land by name whatever the table's order; a gained count reads as NaN.
        let durations: Vec<f64> = after.iter().map(|r| r.duration_s()).collect();
        assert_eq!(durations, [1.0, 1.0]);
        assert!(
            after[1]
                .quality
                .node(crate::Metric::StampsBackwards, 0)
                .is_nan()
        );
        assert_eq!(
            after[0].quality.node(crate::Metric::StampsBackwards, 0),
            0.0
        );
        // The add-column commit and the append: two versions; the old one still reads.
        assert_eq!(cat.versions().unwrap().sessions, v + 2);
        let old_rows = cat
            .read_table("sessions", &sessions_spec(), Some(v), None)
            .unwrap()
            .height();
        assert_eq!(old_rows, 1);
    }

    /// A label set named before the name rule (a separator and a space in it) sits in a
    /// percent-encoded partition folder; it lists and reads under its own name. A new one of
    /// such a name, or a snapshot of one, is refused before anything is written.
    #[test]
    fn names_from_before_the_rule_read_back_and_new_ones_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cat = Catalog::open(dir.path()).unwrap();
        let old = "a b/c";
        let row = |i: i32| {
            let l = |x: f64| Value::F64List(vec![x; 11]);
            vec![
                Value::Str(old.into()),
                Value::Str("chest".into()),
                Value::Str("v1".into()),
                Value::I64(1),
                Value::I64(1),
                Value::Str("s".into()),
                Value::I32(i),
                Value::I64(i64::from(i)),
                l(0.0),
                l(0.0),
                l(1.0),
                Value::Bool(true),
                Value::Str("{}".into()),
                Value::Str("test".into()),
            ]
        };
        cat.rt
            .block_on(cat.append_rows(&labels_spec(), &[row(0), row(1)], "test"))
            .unwrap();
        let folders: Vec<String> = std::fs::read_dir(dir.path().join("labels"))
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.starts_with("label_set="))
            .collect();
        assert_eq!(folders.len(), 1);
        assert_ne!(folders[0], format!("label_set={old}"), "stored encoded");
        assert_eq!(cat.label_sets(&At::Latest).unwrap(), [old]);
        assert_eq!(cat.labels(&At::Latest, old).unwrap().height(), 2);
        // The log names the encoded folder encoded again: decoded once, its files are the
        // committed ones, not strays to delete.
        assert_eq!(cat.stray_files().unwrap(), vec![]);

        let e = cat
            .append_label_set(&label_set("x/../y", 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("label set") && e.contains("x/../y"), "{e}");
        let outside = dir.path().join("outside");
        let name = outside.join("y").display().to_string();
        let e = cat.create_snapshot(&name).unwrap_err().to_string();
        assert!(e.contains("snapshot name"), "{e}");
        assert!(cat.create_snapshot("../../z").is_err());
        assert!(cat.snapshots().unwrap().is_empty());
        assert!(!outside.exists());
    }

    /// A catalog at `root` with none of its tables created (a test lays them out itself).
    fn bare_catalog(root: &Path) -> Catalog {
        Catalog::at(root, true).unwrap()
    }

    /// A label set of `n` rows of one session named `name`.
    fn label_set(name: &str, n: i32) -> crate::LabelSet {
        crate::LabelSet {
            header: crate::LabelSetHeader {
                name: name.into(),
                variant: "chest".into(),
                snapshot: "v1".into(),
                snapshot_sessions_version: 1,
                snapshot_frames_version: 1,
                stats_json: format!("{{\"of\":\"{name}\"}}"),
                labeling_version: "test".into(),
                state_names: vec!["base_x_m".into(); 11],
                action_names: vec!["base_dx_m".into(); 11],
            },
            rows: (0..n)
                .map(|i| crate::LabelRecord {
                    session_id: "s".into(),
                    frame_index: i,
                    t_ns: i64::from(i),
                    state: vec![f64::from(i); 11],
                    delta_state: vec![0.0; 11],
                    action: vec![1.0; 11],
                    valid: i + 1 < n,
                })
                .collect(),
        }
    }

    /// A catalog whose `labels` table predates `label_sets` (its `stats` on every row, not
    /// nullable, no `build_id`) keeps its set readable; a set built into it now writes its
    /// header to `label_sets` (and, as that table requires, its stats on its rows too). A
    /// build killed between its two commits shows nothing, and the name stays free. A fresh
    /// catalog's rows carry no stats. Snapshots pin `label_sets`: one taken before a set was
    /// built does not list it.
    #[test]
    fn a_label_set_is_one_label_sets_row_and_older_sets_still_read() {
        use crate::records::LabelRecord;
        let dir = tempfile::tempdir().unwrap();
        let mut old = labels_spec();
        old.columns.retain(|c| c.0 != "build_id");
        for c in &mut old.columns {
            if c.0 == "stats" {
                c.2 = false;
            }
        }
        let legacy = label_set("old", 2);
        {
            let cat = bare_catalog(dir.path());
            for spec in [
                sessions_spec(),
                frames_spec(),
                snapshots_spec(),
                old.clone(),
            ] {
                cat.ensure(&spec).unwrap();
            }
            let rows: Vec<_> = legacy
                .rows
                .iter()
                .map(|r: &LabelRecord| {
                    let mut v = r.values(&legacy.header, "", true);
                    v.pop();
                    v
                })
                .collect();
            cat.rt
                .block_on(cat.append_rows(&old, &rows, "test"))
                .unwrap();
        }
        let cat = Catalog::open(dir.path()).unwrap();
        let before = cat.create_snapshot("before").unwrap();
        assert_eq!(before.versions.label_sets, Some(0));
        let read = cat.label_set(&At::Latest, "old").unwrap();
        let mut want = legacy.clone();
        want.header.state_names.clear();
        want.header.action_names.clear();
        assert_eq!(read, want);

        let new = label_set("new", 3);
        cat.append_label_set(&new).unwrap();
        assert_eq!(cat.label_set(&At::Latest, "new").unwrap(), new);
        let infos = cat.label_set_infos(&At::Latest).unwrap();
        let counts: Vec<_> = infos
            .iter()
            .map(|i| {
                (
                    i.header.name.as_str(),
                    i.sessions,
                    i.frames,
                    i.valid_frames,
                    i.build_id.is_some(),
                    i.created_at_ms.is_some(),
                )
            })
            .collect();
        assert_eq!(
            counts,
            [("new", 1, 3, 2, true, true), ("old", 1, 2, 1, false, false)]
        );
        assert_eq!(
            cat.label_sets(&At::Snapshot("before".into())).unwrap(),
            ["old"]
        );
        assert!(
            cat.label_set(&At::Snapshot("before".into()), "new")
                .is_err()
        );

        // A build killed after its rows committed: invisible, and the name is still free.
        let killed = label_set("half", 4);
        let rows: Vec<_> = killed
            .rows
            .iter()
            .map(|r| r.values(&killed.header, "dead-build", true))
            .collect();
        cat.rt
            .block_on(cat.append_rows(&labels_spec(), &rows, "test"))
            .unwrap();
        assert!(
            !cat.label_sets(&At::Latest)
                .unwrap()
                .contains(&"half".into())
        );
        // Outside readers see its rows until they are removed; fsck finds exactly them
        // (the legacy set's rows, without a `build_id`, are visible as they are).
        let raw = |cat: &Catalog| {
            let df = cat
                .read_table("labels", &labels_spec(), None, Some(&["label_set"]))
                .unwrap();
            let sets = crate::read::Columns::new(&df, "labels")
                .strs("label_set")
                .unwrap();
            sets.iter().filter(|s| *s == "half").count()
        };
        assert_eq!(raw(&cat), 4);
        let orphans = cat.orphan_labels().unwrap();
        let found: Vec<_> = orphans
            .iter()
            .map(|o| (o.label_set.as_str(), o.build_id.as_str(), o.rows))
            .collect();
        assert_eq!(found, [("half", "dead-build", 4)]);
        // The retry removes the dead build's rows before writing its own.
        let retried = label_set("half", 2);
        cat.append_label_set(&retried).unwrap();
        assert_eq!(cat.label_set(&At::Latest, "half").unwrap(), retried);
        assert_eq!(cat.labels(&At::Latest, "half").unwrap().height(), 2);
        assert_eq!(raw(&cat), 2, "an outside reader sees the set once");
        assert!(cat.orphan_labels().unwrap().is_empty());
        assert!(cat.remove_orphan_labels().unwrap().is_none());
        // fsck's repair removes another dead build's rows in one commit; the sets stay whole.
        let rows: Vec<_> = killed
            .rows
            .iter()
            .map(|r| r.values(&killed.header, "dead-again", true))
            .collect();
        cat.rt
            .block_on(cat.append_rows(&labels_spec(), &rows, "test"))
            .unwrap();
        let before = cat.versions().unwrap().labels.unwrap();
        let (v, removed) = cat.remove_orphan_labels().unwrap().unwrap();
        assert_eq!((v, removed.len()), (before + 1, 1));
        assert_eq!(raw(&cat), 2);
        assert_eq!(cat.label_set(&At::Latest, "old").unwrap(), want);
        assert!(cat.stray_files().unwrap().is_empty());

        // A fresh catalog stores the statistics once, in `label_sets`.
        let fresh_dir = tempfile::tempdir().unwrap();
        let fresh = Catalog::open(fresh_dir.path()).unwrap();
        fresh.append_label_set(&new).unwrap();
        let rows = fresh.labels(&At::Latest, "new").unwrap();
        assert_eq!(rows.column("stats").unwrap().null_count(), 3);
        assert_eq!(fresh.label_set(&At::Latest, "new").unwrap(), new);
    }

    /// What the lossy store does with the next conditional put.
    #[derive(Clone, Copy, Debug)]
    enum Fate {
        /// The put lands, but its answer is lost (a timeout after the server wrote it).
        LandsAnswerLost,
        /// The put never reaches the server (a dropped connection).
        Lost,
    }

    /// An in-memory bucket whose next puts meet the scripted fates, then behave.
    #[derive(Debug)]
    struct Lossy {
        inner: object_store::memory::InMemory,
        fates: std::sync::Mutex<std::collections::VecDeque<Fate>>,
    }

    impl std::fmt::Display for Lossy {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "Lossy({})", self.inner)
        }
    }

    fn lost_answer() -> object_store::Error {
        object_store::Error::Generic {
            store: "Lossy",
            source: "error sending request (timed out)".into(),
        }
    }

    #[async_trait::async_trait]
    impl object_store::ObjectStore for Lossy {
        async fn put_opts(
            &self,
            location: &object_store::path::Path,
            payload: object_store::PutPayload,
            opts: object_store::PutOptions,
        ) -> object_store::Result<object_store::PutResult> {
            let fate = self.fates.lock().unwrap().pop_front();
            match fate {
                None => self.inner.put_opts(location, payload, opts).await,
                Some(Fate::LandsAnswerLost) => {
                    self.inner.put_opts(location, payload, opts).await?;
                    Err(lost_answer())
                }
                Some(Fate::Lost) => Err(lost_answer()),
            }
        }
        async fn put_multipart_opts(
            &self,
            location: &object_store::path::Path,
            opts: object_store::PutMultipartOptions,
        ) -> object_store::Result<Box<dyn object_store::MultipartUpload>> {
            self.inner.put_multipart_opts(location, opts).await
        }
        async fn get_opts(
            &self,
            location: &object_store::path::Path,
            options: object_store::GetOptions,
        ) -> object_store::Result<object_store::GetResult> {
            self.inner.get_opts(location, options).await
        }
        fn delete_stream(
            &self,
            locations: futures::stream::BoxStream<
                'static,
                object_store::Result<object_store::path::Path>,
            >,
        ) -> futures::stream::BoxStream<'static, object_store::Result<object_store::path::Path>>
        {
            self.inner.delete_stream(locations)
        }
        fn list(
            &self,
            prefix: Option<&object_store::path::Path>,
        ) -> futures::stream::BoxStream<'static, object_store::Result<object_store::ObjectMeta>>
        {
            self.inner.list(prefix)
        }
        async fn list_with_delimiter(
            &self,
            prefix: Option<&object_store::path::Path>,
        ) -> object_store::Result<object_store::ListResult> {
            self.inner.list_with_delimiter(prefix).await
        }
        async fn copy_opts(
            &self,
            from: &object_store::path::Path,
            to: &object_store::path::Path,
            options: object_store::CopyOptions,
        ) -> object_store::Result<()> {
            self.inner.copy_opts(from, to, options).await
        }
    }

    /// A catalog handle on `s3://b/lab/` over a lossy in-memory bucket (only its lock is used).
    fn lossy_catalog(fates: &[Fate]) -> Catalog {
        let store = Lossy {
            inner: object_store::memory::InMemory::new(),
            fates: std::sync::Mutex::new(fates.iter().copied().collect()),
        };
        Catalog {
            root: PathBuf::from("s3://b/lab"),
            location: Location::S3 {
                url: url::Url::parse("s3://b/lab/").unwrap(),
                store: std::sync::Arc::new(store),
                prefix: object_store::path::Path::from("lab"),
            },
            rt: tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap(),
        }
    }

    /// A conditional lock put is not retried by the object-store client when its answer is
    /// lost, since a repeat would meet its own object: the lock reads it back. A put that
    /// landed is the lock (taken once, released on drop, free again after); one that did not
    /// land is tried again; too many lost answers end with the error, naming the lock object.
    #[test]
    fn a_lock_put_whose_answer_was_lost_is_read_back_not_waited_on_forever() {
        let rel = "_locks/sessions.lock";
        let landed = lossy_catalog(&[Fate::LandsAnswerLost]);
        {
            let _lock = landed.writer_lock("sessions").unwrap();
            assert!(landed.rt.block_on(landed.location.exists(rel)).unwrap());
        }
        assert!(!landed.rt.block_on(landed.location.exists(rel)).unwrap());
        drop(landed.writer_lock("sessions").unwrap());

        let retried = lossy_catalog(&[Fate::Lost, Fate::Lost, Fate::LandsAnswerLost]);
        drop(retried.writer_lock("sessions").unwrap());

        let max = REMOTE_LOCK_LOST_PUTS_MAX as usize;
        let hopeless = lossy_catalog(&vec![Fate::Lost; max + 1]);
        let err = hopeless.writer_lock("sessions").err().expect("gave up");
        let source = std::error::Error::source(&err).map(ToString::to_string);
        let text = format!("{err}: {}", source.unwrap_or_default());
        assert!(text.contains("s3://b/lab/_locks/sessions.lock"), "{text}");
        assert!(text.contains("error sending request"), "{text}");
        // One more lost answer would have been one fewer than it gives up after.
        let almost = lossy_catalog(&vec![Fate::Lost; max]);
        drop(almost.writer_lock("sessions").unwrap());
    }
}
