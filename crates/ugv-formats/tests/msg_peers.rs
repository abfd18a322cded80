//! Cross-implementation tests: messages serialized by Python rosbags (ROS1 and CDR, both
//! endiannesses) decoded by the typed and the dynamic decoders, compared with the values
//! rosbags reads back. The cases are committed in `peer_msgs/messages.json`; regenerate them
//! with `peer_msgs/generate.py` (needs the peer venv, this test does not).

use serde_json::Value as J;
use ugv_formats::msg::{
    decode_typed, ros1_md5sum, Header, MessageCodec, Quaternion, Registry, Typed, TypedKind, Value,
    Vector3,
};
use ugv_formats::{Connection, DefinitionFormat, Encoding};

struct Case {
    name: String,
    msg_type: String,
    typed: Option<TypedKind>,
    encoding: Encoding,
    format: DefinitionFormat,
    definition: String,
    md5sum: Option<String>,
    data: Vec<u8>,
    expected: J,
}

fn hex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
        .collect()
}

fn kind_named(name: &str) -> TypedKind {
    TypedKind::ALL
        .into_iter()
        .find(|k| format!("{k:?}") == name)
        .unwrap_or_else(|| panic!("unknown typed kind {name}"))
}

fn cases() -> Vec<Case> {
    let text = include_str!("peer_msgs/messages.json");
    let doc: J = serde_json::from_str(text).unwrap();
    doc["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| Case {
            name: c["name"].as_str().unwrap().to_string(),
            msg_type: c["msg_type"].as_str().unwrap().to_string(),
            typed: c["typed"].as_str().map(kind_named),
            encoding: match c["encoding"].as_str().unwrap() {
                "ros1" => Encoding::Ros1,
                "cdr" => Encoding::Cdr,
                other => panic!("{other}"),
            },
            format: match c["definition_format"].as_str().unwrap() {
                "ros1msg" => DefinitionFormat::Ros1Msg,
                "ros2msg" => DefinitionFormat::Ros2Msg,
                other => panic!("{other}"),
            },
            definition: c["definition"].as_str().unwrap().to_string(),
            md5sum: c["md5sum"].as_str().map(String::from),
            data: hex(c["data_hex"].as_str().unwrap()),
            expected: c["expected"].clone(),
        })
        .collect()
}

impl Case {
    fn connection(&self, with_md5: bool) -> Connection {
        Connection {
            id: 0,
            topic: "/peer".into(),
            msg_type: self.msg_type.clone(),
            encoding: self.encoding,
            definition: self.definition.clone(),
            definition_format: self.format,
            md5sum: if with_md5 { self.md5sum.clone() } else { None },
        }
    }
}

/// Floats within a few ulps: serde_json's default float parser may be off by one ulp.
fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 4.0 * f64::EPSILON * a.abs().max(b.abs())
}

/// Compares a dynamic value with rosbags' JSON form of the same field.
fn compare(v: &Value, e: &J, path: &str) {
    let fail = || panic!("{path}: decoded {v:?}, rosbags {e}");
    match (v, e) {
        (Value::Struct(s), J::Object(o)) => {
            // serde_json (without `preserve_order`) sorts keys, so compare names as sets.
            let mut ours: Vec<&str> = s.names().collect();
            ours.sort_unstable();
            let theirs: Vec<&str> = o.keys().map(String::as_str).collect();
            assert_eq!(ours, theirs, "{path}: field names");
            for (name, value) in s.iter() {
                compare(value, &o[name], &format!("{path}.{name}"));
            }
        }
        (Value::Bytes(b), J::Object(o)) => {
            assert_eq!(b, &hex(o["$bytes"].as_str().unwrap()), "{path}")
        }
        (Value::Time { sec, nsec }, J::Object(o)) => {
            assert_eq!(
                (Some(*sec), Some(*nsec as u64)),
                (o["sec"].as_i64(), o["nanosec"].as_u64()),
                "{path}"
            )
        }
        (Value::Duration { sec, nsec }, J::Object(o)) => {
            assert_eq!(
                (Some(*sec), Some(*nsec)),
                (o["sec"].as_i64(), o["nanosec"].as_i64()),
                "{path}"
            )
        }
        (Value::Array(a), J::Array(x)) => {
            assert_eq!(a.len(), x.len(), "{path}: length");
            for (i, (v, e)) in a.iter().zip(x).enumerate() {
                compare(v, e, &format!("{path}[{i}]"));
            }
        }
        (Value::String(s), J::String(x)) => assert_eq!(s, x, "{path}"),
        (Value::Bool(b), J::Bool(x)) => assert_eq!(b, x, "{path}"),
        (Value::F32(_) | Value::F64(_), J::Number(n)) => {
            if !close(v.as_f64().unwrap(), n.as_f64().unwrap()) {
                fail()
            }
        }
        (Value::U64(x), J::Number(n)) => assert_eq!(Some(*x), n.as_u64(), "{path}"),
        (_, J::Number(n)) => assert_eq!(v.as_i64(), n.as_i64(), "{path}: {v:?}"),
        _ => fail(),
    }
}

