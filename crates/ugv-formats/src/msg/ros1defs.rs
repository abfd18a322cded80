//! Full ROS1 message definitions (genmsg's concatenated form, dependencies after a line of
//! 80 `=` and `MSG: pkg/Type`) for the types synthetic drives write, with their md5sums.
//!
//! Comments are dropped; the md5sums depend only on fields and constants, so they equal the
//! ones real ROS1 nodes publish (checked in the tests).

use super::definition::Registry;
use super::md5::ros1_md5sum;
use crate::error::Result;
use crate::types::DefinitionFormat;

const HEADER: &str = "uint32 seq\ntime stamp\nstring frame_id\n";
const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
const POSE: &str = "Point position\nQuaternion orientation\n";
const TWIST: &str = "Vector3  linear\nVector3  angular\n";

/// Each type's own text and the dependencies appended after it, in genmsg's order.
fn parts(msg_type: &str) -> Option<(&'static str, Vec<(&'static str, &'static str)>)> {
    let header = ("std_msgs/Header", HEADER);
    Some(match msg_type {
        "std_msgs/Header" => (HEADER, vec![]),
        "geometry_msgs/Twist" => (TWIST, vec![("geometry_msgs/Vector3", VECTOR3)]),
        "geometry_msgs/PoseStamped" => (
            "Header header\nPose pose\n",
            vec![
                header,
                ("geometry_msgs/Pose", POSE),
                ("geometry_msgs/Point", POINT),
                ("geometry_msgs/Quaternion", QUATERNION),
            ],
        ),
        "nav_msgs/Odometry" => (
            "Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n\
             geometry_msgs/TwistWithCovariance twist\n",
            vec![
                header,
                (
                    "geometry_msgs/PoseWithCovariance",
                    "Pose pose\nfloat64[36] covariance\n",
                ),
                ("geometry_msgs/Pose", POSE),
                ("geometry_msgs/Point", POINT),
                ("geometry_msgs/Quaternion", QUATERNION),
                (
                    "geometry_msgs/TwistWithCovariance",
                    "Twist twist\nfloat64[36] covariance\n",
                ),
                ("geometry_msgs/Twist", TWIST),
                ("geometry_msgs/Vector3", VECTOR3),
            ],
        ),
        "sensor_msgs/Imu" => (
            "Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
             geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
             geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
            vec![
                header,
                ("geometry_msgs/Quaternion", QUATERNION),
                ("geometry_msgs/Vector3", VECTOR3),
            ],
        ),
        "sensor_msgs/CompressedImage" => (
            "Header header\nstring format\nuint8[] data\n",
            vec![header],
        ),
        "sensor_msgs/Image" => (
            "Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n\
             uint32 step\nuint8[] data\n",
            vec![header],
        ),
        "sensor_msgs/CameraInfo" => (
            "Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] D\n\
             float64[9]  K\nfloat64[9]  R\nfloat64[12] P\nuint32 binning_x\nuint32 binning_y\n\
             RegionOfInterest roi\n",
            vec![
                header,
                (
                    "sensor_msgs/RegionOfInterest",
                    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
                ),
            ],
        ),
        "velodyne_msgs/VelodyneScan" => (
            "Header           header\nVelodynePacket[] packets\n",
            vec![
                header,
                ("velodyne_msgs/VelodynePacket", "time stamp\nuint8[1206] data\n"),
            ],
        ),
        "tf2_msgs/TFMessage" => (
            "geometry_msgs/TransformStamped[] transforms\n",
            vec![
                (
                    "geometry_msgs/TransformStamped",
                    "Header header\nstring child_frame_id\nTransform transform\n",
                ),
                header,
                (
                    "geometry_msgs/Transform",
                    "Vector3 translation\nQuaternion rotation\n",
                ),
                ("geometry_msgs/Vector3", VECTOR3),
                ("geometry_msgs/Quaternion", QUATERNION),
            ],
        ),
        _ => return None,
    })
}

/// A ROS1 type's definition as bags and `ros1msg` MCAP schemas carry it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros1Definition {
    /// `pkg/Type`.
    pub msg_type: String,
    /// The concatenated definition text.
    pub text: String,
    /// genmsg's md5sum of the type.
    pub md5sum: String,
}

/// The full definition of one of the types synthetic drives write, or `None` if unknown.
pub fn ros1_definition(msg_type: &str) -> Option<Result<Ros1Definition>> {
    let (own, deps) = parts(msg_type)?;
    let mut text = own.to_string();
    for (name, body) in deps {
        text.push_str(&"=".repeat(80));
        text.push_str("\nMSG: ");
        text.push_str(name);
        text.push('\n');
        text.push_str(body);
    }
    Some((|| {
        let reg = Registry::parse(msg_type, &text, DefinitionFormat::Ros1Msg)?;
        let md5sum = ros1_md5sum(&reg, None)?;
        Ok(Ros1Definition {
            msg_type: msg_type.to_string(),
            text,
            md5sum,
        })
    })())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn md5sums_equal_the_ones_ros1_publishes() {
        for (t, md5) in [
            ("std_msgs/Header", "2176decaecbce78abc3b96ef049fabed"),
            ("geometry_msgs/Twist", "9f195f881246fdfa2798d1d3eebca84a"),
            (
                "geometry_msgs/PoseStamped",
                "d3812c3cbc69362b77dc0b19b345f8f5",
            ),
            ("nav_msgs/Odometry", "cd5e73d190d741a2f92e81eda573aca7"),
            ("sensor_msgs/Imu", "6a62c6daae103f4ff57a132d6f95cec2"),
            (
                "sensor_msgs/CompressedImage",
                "8f7a12909da2c9d3332d540a0977563f",
            ),
            ("sensor_msgs/Image", "060021388200f6f0f447d0fcd9c64743"),
            ("sensor_msgs/CameraInfo", "c9a58c1b0b154e0e6da7578cb991d214"),
            (
                "velodyne_msgs/VelodyneScan",
                "50804fc9533a0e579e6322c04ae70566",
            ),
            ("tf2_msgs/TFMessage", "94810edda583a504dfda3829e70d7eec"),
        ] {
            let d = ros1_definition(t).unwrap().unwrap();
            assert_eq!(d.md5sum, md5, "{t}");
        }
        assert!(ros1_definition("foo/Bar").is_none());
    }
}
