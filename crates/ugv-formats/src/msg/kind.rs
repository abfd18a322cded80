//! [`TypedKind`]: which typed fast path, if any, is safe for a connection.

use super::builtin::builtin_definition;
use super::definition::{
    normalize_type_name, ArrayKind, FieldType, Primitive, Registry, MAX_NESTING,
};
use super::md5::ros1_md5sum;
use crate::types::{Connection, DefinitionFormat, Encoding};

/// The message types with a typed fast path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TypedKind {
    /// `sensor_msgs/Image`.
    Image,
    /// `sensor_msgs/CompressedImage`.
    CompressedImage,
    /// `sensor_msgs/PointCloud2`.
    PointCloud2,
    /// `sensor_msgs/Imu`.
    Imu,
    /// `sensor_msgs/CameraInfo`.
    CameraInfo,
    /// `sensor_msgs/NavSatFix`.
    NavSatFix,
    /// `velodyne_msgs/VelodyneScan`.
    VelodyneScan,
    /// `nav_msgs/Odometry`.
    Odometry,
    /// `geometry_msgs/PoseStamped`.
    PoseStamped,
    /// `geometry_msgs/PoseWithCovarianceStamped`.
    PoseWithCovarianceStamped,
    /// `geometry_msgs/Twist`.
    Twist,
    /// `geometry_msgs/TwistStamped`.
    TwistStamped,
    /// `tf2_msgs/TFMessage` (and ROS1 `tf/tfMessage`).
    Tf,
    /// `std_msgs/Float32`.
    Float32,
    /// `std_msgs/Float64`.
    Float64,
}

impl TypedKind {
    /// Every kind.
    pub const ALL: [TypedKind; 15] = [
        TypedKind::Image,
        TypedKind::CompressedImage,
        TypedKind::PointCloud2,
        TypedKind::Imu,
        TypedKind::CameraInfo,
        TypedKind::NavSatFix,
        TypedKind::VelodyneScan,
        TypedKind::Odometry,
        TypedKind::PoseStamped,
        TypedKind::PoseWithCovarianceStamped,
        TypedKind::Twist,
        TypedKind::TwistStamped,
        TypedKind::Tf,
        TypedKind::Float32,
        TypedKind::Float64,
    ];

