//! Work units (issue #20): `build-dataset --part` / `--merge` give the single-machine dataset
//! byte for byte, however the drives are grouped; damaged or mismatched parts are refused.

use std::path::{Path, PathBuf};

use crate::schemas::{assert_valid, validator};
use crate::util::*;

/// The corridor recipe with small shards (so they roll over across drives), one drive in
/// `val`, and `max_ratio` raised so rebalancing drops some samples, not nearly all.
fn recipe(dir: &Path, extra: &str) -> PathBuf {
    let base = std::fs::read_to_string(corridor_recipe()).unwrap();
    let text = base
        .replace("target_mb = 256", "target_mb = 0.3")
        .replace("max_ratio = 1.0", "max_ratio = 3.0");
    assert_ne!(
        text, base,
        "the shipped recipe changed: update this test's edits"
    );
    let p = dir.join(format!("recipe{}.toml", extra.len()));
    std::fs::write(
        &p,
        format!("{text}\n[dataset.splits.assign]\nd2 = \"val\"\n{extra}"),
    )
    .unwrap();
    p
}

fn drives(root: &Path) -> Vec<PathBuf> {
    ["41", "42", "43"]
        .iter()
        .enumerate()
        .map(|(i, seed)| corridor_store(root, &format!("d{}", i + 1), "5", seed))
        .collect()
}

fn part(recipe: &Path, drives: &[&PathBuf], out: &Path, extra: &[&str]) -> Out {
    ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--part",
        "--out",
        out,
        "--json"
    ]
    .arg("--drives")
    .args(drives)
    .args(extra)
    .ok()
}

fn merge(recipe: &Path, parts: &[&Path], out: &Path, extra: &[&str]) -> Out {
    ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--out",
        out,
        "--json"
    ]
    .arg("--merge")
    .args(parts)
    .args(extra)
    .run()
}

#[test]
fn merged_parts_equal_the_single_machine_dataset_in_any_grouping() {
    let t = tempfile::tempdir().unwrap();
    let root = t.path();
    let d = drives(root);
    let r = recipe(root, "");
    let single = root.join("single");
    let o = ugv![
        "build-dataset",
        "--pipeline",
        &r,
        "--drives",
        &d[0],
        &d[1],
        &d[2],
        "--out",
        &single,
        "--json"
    ]
    .ok();
    let want = o.json();
    // Shards cross drives, a split has several, and rebalancing dropped samples: the merge
    // has to redo all three exactly.
    assert!(want["shards"].as_array().unwrap().len() >= 6, "{want}");
    assert!(
        want["dropped"]["rebalanced"].as_u64().unwrap() > 0,
        "{want}"
    );
    assert!(want["splits"]["train"].as_u64().unwrap() > 0, "{want}");

    // Two parts, drives given out of order, on one thread; and one part per drive.
    let pa = root.join("pa");
    let pb = root.join("pb");
    let a = part(&r, &[&d[2], &d[0]], &pa, &["--threads", "1"]).json();
    assert_eq!(a["samples"], 98, "{a}");
    part(&r, &[&d[1]], &pb, &[]);
    let v = validator("dataset-part.schema.json");
    for p in [&pa, &pb] {
        assert_valid(&v, &read_json(p.join("part.json")), "dataset part.json");
    }
    let merged = root.join("merged");
    let m = merge(&r, &[&pb, &pa], &merged, &["--threads", "1"])
        .expect_code(0)
        .json();
    assert_eq!(m["inputs_hash"], want["inputs_hash"]);
    assert_eq!(tree(&merged), tree(&single), "two parts");

    let singles: Vec<PathBuf> = d
        .iter()
        .enumerate()
        .map(|(i, dr)| {
            let p = root.join(format!("p{i}"));
            part(&r, &[dr], &p, &[]);
            p
        })
        .collect();
    let merged3 = root.join("merged3");
    let refs: Vec<&Path> = singles.iter().map(|p| p.as_path()).collect();
    merge(&r, &refs, &merged3, &[]).expect_code(0);
    assert_eq!(tree(&merged3), tree(&single), "a part per drive");

    // A second run of the same unit does nothing (a retried or resumed unit).
    let again = part(&r, &[&d[1]], &pb, &[]).json();
    assert_eq!(again["up_to_date"], true, "{again}");
    let again = merge(&r, &[&pb, &pa], &merged, &[]).expect_code(0).json();
    assert_eq!(again["up_to_date"], true, "{again}");

    // WebDataset only: parts made for it merge to the single-machine WebDataset build.
    let wsingle = root.join("wsingle");
    ugv![
        "build-dataset",
        "--pipeline",
        &r,
        "--drives",
        &d[0],
        &d[1],
        &d[2],
        "--out",
        &wsingle,
        "--format",
        "webdataset"
    ]
    .ok();
    let wp = root.join("wp");
    part(&r, &[&d[0], &d[1], &d[2]], &wp, &["--format", "webdataset"]);
    let wmerged = root.join("wmerged");
    merge(&r, &[&wp], &wmerged, &[]).expect_code(0);
    assert_eq!(tree(&wmerged), tree(&wsingle), "webdataset only");
    // The parts' formats are the merge's: asking for others is refused.
    let e = merge(&r, &[&wp], &root.join("x"), &["--format", "both"]).expect_code(1);
    assert!(e.stderr.contains("the parts were made for"), "{}", e.stderr);
}

