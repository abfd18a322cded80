//! Drive stores that reference their inputs' payloads instead of copying them (issue #21),
//! against self-contained ones (`ingest --copy-payloads`): the same datasets, and a moved or
//! changed input reported, never read wrong.

use std::path::{Path, PathBuf};

use crate::util::*;

/// The 4 s corridor drive (bag + pcap) these tests share.
fn simulate(dir: &Path) -> (PathBuf, PathBuf) {
    corridor_logs(dir, "77")
}

fn ingest(inputs: &[&Path], out: &Path, copy: bool) -> serde_json::Value {
    let mut c = ugv!["ingest", "--pipeline", corridor_recipe(), "--out", out];
    for i in inputs {
        c = c.arg(i);
    }
    if copy {
        c = c.arg("--copy-payloads");
    }
    c.ok();
    read_json(out.join("drive.json"))
}

fn build(store: &Path, out: &Path) -> Cmd {
    ugv![
        "build-dataset",
        "--pipeline",
        corridor_recipe(),
        "--drives",
        store,
        "--out",
        out,
        "--json"
    ]
}

fn bytes_under(dir: &Path) -> usize {
    tree(dir).iter().map(|(_, b)| b.len()).sum()
}

#[test]
fn referenced_and_copied_stores_hold_the_same_tables_and_give_the_same_dataset() {
    let d = Dir::new();
    let (bag, pcap) = simulate(&d.join("logs"));
    // Stores of the same name: a dataset names its drives.
    let (rs, cs) = (d.join("ref/drive"), d.join("copy/drive"));
    let logs_before = tree(&d.join("logs"));
    let r = ingest(&[&bag, &pcap], &rs, false);
    let c = ingest(&[&bag, &pcap], &cs, true);
    // A store that points into the logs writes nothing beside them, and leaves nothing of its
    // own making (index spools) behind.
    for store in [&rs, &cs] {
        let names: Vec<String> = tree(store).into_iter().map(|f| f.0).collect();
        assert!(names.iter().all(|n| !n.contains("spool")), "{names:?}");
    }

    assert_eq!(r["schema"], "ugvdata/drive/2");
    assert_eq!(r["payloads"], "referenced");
    assert_eq!(c["payloads"], "copied");
    // Both inputs are referenced (uncompressed bag chunks, pcap packets), from the store's
    // point of view and absolutely.
    for (s, name) in [(0, "drive.bag"), (1, "velodyne.pcap")] {
        let loc = &r["sources"][s]["files"][0]["location"];
        assert_eq!(loc["from_store"], format!("../../logs/{name}"), "{loc}");
        let abs = d.join("logs").join(name).canonicalize().unwrap();
        assert_eq!(loc["absolute"], abs.display().to_string());
        assert!(c["sources"][s]["files"][0].get("location").is_none());
    }
    // What the store says about the data is the same; the mode is not an input.
    assert_eq!(r["inputs_hash"], c["inputs_hash"]);
    assert_eq!(
        r["streams"].as_object().unwrap().len(),
        c["streams"].as_object().unwrap().len()
    );
    for (name, s) in r["streams"].as_object().unwrap() {
        assert_eq!(s["count"], c["streams"][name]["count"], "{name}");
        assert_eq!(s["rows"], c["streams"][name]["rows"], "{name}");
        if s["blob"].is_null() {
            // Tables of streams without payloads are the same files; the others differ in
            // where their blob columns point.
            assert_eq!(
                s["table_sha256"], c["streams"][name]["table_sha256"],
                "{name}"
            );
        }
    }
    // The copies are what made a store as large as its logs.
    let (rb, cb) = (
        bytes_under(&rs.join("blobs")),
        bytes_under(&cs.join("blobs")),
    );
    let logs = bytes_under(&d.join("logs"));
    assert!(rb * 50 < cb, "referenced blobs {rb} B, copied {cb} B");
    // (The bag and the pcap both hold the LiDAR packets.)
    assert!(cb * 3 > logs, "copied blobs {cb} B of {logs} B of logs");

    build(&rs, &d.join("ds-ref")).ok();
    build(&cs, &d.join("ds-copy")).ok();
    assert!(
        tree(&d.join("logs")) == logs_before,
        "the logs were changed"
    );
    let (a, b) = (tree(&d.join("ds-ref")), tree(&d.join("ds-copy")));
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    let shards = a.iter().filter(|f| f.0.ends_with(".tar")).count();
    assert!(
        shards > 0,
        "{:?}",
        a.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (fa, fb) in a.iter().zip(&b) {
        if fa.0 == "manifest.json" || fa.0 == "stats.json" {
            // The manifest records which store it came from by the sha256 of its
            // drive.json, and so the inputs hash (also in stats.json) differs; nothing else.
            let strip = |bytes: &[u8]| {
                let mut v: serde_json::Value = serde_json::from_slice(bytes).unwrap();
                v.as_object_mut().unwrap().remove("inputs_hash").unwrap();
                for d in v["drives"].as_array_mut().into_iter().flatten() {
                    d.as_object_mut()
                        .unwrap()
                        .remove("drive_json_sha256")
                        .unwrap();
                }
                v
            };
            assert_eq!(strip(&fa.1), strip(&fb.1));
        } else {
            assert!(
                fa.1 == fb.1,
                "{} differs between the two stores' datasets",
                fa.0
            );
        }
    }
}

#[test]
fn a_project_moved_whole_still_reads_and_a_moved_input_is_reported() {
    let d = Dir::new();
    let (bag, _) = simulate(&d.join("proj/logs"));
    ingest(&[&bag], &d.join("proj/drives/d1"), false);
    // Logs and stores moved together: found relative to the store.
    std::fs::rename(d.join("proj"), d.join("moved")).unwrap();
    build(&d.join("moved/drives/d1"), &d.join("ds")).ok();
    // The log moved away on its own: neither path has it.
    let store = d.join("moved/drives/d1");
    let found = d.join("moved/drives/d1/../../logs/drive.bag");
    let shown = ugv!["info", &store].ok().stdout;
    assert!(
        shown.contains(&format!("payloads read from {}", found.display())),
        "{shown}"
    );
    std::fs::rename(d.join("moved/logs/drive.bag"), d.join("elsewhere.bag")).unwrap();
    let shown = ugv!["info", &store].ok().stdout;
    assert!(shown.contains("drive.bag — MISSING"), "{shown}");
    let e = build(&d.join("moved/drives/d1"), &d.join("ds2"))
        .code(1)
        .stderr;
    assert!(
        e.contains("drive.bag")
            && e.contains("which is neither at")
            && e.contains("--copy-payloads"),
        "{e}"
    );
    assert!(!d.join("ds2").exists(), "nothing half-written");
}

#[test]
fn an_input_changed_after_ingest_is_refused_naming_the_bytes() {
    let d = Dir::new();
    let (bag, _) = simulate(&d.join("logs"));
    ingest(&[&bag], &d.join("drive"), false);
    let original = std::fs::read(&bag).unwrap();
    // Same size, other bytes: one flipped bit every 64 KiB lands in payloads the dataset uses.
    let mut changed = original.clone();
    for i in (32 << 10..changed.len()).step_by(64 << 10) {
        changed[i] ^= 0x10;
    }
    std::fs::write(&bag, &changed).unwrap();
    let e = build(&d.join("drive"), &d.join("ds")).code(1).stderr;
    assert!(
        e.contains("drive.bag: bytes ") && e.contains("CRC-32") && e.contains("ingest it again"),
        "{e}"
    );
    // Another size: refused before any byte is read.
    std::fs::write(&bag, &original[..original.len() - 10]).unwrap();
    let e = build(&d.join("drive"), &d.join("ds")).code(1).stderr;
    assert!(
        e.contains(&format!(
            "{} bytes, {} at ingest",
            original.len() - 10,
            original.len()
        )),
        "{e}"
    );
    // Put back, it reads again.
    std::fs::write(&bag, &original).unwrap();
    build(&d.join("drive"), &d.join("ds")).ok();
}

#[test]
fn compressed_chunks_are_copied_so_the_store_needs_only_what_it_references() {
    let d = Dir::new();
    ugv![
        "simulate",
        "--world",
        "corridor",
        "--seconds",
        "3",
        "--seed",
        "78",
        "--camera-subsample",
        "4",
        "--bag-compression",
        "lz4",
        "--out",
        d.join("logs"),
    ]
    .ok();
    let m = ingest(&[&d.join("logs/drive.bag")], &d.join("drive"), false);
    // Nothing lies verbatim in an lz4 bag: nothing is referenced, the store stands alone.
    assert_eq!(m["payloads"], "referenced");
    assert!(m["sources"][0]["files"][0].get("location").is_none(), "{m}");
    std::fs::remove_file(d.join("logs/drive.bag")).unwrap();
    build(&d.join("drive"), &d.join("ds")).ok();
}