    /// The ROS type name, `pkg/Type` (e.g. `sensor_msgs/Image`).
    pub fn name(self) -> &'static str {
        self.info().0
    }

    /// The ROS1 md5sum of the type (computed with rosbags' ROS1 Noetic typestore).
    pub fn ros1_md5sum(self) -> &'static str {
        self.info().1
    }

    fn info(self) -> (&'static str, &'static str) {
        match self {
            TypedKind::Image => ("sensor_msgs/Image", "060021388200f6f0f447d0fcd9c64743"),
            TypedKind::CompressedImage => (
                "sensor_msgs/CompressedImage",
                "8f7a12909da2c9d3332d540a0977563f",
            ),
            TypedKind::PointCloud2 => (
                "sensor_msgs/PointCloud2",
                "1158d486dd51d683ce2f1be655c3c181",
            ),
            TypedKind::Imu => ("sensor_msgs/Imu", "6a62c6daae103f4ff57a132d6f95cec2"),
            TypedKind::CameraInfo => ("sensor_msgs/CameraInfo", "c9a58c1b0b154e0e6da7578cb991d214"),
            TypedKind::NavSatFix => ("sensor_msgs/NavSatFix", "2d3a8cd499b9b4a0249fb98fd05cfa48"),
            TypedKind::VelodyneScan => (
                "velodyne_msgs/VelodyneScan",
                "50804fc9533a0e579e6322c04ae70566",
            ),
            TypedKind::Odometry => ("nav_msgs/Odometry", "cd5e73d190d741a2f92e81eda573aca7"),
            TypedKind::PoseStamped => (
                "geometry_msgs/PoseStamped",
                "d3812c3cbc69362b77dc0b19b345f8f5",
            ),
            TypedKind::PoseWithCovarianceStamped => (
                "geometry_msgs/PoseWithCovarianceStamped",
                "953b798c0f514ff060a53a3498ce6246",
            ),
            TypedKind::Twist => ("geometry_msgs/Twist", "9f195f881246fdfa2798d1d3eebca84a"),
            TypedKind::TwistStamped => (
                "geometry_msgs/TwistStamped",
                "98d34b0043a2093cf9d9345ab6eef12e",
            ),
            TypedKind::Tf => ("tf2_msgs/TFMessage", "94810edda583a504dfda3829e70d7eec"),
            TypedKind::Float32 => ("std_msgs/Float32", "73fcbf46b49191e672908e50842a83d4"),
            TypedKind::Float64 => ("std_msgs/Float64", "fdb28210bfa9d7c91146260178d9a584"),
        }
    }

    /// The kind for a type name in either spelling, by name only.
    pub fn from_type_name(msg_type: &str) -> Option<TypedKind> {
        let name = normalize_type_name(msg_type);
        if name == "tf/tfMessage" {
            return Some(TypedKind::Tf);
        }
        TypedKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The fast path for `conn`, only when it is safe: the name must match, and then
    /// - ROS1: the md5sum must equal the real one (computed from the definition when the log
    ///   carries no md5sum, as ROS1 MCAP files do);
    /// - CDR: a carried definition must have the same wire layout as the standard one.
    ///
    /// A connection without md5sum or definition is trusted by name, as the built-in
    /// definitions would be. Raw and other encodings get none.
    pub fn of(conn: &Connection) -> Option<TypedKind> {
        let kind = TypedKind::from_type_name(&conn.msg_type)?;
        let md5 = conn
            .md5sum
            .as_deref()
            .map(str::trim)
            .filter(|m| !m.is_empty() && *m != "*");
        let definition = (conn.definition_format != DefinitionFormat::None
            && !conn.definition.trim().is_empty())
        .then(|| Registry::parse(&conn.msg_type, &conn.definition, conn.definition_format));
        match conn.encoding {
            Encoding::Ros1 => {
                if let Some(m) = md5 {
                    return m.eq_ignore_ascii_case(kind.ros1_md5sum()).then_some(kind);
                }
                match definition {
                    None => Some(kind),
                    Some(Ok(reg)) => {
                        let m = ros1_md5sum(&reg, None).ok()?;
                        (m == kind.ros1_md5sum()).then_some(kind)
                    }
                    Some(Err(_)) => None,
                }
            }
            Encoding::Cdr => match definition {
                None => Some(kind),
                Some(Ok(reg)) => {
                    let reference = builtin_definition(kind.name())?;
                    let reference =
                        Registry::parse(kind.name(), &reference, DefinitionFormat::Ros2Msg).ok()?;
                    let ours = layout(&reg, reg.main_type())?;
                    (ours == layout(&reference, kind.name())?).then_some(kind)
                }
                Some(Err(_)) => None,
            },
            Encoding::Raw | Encoding::Other => None,
        }
    }
}

/// The wire layout of a type as text: primitives by wire form, arrays with their size,
/// nested messages inlined; names, bounds and defaults left out since they do not change
/// the bytes.
pub(crate) fn layout(registry: &Registry, name: &str) -> Option<String> {
    let mut out = String::new();
    layout_into(registry, name, &mut out, 0)?;
    Some(out)
}

/// Far longer than any standard type's layout, so a longer one cannot match: stopping there
/// bounds the work for types that reuse a nested type many times, whose inlined layout grows
/// exponentially with depth: a 4 KB definition used to hang `TypedKind::of`.
const MAX_LAYOUT: usize = 64 << 10;