fn num(e: &J, path: &str) -> f64 {
    let v = path.split('.').fold(e, |e, p| &e[p]);
    v.as_f64().unwrap_or_else(|| panic!("{path} in {e}"))
}

fn int(e: &J, path: &str) -> i64 {
    let v = path.split('.').fold(e, |e, p| &e[p]);
    v.as_i64().unwrap_or_else(|| panic!("{path} in {e}"))
}

fn text<'e>(e: &'e J, path: &str) -> &'e str {
    let v = path.split('.').fold(e, |e, p| &e[p]);
    v.as_str().unwrap_or_else(|| panic!("{path} in {e}"))
}

fn floats<const N: usize>(e: &J) -> [f64; N] {
    let a = e
        .as_array()
        .unwrap_or_else(|| panic!("array expected: {e}"));
    assert_eq!(a.len(), N);
    std::array::from_fn(|i| a[i].as_f64().unwrap())
}

fn assert_floats(ours: &[f64], e: &J, what: &str) {
    let theirs: Vec<f64> = e
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(ours.len(), theirs.len(), "{what}");
    for (a, b) in ours.iter().zip(&theirs) {
        assert!(close(*a, *b), "{what}: {ours:?} vs {theirs:?}");
    }
}

fn bytes_of(e: &J) -> Vec<u8> {
    hex(e["$bytes"].as_str().unwrap())
}

fn stamp_ns(e: &J) -> i64 {
    int(e, "sec") * 1_000_000_000 + int(e, "nanosec")
}

fn check_header(h: &Header, e: &J, ros1: bool) {
    assert_eq!(h.seq, ros1.then(|| int(e, "seq") as u32), "seq");
    assert_eq!(h.stamp_ns, stamp_ns(&e["stamp"]), "stamp");
    assert_eq!(h.frame_id, text(e, "frame_id"));
}

fn check_vec(v: &Vector3, e: &J) {
    assert_floats(
        &[v.x, v.y, v.z],
        &J::from(vec![e["x"].clone(), e["y"].clone(), e["z"].clone()]),
        "vector3",
    );
}

fn check_quat(q: &Quaternion, e: &J) {
    let theirs = J::from(vec![
        e["x"].clone(),
        e["y"].clone(),
        e["z"].clone(),
        e["w"].clone(),
    ]);
    assert_floats(&[q.x, q.y, q.z, q.w], &theirs, "quaternion");
}

fn check_pose(p: &ugv_formats::msg::Pose, e: &J) {
    check_vec(&p.position, &e["position"]);
    check_quat(&p.orientation, &e["orientation"]);
}

fn check_twist(t: &ugv_formats::msg::Twist, e: &J) {
    check_vec(&t.linear, &e["linear"]);
    check_vec(&t.angular, &e["angular"]);
}

