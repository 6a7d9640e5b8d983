//! Reading sessions: a single `.mcap` file or a rosbag2 folder (`metadata.yaml` + `.mcap`
//! files), zstd or lz4 chunks, CDR messages. Reading never stops at the first bad piece: a
//! file cut short keeps everything before the damage ([`Recording::damage`]), and each
//! malformed or missing piece becomes an entry of [`Recording::problems`] naming file and topic.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use mcap::read::Summary;
use mcap::records::Record;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::meta::{SESSION_RECORD, SessionMeta};
use crate::msgs::{self, RosMessage};
use crate::recording::{
    Damage, ImageAt, ImageFrame, ImuSample, Intrinsics, LostChunk, NodeRecording, OdomSample,
    Recording,
};
use crate::topics::{Node, Stream, TopicNames};
use crate::{Error, Result};

/// What a path holds, as far as sessions go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceKind {
    /// A single MCAP file.
    McapFile,
    /// A rosbag2 folder: `metadata.yaml` and its `.mcap` files.
    Rosbag2,
}

/// Classifies a path: an `.mcap` file, a rosbag2 folder, or neither (`None`).
pub fn source_kind(path: &Path) -> Option<SourceKind> {
    if path.is_dir() {
        path.join("metadata.yaml")
            .is_file()
            .then_some(SourceKind::Rosbag2)
    } else if path.extension().is_some_and(|e| e == "mcap") && path.is_file() {
        Some(SourceKind::McapFile)
    } else {
        None
    }
}

/// What a walk of a source found.
#[derive(Debug, Default)]
pub struct Found {
    /// The sessions, sorted, each once however many links lead to it.
    pub sessions: Vec<PathBuf>,
    /// Entries that could not be read, with the reason: skipped, the walk went on.
    pub skipped: Vec<Error>,
}

/// The identity of a file or folder behind any links: device and inode.
fn identity(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

/// Every session under `path`: the path itself if it is one, else every `.mcap` file and
/// rosbag2 folder below it (recursively; a rosbag2 folder's own files are not listed again),
/// sorted. The walk is bounded: a folder reached again through a link (a cycle, or two links
/// to one place) is walked once and a session behind two links is listed once; a folder or
/// entry that cannot be read is reported in [`Found::skipped`] and the rest is walked. Only
/// a `path` that is neither a session nor a readable folder is an error.
pub fn find_sessions(path: &Path) -> Result<Found> {
    if source_kind(path).is_some() {
        return Ok(Found {
            sessions: vec![path.to_path_buf()],
            skipped: Vec::new(),
        });
    }
    if !path.is_dir() {
        return Err(Error::NotASession {
            path: path.to_path_buf(),
        });
    }
    let mut found = Found::default();
    let mut seen = std::collections::HashSet::new();
    seen.extend(identity(path));
    let mut queue = VecDeque::from([path.to_path_buf()]);
    let mut first = true;
    while let Some(dir) = queue.pop_front() {
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            // The folder given must be readable; one below it may not be.
            Err(source) if first => return Err(Error::Io { source, path: dir }),
            Err(source) => {
                found.skipped.push(Error::Io { source, path: dir });
                continue;
            }
        };
        first = false;
        for entry in entries {
            let entry = match entry {
                Ok(e) => e,
                Err(source) => {
                    found.skipped.push(Error::Io {
                        source,
                        path: dir.clone(),
                    });
                    continue;
                }
            };
            let p = entry.path();
            let kind = source_kind(&p);
            if kind.is_none() && !p.is_dir() {
                continue;
            }
            // Once per identity: a link back up, or a second link to the same place.
            if !identity(&p).is_some_and(|id| seen.insert(id)) {
                continue;
            }
            match kind {
                Some(_) => found.sessions.push(p),
                None => queue.push_back(p),
            }
        }
    }
    found.sessions.sort();
    Ok(found)
}

#[derive(Deserialize)]
struct BagMetadata {
    rosbag2_bagfile_information: BagInfo,
}

#[derive(Deserialize)]
struct BagInfo {
    storage_identifier: String,
    relative_file_paths: Vec<String>,
    #[serde(default)]
    compression_mode: String,
}

