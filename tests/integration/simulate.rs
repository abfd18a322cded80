//! `ugvdata simulate` and `ugvdata demo`: deterministic drives that other tools read (Python
//! rosbags, mcap + mcap-ros1-support, velodyne_decoder) with the simulated values, and that
//! `info` and `ingest` read like any recorded log.

use std::path::Path;
use std::process::Command;

use crate::util::*;

/// `simulate --out <out> <extra>` on `threads` rayon threads; asserts exit 0.
fn simulate(out: &Path, extra: &[&str], threads: &str) {
    ugv!["simulate", "--out", out]
        .args(extra)
        .env("RAYON_NUM_THREADS", threads)
        .ok();
}

/// The run's `simulate.json`.
fn summary(dir: &Path) -> serde_json::Value {
    read_json(dir.join("simulate.json"))
}

const SHORT: &[&str] = &[
    "--seconds",
    "3",
    "--seed",
    "11",
    "--format",
    "both",
    "--lidar-pcap",
    "--truth-seconds",
    "1",
];

#[test]
fn same_options_give_byte_identical_files_on_any_thread_count() {
    let d = Dir::new();
    let (a, b) = (d.join("a"), d.join("b"));
    simulate(&a, SHORT, "1");
    simulate(&b, SHORT, "2");
    let (ta, tb) = (tree(&a), tree(&b));
    assert_eq!(ta.len(), tb.len());
    for ((na, ba), (nb, bb)) in ta.iter().zip(&tb) {
        assert_eq!(na, nb);
        if na == "simulate.json" {
            // Only the output path differs.
            let (mut ja, mut jb) = (summary(&a), summary(&b));
            ja["out"] = serde_json::Value::Null;
            jb["out"] = serde_json::Value::Null;
            assert_eq!(ja, jb);
        } else {
            assert!(ba == bb, "{na} differs between 1 and 2 threads");
        }
    }
    // A different seed is a different drive.
    let c = d.join("c");
    let mut other: Vec<&str> = SHORT.to_vec();
    other[3] = "12";
    simulate(&c, &other, "2");
    assert_ne!(
        std::fs::read(a.join("drive.bag")).unwrap(),
        std::fs::read(c.join("drive.bag")).unwrap()
    );
}

#[test]
fn info_and_ingest_read_simulated_drives_like_recorded_ones() {
    let d = Dir::new();
    let sim = d.join("sim");
    simulate(
        &sim,
        &[
            "--world",
            "campus",
            "--route",
            "unseen",
            "--seconds",
            "4",
            "--format",
            "both",
            "--lidar-pcap",
        ],
        "2",
    );
    let s = summary(&sim);
    assert_eq!(s["messages"]["/camera/image_raw/compressed"], 120);
    assert_eq!(s["messages"]["/gt/pose"], 40);
    assert_eq!(s["messages"]["/wheel/odom"], 200);
    assert_eq!(s["messages"]["/imu"], 400);
    assert_eq!(s["messages"]["/teleop/cmd_vel"], 80);
    // 754 packets a second, 1 position packet a second.
    let packets = s["lidar_packets"].as_u64().unwrap();
    assert!((3012..=3020).contains(&packets), "{packets}");
    assert_eq!(s["position_packets"], 4);
    for f in ["drive.bag", "drive.mcap"] {
        let info = ugv!["info", sim.join(f), "--json", "--scan"].ok().json();
        for t in info["topics"].as_array().unwrap() {
            let topic = t["topic"].as_str().unwrap();
            assert_eq!(t["count"], s["messages"][topic], "{f} {topic}");
        }
    }
    let info = ugv!["info", sim.join("velodyne.pcap"), "--json"]
        .ok()
        .json();
    let data = info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/velodyne/data")
        .unwrap()
        .clone();
    assert_eq!(data["count"].as_u64().unwrap(), packets);

    let pipeline = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/campus-environment.toml");
    let drive = d.join("drive");
    let j = ugv![
        "ingest",
        sim.join("drive.mcap"),
        "--pipeline",
        pipeline,
        "--out",
        drive,
        "--json"
    ]
    .ok()
    .json();
    let streams = j["streams"].as_array().unwrap();
    let role = |r: &str| {
        streams
            .iter()
            .find(|s| s["role"] == r)
            .unwrap_or_else(|| panic!("no {r} stream in {j}"))
    };
    assert_eq!(role("camera")["count"], 120);
    assert_eq!(role("ground_truth")["count"], 40);
    assert_eq!(role("visual_odom")["count"], 60);
    assert_eq!(role("wheel_odom")["count"], 200);
    assert!(streams.iter().all(|s| s["decode_errors"] == 0), "{j}");
    // The unseen route starts in the industrial area (x = −40 m).
    assert_eq!(
        s["region_share"]["industrial"], 1.0,
        "{}",
        s["region_share"]
    );
    let g = read_json(sim.join("regions.geojson"));
    let classes: Vec<&str> = g["features"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| f["properties"]["class"].as_str())
        .collect();
    assert_eq!(classes, ["industrial", "parking_lot", "off_road"]);
    // RFC 7946 geometry in WGS84 around the map origin; map-frame metres in the properties.
    let f = &g["features"][2];
    assert_eq!(
        f["properties"]["map_polygon"][0],
        serde_json::json!([100.0, -90.0])
    );
    let lon_lat = &f["geometry"]["coordinates"][0][0];
    let (lon, lat) = (lon_lat[0].as_f64().unwrap(), lon_lat[1].as_f64().unwrap());
    let lat0 = g["ugvdata:map_origin"]["lat"].as_f64().unwrap();
    let lon0 = g["ugvdata:map_origin"]["lon"].as_f64().unwrap();
    assert!((lat - (lat0 - 90.0 / 111_320.0)).abs() < 1e-9, "{lat}");
    assert!(
        (lon - (lon0 + 100.0 / (111_320.0 * lat0.to_radians().cos()))).abs() < 1e-9,
        "{lon}"
    );
}

