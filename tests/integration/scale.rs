//! Work units (issue #20): `build-dataset --part` / `--merge` give the single-machine dataset
//! byte for byte, however the drives are grouped; damaged or mismatched parts are refused.

use std::path::{Path, PathBuf};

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
    ugv!["simulate", "--world", "campus", "--route", route, "--seconds", "30", "--seed", seed, "--odometry-only", "--out", sim].ok();
    let store = root.join(tag);
    ugv!["ingest", sim.join("drive.bag"), "--pipeline", campus_odometry(), "--out", store].ok();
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
    let b_tag = format!("{}@unseen", b.display());
    ugv!["evaluate-odometry", "--pipeline", &p, "--drives", &a, &b_tag, &c, "--labels", &labels, "--out", &single].ok();
    let part = |name: &str, drives: &[&dyn AsRef<std::ffi::OsStr>]| {
        let out = root.join(name);
        ugv!["evaluate-odometry", "--pipeline", &p, "--part", "--labels", &labels, "--out", &out]
            .arg("--drives")
            .args(drives.iter().map(|d| d.as_ref()))
            .ok();
        out
    };
    let pa = part("pa", &[&a, &b_tag]);
    let pc = part("pc", &[&c]);
    let merged = root.join("merged");
    ugv!["evaluate-odometry", "--pipeline", &p, "--merge", &pa, &pc, "--out", &merged].ok();
    // report.json (route tables pooled over drives), report.md, every plot and TUM file.
    assert_eq!(tree(&merged), tree(&single));
    let rep = read_json(merged.join("report.json"));
    assert_eq!(rep["routes"].as_array().unwrap().len(), 2, "{rep}");

    // Another pairing than the parts' is refused, naming it.
    let e = ugv!["evaluate-odometry", "--pipeline", &p, "--merge", &pa, &pc, "--out", root.join("x"), "--delta", "5"].code(1);
    assert!(e.stderr.contains("pairing"), "{}", e.stderr);
    // A damaged results file is refused, and nothing is published.
    let rf = pc.join("results.msgpack");
    let mut bytes = std::fs::read(&rf).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 1;
    std::fs::write(&rf, bytes).unwrap();
    let e = ugv!["evaluate-odometry", "--pipeline", &p, "--merge", &pa, &pc, "--out", root.join("y")].code(1);
    assert!(e.stderr.contains("results.msgpack") && e.stderr.contains("sha256"), "{}", e.stderr);
    assert!(!root.join("y").exists());
    // The same drive twice.
    let e = ugv!["evaluate-odometry", "--pipeline", &p, "--merge", &pa, &pa, "--out", root.join("z")].code(1);
    assert!(e.stderr.contains("is in two parts"), "{}", e.stderr);
}