/// The MCAP files of a session, in order.
fn session_files(path: &Path) -> Result<Vec<PathBuf>> {
    match source_kind(path) {
        Some(SourceKind::McapFile) => Ok(vec![path.to_path_buf()]),
        Some(SourceKind::Rosbag2) => {
            let yaml_path = path.join("metadata.yaml");
            let text = std::fs::read_to_string(&yaml_path).map_err(|source| Error::Io {
                source,
                path: yaml_path.clone(),
            })?;
            let bag: BagMetadata = serde_yaml_ng::from_str(&text).map_err(|e| Error::Rosbag2 {
                reason: e.to_string(),
                path: yaml_path.clone(),
            })?;
            let info = bag.rosbag2_bagfile_information;
            if info.storage_identifier != "mcap" {
                return Err(Error::Rosbag2 {
                    reason: format!("storage {:?} is not mcap", info.storage_identifier),
                    path: yaml_path,
                });
            }
            if !info.compression_mode.is_empty()
                && !info.compression_mode.eq_ignore_ascii_case("none")
            {
                return Err(Error::Rosbag2 {
                    reason: format!(
                        "whole-file compression {:?} is not supported; record with chunk compression",
                        info.compression_mode
                    ),
                    path: yaml_path,
                });
            }
            if info.relative_file_paths.is_empty() {
                return Err(Error::Rosbag2 {
                    reason: "lists no files".into(),
                    path: yaml_path,
                });
            }
            // The bag's files stay inside its folder: no absolute path, no `..`.
            let inside = |f: &str| {
                Path::new(f).components().all(|c| {
                    matches!(
                        c,
                        std::path::Component::Normal(_) | std::path::Component::CurDir
                    )
                })
            };
            if let Some(f) = info.relative_file_paths.iter().find(|f| !inside(f)) {
                return Err(Error::Rosbag2 {
                    reason: format!("file {f:?} is outside the bag folder"),
                    path: yaml_path,
                });
            }
            Ok(info
                .relative_file_paths
                .iter()
                .map(|f| path.join(f))
                .collect())
        }
        None => Err(Error::NotASession {
            path: path.to_path_buf(),
        }),
    }
}

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    schema_name: String,
    encoding: String,
}

/// Per-read state that turns records into a [`Recording`].
struct Builder<'a> {
    topics: &'a TopicNames,
    rec: Recording,
    /// Channel ids are per file.
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, ChannelInfo>,
    /// Index of each message per topic (for errors).
    seen: HashMap<String, usize>,
    /// Topics already reported with a wrong type or encoding.
    reported: Vec<String>,
    static_tf: Vec<(String, String, Isometry3<f64>)>,
    camera_frames: BTreeMap<Node, String>,
    meta_record: Option<BTreeMap<String, String>>,
    /// Where image bytes go.
    images: ImageBytes,
    /// The place of the message being decoded, inside an indexed file's chunk.
    at: Option<ImageAt>,
}

/// Where a read leaves the images' bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageBytes {
    /// Copied into each [`ImageFrame::data`] (the default).
    #[default]
    InMemory,
    /// Left in the file: each image of an indexed file gets its place
    /// ([`ImageFrame::at`]) and no bytes, to be read when needed with an [`ImageReader`].
    /// A file without a usable chunk index is read whole from the start, and its images
    /// are kept in memory.
    InFile,
}

/// Hex digits of a session id.
pub const SESSION_ID_LEN: usize = 20;

/// The id of a session whose files' bytes hash (BLAKE3) to `content_hash` (hex).
pub fn session_id(content_hash: &str) -> String {
    content_hash.chars().take(SESSION_ID_LEN).collect()
}

/// The id of the session at `path` (its files hashed), without decoding them.
pub fn session_id_of(path: &Path) -> Result<String> {
    let mut hasher = blake3::Hasher::new();
    for f in session_files(path)? {
        hash_file(&mut hasher, &f)?;
    }
    Ok(session_id(hasher.finalize().to_hex().as_str()))
}

/// Feeds the file at `path` to `hasher` as a stream; returns its length, bytes.
fn hash_file(hasher: &mut blake3::Hasher, path: &Path) -> Result<u64> {
    let io = |source| Error::Io {
        source,
        path: path.to_path_buf(),
    };
    let file = File::open(path).map_err(io)?;
    let before = hasher.count();
    hasher.update_reader(&file).map_err(io)?;
    Ok(hasher.count() - before)
}

/// The summary of an MCAP file when it indexes chunks and their channels: what reading
/// chunk by chunk needs, read from the end of the file without the rest. `None` for a file
/// cut short (no footer), an unindexed file, or a summary that does not parse (its data
/// section is then read from the start).
fn indexed(file: &File, len: u64) -> Option<Summary> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read, Seek};
    let mut reader =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(len));
    let mut cursor = file;
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = cursor.read(reader.insert(n)).ok()?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => reader.notify_seeked(cursor.seek(to).ok()?),
        }
    }
    reader
        .finish()
        .filter(|s| !s.chunk_indexes.is_empty() && !s.channels.is_empty())
}

/// `len` bytes at `offset` of `file`, behind the MCAP magic: a record read as a file of one
/// record (a chunk, for the chunk flattener).
fn record_at(file: &File, offset: u64, len: u64) -> std::io::Result<Vec<u8>> {
    let n = usize::try_from(len).map_err(|_| std::io::ErrorKind::InvalidData)?;
    let mut one = vec![0u8; mcap::MAGIC.len() + n];
    one[..mcap::MAGIC.len()].copy_from_slice(mcap::MAGIC);
    file.read_exact_at(&mut one[mcap::MAGIC.len()..], offset)?;
    Ok(one)
}

/// The records of one chunk read by [`record_at`], decompressed and CRC-checked.
fn chunk_records(one: &[u8]) -> mcap::McapResult<mcap::read::ChunkFlattener<'_>> {
    let options = mcap::read::Options::ValidateChunkCrcs | mcap::read::Options::IgnoreEndMagic;
    mcap::read::ChunkFlattener::new_with_options(one, options)
}

