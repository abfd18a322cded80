//! `ugvdata ingest`: the drive store's contents, determinism and failure behaviour.

use polars::prelude::*;
use ugvdata::store::table::read_table;

use crate::util::*;

fn f64_at(df: &DataFrame, col: &str, i: usize) -> f64 {
    df.column(col).unwrap().f64().unwrap().get(i).unwrap()
}

fn list_at(df: &DataFrame, col: &str, i: usize) -> Vec<f64> {
    let s = df
        .column(col)
        .unwrap()
        .list()
        .unwrap()
        .get_as_series(i)
        .unwrap();
    s.f64().unwrap().into_no_null_iter().collect()
}

#[test]
fn ros1_streams_hold_the_values_rosbags_decodes() {
    let d = Dir::new();
    let out = d.join("drive");
    let bag = fixtures().join("ros1/test1.bag");
    let v = ugv!["ingest", bag, "--out", out, "--json"].ok().json();
    let manifest = read_json(out.join("drive.json"));
    assert_eq!(manifest["schema"], "ugvdata/drive/2");
    assert_eq!(manifest["sources"][0]["files"][0]["size"], 1470835);
    assert_eq!(
        manifest["sources"][0]["files"][0]["sha256"],
        "fd759aa942a3ef549412ff724d15e7280a347a366996a012cf9079329ec28f4a"
    );
    let e = oracle("test1_values.json");
    for (stream, topic) in [
        ("imu", "/imu/data"),
        ("odom", "/husky_velocity_controller/odom"),
        ("gnss", "/fix"),
    ] {
        let s = &manifest["streams"][stream];
        assert_eq!(s["topic"], topic);
        assert_eq!(s["count"], e[topic]["count"], "{stream}");
        assert_eq!(s["clock"], "header");
        let df = read_table(&out.join(s["table"].as_str().unwrap())).unwrap();
        assert_eq!(df.height() as u64, e[topic]["count"].as_u64().unwrap());
        for row in e[topic]["rows"].as_array().unwrap() {
            let i = row["index"].as_u64().unwrap() as usize;
            let log = df
                .column("log_time_ns")
                .unwrap()
                .u64()
                .unwrap()
                .get(i)
                .unwrap();
            assert_eq!(
                log,
                row["log_time_ns"].as_u64().unwrap(),
                "{stream} row {i}"
            );
            let stamp = df
                .column("header_stamp_ns")
                .unwrap()
                .i64()
                .unwrap()
                .get(i)
                .unwrap();
            assert_eq!(
                stamp,
                row["header_stamp_ns"].as_i64().unwrap(),
                "{stream} row {i}"
            );
            let frame = df
                .column("frame_id")
                .unwrap()
                .str()
                .unwrap()
                .get(i)
                .unwrap()
                .to_string();
            assert_eq!(frame, row["frame_id"].as_str().unwrap());
            for (k, val) in row.as_object().unwrap() {
                match k.as_str() {
                    "index" | "log_time_ns" | "header_stamp_ns" | "frame_id" | "child_frame_id" => {
                    }
                    "status" => assert_eq!(
                        df.column("status").unwrap().i64().unwrap().get(i),
                        val.as_i64()
                    ),
                    "service" | "position_covariance_type" => {
                        assert_eq!(
                            df.column(k).unwrap().u32().unwrap().get(i).map(u64::from),
                            val.as_u64(),
                            "{k}"
                        )
                    }
                    _ if val.is_array() => {
                        let want: Vec<f64> = val
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|x| x.as_f64().unwrap())
                            .collect();
                        assert_eq!(list_at(&df, k, i), want, "{stream} row {i} {k}");
                    }
                    _ => assert_eq!(
                        f64_at(&df, k, i),
                        val.as_f64().unwrap(),
                        "{stream} row {i} {k}"
                    ),
                }
            }
        }
    }
    // the JSON summary agrees with the manifest
    let streams = v["streams"].as_array().unwrap();
    assert_eq!(streams.len(), 3);
    assert!(streams.iter().all(|s| s["role_source"] == "guessed"));
}

