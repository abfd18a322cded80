//! ROS1 serialization of the typed messages, for writers of synthetic drives.
//!
//! The inverse of the typed fast paths in [`super::typed`]: little-endian primitives,
//! `uint32` length prefixes for strings and variable arrays, `time` as (sec, nsec).

use super::typed::{
    CameraInfo, CompressedImage, Header, Image, Imu, Odometry, Pose, PoseStamped, TfMessage, Twist,
    Vector3, VelodyneScan,
};

/// A growable ROS1 serialization buffer.
#[derive(Debug, Default, Clone)]
pub struct Ros1Encoder {
    /// The serialized bytes so far.
    pub buf: Vec<u8>,
}

impl Ros1Encoder {
    /// An empty encoder with room for `n` bytes.
    pub fn with_capacity(n: usize) -> Self {
        Ros1Encoder {
            buf: Vec::with_capacity(n),
        }
    }

    /// Clears the buffer, keeping its allocation.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// Appends a `uint8`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    /// Appends a `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// Appends a `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// Appends a `string` (length prefix, no terminator).
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32);
        self.buf.extend_from_slice(s.as_bytes());
        self
    }

    /// Appends a variable-length `uint8[]`.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
        self
    }

    /// Appends a ROS1 `time` from nanoseconds since the epoch (must be non-negative).
    pub fn time(&mut self, ns: i64) -> &mut Self {
        let ns = ns.max(0);
        self.u32((ns / 1_000_000_000) as u32);
        self.u32((ns % 1_000_000_000) as u32)
    }

    /// Appends fixed-size `float64[N]` values.
    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        for x in v {
            self.f64(*x);
        }
        self
    }

    /// Appends `std_msgs/Header` (seq defaults to 0).
    pub fn header(&mut self, h: &Header) -> &mut Self {
        self.u32(h.seq.unwrap_or(0));
        self.time(h.stamp_ns);
        self.string(&h.frame_id)
    }

    /// Appends `geometry_msgs/Vector3` (or `Point`).
    pub fn vector3(&mut self, v: &Vector3) -> &mut Self {
        self.f64(v.x).f64(v.y).f64(v.z)
    }

    /// Appends `geometry_msgs/Pose`.
    pub fn pose(&mut self, p: &Pose) -> &mut Self {
        self.vector3(&p.position);
        let q = p.orientation;
        self.f64(q.x).f64(q.y).f64(q.z).f64(q.w)
    }

    /// Appends `geometry_msgs/Twist`.
    pub fn twist(&mut self, t: &Twist) -> &mut Self {
        self.vector3(&t.linear).vector3(&t.angular)
    }
}

/// `geometry_msgs/Twist`.
pub fn encode_twist(e: &mut Ros1Encoder, t: &Twist) {
    e.twist(t);
}

/// `geometry_msgs/PoseStamped`.
pub fn encode_pose_stamped(e: &mut Ros1Encoder, m: &PoseStamped) {
    e.header(&m.header).pose(&m.pose);
}

/// `nav_msgs/Odometry`.
pub fn encode_odometry(e: &mut Ros1Encoder, m: &Odometry) {
    e.header(&m.header).string(&m.child_frame_id).pose(&m.pose);
    e.f64s(&m.pose_covariance).twist(&m.twist);
    e.f64s(&m.twist_covariance);
}

/// `sensor_msgs/Imu`.
pub fn encode_imu(e: &mut Ros1Encoder, m: &Imu) {
    let q = m.orientation;
    e.header(&m.header).f64(q.x).f64(q.y).f64(q.z).f64(q.w);
    e.f64s(&m.orientation_covariance);
    e.vector3(&m.angular_velocity)
        .f64s(&m.angular_velocity_covariance);
    e.vector3(&m.linear_acceleration)
        .f64s(&m.linear_acceleration_covariance);
}

/// `sensor_msgs/CompressedImage`.
pub fn encode_compressed_image(e: &mut Ros1Encoder, m: &CompressedImage) {
    e.header(&m.header).string(&m.format).bytes(m.data);
}