#[test]
fn damaged_or_mismatched_parts_are_refused_and_nothing_is_published() {
    let t = tempfile::tempdir().unwrap();
    let root = t.path();
    let d = drives(root);
    let r = recipe(root, "");
    let pa = root.join("pa");
    let pb = root.join("pb");
    part(&r, &[&d[0], &d[1]], &pa, &[]);
    part(&r, &[&d[2]], &pb, &[]);
    let out = root.join("ds");

    // The same drive in two parts.
    let pc = root.join("pc");
    part(&r, &[&d[1]], &pc, &[]);
    let e = merge(&r, &[&pa, &pb, &pc], &out, &[]).expect_code(1);
    assert!(
        e.stderr.contains("drive `d2` is in two parts"),
        "{}",
        e.stderr
    );

    // Another recipe.
    let other = recipe(root, "# another\n");
    let other_text = std::fs::read_to_string(&other)
        .unwrap()
        .replace("target_mb = 0.3", "target_mb = 0.4");
    std::fs::write(&other, other_text).unwrap();
    let e = merge(&other, &[&pa, &pb], &out, &[]).expect_code(1);
    assert!(
        e.stderr.contains("another [dataset] section"),
        "{}",
        e.stderr
    );

    // A flipped byte deep in a sample's payload: its drive's sha256 no longer matches.
    let bin = pa.join("samples.bin");
    let good = std::fs::read(&bin).unwrap();
    let mut bad = good.clone();
    let at = bad.len() * 3 / 4;
    bad[at] ^= 0x40;
    std::fs::write(&bin, &bad).unwrap();
    let e = merge(&r, &[&pa, &pb], &out, &[]).expect_code(1);
    assert!(
        e.stderr.contains("samples.bin")
            && (e.stderr.contains("sha256") || e.stderr.contains("byte")),
        "{}",
        e.stderr
    );
    assert!(!out.exists(), "a failed merge published {}", out.display());

    // Cut short: refused before anything is read, naming the sizes.
    std::fs::write(&bin, &good[..good.len() - 1000]).unwrap();
    let e = merge(&r, &[&pa, &pb], &out, &[]).expect_code(1);
    assert!(e.stderr.contains("part.json says"), "{}", e.stderr);
    assert!(!out.exists());

    // Not a part at all.
    let e = merge(&r, &[&d[0]], &out, &[]).expect_code(1);
    assert!(e.stderr.contains("part.json"), "{}", e.stderr);

    // Repaired, it merges.
    std::fs::write(&bin, &good).unwrap();
    merge(&r, &[&pa, &pb], &out, &[]).expect_code(0);
    assert!(out.join("manifest.json").exists());
}

fn campus_odometry() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/campus-odometry.toml")
}

/// A simulated campus drive with odometry and ground truth only, ingested.
fn campus_store(root: &Path, tag: &str, route: &str, seed: &str) -> PathBuf {
    let sim = root.join(format!("sim-{tag}"));
    ugv![
        "simulate",
        "--world",
        "campus",
        "--route",
        route,
        "--seconds",
        "30",
        "--seed",
        seed,
        "--odometry-only",
        "--out",
        sim
    ]
    .ok();
    let store = root.join(tag);
    ugv![
        "ingest",
        sim.join("drive.bag"),
        "--pipeline",
        campus_odometry(),
        "--out",
        store
    ]
    .ok();
    store
}

