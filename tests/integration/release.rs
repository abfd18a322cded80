//! `ugvdata release` and `ugvdata verify`: a release checks with `sha256sum -c`, a flipped
//! byte in any file, a truncated shard, a missing or extra file are caught, a crash before the
//! commit leaves no visible release, and the Python loading example runs on it.

use std::path::{Path, PathBuf};

use crate::schemas::{assert_valid, validator};
use crate::util::{corridor_recipe, corridor_store, read_json, ugv, Cmd, Dir};

/// A small corridor dataset (simulated, ingested, built).
fn dataset(root: &Path, seconds: &str) -> PathBuf {
    let drive = corridor_store(root, &format!("drive{seconds}"), seconds, "4");
    let recipe = corridor_recipe();
    let ds = root.join(format!("ds{seconds}"));
    ugv![
        "build-dataset",
        "--pipeline",
        recipe,
        "--drives",
        drive,
        "--out",
        ds
    ]
    .ok();
    ds
}

/// A byte-for-byte copy (no hard links), so damage stays in the copy.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let t = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_tree(&p, &t);
        } else {
            std::fs::write(&t, std::fs::read(&p).unwrap()).unwrap();
        }
    }
}

/// `verify --json` and `verify` on `dir` both exit 1; returns the JSON and the text report.
fn verify_fails(dir: &Path) -> (serde_json::Value, String) {
    let v = ugv!["verify", dir, "--json"].code(1).json();
    assert_eq!(v["ok"], false);
    let text = ugv!["verify", dir].code(1).stderr;
    (v, text)
}