/// The metadata record `index` points at, read at its offset.
fn metadata_at(
    file: &File,
    len: u64,
    index: &mcap::records::MetadataIndex,
) -> mcap::McapResult<mcap::records::Metadata> {
    if index
        .offset
        .checked_add(index.length)
        .is_none_or(|end| end > len)
    {
        return Err(mcap::McapError::BadIndex);
    }
    let n = usize::try_from(index.length).map_err(|_| mcap::McapError::BadIndex)?;
    let mut bytes = vec![0u8; n];
    file.read_exact_at(&mut bytes, index.offset)?;
    let mut records = mcap::read::LinearReader::sans_magic(&bytes);
    let m = match records.next().ok_or(mcap::McapError::BadIndex)? {
        Ok(Record::Metadata(m)) => m,
        Ok(_) => return Err(mcap::McapError::BadIndex),
        Err(e) => return Err(e),
    };
    if records.next().is_some() {
        return Err(mcap::McapError::BadIndex);
    }
    Ok(m)
}

/// Reads back the images a read left in their files ([`ImageBytes::InFile`]): the session's
/// files held open, each chunk read and decompressed once per call for all the images asked
/// of it. Shareable between threads.
#[derive(Debug)]
pub struct ImageReader {
    files: Vec<(PathBuf, File)>,
}

impl ImageReader {
    /// Opens the files of `rec` for reading its images.
    pub fn open(rec: &Recording) -> Result<Self> {
        let files = rec
            .files
            .iter()
            .map(|path| {
                File::open(path)
                    .map(|f| (path.clone(), f))
                    .map_err(|source| Error::Io {
                        source,
                        path: path.clone(),
                    })
            })
            .collect::<Result<_>>()?;
        Ok(Self { files })
    }

    /// The encoded bytes of each of `frames`, in order: copied for a frame that holds them,
    /// else read from its file. An image whose chunk cannot be read, or that is no longer
    /// where the read found it (the file changed since: another message there, or another log
    /// time), is an [`Error::Image`] naming the file; the others are still read.
    pub fn read(&self, frames: &[&ImageFrame]) -> Vec<Result<Vec<u8>>> {
        let mut out: Vec<Option<Result<Vec<u8>>>> = frames
            .iter()
            .map(|f| f.at.is_none().then(|| Ok(f.data.clone())))
            .collect();
        // The images asked of each chunk: (message, position in `frames`).
        let mut by_chunk: BTreeMap<(usize, u64, u64), Vec<(u32, usize)>> = BTreeMap::new();
        for (i, f) in frames.iter().enumerate() {
            if let Some(at) = f.at {
                by_chunk
                    .entry((at.file, at.chunk_offset, at.chunk_length))
                    .or_default()
                    .push((at.message, i));
            }
        }
        for ((file, offset, length), mut wanted) in by_chunk {
            wanted.sort_unstable();
            let path = self
                .files
                .get(file)
                .map(|(p, _)| p.clone())
                .unwrap_or_default();
            let error = |reason: String| Error::Image {
                chunk_offset: offset,
                reason,
                path: path.clone(),
            };
            let found = self.chunk_images(file, offset, length, &wanted, frames);
            match found {
                Ok(mut images) => {
                    for (_, i) in &wanted {
                        out[*i] = Some(images.remove(i).ok_or_else(|| {
                            error(format!(
                                "no image message at position {} of the chunk (the file changed since it was read)",
                                frames[*i].at.map_or(0, |a| a.message)
                            ))
                        }));
                    }
                }
                Err(reason) => {
                    for (_, i) in &wanted {
                        out[*i] = Some(Err(error(reason.clone())));
                    }
                }
            }
        }
        out.into_iter()
            .map(|r| r.unwrap_or_else(|| Ok(Vec::new())))
            .collect()
    }

    /// [`read`](Self::read) of image pairs (a frame's chest and hand image): their bytes in
    /// order, or the first error.
    pub fn read_pairs(&self, pairs: &[[&ImageFrame; 2]]) -> Result<Vec<[Vec<u8>; 2]>> {
        let frames: Vec<&ImageFrame> = pairs.iter().flatten().copied().collect();
        let mut read = self.read(&frames).into_iter();
        let mut out = Vec::with_capacity(pairs.len());
        while let (Some(a), Some(b)) = (read.next(), read.next()) {
            out.push([a?, b?]);
        }
        Ok(out)
    }

    /// The images `wanted` (message position, index into `frames`, sorted) of one chunk,
    /// by index into `frames`; a message that is not the image the read found is left out.
    fn chunk_images(
        &self,
        file: usize,
        offset: u64,
        length: u64,
        wanted: &[(u32, usize)],
        frames: &[&ImageFrame],
    ) -> std::result::Result<HashMap<usize, Vec<u8>>, String> {
        let (_, f) = self
            .files
            .get(file)
            .ok_or_else(|| format!("the session has no file {file}"))?;
        let one = record_at(f, offset, length).map_err(|e| e.to_string())?;
        let records = chunk_records(&one).map_err(|e| e.to_string())?;
        let mut found = HashMap::new();
        let mut next = wanted.iter().peekable();
        let mut message = 0u32;
        for record in records {
            let Record::Message { header, data } = record.map_err(|e| e.to_string())? else {
                continue;
            };
            while let Some(&&(m, i)) = next.peek() {
                if m != message {
                    break;
                }
                next.next();
                if header.log_time as i64 != frames[i].log_time_ns {
                    continue;
                }
                let image: msgs::CompressedImage =
                    msgs::decode(&data).map_err(|e| format!("image message {m}: {e}"))?;
                found.insert(i, image.data);
            }
            message += 1;
            if next.peek().is_none() {
                break;
            }
        }
        Ok(found)
    }
}

