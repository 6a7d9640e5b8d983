//! Where a catalog lives: a local folder, or a prefix of an S3-compatible bucket
//! (`s3://bucket/prefix`), and the few object operations the catalog needs beyond what the
//! Delta log does itself (reading a data file, a conditional create, a delete).
//!
//! On S3 the tables are delta-rs's own (`deltalake-aws`): its commits are conditional puts
//! (`If-None-Match: *`), so two writers never both write one log version. Credentials,
//! region and endpoint come from the standard `AWS_*` variables (`AWS_ACCESS_KEY_ID`,
//! `AWS_SECRET_ACCESS_KEY`, `AWS_REGION`, `AWS_ENDPOINT_URL`, `AWS_ALLOW_HTTP` for a
//! loopback server) or the profile `AWS_PROFILE` names.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Once};
use std::time::Duration;

use object_store::path::Path as ObjectPath;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutOptions, UpdateVersion};

use crate::{Error, Result};

/// Where the catalog's tables are.
#[derive(Clone)]
pub(crate) enum Location {
    /// A local folder (absolute).
    Local(PathBuf),
    /// A prefix of a bucket.
    S3 {
        /// `s3://bucket/prefix/` (a trailing slash).
        url: url::Url,
        /// The bucket's store (from the `AWS_*` environment).
        store: Arc<dyn ObjectStore>,
        /// The prefix inside the bucket (may be empty).
        prefix: ObjectPath,
    },
}

/// Whether `root` names object storage (`s3://`, `s3a://`) rather than a folder.
pub fn is_remote(root: &Path) -> bool {
    root.to_str()
        .is_some_and(|s| s.starts_with("s3://") || s.starts_with("s3a://"))
}

/// Registers delta-rs's S3 handlers once per process.
fn register_s3() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| deltalake_aws::register_handlers(None));
}

/// A stored object's state, for a conditional overwrite.
pub(crate) struct Held {
    /// Its entity tag.
    e_tag: Option<String>,
    /// How long since it was written.
    age: Duration,
}

impl Location {
    /// The location `root` names: `s3://bucket/prefix` (or `s3a://`), `file:///abs/path`, or
    /// a folder path (created when `create`, then made absolute).
    pub(crate) fn parse(root: &Path, create: bool) -> Result<(Self, PathBuf)> {
        let text = root.to_string_lossy();
        if is_remote(root) {
            register_s3();
            let bad = |reason: String| Error::Io {
                source: std::io::Error::other(reason),
                path: root.to_path_buf(),
            };
            let mut url = url::Url::parse(text.trim_end_matches('/'))
                .map_err(|e| bad(format!("not an object-store URL: {e}")))?;
            let bucket = url
                .host_str()
                .filter(|b| !b.is_empty())
                .ok_or_else(|| bad("no bucket in the URL".into()))?
                .to_owned();
            let prefix = ObjectPath::from_url_path(url.path())
                .map_err(|e| bad(format!("the prefix: {e}")))?;
            url.set_path(&format!("{}/", url.path().trim_end_matches('/')));
            let store = object_store::aws::AmazonS3Builder::from_env()
                .with_bucket_name(bucket)
                .build()
                .map_err(|e| bad(format!("S3 configuration (the AWS_* variables): {e}")))?;
            let shown = PathBuf::from(text.trim_end_matches('/'));
            return Ok((
                Location::S3 {
                    url,
                    store: Arc::new(store),
                    prefix,
                },
                shown,
            ));
        }
        let path = match text.strip_prefix("file://") {
            Some(rest) => PathBuf::from(rest),
            None => root.to_path_buf(),
        };
        let io = |source| Error::Io {
            source,
            path: path.clone(),
        };
        if create {
            std::fs::create_dir_all(&path).map_err(io)?;
        }
        let path = std::fs::canonicalize(&path).map_err(io)?;
        Ok((Location::Local(path.clone()), path))
    }

