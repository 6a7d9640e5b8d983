//! The ROS 2 messages a session carries, as serde structs laid out field for field like their
//! `.msg` definitions, so the `cdr` crate (de)serialises them as ROS 2 does (XCDR1, with the
//! 4-byte encapsulation header). Each message type knows its ROS type name and the
//! concatenated `ros2msg` schema text that MCAP files carry.

use serde::{Deserialize, Serialize, de::DeserializeOwned};
use serde_big_array::BigArray;

/// A ROS 2 message type: its type name and `ros2msg` schema, CDR-serialisable.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// The ROS type name, e.g. `sensor_msgs/msg/Imu`.
    const TYPE_NAME: &'static str;
    /// The `ros2msg` schema: the type's definition followed by its dependencies, each after
    /// a `====` separator and `MSG: pkg/Name` line, as ROS 2 tools write them into MCAP.
    const SCHEMA: &'static str;
}

/// CDR little-endian bytes of a message, with the encapsulation header.
pub fn encode<M: RosMessage>(msg: &M) -> Vec<u8> {
    // Serialising these plain structs into a Vec cannot fail: no size limit, no maps, no
    // unsupported types (options, enums).
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).unwrap_or_default()
}

/// Decodes CDR bytes (either endianness, read from the encapsulation header).
pub fn decode<M: RosMessage>(bytes: &[u8]) -> Result<M, cdr::Error> {
    cdr::deserialize_from::<_, M, _>(bytes, cdr::Bounded(bytes.len() as u64))
}

/// `builtin_interfaces/Time`: seconds and nanoseconds since the epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, `< 1e9`.
    pub nanosec: u32,
}

impl Time {
    /// The stamp as nanoseconds since the epoch.
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// A stamp from nanoseconds since the epoch (saturating outside the i32 seconds range).
    pub fn from_nanos(t_ns: i64) -> Self {
        let sec = t_ns.div_euclid(1_000_000_000);
        let nanosec = t_ns.rem_euclid(1_000_000_000) as u32;
        Self {
            sec: sec.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
            nanosec,
        }
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Acquisition time of the data.
    pub stamp: Time,
    /// Frame the data is expressed in.
    pub frame_id: String,
}

/// `geometry_msgs/Vector3` (also `Point`: same layout).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/Quaternion`, in ROS order `(x, y, z, w)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w (scalar).
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position, m.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/PoseWithCovariance`: covariance row-major over (x, y, z, rot x, rot y, rot z).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// 6x6 covariance, row-major; m² and rad².
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

/// `geometry_msgs/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: Vector3,
    /// Angular velocity, rad/s.
    pub angular: Vector3,
}

/// `geometry_msgs/TwistWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// 6x6 covariance, row-major.
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        Self {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `nav_msgs/Odometry`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and parent (world) frame.
    pub header: Header,
    /// The moving frame (the IMU for OpenVINS' `odomimu`).
    pub child_frame_id: String,
    /// Pose of the child in the parent, with covariance.
    pub pose: PoseWithCovariance,
    /// Twist of the child, in the child frame.
    pub twist: TwistWithCovariance,
}

/// `sensor_msgs/Imu`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Imu {
    /// Stamp and IMU frame.
    pub header: Header,
    /// Orientation estimate (unused here: covariance[0] = -1).
    pub orientation: Quaternion,
    /// Orientation covariance, row-major.
    pub orientation_covariance: [f64; 9],
    /// Angular velocity in the IMU frame, rad/s.
    pub angular_velocity: Vector3,
    /// Angular velocity covariance.
    pub angular_velocity_covariance: [f64; 9],
    /// Specific force in the IMU frame, m/s² (includes gravity's reaction: +9.81 up at rest).
    pub linear_acceleration: Vector3,
    /// Linear acceleration covariance.
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp (exposure time) and camera optical frame.
    pub header: Header,
    /// Encoding, e.g. `jpeg`.
    pub format: String,
    /// The encoded image.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Left edge, px.
    pub x_offset: u32,
    /// Top edge, px.
    pub y_offset: u32,
    /// Height, px.
    pub height: u32,
    /// Width, px.
    pub width: u32,
    /// Whether the ROI is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/CameraInfo`: pinhole intrinsics and distortion of the camera.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and optical frame.
    pub header: Header,
    /// Image height, px.
    pub height: u32,
    /// Image width, px.
    pub width: u32,
    /// `plumb_bob` (k1, k2, p1, p2, k3) or `rational_polynomial`.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsics `[fx 0 cx; 0 fy cy; 0 0 1]`, row-major, px.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection matrix 3x4, row-major.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

/// `geometry_msgs/Transform`: translation (m) and rotation of the child in the parent.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    /// Translation, m.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`: `header.frame_id` ← `child_frame_id`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// `parent_from_child`.
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

macro_rules! concat_schema {
    ($head:expr $(, $dep:ident)*) => {
        concat!($head $(, "================================================================================\nMSG: ", $dep!())*)
    };
}

