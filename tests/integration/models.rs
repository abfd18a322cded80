//! The shipped models (fixtures/models/) run by tract: onnxruntime as the oracle, the
//! study's findings on drives simulated with seeds never used in training, contract errors.

use std::path::{Path, PathBuf};

use crate::util::*;

fn model(name: &str) -> PathBuf {
    fixtures().join("models").join(name)
}

const STEERING: [&str; 3] = ["netemb.onnx", "netconemb.onnx", "netgated.onnx"];

/// CI's venv with onnxruntime (tests/python/requirements.txt); None without UGVDATA_PYTHON.
fn python() -> Option<String> {
    peer_python("onnxruntime, webdataset, pyarrow, PIL, numpy")
}

/// The corridor recipe keeping every sample (evaluation scores all of them).
fn eval_recipe(d: &Dir) -> PathBuf {
    let text = std::fs::read_to_string(corridor_recipe()).unwrap();
    let text = text.replace("rebalance = \"downsample\"", "rebalance = \"none\"");
    assert!(text.contains("rebalance = \"none\""));
    d.write("eval-corridor.toml", text)
}

/// `store`'s every scan as a WebDataset-only dataset `d/<name>`.
fn eval_dataset(d: &Dir, store: &Path, name: &str) -> PathBuf {
    dataset_with(d, &eval_recipe(d), store, name)
}

/// `store` as a WebDataset-only dataset `d/<name>` made by `recipe`.
fn dataset_with(d: &Dir, recipe: &Path, store: &Path, name: &str) -> PathBuf {
    let ds = d.join(name);
    ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--drives",
        store,
        "--out",
        ds,
        "--format",
        "webdataset"
    ]
    .ok();
    ds
}

/// A held-out corridor drive at the training drives' camera detail, as a dataset.
fn held_out_dataset(d: &Dir, seconds: &str, seed: &str) -> PathBuf {
    let store = corridor_store_at(d.path(), &format!("store-{seed}"), seconds, seed, "2");
    eval_dataset(d, &store, &format!("ds-{seed}"))
}

/// `evaluate-steering` of the shipped `models` straight from a drive store (the samples built
/// beside `out`, every scan).
fn steering_from_store(store: &Path, out: &Path, models: &[&str]) -> Cmd {
    let mut c = ugv![
        "evaluate-steering",
        "--pipeline",
        corridor_recipe(),
        "--drives",
        store,
        "--out",
        out,
        "--model"
    ];
    for m in models {
        c = c.arg(model(m));
    }
    c
}

fn steering_report(d: &Dir, ds: &Path, out: &str, threads: &str) -> (PathBuf, serde_json::Value) {
    steering_report_with(d, ds, out, threads, &[])
}

/// [`steering_report`] with more arguments.
fn steering_report_with(
    d: &Dir,
    ds: &Path,
    out: &str,
    threads: &str,
    extra: &[&str],
) -> (PathBuf, serde_json::Value) {
    let rep = d.join(out);
    let mut c = ugv![
        "evaluate-steering",
        "--dataset",
        ds,
        "--out",
        rep,
        "--threads",
        threads
    ];
    for a in extra {
        c = c.arg(a);
    }
    c = c.arg("--model");
    for m in STEERING {
        c = c.arg(model(m));
    }
    c.ok();
    let r = read_json(rep.join("report.json"));
    (rep, r)
}

fn overall<'a>(r: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    r["models"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == name)
        .unwrap_or_else(|| panic!("no model {name} in {r}"))
}

