//! Every JSON file and `--json` output ugvdata writes validates against its schema in schemas/.

use crate::util::*;

pub(crate) fn validator(name: &str) -> jsonschema::Validator {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("schemas")
        .join(name);
    let schema = read_json(&p);
    jsonschema::validator_for(&schema)
        .unwrap_or_else(|e| panic!("{name} is not a valid schema: {e}"))
}

pub(crate) fn assert_valid(v: &jsonschema::Validator, doc: &serde_json::Value, what: &str) {
    let errors: Vec<String> = v
        .iter_errors(doc)
        .map(|e| format!("{} at {}", e, e.instance_path))
        .collect();
    assert!(errors.is_empty(), "{what}: {errors:#?}");
}

#[test]
fn drive_manifests_validate() {
    let v = validator("drive-manifest.schema.json");
    let d = Dir::new();
    let cases: &[&[&str]] = &[
        &["ros1/test1.bag", "pcap/my.pcap"],
        &["ros1/embag-test.bag"],
        &["ros1/example.bag"],
        &["ros1/no-messages.bag"],
    ];
    for (i, inputs) in cases.iter().enumerate() {
        let out = d.join(format!("d{i}"));
        let o = ugv!["ingest"]
            .args(inputs.iter().map(|p| fixtures().join(p)))
            .arg("--out")
            .arg(&out)
            .run();
        assert!(o.code == 0 || o.code == 3, "{inputs:?}: {}", o.stderr);
        let m = read_json(out.join("drive.json"));
        assert_valid(&v, &m, &format!("{inputs:?}"));
    }
}

#[test]
fn info_json_validates() {
    let v = validator("info.schema.json");
    for f in [
        "ros1/test1.bag",
        "ros1/no-messages.bag",
        "pcap/my.pcap",
        "pcap/velodyne_example.pcap",
    ] {
        let p = fixtures().join(f);
        let doc = ugv!["info", p, "--json"].run().json();
        assert_valid(&v, &doc, f);
    }
}

#[test]
fn ingest_json_and_drive_info_validate() {
    let d = Dir::new();
    let out = d.join("d");
    let bag = fixtures().join("ros1/test2.bag");
    let doc = ugv!["ingest", bag, "--out", out, "--json"].ok().json();
    assert_valid(
        &validator("ingest-summary.schema.json"),
        &doc,
        "ingest --json",
    );
    let doc = ugv!["info", out, "--json"].ok().json();
    assert_valid(
        &validator("drive-manifest.schema.json"),
        &doc,
        "info <drive> --json",
    );
    let text = ugv!["info", out].run().stdout;
    assert!(
        text.contains("/jackal_velocity_controller/odom") && text.contains("3060"),
        "{text}"
    );
}

#[test]
fn lidar_summary_validates() {
    let v = validator("lidar-scans.schema.json");
    let d = Dir::new();
    for (i, f) in [
        "pcap/velodyne_vlp16.pcap",
        "pcap/my.pcap",
        "rosbag2/nebula_velodyne/vlp16/1673400471837873222",
    ]
    .iter()
    .enumerate()
    {
        let out = d.join(format!("l{i}"));
        let doc = ugv!["lidar", fixtures().join(f), "--out", out, "--json"]
            .run()
            .json();
        assert_valid(&v, &doc, f);
    }
}

#[test]
fn a_wrong_manifest_is_rejected() {
    // the schema is strict enough to catch a renamed or mistyped field
    let v = validator("drive-manifest.schema.json");
    let d = Dir::new();
    let out = d.join("d");
    ugv!["ingest", fixtures().join("ros1/test2.bag"), "--out", out].run();
    let mut m = read_json(out.join("drive.json"));
    m["streams"]["imu"]["count"] = serde_json::json!("many");
    assert!(!v.is_valid(&m));
}

#[test]
fn simulate_and_demo_reports_validate() {
    let d = Dir::new();
    let sim = d.join("sim");
    let doc = ugv![
        "simulate",
        "--world",
        "campus",
        "--seconds",
        "2",
        "--out",
        sim,
        "--lidar-pcap",
        "--json"
    ]
    .ok()
    .json();
    let v = validator("simulate-summary.schema.json");
    assert_valid(&v, &doc, "simulate --json");
    let file = read_json(sim.join("simulate.json"));
    assert_valid(&v, &file, "simulate.json");
    let mut bad = file.clone();
    bad["options"]["world"] = serde_json::json!("moon");
    assert!(!v.is_valid(&bad));
    let demo = d.join("demo");
    let doc = ugv!["demo", "--out", demo, "--seconds", "2", "--json"]
        .ok()
        .json();
    assert_valid(&validator("demo.schema.json"), &doc, "demo --json");
}

#[test]
fn shipped_pipelines_validate_and_bad_ones_do_not() {
    let v = validator("pipeline.schema.json");
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let t: toml::Value = toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            let doc = serde_json::to_value(&t).unwrap();
            assert_valid(&v, &doc, &p.display().to_string());
            n += 1;
        }
    }
    assert!(n >= 2);
    for bad in [
        "[dataset.camera]\npolicy = \"closest\"\n",
        "[dataset]\ntrigerr = \"lidar\"\n",
        "[dataset.failures]\nfraction = 1.5\n",
        "[ingest.roles]\n\"/cam\" = \"kamera\"\n",
    ] {
        let t: toml::Value = toml::from_str(bad).unwrap();
        assert!(!v.is_valid(&serde_json::to_value(&t).unwrap()), "{bad}");
    }
}
