//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository's fixtures folder.
pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// `../shared/realdata`, when it is there.
pub fn shared() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("note: ../shared/realdata is absent; this check is skipped");
        None
    }
}

/// Runs the binary with args.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ugvdata"))
        .args(args)
        .output()
        .expect("ugvdata runs")
}

/// Exit code, stdout and stderr of a run.
pub fn run_text(args: &[&str]) -> (i32, String, String) {
    let o = run(args);
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Runs and parses stdout as JSON.
pub fn run_json(args: &[&str]) -> (i32, serde_json::Value) {
    let (code, out, err) = run_text(args);
    let v = serde_json::from_str(&out)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {out}\nstderr: {err}"));
    (code, v)
}

/// A JSON oracle from fixtures/oracles.
pub fn oracle(name: &str) -> serde_json::Value {
    let p = fixtures().join("oracles").join(name);
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// A fresh temporary directory.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

/// Every file under `dir`, relative, sorted, with its bytes.
pub fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    fn walk(base: &Path, d: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.push((
                    p.strip_prefix(base).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// The shipped corridor recipe.
pub fn corridor_recipe() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/corridor-steering.toml")
}

/// A simulated corridor drive (camera at 1/4 resolution) ingested with the corridor recipe
/// into `root/<tag>`; returns the drive store.
pub fn corridor_store(root: &Path, tag: &str, seconds: &str, seed: &str) -> PathBuf {
    let sim = root.join(format!("sim-{tag}"));
    let (code, _, err) = run_text(&[
        "simulate",
        "--world",
        "corridor",
        "--seconds",
        seconds,
        "--seed",
        seed,
        "--camera-subsample",
        "4",
        "--out",
        sim.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let store = root.join(tag);
    let (code, _, err) = run_text(&[
        "ingest",
        sim.join("drive.bag").to_str().unwrap(),
        "--pipeline",
        corridor_recipe().to_str().unwrap(),
        "--out",
        store.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    store
}