/// Reads a session: a `.mcap` file or a rosbag2 folder. Fails only when nothing can be read
/// (no such file, not MCAP, a broken `metadata.yaml`); everything else lands in
/// [`Recording::problems`] or [`Recording::damage`].
pub fn read_recording(path: &Path, topics: &TopicNames) -> Result<Recording> {
    read_recording_with(path, topics, ImageBytes::InMemory)
}

/// [`read_recording`], with the images' bytes where `images` says: [`ImageBytes::InFile`]
/// holds a chunk of the session at a time and no image, what ingest wants of a long session.
pub fn read_recording_with(
    path: &Path,
    topics: &TopicNames,
    images: ImageBytes,
) -> Result<Recording> {
    let files = session_files(path)?;
    let mut hasher = blake3::Hasher::new();
    let mut builder = Builder {
        topics,
        rec: Recording {
            source: path.to_path_buf(),
            files: files.clone(),
            content_hash: String::new(),
            bytes: 0,
            meta: None,
            chest: NodeRecording::default(),
            hand: NodeRecording::default(),
            topic_counts: BTreeMap::new(),
            ignored_topics: BTreeMap::new(),
            damage: Vec::new(),
            problems: Vec::new(),
        },
        schemas: HashMap::new(),
        channels: HashMap::new(),
        seen: HashMap::new(),
        reported: Vec::new(),
        static_tf: Vec::new(),
        camera_frames: BTreeMap::new(),
        meta_record: None,
        images,
        at: None,
    };
    for (k, file) in files.iter().enumerate() {
        builder.rec.bytes += hash_file(&mut hasher, file)?;
        builder.read_file(k, file)?;
        if builder.rec.truncated() {
            break;
        }
    }
    builder.rec.content_hash = hasher.finalize().to_hex().to_string();
    Ok(builder.finish())
}