    /// The Delta table `table`'s URL.
    pub(crate) fn table_url(&self, table: &str) -> Result<url::Url> {
        match self {
            Location::Local(root) => {
                let path = root.join(table);
                url::Url::from_directory_path(&path).map_err(|()| Error::Io {
                    source: std::io::Error::other("not an absolute path"),
                    path,
                })
            }
            Location::S3 { url, .. } => url.join(&format!("{table}/")).map_err(|e| Error::Io {
                source: std::io::Error::other(e.to_string()),
                path: PathBuf::from(url.as_str()).join(table),
            }),
        }
    }

    /// The object key of `rel` (a `/`-separated path under the root).
    fn key(prefix: &ObjectPath, rel: &str) -> ObjectPath {
        rel.split('/')
            .filter(|p| !p.is_empty())
            .fold(prefix.clone(), |k, part| k.clone().join(part))
    }

    /// Whether the object or file `rel` (under the root) exists.
    pub(crate) async fn exists(&self, rel: &str) -> Result<bool> {
        match self {
            Location::Local(root) => Ok(root.join(rel).is_file()),
            Location::S3 { store, prefix, url } => {
                match store.head(&Self::key(prefix, rel)).await {
                    Ok(_) => Ok(true),
                    Err(object_store::Error::NotFound { .. }) => Ok(false),
                    Err(e) => Err(object_error(url, rel, e)),
                }
            }
        }
    }

    /// The bytes of a data file as the Delta log names it (a local path, or an `s3://` URI).
    pub(crate) async fn read(&self, file: &Path) -> Result<bytes::Bytes> {
        match self {
            Location::Local(_) => std::fs::read(file)
                .map(bytes::Bytes::from)
                .map_err(|source| Error::Io {
                    source,
                    path: file.to_path_buf(),
                }),
            Location::S3 { store, .. } => {
                let key = file_key(file)?;
                let got = store.get(&key).await.map_err(|e| file_error(file, e))?;
                got.bytes().await.map_err(|e| file_error(file, e))
            }
        }
    }

    /// The columns `names` of a Parquet data file (every column for `None`; names the file
    /// lacks are left out), as a Parquet file of their own. On object storage only their
    /// column chunks travel: the footer is read first, then ranged GETs fetch the projected
    /// chunks, so a read without the image columns never downloads the JPEGs. A local file
    /// is read as it is (the Parquet reader seeks in it).
    pub(crate) async fn read_columns(
        &self,
        file: &Path,
        names: Option<&[&str]>,
    ) -> Result<bytes::Bytes> {
        use deltalake_core::parquet::arrow::ProjectionMask;
        use deltalake_core::parquet::arrow::arrow_writer::ArrowWriter;
        use deltalake_core::parquet::arrow::async_reader::ParquetRecordBatchStreamBuilder;
        use futures::TryStreamExt;
        let Location::S3 { store, .. } = self else {
            return self.read(file).await;
        };
        let key = file_key(file)?;
        let reader = RangedObject {
            store: store.clone(),
            key,
        };
        let builder = ParquetRecordBatchStreamBuilder::new(reader)
            .await
            .map_err(|e| file_error(file, e))?;
        let mask = match names {
            None => ProjectionMask::all(),
            Some(names) => {
                let schema = builder.parquet_schema();
                let roots: Vec<usize> = schema
                    .root_schema()
                    .get_fields()
                    .iter()
                    .enumerate()
                    .filter(|(_, f)| names.contains(&f.name()))
                    .map(|(i, _)| i)
                    .collect();
                ProjectionMask::roots(schema, roots)
            }
        };
        let stream = builder
            .with_projection(mask)
            .build()
            .map_err(|e| file_error(file, e))?;
        let schema = stream.schema().clone();
        let batches: Vec<_> = stream
            .try_collect()
            .await
            .map_err(|e| file_error(file, e))?;
        let mut out = Vec::new();
        let mut writer =
            ArrowWriter::try_new(&mut out, schema, None).map_err(|e| file_error(file, e))?;
        for b in &batches {
            writer.write(b).map_err(|e| file_error(file, e))?;
        }
        writer.close().map_err(|e| file_error(file, e))?;
        Ok(out.into())
    }

