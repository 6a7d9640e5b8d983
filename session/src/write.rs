//! Writing sessions as the rig records them: one ROS 2 MCAP file, CDR messages on the
//! session's topics, the `mumi.session` metadata record. The synthetic rig writes through this.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::meta::{SESSION_RECORD, SessionMeta};
use crate::msgs::{self, RosMessage};
use crate::read::schema_of;
use crate::topics::{Stream, TopicNames};
use crate::{Error, Result};

/// Chunk compression of a written session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// zstd, as `ros2 bag record -s mcap` writes by default.
    #[default]
    Zstd,
    /// lz4.
    Lz4,
    /// Uncompressed chunks.
    None,
}

/// A session file being written.
pub struct SessionWriter {
    writer: mcap::Writer<BufWriter<File>>,
    topics: TopicNames,
    channels: HashMap<Stream, u16>,
    sequence: u32,
    path: PathBuf,
}

impl SessionWriter {
    /// Creates `path` with a channel (and schema) for every stream of the session and the
    /// metadata record.
    pub fn create(
        path: &Path,
        topics: &TopicNames,
        compression: ChunkCompression,
        meta: &SessionMeta,
    ) -> Result<Self> {
        let err = |source| Error::Mcap {
            source,
            path: path.to_path_buf(),
        };
        let file = File::create(path).map_err(|source| Error::Io {
            source,
            path: path.to_path_buf(),
        })?;
        let compression = match compression {
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
            ChunkCompression::None => None,
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(compression)
            .compression_threads(0)
            .profile("ros2")
            .library(concat!("mumi-ingest ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(err)?;
        let mut channels = HashMap::new();
        let mut schema_ids: HashMap<&str, u16> = HashMap::new();
        for stream in Stream::all() {
            let name = stream.type_name();
            let schema_id = match schema_ids.get(name) {
                Some(&id) => id,
                None => {
                    let id = writer
                        .add_schema(name, "ros2msg", schema_of(stream).as_bytes())
                        .map_err(err)?;
                    schema_ids.insert(name, id);
                    id
                }
            };
            let id = writer
                .add_channel(schema_id, &topics.topic(stream), "cdr", &BTreeMap::new())
                .map_err(err)?;
            channels.insert(stream, id);
        }
        writer
            .write_metadata(&mcap::records::Metadata {
                name: SESSION_RECORD.into(),
                metadata: meta.to_record(),
            })
            .map_err(err)?;
        Ok(Self {
            writer,
            topics: topics.clone(),
            channels,
            sequence: 0,
            path: path.to_path_buf(),
        })
    }

    /// Writes one message on a stream's topic, logged at `log_time_ns`.
    pub fn write<M: RosMessage>(
        &mut self,
        stream: Stream,
        log_time_ns: i64,
        msg: &M,
    ) -> Result<()> {
        self.write_raw(stream, log_time_ns, &msgs::encode(msg))
    }

    /// Writes already-encoded CDR bytes on a stream's topic.
    pub fn write_raw(&mut self, stream: Stream, log_time_ns: i64, cdr: &[u8]) -> Result<()> {
        let Some(&channel_id) = self.channels.get(&stream) else {
            return Err(Error::MissingTopic {
                topic: self.topics.topic(stream),
                path: self.path.clone(),
            });
        };
        self.sequence += 1;
        let t = log_time_ns.max(0) as u64;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: t,
            publish_time: t,
        };
        self.writer
            .write_to_known_channel(&header, cdr)
            .map_err(|source| Error::Mcap {
                source,
                path: self.path.clone(),
            })
    }

    /// Writes the summary and footer, and closes the file.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish().map_err(|source| Error::Mcap {
            source,
            path: self.path.clone(),
        })?;
        Ok(())
    }
}