#[test]
fn reingest_is_byte_identical() {
    let d = Dir::new();
    let bag = fixtures().join("ros1/example-lz4.bag");
    let pcap = fixtures().join("pcap/velodyne_vlp16.pcap");
    let a = d.join("a");
    let b = d.join("b");
    for out in [&a, &b] {
        ugv!["ingest", bag, pcap, "--out", out].ok();
    }
    // the recorded digests are those of the files on disk
    let m = read_json(a.join("drive.json"));
    for (name, s) in m["streams"].as_object().unwrap() {
        let t = ugvdata::hash::sha256_file(&a.join(s["table"].as_str().unwrap()))
            .unwrap()
            .1;
        assert_eq!(s["table_sha256"].as_str().unwrap(), t, "{name}");
        if let Some(blob) = s["blob"].as_str() {
            let b = ugvdata::hash::sha256_file(&a.join(blob)).unwrap().1;
            assert_eq!(s["blob_sha256"].as_str().unwrap(), b, "{name}");
        }
    }
    let (ta, tb) = (tree(&a), tree(&b));
    assert!(
        ta.len() >= 10,
        "{:?}",
        ta.iter().map(|t| &t.0).collect::<Vec<_>>()
    );
    assert_eq!(ta, tb);
}

#[test]
fn pcap_packets_round_trip_through_the_blob_store() {
    let d = Dir::new();
    let out = d.join("drive");
    let pcap = fixtures().join("pcap/velodyne_vlp16.pcap");
    ugv!["ingest", pcap, "--out", out].ok();
    let m = read_json(out.join("drive.json"));
    let lidar = &m["streams"]["lidar"];
    assert_eq!(lidar["count"], 84);
    // Every packet is a reference into the capture: the blob file is its index only.
    assert_eq!(m["payloads"], "referenced");
    let blob_size = std::fs::metadata(out.join(lidar["blob"].as_str().unwrap()))
        .unwrap()
        .len();
    assert!(blob_size < 1000, "{blob_size} bytes");
    assert_eq!(lidar["clock"], "log");
    let df = read_table(&out.join(lidar["table"].as_str().unwrap())).unwrap();
    let drive = ugvdata::store::reader::Drive::open(&out).unwrap();
    let mut blobs = drive.blobs(&drive.manifest.streams["lidar"]).unwrap();
    // the packets, in capture order, equal the UDP payloads of the capture (Ethernet+IPv4+UDP
    // headers are 42 bytes; a pcap record header 16; the file header 24)
    let raw = std::fs::read(&pcap).unwrap();
    let mut payloads = Vec::new();
    let mut pos = 24;
    while pos + 16 <= raw.len() {
        let incl = u32::from_le_bytes(raw[pos + 8..pos + 12].try_into().unwrap()) as usize;
        let frame = &raw[pos + 16..pos + 16 + incl];
        if frame.len() == 42 + 1206 {
            payloads.push(frame[42..].to_vec());
        }
        pos += 16 + incl;
    }
    assert_eq!(payloads.len(), 84);
    let col = |n: &str| df.column(n).unwrap().u32().unwrap().clone();
    let refs = ugvdata::store::table::blob_refs(&df).unwrap();
    for (i, payload) in payloads.iter().enumerate() {
        assert_eq!(blobs.get(refs[i]).unwrap(), &payload[..], "packet {i}");
        let dev = col("device_time_us").get(i).unwrap();
        assert_eq!(
            dev,
            u32::from_le_bytes(payload[1200..1204].try_into().unwrap())
        );
    }
}

#[test]
fn failed_ingest_leaves_nothing() {
    let d = Dir::new();
    let junk = d.write("junk.bag", b"not a bag at all");
    let out = d.join("drive");
    let good = fixtures().join("ros1/example.bag");
    let err = ugv!["ingest", good, junk, "--out", out].code(1).stderr;
    assert!(err.contains("junk.bag"), "{err}");
    assert_eq!(d.names(), ["junk.bag"], "nothing but the input remains");
}

