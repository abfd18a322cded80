//! Payload decoders on arbitrary bytes. The first byte picks a built-in type (`byte / 2`,
//! modulo the list) and the encoding (`byte & 1`: 0 ROS1, 1 CDR); the rest is the payload.
//! The dynamic decoder always runs; the typed fast path runs too when the type has one, and
//! where both succeed the cheap fields they share must agree.
#![no_main]

use std::hint::black_box;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use ugv_formats::msg::{decode_typed, Header, MessageCodec, Typed, TypedKind, Value};
use ugv_formats::Encoding;

/// Fixed, so a corpus keeps meaning the same types when the built-in table grows. Kept in
/// step with `builtin_types()` by the check in `codecs()`.
const TYPES: [&str; 35] = [
    "builtin_interfaces/Time",
    "builtin_interfaces/Duration",
    "std_msgs/Header",
    "std_msgs/String",
    "std_msgs/Float32",
    "std_msgs/Float64",
    "std_msgs/Int32",
    "std_msgs/Bool",
    "geometry_msgs/Vector3",
    "geometry_msgs/Point",
    "geometry_msgs/Quaternion",
    "geometry_msgs/Pose",
    "geometry_msgs/PoseStamped",
    "geometry_msgs/PoseWithCovariance",
    "geometry_msgs/PoseWithCovarianceStamped",
    "geometry_msgs/Twist",
    "geometry_msgs/TwistStamped",
    "geometry_msgs/TwistWithCovariance",
    "geometry_msgs/Transform",
    "geometry_msgs/TransformStamped",
    "sensor_msgs/Image",
    "sensor_msgs/CompressedImage",
    "sensor_msgs/PointField",
    "sensor_msgs/PointCloud2",
    "sensor_msgs/Imu",
    "sensor_msgs/RegionOfInterest",
    "sensor_msgs/CameraInfo",
    "sensor_msgs/NavSatStatus",
    "sensor_msgs/NavSatFix",
    "sensor_msgs/MagneticField",
    "nav_msgs/Odometry",
    "tf2_msgs/TFMessage",
    "rcl_interfaces/Log",
    "velodyne_msgs/VelodynePacket",
    "velodyne_msgs/VelodyneScan",
];

/// Per type, the (ROS1, CDR) codecs built from the built-in definitions.
fn codecs() -> &'static [[Option<MessageCodec>; 2]] {
    static CODECS: OnceLock<Vec<[Option<MessageCodec>; 2]>> = OnceLock::new();
    CODECS.get_or_init(|| {
        for t in ugv_formats::msg::builtin_types() {
            assert!(TYPES.contains(&t), "built-in type {t} missing from TYPES");
        }
        TYPES
            .iter()
            .map(|t| {
                [Encoding::Ros1, Encoding::Cdr].map(|e| MessageCodec::builtin(t, e).ok())
            })
            .collect()
    })
}

fn bits(v: Option<&Value>) -> Option<u64> {
    v.and_then(Value::as_f64).map(f64::to_bits)
}

fn agree_header(h: &Header, v: &Value) {
    let stamp = v.path("header.stamp").and_then(Value::as_nanos);
    assert_eq!(stamp, Some(h.stamp_ns), "header stamp");
    assert_eq!(
        v.path("header.frame_id").and_then(Value::as_str),
        Some(h.frame_id.as_str()),
        "header frame_id"
    );
    let seq = v
        .path("header.seq")
        .and_then(Value::as_u64)
        .map(|s| s as u32);
    assert_eq!(seq, h.seq, "header seq");
}

fn count(v: &Value, path: &str) -> Option<usize> {
    v.path(path)
        .and_then(|a| a.as_array().map(<[Value]>::len).or(a.as_bytes().map(<[u8]>::len)))
}

fn agree(t: &Typed<'_>, v: &Value) {
    if let Some(h) = t.header() {
        agree_header(h, v);
    }
    match t {
        Typed::Float32(x) => assert_eq!(
            v.get("data").and_then(|d| match d {
                Value::F32(f) => Some(f.to_bits()),
                _ => None,
            }),
            Some(x.to_bits()),
            "Float32"
        ),
        Typed::Float64(x) => assert_eq!(bits(v.get("data")), Some(x.to_bits()), "Float64"),
        Typed::Twist(tw) => {
            assert_eq!(bits(v.path("linear.x")), Some(tw.linear.x.to_bits()));
            assert_eq!(bits(v.path("angular.z")), Some(tw.angular.z.to_bits()));
        }
        Typed::Image(im) => {
            assert_eq!(v.get("height").and_then(Value::as_u64), Some(u64::from(im.height)));
            assert_eq!(
                v.get("data").and_then(Value::as_bytes),
                Some(im.data),
                "Image data"
            );
        }
        Typed::CompressedImage(im) => assert_eq!(
            v.get("data").and_then(Value::as_bytes),
            Some(im.data),
            "CompressedImage data"
        ),
        Typed::PointCloud2(pc) => {
            assert_eq!(count(v, "fields"), Some(pc.fields.len()), "PointCloud2 fields");
            assert_eq!(
                v.get("data").and_then(Value::as_bytes),
                Some(pc.data),
                "PointCloud2 data"
            );
        }
        Typed::VelodyneScan(s) => {
            assert_eq!(count(v, "packets"), Some(s.packets.len()), "VelodyneScan packets");
            if let Some(p) = s.packets.first() {
                assert_eq!(
                    v.path("packets.0.data").and_then(Value::as_bytes),
                    Some(p.data),
                    "VelodyneScan packet data"
                );
            }
        }
        Typed::Tf(tf) => assert_eq!(
            count(v, "transforms"),
            Some(tf.transforms.len()),
            "TF transforms"
        ),
        _ => {}
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, payload)) = data.split_first() else {
        return;
    };
    let i = usize::from(sel >> 1) % TYPES.len();
    let (encoding, slot) = if sel & 1 == 0 {
        (Encoding::Ros1, 0)
    } else {
        (Encoding::Cdr, 1)
    };
    let dynamic = codecs()[i][slot].as_ref().map(|c| c.decode(payload));
    if let Some(Ok(v)) = &dynamic {
        black_box(v);
    }
    let Some(kind) = TypedKind::from_type_name(TYPES[i]) else {
        return;
    };
    let typed = decode_typed(kind, encoding, payload);
    if let (Ok(t), Some(Ok(v))) = (&typed, &dynamic) {
        assert_eq!(t.kind(), kind);
        agree(t, v);
    }
});