/// Compares a typed decode with rosbags' values, field by field.
fn check_typed(t: &Typed<'_>, e: &J, ros1: bool) {
    match t {
        Typed::Image(m) => {
            check_header(&m.header, &e["header"], ros1);
            assert_eq!(
                (m.height as i64, m.width as i64),
                (int(e, "height"), int(e, "width"))
            );
            assert_eq!(m.encoding, text(e, "encoding"));
            assert_eq!(
                (m.is_bigendian as i64, m.step as i64),
                (int(e, "is_bigendian"), int(e, "step"))
            );
            assert_eq!(m.data, bytes_of(&e["data"]));
        }
        Typed::CompressedImage(m) => {
            check_header(&m.header, &e["header"], ros1);
            assert_eq!(m.format, text(e, "format"));
            assert_eq!(m.data, bytes_of(&e["data"]));
        }
        Typed::PointCloud2(m) => {
            check_header(&m.header, &e["header"], ros1);
            assert_eq!(
                (m.height as i64, m.width as i64),
                (int(e, "height"), int(e, "width"))
            );
            let fields = e["fields"].as_array().unwrap();
            assert_eq!(m.fields.len(), fields.len());
            for (f, x) in m.fields.iter().zip(fields) {
                assert_eq!(f.name, text(x, "name"));
                assert_eq!(
                    (f.offset as i64, f.datatype as i64, f.count as i64),
                    (int(x, "offset"), int(x, "datatype"), int(x, "count"))
                );
            }
            assert_eq!(Some(m.is_bigendian), e["is_bigendian"].as_bool());
            assert_eq!(
                (m.point_step as i64, m.row_step as i64),
                (int(e, "point_step"), int(e, "row_step"))
            );
            assert_eq!(m.data, bytes_of(&e["data"]));
            assert_eq!(Some(m.is_dense), e["is_dense"].as_bool());
        }
        Typed::Imu(m) => {
            check_header(&m.header, &e["header"], ros1);
            check_quat(&m.orientation, &e["orientation"]);
            assert_floats(
                &m.orientation_covariance,
                &e["orientation_covariance"],
                "orientation_covariance",
            );
            check_vec(&m.angular_velocity, &e["angular_velocity"]);
            assert_floats(
                &m.angular_velocity_covariance,
                &e["angular_velocity_covariance"],
                "av cov",
            );
            check_vec(&m.linear_acceleration, &e["linear_acceleration"]);
            assert_floats(
                &m.linear_acceleration_covariance,
                &e["linear_acceleration_covariance"],
                "la cov",
            );
        }
        Typed::CameraInfo(m) => {
            check_header(&m.header, &e["header"], ros1);
            assert_eq!(
                (m.height as i64, m.width as i64),
                (int(e, "height"), int(e, "width"))
            );
            assert_eq!(m.distortion_model, text(e, "distortion_model"));
            let [d, k, r, p] = if ros1 {
                ["D", "K", "R", "P"]
            } else {
                ["d", "k", "r", "p"]
            };
            assert_floats(&m.d, &e[d], "d");
            assert_eq!(m.k, floats::<9>(&e[k]));
            assert_eq!(m.r, floats::<9>(&e[r]));
            assert_eq!(m.p, floats::<12>(&e[p]));
            assert_eq!(
                (m.binning_x as i64, m.binning_y as i64),
                (int(e, "binning_x"), int(e, "binning_y"))
            );
        }
        Typed::NavSatFix(m) => {
            check_header(&m.header, &e["header"], ros1);
            assert_eq!(
                (m.status as i64, m.service as i64),
                (int(e, "status.status"), int(e, "status.service"))
            );
            assert_floats(
                &[m.latitude, m.longitude, m.altitude],
                &J::from(vec![
                    e["latitude"].clone(),
                    e["longitude"].clone(),
                    e["altitude"].clone(),
                ]),
                "lat/lon/alt",
            );
            assert_floats(
                &m.position_covariance,
                &e["position_covariance"],
                "position_covariance",
            );
            assert_eq!(
                m.position_covariance_type as i64,
                int(e, "position_covariance_type")
            );
        }
        Typed::VelodyneScan(m) => {
            check_header(&m.header, &e["header"], ros1);
            let packets = e["packets"].as_array().unwrap();
            assert_eq!(m.packets.len(), packets.len());
            for (p, x) in m.packets.iter().zip(packets) {
                assert_eq!(p.stamp_ns, stamp_ns(&x["stamp"]));
                assert_eq!(p.data, bytes_of(&x["data"]));
            }
        }
        Typed::Odometry(m) => {
            check_header(&m.header, &e["header"], ros1);
            assert_eq!(m.child_frame_id, text(e, "child_frame_id"));
            check_pose(&m.pose, &e["pose"]["pose"]);
            assert_floats(
                &m.pose_covariance,
                &e["pose"]["covariance"],
                "pose covariance",
            );
            check_twist(&m.twist, &e["twist"]["twist"]);
            assert_floats(
                &m.twist_covariance,
                &e["twist"]["covariance"],
                "twist covariance",
            );
        }
        Typed::PoseStamped(m) => {
            check_header(&m.header, &e["header"], ros1);
            check_pose(&m.pose, &e["pose"]);
        }
        Typed::PoseWithCovarianceStamped(m) => {
            check_header(&m.header, &e["header"], ros1);
            check_pose(&m.pose, &e["pose"]["pose"]);
            assert_floats(&m.covariance, &e["pose"]["covariance"], "covariance");
        }
        Typed::Twist(m) => check_twist(m, e),
        Typed::TwistStamped(m) => {
            check_header(&m.header, &e["header"], ros1);
            check_twist(&m.twist, &e["twist"]);
        }
        Typed::Tf(m) => {
            let list = e["transforms"].as_array().unwrap();
            assert_eq!(m.transforms.len(), list.len());
            for (t, x) in m.transforms.iter().zip(list) {
                check_header(&t.header, &x["header"], ros1);
                assert_eq!(t.child_frame_id, text(x, "child_frame_id"));
                check_vec(&t.translation, &x["transform"]["translation"]);
                check_quat(&t.rotation, &x["transform"]["rotation"]);
            }
        }
        Typed::Float32(v) => assert!(close(*v as f64, num(e, "data"))),
        Typed::Float64(v) => assert!(close(*v, num(e, "data"))),
    }
}

