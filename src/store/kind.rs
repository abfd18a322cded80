//! Stream kinds: how a stream is stored (its table's columns, whether it has a blob file), the
//! value of `kind` in `drive.json`. Ingest writes them; every stage reads them.

use serde::{Deserialize, Serialize};
use ugv_formats::msg::TypedKind;

use crate::store::table::{Col, Table};

/// How a stream is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// sensor_msgs/Image: pixels to the blob store.
    Image,
    /// sensor_msgs/CompressedImage: encoded bytes to the blob store.
    CompressedImage,
    /// velodyne_msgs/VelodyneScan: one row and one blob per packet.
    VelodyneScan,
    /// A Velodyne data packet from a pcap.
    PcapData,
    /// A Velodyne position packet from a pcap.
    PcapPosition,
    /// sensor_msgs/PointCloud2: point data to the blob store.
    PointCloud2,
    /// nav_msgs/Odometry.
    Odometry,
    /// geometry_msgs/PoseStamped.
    PoseStamped,
    /// geometry_msgs/PoseWithCovarianceStamped.
    PoseWithCovarianceStamped,
    /// geometry_msgs/Twist.
    Twist,
    /// geometry_msgs/TwistStamped.
    TwistStamped,
    /// std_msgs/Float32 or Float64.
    Scalar,
    /// sensor_msgs/Imu.
    Imu,
    /// tf2_msgs/TFMessage: one row per transform.
    Tf,
    /// sensor_msgs/NavSatFix.
    NavSatFix,
    /// sensor_msgs/CameraInfo.
    CameraInfo,
    /// Any other type: the serialized message to the blob store.
    Raw,
}

impl Kind {
    /// The storage kind for a typed fast path.
    pub fn of_typed(k: TypedKind) -> Kind {
        match k {
            TypedKind::Image => Kind::Image,
            TypedKind::CompressedImage => Kind::CompressedImage,
            TypedKind::PointCloud2 => Kind::PointCloud2,
            TypedKind::Imu => Kind::Imu,
            TypedKind::CameraInfo => Kind::CameraInfo,
            TypedKind::NavSatFix => Kind::NavSatFix,
            TypedKind::VelodyneScan => Kind::VelodyneScan,
            TypedKind::Odometry => Kind::Odometry,
            TypedKind::PoseStamped => Kind::PoseStamped,
            TypedKind::PoseWithCovarianceStamped => Kind::PoseWithCovarianceStamped,
            TypedKind::Twist => Kind::Twist,
            TypedKind::TwistStamped => Kind::TwistStamped,
            TypedKind::Tf => Kind::Tf,
            TypedKind::Float32 | TypedKind::Float64 => Kind::Scalar,
        }
    }

    /// True when the stream has a blob file.
    pub fn has_blob(self) -> bool {
        matches!(
            self,
            Kind::Image
                | Kind::CompressedImage
                | Kind::VelodyneScan
                | Kind::PcapData
                | Kind::PcapPosition
                | Kind::PointCloud2
                | Kind::Raw
        )
    }

    /// True when messages carry a std_msgs/Header.
    pub fn has_header(self) -> bool {
        !matches!(
            self,
            Kind::Twist | Kind::Scalar | Kind::Raw | Kind::PcapData | Kind::PcapPosition
        )
    }