    /// Every file below `rel_dir` (recursively), as paths relative to it with their sizes,
    /// bytes.
    pub(crate) async fn list(&self, rel_dir: &str) -> Result<Vec<(PathBuf, u64)>> {
        match self {
            Location::Local(root) => {
                let mut out = Vec::new();
                walk(&root.join(rel_dir), Path::new(""), &mut out)?;
                Ok(out)
            }
            Location::S3 { store, prefix, url } => {
                use futures::TryStreamExt;
                let dir = Self::key(prefix, rel_dir);
                let metas: Vec<object_store::ObjectMeta> = store
                    .list(Some(&dir))
                    .try_collect()
                    .await
                    .map_err(|e| object_error(url, rel_dir, e))?;
                Ok(metas
                    .into_iter()
                    .filter_map(|m| {
                        let rel: Vec<_> = m.location.prefix_match(&dir)?.collect();
                        let rel: PathBuf = rel.iter().map(|p| p.as_ref()).collect();
                        Some((rel, m.size))
                    })
                    .collect())
            }
        }
    }

    /// The bytes of `rel` (a `/`-separated path under the root).
    pub(crate) async fn read_rel(&self, rel: &str) -> Result<bytes::Bytes> {
        match self {
            Location::Local(root) => self.read(&root.join(rel)).await,
            Location::S3 { store, prefix, url } => {
                let got = store
                    .get(&Self::key(prefix, rel))
                    .await
                    .map_err(|e| object_error(url, rel, e))?;
                got.bytes().await.map_err(|e| object_error(url, rel, e))
            }
        }
    }

    /// Deletes a data file as [`read`](Self::read) names it.
    pub(crate) async fn remove(&self, file: &Path) -> Result<()> {
        match self {
            Location::Local(_) => std::fs::remove_file(file).map_err(|source| Error::Io {
                source,
                path: file.to_path_buf(),
            }),
            Location::S3 { store, .. } => store
                .delete(&file_key(file)?)
                .await
                .map_err(|e| file_error(file, e)),
        }
    }

    /// Creates the object `rel` holding `body` unless it exists (one atomic conditional
    /// put); `false` when it existed. S3 only.
    pub(crate) async fn create(&self, rel: &str, body: Vec<u8>) -> Result<bool> {
        let Location::S3 { store, prefix, url } = self else {
            return Ok(false);
        };
        let opts = PutOptions {
            mode: PutMode::Create,
            ..Default::default()
        };
        match store
            .put_opts(&Self::key(prefix, rel), body.into(), opts)
            .await
        {
            Ok(_) => Ok(true),
            Err(object_store::Error::AlreadyExists { .. }) => Ok(false),
            Err(e) => Err(object_error(url, rel, e)),
        }
    }

    /// The object `rel`'s entity tag and age; `None` when it does not exist. S3 only.
    pub(crate) async fn held(&self, rel: &str) -> Result<Option<Held>> {
        let Location::S3 { store, prefix, url } = self else {
            return Ok(None);
        };
        match store.head(&Self::key(prefix, rel)).await {
            Ok(meta) => Ok(Some(Held {
                e_tag: meta.e_tag,
                age: Duration::from_millis(
                    (crate::now_ms() - meta.last_modified.timestamp_millis()).max(0) as u64,
                ),
            })),
            Err(object_store::Error::NotFound { .. }) => Ok(None),
            Err(e) => Err(object_error(url, rel, e)),
        }
    }