#[test]
fn existing_output_needs_force() {
    let d = Dir::new();
    let out = d.join("drive");
    let bag = fixtures().join("ros1/example-unsorted-chunks.bag");
    ugv!["ingest", bag, "--out", out].ok();
    let err = ugv!["ingest", bag, "--out", out].code(1).stderr;
    assert!(err.contains("already exists"), "{err}");
    ugv!["ingest", bag, "--out", out, "--force"].ok();
    let m = read_json(out.join("drive.json"));
    assert_eq!(m["streams"]["raw_foo"]["count"], 3);
    assert_eq!(
        m["streams"]["raw_foo"]["out_of_order"], 1,
        "unsorted chunks are reported"
    );
}

#[test]
fn truncated_bag_ingest_exits_3_and_keeps_what_was_intact() {
    let d = Dir::new();
    let bytes = std::fs::read(fixtures().join("ros1/test1.bag")).unwrap();
    let cut = d.write("test1.bag.active", &bytes[..bytes.len() * 2 / 3]);
    let out = d.join("drive");
    let v = ugv!["ingest", cut, "--out", out, "--json"].code(3).json();
    assert_eq!(v["lossy"], true);
    let m = read_json(out.join("drive.json"));
    assert_eq!(m["lossy"], true);
    assert!(!m["sources"][0]["damage"].as_array().unwrap().is_empty());
    let imu = m["streams"]["imu"]["count"].as_u64().unwrap();
    assert!(imu > 5000 && imu < 11865, "{imu}");
}

#[test]
fn pipeline_roles_override_guesses_and_bad_configs_name_the_key() {
    let d = Dir::new();
    let cfg = d.write("p.toml", "[ingest.roles]\n\"/husky_velocity_controller/odom\" = \"wheel_odom\"\n\"/fix\" = \"ignore\"\n");
    let out = d.join("drive");
    let bag = fixtures().join("ros1/test1.bag");
    let v = ugv!["ingest", bag, "--pipeline", cfg, "--out", out, "--json"]
        .ok()
        .json();
    let names: Vec<&str> = v["streams"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, vec!["imu", "wheel_odom"]);
    std::fs::write(&cfg, "[ingest.roles]\n\"/fix\" = \"gps\"\n").unwrap();
    let err = ugv!["ingest", bag, "--pipeline", cfg, "--out", out, "--force"]
        .code(1)
        .stderr;
    assert!(
        err.contains("gps") && err.contains("gnss") && err.contains("p.toml"),
        "{err}"
    );
}

#[test]
fn gpl_logs_from_shared_ingest_with_their_counts() {
    // evo's files are GPL-3.0, so they stay in ../shared and are read from there when present
    let Some(shared) = shared() else { return };
    let d = Dir::new();
    let cases = [
        (
            "ros2-bag/evo/nav2_turtlebot.mcap",
            vec![
                ("odom", 2639),
                ("tf", 5422),
                ("tf_static", 1),
                ("ground_truth", 135),
            ],
        ),
        (
            "ros2-bag/evo/tf_example",
            vec![("tf", 517), ("tf_static", 1)],
        ),
        (
            "ros1-bag/evo/tf_example.bag",
            vec![("tf", 517), ("tf_static", 1)],
        ),
        ("ros1-bag/imu_tools/sparkfun_razor.bag", vec![("imu", 2144)]),
    ];
    for (i, (input, streams)) in cases.iter().enumerate() {
        let out = d.join(format!("d{i}"));
        ugv!["ingest", shared.join(input), "--out", out, "--json"]
            .ok()
            .json();
        let m = read_json(out.join("drive.json"));
        for (name, n) in streams {
            assert_eq!(m["streams"][name]["count"], *n, "{input} {name}");
            assert_eq!(m["streams"][name]["decode_errors"], 0, "{input} {name}");
        }
    }
    // the same TF log as ROS1 bag and as rosbag2 gives the same transforms
    let a = read_table(&d.join("d1/tables/tf.parquet")).unwrap();
    let b = read_table(&d.join("d2/tables/tf.parquet")).unwrap();
    for col in [
        "header_stamp_ns",
        "frame_id",
        "child_frame_id",
        "x",
        "y",
        "qw",
    ] {
        assert!(
            a.column(col).unwrap().equals(b.column(col).unwrap()),
            "{col}"
        );
    }
}