#[test]
fn release_verifies_and_every_kind_of_damage_is_caught() {
    let d = Dir::new();
    let ds = dataset(d.path(), "12");
    let rels = d.join("releases");
    let out = ugv![
        "release",
        "--dataset",
        ds,
        "--version",
        "1.0.0",
        "--out",
        rels,
        "--license",
        "CC-BY-4.0",
        "--json"
    ]
    .ok()
    .json();
    let rel = PathBuf::from(out["path"].as_str().unwrap());
    assert_eq!(rel, rels.join("corridor-steering-1.0.0"));
    // sha256sum reads SHA256SUMS as written.
    Cmd::new("sha256sum")
        .arg("-c")
        .arg("SHA256SUMS")
        .current_dir(&rel)
        .ok();
    let v = ugv!["verify", rel, "--json"].ok().json();
    assert_valid(&validator("verify.schema.json"), &v, "verify --json");
    assert_eq!(v["kind"], "release");
    let manifest = read_json(rel.join("manifest.json"));
    assert_eq!(
        v["samples"].as_u64().unwrap(),
        2 * manifest["samples"].as_u64().unwrap(),
        "tar and parquet both re-read"
    );
    let info = read_json(rel.join("release.json"));
    assert_valid(&validator("release.schema.json"), &info, "release.json");
    assert_eq!(info["license"], "CC-BY-4.0");
    let card = std::fs::read_to_string(rel.join("README.md")).unwrap();
    for section in [
        "## Motivation",
        "## Composition",
        "## Collection",
        "## Preprocessing",
        "## Intended uses",
        "## Citation",
        "## Known limitations",
    ] {
        assert!(card.contains(section), "{section} missing from the card");
    }
    assert!(
        card.contains(&format!("| train | {} |", manifest["samples"])),
        "{card}"
    );
    assert!(std::fs::read_to_string(rel.join("LICENSE"))
        .unwrap()
        .contains("CC-BY-4.0"));
    for f in ["dataset-manifest.schema.json", "dataset-stats.schema.json"] {
        assert!(rel.join("schemas").join(f).is_file());
    }

    // One flipped byte in each file of the release, in a fresh copy each time.
    let files: Vec<String> = std::fs::read_to_string(rel.join("SHA256SUMS"))
        .unwrap()
        .lines()
        .map(|l| l.split_once("  ").unwrap().1.to_string())
        .chain(["SHA256SUMS".to_string()])
        .collect();
    assert!(files.len() >= 10, "{files:?}");
    for (k, f) in files.iter().enumerate() {
        let c = d.join(format!("flip{k}"));
        copy_tree(&rel, &c);
        let p = c.join(f);
        let mut b = std::fs::read(&p).unwrap();
        let i = b.len() / 2;
        b[i] ^= 0x01;
        std::fs::write(&p, &b).unwrap();
        let (v, text) = verify_fails(&c);
        if f != "SHA256SUMS" {
            assert_eq!(v["problems"][0]["file"], f.as_str(), "{f}: {text}");
        }
        assert!(
            text.contains(f.as_str()) || f == "SHA256SUMS",
            "{f}: {text}"
        );
    }
    // A truncated shard names the shard and the last sample read.
    let c = d.join("trunc");
    copy_tree(&rel, &c);
    let tar = c.join("train-000000.tar");
    let b = std::fs::read(&tar).unwrap();
    std::fs::write(&tar, &b[..b.len() * 2 / 3]).unwrap();
    let (v, _) = verify_fails(&c);
    let p: Vec<&serde_json::Value> = v["problems"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["file"] == "train-000000.tar")
        .collect();
    assert!(
        p.iter()
            .any(|p| p["detail"].as_str().unwrap().contains("needs") && p["sample"].is_string()),
        "{v}"
    );
    // Missing and extra files.
    let c = d.join("missing");
    copy_tree(&rel, &c);
    std::fs::remove_file(c.join("stats.json")).unwrap();
    let (_, text) = verify_fails(&c);
    assert!(
        text.contains("stats.json: listed in SHA256SUMS but missing"),
        "{text}"
    );
    let c = d.join("extra");
    copy_tree(&rel, &c);
    std::fs::write(c.join("notes.txt"), "hello").unwrap();
    let (_, text) = verify_fails(&c);
    assert!(
        text.contains("notes.txt: not listed in SHA256SUMS (an extra file)"),
        "{text}"
    );
    // The dataset directory itself verifies without SHA256SUMS, and catches damage too.
    let v = ugv!["verify", ds, "--json"].ok().json();
    assert_eq!(v["kind"].as_str(), Some("dataset"), "{v}");

    // Never overwritten; bad versions and missing licences are refused.
    let e = ugv![
        "release",
        "--dataset",
        ds,
        "--version",
        "1.0.0",
        "--out",
        rels,
        "--license",
        "CC-BY-4.0"
    ]
    .code(1)
    .stderr;
    assert!(
        e.contains("already exists: a released version is never overwritten"),
        "{e}"
    );
    let e = ugv![
        "release",
        "--dataset",
        ds,
        "--version",
        "1.0",
        "--out",
        rels,
        "--license",
        "CC-BY-4.0"
    ]
    .code(1)
    .stderr;
    assert!(e.contains("expected a semantic version X.Y.Z"), "{e}");
    let e = ugv![
        "release",
        "--dataset",
        ds,
        "--version",
        "1.0.1",
        "--out",
        rels
    ]
    .code(1)
    .stderr;
    assert!(e.contains("no licence"), "{e}");

    // A crash after staging leaves the staging directory and no release; a re-run publishes.
    ugv![
        "release",
        "--dataset",
        ds,
        "--version",
        "1.1.0",
        "--out",
        rels,
        "--license",
        "CC-BY-4.0",
        "--previous",
        rel,
    ]
    .env("UGVDATA_RELEASE_CRASH_BEFORE_COMMIT", "1")
    .code(70);
    assert!(!rels.join("corridor-steering-1.1.0").exists());
    let staged = |rels: &Path| -> Vec<String> {
        std::fs::read_dir(rels)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(".corridor-steering-1.1.0.tmp-"))
            .collect()
    };
    assert_eq!(
        staged(&rels).len(),
        1,
        "the crashed run's staging directory stays"
    );
    ugv![
        "release",
        "--dataset",
        ds,
        "--version",
        "1.1.0",
        "--out",
        rels,
        "--license",
        "CC-BY-4.0",
        "--previous",
        rel,
        "--json"
    ]
    .ok()
    .json();
    assert!(staged(&rels).is_empty(), "the next run swept it");
    let rel2 = rels.join("corridor-steering-1.1.0");
    let log = std::fs::read_to_string(rel2.join("CHANGELOG.md")).unwrap();
    assert!(
        log.contains("since 1.0.0")
            && log.contains("inputs hash is unchanged")
            && log.contains("- changed: `README.md`, `release.json`"),
        "{log}"
    );
    ugv!["verify", rel2, "--json"].ok().json();
    // Shards are the same bytes as in 1.0.0.
    assert_eq!(
        std::fs::read(rel2.join("train-000000.tar")).unwrap(),
        std::fs::read(rel.join("train-000000.tar")).unwrap()
    );

    // The documented loading example (numpy and the standard library only).
    let Ok(py) = std::env::var("UGVDATA_PYTHON") else {
        eprintln!("note: UGVDATA_PYTHON is not set; the loading example is not run");
        return;
    };
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/examples/load_release.py");
    let src = std::fs::read_to_string(&example).unwrap();
    for l in src
        .lines()
        .filter(|l| l.starts_with("import ") || l.starts_with("from "))
    {
        let m = l.split_whitespace().nth(1).unwrap();
        assert!(
            [
                "argparse", "hashlib", "io", "json", "struct", "sys", "tarfile", "zlib", "pathlib",
                "numpy"
            ]
            .contains(&m),
            "the example imports {m}"
        );
    }
    let v = Cmd::new(&py).arg(&example).arg(&rel2).ok().json();
    assert_eq!(v["samples"], manifest["samples"]);
    assert_eq!(v["schedule_checked"], manifest["samples"]);
    for c in 0..3 {
        assert!(
            v["train_rgb_mean"][c].as_f64().unwrap().abs() < 1e-6
                && (v["train_rgb_std"][c].as_f64().unwrap() - 1.0).abs() < 1e-6,
            "{v}"
        );
    }
    assert!(v["train_range_mean"].as_f64().unwrap().abs() < 1e-6, "{v}");

    // The training scripts' dataset class (examples/train/ugvdata_dataset.py): exactly the
    // samples index.parquet lists, the corruptions the schedule gives (a stored epoch and one
    // beyond), zeroed after normalisation.
    let check = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_ugvdata_dataset.py");
    let o = Cmd::new(&py).arg(&check).arg(&rel2).run();
    let v: serde_json::Value = serde_json::from_str(o.stdout.trim())
        .unwrap_or_else(|e| panic!("{e}: {}\n{}", o.stdout, o.stderr));
    assert_eq!(o.code, 0, "{v:#}\n{}", o.stderr);
    assert_eq!(v["splits"]["train"], manifest["samples"], "{v}");
    let epochs = v["epochs_checked"].as_array().unwrap();
    assert_eq!(epochs.len(), 2, "{v}");
    let camera = epochs[0]["counts"]["camera"].as_u64().unwrap();
    assert!(
        camera > 0 && epochs[0]["counts"]["lidar"].as_u64().unwrap() > 0,
        "{v}"
    );
    for c in 0..3 {
        assert!(
            (v["train_rgb_std"][c].as_f64().unwrap() - 1.0).abs() < 1e-6,
            "{v}"
        );
    }
}