#[test]
fn merged_odometry_parts_equal_the_single_report() {
    let t = tempfile::tempdir().unwrap();
    let root = t.path();
    let a = campus_store(root, "a", "training", "61");
    let b = campus_store(root, "b", "unseen", "62");
    let c = campus_store(root, "c", "training", "63");
    let labels = root.join("sim-a/regions.geojson");
    let p = campus_odometry();
    let single = root.join("single");
    let a = format!("{}@training", a.display());
    let b_tag = format!("{}@unseen", b.display());
    let c = format!("{}@training", c.display());
    ugv![
        "evaluate-odometry",
        "--pipeline",
        &p,
        "--drives",
        &a,
        &b_tag,
        &c,
        "--labels",
        &labels,
        "--out",
        &single
    ]
    .ok();
    let part = |name: &str, drives: &[&dyn AsRef<std::ffi::OsStr>]| {
        let out = root.join(name);
        ugv![
            "evaluate-odometry",
            "--pipeline",
            &p,
            "--part",
            "--labels",
            &labels,
            "--out",
            &out
        ]
        .arg("--drives")
        .args(drives.iter().map(|d| d.as_ref()))
        .ok();
        out
    };
    let pa = part("pa", &[&a, &b_tag]);
    let pc = part("pc", &[&c]);
    assert_valid(
        &validator("odometry-part.schema.json"),
        &read_json(pc.join("part.json")),
        "odometry part.json",
    );
    let merged = root.join("merged");
    ugv![
        "evaluate-odometry",
        "--pipeline",
        &p,
        "--merge",
        &pa,
        &pc,
        "--out",
        &merged
    ]
    .ok();
    // report.json (route tables pooled over drives), report.md, every plot and TUM file.
    assert_eq!(tree(&merged), tree(&single));
    let rep = read_json(merged.join("report.json"));
    assert_eq!(rep["routes"].as_array().unwrap().len(), 2, "{rep}");

    // Another pairing than the parts' is refused, naming it.
    let e = ugv![
        "evaluate-odometry",
        "--pipeline",
        &p,
        "--merge",
        &pa,
        &pc,
        "--out",
        root.join("x"),
        "--delta",
        "5"
    ]
    .code(1);
    assert!(e.stderr.contains("pairing"), "{}", e.stderr);
    // A damaged results file is refused, and nothing is published.
    let rf = pc.join("results.msgpack");
    let mut bytes = std::fs::read(&rf).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 1;
    std::fs::write(&rf, bytes).unwrap();
    let e = ugv![
        "evaluate-odometry",
        "--pipeline",
        &p,
        "--merge",
        &pa,
        &pc,
        "--out",
        root.join("y")
    ]
    .code(1);
    assert!(
        e.stderr.contains("results.msgpack") && e.stderr.contains("sha256"),
        "{}",
        e.stderr
    );
    assert!(!root.join("y").exists());
    // The same drive twice.
    let e = ugv![
        "evaluate-odometry",
        "--pipeline",
        &p,
        "--merge",
        &pa,
        &pa,
        "--out",
        root.join("z")
    ]
    .code(1);
    assert!(e.stderr.contains("is in two parts"), "{}", e.stderr);
}