#[test]
fn nebula_db3_without_definitions_ingests_velodyne_scans() {
    // a Humble-era rosbag2 (metadata v5) whose db3 has no message_definitions table: the
    // built-in VelodyneScan definition decodes it
    let d = Dir::new();
    let out = d.join("drive");
    let bag = fixtures().join("rosbag2/nebula_velodyne/vlp16/1673400471837873222");
    ugv!["ingest", bag, "--out", out].ok();
    let m = read_json(out.join("drive.json"));
    let lidar = &m["streams"]["lidar"];
    assert_eq!(lidar["count"], 4);
    assert_eq!(lidar["kind"], "velodyne_scan");
    assert_eq!(lidar["log_time"]["first_ns"], 1673400471837873222i64);
    assert_eq!(
        lidar["log_time"]["last_ns"],
        1673400471837873222i64 + 300143486
    );
    let df = read_table(&out.join(lidar["table"].as_str().unwrap())).unwrap();
    let scans = df.column("scan_index").unwrap().u64().unwrap().clone();
    let mut per_scan = [0u32; 4];
    for s in scans.into_no_null_iter() {
        per_scan[s as usize] += 1;
    }
    assert!(
        per_scan.iter().all(|&n| (150..=151).contains(&n)),
        "{per_scan:?}"
    );
    assert_eq!(df.height() as u64, lidar["rows"].as_u64().unwrap());
    // every packet is a VLP-16 (0x22) dual-return (0x39) data packet
    let drive = ugvdata::store::reader::Drive::open(&out).unwrap();
    let mut blobs = drive.blobs(&drive.manifest.streams["lidar"]).unwrap();
    for (i, r) in ugvdata::store::table::blob_refs(&df)
        .unwrap()
        .into_iter()
        .enumerate()
    {
        let p = blobs.get(r).unwrap();
        assert_eq!(
            (p.len(), p[0], p[1], p[1204], p[1205]),
            (1206, 0xff, 0xee, 0x39, 0x22),
            "packet {i}"
        );
    }
}

#[test]
fn a_topic_split_across_files_is_one_stream() {
    let d = Dir::new();
    let out = d.join("drive");
    // Two recordings of one topic and type (/imu/data, sensor_msgs/Imu).
    let (a, b) = (
        fixtures().join("ros1/test1.bag"),
        fixtures().join("ros1/test2.bag"),
    );
    ugv!["ingest", a, b, "--out", out].ok();
    let m = read_json(out.join("drive.json"));
    assert_eq!(m["streams"]["imu"]["count"], 11865 + 3061);
    assert_eq!(m["streams"]["imu"]["sources"], serde_json::json!([0, 1]));
    // the second file starts over in time: reported, not hidden
    assert_eq!(m["streams"]["imu"]["out_of_order"], 1);
}

#[test]
fn regression_a_copy_of_the_same_bag_was_ingested_twice() {
    // A copy has its own inode: caught by content (the sha256 the manifest records).
    let d = Dir::new();
    let bag = fixtures().join("ros1/test2.bag");
    let copy = d.copy_fixture("ros1/test2.bag", "copy-of-test2.bag");
    let out = d.join("drive");
    let err = ugv!["ingest", bag, copy, "--out", out].code(1).stderr;
    assert!(err.contains("have the same content (sha256"), "{err}");
    assert!(!out.exists());
    assert_eq!(d.names().len(), 1, "nothing left");
}

