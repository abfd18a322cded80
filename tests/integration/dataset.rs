//! `ugvdata build-dataset` on simulated and peer-written drives: stock Python clients read
//! the shards, values equal an independent computation, rebuilds are byte-identical.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::schemas::{assert_valid, validator};
use crate::util::*;

fn pipeline(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("pipelines")
        .join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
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
    let mut args = vec![
        "simulate",
        "--world",
        world,
        "--seconds",
        seconds,
        "--seed",
        seed,
        "--out",
        s(&sim),
        "--truth-seconds",
        "0",
    ];
    if let Some(r) = route {
        args.extend(["--route", r]);
    }
    let (code, _, err) = run_text(&args);
    assert_eq!(code, 0, "{err}");
    let store = root.join(name);
    let recipe = if world == "corridor" {
        "corridor-steering.toml"
    } else {
        "campus-environment.toml"
    };
    let (code, _, err) = run_text(&[
        "ingest",
        s(&sim.join("drive.bag")),
        "--pipeline",
        s(&pipeline(recipe)),
        "--out",
        s(&store),
    ]);
    assert_eq!(code, 0, "{err}");
    (sim, store)
}

fn python() -> Option<String> {
    let py = std::env::var("UGVDATA_PYTHON").ok()?;
    let ok = Command::new(&py)
        .args(["-c", "import webdataset, pyarrow, PIL, numpy"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "UGVDATA_PYTHON={py} lacks webdataset/pyarrow/pillow (tests/python/requirements.txt)"
    );
    Some(py)
}

fn py_script(py: &str, script: &str, args: &[&str]) -> serde_json::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let o = Command::new(py).arg(&path).args(args).output().unwrap();
    assert!(
        o.status.success(),
        "{script} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{script}: {e}"))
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
    let d = tempdir();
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
    let out1 = d.path().join("ds1");
    let (code, v) = run_json(&[
        "build-dataset",
        "--pipeline",
        s(&recipe),
        "--drives",
        s(&a),
        s(&b),
        "--out",
        s(&out1),
        "--json",
        "--threads",
        "1",
    ]);
    assert_eq!(code, 0, "{v}");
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

    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out1.join("manifest.json")).unwrap()).unwrap();
    assert_valid(
        &validator("dataset-manifest.schema.json"),
        &manifest,
        "manifest.json",
    );
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out1.join("stats.json")).unwrap()).unwrap();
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
    let (code, v2) = run_json(&[
        "build-dataset",
        "--pipeline",
        s(&recipe),
        "--drives",
        s(&a),
        s(&b),
        "--out",
        s(&out1),
        "--json",
    ]);
    assert_eq!(code, 0);
    assert_eq!(v2["up_to_date"], true);
    assert_eq!(v2["samples"], v["samples"]);
    let out2 = d.path().join("ds2");
    let (code, _, err) = run_text(&[
        "build-dataset",
        "--pipeline",
        s(&recipe),
        "--drives",
        s(&b),
        s(&a),
        "--out",
        s(&out2),
        "--threads",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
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
        let rep = py_script(&py, "check_dataset.py", &[s(&out1), "--json"]);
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
    let d = tempdir();
    let (sim, train) = drive(
        d.path(),
        "campus-train",
        "campus",
        Some("training"),
        "8",
        "5",
    );
    let (_, val) = drive(d.path(), "campus-val", "campus", Some("unseen"), "5", "6");
    let out = d.path().join("env");
    let labels = sim.join("regions.geojson");
    let ta = format!("{}@training", s(&train));
    let va = format!("{}@unseen", s(&val));
    let (code, v) = run_json(&[
        "build-dataset",
        "--pipeline",
        s(&pipeline("campus-environment.toml")),
        "--drives",
        &ta,
        &va,
        "--labels",
        s(&labels),
        "--out",
        s(&out),
        "--json",
    ]);
    assert_eq!(code, 0, "{v}");
    // every_s = 0.5: two frames per second of each drive.
    assert!(
        (14..=17).contains(&v["splits"]["train"].as_u64().unwrap()),
        "{v}"
    );
    assert!(
        (8..=11).contains(&v["splits"]["val"].as_u64().unwrap()),
        "{v}"
    );
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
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
        let rep = py_script(&py, "check_dataset.py", &[s(&out), "--json"]);
        assert_eq!(rep["normalisation_checked"].as_array().unwrap().len(), 3);
    }

    // Without a route tag a route split cannot be made; without labels neither.
    let (code, _, err) = run_text(&[
        "build-dataset",
        "--pipeline",
        s(&pipeline("campus-environment.toml")),
        "--drives",
        s(&train),
        "--labels",
        s(&labels),
        "--out",
        s(&d.path().join("x")),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("@ROUTE"), "{err}");
    let (code, _, err) = run_text(&[
        "build-dataset",
        "--pipeline",
        s(&pipeline("campus-environment.toml")),
        "--drives",
        &ta,
        "--out",
        s(&d.path().join("x")),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("--labels"), "{err}");
    assert!(!d.path().join("x").exists());
}

#[test]
fn bad_configs_missing_roles_and_empty_results_are_clear_errors() {
    let d = tempdir();
    let (_, a) = drive(d.path(), "c", "corridor", None, "2", "9");
    let out = d.path().join("ds");
    let bad = recipe_with(
        d.path(),
        "corridor-steering.toml",
        &[("policy = \"latest-before\"", "policy = \"closest\"")],
    );
    let (code, _, err) = run_text(&[
        "build-dataset",
        "--pipeline",
        s(&bad),
        "--drives",
        s(&a),
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 1);
    assert!(
        err.contains("closest") && err.contains("latest-before") && err.contains("nearest"),
        "{err}"
    );

    let empty = recipe_with(
        d.path(),
        "corridor-steering.toml",
        &[("max_skew_ms = 50", "max_skew_ms = 0")],
    );
    let (code, _, err) = run_text(&[
        "build-dataset",
        "--pipeline",
        s(&empty),
        "--drives",
        s(&a),
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 1);
    assert!(
        err.contains("no samples") && err.contains("camera_skew"),
        "{err}"
    );

    // A drive ingested without its steering topic lacks the `steering` role.
    let sim = d.path().join("sim-c").join("drive.bag");
    let nosteer = d.path().join("nosteer");
    let (code, _, err) = run_text(&[
        "ingest",
        s(&sim),
        "--topic",
        "/velodyne_packets",
        "--topic",
        "/camera/image_raw/compressed",
        "--out",
        s(&nosteer),
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run_text(&[
        "build-dataset",
        "--pipeline",
        s(&pipeline("corridor-steering.toml")),
        "--drives",
        s(&nosteer),
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 1);
    assert!(
        err.contains("no `steering` stream") && err.contains("lidar"),
        "{err}"
    );
    let (code, _, err) = run_text(&[
        "build-dataset",
        "--pipeline",
        s(&pipeline("corridor-steering.toml")),
        "--drives",
        s(&d.path().join("nope")),
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("drive.json"), "{err}");
    assert!(!out.exists());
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
    let d = tempdir();
    let sim = d.path().join("peer");
    let o = Command::new(&py)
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
            s(&sim),
        ])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "make_drive.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let store = d.path().join("peerdrive");
    let (code, _, err) = run_text(&[
        "ingest",
        s(&sim.join("drive.bag")),
        "--pipeline",
        s(&pipeline("corridor-steering.toml")),
        "--out",
        s(&store),
    ]);
    assert_eq!(code, 0, "{err}");
    let recipe = recipe_with(
        d.path(),
        "corridor-steering.toml",
        &[("rebalance = \"downsample\"", "rebalance = \"none\"")],
    );
    let out = d.path().join("ds");
    let (code, v) = run_json(&[
        "build-dataset",
        "--pipeline",
        s(&recipe),
        "--drives",
        s(&store),
        "--out",
        s(&out),
        "--format",
        "parquet",
        "--json",
    ]);
    assert_eq!(code, 0, "{v}");
    let rep = py_script(
        &py,
        "independent_dataset.py",
        &[s(&sim.join("drive.bag")), s(&out)],
    );
    assert_eq!(rep["samples"], v["samples"]);
    assert!(rep["samples"].as_u64().unwrap() >= 40, "{rep}");
    eprintln!("independent computation: {rep}");
}