#[test]
fn run_unit_runs_a_plan_by_hand_skips_what_is_done_and_refuses_what_is_not_ready() {
    let t = tempfile::tempdir().unwrap();
    let root = t.path();
    let d = drives(root);
    let r = recipe(root, "");
    let plan = root.join("PLAN.json");
    let work = root.join("work");
    let o = ugv![
        "plan",
        "--pipeline",
        &r,
        "--drives",
        &d[0],
        &d[1],
        &d[2],
        "--work",
        &work,
        "--out",
        &plan,
        "--drives-per-part",
        "2",
        "--json"
    ]
    .ok()
    .json();
    // Two dataset parts (2 + 1 drives) and the merge; the corridor recipe replays no odometry.
    assert_eq!(o["units"], 3, "{o}");
    assert_valid(
        &validator("plan.schema.json"),
        &read_json(&plan),
        "PLAN.json",
    );
    assert_eq!(
        o["stages"],
        serde_json::json!([["map", 2], ["reduce", 1]]),
        "{o}"
    );
    let unit = |args: &[&str]| ugv!["run-unit", &plan].args(args).run();
    let e = unit(&["--unit", "dataset-merge"]).expect_code(1);
    assert!(
        e.stderr
            .contains("reads the output of `dataset-part-d1`, which has not finished"),
        "{}",
        e.stderr
    );
    let e = unit(&["--stage", "map", "--index", "2"]).expect_code(1);
    assert!(
        e.stderr.contains("stage `map` has 2 units (0–1)"),
        "{}",
        e.stderr
    );
    // The index from the engine's environment, as a Slurm array task or Kubernetes Indexed Job gets it.
    let line = ugv!["run-unit", &plan, "--stage", "map"]
        .env("SLURM_ARRAY_TASK_ID", "0")
        .ok();
    let first: serde_json::Value = serde_json::from_str(line.stdout.trim()).unwrap();
    assert_eq!(
        (first["unit"].as_str(), first["status"].as_str()),
        (Some("dataset-part-d1"), Some("done")),
        "{first}"
    );
    ugv!["run-unit", &plan, "--stage", "map"]
        .env("JOB_COMPLETION_INDEX", "1")
        .ok();
    let merged: serde_json::Value = serde_json::from_str(
        unit(&["--unit", "dataset-merge"])
            .expect_code(0)
            .stdout
            .trim(),
    )
    .unwrap();
    assert_eq!(merged["status"], "done", "{merged}");
    let results = validator("unit-result.schema.json");
    assert_valid(&results, &merged, "run-unit's line");
    assert_valid(
        &results,
        &read_json(work.join("units/dataset-merge.json")),
        "the done record",
    );
    let again: serde_json::Value = serde_json::from_str(
        unit(&["--unit", "dataset-merge"])
            .expect_code(0)
            .stdout
            .trim(),
    )
    .unwrap();
    assert_eq!(again["status"], "skipped", "{again}");
    assert_eq!(again["hash"], merged["hash"]);
    let single = root.join("single");
    ugv![
        "build-dataset",
        "--pipeline",
        &r,
        "--drives",
        &d[0],
        &d[1],
        &d[2],
        "--out",
        &single
    ]
    .ok();
    assert_eq!(tree(&work.join("dataset")), tree(&single));
    // A changed input changes the hash: the unit runs again instead of being skipped.
    let text = std::fs::read_to_string(&r).unwrap();
    std::fs::write(&r, format!("{text}\n# edited\n")).unwrap();
    let redo: serde_json::Value = serde_json::from_str(
        unit(&["--stage", "map", "--index", "0"])
            .expect_code(0)
            .stdout
            .trim(),
    )
    .unwrap();
    assert_eq!(redo["status"], "done", "{redo}");
    assert_ne!(redo["hash"], first["hash"]);
    // A plan is refused for another file, and a file that is not a plan is never replaced.
    let not_plan = root.join("notes.json");
    std::fs::write(&not_plan, "{\"mine\": 1}").unwrap();
    let e = ugv![
        "plan",
        "--pipeline",
        &r,
        "--drives",
        &d[0],
        "--work",
        &work,
        "--out",
        &not_plan
    ]
    .code(1);
    assert!(
        e.stderr.contains("is not a plan; not replaced"),
        "{}",
        e.stderr
    );
    assert_eq!(std::fs::read_to_string(&not_plan).unwrap(), "{\"mine\": 1}");
    // Files beside the plan that look like a temporary of it are the user's too.
    let plan2 = root.join("PLAN2.json");
    let theirs = root.join("PLAN2.json.tmp");
    std::fs::write(&theirs, "theirs").unwrap();
    ugv![
        "plan",
        "--pipeline",
        &r,
        "--drives",
        &d[0],
        "--work",
        &work,
        "--out",
        &plan2
    ]
    .ok();
    assert_eq!(std::fs::read_to_string(&theirs).unwrap(), "theirs");
    let left: Vec<String> = std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("PLAN2.json.tmp."))
        .collect();
    assert!(left.is_empty(), "temporaries left: {left:?}");
}

/// The recipe of [`recipe`] with the odometry replay of the campus study (2 s pairs, for
/// drives of 5 s).
fn recipe_with_odometry(dir: &Path) -> PathBuf {
    let campus = std::fs::read_to_string(campus_odometry()).unwrap();
    let start = campus
        .find("[odometry]\n")
        .expect("[odometry] in the campus recipe");
    let end = campus
        .find("# Classes by")
        .expect("the environment section's comment");
    let odo = campus[start..end].replace("delta = 10.0", "delta = 2.0");
    assert!(odo.contains("delta = 2.0"));
    recipe(dir, &odo)
}

/// `UGVDATA_PYTHON`, or a note that the engine checks are skipped.
fn engine_python() -> Option<String> {
    let py = std::env::var("UGVDATA_PYTHON").ok();
    if py.is_none() {
        eprintln!("skipped: UGVDATA_PYTHON is not set (.ci/run sets it, with ray in its venv)");
    }
    py
}

fn harness(py: &str, engine: &str, plan: &Path, extra: &[&str]) -> (i32, serde_json::Value) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/scale_engines.py");
    let o = Cmd::new(py)
        .arg(&script)
        .args([engine, "--ugvdata", env!("CARGO_BIN_EXE_ugvdata")])
        .arg("--plan")
        .arg(plan)
        .args(extra)
        .run();
    let last = o.stdout.lines().last().unwrap_or("").to_string();
    let v: serde_json::Value = serde_json::from_str(&last).unwrap_or_else(|e| {
        panic!(
            "{engine} harness printed no JSON ({e}):\n{}\n--- stderr\n{}",
            o.stdout, o.stderr
        )
    });
    (o.code, v)
}

