//! Typed fast paths: common sensor messages decoded straight into structs, byte arrays
//! borrowed from the message, no value tree. One code path serves ROS1 and CDR; the cursor's
//! flavor handles alignment, the ROS1 `Header.seq` and the two time layouts.

use super::cursor::{Cursor, R};
use super::kind::TypedKind;
use crate::error::Result;
use crate::types::Encoding;

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// ROS1 sequence number; ROS2 headers have none.
    pub seq: Option<u32>,
    /// Header stamp, ns since epoch (negative stamps are legal in ROS2).
    pub stamp_ns: i64,
    /// Coordinate frame.
    pub frame_id: String,
}

/// `geometry_msgs/Vector3` (also used for `geometry_msgs/Point`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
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

/// `geometry_msgs/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Position.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Linear velocity.
    pub linear: Vector3,
    /// Angular velocity.
    pub angular: Vector3,
}

/// `sensor_msgs/Image`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Image<'a> {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `mono16`, ...).
    pub encoding: String,
    /// Non-zero when pixel data is big endian.
    pub is_bigendian: u8,
    /// Row length in bytes.
    pub step: u32,
    /// Pixel data, borrowed.
    pub data: &'a [u8],
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CompressedImage<'a> {
    /// Header.
    pub header: Header,
    /// `jpeg`, `png`, ...
    pub format: String,
    /// Compressed bytes, borrowed.
    pub data: &'a [u8],
}

/// `sensor_msgs/PointField`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PointField {
    /// Field name.
    pub name: String,
    /// Byte offset within a point.
    pub offset: u32,
    /// Datatype constant (1 = INT8 ... 8 = FLOAT64).
    pub datatype: u8,
    /// Elements per point.
    pub count: u32,
}

/// `sensor_msgs/PointCloud2`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud2<'a> {
    /// Header.
    pub header: Header,
    /// Rows (1 for unordered clouds).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// Point layout.
    pub fields: Vec<PointField>,
    /// Byte order of `data`.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// Point data, borrowed.
    pub data: &'a [u8],
    /// True when no point is invalid.
    pub is_dense: bool,
}

/// `sensor_msgs/Imu`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Imu {
    /// Header.
    pub header: Header,
    /// Orientation.
    pub orientation: Quaternion,
    /// Row-major 3x3.
    pub orientation_covariance: [f64; 9],
    /// rad/s.
    pub angular_velocity: Vector3,
    /// Row-major 3x3.
    pub angular_velocity_covariance: [f64; 9],
    /// m/s².
    pub linear_acceleration: Vector3,
    /// Row-major 3x3.
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/CameraInfo` (the region of interest is read and dropped).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraInfo {
    /// Header.
    pub header: Header,
    /// Image rows.
    pub height: u32,
    /// Image columns.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, ...
    pub distortion_model: String,
    /// Distortion coefficients (ROS1 `D`).
    pub d: Vec<f64>,
    /// Intrinsics, row-major 3x3 (ROS1 `K`).
    pub k: [f64; 9],
    /// Rectification rotation, row-major 3x3 (ROS1 `R`).
    pub r: [f64; 9],
    /// Projection, row-major 3x4 (ROS1 `P`).
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
}

/// `sensor_msgs/NavSatFix` with its `NavSatStatus` flattened.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NavSatFix {
    /// Header.
    pub header: Header,
    /// Fix status (-1 no fix ... 2 GBAS fix).
    pub status: i8,
    /// Service bits (GPS 1, GLONASS 2, COMPASS 4, GALILEO 8).
    pub service: u16,
    /// Degrees.
    pub latitude: f64,
    /// Degrees.
    pub longitude: f64,
    /// Metres above the WGS84 ellipsoid.
    pub altitude: f64,
    /// ENU, row-major 3x3, m².
    pub position_covariance: [f64; 9],
    /// Covariance type constant.
    pub position_covariance_type: u8,
}

/// `velodyne_msgs/VelodynePacket`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct VelodynePacket<'a> {
    /// Packet stamp, ns since epoch.
    pub stamp_ns: i64,
    /// The 1206-byte packet, borrowed.
    pub data: &'a [u8],
}

/// `velodyne_msgs/VelodyneScan`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct VelodyneScan<'a> {
    /// Header.
    pub header: Header,
    /// Raw packets of one revolution.
    pub packets: Vec<VelodynePacket<'a>>,
}

/// `nav_msgs/Odometry`.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// Header; the pose is in `header.frame_id`.
    pub header: Header,
    /// Frame of the twist.
    pub child_frame_id: String,
    /// Pose.
    pub pose: Pose,
    /// Row-major 6x6.
    pub pose_covariance: [f64; 36],
    /// Twist.
    pub twist: Twist,
    /// Row-major 6x6.
    pub twist_covariance: [f64; 36],
}

impl Default for Odometry {
    fn default() -> Self {
        Odometry {
            header: Header::default(),
            child_frame_id: String::new(),
            pose: Pose::default(),
            pose_covariance: [0.0; 36],
            twist: Twist::default(),
            twist_covariance: [0.0; 36],
        }
    }
}

/// `geometry_msgs/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Pose.
    pub pose: Pose,
}