    /// An empty table with this kind's columns.
    pub fn table(self) -> Table {
        use Col::*;
        let f = || F64(Vec::new());
        let mut cols: Vec<(&'static str, Col)> = vec![
            ("log_time_ns", U64(Vec::new())),
            ("header_stamp_ns", I64(Vec::new())),
            ("frame_id", Str(Vec::new())),
        ];
        let pose = |c: &mut Vec<(&'static str, Col)>| {
            for n in ["x", "y", "z", "qx", "qy", "qz", "qw"] {
                c.push((n, f()));
            }
        };
        let twist = |c: &mut Vec<(&'static str, Col)>| {
            for n in ["vx", "vy", "vz", "wx", "wy", "wz"] {
                c.push((n, f()));
            }
        };
        let list = || ListF64(Vec::new(), Vec::new());
        match self {
            Kind::Image => {
                cols.push(("width", U32(Vec::new())));
                cols.push(("height", U32(Vec::new())));
                cols.push(("encoding", Str(Vec::new())));
                cols.push(("step", U32(Vec::new())));
            }
            Kind::CompressedImage => cols.push(("format", Str(Vec::new()))),
            Kind::VelodyneScan => {
                cols.push(("scan_index", U64(Vec::new())));
                cols.push(("packet_index", U32(Vec::new())));
                cols.push(("packet_stamp_ns", I64(Vec::new())));
                cols.push(("device_time_us", U32(Vec::new())));
            }
            Kind::PcapData => cols.push(("device_time_us", U32(Vec::new()))),
            Kind::PcapPosition => cols.push(("nmea", Str(Vec::new()))),
            Kind::PointCloud2 => {
                for n in ["width", "height", "point_step", "row_step"] {
                    cols.push((n, U32(Vec::new())));
                }
                cols.push(("fields", Str(Vec::new())));
                cols.push(("is_dense", U32(Vec::new())));
                cols.push(("is_bigendian", U32(Vec::new())));
            }
            Kind::Odometry => {
                cols.push(("child_frame_id", Str(Vec::new())));
                pose(&mut cols);
                twist(&mut cols);
                cols.push(("pose_covariance", list()));
                cols.push(("twist_covariance", list()));
            }
            Kind::PoseStamped => pose(&mut cols),
            Kind::PoseWithCovarianceStamped => {
                pose(&mut cols);
                cols.push(("pose_covariance", list()));
            }
            Kind::Twist | Kind::TwistStamped => twist(&mut cols),
            Kind::Scalar => cols.push(("value", f())),
            Kind::Imu => {
                for n in ["qx", "qy", "qz", "qw", "wx", "wy", "wz", "ax", "ay", "az"] {
                    cols.push((n, f()));
                }
                cols.push(("orientation_covariance", list()));
                cols.push(("angular_velocity_covariance", list()));
                cols.push(("linear_acceleration_covariance", list()));
            }
            Kind::Tf => {
                cols.push(("message_index", U64(Vec::new())));
                cols.push(("child_frame_id", Str(Vec::new())));
                pose(&mut cols);
            }
            Kind::NavSatFix => {
                cols.push(("status", I64(Vec::new())));
                cols.push(("service", U32(Vec::new())));
                for n in ["latitude", "longitude", "altitude"] {
                    cols.push((n, f()));
                }
                cols.push(("position_covariance", list()));
                cols.push(("position_covariance_type", U32(Vec::new())));
            }
            Kind::CameraInfo => {
                cols.push(("width", U32(Vec::new())));
                cols.push(("height", U32(Vec::new())));
                cols.push(("distortion_model", Str(Vec::new())));
                for n in ["d", "k", "r", "p"] {
                    cols.push((n, list()));
                }
            }
            Kind::Raw => {}
        }
        if self.has_blob() {
            for n in ["blob_chunk", "blob_offset", "blob_len"] {
                cols.push((n, U32(Vec::new())));
            }
        }
        Table::new(cols)
    }
}

impl Kind {
    /// The snake_case name written to `drive.json`.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Image => "image",
            Kind::CompressedImage => "compressed_image",
            Kind::VelodyneScan => "velodyne_scan",
            Kind::PcapData => "pcap_data",
            Kind::PcapPosition => "pcap_position",
            Kind::PointCloud2 => "point_cloud2",
            Kind::Odometry => "odometry",
            Kind::PoseStamped => "pose_stamped",
            Kind::PoseWithCovarianceStamped => "pose_with_covariance_stamped",
            Kind::Twist => "twist",
            Kind::TwistStamped => "twist_stamped",
            Kind::Scalar => "scalar",
            Kind::Imu => "imu",
            Kind::Tf => "tf",
            Kind::NavSatFix => "nav_sat_fix",
            Kind::CameraInfo => "camera_info",
            Kind::Raw => "raw",
        }
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_serialized_values() {
        let all = [
            Kind::Image,
            Kind::CompressedImage,
            Kind::VelodyneScan,
            Kind::PcapData,
            Kind::PcapPosition,
            Kind::PointCloud2,
            Kind::Odometry,
            Kind::PoseStamped,
            Kind::PoseWithCovarianceStamped,
            Kind::Twist,
            Kind::TwistStamped,
            Kind::Scalar,
            Kind::Imu,
            Kind::Tf,
            Kind::NavSatFix,
            Kind::CameraInfo,
            Kind::Raw,
        ];
        for k in all {
            let v = serde_json::to_value(k).unwrap();
            assert_eq!(v, k.name());
            assert_eq!(serde_json::from_value::<Kind>(v).unwrap(), k);
        }
    }
}