/// A ROS1 bag with one `nav_msgs/OccupancyGrid` (a type with no typed fast path).
fn occupancy_grid_bag(path: &std::path::Path, stamp_sec: u32, stamp_nsec: u32) {
    use ugv_formats::msg::Ros1Definition;
    use ugv_formats::write::ros1bag::{BagCompression, BagWriter};
    let text = "Header header\nMapMetaData info\nint8[] data\n\
================================================================================\n\
MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
================================================================================\n\
MSG: nav_msgs/MapMetaData\ntime map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n\
================================================================================\n\
MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
================================================================================\n\
MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
    let def = Ros1Definition {
        msg_type: "nav_msgs/OccupancyGrid".into(),
        text: text.into(),
        md5sum: "3381f2d731d4076ec5c71b0759edbe4e".into(),
    };
    let mut m = Vec::new();
    m.extend(7u32.to_le_bytes()); // seq
    m.extend(stamp_sec.to_le_bytes());
    m.extend(stamp_nsec.to_le_bytes());
    m.extend(3u32.to_le_bytes());
    m.extend(b"map");
    m.extend([0u8; 8]); // map_load_time
    m.extend(0.05f32.to_le_bytes());
    m.extend(2u32.to_le_bytes());
    m.extend(2u32.to_le_bytes());
    for v in [0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
        m.extend(v.to_le_bytes());
    }
    m.extend(4u32.to_le_bytes());
    m.extend([0u8, 100, 255, 0]);
    let f = std::fs::File::create(path).unwrap();
    let mut w = BagWriter::new(f, BagCompression::None).unwrap();
    let c = w.add_connection("/map", &def, true);
    w.write(c, 1_700_000_010_000_000_000, &m).unwrap();
    // A namespaced topic as real robots have them (longer than any fixed column).
    let c = w.add_connection(
        "/robot_1/navigation/global_costmap/costmap_full_resolution",
        &def,
        false,
    );
    w.write(c, 1_700_000_011_000_000_000, &m).unwrap();
    w.finish().unwrap();
}

#[test]
fn regression_raw_occupancy_grid_rows_had_a_null_header_stamp() {
    let d = Dir::new();
    let bag = d.join("map.bag");
    occupancy_grid_bag(&bag, 1_700_000_000, 250);
    let out = d.join("drive");
    ugv!["ingest", bag, "--out", out].ok();
    let manifest = read_json(out.join("drive.json"));
    let (_, s) = manifest["streams"]
        .as_object()
        .unwrap()
        .iter()
        .find(|(_, s)| s["topic"] == "/map")
        .unwrap();
    let df = read_table(&out.join(s["table"].as_str().unwrap())).unwrap();
    assert_eq!(df.height(), 1);
    let h = df.column("header_stamp_ns").unwrap().i64().unwrap().get(0);
    assert_eq!(h, Some(1_700_000_000_000_000_250));
    let log = df
        .column("log_time_ns")
        .unwrap()
        .cast(&DataType::Int64)
        .unwrap();
    assert_eq!(log.i64().unwrap().get(0), Some(1_700_000_010_000_000_000));
}

#[test]
fn regression_ingest_text_columns_misaligned_with_long_names() {
    // A namespaced topic runs past the old fixed 24/40-character columns.
    let d = Dir::new();
    let out = d.join("drive");
    let bag = d.join("map.bag");
    occupancy_grid_bag(&bag, 1_700_000_000, 250);
    let text = ugv!["ingest", bag, "--out", out].ok().stdout;
    let rows: Vec<&str> = text.lines().filter(|l| l.contains(" msgs  ")).collect();
    assert_eq!(rows.len(), 2, "{text}");
    let col = |l: &str, pat: &str| l.find(pat).unwrap();
    let first_msgs = col(rows[0], " msgs  ");
    let first_role = col(rows[0], "  role ");
    for r in &rows {
        assert_eq!(col(r, " msgs  "), first_msgs, "{text}");
        assert_eq!(col(r, "  role "), first_role, "{text}");
    }
}

