//! `ugvdata info` on real logs.

use crate::util::*;

#[test]
fn ros1_bag_json_matches_rosbags() {
    let bag = fixtures().join("ros1/test1.bag");
    let v = ugv!["info", bag, "--json"].ok().json();
    assert_eq!(v["format"], "ros1-bag");
    assert_eq!(v["lossy"], false);
    assert_eq!(v["indexed"], true);
    let e = oracle("ros1_expected.json");
    let topics = v["topics"].as_array().unwrap();
    assert_eq!(topics.len(), 3);
    for t in topics {
        let x = &e["test1.bag"][t["topic"].as_str().unwrap()];
        assert_eq!(t["count"], x["count"]);
        assert_eq!(t["first_ns"], x["first_ns"]);
        assert_eq!(t["last_ns"], x["last_ns"]);
        assert_eq!(
            t["type"].as_str().unwrap(),
            x["type"].as_str().unwrap().replace("/msg/", "/")
        );
    }
    assert_eq!(v["compression"]["bz2"], 10);
    assert_eq!(v["messages"], 16806);
}

#[test]
fn scan_agrees_with_index() {
    let bag = fixtures().join("ros1/example-lz4.bag");
    let a = ugv!["info", bag, "--json"].run().json();
    let b = ugv!["info", bag, "--json", "--scan"].run().json();
    assert_eq!(b["scanned"], true);
    for (x, y) in a["topics"]
        .as_array()
        .unwrap()
        .iter()
        .zip(b["topics"].as_array().unwrap())
    {
        assert_eq!(
            (&x["topic"], &x["count"], &x["first_ns"], &x["last_ns"]),
            (&y["topic"], &y["count"], &y["first_ns"], &y["last_ns"])
        );
    }
}

#[test]
fn truncated_pcap_exits_3_and_names_the_offset() {
    let p = fixtures().join("pcap/my.pcap");
    let v = ugv!["info", p, "--json"].code(3).json();
    assert_eq!(v["lossy"], true);
    let data = v["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/velodyne/data")
        .unwrap();
    assert_eq!(data["count"], 41);
    let problems = v["problems"].to_string();
    assert!(
        problems.contains("72426") && problems.contains("arp"),
        "{problems}"
    );
}

#[test]
fn truncated_bag_exits_3_with_recovered_counts() {
    let d = Dir::new();
    let bytes = std::fs::read(fixtures().join("ros1/example.bag")).unwrap();
    let cut = d.write("example.bag.active", &bytes[..bytes.len() / 2]);
    let v = ugv!["info", cut, "--json"].code(3).json();
    assert_eq!(v["indexed"], false);
    let n = v["messages"].as_u64().unwrap();
    assert!(n > 3000 && n < 8647, "{n}");
}