impl Builder<'_> {
    /// Reads one MCAP file: chunk by chunk through its chunk index when its summary has one
    /// (a damaged chunk is skipped and named, the next read), else record by record from the
    /// start (reading stops at the damage, keeping what came before).
    fn read_file(&mut self, k: usize, file: &Path) -> Result<()> {
        let io = |source| Error::Io {
            source,
            path: file.to_path_buf(),
        };
        let f = File::open(file).map_err(io)?;
        let len = f.metadata().map_err(io)?.len();
        let mut magic = [0u8; 8];
        if len < magic.len() as u64
            || f.read_exact_at(&mut magic, 0).is_err()
            || magic[..] != mcap::MAGIC[..]
        {
            return Err(Error::NotMcap {
                path: file.to_path_buf(),
            });
        }
        self.schemas.clear();
        self.channels.clear();
        match indexed(&f, len) {
            Some(summary) => self.read_indexed(k, file, &f, len, &summary),
            None => {
                let bytes = std::fs::read(file).map_err(io)?;
                self.read_linear(file, &bytes)
            }
        }
    }

    /// Record by record from the start, as a file without a usable summary must be read.
    fn read_linear(&mut self, file: &Path, bytes: &[u8]) -> Result<()> {
        let options = mcap::read::Options::ValidateChunkCrcs.into();
        let records =
            mcap::read::ChunkFlattener::new_with_options(bytes, options).map_err(|source| {
                Error::Mcap {
                    source,
                    path: file.to_path_buf(),
                }
            })?;
        for record in records {
            match record {
                Ok(record) => {
                    if self.record(file, record) {
                        return Ok(());
                    }
                }
                Err(e) => {
                    self.stopped(file, e.to_string());
                    return Ok(());
                }
            }
        }
        self.stopped(file, "file ends before its data end record".into());
        Ok(())
    }

    /// Chunk by chunk through the summary's chunk index, in file order: each chunk is read at
    /// its offset, parsed, decompressed and CRC-checked on its own, so a damaged one costs
    /// only its own messages, and one chunk is in memory at a time. Channels and schemas
    /// come from the summary (a chunk that defined them may be the damaged one), metadata
    /// records through the metadata index. `k` is the file's index in the session.
    fn read_indexed(
        &mut self,
        k: usize,
        file: &Path,
        f: &File,
        len: u64,
        summary: &Summary,
    ) -> Result<()> {
        for (id, channel) in &summary.channels {
            let schema_name = channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default();
            self.schemas
                .extend(channel.schema.as_ref().map(|s| (s.id, s.name.clone())));
            self.channels.insert(
                *id,
                ChannelInfo {
                    topic: channel.topic.clone(),
                    schema_name,
                    encoding: channel.message_encoding.clone(),
                },
            );
        }
        // The top-level records (chunks passed over unopened): a broken one outside the
        // chunks is damage to name even though the index still reaches every chunk, and
        // metadata the summary does not index is read here.
        let unindexed = summary.metadata_indexes.is_empty();
        let broken = |reason: String| Damage {
            file: file.to_path_buf(),
            reason: format!("a record outside the chunks does not parse: {reason}"),
            chunk: None,
            stopped: false,
        };
        if let Err(reason) = self.top_level(file, f, len, unindexed) {
            self.rec.damage.push(broken(reason));
        }
        for index in &summary.metadata_indexes {
            match metadata_at(f, len, index) {
                Ok(m) => {
                    self.record(file, Record::Metadata(m));
                }
                Err(e) => self.rec.problems.push(Error::Metadata {
                    field: index.name.clone(),
                    reason: format!("unreadable metadata record: {e}"),
                    path: file.to_path_buf(),
                }),
            }
        }
        let mut chunks: Vec<&mcap::records::ChunkIndex> = summary.chunk_indexes.iter().collect();
        chunks.sort_by_key(|c| c.chunk_start_offset);
        // The file's first message (a chunk of only schemas and channels indexes 0..0).
        let first_ns = summary
            .stats
            .as_ref()
            .map(|s| s.message_start_time)
            .or_else(|| {
                chunks
                    .iter()
                    .filter(|c| c.message_end_time > 0)
                    .map(|c| c.message_start_time)
                    .min()
            })
            .unwrap_or(0);
        for (n, c) in chunks.iter().enumerate() {
            let lost = |reason: String| Damage {
                file: file.to_path_buf(),
                reason,
                stopped: false,
                chunk: Some(LostChunk {
                    index: n,
                    chunks: chunks.len(),
                    offset: c.chunk_start_offset,
                    log_time_ns: [c.message_start_time, c.message_end_time],
                    span_s: [c.message_start_time, c.message_end_time]
                        .map(|t| t.saturating_sub(first_ns) as f64 * 1e-9),
                }),
            };
            if c.chunk_start_offset
                .checked_add(c.chunk_length)
                .is_none_or(|end| end > len)
            {
                self.rec
                    .damage
                    .push(lost("the index points past the end of the file".into()));
                continue;
            }
            // The chunk record alone, behind the magic, read as a file of one chunk.
            let one = match record_at(f, c.chunk_start_offset, c.chunk_length) {
                Ok(one) => one,
                Err(e) => {
                    self.rec.damage.push(lost(e.to_string()));
                    continue;
                }
            };
            let records = match chunk_records(&one) {
                Ok(r) => r,
                Err(e) => {
                    self.rec.damage.push(lost(e.to_string()));
                    continue;
                }
            };
            let mut message = 0u32;
            for record in records {
                match record {
                    // A metadata record inside a chunk is not a chunk's; the index gave it.
                    Ok(Record::Metadata(_)) => {}
                    Ok(record) => {
                        if let Record::Message { .. } = record {
                            self.at = Some(ImageAt {
                                file: k,
                                chunk_offset: c.chunk_start_offset,
                                chunk_length: c.chunk_length,
                                message,
                            });
                            message += 1;
                        }
                        self.record(file, record);
                        self.at = None;
                    }
                    Err(e) => {
                        self.rec.damage.push(lost(e.to_string()));
                        break;
                    }
                }
            }
        }
        Ok(())
    }

    /// The records outside the chunks, in file order, each read at its offset (a chunk's
    /// body is passed over unopened, the chunk pass reads it): metadata the summary does not
    /// index is read (`unindexed`), and the first record that does not parse is the error.
    fn top_level(
        &mut self,
        file: &Path,
        f: &File,
        len: u64,
        unindexed: bool,
    ) -> std::result::Result<(), String> {
        use mcap::records::op;
        let mut pos = mcap::MAGIC.len() as u64;
        let mut head = [0u8; 9];
        loop {
            f.read_exact_at(&mut head, pos)
                .map_err(|e| format!("the record header at byte {pos}: {e}"))?;
            let opcode = head[0];
            let n = u64::from_le_bytes(head[1..].try_into().unwrap_or_default());
            let body = pos + head.len() as u64;
            let end = body
                .checked_add(n)
                .filter(|&end| end <= len)
                .ok_or_else(|| format!("the record at byte {pos} runs past the end of the file"))?;
            match opcode {
                op::DATA_END => return Ok(()),
                op::CHUNK => {}
                _ => {
                    let mut bytes = vec![0u8; n as usize];
                    f.read_exact_at(&mut bytes, body)
                        .map_err(|e| format!("the record at byte {pos}: {e}"))?;
                    match mcap::parse_record(opcode, &bytes) {
                        Ok(Record::Metadata(m)) if unindexed => {
                            self.record(file, Record::Metadata(m));
                        }
                        Ok(_) => {}
                        Err(e) => return Err(e.to_string()),
                    }
                }
            }
            pos = end;
        }
    }

    /// Reading stopped in `file` for `reason`.
    fn stopped(&mut self, file: &Path, reason: String) {
        self.rec.damage.push(Damage {
            file: file.to_path_buf(),
            reason,
            chunk: None,
            stopped: true,
        });
    }

    /// One record; true at the data end record.
    fn record(&mut self, file: &Path, record: Record<'_>) -> bool {
        match record {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name.clone());
            }
            Record::Channel(ch) => {
                let schema_name = self.schemas.get(&ch.schema_id).cloned().unwrap_or_default();
                self.channels.insert(
                    ch.id,
                    ChannelInfo {
                        topic: ch.topic.clone(),
                        schema_name,
                        encoding: ch.message_encoding.clone(),
                    },
                );
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(&header.channel_id).cloned() else {
                    self.rec.problems.push(Error::UnknownChannel {
                        channel_id: header.channel_id,
                        path: file.to_path_buf(),
                    });
                    return false;
                };
                self.message(file, &channel, header.log_time as i64, &data);
            }
            Record::Metadata(m) if m.name == SESSION_RECORD => {
                self.meta_record = Some(m.metadata.clone());
            }
            Record::DataEnd(_) => return true,
            _ => {}
        }
        false
    }

    fn message(&mut self, file: &Path, channel: &ChannelInfo, log_time_ns: i64, data: &[u8]) {
        *self
            .rec
            .topic_counts
            .entry(channel.topic.clone())
            .or_default() += 1;
        let Some(stream) = self.topics.stream_of(&channel.topic) else {
            self.rec
                .ignored_topics
                .entry(channel.topic.clone())
                .or_insert_with(|| channel.schema_name.clone());
            return;
        };
        if channel.schema_name != stream.type_name() || channel.encoding != "cdr" {
            if !self.reported.contains(&channel.topic) {
                self.reported.push(channel.topic.clone());
                self.rec.problems.push(Error::WrongType {
                    topic: channel.topic.clone(),
                    expected: format!("{} (cdr)", stream.type_name()),
                    found: format!("{} ({})", channel.schema_name, channel.encoding),
                    path: file.to_path_buf(),
                });
            }
            return;
        }
        let index = {
            let n = self.seen.entry(channel.topic.clone()).or_default();
            *n += 1;
            *n - 1
        };
        if let Err(e) = self.decode(stream, log_time_ns, data) {
            self.rec.problems.push(Error::Malformed {
                topic: channel.topic.clone(),
                index,
                reason: e.to_string(),
                path: file.to_path_buf(),
            });
        }
    }

    fn decode(
        &mut self,
        stream: Stream,
        log_time_ns: i64,
        data: &[u8],
    ) -> std::result::Result<(), cdr::Error> {
        match stream {
            Stream::Image(node) => {
                let m: msgs::CompressedImage = msgs::decode(data)?;
                self.camera_frames
                    .entry(node)
                    .or_insert_with(|| m.header.frame_id.clone());
                let (data, at) = match (self.images, self.at) {
                    (ImageBytes::InFile, Some(at)) => (Vec::new(), Some(at)),
                    _ => (m.data, None),
                };
                self.rec.node_mut(node).images.push(ImageFrame {
                    stamp_ns: m.header.stamp.as_nanos(),
                    log_time_ns,
                    format: m.format,
                    data,
                    at,
                });
            }
            Stream::CameraInfo(node) => {
                let m: msgs::CameraInfo = msgs::decode(data)?;
                let n = self.rec.node_mut(node);
                if n.intrinsics.is_none() {
                    n.intrinsics = Some(Intrinsics::from_camera_info(&m));
                }
            }
            Stream::Imu(node) => {
                let m: msgs::Imu = msgs::decode(data)?;
                self.rec.node_mut(node).imu.push(ImuSample {
                    stamp_ns: m.header.stamp.as_nanos(),
                    gyro_radps: vector(&m.angular_velocity),
                    accel_mps2: vector(&m.linear_acceleration),
                });
            }
            Stream::Odometry(node) => {
                let m: msgs::Odometry = msgs::decode(data)?;
                let n = self.rec.node_mut(node);
                n.world_frame
                    .get_or_insert_with(|| m.header.frame_id.clone());
                n.imu_frame.get_or_insert_with(|| m.child_frame_id.clone());
                n.odometry.push(OdomSample {
                    stamp_ns: m.header.stamp.as_nanos(),
                    world_from_imu: isometry(&m.pose.pose.position, &m.pose.pose.orientation),
                    covariance: m.pose.covariance,
                });
            }
            Stream::TfStatic => {
                let m: msgs::TfMessage = msgs::decode(data)?;
                for t in m.transforms {
                    let pose = isometry(&t.transform.translation, &t.transform.rotation);
                    self.static_tf
                        .push((t.header.frame_id, t.child_frame_id, pose));
                }
            }
        }
        Ok(())
    }

    fn finish(mut self) -> Recording {
        let source = self.rec.source.clone();
        let first_file = self
            .rec
            .files
            .first()
            .cloned()
            .unwrap_or_else(|| source.clone());
        for stream in Stream::all() {
            let topic = self.topics.topic(stream);
            let wrong = self.reported.contains(&topic);
            if !wrong && self.seen.get(&topic).copied().unwrap_or(0) == 0 {
                self.rec.problems.push(Error::MissingTopic {
                    topic,
                    path: source.clone(),
                });
            }
        }
        match self.meta_record.take() {
            None => self.rec.problems.push(Error::Metadata {
                field: SESSION_RECORD.into(),
                reason: "no such metadata record".into(),
                path: first_file,
            }),
            Some(map) => match SessionMeta::from_record(&map, &first_file) {
                Ok(meta) => self.rec.meta = Some(meta),
                Err(e) => self.rec.problems.push(e),
            },
        }
        for node in Node::ALL {
            let camera_frame = self
                .rec
                .node(node)
                .intrinsics
                .as_ref()
                .map(|i| i.frame_id.clone())
                .or_else(|| self.camera_frames.get(&node).cloned());
            let imu_frame = self.rec.node(node).imu_frame.clone();
            let (Some(camera_frame), Some(imu_frame)) = (camera_frame, imu_frame) else {
                continue; // the missing topic is already reported
            };
            match resolve_static(&self.static_tf, &imu_frame, &camera_frame) {
                Some(imu_from_camera) => {
                    self.rec.node_mut(node).imu_from_camera = Some(imu_from_camera)
                }
                None => self.rec.problems.push(Error::MissingExtrinsic {
                    topic: self.topics.topic(Stream::TfStatic),
                    parent: imu_frame,
                    child: camera_frame,
                    path: source.clone(),
                }),
            }
        }
        self.rec
    }
}