/// A copy of the nebula VLP-16 rosbag2 bag with an empty `serialization_format` (metadata and
/// topics table), as some of nebula's own test bags have.
fn nebula_with_empty_format(root: &std::path::Path) -> std::path::PathBuf {
    let src = fixtures().join("rosbag2/nebula_velodyne/vlp16/1673400471837873222");
    let dir = root.join("bag");
    std::fs::create_dir(&dir).unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
    }
    let meta = dir.join("metadata.yaml");
    let text = std::fs::read_to_string(&meta)
        .unwrap()
        .replace("serialization_format: cdr", "serialization_format: \"\"");
    std::fs::write(&meta, text).unwrap();
    let db = rusqlite::Connection::open(dir.join("1673400471837873222_0.db3")).unwrap();
    db.execute("UPDATE topics SET serialization_format = ''", [])
        .unwrap();
    dir
}

#[test]
fn regression_empty_serialization_format_was_stored_raw() {
    let d = Dir::new();
    let bag = nebula_with_empty_format(d.path());
    let out = d.join("drive");
    ugv!["ingest", bag, "--out", out].ok();
    let m = read_json(out.join("drive.json"));
    let (_, s) = m["streams"]
        .as_object()
        .unwrap()
        .iter()
        .find(|(_, s)| s["topic"] == "/velodyne_packets")
        .unwrap();
    assert_eq!(s["kind"], "velodyne_scan", "{s}");
    assert_eq!(s["count"], 4);
    let problems: Vec<&str> = m["problems"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap())
        .collect();
    assert!(
        problems
            .iter()
            .any(|p| p.starts_with("warning:") && p.contains("read as CDR")),
        "{problems:?}"
    );
    assert_eq!(m["lossy"], false);
    // And `lidar` finds the scans on the bag itself.
    ugv!["lidar", bag, "--out", d.join("scans")].ok();
}

/// Opening a pcap scans it for the summary; that pass kept every page it touched resident,
/// so ingesting a 572 MB capture peaked at 567 MB of RSS (issue #21's bag + pcap bench).
/// Peak RSS is compared between a small and a large capture, so what does not grow with the
/// file (the binary's own pages, buffers) cancels out.
#[cfg(target_os = "linux")]
#[test]
fn regression_opening_a_pcap_held_the_whole_capture_resident() {
    use ugv_formats::write::pcap::{Endpoint, PcapWriter};
    let d = Dir::new();
    let capture = |name: &str, packets: u32| {
        let cap = d.join(name);
        let file = std::io::BufWriter::new(std::fs::File::create(&cap).unwrap());
        let mut w = PcapWriter::new(file).unwrap();
        let (src, dst) = (
            Endpoint {
                ip: [192, 168, 1, 201],
                port: 2368,
            },
            Endpoint {
                ip: [255, 255, 255, 255],
                port: 2368,
            },
        );
        let mut packet = vec![0u8; 1206];
        for i in 0..packets {
            packet[..4].copy_from_slice(&i.to_le_bytes());
            w.write_udp(
                1_700_000_000_000_000_000 + i as i64 * 1_327_000,
                src,
                dst,
                &packet,
            )
            .unwrap();
        }
        w.finish().unwrap();
        cap
    };
    let small = capture("small.pcap", 8_000);
    let big = capture("big.pcap", 140_000);
    let size = std::fs::metadata(&big).unwrap().len();
    assert!(size > 160 << 20, "{size}");
    let peak = |cap: &std::path::Path, copy: bool| {
        let out = d.join(format!(
            "drive-{}-{copy}",
            cap.file_stem().unwrap().to_string_lossy()
        ));
        let mut c = ugv!["ingest", cap, "--out", &out];
        if copy {
            c = c.arg("--copy-payloads");
        }
        let (code, peak_kib) = c.spawn().wait_sampled_hwm_kib();
        assert_eq!(code, 0);
        peak_kib * 1024
    };
    for copy in [false, true] {
        let (a, b) = (peak(&small, copy), peak(&big, copy));
        assert!(
            b.saturating_sub(a) < size / 2,
            "copy {copy}: peak RSS {} MiB for a {} MiB capture, {} MiB for a small one",
            b >> 20,
            size >> 20,
            a >> 20
        );
    }
}