    /// Overwrites `rel` with `body` only if it is still the object `held` saw (`If-Match`);
    /// `false` when another writer changed it first. S3 only.
    pub(crate) async fn replace(&self, rel: &str, held: &Held, body: Vec<u8>) -> Result<bool> {
        let Location::S3 { store, prefix, url } = self else {
            return Ok(false);
        };
        let opts = PutOptions {
            mode: PutMode::Update(UpdateVersion {
                e_tag: held.e_tag.clone(),
                version: None,
            }),
            ..Default::default()
        };
        match store
            .put_opts(&Self::key(prefix, rel), body.into(), opts)
            .await
        {
            Ok(_) => Ok(true),
            Err(
                object_store::Error::Precondition { .. }
                | object_store::Error::AlreadyExists { .. }
                | object_store::Error::NotFound { .. },
            ) => Ok(false),
            Err(e) => Err(object_error(url, rel, e)),
        }
    }

    /// Whether the object `rel` holds exactly `body`: after a conditional put whose answer was
    /// lost (a timeout or a dropped connection, which the object-store client does not retry
    /// for a conditional put, since a repeat would meet its own object), this says whether it
    /// landed. `false` when the object is absent. S3 only.
    pub(crate) async fn holds(&self, rel: &str, body: &[u8]) -> Result<bool> {
        let Location::S3 { store, prefix, url } = self else {
            return Ok(false);
        };
        match store.get(&Self::key(prefix, rel)).await {
            Ok(got) => Ok(got.bytes().await.map_err(|e| object_error(url, rel, e))? == body),
            Err(object_store::Error::NotFound { .. }) => Ok(false),
            Err(e) => Err(object_error(url, rel, e)),
        }
    }

    /// Deletes the object `rel` (nothing if it is gone). S3 only.
    pub(crate) async fn delete(&self, rel: &str) -> Result<()> {
        let Location::S3 { store, prefix, url } = self else {
            return Ok(());
        };
        match store.delete(&Self::key(prefix, rel)).await {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
            Err(e) => Err(object_error(url, rel, e)),
        }
    }
}

/// A Parquet file on object storage read by byte ranges: the footer by a suffix GET, then
/// the projected column chunks.
struct RangedObject {
    store: Arc<dyn ObjectStore>,
    key: ObjectPath,
}

fn parquet_error(e: object_store::Error) -> deltalake_core::parquet::errors::ParquetError {
    deltalake_core::parquet::errors::ParquetError::External(Box::new(e))
}

impl deltalake_core::parquet::arrow::async_reader::AsyncFileReader for RangedObject {
    fn get_bytes(
        &mut self,
        range: std::ops::Range<u64>,
    ) -> futures::future::BoxFuture<'_, deltalake_core::parquet::errors::Result<bytes::Bytes>> {
        use futures::FutureExt;
        async move {
            self.store
                .get_range(&self.key, range)
                .await
                .map_err(parquet_error)
        }
        .boxed()
    }

    fn get_byte_ranges(
        &mut self,
        ranges: Vec<std::ops::Range<u64>>,
    ) -> futures::future::BoxFuture<'_, deltalake_core::parquet::errors::Result<Vec<bytes::Bytes>>>
    {
        use futures::FutureExt;
        async move {
            self.store
                .get_ranges(&self.key, &ranges)
                .await
                .map_err(parquet_error)
        }
        .boxed()
    }

    fn get_metadata<'a>(
        &'a mut self,
        options: Option<&'a deltalake_core::parquet::arrow::arrow_reader::ArrowReaderOptions>,
    ) -> futures::future::BoxFuture<
        'a,
        deltalake_core::parquet::errors::Result<
            Arc<deltalake_core::parquet::file::metadata::ParquetMetaData>,
        >,
    > {
        use futures::FutureExt;
        async move {
            let metadata = deltalake_core::parquet::file::metadata::ParquetMetaDataReader::new()
                .with_arrow_reader_options(options)
                .load_via_suffix_and_finish(self)
                .await?;
            Ok(Arc::new(metadata))
        }
        .boxed()
    }
}

impl deltalake_core::parquet::arrow::async_reader::MetadataSuffixFetch for &mut RangedObject {
    fn fetch_suffix(
        &mut self,
        suffix: usize,
    ) -> futures::future::BoxFuture<'_, deltalake_core::parquet::errors::Result<bytes::Bytes>> {
        use futures::FutureExt;
        let options = object_store::GetOptions {
            range: Some(object_store::GetRange::Suffix(suffix as u64)),
            ..Default::default()
        };
        async move {
            let got = self
                .store
                .get_opts(&self.key, options)
                .await
                .map_err(parquet_error)?;
            got.bytes().await.map_err(parquet_error)
        }
        .boxed()
    }
}

