//! The same drive written by five peer writers (rosbags ROS1/rosbag2, mcap-ros1, mcap-ros2)
//! ingests to byte-identical tables and blobs, holding the values the peers wrote
//! (`fixtures/peer-written/expected.json`, from `generate.py`).

use ugvdata::store::table::read_table;

use crate::util::*;

const CONTAINERS: [&str; 7] = [
    "ros1.bag",
    "ros1-lz4.bag",
    "ros1-bz2.bag",
    "ros2_sqlite3",
    "ros2_mcap",
    "ros1.mcap",
    "ros2.mcap",
];

fn expected() -> serde_json::Value {
    read_json(fixtures().join("peer-written/expected.json"))
}

fn num(v: &serde_json::Value) -> f64 {
    match v {
        serde_json::Value::String(s) => s.parse().unwrap(),
        other => other.as_f64().unwrap(),
    }
}

/// Every payload of every stream reads the same from the two stores (one copied, one
/// referencing its inputs: in a rosbag2 directory, files after metadata.yaml).
fn same_payloads(copied: &std::path::Path, referenced: &std::path::Path, c: &str) {
    use ugvdata::store::reader::Drive;
    let (a, b) = (
        Drive::open(copied).unwrap(),
        Drive::open(referenced).unwrap(),
    );
    let mut n = 0;
    for (name, s) in &a.manifest.streams {
        if s.blob.is_none() {
            assert_eq!(
                s.table_sha256, b.manifest.streams[name].table_sha256,
                "{c} {name}"
            );
            continue;
        }
        let cols = ["blob_chunk", "blob_offset", "blob_len"];
        let refs = a.read_columns(s, &cols).unwrap().blob_refs().unwrap();
        let sb = &b.manifest.streams[name];
        let refs_b = b.read_columns(sb, &cols).unwrap().blob_refs().unwrap();
        let (mut ra, mut rb) = (a.blobs(s).unwrap(), b.blobs(sb).unwrap());
        for (x, y) in refs.iter().zip(&refs_b) {
            assert_eq!(ra.get(*x).unwrap(), rb.get(*y).unwrap(), "{c} {name}");
            n += 1;
        }
    }
    assert!(n > 20, "{c}: {n} payloads");
}

#[test]
fn every_container_ingests_to_identical_stores_with_the_peer_values() {
    let d = Dir::new();
    let mut first: Option<Vec<(String, Vec<u8>)>> = None;
    let e = expected();
    for c in CONTAINERS {
        let out = d.join(format!("drive-{c}"));
        let input = fixtures().join("peer-written").join(c);
        // Copied payloads, so the blob files too are the same whatever held them.
        ugv!["ingest", &input, "--out", &out, "--copy-payloads"].ok();
        let referenced = d.join(format!("drive-{c}-referenced"));
        ugv!["ingest", &input, "--out", &referenced].ok();
        same_payloads(&out, &referenced, c);
        let data: Vec<(String, Vec<u8>)> = tree(&out)
            .into_iter()
            .filter(|(n, _)| n != "drive.json")
            .collect();
        assert!(data.len() >= 17, "{c}");
        match &first {
            None => first = Some(data),
            Some(f) => assert!(
                f == &data,
                "{c}: tables/blobs differ from {}",
                CONTAINERS[0]
            ),
        }

        // values of the wheel odometry and the steering command, as the peers wrote them
        let m = read_json(out.join("drive.json"));
        let odom =
            read_table(&out.join(m["streams"]["wheel_odom"]["table"].as_str().unwrap())).unwrap();
        let want = &e["topics"]["/wheel/odom"]["messages"];
        assert_eq!(odom.height(), want.as_array().unwrap().len(), "{c}");
        for (i, msg) in want.as_array().unwrap().iter().enumerate() {
            let f = &msg["fields"];
            let col = |n: &str| odom.column(n).unwrap().f64().unwrap().get(i).unwrap();
            assert_eq!(
                odom.column("log_time_ns").unwrap().u64().unwrap().get(i),
                msg["log_time_ns"].as_u64(),
                "{c}"
            );
            assert_eq!(
                odom.column("header_stamp_ns")
                    .unwrap()
                    .i64()
                    .unwrap()
                    .get(i),
                f["header.stamp_ns"].as_i64()
            );
            assert_eq!(col("x"), num(&f["pose.position.x"]), "{c} row {i}");
            assert_eq!(col("qw"), num(&f["pose.orientation.w"]), "{c} row {i}");
            assert_eq!(col("wz"), num(&f["twist.angular.z"]), "{c} row {i}");
            let cov: Vec<f64> = odom
                .column("pose_covariance")
                .unwrap()
                .list()
                .unwrap()
                .get_as_series(i)
                .unwrap()
                .f64()
                .unwrap()
                .into_no_null_iter()
                .collect();
            let want_cov: Vec<f64> = f["pose_covariance"]
                .as_array()
                .unwrap()
                .iter()
                .map(num)
                .collect();
            assert_eq!(cov, want_cov, "{c} row {i}");
        }
        let steer =
            read_table(&out.join(m["streams"]["steering"]["table"].as_str().unwrap())).unwrap();
        assert_eq!(m["streams"]["steering"]["topic"], "/teleop/cmd_vel");
        let want = &e["topics"]["/teleop/cmd_vel"]["messages"];
        for (i, msg) in want.as_array().unwrap().iter().enumerate() {
            let wz = steer.column("wz").unwrap().f64().unwrap().get(i).unwrap();
            assert_eq!(wz, num(&msg["fields"]["angular.z"]), "{c} row {i}");
            assert_eq!(
                steer
                    .column("header_stamp_ns")
                    .unwrap()
                    .i64()
                    .unwrap()
                    .get(i),
                None,
                "Twist has no header"
            );
        }
    }
}