#[test]
fn steering_models_steer_a_held_out_drive_as_the_study_finds() {
    let d = Dir::new();
    let ds = held_out_dataset(&d, "60", "4242");
    let (rep, r) = steering_report(&d, &ds, "rep", "2");
    assert_eq!(r["schema"], "ugvdata/steering-report/1");
    assert!(r["samples"].as_u64().unwrap() > 500, "{}", r["samples"]);
    let g = overall(&r, "netgated");
    let rmse = |m: &serde_json::Value, c: &str| m["overall"][c]["rmse"].as_f64().unwrap();
    let mean = g["mean_predictor"]["rmse"].as_f64().unwrap();
    // Both sensors: at most half the error of always predicting the training mean.
    assert!(
        rmse(g, "both") <= 0.5 * mean,
        "NetGated {} vs mean {mean}",
        rmse(g, "both")
    );
    // One sensor failed: still better than the mean predictor.
    assert!(
        rmse(g, "camera_failed") < mean,
        "camera failed {} vs {mean}",
        rmse(g, "camera_failed")
    );
    assert!(
        rmse(g, "lidar_failed") < mean,
        "LiDAR failed {} vs {mean}",
        rmse(g, "lidar_failed")
    );
    for m in STEERING {
        let name = m.trim_end_matches(".onnx");
        let o = overall(&r, name);
        assert!(rmse(o, "both") < mean, "{name}: {o}");
    }
    for c in ["both", "camera_failed", "lidar_failed"] {
        assert!(
            rep.join(format!("plots/store-4242-{c}.png")).is_file(),
            "{c}"
        );
    }
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    for name in [
        "netemb",
        "netconemb",
        "netgated",
        "camera failed",
        "LiDAR failed",
    ] {
        assert!(md.contains(name), "report.md lacks {name}:\n{md}");
    }
    // The predictions are the same on one thread as on two, byte for byte.
    let (rep1, _) = steering_report(&d, &ds, "rep1", "1");
    assert_eq!(
        std::fs::read(rep.join("predictions.parquet")).unwrap(),
        std::fs::read(rep1.join("predictions.parquet")).unwrap()
    );
    assert_eq!(
        std::fs::read(rep.join("report.json")).unwrap(),
        std::fs::read(rep1.join("report.json")).unwrap()
    );
    let v = validator_of("steering-report.schema.json");
    crate::schemas::assert_valid(&v, &r, "steering report.json");
    // Each network's trunks ran once per sample (the graph cut where camera and LiDAR
    // meet), and the check at load found the split equal to the whole graph.
    for m in STEERING {
        let inf = &overall(&r, m.trim_end_matches(".onnx"))["inference"];
        assert_eq!(inf["trunks_shared"], true, "{m}: {inf}");
        assert_eq!(inf["trunks"], serde_json::json!(["rgb", "range"]), "{m}");
        // 0 on the machine the models were checked on; the bound leaves room for a CPU
        // whose kernels round a fused cut differently, far below what the tests score.
        let diff = inf["check_max_abs_diff"].as_f64().unwrap();
        assert!(diff <= 1e-6, "{m}: {inf}");
    }
    // The whole graph in every condition gives the same predictions.
    let (repw, rw) = steering_report_with(&d, &ds, "repw", "2", &["--whole-graph"]);
    let (shared, whole) = (
        prediction_columns(&rep.join("predictions.parquet")),
        prediction_columns(&repw.join("predictions.parquet")),
    );
    assert_eq!(shared.len(), 9, "3 models × 3 conditions");
    for ((name, a), (name_w, b)) in shared.iter().zip(&whole) {
        assert_eq!(name, name_w);
        assert_eq!(a.len(), b.len());
        let worst = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-4,
            "{name}: split and whole graph differ by {worst}"
        );
    }
    for m in STEERING {
        let name = m.trim_end_matches(".onnx");
        let inf = &overall(&rw, name)["inference"];
        assert_eq!(inf["trunks_shared"], false, "{m}: {inf}");
        assert!(
            inf["reason"].as_str().unwrap().contains("--whole-graph"),
            "{inf}"
        );
    }
}

/// predictions.parquet's `<model>/<condition>` columns, by name.
fn prediction_columns(p: &Path) -> Vec<(String, Vec<f64>)> {
    use polars::prelude::*;
    let df = ParquetReader::new(std::fs::File::open(p).unwrap())
        .finish()
        .unwrap();
    let mut cols: Vec<(String, Vec<f64>)> = df
        .columns()
        .iter()
        .filter(|c| c.name().contains('/'))
        .map(|c| {
            let v = c.cast(&DataType::Float64).unwrap();
            let v = v.f64().unwrap().into_no_null_iter().collect();
            (c.name().to_string(), v)
        })
        .collect();
    cols.sort_by(|a, b| a.0.cmp(&b.0));
    cols
}

