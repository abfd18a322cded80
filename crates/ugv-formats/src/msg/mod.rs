//! Payload decoding: ROS1 serialization and ROS2 CDR, driven by the message definitions logs
//! carry (or built-in ones), plus typed fast paths for common sensor messages.
//!
//! - [`MessageCodec::new`] builds a dynamic decoder once per [`Connection`](crate::Connection);
//!   [`MessageCodec::decode`] turns each payload into a [`Value`] tree.
//! - [`TypedKind::of`] says whether a connection may take a typed fast path, and
//!   [`decode_typed`] decodes straight into structs such as [`Image`] or [`VelodyneScan`],
//!   borrowing byte arrays from the payload.

mod builtin;
mod codec;
mod cursor;
mod decode;
mod definition;
mod encode;
mod idl;
mod kind;
mod md5;
mod ros1defs;
#[cfg(test)]
mod testutil;
mod typed;
mod value;

pub use builtin::{builtin_definition, builtin_types};
pub use codec::MessageCodec;
pub use cursor::Flavor;
pub use decode::decode_dynamic;
pub use definition::{
    normalize_type_name, parse_definition, ArrayKind, Constant, Field, FieldType, Primitive,
    Registry, Schema, MAX_NESTING,
};
pub use encode::*;
pub use kind::TypedKind;
pub use md5::ros1_md5sum;
pub use ros1defs::{ros1_definition, Ros1Definition};
pub use typed::{
    decode_leading_header, decode_typed, CameraInfo, CompressedImage, Header, Image, Imu,
    NavSatFix, Odometry, PointCloud2, PointField, Pose, PoseStamped, PoseWithCovarianceStamped,
    Quaternion, TfMessage, TransformStamped, Twist, TwistStamped, Typed, Vector3, VelodynePacket,
    VelodyneScan,
};
pub use value::{Struct, Value};
