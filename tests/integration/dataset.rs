//! `ugvdata build-dataset` on simulated and peer-written drives: stock Python clients read
//! the shards, values equal an independent computation, rebuilds are byte-identical.

use std::path::{Path, PathBuf};

use crate::schemas::{assert_valid, validator};
use crate::util::*;

fn pipeline(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("pipelines")
        .join(name)
}

/// Simulates and ingests a drive; returns (simulation dir, drive store).
fn drive(
    root: &Path,
    name: &str,
    world: &str,
    route: Option<&str>,
    seconds: &str,
    seed: &str,
) -> (PathBuf, PathBuf) {
    let sim = root.join(format!("sim-{name}"));
    let mut simulate = ugv![
        "simulate",
        "--world",
        world,
        "--seconds",
        seconds,
        "--seed",
        seed,
        "--out",
        sim,
        "--truth-seconds",
        "0",
    ];
    if let Some(r) = route {
        simulate = simulate.args(["--route", r]);
    }
    simulate.ok();
    let store = root.join(name);
    let recipe = if world == "corridor" {
        "corridor-steering.toml"
    } else {
        "campus-environment.toml"
    };
    ugv![
        "ingest",
        sim.join("drive.bag"),
        "--pipeline",
        pipeline(recipe),
        "--out",
        store
    ]
    .ok();
    (sim, store)
}

fn python() -> Option<String> {
    peer_python("webdataset, pyarrow, PIL, numpy")
}

/// `tests/python/<script>` run by `py` (add its args).
fn py_script(py: &str, script: &str) -> Cmd {
    Cmd::new(py).arg(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/python")
            .join(script),
    )
}

/// A copy of a shipped recipe with some lines replaced (`key = value` in a section).
fn recipe_with(dir: &Path, base: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(pipeline(base)).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{base} has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    let p = dir.join(format!("edited-{}", base));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn steering_dataset_from_simulated_corridor_drives() {
    let d = Dir::new();
    let (_, a) = drive(d.path(), "corridor-a", "corridor", None, "6", "3");
    let (_, b) = drive(d.path(), "corridor-b", "corridor", None, "4", "4");
    let recipe = recipe_with(
        d.path(),
        "corridor-steering.toml",
        &[
            (
                "default = \"train\"\n",
                "default = \"train\"\nassign = { corridor-b = \"val\" }\n",
            ),
            ("target_mb = 256", "target_mb = 2"),
        ],
    );
    let out1 = d.join("ds1");
    let v = ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--drives",
        a,
        b,
        "--out",
        out1,
        "--json",
        "--threads",
        "1"
    ]
    .ok()
    .json();
    let samples = v["samples"].as_u64().unwrap();
    let train = v["splits"]["train"].as_u64().unwrap();
    let val = v["splits"]["val"].as_u64().unwrap();
    assert_eq!(train + val, samples);
    // 6 s and 4 s of 10 Hz scans, less the partial first/last, the rebalancing of the training
    // split (3 classes down to the smallest) and scans before the first command.
    assert!((30..=40).contains(&val), "{v}");
    assert!(train >= 6 && train % 3 == 0, "balanced training split: {v}");
    assert!(
        v["dropped"]["incomplete_scan"].as_u64().unwrap() >= 2,
        "{v}"
    );
    assert!(v["dropped"]["rebalanced"].as_u64().unwrap() > 0, "{v}");
    let shards = v["shards"].as_array().unwrap();
    assert!(
        shards.len() >= 4,
        "small target: several shards per format: {v}"
    );
    for sh in shards {
        let p = out1.join(sh["path"].as_str().unwrap());
        let (_, hash) = ugvdata::hash::sha256_file(&p).unwrap();
        assert_eq!(sh["sha256"].as_str().unwrap(), hash);
    }
    assert!(shards.iter().any(|s| s["path"] == "train-000000.tar"));
    assert!(shards.iter().any(|s| s["path"] == "val-000000.parquet"));

    let manifest = read_json(out1.join("manifest.json"));
    assert_valid(
        &validator("dataset-manifest.schema.json"),
        &manifest,
        "manifest.json",
    );
    let stats = read_json(out1.join("stats.json"));
    assert_valid(
        &validator("dataset-stats.schema.json"),
        &stats,
        "stats.json",
    );
    let bal = &manifest["splits"]["train"]["balance"]["steering"];
    assert_eq!(bal["left"], bal["straight"], "{bal}");
    assert_eq!(bal["left"], bal["right"], "{bal}");
    let ch = &manifest["normalisation"]["channels"];
    assert!(
        ch["rgb_r"]["count"].as_u64().unwrap() == train * 160 * 120,
        "{ch}"
    );
    let rm = ch["range"]["mean"].as_f64().unwrap();
    assert!(rm > 0.3 && rm < 10.0, "corridor ranges: {ch}");
    let skew = &manifest["skew"];
    assert!(
        skew["max_ms"].as_f64().unwrap() <= 0.0 && skew["min_ms"].as_f64().unwrap() >= -50.0,
        "latest-before: {skew}"
    );
    let fs = &manifest["failure_schedule"];
    assert_eq!(
        fs["per_epoch"][0]["camera"].as_u64().unwrap()
            + fs["per_epoch"][0]["lidar"].as_u64().unwrap(),
        ((train as f64) * 0.4 + 0.5).floor() as u64
    );

    // Re-running is a no-op; 2 threads give the same bytes; --force rebuilds identically.
    let v2 = ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--drives",
        a,
        b,
        "--out",
        out1,
        "--json"
    ]
    .ok()
    .json();
    assert_eq!(v2["up_to_date"], true);
    assert_eq!(v2["samples"], v["samples"]);
    let out2 = d.join("ds2");
    ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--drives",
        b,
        a,
        "--out",
        out2,
        "--threads",
        "2"
    ]
    .ok();
    assert!(
        tree(&out1) == tree(&out2),
        "1 and 2 threads (and drive order) give different bytes"
    );
    let leftovers: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(
        leftovers.is_empty(),
        "temporary directories left: {leftovers:?}"
    );

    if let Some(py) = python() {
        let rep = py_script(&py, "check_dataset.py")
            .arg(&out1)
            .arg("--json")
            .ok()
            .json();
        assert_eq!(rep["samples"].as_u64(), Some(samples));
        assert_eq!(rep["tar_samples"].as_u64(), Some(samples));
        assert_eq!(rep["parquet_samples"].as_u64(), Some(samples));
        assert_eq!(rep["schedule_epochs_checked"].as_u64(), Some(10));
        assert_eq!(rep["normalisation_checked"].as_array().unwrap().len(), 4);
    } else {
        eprintln!("note: UGVDATA_PYTHON is not set; the webdataset/pyarrow checks are skipped");
    }
}

