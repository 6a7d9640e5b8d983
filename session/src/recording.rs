//! A session as recorded: the decoded streams of both nodes, before any processing.

use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::{Isometry3, Vector3};

use crate::meta::SessionMeta;
use crate::msgs::CameraInfo;
use crate::topics::Node;

/// One compressed camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageFrame {
    /// Exposure stamp (header), ns, on the node's clock.
    pub stamp_ns: i64,
    /// MCAP log time, ns.
    pub log_time_ns: i64,
    /// Encoding as recorded, e.g. `jpeg`.
    pub format: String,
    /// The encoded bytes; empty for an image a read left in its file (`at`).
    pub data: Vec<u8>,
    /// Where the image lies in its session, for a read that left the bytes there
    /// ([`ImageBytes::InFile`](crate::ImageBytes)); read them with
    /// [`ImageReader`](crate::ImageReader). `None`: the bytes are in `data`.
    pub at: Option<ImageAt>,
}

/// The place of one image message in a session's files: the chunk that holds it and its
/// position among the chunk's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ImageAt {
    /// Index into [`Recording::files`].
    pub file: usize,
    /// The chunk record's offset in the file, bytes.
    pub chunk_offset: u64,
    /// The chunk record's length, bytes.
    pub chunk_length: u64,
    /// The message's position among the chunk's messages, from 0.
    pub message: u32,
}

/// One IMU sample, in the IMU frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Stamp, ns.
    pub stamp_ns: i64,
    /// Angular velocity, rad/s.
    pub gyro_radps: Vector3<f64>,
    /// Specific force, m/s².
    pub accel_mps2: Vector3<f64>,
}

/// One VIO output: the IMU pose in the node's VIO world, with its covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct OdomSample {
    /// Stamp, ns.
    pub stamp_ns: i64,
    /// `T^{W_i}_{I_i}`: IMU in the node's gravity-aligned VIO world, m.
    pub world_from_imu: Isometry3<f64>,
    /// 6x6 pose covariance, row-major over (x, y, z, rx, ry, rz); m² and rad².
    pub covariance: [f64; 36],
}

impl OdomSample {
    /// The position standard deviation, m: the square root of the largest position variance.
    pub fn position_sigma_m(&self) -> f64 {
        let c = &self.covariance;
        c[0].max(c[7]).max(c[14]).max(0.0).sqrt()
    }
}

/// Pinhole intrinsics and distortion of a camera, from its `CameraInfo`.
#[derive(Debug, Clone, PartialEq)]
pub struct Intrinsics {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal lengths, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// `plumb_bob` or `rational_polynomial` coefficients, OpenCV order.
    pub distortion: Vec<f64>,
    /// The camera's optical frame id.
    pub frame_id: String,
}

impl Intrinsics {
    /// From a `CameraInfo` message.
    pub fn from_camera_info(info: &CameraInfo) -> Self {
        Self {
            width: info.width,
            height: info.height,
            fx: info.k[0],
            fy: info.k[4],
            cx: info.k[2],
            cy: info.k[5],
            distortion: info.d.clone(),
            frame_id: info.header.frame_id.clone(),
        }
    }

    /// The `CameraInfo` message of these intrinsics (plumb_bob, no rectification).
    pub fn to_camera_info(&self, stamp_ns: i64) -> CameraInfo {
        let mut d = self.distortion.clone();
        d.resize(5, 0.0);
        CameraInfo {
            header: crate::msgs::Header {
                stamp: crate::msgs::Time::from_nanos(stamp_ns),
                frame_id: self.frame_id.clone(),
            },
            height: self.height,
            width: self.width,
            distortion_model: "plumb_bob".into(),
            d,
            k: [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: Default::default(),
        }
    }

    /// Whether the values can be used for projection (positive focal lengths, finite).
    pub fn is_valid(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0
            && self.width > 0
            && self.height > 0
            && self.distortion.iter().all(|v| v.is_finite())
    }
}

/// Everything one node recorded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeRecording {
    /// Camera frames in file order.
    pub images: Vec<ImageFrame>,
    /// The first `CameraInfo` seen.
    pub intrinsics: Option<Intrinsics>,
    /// IMU samples in file order.
    pub imu: Vec<ImuSample>,
    /// VIO outputs in file order.
    pub odometry: Vec<OdomSample>,
    /// `T^{I_i}_{C_i}`: camera optical frame in the IMU frame, from `/tf_static`.
    pub imu_from_camera: Option<Isometry3<f64>>,
    /// The VIO world frame id (odometry header).
    pub world_frame: Option<String>,
    /// The IMU frame id (odometry child frame).
    pub imu_frame: Option<String>,
}

