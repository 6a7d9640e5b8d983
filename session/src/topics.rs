//! The rig's two nodes and the topics each records (DESIGN.md §5).

use serde::{Deserialize, Serialize};

/// One camera+IMU node of the capture rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Node {
    /// The chest camera: global context; its VIO world `W_c` is the session's common frame.
    Chest,
    /// The hand camera-gripper: local interaction.
    Hand,
}

impl Node {
    /// Both nodes, chest first.
    pub const ALL: [Node; 2] = [Node::Chest, Node::Hand];

    /// The name used in topics and frame ids: `chest` or `hand`.
    pub fn name(self) -> &'static str {
        match self {
            Node::Chest => "chest",
            Node::Hand => "hand",
        }
    }
}

impl std::fmt::Display for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Topic names, with `{node}` standing for `chest` or `hand`. The defaults are the rig's
/// (DESIGN.md §5); a rig TOML may rename any of them under `[topics]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TopicNames {
    /// JPEG images, `sensor_msgs/msg/CompressedImage`, 30 Hz. Default
    /// `/{node}/camera/color/image_raw/compressed`.
    pub image: String,
    /// Intrinsics, `sensor_msgs/msg/CameraInfo`. Default `/{node}/camera/color/camera_info`.
    pub camera_info: String,
    /// IMU, `sensor_msgs/msg/Imu`, 200 Hz. Default `/{node}/camera/imu`.
    pub imu: String,
    /// VIO output, `nav_msgs/msg/Odometry` (IMU pose in the node's VIO world). Default
    /// `/{node}/ov_msckf/odomimu`.
    pub odometry: String,
    /// Camera-to-IMU extrinsics, `tf2_msgs/msg/TFMessage`. Default `/tf_static`.
    pub tf_static: String,
}

impl Default for TopicNames {
    fn default() -> Self {
        Self {
            image: "/{node}/camera/color/image_raw/compressed".into(),
            camera_info: "/{node}/camera/color/camera_info".into(),
            imu: "/{node}/camera/imu".into(),
            odometry: "/{node}/ov_msckf/odomimu".into(),
            tf_static: "/tf_static".into(),
        }
    }
}

/// What a topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stream {
    /// Compressed images of a node.
    Image(Node),
    /// Camera intrinsics of a node.
    CameraInfo(Node),
    /// IMU samples of a node.
    Imu(Node),
    /// VIO odometry of a node.
    Odometry(Node),
    /// Static transforms.
    TfStatic,
}

impl Stream {
    /// Every stream a session must carry.
    pub fn all() -> impl Iterator<Item = Stream> {
        Node::ALL
            .into_iter()
            .flat_map(|n| {
                [
                    Stream::Image(n),
                    Stream::CameraInfo(n),
                    Stream::Imu(n),
                    Stream::Odometry(n),
                ]
            })
            .chain([Stream::TfStatic])
    }

    /// The ROS type its topic must have.
    pub fn type_name(self) -> &'static str {
        use crate::msgs::RosMessage;
        match self {
            Stream::Image(_) => crate::msgs::CompressedImage::TYPE_NAME,
            Stream::CameraInfo(_) => crate::msgs::CameraInfo::TYPE_NAME,
            Stream::Imu(_) => crate::msgs::Imu::TYPE_NAME,
            Stream::Odometry(_) => crate::msgs::Odometry::TYPE_NAME,
            Stream::TfStatic => crate::msgs::TfMessage::TYPE_NAME,
        }
    }
}

impl TopicNames {
    /// The topic of a stream, with `{node}` filled in.
    pub fn topic(&self, stream: Stream) -> String {
        let (template, node) = match stream {
            Stream::Image(n) => (&self.image, Some(n)),
            Stream::CameraInfo(n) => (&self.camera_info, Some(n)),
            Stream::Imu(n) => (&self.imu, Some(n)),
            Stream::Odometry(n) => (&self.odometry, Some(n)),
            Stream::TfStatic => (&self.tf_static, None),
        };
        match node {
            Some(n) => template.replace("{node}", n.name()),
            None => template.clone(),
        }
    }

    /// The stream a topic carries, if it is one of the session's.
    pub fn stream_of(&self, topic: &str) -> Option<Stream> {
        Stream::all().find(|&s| self.topic(s) == topic)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_topics_match_the_design() {
        let t = TopicNames::default();
        assert_eq!(
            t.topic(Stream::Image(Node::Hand)),
            "/hand/camera/color/image_raw/compressed"
        );
        assert_eq!(
            t.topic(Stream::Odometry(Node::Chest)),
            "/chest/ov_msckf/odomimu"
        );
        assert_eq!(
            t.stream_of("/chest/camera/imu"),
            Some(Stream::Imu(Node::Chest))
        );
        assert_eq!(t.stream_of("/tf_static"), Some(Stream::TfStatic));
        assert_eq!(t.stream_of("/other"), None);
        assert_eq!(Stream::all().count(), 9);
    }

    #[test]
    fn renamed_topics_from_toml() {
        let t: TopicNames = toml::from_str("odometry = \"/{node}/vio/odom\"").unwrap();
        assert_eq!(t.topic(Stream::Odometry(Node::Hand)), "/hand/vio/odom");
        assert_eq!(t.imu, TopicNames::default().imu);
        assert!(toml::from_str::<TopicNames>("odom = \"x\"").is_err());
    }
}