/// `sensor_msgs/Image`.
pub fn encode_image(e: &mut Ros1Encoder, m: &Image) {
    e.header(&m.header).u32(m.height).u32(m.width);
    e.string(&m.encoding)
        .u8(m.is_bigendian)
        .u32(m.step)
        .bytes(m.data);
}

/// `sensor_msgs/CameraInfo` (ROS1 layout, with an all-zero `roi`).
pub fn encode_camera_info(e: &mut Ros1Encoder, m: &CameraInfo) {
    e.header(&m.header).u32(m.height).u32(m.width);
    e.string(&m.distortion_model)
        .u32(m.d.len() as u32)
        .f64s(&m.d);
    e.f64s(&m.k).f64s(&m.r).f64s(&m.p);
    e.u32(m.binning_x).u32(m.binning_y);
    e.u32(0).u32(0).u32(0).u32(0).u8(0);
}

/// `velodyne_msgs/VelodyneScan` (each packet's data must be 1206 bytes).
pub fn encode_velodyne_scan(e: &mut Ros1Encoder, m: &VelodyneScan) {
    e.header(&m.header).u32(m.packets.len() as u32);
    for p in &m.packets {
        debug_assert_eq!(p.data.len(), 1206);
        e.time(p.stamp_ns);
        e.buf.extend_from_slice(p.data);
    }
}

/// `tf2_msgs/TFMessage`.
pub fn encode_tf(e: &mut Ros1Encoder, m: &TfMessage) {
    e.u32(m.transforms.len() as u32);
    for t in &m.transforms {
        e.header(&t.header).string(&t.child_frame_id);
        e.vector3(&t.translation);
        let q = t.rotation;
        e.f64(q.x).f64(q.y).f64(q.z).f64(q.w);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{
        decode_typed, Quaternion, TransformStamped, Typed, TypedKind, VelodynePacket,
    };
    use crate::types::Encoding;

    fn header(ns: i64) -> Header {
        Header {
            seq: Some(7),
            stamp_ns: ns,
            frame_id: "base_link".into(),
        }
    }

    #[test]
    fn odometry_round_trips_through_the_typed_decoder() {
        let mut m = Odometry {
            header: header(1_700_000_000_123_456_789),
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        m.pose.position = Vector3 {
            x: 1.5,
            y: -2.0,
            z: 0.25,
        };
        m.pose.orientation = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.6,
            w: 0.8,
        };
        m.pose_covariance[0] = 0.01;
        m.twist.linear.x = 1.25;
        m.twist_covariance[35] = 0.5;
        let mut e = Ros1Encoder::default();
        encode_odometry(&mut e, &m);
        match decode_typed(TypedKind::Odometry, Encoding::Ros1, &e.buf).unwrap() {
            Typed::Odometry(d) => assert_eq!(d, m),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn scan_and_tf_round_trip() {
        let data = [0xABu8; 1206];
        let scan = VelodyneScan {
            header: header(5_000_000_000),
            packets: vec![
                VelodynePacket {
                    stamp_ns: 4_990_000_000,
                    data: &data,
                },
                VelodynePacket {
                    stamp_ns: 4_991_327_000,
                    data: &data,
                },
            ],
        };
        let mut e = Ros1Encoder::default();
        encode_velodyne_scan(&mut e, &scan);
        match decode_typed(TypedKind::VelodyneScan, Encoding::Ros1, &e.buf).unwrap() {
            Typed::VelodyneScan(d) => assert_eq!(d, scan),
            other => panic!("{other:?}"),
        }
        let tf = TfMessage {
            transforms: vec![TransformStamped {
                header: header(3),
                child_frame_id: "velodyne".into(),
                translation: Vector3 {
                    x: 0.1,
                    y: 0.0,
                    z: 0.5,
                },
                rotation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            }],
        };
        e.clear();
        encode_tf(&mut e, &tf);
        match decode_typed(TypedKind::Tf, Encoding::Ros1, &e.buf).unwrap() {
            Typed::Tf(d) => assert_eq!(d, tf),
            other => panic!("{other:?}"),
        }
    }
}
