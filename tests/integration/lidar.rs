//! `ugvdata lidar`: scans, points and range images from real captures.

use ugvdata::store::table::read_table;

use crate::util::*;

fn npy_shape(path: &std::path::Path) -> Vec<usize> {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..6], b"\x93NUMPY");
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
    assert!(header.contains("'descr': '<f4'"), "{header}");
    let shape = header
        .split("'shape': (")
        .nth(1)
        .unwrap()
        .split(')')
        .next()
        .unwrap();
    let dims: Vec<usize> = shape
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    assert_eq!(
        b.len(),
        10 + hlen + dims.iter().product::<usize>() * 4,
        "data size matches the header"
    );
    dims
}

#[test]
fn regression_lidar_ignored_the_configured_pcap_ports() {
    // The capture's data packets go to UDP 2368: on another port there are none, and the
    // message says which port was searched; on the right one, the same packets as the default.
    let d = Dir::new();
    let pcap = fixtures().join("pcap/velodyne_vlp16.pcap");
    let e = ugv!["lidar", pcap, "--out", d.join("a"), "--data-port", "9999"]
        .code(1)
        .stderr;
    assert!(
        e.contains("no Velodyne data packets found on UDP port 9999 (--data-port sets it)"),
        "{e}"
    );
    let v = ugv![
        "lidar",
        pcap,
        "--out",
        d.join("b"),
        "--data-port",
        "2368",
        "--json"
    ]
    .ok()
    .json();
    assert_eq!(v["packets"], 84);
    // One cut-angle rule for the command and the recipe: [0, 360).
    let e = ugv!["lidar", pcap, "--out", d.join("c"), "--cut-angle", "360"]
        .code(1)
        .stderr;
    assert!(
        e.contains("cut_angle_deg = 360: 0 to 360 (exclusive)"),
        "{e}"
    );
}

#[test]
fn pcap_to_parquet_points_and_range_images() {
    let d = Dir::new();
    let out = d.join("scans");
    let pcap = fixtures().join("pcap/velodyne_vlp16.pcap");
    let v = ugv!["lidar", pcap, "--out", out, "--json"].ok().json();
    assert_eq!(v["model"], "VLP-16");
    assert_eq!(v["packets"], 84);
    let scans = v["scans"].as_array().unwrap();
    assert!(!scans.is_empty());
    for s in scans {
        for k in ["index", "stamp_ns", "packets", "points", "complete"] {
            assert!(!s[k].is_null(), "{k} in {s}");
        }
    }
    let total_packets: u64 = scans.iter().map(|s| s["packets"].as_u64().unwrap()).sum();
    // a packet whose blocks straddle the cut counts in both scans
    assert!(
        (84..84 + scans.len() as u64).contains(&total_packets),
        "every packet lands in a scan: {total_packets}"
    );
    let pts = read_table(&out.join("points.parquet")).unwrap();
    let total_points: u64 = scans.iter().map(|s| s["points"].as_u64().unwrap()).sum();
    assert_eq!(pts.height() as u64, total_points);
    assert_eq!(
        npy_shape(&out.join("range_images.npy")),
        vec![scans.len(), 2, 16, 900]
    );
    // every range in the table is within the configured limits
    let r = pts.column("range_m").unwrap().f32().unwrap();
    assert!(r.into_no_null_iter().all(|x| (0.3..=300.0).contains(&x)));
    // scans.json on disk equals the --json summary
    let on_disk = read_json(out.join("scans.json"));
    assert_eq!(on_disk, v);
}

#[test]
fn export_is_deterministic_and_pcd_headers_match() {
    let d = Dir::new();
    let bag = fixtures().join("rosbag2/nebula_velodyne/vlp16/1673400471837873222");
    let a = d.join("a");
    let b = d.join("b");
    for out in [&a, &b] {
        ugv![
            "lidar",
            bag,
            "--out",
            out,
            "--format",
            "pcd",
            "--cut-angle",
            "0"
        ]
        .ok();
    }
    assert_eq!(tree(&a), tree(&b));
    let summary = read_json(a.join("scans.json"));
    assert_eq!(summary["return_mode"], "dual");
    assert_eq!(
        summary["packets"], 603,
        "4 VelodyneScans of 150-151 packets"
    );
    for s in summary["scans"].as_array().unwrap() {
        let name = format!("scan-{:06}.pcd", s["index"].as_u64().unwrap());
        let pcd = std::fs::read(a.join(&name)).unwrap();
        let text = String::from_utf8_lossy(&pcd[..200]);
        let n = s["points"].as_u64().unwrap();
        assert!(text.contains(&format!("POINTS {n}\n")), "{name}: {text}");
        let header_len = pcd.windows(12).position(|w| w == b"DATA binary\n").unwrap() + 12;
        assert_eq!(pcd.len() - header_len, n as usize * 22, "{name}");
    }
}

#[test]
fn png_export_writes_16_bit_range_images() {
    let d = Dir::new();
    let out = d.join("png");
    let pcap = fixtures().join("pcap/velodyne_example.pcap");
    ugv!["lidar", pcap, "--out", out, "--format", "png"].ok();
    let img = image::open(out.join("range-000000.png")).unwrap();
    assert_eq!((img.width(), img.height()), (900, 16));
    assert!(matches!(img, image::DynamicImage::ImageLuma16(_)));
    let max = img.to_luma16().pixels().map(|p| p.0[0]).max().unwrap();
    assert!(max > 0, "some returns");
}

#[test]
fn damaged_capture_exits_3_and_unknown_topic_is_named() {
    let d = Dir::new();
    let pcap = fixtures().join("pcap/my.pcap");
    let out = d.join("x");
    let v = ugv!["lidar", pcap, "--out", out, "--json"].code(3).json();
    assert_eq!(v["lossy"], true);
    assert!(
        v["scans"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["complete"] == false),
        "dropped packets leave no complete scan"
    );
    let bag = fixtures().join("ros1/test1.bag");
    let err = ugv!["lidar", bag, "--out", d.join("y")].code(1).stderr;
    assert!(
        err.contains("no Velodyne packets") && err.contains("--topic"),
        "{err}"
    );
}

#[test]
fn veloview_frames_and_raw_payloads_from_shared() {
    let Some(shared) = shared() else { return };
    let d = Dir::new();
    let pcap = shared.join("velodyne-pcap/veloview/vlp-16-test-90deg-1-50-frames.pcap");
    let out = d.join("vv");
    let v = ugv![
        "lidar",
        pcap,
        "--out",
        out,
        "--cut-angle",
        "0",
        "--min-range",
        "0",
        "--json",
        "--calibration",
        shared.join("velodyne-pcap/veloview/VLP-16.xml")
    ]
    .ok()
    .json();
    // VeloView's own expectations (Testing/vlp-16.test): 52 frames, these point counts
    let scans = v["scans"].as_array().unwrap();
    assert_eq!(scans.len(), 52);
    for (i, n) in [(0, 5736), (2, 13898), (16, 13860), (51, 274)] {
        assert_eq!(scans[i]["points"], n, "frame {i}");
    }
    let raw = shared.join("velodyne-pcap/einride-vlp16-go/recording.bin");
    let v = ugv![
        "lidar",
        raw,
        "--raw-payloads",
        "--out",
        d.join("raw"),
        "--json"
    ]
    .ok()
    .json();
    assert_eq!(v["packets"], 1000);
    assert!(
        v["scans"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["complete"] == true)
            .count()
            >= 12
    );
}