/// A piece of a file that could not be read, and why: reading stopped there (the file cut
/// short or broken where no chunk index reaches past: everything before it was kept), one
/// indexed chunk was skipped and reading went on with the next ([`LostChunk`]), or a record
/// outside the chunks of an indexed file is broken (its chunks all read through the index).
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// The damaged file.
    pub file: PathBuf,
    /// What the MCAP reader reported.
    pub reason: String,
    /// The chunk skipped, if the damage is one.
    pub chunk: Option<LostChunk>,
    /// Whether reading stopped at this damage (nothing after it was read). False for a
    /// skipped chunk, and for a broken record outside the chunks of an indexed file whose
    /// chunks were all still read through the index.
    pub stopped: bool,
}

impl Damage {
    /// Whether reading stopped at this damage (nothing after it was read).
    pub fn stopped(&self) -> bool {
        self.stopped
    }
}

/// An indexed chunk of an MCAP file that failed its CRC, its decompression or its parse, and
/// was skipped: which one, and the messages' log-time range lost with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LostChunk {
    /// Its position in the file's chunk index, from 0 (in file order).
    pub index: usize,
    /// Chunks in the file.
    pub chunks: usize,
    /// Its byte offset in the file.
    pub offset: u64,
    /// Log time of its first and last message, ns (the index's `message_start_time`,
    /// `message_end_time`).
    pub log_time_ns: [u64; 2],
    /// The same range in s from the file's first message.
    pub span_s: [f64; 2],
}

/// A session file (or rosbag2 folder) decoded: metadata, both nodes' streams, and every
/// problem met on the way, each naming its file and topic.
#[derive(Debug)]
pub struct Recording {
    /// The `.mcap` file or rosbag2 folder this came from.
    pub source: PathBuf,
    /// The MCAP files read, in order.
    pub files: Vec<PathBuf>,
    /// BLAKE3 of the files' bytes in order, hex; the session's identity.
    pub content_hash: String,
    /// Total bytes read.
    pub bytes: u64,
    /// The `mumi.session` record, if present and valid.
    pub meta: Option<SessionMeta>,
    /// The chest node's streams.
    pub chest: NodeRecording,
    /// The hand node's streams.
    pub hand: NodeRecording,
    /// Messages per topic, including topics this version does not use.
    pub topic_counts: BTreeMap<String, usize>,
    /// Topics present that the session does not use, with their types.
    pub ignored_topics: BTreeMap<String, String>,
    /// The pieces that could not be read: a chunk skipped (reading went on), or where a file
    /// ended or broke before its data end record (reading stopped). Empty for a sound session.
    pub damage: Vec<Damage>,
    /// Every malformed or missing piece, as errors naming file and topic.
    pub problems: Vec<crate::Error>,
}

impl Recording {
    /// Whether a file was cut short or broke where reading had to stop.
    pub fn truncated(&self) -> bool {
        self.damage.iter().any(Damage::stopped)
    }

    /// One node's streams.
    pub fn node(&self, node: Node) -> &NodeRecording {
        match node {
            Node::Chest => &self.chest,
            Node::Hand => &self.hand,
        }
    }

    /// One node's streams, mutably.
    pub fn node_mut(&mut self, node: Node) -> &mut NodeRecording {
        match node {
            Node::Chest => &mut self.chest,
            Node::Hand => &mut self.hand,
        }
    }
}