#[test]
fn a_model_without_a_fusion_runs_the_whole_graph_in_every_condition() {
    let d = Dir::new();
    let store = corridor_store(d.path(), "c", "4", "6");
    let ds = eval_dataset(&d, &store, "ds");
    let rep = d.join("r");
    let o = ugv![
        "evaluate-steering",
        "--model",
        model("camera-only.onnx"),
        "--dataset",
        ds,
        "--out",
        &rep,
        "--json"
    ]
    .ok()
    .json();
    let r = read_json(rep.join("report.json"));
    let m = overall(&r, "camera-only");
    assert_eq!(o["inference"]["camera-only"], m["inference"], "{o}");
    assert_eq!(m["inference"]["trunks_shared"], false, "{m}");
    assert!(
        m["inference"]["reason"]
            .as_str()
            .unwrap()
            .contains("no fusion"),
        "{m}"
    );
    // The output reads the camera alone: the LiDAR failed changes nothing, the camera
    // failed (zeros after normalisation) predicts 0 for every sample.
    let o = &m["overall"];
    assert_eq!(o["lidar_failed"], o["both"]);
    assert_ne!(o["camera_failed"]["rmse"], o["both"]["rmse"]);
    assert!(m["jitter"]["camera_failed"].as_f64().unwrap() == 0.0, "{m}");
    assert!(m["jitter"]["both"].as_f64().unwrap() > 0.0, "{m}");
}

fn validator_of(name: &str) -> jsonschema::Validator {
    crate::schemas::validator(name)
}

#[test]
fn tract_matches_onnxruntime_on_every_shipped_model() {
    let Some(py) = python() else {
        eprintln!("skipped: UGVDATA_PYTHON is not set (onnxruntime is the oracle)");
        return;
    };
    let d = Dir::new();
    let store = corridor_store(d.path(), "c", "14", "9191");
    let ds = eval_dataset(&d, &store, "ds");
    let (rep, _) = steering_report(&d, &ds, "rep", "2");
    // The drive-store form makes the same samples (every scan) and gives the same predictions,
    // leaving nothing of its own beside the report.
    steering_from_store(&store, &d.join("rep-p"), &STEERING).ok();
    assert_eq!(
        std::fs::read(rep.join("predictions.parquet")).unwrap(),
        std::fs::read(d.join("rep-p/predictions.parquet")).unwrap()
    );
    assert!(
        !d.names().iter().any(|n| n.contains("samples")),
        "{:?}",
        d.names()
    );
    // A directory of the user's where the samples would go is refused, and kept.
    let theirs = d.mkdir(".rep-q.steering-samples");
    std::fs::write(theirs.join("mine.txt"), "keep").unwrap();
    let e = steering_from_store(&store, &d.join("rep-q"), &["netgated.onnx"])
        .code(1)
        .stderr;
    assert!(e.contains("is not replaced"), "{e}");
    assert_eq!(
        std::fs::read_to_string(theirs.join("mine.txt")).unwrap(),
        "keep"
    );
    assert!(!d.join("rep-q").exists());
    let check = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_models.py");
    for m in STEERING {
        let v = Cmd::new(&py)
            .arg(&check)
            .arg("steering")
            .arg(model(m))
            .arg(&ds)
            .arg(&rep)
            .ok()
            .json();
        assert!(v["compared"].as_u64().unwrap() >= 300, "{m}: {v}");
        assert!(v["max_abs_diff"].as_f64().unwrap() <= 1e-4, "{m}: {v}");
    }
    // The classifier: frames of a campus drive as build-dataset makes them, against the
    // lines `classify --every 0` writes for the same frames.
    let sim = d.join("campus");
    ugv![
        "simulate",
        "--world",
        "campus",
        "--route",
        "unseen",
        "--seconds",
        "12",
        "--seed",
        "9192",
        "--out",
        sim
    ]
    .ok();
    let cstore = d.join("campus-store");
    let env_recipe =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/campus-environment.toml");
    ugv![
        "ingest",
        sim.join("drive.bag"),
        "--pipeline",
        env_recipe,
        "--out",
        cstore
    ]
    .ok();
    let text = std::fs::read_to_string(&env_recipe)
        .unwrap()
        .replace("every_s = 0.5", "every_s = 0.1");
    let recipe = d.write(
        "env.toml",
        text.replace("rebalance = \"downsample\"", "rebalance = \"none\""),
    );
    let cds = d.join("cds");
    ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--drives",
        format!("{}@unseen", cstore.display()),
        "--labels",
        sim.join("regions.geojson"),
        "--out",
        cds,
        "--format",
        "webdataset"
    ]
    .ok();
    let csv = d.join("pred.csv");
    ugv![
        "classify",
        "--model",
        model("scene.onnx"),
        "--drives",
        cstore,
        "--every",
        "0",
        "--out",
        csv
    ]
    .ok();
    let v = Cmd::new(&py)
        .arg(&check)
        .arg("scene")
        .arg(model("scene.onnx"))
        .arg(&cds)
        .arg(&csv)
        .ok()
        .json();
    assert!(v["compared"].as_u64().unwrap() >= 100, "{v}");
    assert!(v["max_abs_diff"].as_f64().unwrap() <= 1e-4, "{v}");
    assert_eq!(v["class_agreement"], 1.0, "{v}");
}