/// `geometry_msgs/PoseWithCovarianceStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseWithCovarianceStamped {
    /// Header.
    pub header: Header,
    /// Pose.
    pub pose: Pose,
    /// Row-major 6x6.
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovarianceStamped {
    fn default() -> Self {
        PoseWithCovarianceStamped {
            header: Header::default(),
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `geometry_msgs/TwistStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TwistStamped {
    /// Header.
    pub header: Header,
    /// Twist.
    pub twist: Twist,
}

/// `geometry_msgs/TransformStamped` with its `Transform` flattened.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    /// Header; the parent frame is `header.frame_id`.
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// Translation.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `tf2_msgs/TFMessage` (also ROS1 `tf/tfMessage`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    /// Transforms.
    pub transforms: Vec<TransformStamped>,
}

/// A message decoded by a typed fast path.
// Boxing the covariance-heavy variants would add an allocation per message on the hot
// path; a Typed lives briefly on the stack, so its size is the cheaper cost.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Typed<'a> {
    /// `sensor_msgs/Image`.
    Image(Image<'a>),
    /// `sensor_msgs/CompressedImage`.
    CompressedImage(CompressedImage<'a>),
    /// `sensor_msgs/PointCloud2`.
    PointCloud2(PointCloud2<'a>),
    /// `sensor_msgs/Imu`.
    Imu(Imu),
    /// `sensor_msgs/CameraInfo`.
    CameraInfo(CameraInfo),
    /// `sensor_msgs/NavSatFix`.
    NavSatFix(NavSatFix),
    /// `velodyne_msgs/VelodyneScan`.
    VelodyneScan(VelodyneScan<'a>),
    /// `nav_msgs/Odometry`.
    Odometry(Odometry),
    /// `geometry_msgs/PoseStamped`.
    PoseStamped(PoseStamped),
    /// `geometry_msgs/PoseWithCovarianceStamped`.
    PoseWithCovarianceStamped(PoseWithCovarianceStamped),
    /// `geometry_msgs/Twist`.
    Twist(Twist),
    /// `geometry_msgs/TwistStamped`.
    TwistStamped(TwistStamped),
    /// `tf2_msgs/TFMessage`.
    Tf(TfMessage),
    /// `std_msgs/Float32`.
    Float32(f32),
    /// `std_msgs/Float64`.
    Float64(f64),
}

impl Typed<'_> {
    /// Which fast path produced this.
    pub fn kind(&self) -> TypedKind {
        match self {
            Typed::Image(_) => TypedKind::Image,
            Typed::CompressedImage(_) => TypedKind::CompressedImage,
            Typed::PointCloud2(_) => TypedKind::PointCloud2,
            Typed::Imu(_) => TypedKind::Imu,
            Typed::CameraInfo(_) => TypedKind::CameraInfo,
            Typed::NavSatFix(_) => TypedKind::NavSatFix,
            Typed::VelodyneScan(_) => TypedKind::VelodyneScan,
            Typed::Odometry(_) => TypedKind::Odometry,
            Typed::PoseStamped(_) => TypedKind::PoseStamped,
            Typed::PoseWithCovarianceStamped(_) => TypedKind::PoseWithCovarianceStamped,
            Typed::Twist(_) => TypedKind::Twist,
            Typed::TwistStamped(_) => TypedKind::TwistStamped,
            Typed::Tf(_) => TypedKind::Tf,
            Typed::Float32(_) => TypedKind::Float32,
            Typed::Float64(_) => TypedKind::Float64,
        }
    }

    /// The message header, for the types that have one.
    pub fn header(&self) -> Option<&Header> {
        match self {
            Typed::Image(m) => Some(&m.header),
            Typed::CompressedImage(m) => Some(&m.header),
            Typed::PointCloud2(m) => Some(&m.header),
            Typed::Imu(m) => Some(&m.header),
            Typed::CameraInfo(m) => Some(&m.header),
            Typed::NavSatFix(m) => Some(&m.header),
            Typed::VelodyneScan(m) => Some(&m.header),
            Typed::Odometry(m) => Some(&m.header),
            Typed::PoseStamped(m) => Some(&m.header),
            Typed::PoseWithCovarianceStamped(m) => Some(&m.header),
            Typed::TwistStamped(m) => Some(&m.header),
            Typed::Twist(_) | Typed::Tf(_) | Typed::Float32(_) | Typed::Float64(_) => None,
        }
    }
}

/// Decodes the `std_msgs/Header` a message starts with (for types without a typed fast path
/// whose definition's first field is the header: their stamp is still indexed).
pub fn decode_leading_header(encoding: Encoding, data: &[u8]) -> Result<Header> {
    Cursor::new(encoding, data)
        .and_then(|mut c| header(&mut c))
        .map_err(|f| f.into_error("std_msgs/Header"))
}

/// Decodes `data` as `kind` in `encoding` (ROS1 or CDR; anything else is an error).
/// Trailing bytes after the last field are ignored, as CDR writers may pad.
pub fn decode_typed<'a>(kind: TypedKind, encoding: Encoding, data: &'a [u8]) -> Result<Typed<'a>> {
    let run = |c: &mut Cursor<'a>| -> R<Typed<'a>> {
        Ok(match kind {
            TypedKind::Image => Typed::Image(image(c)?),
            TypedKind::CompressedImage => Typed::CompressedImage(CompressedImage {
                header: header(c)?,
                format: c.string_owned()?,
                data: c.byte_seq("uint8[] data")?,
            }),
            TypedKind::PointCloud2 => Typed::PointCloud2(point_cloud2(c)?),
            TypedKind::Imu => Typed::Imu(Imu {
                header: header(c)?,
                orientation: quaternion(c)?,
                orientation_covariance: c.f64_array()?,
                angular_velocity: vector3(c)?,
                angular_velocity_covariance: c.f64_array()?,
                linear_acceleration: vector3(c)?,
                linear_acceleration_covariance: c.f64_array()?,
            }),
            TypedKind::CameraInfo => Typed::CameraInfo(camera_info(c)?),
            TypedKind::NavSatFix => Typed::NavSatFix(NavSatFix {
                header: header(c)?,
                status: c.i8()?,
                service: c.u16()?,
                latitude: c.f64()?,
                longitude: c.f64()?,
                altitude: c.f64()?,
                position_covariance: c.f64_array()?,
                position_covariance_type: c.u8()?,
            }),
            TypedKind::VelodyneScan => Typed::VelodyneScan(velodyne_scan(c)?),
            TypedKind::Odometry => Typed::Odometry(Odometry {
                header: header(c)?,
                child_frame_id: c.string_owned()?,
                pose: pose(c)?,
                pose_covariance: c.f64_array()?,
                twist: twist(c)?,
                twist_covariance: c.f64_array()?,
            }),
            TypedKind::PoseStamped => Typed::PoseStamped(PoseStamped {
                header: header(c)?,
                pose: pose(c)?,
            }),
            TypedKind::PoseWithCovarianceStamped => {
                Typed::PoseWithCovarianceStamped(PoseWithCovarianceStamped {
                    header: header(c)?,
                    pose: pose(c)?,
                    covariance: c.f64_array()?,
                })
            }
            TypedKind::Twist => Typed::Twist(twist(c)?),
            TypedKind::TwistStamped => Typed::TwistStamped(TwistStamped {
                header: header(c)?,
                twist: twist(c)?,
            }),
            TypedKind::Tf => Typed::Tf(tf_message(c)?),
            TypedKind::Float32 => Typed::Float32(c.f32()?),
            TypedKind::Float64 => Typed::Float64(c.f64()?),
        })
    };
    Cursor::new(encoding, data)
        .and_then(|mut c| run(&mut c))
        .map_err(|f| f.into_error(kind.name()))
}

/// Fewest bytes a header occupies in either flavor (time + empty string).
const HEADER_MIN: usize = 12;

fn header(c: &mut Cursor<'_>) -> R<Header> {
    let seq = if c.is_ros1() { Some(c.u32()?) } else { None };
    Ok(Header {
        seq,
        stamp_ns: c.stamp_ns()?,
        frame_id: c.string_owned()?,
    })
}

#[inline]
fn vector3(c: &mut Cursor<'_>) -> R<Vector3> {
    let [x, y, z] = c.f64_array()?;
    Ok(Vector3 { x, y, z })
}

#[inline]
fn quaternion(c: &mut Cursor<'_>) -> R<Quaternion> {
    let [x, y, z, w] = c.f64_array()?;
    Ok(Quaternion { x, y, z, w })
}

fn pose(c: &mut Cursor<'_>) -> R<Pose> {
    Ok(Pose {
        position: vector3(c)?,
        orientation: quaternion(c)?,
    })
}

fn twist(c: &mut Cursor<'_>) -> R<Twist> {
    Ok(Twist {
        linear: vector3(c)?,
        angular: vector3(c)?,
    })
}

fn image<'a>(c: &mut Cursor<'a>) -> R<Image<'a>> {
    Ok(Image {
        header: header(c)?,
        height: c.u32()?,
        width: c.u32()?,
        encoding: c.string_owned()?,
        is_bigendian: c.u8()?,
        step: c.u32()?,
        data: c.byte_seq("uint8[] data")?,
    })
}

fn point_cloud2<'a>(c: &mut Cursor<'a>) -> R<PointCloud2<'a>> {
    let header = header(c)?;
    let height = c.u32()?;
    let width = c.u32()?;
    // name (4) + offset (4) + datatype (1) + count (4)
    let n = c.seq_len(13, "PointField[] fields")?;
    let mut fields = Vec::with_capacity(n);
    for _ in 0..n {
        fields.push(PointField {
            name: c.string_owned()?,
            offset: c.u32()?,
            datatype: c.u8()?,
            count: c.u32()?,
        });
    }
    Ok(PointCloud2 {
        header,
        height,
        width,
        fields,
        is_bigendian: c.bool()?,
        point_step: c.u32()?,
        row_step: c.u32()?,
        data: c.byte_seq("uint8[] data")?,
        is_dense: c.bool()?,
    })
}

fn camera_info(c: &mut Cursor<'_>) -> R<CameraInfo> {
    let info = CameraInfo {
        header: header(c)?,
        height: c.u32()?,
        width: c.u32()?,
        distortion_model: c.string_owned()?,
        d: c.f64_vec()?,
        k: c.f64_array()?,
        r: c.f64_array()?,
        p: c.f64_array()?,
        binning_x: c.u32()?,
        binning_y: c.u32()?,
    };
    // roi: x_offset, y_offset, height, width, do_rectify
    for _ in 0..4 {
        c.u32()?;
    }
    c.bool()?;
    Ok(info)
}

/// Wire size of one VelodynePacket's data.
const VELODYNE_PACKET_BYTES: usize = 1206;

fn velodyne_scan<'a>(c: &mut Cursor<'a>) -> R<VelodyneScan<'a>> {
    let header = header(c)?;
    let n = c.seq_len(8 + VELODYNE_PACKET_BYTES, "VelodynePacket[] packets")?;
    let mut packets = Vec::with_capacity(n);
    for _ in 0..n {
        packets.push(VelodynePacket {
            stamp_ns: c.stamp_ns()?,
            data: c.take(VELODYNE_PACKET_BYTES, "uint8[1206] data")?,
        });
    }
    Ok(VelodyneScan { header, packets })
}

fn tf_message(c: &mut Cursor<'_>) -> R<TfMessage> {
    // header + child_frame_id (4) + 7 f64
    let n = c.seq_len(HEADER_MIN + 4 + 56, "TransformStamped[] transforms")?;
    let mut transforms = Vec::with_capacity(n);
    for _ in 0..n {
        transforms.push(TransformStamped {
            header: header(c)?,
            child_frame_id: c.string_owned()?,
            translation: vector3(c)?,
            rotation: quaternion(c)?,
        });
    }
    Ok(TfMessage { transforms })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::testutil::{flavors, Writer};
    use crate::msg::{MessageCodec, Value};
    use proptest::prelude::*;

    const COV9: [f64; 9] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.5];

    fn cov36() -> [f64; 36] {
        std::array::from_fn(|i| i as f64 * 0.5 - 3.0)
    }

    /// A valid message of `kind` with distinctive values.
    fn sample(kind: TypedKind, w: &mut Writer) -> Vec<u8> {
        let quat = [0.1, -0.2, 0.3, 0.9];
        match kind {
            TypedKind::Image => {
                w.header(3, 10, 20, "cam")
                    .u32(2)
                    .u32(3)
                    .string("rgb8")
                    .u8(0)
                    .u32(9)
                    .bytes(&[7; 18]);
            }
            TypedKind::CompressedImage => {
                w.header(3, 10, 20, "cam")
                    .string("jpeg")
                    .bytes(&[0xff, 0xd8]);
            }
            TypedKind::PointCloud2 => {
                w.header(3, 10, 20, "lidar").u32(1).u32(2).u32(2);
                w.string("x")
                    .u32(0)
                    .u8(7)
                    .u32(1)
                    .string("intensity")
                    .u32(4)
                    .u8(7)
                    .u32(1);
                w.u8(0).u32(8).u32(16).bytes(&[1; 16]).u8(1);
            }
            TypedKind::Imu => {
                w.header(3, 10, 20, "imu")
                    .f64s(&quat)
                    .f64s(&COV9)
                    .f64s(&[1.0, 2.0, 3.0])
                    .f64s(&COV9);
                w.f64s(&[4.0, 5.0, 6.0]).f64s(&COV9);
            }
            TypedKind::CameraInfo => {
                w.header(3, 10, 20, "cam")
                    .u32(480)
                    .u32(640)
                    .string("plumb_bob");
                w.u32(5)
                    .f64s(&[0.1, 0.2, 0.3, 0.4, 0.5])
                    .f64s(&COV9)
                    .f64s(&COV9);
                w.f64s(&[1.0; 12])
                    .u32(1)
                    .u32(2)
                    .u32(0)
                    .u32(0)
                    .u32(0)
                    .u32(0)
                    .u8(0);
            }
            TypedKind::NavSatFix => {
                w.header(3, 10, 20, "gps")
                    .u8(0xff)
                    .u16(1)
                    .f64(48.1)
                    .f64(11.5)
                    .f64(520.0)
                    .f64s(&COV9)
                    .u8(2);
            }
            TypedKind::VelodyneScan => {
                w.header(3, 10, 20, "velodyne").u32(2);
                w.time(11, 1).u8(0); // odd length so the next packet needs CDR padding
                w.buf.extend_from_slice(&[0xaa; 1205]);
                w.time(12, 2);
                w.buf.extend_from_slice(&[0xbb; 1206]);
            }
            TypedKind::Odometry => {
                w.header(3, 10, 20, "odom")
                    .string("base_link")
                    .f64s(&[1.0, 2.0, 3.0])
                    .f64s(&quat);
                w.f64s(&cov36())
                    .f64s(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.1])
                    .f64s(&cov36());
            }
            TypedKind::PoseStamped => {
                w.header(3, 10, 20, "map")
                    .f64s(&[1.0, 2.0, 3.0])
                    .f64s(&quat);
            }
            TypedKind::PoseWithCovarianceStamped => {
                w.header(3, 10, 20, "map")
                    .f64s(&[1.0, 2.0, 3.0])
                    .f64s(&quat)
                    .f64s(&cov36());
            }
            TypedKind::Twist => {
                w.f64s(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
            }
            TypedKind::TwistStamped => {
                w.header(3, 10, 20, "base")
                    .f64s(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
            }
            TypedKind::Tf => {
                w.u32(2);
                w.header(1, 10, 20, "map")
                    .string("odom")
                    .f64s(&[1.0, 2.0, 3.0])
                    .f64s(&quat);
                w.header(2, 11, 21, "odom")
                    .string("")
                    .f64s(&[4.0, 5.0, 6.0])
                    .f64s(&quat);
            }
            TypedKind::Float32 => {
                w.f32(-1.5);
            }
            TypedKind::Float64 => {
                w.f64(2.5e300);
            }
        }
        w.done()
    }

    fn stamp(v: &Value, path: &str) -> i64 {
        v.path(path).and_then(Value::as_nanos).unwrap()
    }

    #[test]
    fn velodyne_scan_all_flavors_borrow_packets() {
        for (enc, new) in flavors() {
            let data = sample(TypedKind::VelodyneScan, &mut new());
            let Typed::VelodyneScan(scan) =
                decode_typed(TypedKind::VelodyneScan, enc, &data).unwrap()
            else {
                panic!()
            };
            let ros1 = enc == Encoding::Ros1;
            assert_eq!(scan.header.seq, ros1.then_some(3));
            assert_eq!(scan.header.stamp_ns, 10_000_000_020);
            assert_eq!(scan.header.frame_id, "velodyne");
            assert_eq!(scan.packets.len(), 2);
            assert_eq!(scan.packets[1].stamp_ns, 12_000_000_002);
            assert_eq!(scan.packets[0].data[1..], [0xaa; 1205]);
            assert_eq!(scan.packets[1].data, &[0xbb; 1206][..]);
            let lo = data.as_ptr() as usize;
            let p = scan.packets[1].data.as_ptr() as usize;
            assert!(
                p >= lo && p < lo + data.len(),
                "packet data must borrow the message"
            );
            let v = MessageCodec::builtin("velodyne_msgs/VelodyneScan", enc)
                .unwrap()
                .decode(&data)
                .unwrap();
            assert_eq!(stamp(&v, "packets.1.stamp"), 12_000_000_002);
            assert_eq!(
                v.path("packets.1.data").and_then(Value::as_bytes),
                Some(&[0xbb; 1206][..])
            );
        }
    }

    #[test]
    fn typed_matches_dynamic_headers_for_every_kind() {
        for (enc, new) in flavors() {
            for kind in TypedKind::ALL {
                let data = sample(kind, &mut new());
                let typed = decode_typed(kind, enc, &data)
                    .unwrap_or_else(|e| panic!("{kind:?} {enc:?}: {e}"));
                assert_eq!(typed.kind(), kind);
                let v = MessageCodec::builtin(kind.name(), enc)
                    .unwrap()
                    .decode(&data)
                    .unwrap();
                if let Some(h) = typed.header() {
                    assert_eq!(h.stamp_ns, stamp(&v, "header.stamp"), "{kind:?}");
                    assert_eq!(
                        Some(h.frame_id.as_str()),
                        v.path("header.frame_id").and_then(Value::as_str)
                    );
                    assert_eq!(
                        h.seq.map(u64::from),
                        v.path("header.seq").and_then(Value::as_u64)
                    );
                }
            }
        }
    }

    #[test]
    fn field_values_of_selected_kinds() {
        for (enc, new) in flavors() {
            let d = sample(TypedKind::PointCloud2, &mut new());
            let Ok(Typed::PointCloud2(pc)) = decode_typed(TypedKind::PointCloud2, enc, &d) else {
                panic!()
            };
            assert_eq!(
                (pc.height, pc.width, pc.point_step, pc.row_step),
                (1, 2, 8, 16)
            );
            assert_eq!(pc.fields[1].name, "intensity");
            assert_eq!(
                (
                    pc.fields[1].offset,
                    pc.fields[1].datatype,
                    pc.fields[1].count
                ),
                (4, 7, 1)
            );
            assert!(!pc.is_bigendian && pc.is_dense);
            assert_eq!(pc.data, &[1; 16][..]);

            let d = sample(TypedKind::CameraInfo, &mut new());
            let Ok(Typed::CameraInfo(ci)) = decode_typed(TypedKind::CameraInfo, enc, &d) else {
                panic!()
            };
            assert_eq!(ci.d, [0.1, 0.2, 0.3, 0.4, 0.5]);
            assert_eq!((ci.k, ci.r, ci.p), (COV9, COV9, [1.0; 12]));
            assert_eq!(
                (ci.binning_x, ci.binning_y, ci.distortion_model.as_str()),
                (1, 2, "plumb_bob")
            );

            let d = sample(TypedKind::NavSatFix, &mut new());
            let Ok(Typed::NavSatFix(f)) = decode_typed(TypedKind::NavSatFix, enc, &d) else {
                panic!()
            };
            assert_eq!(
                (f.status, f.service, f.latitude, f.position_covariance_type),
                (-1, 1, 48.1, 2)
            );

            let d = sample(TypedKind::Tf, &mut new());
            let Ok(Typed::Tf(tf)) = decode_typed(TypedKind::Tf, enc, &d) else {
                panic!()
            };
            assert_eq!(tf.transforms.len(), 2);
            assert_eq!(tf.transforms[1].child_frame_id, "");
            assert_eq!(
                tf.transforms[1].translation,
                Vector3 {
                    x: 4.0,
                    y: 5.0,
                    z: 6.0
                }
            );
            assert_eq!(tf.transforms[0].rotation.w, 0.9);

            let d = sample(TypedKind::Odometry, &mut new());
            let Ok(Typed::Odometry(o)) = decode_typed(TypedKind::Odometry, enc, &d) else {
                panic!()
            };
            assert_eq!(o.pose_covariance, cov36());
            assert_eq!(o.twist.angular.z, 0.1);
            assert_eq!(o.child_frame_id, "base_link");

            let d = sample(TypedKind::Float64, &mut new());
            assert_eq!(
                decode_typed(TypedKind::Float64, enc, &d).unwrap(),
                Typed::Float64(2.5e300)
            );
        }
    }

    #[test]
    fn raw_and_other_encodings_are_errors() {
        for enc in [Encoding::Raw, Encoding::Other] {
            let e = decode_typed(TypedKind::Float64, enc, &[0; 8])
                .unwrap_err()
                .to_string();
            assert!(e.contains("std_msgs/Float64"), "{e}");
        }
    }

    #[test]
    fn every_truncation_and_length_corruption_fails_cleanly() {
        for (enc, new) in flavors() {
            for kind in TypedKind::ALL {
                let data = sample(kind, &mut new());
                for len in 0..data.len() {
                    assert!(
                        decode_typed(kind, enc, &data[..len]).is_err(),
                        "{kind:?} {enc:?} prefix {len}"
                    );
                }
                for at in 0..data.len().saturating_sub(3) {
                    let mut bad = data.clone();
                    bad[at..at + 4].copy_from_slice(&[0xff, 0xff, 0xff, 0x7f]);
                    let _ = decode_typed(kind, enc, &bad);
                }
            }
        }
    }

    fn encodings() -> impl Strategy<Value = Encoding> {
        prop_oneof![Just(Encoding::Ros1), Just(Encoding::Cdr)]
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(data in proptest::collection::vec(any::<u8>(), 0..2048), enc in encodings()) {
            for kind in TypedKind::ALL {
                let _ = decode_typed(kind, enc, &data);
                let _ = MessageCodec::builtin(kind.name(), enc).unwrap().decode(&data);
            }
        }

        #[test]
        fn mutated_messages_never_panic(
            kind_i in 0usize..15,
            flavor in 0usize..3,
            edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
            cut in any::<prop::sample::Index>(),
        ) {
            let kind = TypedKind::ALL[kind_i];
            let (enc, new) = flavors()[flavor];
            let mut data = sample(kind, &mut new());
            for (i, b) in edits {
                let i = i.index(data.len());
                data[i] = b;
            }
            data.truncate(cut.index(data.len() + 1));
            let _ = decode_typed(kind, enc, &data);
            let _ = MessageCodec::builtin(kind.name(), enc).unwrap().decode(&data);
        }
    }
}
