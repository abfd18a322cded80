//! `build-dataset --ingest LOG... --store DIR` (issue #21): a drive's logs to its store and a
//! dataset in one run, the samples made while the logs are still being hashed. The two
//! outputs must be the bytes `ingest` then `build-dataset` write, and a run that fails must
//! leave neither behind.

use std::path::Path;

use crate::util::*;

/// `build-dataset --ingest` of `logs` into `store`, with `more` as further --drives.
fn one_run(logs: &[&Path], store: &str, more: &[&Path], out: &Path) -> Cmd {
    let mut c = ugv!["build-dataset", "--pipeline", corridor_recipe(), "--ingest"];
    for l in logs {
        c = c.arg(l);
    }
    c = c
        .args(["--store", store])
        .arg("--out")
        .arg(out)
        .arg("--json");
    if !more.is_empty() {
        c = c.arg("--drives");
        for m in more {
            c = c.arg(m);
        }
    }
    c
}

#[test]
fn one_run_writes_the_bytes_of_ingest_then_build_dataset() {
    let d = Dir::new();
    let (bag, pcap) = corridor_logs(&d.join("logs"), "41");
    let other = corridor_store(d.path(), "other", "3", "42");
    // Two commands, into a/ ...
    ugv![
        "ingest",
        &bag,
        &pcap,
        "--pipeline",
        corridor_recipe(),
        "--out",
        d.join("a/drive")
    ]
    .ok();
    ugv![
        "build-dataset",
        "--pipeline",
        corridor_recipe(),
        "--drives",
        d.join("a/drive@hall"),
        &other,
        "--out",
        d.join("a/ds")
    ]
    .ok();
    // ... and one run into b/ (the same depth: the store locates its logs relative to itself).
    let store_b = d.join("b/drive");
    let o = one_run(
        &[&bag, &pcap],
        &format!("{}@hall", store_b.display()),
        &[&other],
        &d.join("b/ds"),
    )
    .ok()
    .json();
    let (sa, sb) = (tree(&d.join("a/drive")), tree(&store_b));
    assert_eq!(
        sa.iter().map(|f| &f.0).collect::<Vec<_>>(),
        sb.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (fa, fb) in sa.iter().zip(&sb) {
        assert!(fa.1 == fb.1, "store file {} differs", fa.0);
    }
    let (da, db) = (tree(&d.join("a/ds")), tree(&d.join("b/ds")));
    assert_eq!(da.len(), db.len());
    for (fa, fb) in da.iter().zip(&db) {
        assert!(
            fa.0 == fb.0 && fa.1 == fb.1,
            "dataset file {} differs",
            fa.0
        );
    }
    // The drive.json the manifest names is the published one, hashes filled in.
    let dj = read_json(store_b.join("drive.json"));
    for s in dj["sources"].as_array().unwrap() {
        let f = &s["files"][0];
        assert_eq!(f["sha256"].as_str().unwrap().len(), 64, "{f}");
    }
    assert_eq!(dj["inputs_hash"].as_str().unwrap().len(), 64);
    let m = read_json(d.join("b/ds/manifest.json"));
    let drive = m["drives"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["name"] == "drive")
        .unwrap();
    assert_eq!(drive["route"], "hall");
    let on_disk = ugvdata::hash::sha256_file(&store_b.join("drive.json"))
        .unwrap()
        .1;
    assert_eq!(drive["drive_json_sha256"], on_disk.as_str());
    // The summary is build-dataset's, with the ingest's beside it.
    assert_eq!(o["samples"], m["samples"]);
    assert_eq!(o["drive"]["drive"], store_b.display().to_string());
    assert_eq!(o["drive"]["lossy"], false);
    assert!(o["drive"]["streams"].as_array().unwrap().len() >= 4);
    // Nothing else was made beside the outputs (no staging left).
    assert_eq!(names(&d.join("b")), ["drive", "ds"]);
}

#[test]
fn a_failed_build_leaves_neither_the_store_nor_the_dataset() {
    let d = Dir::new();
    let (bag, _) = corridor_logs(&d.join("logs"), "43");
    d.mkdir("out");
    let store = d.join("out/drive");
    // The steering recipe takes no labels file: the ingest has begun when the build finds
    // out.
    let e = ugv![
        "build-dataset",
        "--pipeline",
        corridor_recipe(),
        "--ingest",
        &bag,
        "--store",
        &store,
        "--labels",
        d.write("nowhere.geojson", "{}"),
        "--out",
        d.join("out/ds")
    ]
    .run();
    assert_eq!(e.code, 1, "{}", e.stderr);
    assert!(e.stderr.contains("nowhere.geojson"), "{}", e.stderr);
    assert!(
        names(&d.join("out")).is_empty(),
        "{:?}",
        names(&d.join("out"))
    );
}

#[test]
fn one_run_refuses_to_replace_what_is_not_its_own() {
    let d = Dir::new();
    let (bag, _) = corridor_logs(&d.join("logs"), "44");
    // A directory of the user's where the store would go: refused, with --force too.
    let mine = d.mkdir("out/drive");
    std::fs::write(mine.join("notes.txt"), "mine").unwrap();
    for force in [false, true] {
        let mut c = one_run(&[&bag], mine.to_str().unwrap(), &[], &d.join("out/ds"));
        if force {
            c = c.arg("--force");
        }
        let e = c.run();
        assert_ne!(e.code, 0, "force {force}");
        assert!(e.stderr.contains("out/drive"), "{}", e.stderr);
        assert_eq!(names(&mine), ["notes.txt"]);
        assert_eq!(names(&d.join("out")), ["drive"], "force {force}");
    }
    // A dataset directory that is not a dataset: the store is not published either.
    let ds = d.mkdir("out2/ds");
    // (out2/drive does not exist yet.)
    std::fs::write(ds.join("keep.txt"), "mine").unwrap();
    let store = d.join("out2/drive");
    let e = one_run(&[&bag], store.to_str().unwrap(), &[], &ds)
        .arg("--force")
        .run();
    assert_ne!(e.code, 0);
    assert_eq!(names(&ds), ["keep.txt"]);
    assert_eq!(names(&d.join("out2")), ["ds"]);
    // --ingest needs --store.
    ugv![
        "build-dataset",
        "--pipeline",
        corridor_recipe(),
        "--ingest",
        &bag,
        "--out",
        d.join("x")
    ]
    .code(2);
}

#[test]
fn one_run_on_a_truncated_log_keeps_what_is_intact_and_exits_3() {
    let d = Dir::new();
    let (bag, _) = corridor_logs(&d.join("logs"), "45");
    let bytes = std::fs::read(&bag).unwrap();
    let cut = d.write("cut/drive.bag", &bytes[..bytes.len() * 3 / 4]);
    let store = d.join("out/drive");
    let o = one_run(&[&cut], store.to_str().unwrap(), &[], &d.join("out/ds"))
        .code(3)
        .json();
    assert_eq!(o["drive"]["lossy"], true);
    let samples = o["samples"].as_u64().unwrap();
    assert!(samples > 0, "{o}");
    assert!(read_json(store.join("drive.json"))["lossy"] == true);
    // The same as the two commands give on the same damaged log.
    ugv![
        "ingest",
        &cut,
        "--pipeline",
        corridor_recipe(),
        "--out",
        d.join("two/drive")
    ]
    .code(3);
    let two = ugv![
        "build-dataset",
        "--pipeline",
        corridor_recipe(),
        "--drives",
        d.join("two/drive"),
        "--out",
        d.join("two/ds"),
        "--json"
    ]
    .ok()
    .json();
    assert_eq!(two["samples"], samples);
    assert_eq!(two["dropped"], o["dropped"]);
}