#[test]
fn classifier_selects_lambda_on_the_unseen_route() {
    let d = Dir::new();
    let (sim, store) = campus_drive(&d, "unseen", "240", "4243", false);
    let recipe = campus_odometry();
    let rep = d.join("rep");
    ugv![
        "evaluate-odometry",
        "--pipeline",
        recipe,
        "--drives",
        format!("{}@unseen", store.display()),
        "--labels",
        sim.join("regions.geojson"),
        "--classifier",
        model("scene.onnx"),
        "--classify-every",
        "0.2",
        "--out",
        rep
    ]
    .ok();
    let r = read_json(rep.join("report.json"));
    let c = &r["drives"][0]["classifier"];
    assert!(c["accuracy"].as_f64().unwrap() >= 0.9, "classifier: {c}");
    assert!(c["labelled"].as_u64().unwrap() > 1000, "{c}");
    let mean = |m: &str| {
        r["routes"][0]["methods"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["method"] == m)
            .unwrap_or_else(|| panic!("no {m}"))["rpe_trans_m"]["mean"]
            .as_f64()
            .unwrap()
    };
    let (ekf, easf, easf_c) = (mean("rigid_ekf"), mean("easf"), mean("easf_classifier"));
    assert!(
        easf_c < ekf,
        "EASF with the classifier {easf_c} vs rigid EKF {ekf}"
    );
    assert!(
        easf_c <= 1.15 * easf,
        "EASF with the classifier {easf_c} vs with labels {easf}"
    );
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    assert!(
        md.contains("easf_classifier") && md.contains("classifier"),
        "{md}"
    );
}

#[test]
fn a_model_that_does_not_fit_is_refused_by_name() {
    let d = Dir::new();
    let store = corridor_store(d.path(), "c", "4", "5");
    // A dataset at another image size: the model's `rgb` input does not fit it.
    let text = std::fs::read_to_string(eval_recipe(&d)).unwrap();
    let small = d.write(
        "small.toml",
        text.replace("width = 160", "width = 80")
            .replace("height = 120", "height = 60"),
    );
    let ds = dataset_with(&d, &small, &store, "ds");
    // Every refusal exits 1 and publishes no report.
    let refused = |m: &Path| {
        let e = ugv![
            "evaluate-steering",
            "--model",
            m,
            "--dataset",
            &ds,
            "--out",
            d.join("r")
        ]
        .code(1)
        .stderr;
        assert!(
            !d.join("r").exists(),
            "{}: a report was written",
            m.display()
        );
        e
    };
    let e = refused(&model("netgated.onnx"));
    assert!(
        e.contains("`rgb`") && e.contains("3×120×160") && e.contains("3×60×80"),
        "{e}"
    );
    // The scene model is not a steering model.
    let e = refused(&model("scene.onnx"));
    assert!(e.contains("Scene") && e.contains("Steering"), "{e}");
    // A file that is not ONNX, and an ONNX without a contract.
    let junk = d.write("junk.onnx", "not a model");
    let e = refused(&junk);
    assert!(e.contains("junk.onnx") && e.contains("ONNX"), "{e}");
    // A graph whose `rgb` input is not the shape its contract promises.
    let e = refused(&model("bad-shape.onnx"));
    assert!(
        e.contains("input `rgb`") && e.contains("N×3×120×160") && e.contains("[N, 3, 60, 80]"),
        "{e}"
    );
    let e = refused(&model("no-contract.onnx"));
    assert!(e.contains("ugvdata.contract"), "{e}");
    // classify never overwrites a file it did not write.
    let mine = d.write("mine.csv", "my notes\n");
    let e = ugv![
        "classify",
        "--model",
        model("scene.onnx"),
        "--drives",
        d.join("c"),
        "--out",
        &mine
    ]
    .code(1)
    .stderr;
    assert!(e.contains("not overwritten"), "{e}");
    assert_eq!(std::fs::read_to_string(&mine).unwrap(), "my notes\n");
}