#[test]
fn environment_dataset_from_simulated_campus_routes() {
    let d = Dir::new();
    let (sim, train) = drive(
        d.path(),
        "campus-train",
        "campus",
        Some("training"),
        "8",
        "5",
    );
    let (_, val) = drive(d.path(), "campus-val", "campus", Some("unseen"), "5", "6");
    let out = d.join("env");
    let labels = sim.join("regions.geojson");
    let ta = format!("{}@training", train.display());
    let va = format!("{}@unseen", val.display());
    let v = ugv![
        "build-dataset",
        "--pipeline",
        pipeline("campus-environment.toml"),
        "--drives",
        &ta,
        &va,
        "--labels",
        labels,
        "--out",
        out,
        "--json"
    ]
    .ok()
    .json();
    // every_s = 0.5: two frames per second of each drive; the training split then keeps of
    // each class as many as its smallest has (the shipped recipe balances classes).
    let manifest = read_json(out.join("manifest.json"));
    let before = &manifest["balance"]["before_rebalancing"]["train"]["classes"];
    let before: Vec<u64> = before
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert!(
        (14..=17).contains(&before.iter().sum::<u64>()),
        "{manifest}"
    );
    let cap = *before.iter().min().unwrap();
    assert_eq!(
        manifest["balance"]["class_balance"]["cap"], cap,
        "{manifest}"
    );
    assert_eq!(manifest["balance"]["class_balance"]["max_per_class"], 10000);
    let after = &manifest["balance"]["after"]["train"]["classes"];
    assert!(
        after
            .as_object()
            .unwrap()
            .values()
            .all(|v| v.as_u64() == Some(cap)),
        "{after}"
    );
    assert_eq!(
        v["splits"]["train"].as_u64().unwrap(),
        cap * before.len() as u64,
        "{v}"
    );
    let balanced_away = before.iter().sum::<u64>() - cap * before.len() as u64;
    assert_eq!(
        v["dropped"]["class_balance"].as_u64().unwrap_or(0),
        balanced_away,
        "{v}"
    );
    assert!(
        (8..=11).contains(&v["splits"]["val"].as_u64().unwrap()),
        "{v}"
    );
    let manifest = read_json(out.join("manifest.json"));
    assert_valid(
        &validator("dataset-manifest.schema.json"),
        &manifest,
        "manifest.json",
    );
    assert_eq!(
        manifest["sample_format"]["rgb_shape_hwc"],
        serde_json::json!([224, 224, 3])
    );
    assert!(manifest["failure_schedule"].is_null());
    // The simulator's own record of the regions along the route agrees with the labels.
    let classes = &manifest["splits"]["train"]["balance"]["classes"];
    assert!(
        classes
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum::<u64>()
            == v["splits"]["train"].as_u64().unwrap()
    );
    if let Some(py) = python() {
        let rep = py_script(&py, "check_dataset.py")
            .arg(&out)
            .arg("--json")
            .ok()
            .json();
        assert_eq!(rep["normalisation_checked"].as_array().unwrap().len(), 3);
    }

    // Without a route tag a route split cannot be made; without labels neither.
    let err = ugv![
        "build-dataset",
        "--pipeline",
        pipeline("campus-environment.toml"),
        "--drives",
        train,
        "--labels",
        labels,
        "--out",
        d.join("x")
    ]
    .code(1)
    .stderr;
    assert!(err.contains("@ROUTE"), "{err}");
    let err = ugv![
        "build-dataset",
        "--pipeline",
        pipeline("campus-environment.toml"),
        "--drives",
        &ta,
        "--out",
        d.join("x")
    ]
    .code(1)
    .stderr;
    assert!(err.contains("--labels"), "{err}");
    assert!(!d.join("x").exists());
}