fn vector(v: &msgs::Vector3) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// A ROS pose as an isometry; a zero quaternion becomes NaN so quality checks catch it.
fn isometry(t: &msgs::Vector3, q: &msgs::Quaternion) -> Isometry3<f64> {
    let quat = Quaternion::new(q.w, q.x, q.y, q.z);
    let rotation = if quat.norm() > 1e-9 && quat.norm().is_finite() {
        UnitQuaternion::from_quaternion(quat)
    } else {
        UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, f64::NAN, f64::NAN, f64::NAN))
    };
    Isometry3::from_parts(Translation3::new(t.x, t.y, t.z), rotation)
}

/// `target_from_source` through a chain of static transforms (either direction), if the two
/// frames are connected.
pub fn resolve_static(
    transforms: &[(String, String, Isometry3<f64>)],
    target: &str,
    source: &str,
) -> Option<Isometry3<f64>> {
    // Breadth-first from the target: `target_from[f]` maps frame f into the target.
    let mut target_from: HashMap<&str, Isometry3<f64>> =
        HashMap::from([(target, Isometry3::identity())]);
    let mut queue = VecDeque::from([target]);
    while let Some(frame) = queue.pop_front() {
        if frame == source {
            return target_from.get(source).copied();
        }
        let target_from_frame = target_from[frame];
        for (parent, child, parent_from_child) in transforms {
            let next = if parent == frame {
                Some((child.as_str(), target_from_frame * parent_from_child))
            } else if child == frame {
                Some((
                    parent.as_str(),
                    target_from_frame * parent_from_child.inverse(),
                ))
            } else {
                None
            };
            if let Some((f, pose)) = next
                && !target_from.contains_key(f)
            {
                target_from.insert(f, pose);
                queue.push_back(f);
            }
        }
    }
    None
}

