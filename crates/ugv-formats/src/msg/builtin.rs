//! Built-in ROS2 `.msg` definitions for logs that carry none (rosbag2 sqlite3 files without
//! a `message_definitions` table, such as the tier4/nebula Velodyne bags).
//!
//! Texts follow ROS2 Humble; comments are dropped, constants kept.

use std::collections::BTreeSet;

use super::definition::{normalize_type_name, parse_msg_body, FieldType};

/// Each type's own definition (no dependencies), by normalised name.
const OWN: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec\n"),
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
    ),
    ("std_msgs/String", "string data\n"),
    ("std_msgs/Float32", "float32 data\n"),
    ("std_msgs/Float64", "float64 data\n"),
    ("std_msgs/Int32", "int32 data\n"),
    ("std_msgs/Bool", "bool data\n"),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    ),
    (
        "geometry_msgs/Pose",
        "Point position\nQuaternion orientation\n",
    ),
    (
        "geometry_msgs/PoseStamped",
        "std_msgs/Header header\nPose pose\n",
    ),
    (
        "geometry_msgs/PoseWithCovariance",
        "Pose pose\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/PoseWithCovarianceStamped",
        "std_msgs/Header header\nPoseWithCovariance pose\n",
    ),
    ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n"),
    (
        "geometry_msgs/TwistStamped",
        "std_msgs/Header header\nTwist twist\n",
    ),
    (
        "geometry_msgs/TwistWithCovariance",
        "Twist twist\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/Transform",
        "Vector3 translation\nQuaternion rotation\n",
    ),
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    ),
    (
        "sensor_msgs/Image",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
         uint8 is_bigendian\nuint32 step\nuint8[] data\n",
    ),
    (
        "sensor_msgs/CompressedImage",
        "std_msgs/Header header\nstring format\nuint8[] data\n",
    ),
    (
        "sensor_msgs/PointField",
        "uint8 INT8 = 1\nuint8 UINT8 = 2\nuint8 INT16 = 3\nuint8 UINT16 = 4\nuint8 INT32 = 5\n\
         uint8 UINT32 = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\n\
         string name\nuint32 offset\nuint8 datatype\nuint32 count\n",
    ),
    (
        "sensor_msgs/PointCloud2",
        "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\n\
         bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n",
    ),
    (
        "sensor_msgs/Imu",
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n\
         float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n\
         float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n\
         float64[9] linear_acceleration_covariance\n",
    ),
    (
        "sensor_msgs/RegionOfInterest",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    ),
    (
        "sensor_msgs/CameraInfo",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
         float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n\
         uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
    ),
    (
        "sensor_msgs/NavSatStatus",
        "int8 STATUS_NO_FIX = -1\nint8 STATUS_FIX = 0\nint8 STATUS_SBAS_FIX = 1\n\
         int8 STATUS_GBAS_FIX = 2\nuint16 SERVICE_GPS = 1\nuint16 SERVICE_GLONASS = 2\n\
         uint16 SERVICE_COMPASS = 4\nuint16 SERVICE_GALILEO = 8\nint8 status\nuint16 service\n",
    ),
    (
        "sensor_msgs/NavSatFix",
        "uint8 COVARIANCE_TYPE_UNKNOWN = 0\nuint8 COVARIANCE_TYPE_APPROXIMATED = 1\n\
         uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN = 2\nuint8 COVARIANCE_TYPE_KNOWN = 3\n\
         std_msgs/Header header\nNavSatStatus status\nfloat64 latitude\nfloat64 longitude\n\
         float64 altitude\nfloat64[9] position_covariance\nuint8 position_covariance_type\n",
    ),
    (
        "sensor_msgs/MagneticField",
        "std_msgs/Header header\ngeometry_msgs/Vector3 magnetic_field\n\
         float64[9] magnetic_field_covariance\n",
    ),
    (
        "nav_msgs/Odometry",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n\
         geometry_msgs/TwistWithCovariance twist\n",
    ),
    (
        "tf2_msgs/TFMessage",
        "geometry_msgs/TransformStamped[] transforms\n",
    ),
    (
        "rcl_interfaces/Log",
        "byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n\
         builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\nstring file\n\
         string function\nuint32 line\n",
    ),
    (
        "velodyne_msgs/VelodynePacket",
        "builtin_interfaces/Time stamp\nuint8[1206] data\n",
    ),
    (
        "velodyne_msgs/VelodyneScan",
        "std_msgs/Header header\nVelodynePacket[] packets\n",
    ),
];

/// ROS1 `std_msgs/Header`, swapped in when a built-in definition serves a ROS1 connection.
pub(crate) const ROS1_HEADER: &str = "uint32 seq\ntime stamp\nstring frame_id\n";

/// One type's own built-in text, by name in either spelling.
pub(crate) fn own_definition(msg_type: &str) -> Option<&'static str> {
    let name = normalize_type_name(msg_type);
    OWN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Names (normalised) of every type with a built-in definition.
pub fn builtin_types() -> impl Iterator<Item = &'static str> {
    OWN.iter().map(|(n, _)| *n)
}

/// The full ROS2 `.msg` definition of `msg_type` (either spelling): its own text, then each
/// dependency after a separator and `MSG: pkg/msg/Type`, as MCAP schemas and rosbag2
/// `message_definitions` store them. `None` when the type is not built in.
pub fn builtin_definition(msg_type: &str) -> Option<String> {
    let main = normalize_type_name(msg_type);
    let mut out = own_definition(&main)?.to_string();
    let mut seen = BTreeSet::from([main.clone()]);
    let mut queue = vec![main];
    while let Some(name) = queue.pop() {
        let schema = parse_msg_body(&name, own_definition(&name)?).ok()?;
        for f in schema.fields {
            // builtin_interfaces types decode as primitives but are still listed, so other
            // tools reading a file written with this text find every section they expect.
            let dep = match f.ty {
                FieldType::Message(dep) => dep,
                FieldType::Primitive(_) if f.spelled.contains('/') => {
                    normalize_type_name(&f.spelled)
                }
                FieldType::Primitive(_) => continue,
            };
            {
                if seen.insert(dep.clone()) {
                    let (pkg, ty) = dep.split_once('/')?;
                    out.push_str(&"=".repeat(80));
                    out.push_str(&format!("\nMSG: {pkg}/msg/{ty}\n"));
                    out.push_str(own_definition(&dep)?);
                    queue.insert(0, dep);
                }
            }
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::definition::Registry;
    use crate::types::DefinitionFormat;

    #[test]
    fn every_builtin_parses_with_all_dependencies() {
        for name in builtin_types() {
            let text = builtin_definition(name).unwrap();
            let r = Registry::parse(name, &text, DefinitionFormat::Ros2Msg)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(r.main_type(), name);
        }
    }

    #[test]
    fn velodyne_scan_text_and_spellings() {
        let text = builtin_definition("velodyne_msgs/msg/VelodyneScan").unwrap();
        assert!(text.starts_with("std_msgs/Header header\nVelodynePacket[] packets\n"));
        assert!(text.contains("MSG: std_msgs/msg/Header\n"));
        assert!(text.contains("MSG: velodyne_msgs/msg/VelodynePacket\nbuiltin_interfaces/Time stamp\nuint8[1206] data\n"));
        assert_eq!(builtin_definition("velodyne_msgs/VelodyneScan"), Some(text));
        assert!(builtin_definition("nope/Nope").is_none());
    }
}