fn campus_odometry() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/campus-odometry.toml")
}

/// A campus drive on `route` simulated (optionally odometry only) and ingested with the
/// campus odometry recipe: (simulation directory, drive store).
fn campus_drive(
    d: &Dir,
    route: &str,
    seconds: &str,
    seed: &str,
    odometry_only: bool,
) -> (PathBuf, PathBuf) {
    let sim = d.join(format!("sim-{route}-{seed}"));
    let mut c = ugv![
        "simulate",
        "--world",
        "campus",
        "--route",
        route,
        "--seconds",
        seconds,
        "--seed",
        seed,
        "--out",
        sim
    ];
    if odometry_only {
        c = c.arg("--odometry-only");
    }
    c.ok();
    let store = d.join(route);
    ugv![
        "ingest",
        sim.join("drive.bag"),
        "--pipeline",
        campus_odometry(),
        "--out",
        store
    ]
    .ok();
    (sim, store)
}

/// Mean RPE of each method on a drive simulated (odometry only) on `route`.
fn route_means(d: &Dir, route: &str, seed: &str) -> std::collections::BTreeMap<String, f64> {
    let (sim, store) = campus_drive(d, route, "600", seed, true);
    let recipe = campus_odometry();
    let rep = d.join(format!("rep-{route}"));
    ugv![
        "evaluate-odometry",
        "--pipeline",
        recipe,
        "--drives",
        format!("{}@{route}", store.display()),
        "--labels",
        sim.join("regions.geojson"),
        "--out",
        rep
    ]
    .ok();
    let r = read_json(rep.join("report.json"));
    r["routes"][0]["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["method"].as_str().unwrap().to_string(),
                m["rpe_trans_m"]["mean"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// Issue #19: the training route reproduces the study's Table 1 (fusion helps where the
/// wheels do not slip), the unseen route its Table 2. Until #19 the training route ran 80 m
/// through the off-road area and the rigid EKF was four times worse than VO there.
#[test]
fn regression_training_route_orders_the_methods_as_the_studys_table_1() {
    let d = Dir::new();
    let t = route_means(&d, "training", "5");
    let (w, vo, ekf, easf) = (t["wheel"], t["vo"], t["rigid_ekf"], t["easf"]);
    assert!(easf <= ekf && ekf < vo && vo < w, "training: {t:?}");
    assert!(w > 1.5 * vo, "training: wheel ≫ VO: {t:?}");
    assert!(ekf < 1.6 * easf, "training: rigid EKF close to EASF: {t:?}");
    let u = route_means(&d, "unseen", "5");
    let (w, vo, ekf, easf) = (u["wheel"], u["vo"], u["rigid_ekf"], u["easf"]);
    assert!(easf < vo && vo < ekf && ekf < w, "unseen: {u:?}");
}

#[test]
fn shipped_contracts_validate_and_name_their_task() {
    use ugvdata::models::Model as _;
    let v = validator_of("model-contract.schema.json");
    for (m, task) in [
        ("netemb.onnx", ugvdata::models::Task::Steering),
        ("netconemb.onnx", ugvdata::models::Task::Steering),
        ("netgated.onnx", ugvdata::models::Task::Steering),
        ("scene.onnx", ugvdata::models::Task::Scene),
    ] {
        let loaded = ugvdata::models::load(&model(m), task).unwrap_or_else(|e| panic!("{m}: {e}"));
        let doc = serde_json::to_value(loaded.contract()).unwrap();
        crate::schemas::assert_valid(&v, &doc, m);
        assert!(
            Path::new(&model(m)).with_extension("card.json").is_file(),
            "{m} has no card"
        );
    }
    let scene = ugvdata::models::load(&model("scene.onnx"), ugvdata::models::Task::Scene).unwrap();
    assert_eq!(
        scene.contract().classes.as_deref(),
        Some(
            &[
                "industrial".to_string(),
                "parking_lot".into(),
                "off_road".into()
            ][..]
        )
    );
}

#[test]
fn the_classifiers_csv_labels_a_dataset() {
    use polars::prelude::*;
    let d = Dir::new();
    let (_, store) = campus_drive(&d, "unseen", "20", "4244", false);
    let csv = d.join("classes.csv");
    ugv![
        "classify",
        "--model",
        model("scene.onnx"),
        "--drives",
        &store,
        "--every",
        "1",
        "--out",
        &csv
    ]
    .ok();
    let recipe = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/campus-environment.toml"),
    )
    .unwrap();
    let recipe = d.write(
        "by-classifier.toml",
        recipe
            .replace("source = \"geojson\"", "source = \"predictions\"")
            .replace("rebalance = \"downsample\"", "rebalance = \"none\""),
    );
    let build = |labels: &Path, out: &Path| {
        ugv![
            "build-dataset",
            "--pipeline",
            &recipe,
            "--drives",
            format!("{}@unseen", store.display()),
            "--labels",
            labels,
            "--out",
            out,
            "--format",
            "parquet",
            "--json"
        ]
    };
    let ds = d.join("ds");
    let o = build(&csv, &ds).ok().json();
    // Every sample carries the class of the latest prediction at or before its time.
    let classes = ["industrial", "parking_lot", "off_road"];
    let text = std::fs::read_to_string(&csv).unwrap();
    let preds: Vec<(i64, i64)> = text
        .lines()
        .filter(|l| l.starts_with(|c: char| c.is_ascii_digit()))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let (s, ns) = f[0].split_once('.').unwrap();
            let t = s.parse::<i64>().unwrap() * 1_000_000_000 + ns.parse::<i64>().unwrap();
            (t, classes.iter().position(|c| *c == f[1]).unwrap() as i64)
        })
        .collect();
    assert!(preds.len() >= 18, "{} predictions", preds.len());
    let df = ParquetReader::new(std::fs::File::open(ds.join("index.parquet")).unwrap())
        .finish()
        .unwrap();
    let times = df.column("time_ns").unwrap().i64().unwrap().clone();
    let got = df.column("class_index").unwrap().i64().unwrap().clone();
    let mut checked = 0;
    for i in 0..df.height() {
        let t = times.get(i).unwrap();
        let k = preds.partition_point(|p| p.0 <= t);
        assert!(k > 0, "sample at {t} before the first prediction was kept");
        assert_eq!(got.get(i), Some(preds[k - 1].1), "sample at {t}");
        checked += 1;
    }
    assert!(checked >= 30, "{checked} samples");
    // The manifest records the CSV as the labels.
    let m = read_json(ds.join("manifest.json"));
    assert_eq!(
        m["labels_sha256"].as_str(),
        Some(ugvdata::hash::sha256_hex(&std::fs::read(&csv).unwrap()).as_str())
    );
    // The classifier's first frame is the drive's first frame at --every 1: nothing before it.
    assert!(m["dropped"]["unlabelled"].is_null(), "{}", m["dropped"]);
    assert!(o["samples"].as_u64().unwrap() as usize == checked, "{o}");
    // A CSV that names another drive only is refused, naming the drive.
    let other = d.write(
        "other.csv",
        "time_s,class,confidence,drive\n1714564780.0,off_road,0.9,elsewhere\n",
    );
    let e = build(&other, &d.join("ds2")).code(1).stderr;
    assert!(
        e.contains("other.csv") && e.contains("no predictions for drive `unseen`"),
        "{e}"
    );
    assert!(!d.join("ds2").exists());
}