#[test]
fn peer_cases_cover_every_typed_kind_in_every_flavor() {
    let cases = cases();
    for kind in TypedKind::ALL {
        for (enc, be) in [
            (Encoding::Ros1, false),
            (Encoding::Cdr, false),
            (Encoding::Cdr, true),
        ] {
            let found = cases.iter().any(|c| {
                c.typed == Some(kind)
                    && c.encoding == enc
                    && (enc == Encoding::Ros1 || (c.data[1] == 0) == be)
            });
            assert!(found, "no peer case for {kind:?} {enc:?} big_endian={be}");
        }
    }
}

#[test]
fn dynamic_decoding_matches_rosbags() {
    for case in cases() {
        let codec = MessageCodec::new(&case.connection(true))
            .unwrap_or_else(|e| panic!("{}: {e}", case.name));
        let value = codec
            .decode(&case.data)
            .unwrap_or_else(|e| panic!("{}: {e}", case.name));
        compare(&value, &case.expected, &case.name);
    }
}

#[test]
fn typed_decoding_matches_rosbags() {
    for case in cases() {
        let Some(kind) = case.typed else { continue };
        let typed = decode_typed(kind, case.encoding, &case.data)
            .unwrap_or_else(|e| panic!("{}: {e}", case.name));
        assert_eq!(typed.kind(), kind);
        check_typed(&typed, &case.expected, case.encoding == Encoding::Ros1);
    }
}

#[test]
fn typed_kind_accepts_peer_connections() {
    for case in cases() {
        for with_md5 in [true, false] {
            let got = TypedKind::of(&case.connection(with_md5));
            assert_eq!(got, case.typed, "{} (md5 given: {with_md5})", case.name);
        }
    }
}

#[test]
fn ros1_md5sums_match_rosbags() {
    for case in cases().into_iter().filter(|c| c.encoding == Encoding::Ros1) {
        let reg = Registry::parse(&case.msg_type, &case.definition, case.format).unwrap();
        assert_eq!(
            Some(ros1_md5sum(&reg, None).unwrap()),
            case.md5sum,
            "{}",
            case.name
        );
        if let Some(kind) = case.typed {
            assert_eq!(
                Some(kind.ros1_md5sum()),
                case.md5sum.as_deref(),
                "{}",
                case.name
            );
        }
    }
}

#[test]
fn builtin_definitions_decode_peer_cdr_messages() {
    for case in cases().into_iter().filter(|c| c.encoding == Encoding::Cdr) {
        let Ok(codec) = MessageCodec::builtin(&case.msg_type, Encoding::Cdr) else {
            assert!(
                case.msg_type.starts_with("ugv_test/"),
                "{} has no built-in definition",
                case.name
            );
            continue;
        };
        let mut conn = case.connection(false);
        conn.definition.clear();
        conn.definition_format = DefinitionFormat::None;
        let from_conn = MessageCodec::new(&conn).unwrap();
        assert!(from_conn.uses_builtin());
        let value = codec
            .decode(&case.data)
            .unwrap_or_else(|e| panic!("{}: {e}", case.name));
        compare(&value, &case.expected, &format!("{} (built-in)", case.name));
        assert_eq!(from_conn.decode(&case.data).unwrap(), value);
    }
}

#[test]
fn typed_and_dynamic_agree_on_serialisation_shape() {
    // The Value tree serialises with serde (e.g. to JSON for `inspect`).
    let case = cases()
        .into_iter()
        .find(|c| c.msg_type == "ugv_test/msg/Everything")
        .unwrap();
    let value = MessageCodec::new(&case.connection(true))
        .unwrap()
        .decode(&case.data)
        .unwrap();
    let json = serde_json::to_value(&value).unwrap();
    assert_eq!(json["u64"], case.expected["u64"]);
    assert_eq!(json["inners"][2]["label"], "inner3");
}