#[test]
fn peer_tools_read_the_simulated_values() {
    let Some(py) = std::env::var_os("UGVDATA_PYTHON") else {
        eprintln!("note: UGVDATA_PYTHON is not set; rosbags/mcap/velodyne_decoder checks of simulated drives are skipped");
        return;
    };
    let ok = Command::new(&py)
        .args(["-c", "import rosbags, mcap, mcap_ros1, velodyne_decoder"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "UGVDATA_PYTHON={py:?} lacks rosbags/mcap/mcap-ros1-support/velodyne-decoder (tests/python/requirements.txt)");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_simulated.py");
    let d = Dir::new();
    for (name, args) in [
        (
            "corridor",
            &[
                "--world",
                "corridor",
                "--seconds",
                "3",
                "--seed",
                "4",
                "--bag-compression",
                "lz4",
            ][..],
        ),
        (
            "campus",
            &[
                "--world",
                "campus",
                "--route",
                "unseen",
                "--seconds",
                "3",
                "--seed",
                "5",
                "--bag-compression",
                "bz2",
            ][..],
        ),
    ] {
        let sim = d.join(name);
        let mut a: Vec<&str> = args.to_vec();
        a.extend(["--format", "both", "--lidar-pcap", "--truth-seconds", "1.5"]);
        simulate(&sim, &a, "2");
        let r = Cmd::new(&py).arg(&script).arg(&sim).ok().json();
        assert_eq!(r["bag"]["cmd_vel"], 60, "{name}: {r}");
        assert_eq!(r["mcap"]["gt_pose"], 30, "{name}: {r}");
        assert!(
            r["pcap"]["matched"].as_f64().unwrap() >= 0.99,
            "{name}: {r}"
        );
        assert!(
            r["pcap"]["max_range_error_m"].as_f64().unwrap() < 0.01,
            "{name}: {r}"
        );
        assert!(
            r["pcap"]["truth_points"].as_u64().unwrap() > 100_000,
            "{name}: {r}"
        );
    }
}

#[test]
fn bad_options_get_clear_errors() {
    let d = Dir::new();
    let out = d.join("x");
    let err = ugv!["simulate", "--out", out, "--seconds", "0"]
        .code(1)
        .stderr;
    assert!(err.contains("--seconds 0"), "{err}");
    assert!(!out.exists(), "a failed run left {}", out.display());
    let err = ugv!["simulate", "--out", out, "--world", "campus", "--route", "moon"]
        .code(1)
        .stderr;
    assert!(err.contains("unknown campus route `moon`"), "{err}");
    d.mkdir("x");
    let err = ugv!["simulate", "--out", out, "--seconds", "1"]
        .code(1)
        .stderr;
    assert!(
        err.contains("already exists") && err.contains("--force"),
        "{err}"
    );
    ugv!["simulate", "--out", out, "--world", "mars"].code(2);
}

#[test]
fn demo_runs_the_pipeline_and_says_where_outputs_are() {
    let d = Dir::new();
    let out = d.join("demo");
    let j = ugv![
        "demo",
        "--out",
        out,
        "--seed",
        "3",
        "--seconds",
        "3",
        "--json"
    ]
    .ok()
    .json();
    assert_eq!(j["seed"], 3);
    let steps: Vec<(String, String)> = j["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["stage"].as_str().unwrap().to_string(),
                s["drive"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let want = [
        ("simulate", "corridor"),
        ("ingest", "corridor"),
        ("lidar", "corridor"),
        ("build-dataset", "corridor"),
        ("evaluate-steering", "corridor"),
        ("evaluate-odometry", "corridor"),
        ("simulate", "campus"),
        ("ingest", "campus"),
        ("build-dataset", "campus"),
        ("evaluate-odometry", "campus"),
        ("release", "corridor"),
    ];
    assert_eq!(steps, want.map(|(a, b)| (a.to_string(), b.to_string())));
    for s in j["steps"].as_array().unwrap() {
        assert!(Path::new(s["output"].as_str().unwrap()).exists(), "{s}");
    }
    assert!(out.join("drives/corridor/drive.json").exists());
    assert!(out.join("lidar/corridor/scans.json").exists());
    assert!(out.join("datasets/corridor/train-000000.tar").exists());
    assert!(out.join("datasets/campus/manifest.json").exists());
    let rep = read_json(out.join("reports/campus/report.json"));
    let methods: Vec<&str> = rep["drives"][0]["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    // EASF with λ from the built-in scene classifier, beside the region labels'.
    assert_eq!(
        methods,
        ["wheel", "vo", "rigid_ekf", "easf", "easf_classifier"]
    );
    assert!(out.join("reports/corridor/report.md").exists());
    // The built-in NetGated over the corridor dataset, trunks shared across the conditions.
    let steer = read_json(out.join("reports/corridor-steering/report.json"));
    assert!(steer["samples"].as_u64().unwrap() >= 1, "{steer}");
    assert_eq!(steer["models"][0]["inference"]["trunks_shared"], true);
    assert!(out.join("models/netgated.onnx").exists());
    assert!(out
        .join("releases/corridor-steering-0.1.0/SHA256SUMS")
        .exists());
    assert!(j["steps"].as_array().unwrap().last().unwrap()["result"]
        .as_str()
        .unwrap()
        .ends_with("verify: OK"));
    // A second run replaces the first; a foreign directory is refused.
    ugv![
        "demo",
        "--out",
        out,
        "--seed",
        "4",
        "--seconds",
        "2",
        "--json"
    ]
    .ok()
    .json();
    let foreign = d.mkdir("mine");
    let err = ugv!["demo", "--out", foreign, "--seconds", "2"]
        .code(1)
        .stderr;
    assert!(err.contains("not an earlier demo output"), "{err}");
}

#[test]
fn raw_frames_on_request() {
    let d = Dir::new();
    let sim = d.join("raw");
    simulate(
        &sim,
        &["--seconds", "1", "--raw-images", "5", "--format", "mcap"],
        "2",
    );
    let s = summary(&sim);
    assert_eq!(s["messages"]["/camera/image_raw"], 5);
    assert_eq!(s["messages"]["/camera/image_raw/compressed"], 30);
    assert!(!sim.join("drive.bag").exists());
    let info = ugv!["info", sim.join("drive.mcap"), "--json", "--scan"]
        .ok()
        .json();
    let raw = info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/camera/image_raw")
        .unwrap()
        .clone();
    assert_eq!(raw["type"], "sensor_msgs/Image");
    assert_eq!(raw["count"], 5);
}

#[test]
fn lidar_stage_recovers_the_simulated_clock_offset_and_scans() {
    let d = Dir::new();
    let sim = d.join("sim");
    simulate(
        &sim,
        &["--seconds", "3", "--seed", "21", "--lidar-pcap"],
        "2",
    );
    let s = summary(&sim);
    let offset_s = s["lidar_device_offset_s"].as_f64().unwrap();
    assert!(
        offset_s.abs() > 1.0,
        "the corridor LiDAR clock is free-running: {offset_s}"
    );
    let j = ugv![
        "lidar",
        sim.join("velodyne.pcap"),
        "--out",
        d.join("scans"),
        "--json"
    ]
    .ok()
    .json();
    // Host − device: the packet is captured ~1.4 ms after its first firing.
    let host_minus_device_ms = j["clock"]["mean_offset_ns"].as_f64().unwrap() * 1e-6;
    let want_ms = -offset_s * 1e3;
    assert!(
        (host_minus_device_ms - want_ms - 1.43).abs() < 0.2,
        "{host_minus_device_ms} ms vs {want_ms} ms"
    );
    let scans = j["scans"].as_array().unwrap();
    // Each scan's host-clock stamp lands where the simulator put it: the last point's firing,
    // ~0.1 ms + one packet before the host captured the scan's last packet.
    for s in scans {
        let host = s["host_stamp_ns"].as_i64().unwrap();
        let captured = s["meta"]["last_packet_host_ns"].as_i64().unwrap();
        let lead_us = (captured - host) as f64 * 1e-3;
        assert!(
            (0.0..1500.0).contains(&lead_us),
            "host stamp {lead_us} µs before capture: {s}"
        );
    }
    // 10 Hz, cut behind the vehicle: 30 sweeps in 3 s, the first and last partial.
    assert!((30..=31).contains(&scans.len()), "{}", scans.len());
    let complete = scans.iter().filter(|s| s["complete"] == true).count();
    assert!(complete >= 28, "{complete} complete scans");
    for s in &scans[1..scans.len() - 1] {
        let p = s["packets"].as_u64().unwrap();
        // 75.4 packets a sweep; with block-level cuts the straddling packet counts in both.
        assert!((75..=77).contains(&p), "{s}");
    }
}
