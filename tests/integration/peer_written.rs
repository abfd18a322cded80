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

#[test]
fn every_container_ingests_to_identical_stores_with_the_peer_values() {
    let d = Dir::new();
    let mut first: Option<Vec<(String, Vec<u8>)>> = None;
    let e = expected();
    for c in CONTAINERS {
        let out = d.join(format!("drive-{c}"));
        let input = fixtures().join("peer-written").join(c);
        ugv!["ingest", input, "--out", out].ok();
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