/// Every file below `dir/rel`, as paths relative to `dir`.
fn walk(dir: &Path, rel: &Path, out: &mut Vec<(PathBuf, u64)>) -> Result<()> {
    let here = dir.join(rel);
    let io = |source| Error::Io {
        source,
        path: here.clone(),
    };
    for entry in std::fs::read_dir(&here).map_err(io)? {
        let entry = entry.map_err(io)?;
        let meta = entry.metadata().map_err(io)?;
        let name = rel.join(entry.file_name());
        if meta.is_dir() {
            walk(dir, &name, out)?;
        } else if meta.is_file() {
            out.push((name, meta.len()));
        }
    }
    Ok(())
}

/// The object key of a data file named by its `s3://` URI.
fn file_key(file: &Path) -> Result<ObjectPath> {
    let uri = url::Url::parse(&file.to_string_lossy())
        .map_err(|e| file_error(file, format!("not a URL: {e}")))?;
    ObjectPath::from_url_path(uri.path()).map_err(|e| file_error(file, e))
}

fn file_error(file: &Path, reason: impl std::fmt::Display) -> Error {
    Error::Io {
        source: std::io::Error::other(reason.to_string()),
        path: file.to_path_buf(),
    }
}

fn object_error(url: &url::Url, rel: &str, e: object_store::Error) -> Error {
    Error::Io {
        source: std::io::Error::other(e.to_string()),
        path: PathBuf::from(url.as_str()).join(rel),
    }
}

/// How long a remote writer lock may be held before a waiter takes it over (its holder is
/// taken to have died), s. A catalog commit takes seconds.
pub const REMOTE_LOCK_LEASE_S: u64 = 120;

/// How many conditional puts of one lock may lose their answer (a timeout, a dropped
/// connection) before taking the lock fails with the last one's error.
pub(crate) const REMOTE_LOCK_LOST_PUTS_MAX: u32 = 4;

/// A writer lock, held until dropped: an advisory file lock on a local catalog, a lock
/// object created by a conditional put on object storage (deleted on drop; taken over by a
/// conditional overwrite once older than [`REMOTE_LOCK_LEASE_S`]).
pub(crate) enum WriterLock<'a> {
    /// `ROOT/_locks/WHAT.lock`, locked.
    Local(#[allow(dead_code)] std::fs::File),
    /// The lock object's key under the root, and the catalog that deletes it.
    Remote {
        /// The catalog's location and runtime.
        catalog: &'a crate::Catalog,
        /// `_locks/WHAT.lock`.
        rel: String,
    },
}

impl Drop for WriterLock<'_> {
    fn drop(&mut self) {
        if let WriterLock::Remote { catalog, rel } = self
            && let Err(e) = catalog.rt.block_on(catalog.location.delete(rel))
        {
            tracing::warn!(lock = %rel, error = %e, "could not release the catalog writer lock (it expires by its lease)");
        }
    }
}

/// What a remote lock object says: who holds it, since when, and which attempt of this
/// process wrote it (so that a process can tell its own put from any other when it reads the
/// object back).
pub(crate) fn lock_body(what: &str) -> Vec<u8> {
    static ATTEMPT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let host = std::env::var("HOSTNAME").unwrap_or_default();
    serde_json::json!({
        "lock": what,
        "holder": format!("{host}:{}", std::process::id()),
        "attempt": ATTEMPT.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
        "at_ms": crate::now_ms(),
    })
    .to_string()
    .into_bytes()
}

impl Held {
    /// Whether its holder has outlived the lease.
    pub(crate) fn expired(&self) -> bool {
        self.age > Duration::from_secs(REMOTE_LOCK_LEASE_S)
    }
}
