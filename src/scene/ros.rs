//! The ROS 2 messages a scene file carries, CDR-encoded, with their `ros2msg` schema texts
//! (the concatenated definitions `ros2 bag record` writes, so other tools decode them).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    #[serde(deserialize_with = "cdr_string")]
    pub frame_id: String,
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    #[serde(deserialize_with = "cdr_string")]
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "serde_bytes_vec")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    #[serde(deserialize_with = "cdr_string")]
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    /// The pinhole intrinsics (`k`); None for a zero size or a non-positive focal length.
    pub fn intrinsics(&self) -> Option<super::Intrinsics> {
        let k = super::Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.k[0] as f32,
            fy: self.k[4] as f32,
            cx: self.k[2] as f32,
            cy: self.k[5] as f32,
        };
        (k.fx > 0.0 && k.fy > 0.0 && k.width > 0 && k.height > 0).then_some(k)
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    #[serde(deserialize_with = "cdr_string")]
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// CDR: a `uint8[]` is a u32 length then the bytes; written as one block, read as a sequence.
/// (`cdr` reads a block by allocating and zeroing its claimed length, up to 4 GiB, before
/// checking it against the message: found by the `bag` fuzz target. A sequence grows only as
/// its bytes are really there.)
pub mod serde_bytes_vec {
    use serde::de::{Deserializer, SeqAccess, Visitor};
    use serde::ser::Serializer;

    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(v)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte sequence")
            }
            fn visit_bytes<E>(self, v: &[u8]) -> Result<Vec<u8>, E> {
                Ok(v.to_vec())
            }
            fn visit_byte_buf<E>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(v)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
                // The claimed length is only a hint: at most 1 MiB up front.
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
                while let Some(b) = seq.next_element()? {
                    out.push(b);
                }
                Ok(out)
            }
        }
        d.deserialize_seq(V)
    }
}

/// A CDR `string` read as its byte sequence (the same layout: a u32 length counting the NUL,
/// then the bytes and the NUL), for the reason in [`serde_bytes_vec`].
pub fn cdr_string<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    let mut bytes = serde_bytes_vec::deserialize(d)?;
    if bytes.last() == Some(&0) {
        bytes.pop();
    }
    String::from_utf8(bytes).map_err(serde::de::Error::custom)
}

const SEP: &str =
    "================================================================================\n";

const HEADER_DEF: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const TIME_DEF: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

/// Schema name and `ros2msg` text of `sensor_msgs/msg/Image`.
pub fn image_schema() -> (&'static str, String) {
    (
        "sensor_msgs/msg/Image",
        format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n{SEP}{HEADER_DEF}{SEP}{TIME_DEF}"
        ),
    )
}

/// Schema name and `ros2msg` text of `sensor_msgs/msg/CameraInfo`.
pub fn camera_info_schema() -> (&'static str, String) {
    (
        "sensor_msgs/msg/CameraInfo",
        format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n{SEP}{HEADER_DEF}{SEP}{TIME_DEF}{SEP}MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
        ),
    )
}

/// Schema name and `ros2msg` text of `tf2_msgs/msg/TFMessage`.
pub fn tf_schema() -> (&'static str, String) {
    (
        "tf2_msgs/msg/TFMessage",
        format!(
            "geometry_msgs/TransformStamped[] transforms\n{SEP}MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform\n{SEP}{HEADER_DEF}{SEP}{TIME_DEF}{SEP}MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n{SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n{SEP}MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
        ),
    )
}

/// CDR-encodes a message (little-endian, with the 4-byte encapsulation header).
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, cdr::Error> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite)
}

/// Decodes a CDR message (either byte order).
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, cdr::Error> {
    // Bounded by the message size, so a corrupt length cannot ask for a huge allocation.
    cdr::deserialize_from(bytes, cdr::Bounded(bytes.len() as u64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_cdr_layout_matches_ros2() {
        let img = Image {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "cam".into(),
            },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: 2,
            data: vec![7, 9],
        };
        let bytes = encode(&img).unwrap();
        // Encapsulation (CDR_LE), sec, nanosec, "cam\0" with its length, ...
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(&bytes[4..8], &1i32.to_le_bytes());
        assert_eq!(&bytes[12..16], &4u32.to_le_bytes());
        assert_eq!(&bytes[16..20], b"cam\0");
        assert_eq!(&bytes[bytes.len() - 2..], &[7, 9]);
        let back: Image = decode(&bytes).unwrap();
        assert_eq!(back, img);
    }
}
