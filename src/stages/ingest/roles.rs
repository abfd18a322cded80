//! Role assignment: from the pipeline config, else guessed from message type and topic name.

use crate::config::Role;

pub use crate::store::manifest::RoleSource;

/// Guesses a role from a canonical `pkg/Type` name and the topic.
pub fn guess(msg_type: &str, topic: &str) -> Role {
    let t = topic.to_ascii_lowercase();
    let has = |words: &[&str]| words.iter().any(|w| t.contains(w));
    match msg_type {
        "sensor_msgs/Image" | "sensor_msgs/CompressedImage" => {
            if has(&["depth"]) {
                Role::Raw
            } else {
                Role::Camera
            }
        }
        "sensor_msgs/CameraInfo" => Role::CameraInfo,
        "velodyne_msgs/VelodyneScan" | "velodyne/DataPacket" => Role::Lidar,
        "velodyne/PositionPacket" => Role::LidarPosition,
        "sensor_msgs/PointCloud2" => Role::Pointcloud,
        "geometry_msgs/Twist" | "geometry_msgs/TwistStamped" => {
            if has(&["cmd", "teleop", "joy", "steer"]) {
                Role::Steering
            } else {
                Role::Raw
            }
        }
        "nav_msgs/Odometry" => {
            if has(&["wheel", "encoder"]) {
                Role::WheelOdom
            } else if has(&["vo", "visual", "vio", "orb", "svo"]) {
                Role::VisualOdom
            } else if has(&["gt", "ground", "truth", "mocap", "vicon"]) {
                Role::GroundTruth
            } else {
                Role::Odom
            }
        }
        "geometry_msgs/PoseStamped" | "geometry_msgs/PoseWithCovarianceStamped" => {
            if has(&["gt", "ground", "truth", "mocap", "vicon", "localiz", "amcl"]) {
                Role::GroundTruth
            } else {
                Role::Pose
            }
        }
        "sensor_msgs/Imu" => Role::Imu,
        "tf2_msgs/TFMessage" => {
            if t.ends_with("tf_static") {
                Role::TfStatic
            } else {
                Role::Tf
            }
        }
        "sensor_msgs/NavSatFix" => Role::Gnss,
        "std_msgs/Float32" | "std_msgs/Float64" => {
            if has(&["steer", "pwm", "cmd"]) {
                Role::Steering
            } else {
                Role::Scalar
            }
        }
        _ => Role::Raw,
    }
}

/// `pkg/msg/Type` → `pkg/Type`.
pub fn canonical_type(t: &str) -> String {
    let parts: Vec<&str> = t.split('/').collect();
    match parts.as_slice() {
        [p, "msg", n] => format!("{p}/{n}"),
        _ => t.to_string(),
    }
}

/// A stream name from a topic: `/camera/image_raw` → `camera_image_raw`.
pub fn topic_slug(topic: &str) -> String {
    let s: String = topic
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    let s = s.trim_matches('_').to_string();
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if !(c == '_' && out.ends_with('_')) {
            out.push(c);
        }
    }
    if out.is_empty() {
        "topic".into()
    } else {
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guesses() {
        assert_eq!(guess("nav_msgs/Odometry", "/wheel/odom"), Role::WheelOdom);
        assert_eq!(guess("nav_msgs/Odometry", "/vo/odom"), Role::VisualOdom);
        assert_eq!(
            guess("geometry_msgs/PoseStamped", "/gt/pose"),
            Role::GroundTruth
        );
        assert_eq!(
            guess("geometry_msgs/Twist", "/teleop/cmd_vel"),
            Role::Steering
        );
        assert_eq!(guess("tf2_msgs/TFMessage", "/tf_static"), Role::TfStatic);
        assert_eq!(guess("foo/Bar", "/x"), Role::Raw);
    }

    #[test]
    fn slugs_and_types() {
        assert_eq!(
            topic_slug("/camera/image_raw/compressed"),
            "camera_image_raw_compressed"
        );
        assert_eq!(topic_slug("//"), "topic");
        assert_eq!(canonical_type("sensor_msgs/msg/Imu"), "sensor_msgs/Imu");
        assert_eq!(canonical_type("sensor_msgs/Imu"), "sensor_msgs/Imu");
    }
}
