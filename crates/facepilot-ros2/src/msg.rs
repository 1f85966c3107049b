//! The ROS 2 message types we speak, written once, field for field as their `.msg` files
//! (REP 103 units: metres, radians, seconds), with their CDR encoding: the 4-byte
//! encapsulation header (`00 01 00 00`, CDR little-endian), then the body by `cdr-encoding`.

use serde::de::{DeserializeOwned, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A message type: its ROS 2 name (`pkg/msg/Name`) and the RIHS01 hash of its type
/// description, which rmw_zenoh puts in every key expression.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// `pkg/msg/Name`.
    const NAME: &'static str;
    /// `RIHS01_…` (the hash `ros2 topic info -v` prints).
    const TYPE_HASH: &'static str;
}

/// Why a payload could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Shorter than the encapsulation header.
    #[error("CDR payload of {0} bytes: shorter than its 4-byte header")]
    Short(usize),
    /// An encapsulation we do not read (only plain CDR, either byte order).
    #[error("CDR encapsulation {0:#06x} is not plain CDR (0x0000 big-endian, 0x0001 little-endian)")]
    Encapsulation(u16),
    /// More bytes than the message and its end padding: not this type.
    #[error("{extra} bytes beyond a {ty}: another type on this topic?")]
    Trailing {
        /// The message type.
        ty: &'static str,
        /// Bytes left over.
        extra: usize,
    },
    /// The body does not hold the message.
    #[error("malformed {ty}: {source}")]
    Body {
        /// The message type.
        ty: &'static str,
        /// What the decoder said.
        source: cdr_encoding::Error,
    },
}

/// A message as ROS 2 puts it on the wire (CDR little-endian, with its header).
pub fn encode<M: RosMessage>(m: &M) -> Vec<u8> {
    let mut out = vec![0x00, 0x01, 0x00, 0x00];
    // Writing into a Vec cannot fail, and our types hold only what CDR can express.
    cdr_encoding::to_writer::<M, byteorder::LittleEndian, _>(&mut out, m).expect("CDR of a plain message");
    out
}

/// A message from the wire, either byte order.
pub fn decode<M: RosMessage>(bytes: &[u8]) -> Result<M, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::Short(bytes.len()));
    }
    let body = &bytes[4..];
    let read = match u16::from_be_bytes([bytes[0], bytes[1]]) {
        0x0001 => cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(body),
        0x0000 => cdr_encoding::from_bytes::<M, byteorder::BigEndian>(body),
        other => return Err(CdrError::Encapsulation(other)),
    };
    let (m, used) = read.map_err(|source| CdrError::Body { ty: M::NAME, source })?;
    // A writer may pad the end to 4 bytes; more than that is another type's sample.
    if body.len() - used.min(body.len()) > 3 {
        return Err(CdrError::Trailing { ty: M::NAME, extra: body.len() - used });
    }
    Ok(m)
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// From microseconds since the Unix epoch (our clocks).
    pub fn from_us(us: u64) -> Self {
        Self { sec: (us / 1_000_000) as i32, nanosec: (us % 1_000_000) as u32 * 1000 }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When the data was captured.
    pub stamp: Time,
    /// The frame it is expressed in.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`: velocity in the robot's frame (x forward m/s, z yaw rate rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

impl Twist {
    /// A ground robot's twist: forward speed and yaw rate.
    pub fn planar(linear: f64, angular: f64) -> Self {
        Self {
            linear: Vector3 { x: linear, ..Vector3::default() },
            angular: Vector3 { z: angular, ..Vector3::default() },
        }
    }

    /// Whether it asks for no motion at all.
    pub fn is_zero(&self) -> bool {
        *self == Self::default()
    }
}

/// `geometry_msgs/msg/TwistStamped` (what Jazzy's `diff_drive_controller` takes).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TwistStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The velocity.
    pub twist: Twist,
}

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

impl Quaternion {
    /// A rotation by `yaw` about z.
    pub fn from_yaw(yaw: f64) -> Self {
        Self { x: 0.0, y: 0.0, z: (yaw / 2.0).sin(), w: (yaw / 2.0).cos() }
    }

    /// The rotation's yaw (about z).
    pub fn yaw(&self) -> f64 {
        (2.0 * (self.w * self.z + self.x * self.y)).atan2(1.0 - 2.0 * (self.y * self.y + self.z * self.z))
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// A row-major 6×6 covariance (`float64[36]`: a fixed array, no length on the wire).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Self([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Six;
        impl<'de> Visitor<'de> for Six {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, slot) in c.iter_mut().enumerate() {
                    *slot = seq.next_element()?.ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, Six)
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Its uncertainty.
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The velocity.
    pub twist: Twist,
    /// Its uncertainty.
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`: pose in `header.frame_id` (odom), twist in `child_frame_id`
/// (base_link).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp, and the odom frame.
    pub header: Header,
    /// The body frame.
    pub child_frame_id: String,
    /// Where the robot is.
    pub pose: PoseWithCovariance,
    /// How it moves, in its own frame.
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    /// Translation.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp, and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Parent → child.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage` (on `/tf`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// The RIHS01 hashes of Jazzy's type descriptions (rosidl's hashing of the `.msg` files).
macro_rules! ros_message {
    ($ty:ty, $name:literal, $hash:literal) => {
        impl RosMessage for $ty {
            const NAME: &'static str = $name;
            const TYPE_HASH: &'static str = $hash;
        }
    };
}

ros_message!(
    Twist,
    "geometry_msgs/msg/Twist",
    "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
);
ros_message!(
    TwistStamped,
    "geometry_msgs/msg/TwistStamped",
    "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
);
ros_message!(
    StringMsg,
    "std_msgs/msg/String",
    "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
);
ros_message!(
    Odometry,
    "nav_msgs/msg/Odometry",
    "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
);
ros_message!(
    TfMessage,
    "tf2_msgs/msg/TFMessage",
    "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
);