/// `ros2msg` schema of a stream, for writers.
pub(crate) fn schema_of(stream: Stream) -> &'static str {
    match stream {
        Stream::Image(_) => msgs::CompressedImage::SCHEMA,
        Stream::CameraInfo(_) => msgs::CameraInfo::SCHEMA,
        Stream::Imu(_) => msgs::Imu::SCHEMA,
        Stream::Odometry(_) => msgs::Odometry::SCHEMA,
        Stream::TfStatic => msgs::TfMessage::SCHEMA,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn resolves_chains_both_ways() {
        let a_from_b = Isometry3::translation(1.0, 0.0, 0.0);
        let c_from_b = Isometry3::from_parts(
            Translation3::new(0.0, 2.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3),
        );
        let tfs = vec![
            ("a".to_string(), "b".to_string(), a_from_b),
            ("c".to_string(), "b".to_string(), c_from_b),
        ];
        let a_from_c = resolve_static(&tfs, "a", "c").unwrap();
        let expect = a_from_b * c_from_b.inverse();
        assert_relative_eq!(
            a_from_c.to_homogeneous(),
            expect.to_homogeneous(),
            epsilon = 1e-12
        );
        assert!(resolve_static(&tfs, "a", "z").is_none());
        assert_eq!(resolve_static(&tfs, "b", "b"), Some(Isometry3::identity()));
    }

    /// A session file (the walk reads names, not contents).
    fn touch(path: &Path) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, b"").unwrap();
    }

    #[test]
    fn the_walk_is_bounded_by_links_and_lists_each_session_once() {
        use std::os::unix::fs::symlink;
        let d = tempfile::tempdir().unwrap();
        let root = d.path();
        touch(&root.join("a/one.mcap"));
        touch(&root.join("a/b/two.mcap"));
        let bag = root.join("c/bag");
        touch(&bag.join("metadata.yaml"));
        touch(&bag.join("bag_0.mcap"));
        // A link back up (a cycle), two links to one folder, a link to a session, a dangling
        // link.
        symlink("..", root.join("a/b/up")).unwrap();
        symlink(root.join("c"), root.join("c_again")).unwrap();
        symlink(root.join("c"), root.join("a/c_too")).unwrap();
        symlink(root.join("a/one.mcap"), root.join("one_link.mcap")).unwrap();
        symlink(root.join("nowhere"), root.join("dangling")).unwrap();
        let found = find_sessions(root).unwrap();
        let names: Vec<String> = found
            .sessions
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        let mut sorted = names.clone();
        sorted.sort();
        // one.mcap once (its link is the same file), two.mcap once, the bag once.
        assert_eq!(sorted.len(), 3, "{:?}", found.sessions);
        assert!(sorted.contains(&"bag".to_string()) && sorted.contains(&"two.mcap".to_string()));
        assert!(found.skipped.is_empty(), "{:?}", found.skipped);
        assert!(find_sessions(&root.join("nowhere")).is_err());
    }

    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures")
            .join(name)
    }

    /// Both fixtures (zstd chunks in one file; lz4 chunks in a rosbag2 folder), read with
    /// the images left in the file: the same session as a whole read, every image with its
    /// place and no bytes, and every image read back (in reverse order, chunks shared)
    /// byte for byte.
    #[test]
    fn images_left_in_the_file_read_back_byte_for_byte() {
        let topics = TopicNames::default();
        for name in ["session-a.mcap", "session-b"] {
            let path = fixture(name);
            let whole = read_recording(&path, &topics).unwrap();
            let lazy = read_recording_with(&path, &topics, ImageBytes::InFile).unwrap();
            assert_eq!(lazy.content_hash, whole.content_hash, "{name}");
            assert_eq!(lazy.bytes, whole.bytes, "{name}");
            assert_eq!(lazy.topic_counts, whole.topic_counts, "{name}");
            assert!(lazy.damage.is_empty() && lazy.problems.is_empty(), "{name}");
            assert_eq!(lazy.meta, whole.meta, "{name}");
            let reader = ImageReader::open(&lazy).unwrap();
            for node in Node::ALL {
                let (w, l) = (&whole.node(node).images, &lazy.node(node).images);
                assert_eq!(l.len(), w.len(), "{name} {node:?}");
                assert!(l.len() > 60, "{name} {node:?}: {} images", l.len());
                assert!(l.iter().all(|i| i.data.is_empty() && i.at.is_some()));
                assert!(w.iter().all(|i| !i.data.is_empty() && i.at.is_none()));
                assert_eq!(lazy.node(node).imu.len(), whole.node(node).imu.len());
                let frames: Vec<&ImageFrame> = l.iter().rev().collect();
                let read = reader.read(&frames);
                for (r, w) in read.into_iter().zip(w.iter().rev()) {
                    assert_eq!(r.unwrap(), w.data, "{name} {node:?} at {}", w.stamp_ns);
                }
                // In memory, a frame's own bytes.
                assert_eq!(reader.read(&[&w[3]])[0].as_ref().unwrap(), &w[3].data);
            }
        }
    }

    /// An image that is no longer where the read found it (another message there, another
    /// log time) is an error naming the file and chunk; the others of the call are read.
    #[test]
    fn an_image_moved_since_the_read_is_an_error_naming_the_file() {
        let path = fixture("session-a.mcap");
        let rec = read_recording_with(&path, &TopicNames::default(), ImageBytes::InFile).unwrap();
        let reader = ImageReader::open(&rec).unwrap();
        let good = &rec.chest.images[5];
        let mut later = good.clone();
        later.log_time_ns += 1;
        let mut past_end = good.clone();
        past_end.at = past_end.at.map(|a| ImageAt {
            message: 1_000_000,
            ..a
        });
        let read = reader.read(&[&later, good, &past_end]);
        assert!(read[1].is_ok());
        for r in [&read[0], &read[2]] {
            let e = r.as_ref().unwrap_err();
            assert!(matches!(e, Error::Image { .. }), "{e}");
            let text = e.to_string();
            assert!(
                text.contains("session-a.mcap") && text.contains("file changed"),
                "{text}"
            );
        }
    }

    #[test]
    fn a_bag_listing_files_outside_its_folder_is_refused() {
        let d = tempfile::tempdir().unwrap();
        for (i, f) in ["/dev/zero", "../other.mcap", "sub/../../x.mcap"]
            .iter()
            .enumerate()
        {
            let bag = d.path().join(format!("bag{i}"));
            std::fs::create_dir_all(&bag).unwrap();
            std::fs::write(
                bag.join("metadata.yaml"),
                format!(
                    "rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths: [\"{f}\"]\n"
                ),
            )
            .unwrap();
            let e = session_files(&bag).unwrap_err().to_string();
            assert!(
                e.contains("outside the bag folder") && e.contains(f),
                "{f}: {e}"
            );
        }
        let ok = d.path().join("good");
        std::fs::create_dir_all(&ok).unwrap();
        std::fs::write(
            ok.join("metadata.yaml"),
            "rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths: [\"./a_0.mcap\", \"a_1.mcap\"]\n",
        )
        .unwrap();
        assert_eq!(session_files(&ok).unwrap().len(), 2);
    }
}