#[test]
fn ray_and_slurm_run_six_drives_and_equal_one_machine_with_a_killed_task_retried() {
    let Some(py) = engine_python() else { return };
    let t = tempfile::tempdir().unwrap();
    let root = t.path();
    let r = recipe_with_odometry(root);
    let names: Vec<String> = (1..=6).map(|i| format!("d{i}")).collect();
    let mut raws = Vec::new();
    for (i, n) in names.iter().enumerate() {
        let raw = root.join("raw").join(n);
        ugv![
            "simulate",
            "--world",
            "corridor",
            "--seconds",
            "5",
            "--seed",
            (80 + i).to_string(),
            "--camera-subsample",
            "4",
            "--out",
            &raw
        ]
        .ok();
        raws.push(raw);
    }
    // One machine: ingest each drive, build the dataset, evaluate odometry. The stores sit as
    // deep as the plan's (`<dir>/drives/<name>`), so their drive.json name the logs alike.
    let single = root.join("s");
    let mut stores = Vec::new();
    for (n, raw) in names.iter().zip(&raws) {
        let store = single.join("drives").join(n);
        ugv![
            "ingest",
            raw.join("drive.bag"),
            "--pipeline",
            &r,
            "--out",
            &store
        ]
        .ok();
        stores.push(store);
    }
    ugv![
        "build-dataset",
        "--pipeline",
        &r,
        "--out",
        single.join("dataset")
    ]
    .arg("--drives")
    .args(&stores)
    .ok();
    ugv![
        "evaluate-odometry",
        "--pipeline",
        &r,
        "--out",
        single.join("odometry")
    ]
    .arg("--drives")
    .args(&stores)
    .ok();

    let plan_for = |tag: &str| {
        let plan = root.join(format!("{tag}.plan.json"));
        ugv![
            "plan",
            "--pipeline",
            &r,
            "--work",
            root.join(tag),
            "--out",
            &plan
        ]
        .arg("--raw")
        .args(&raws)
        .ok();
        plan
    };

    // Ray: a head node and a second node, one CPU each; the worker running one dataset part
    // is killed with its process group mid-run, and Ray retries the unit.
    let plan = plan_for("wr");
    let (code, v) = harness(&py, "ray", &plan, &["--kill-unit", "dataset-part-d3"]);
    assert_eq!(code, 0, "{v:#}");
    assert_eq!(v["stopped"], true, "the cluster was not stopped: {v:#}");
    assert!(v["killed"]["worker"].is_u64(), "nothing was killed: {v:#}");
    let s = &v["summary"];
    assert_eq!(s["nodes"], 2, "{s:#}");
    assert_eq!(s["units"].as_object().unwrap().len(), 6 + 12 + 2, "{s:#}");
    assert!(
        s["units"]
            .as_object()
            .unwrap()
            .values()
            .all(|u| u["status"] == "done"),
        "{s:#}"
    );
    assert!(
        s["units"]["dataset-part-d3"]["attempts"].as_u64().unwrap() >= 2,
        "no retry: {s:#}"
    );
    assert_eq!(
        tree(&root.join("wr/dataset")),
        tree(&single.join("dataset")),
        "Ray's dataset"
    );
    assert_eq!(
        tree(&root.join("wr/odometry")),
        tree(&single.join("odometry")),
        "Ray's odometry report"
    );
    // Resuming the finished plan skips every unit.
    let line = ugv!["run-unit", &plan, "--unit", "dataset-merge"].ok();
    assert!(
        line.stdout.contains("\"status\":\"skipped\""),
        "{}",
        line.stdout
    );

    // Slurm: munged, slurmctld and slurmd from Debian's packages, one array per stage.
    let plan = plan_for("ws");
    let (code, v) = harness(&py, "slurm", &plan, &[]);
    if code == 77 && std::env::var("UGVDATA_REQUIRE_SLURM").is_err() {
        eprintln!("skipped the Slurm half: {}", v["skipped"]);
        return;
    }
    assert_eq!(code, 0, "{v:#}");
    assert_eq!(v["stopped"], true, "{v:#}");
    assert_eq!(v["jobs"].as_array().unwrap().len(), 3, "{v:#}");
    assert_eq!(
        tree(&root.join("ws/dataset")),
        tree(&single.join("dataset")),
        "Slurm's dataset"
    );
    assert_eq!(
        tree(&root.join("ws/odometry")),
        tree(&single.join("odometry")),
        "Slurm's odometry report"
    );
}
