//! ROS 2 messages: structs ([`types`]), CDR encoding with the 4-byte encapsulation header,
//! and the `ros2msg` definition texts that MCAP schemas carry.
//!
//! The `.msg` files are the one source of truth for definitions: upstream ones live in
//! `src/msgs/defs/`, ff3d's own in `msg/msg/` (the colcon package `ff3d_msgs`).

pub mod definitions;
pub mod types;

pub use types::*;

use serde::{de::DeserializeOwned, Serialize};

/// A ROS 2 message type: serde for the wire, plus its package and name.
pub trait RosMessage: Serialize + DeserializeOwned + Clone + std::fmt::Debug + Default {
    const PACKAGE: &'static str;
    const NAME: &'static str;

    /// The ROS 2 type name, `pkg/msg/Name`, as rosbag2 and MCAP schemas use it.
    fn type_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }
    /// The full `ros2msg` definition: this type's `.msg`, then each dependency once.
    fn definition() -> String {
        definitions::full_definition(Self::PACKAGE, Self::NAME)
            .expect("every RosMessage has a definition file (checked by a test)")
    }
}

/// Errors of decoding untrusted CDR bytes.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    #[error("CDR payload of {0} bytes is shorter than the 4-byte encapsulation header")]
    TooShort(usize),
    #[error("unsupported CDR encapsulation {0:#06x} (only CDR_BE 0x0000 and CDR_LE 0x0001)")]
    Encapsulation(u16),
    #[error("malformed {type_name}: {source}")]
    Malformed { type_name: String, source: cdr_encoding::Error },
    #[error("malformed {type_name}: {extra} bytes left over after the message")]
    TrailingBytes { type_name: String, extra: usize },
    #[error("cannot encode {type_name}: {source}")]
    Encode { type_name: String, source: cdr_encoding::Error },
}

const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Serializes `msg` as CDR little-endian with the encapsulation header (an MCAP payload).
pub fn encode<T: RosMessage>(msg: &T) -> Vec<u8> {
    try_encode(msg).expect("ROS message structs always encode (no maps, no unsized sequences)")
}

/// Like [`encode`], returning the error instead (only a sequence over 4 G elements fails).
pub fn try_encode<T: RosMessage>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&CDR_LE);
    cdr_encoding::to_writer::<T, byteorder::LittleEndian, _>(&mut out, msg)
        .map_err(|source| CdrError::Encode { type_name: T::type_name(), source })?;
    Ok(out)
}

/// Decodes a CDR payload (with encapsulation header, either byte order). Lengths in the
/// payload are checked against the bytes present before anything is read, so hostile
/// input gives an error, never a panic or an oversized allocation.
pub fn decode<T: RosMessage>(bytes: &[u8]) -> Result<T, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::TooShort(bytes.len()));
    }
    let kind = u16::from_be_bytes([bytes[0], bytes[1]]);
    let body = &bytes[4..];
    let result = match kind {
        0x0001 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        0x0000 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        other => return Err(CdrError::Encapsulation(other)),
    };
    let (msg, used) = result.map_err(|source| CdrError::Malformed { type_name: T::type_name(), source })?;
    // Writers pad the payload to a multiple of 4; more than that is not this type.
    let extra = body.len() - used;
    if extra > 3 {
        return Err(CdrError::TrailingBytes { type_name: T::type_name(), extra });
    }
    Ok(msg)
}

/// Calls `$mac!(RustType)` for every message type ff3d knows, so one list drives dynamic
/// decoding, the definition checks and the fuzz tests.
#[macro_export]
macro_rules! for_each_message_type {
    ($mac:ident) => {
        $mac!(Time); $mac!(Duration); $mac!(Header); $mac!(ColorRGBA);
        $mac!(PointField); $mac!(PointCloud2); $mac!(Image); $mac!(CompressedImage);
        $mac!(RegionOfInterest); $mac!(CameraInfo);
        $mac!(Point); $mac!(Vector3); $mac!(Quaternion); $mac!(Pose); $mac!(PoseStamped);
        $mac!(Transform); $mac!(TransformStamped); $mac!(PoseWithCovariance);
        $mac!(TFMessage);
        $mac!(Detection3DArray); $mac!(Detection3D); $mac!(ObjectHypothesisWithPose);
        $mac!(ObjectHypothesis); $mac!(BoundingBox3D);
        $mac!(Marker); $mac!(MarkerArray); $mac!(UVCoordinate); $mac!(MeshFile);
        $mac!(KeyValue); $mac!(DiagnosticStatus); $mac!(DiagnosticArray);
        $mac!(Log);
        $mac!(Fruit); $mac!(FruitArray); $mac!(NextBestView);
    };
}

/// `pkg/msg/Name` for either `pkg/msg/Name` or the ROS 1 style `pkg/Name` some tools write.
pub fn canonical_type_name(type_name: &str) -> String {
    match type_name.split('/').collect::<Vec<_>>()[..] {
        [pkg, name] => format!("{pkg}/msg/{name}"),
        _ => type_name.to_string(),
    }
}

/// Every known ROS 2 type name (`pkg/msg/Name`).
pub fn known_type_names() -> Vec<String> {
    let mut names = Vec::new();
    macro_rules! push {
        ($t:ident) => {
            names.push(<$t as RosMessage>::type_name());
        };
    }
    for_each_message_type!(push);
    names
}

/// Decodes a payload of the named type into JSON (for `ff3d info --dump` and the interop
/// check). `Ok(None)` for a type ff3d does not know.
pub fn decode_to_json(type_name: &str, bytes: &[u8]) -> Result<Option<serde_json::Value>, CdrError> {
    let type_name = canonical_type_name(type_name);
    let type_name = type_name.as_str();
    macro_rules! try_type {
        ($t:ident) => {
            if type_name == <$t as RosMessage>::type_name() {
                let msg: $t = decode(bytes)?;
                return Ok(Some(serde_json::to_value(&msg).expect("message structs map to JSON")));
            }
        };
    }
    for_each_message_type!(try_type);
    Ok(None)
}