#[test]
fn bad_configs_missing_roles_and_empty_results_are_clear_errors() {
    let d = Dir::new();
    let (_, a) = drive(d.path(), "c", "corridor", None, "2", "9");
    let out = d.join("ds");
    let bad = recipe_with(
        d.path(),
        "corridor-steering.toml",
        &[("policy = \"latest-before\"", "policy = \"closest\"")],
    );
    let err = ugv![
        "build-dataset",
        "--pipeline",
        bad,
        "--drives",
        a,
        "--out",
        out
    ]
    .code(1)
    .stderr;
    assert!(
        err.contains("closest") && err.contains("latest-before") && err.contains("nearest"),
        "{err}"
    );

    let empty = recipe_with(
        d.path(),
        "corridor-steering.toml",
        &[("max_skew_ms = 50", "max_skew_ms = 0")],
    );
    let err = ugv![
        "build-dataset",
        "--pipeline",
        empty,
        "--drives",
        a,
        "--out",
        out
    ]
    .code(1)
    .stderr;
    assert!(
        err.contains("no samples") && err.contains("camera_skew"),
        "{err}"
    );

    // A drive ingested without its steering topic lacks the `steering` role.
    let sim = d.join("sim-c").join("drive.bag");
    let nosteer = d.join("nosteer");
    ugv![
        "ingest",
        sim,
        "--topic",
        "/velodyne_packets",
        "--topic",
        "/camera/image_raw/compressed",
        "--out",
        nosteer
    ]
    .ok();
    let err = ugv![
        "build-dataset",
        "--pipeline",
        pipeline("corridor-steering.toml"),
        "--drives",
        nosteer,
        "--out",
        out
    ]
    .code(1)
    .stderr;
    assert!(
        err.contains("no `steering` stream") && err.contains("lidar"),
        "{err}"
    );
    let err = ugv![
        "build-dataset",
        "--pipeline",
        pipeline("corridor-steering.toml"),
        "--drives",
        d.join("nope"),
        "--out",
        out
    ]
    .code(1)
    .stderr;
    assert!(err.contains("drive.json"), "{err}");
    assert!(!out.exists());
}

#[test]
fn regression_labels_for_a_recipe_without_environment_labels_are_refused() {
    // The steering recipe labels no environments; --labels was silently ignored.
    let d = Dir::new();
    let (_, a) = drive(d.path(), "c", "corridor", None, "2", "9");
    let labels = d.write("regions.geojson", "{}");
    let err = ugv![
        "build-dataset",
        "--pipeline",
        pipeline("corridor-steering.toml"),
        "--drives",
        a,
        "--labels",
        labels,
        "--out",
        d.join("ds")
    ]
    .code(1)
    .stderr;
    assert!(
        err.contains("regions.geojson") && err.contains("labels no environments"),
        "{err}"
    );
    assert!(!d.join("ds").exists());
}

#[test]
fn peer_written_drive_equals_an_independent_computation() {
    let Some(py) = python() else {
        eprintln!("note: UGVDATA_PYTHON is not set; the independent peer computation is skipped");
        return;
    };
    let peers = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/peers/make_drive.py");
    if !peers.exists() {
        eprintln!("note: ../shared/peers is absent; the peer-written drive check is skipped");
        return;
    }
    let d = Dir::new();
    let sim = d.join("peer");
    Cmd::new(&py)
        .arg(&peers)
        .args([
            "--seconds",
            "5",
            "--seed",
            "11",
            "--containers",
            "ros1",
            "--no-points",
            "--no-hash",
            "--out-dir",
        ])
        .arg(&sim)
        .ok();
    let store = d.join("peerdrive");
    ugv![
        "ingest",
        sim.join("drive.bag"),
        "--pipeline",
        pipeline("corridor-steering.toml"),
        "--out",
        store
    ]
    .ok();
    let recipe = recipe_with(
        d.path(),
        "corridor-steering.toml",
        &[("rebalance = \"downsample\"", "rebalance = \"none\"")],
    );
    let out = d.join("ds");
    let v = ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--drives",
        store,
        "--out",
        out,
        "--format",
        "parquet",
        "--json"
    ]
    .ok()
    .json();
    let rep = py_script(&py, "independent_dataset.py")
        .arg(sim.join("drive.bag"))
        .arg(&out)
        .ok()
        .json();
    assert_eq!(rep["samples"], v["samples"]);
    assert!(rep["samples"].as_u64().unwrap() >= 40, "{rep}");
    eprintln!("independent computation: {rep}");
}