fn layout_into(registry: &Registry, name: &str, out: &mut String, depth: usize) -> Option<()> {
    if depth > MAX_NESTING || out.len() > MAX_LAYOUT {
        return None;
    }
    out.push('{');
    for f in &registry.get(name)?.fields {
        match &f.ty {
            FieldType::Primitive(p) => out.push_str(match p {
                Primitive::Bool => "bool",
                Primitive::Byte | Primitive::Char | Primitive::UInt8 | Primitive::Int8 => "b",
                other => other.name(),
            }),
            FieldType::Message(t) => layout_into(registry, t, out, depth + 1)?,
        }
        match f.array {
            ArrayKind::Scalar => {}
            ArrayKind::Fixed(n) => out.push_str(&format!("[{n}]")),
            ArrayKind::Dynamic | ArrayKind::Bounded(_) => out.push_str("[]"),
        }
        out.push(';');
    }
    out.push('}');
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conn(
        msg_type: &str,
        encoding: Encoding,
        definition: &str,
        format: DefinitionFormat,
        md5: Option<&str>,
    ) -> Connection {
        Connection {
            id: 0,
            topic: "/t".into(),
            msg_type: msg_type.into(),
            encoding,
            definition: definition.into(),
            definition_format: format,
            md5sum: md5.map(Into::into),
        }
    }

    #[test]
    fn names_round_trip() {
        for k in TypedKind::ALL {
            assert_eq!(TypedKind::from_type_name(k.name()), Some(k));
            let (pkg, ty) = k.name().split_once('/').unwrap();
            assert_eq!(
                TypedKind::from_type_name(&format!("{pkg}/msg/{ty}")),
                Some(k)
            );
            assert!(builtin_definition(k.name()).is_some(), "{k:?}");
        }
        assert_eq!(
            TypedKind::from_type_name("tf/tfMessage"),
            Some(TypedKind::Tf)
        );
        assert_eq!(TypedKind::from_type_name("std_msgs/String"), None);
    }

    #[test]
    fn ros1_md5_gate() {
        let none = DefinitionFormat::None;
        let c = conn(
            "velodyne_msgs/VelodyneScan",
            Encoding::Ros1,
            "",
            none,
            Some("50804fc9533a0e579e6322c04ae70566"),
        );
        assert_eq!(TypedKind::of(&c), Some(TypedKind::VelodyneScan));
        let c = conn(
            "velodyne_msgs/VelodyneScan",
            Encoding::Ros1,
            "",
            none,
            Some("00000000000000000000000000000000"),
        );
        assert_eq!(TypedKind::of(&c), None);
        let c = conn(
            "std_msgs/Float64",
            Encoding::Ros1,
            "float64 data\n",
            DefinitionFormat::Ros1Msg,
            None,
        );
        assert_eq!(TypedKind::of(&c), Some(TypedKind::Float64));
        let c = conn(
            "std_msgs/Float64",
            Encoding::Ros1,
            "float32 data\n",
            DefinitionFormat::Ros1Msg,
            None,
        );
        assert_eq!(TypedKind::of(&c), None);
        let c = conn("std_msgs/Float64", Encoding::Raw, "", none, None);
        assert_eq!(TypedKind::of(&c), None);
    }

    #[test]
    fn cdr_layout_gate() {
        let def = builtin_definition("sensor_msgs/Imu").unwrap();
        let c = conn(
            "sensor_msgs/msg/Imu",
            Encoding::Cdr,
            &def,
            DefinitionFormat::Ros2Msg,
            None,
        );
        assert_eq!(TypedKind::of(&c), Some(TypedKind::Imu));
        let c = conn(
            "sensor_msgs/msg/Imu",
            Encoding::Cdr,
            "",
            DefinitionFormat::None,
            None,
        );
        assert_eq!(TypedKind::of(&c), Some(TypedKind::Imu));
        let c = conn(
            "sensor_msgs/msg/Imu",
            Encoding::Cdr,
            "std_msgs/Header header\nfloat64 x\n",
            DefinitionFormat::Ros2Msg,
            None,
        );
        assert_eq!(TypedKind::of(&c), None);
        let c = conn(
            "geometry_msgs/msg/Twist",
            Encoding::Cdr,
            "not a [definition",
            DefinitionFormat::Ros2Msg,
            None,
        );
        assert_eq!(TypedKind::of(&c), None);
    }

    #[test]
    fn md5_table_matches_builtin_definitions_in_ros1_form() {
        // The built-in ROS2 texts, converted to ROS1 (seq in Header, time), hash to the table:
        // a check on both the table and the md5 code. CameraInfo's ROS1 field names are
        // upper case (D, K, R, P), so its ROS2 text cannot reproduce the ROS1 md5sum.
        for k in TypedKind::ALL {
            if k == TypedKind::CameraInfo {
                continue;
            }
            let text = builtin_definition(k.name())
                .unwrap()
                .replace("builtin_interfaces/Time", "time")
                .replace(
                    "time stamp\nstring frame_id\n",
                    "uint32 seq\ntime stamp\nstring frame_id\n",
                );
            let reg = Registry::parse(k.name(), &text, DefinitionFormat::Ros1Msg).unwrap();
            assert_eq!(ros1_md5sum(&reg, None).unwrap(), k.ros1_md5sum(), "{k:?}");
        }
    }

    #[test]
    fn exponential_layout_is_cut_short() {
        // Each level holds the next one twice: inlined, 2^40 copies of the leaf.
        let mut text = String::from("p/T0 a\n");
        for i in 0..40 {
            text.push_str(&format!(
                "{}\nMSG: p/T{i}\np/T{} x\np/T{} y\n",
                "=".repeat(80),
                i + 1,
                i + 1
            ));
        }
        text.push_str(&format!("{}\nMSG: p/T40\nuint8 z\n", "=".repeat(80)));
        let c = conn(
            "sensor_msgs/Imu",
            Encoding::Cdr,
            &text,
            DefinitionFormat::Ros2Msg,
            None,
        );
        let start = std::time::Instant::now();
        assert_eq!(TypedKind::of(&c), None);
        assert!(start.elapsed() < std::time::Duration::from_secs(5));
    }
}