macro_rules! header_msg {
    () => {
        "std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    };
}
macro_rules! time_msg {
    () => {
        "builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    };
}
macro_rules! quaternion_msg {
    () => {
        "geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
    };
}
macro_rules! vector3_msg {
    () => {
        "geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    };
}
macro_rules! point_msg {
    () => {
        "geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    };
}
macro_rules! roi_msg { () => { "sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n" }; }
macro_rules! pose_cov_msg {
    () => {
        "geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n"
    };
}
macro_rules! pose_msg {
    () => {
        "geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    };
}
macro_rules! twist_cov_msg {
    () => {
        "geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n"
    };
}
macro_rules! twist_msg {
    () => {
        "geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
    };
}
macro_rules! transform_stamped_msg { () => { "geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n" }; }
macro_rules! transform_msg { () => { "geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n" }; }

impl RosMessage for CompressedImage {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CompressedImage";
    const SCHEMA: &'static str = concat_schema!(
        "std_msgs/Header header\nstring format\nuint8[] data\n",
        header_msg,
        time_msg
    );
}

impl RosMessage for CameraInfo {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CameraInfo";
    const SCHEMA: &'static str = concat_schema!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
        header_msg,
        time_msg,
        roi_msg
    );
}

impl RosMessage for Imu {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/Imu";
    const SCHEMA: &'static str = concat_schema!(
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
        header_msg,
        time_msg,
        quaternion_msg,
        vector3_msg
    );
}

impl RosMessage for Odometry {
    const TYPE_NAME: &'static str = "nav_msgs/msg/Odometry";
    const SCHEMA: &'static str = concat_schema!(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        header_msg,
        time_msg,
        pose_cov_msg,
        pose_msg,
        point_msg,
        quaternion_msg,
        twist_cov_msg,
        twist_msg,
        vector3_msg
    );
}

impl RosMessage for TfMessage {
    const TYPE_NAME: &'static str = "tf2_msgs/msg/TFMessage";
    const SCHEMA: &'static str = concat_schema!(
        "geometry_msgs/TransformStamped[] transforms\n",
        transform_stamped_msg,
        header_msg,
        time_msg,
        transform_msg,
        vector3_msg,
        quaternion_msg
    );
}

/// The separator line between definitions in a `ros2msg` schema.
pub const SCHEMA_SEPARATOR: &str =
    "================================================================================\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_round_trips_nanos() {
        for t in [0_i64, 1, 999_999_999, 1_765_526_400_007_000_000, -1] {
            assert_eq!(Time::from_nanos(t).as_nanos(), t);
        }
    }

    #[test]
    fn cdr_layout_matches_ros2() {
        // Header { stamp {1, 2}, "ab" }: encapsulation 00 01 00 00, i32 1, u32 2, u32 len 3,
        // "ab\0", then CompressedImage.format: pad to 4, len 5 "jpeg\0", data len 2.
        let msg = CompressedImage {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "ab".into(),
            },
            format: "jpeg".into(),
            data: vec![0xff, 0xd8],
        };
        let bytes = encode(&msg);
        let expect: Vec<u8> = [
            &[0u8, 1, 0, 0][..],
            &1i32.to_le_bytes(),
            &2u32.to_le_bytes(),
            &3u32.to_le_bytes(),
            b"ab\0",
            &[0],
            &5u32.to_le_bytes(),
            b"jpeg\0",
            &[0, 0, 0],
            &2u32.to_le_bytes(),
            &[0xff, 0xd8],
        ]
        .concat();
        assert_eq!(bytes, expect);
        assert_eq!(decode::<CompressedImage>(&bytes).unwrap(), msg);
    }

    #[test]
    fn f64_fields_align_to_8_after_header() {
        // Odometry: header (stamp 8 bytes, frame_id "w" → 4 + 2 bytes = 14), child "c" (4+2 =
        // 20), then the first f64 aligned to 24 (relative to the end of the encapsulation).
        let msg = Odometry {
            header: Header {
                stamp: Time::default(),
                frame_id: "w".into(),
            },
            child_frame_id: "c".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Vector3 {
                        x: 1.5,
                        y: 0.0,
                        z: 0.0,
                    },
                    ..Default::default()
                },
                covariance: [0.0; 36],
            },
            twist: TwistWithCovariance::default(),
        };
        let bytes = encode(&msg);
        assert_eq!(&bytes[4 + 24..4 + 32], &1.5f64.to_le_bytes());
        assert_eq!(decode::<Odometry>(&bytes).unwrap(), msg);
        // 24 + 7 * 8 (pose) + 36 * 8 + 6 * 8 + 36 * 8
        assert_eq!(bytes.len(), 4 + 24 + 56 + 288 + 48 + 288);
    }

    #[test]
    fn schemas_name_their_dependencies() {
        assert!(Odometry::SCHEMA.contains("MSG: geometry_msgs/TwistWithCovariance\n"));
        assert!(TfMessage::SCHEMA.starts_with("geometry_msgs/TransformStamped[] transforms\n"));
        assert_eq!(CompressedImage::SCHEMA.matches(SCHEMA_SEPARATOR).count(), 2);
    }

    #[test]
    fn truncated_bytes_fail_cleanly() {
        let bytes = encode(&Imu::default());
        for cut in [0, 3, 4, 10, bytes.len() - 1] {
            assert!(decode::<Imu>(&bytes[..cut]).is_err(), "cut at {cut}");
        }
    }
}
