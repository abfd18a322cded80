//! Issue #22: runs that race for one output. Real processes, real file system: exactly one of
//! two racing writers wins and the loser says so; `--force` never deletes another run's output
//! half-way; a reader of a store being replaced reads the old or the new store whole, or fails
//! clearly; many concurrent runs into different outputs give what sequential runs give.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use crate::util::*;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_ugvdata"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn code(o: &Output) -> i32 {
    o.status.code().unwrap_or(-1)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Everything under `dir` except `drive.json` (which names its own path), plus the manifest's
/// inputs hash.
fn store_content(dir: &Path) -> (Vec<(String, Vec<u8>)>, serde_json::Value) {
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("drive.json")).unwrap()).unwrap();
    let files = tree(dir)
        .into_iter()
        .filter(|(n, _)| n != "drive.json")
        .collect();
    (files, m["inputs_hash"].clone())
}

fn hidden(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

/// The loser's message: the output was taken, by a live run or one that already finished.
fn lost(err: &str) -> bool {
    err.contains("another run is writing it")
        || err.contains("appeared while this run was working")
        || err.contains("already exists")
}

#[test]
fn two_racing_ingests_exactly_one_wins_and_its_drive_survives_whole() {
    let d = tempdir();
    let bags = [
        fixtures().join("ros1/test1.bag"),
        fixtures().join("ros1/example.bag"),
    ];
    let refs: Vec<_> = bags
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let out = d.path().join(format!("ref{i}"));
            let (c, _, err) = run_text(&["ingest", s(b), "--out", s(&out)]);
            assert_eq!(c, 0, "{err}");
            store_content(&out)
        })
        .collect();
    let arena = d.path().join("arena");
    std::fs::create_dir(&arena).unwrap();
    let mut wins = [0usize; 2];
    for rep in 0..20 {
        let out = arena.join(format!("drive{rep}"));
        // Alternate who starts first.
        let order = if rep % 2 == 0 { [0, 1] } else { [1, 0] };
        let children: Vec<(usize, Child)> = order
            .iter()
            .map(|&i| (i, spawn(&["ingest", s(&bags[i]), "--out", s(&out)])))
            .collect();
        let outs: Vec<(usize, Output)> = children
            .into_iter()
            .map(|(i, c)| (i, c.wait_with_output().unwrap()))
            .collect();
        let winners: Vec<usize> = outs
            .iter()
            .filter(|(_, o)| code(o) == 0)
            .map(|p| p.0)
            .collect();
        assert_eq!(
            winners.len(),
            1,
            "rep {rep}: {:?}",
            outs.iter().map(|(_, o)| stderr(o)).collect::<Vec<_>>()
        );
        for (_, o) in outs.iter().filter(|(_, o)| code(o) != 0) {
            assert_eq!(code(o), 1, "rep {rep}: {}", stderr(o));
            assert!(lost(&stderr(o)), "rep {rep}: {}", stderr(o));
        }
        let w = winners[0];
        wins[w] += 1;
        assert!(
            store_content(&out) == refs[w],
            "rep {rep}: the survivor is not the winner's drive, whole"
        );
        assert!(
            hidden(&arena).is_empty(),
            "rep {rep}: left {:?}",
            hidden(&arena)
        );
    }
    eprintln!("wins per input: {wins:?}");
}

#[test]
fn racing_force_replaces_never_leave_a_half_store() {
    let d = tempdir();
    let bags = [
        fixtures().join("ros1/test1.bag"),
        fixtures().join("ros1/example.bag"),
    ];
    let refs: Vec<_> = bags
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let out = d.path().join(format!("ref{i}"));
            let (c, _, err) = run_text(&["ingest", s(b), "--out", s(&out)]);
            assert_eq!(c, 0, "{err}");
            store_content(&out)
        })
        .collect();
    let arena = d.path().join("arena");
    std::fs::create_dir(&arena).unwrap();
    let out = arena.join("drive");
    let (c, _, err) = run_text(&["ingest", s(&bags[0]), "--out", s(&out)]);
    assert_eq!(c, 0, "{err}");
    for rep in 0..10 {
        let children: Vec<(usize, Child)> = [0usize, 1]
            .iter()
            .map(|&i| {
                (
                    i,
                    spawn(&["ingest", s(&bags[i]), "--out", s(&out), "--force"]),
                )
            })
            .collect();
        let mut last_ok = None;
        for (i, c) in children {
            let o = c.wait_with_output().unwrap();
            match code(&o) {
                0 => last_ok = Some(i),
                1 => assert!(
                    stderr(&o).contains("another run is writing it"),
                    "{}",
                    stderr(&o)
                ),
                c => panic!("rep {rep}: exit {c}: {}", stderr(&o)),
            }
        }
        assert!(last_ok.is_some(), "rep {rep}: neither run published");
        let now = store_content(&out);
        assert!(
            now == refs[0] || now == refs[1],
            "rep {rep}: a mixed or partial store"
        );
        assert!(
            hidden(&arena).is_empty(),
            "rep {rep}: left {:?}",
            hidden(&arena)
        );
    }
}

/// A short simulated corridor drive ingested into `out`.
fn corridor(root: &Path, seed: &str, out: &Path) -> PathBuf {
    let sim = root.join(format!("sim{seed}"));
    let (c, _, err) = run_text(&[
        "simulate",
        "--world",
        "corridor",
        "--seconds",
        "6",
        "--seed",
        seed,
        "--camera-subsample",
        "4",
        "--truth-seconds",
        "0",
        "--out",
        s(&sim),
    ]);
    assert_eq!(c, 0, "{err}");
    let bag = sim.join("drive.bag");
    let (c, _, err) = run_text(&[
        "ingest",
        s(&bag),
        "--pipeline",
        s(&corridor_recipe()),
        "--out",
        s(out),
        "--force",
    ]);
    assert_eq!(c, 0, "{err}");
    bag
}

fn build(store: &Path, out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ugvdata"))
        .args([
            "build-dataset",
            "--pipeline",
            s(&corridor_recipe()),
            "--drives",
            s(store),
            "--out",
            s(out),
            "--format",
            "parquet",
            "--force",
        ])
        .output()
        .unwrap()
}

#[test]
fn a_reader_during_a_replace_reads_one_store_whole_or_fails_clearly() {
    let d = tempdir();
    let store = d.path().join("drive");
    // Reference datasets of each version of the store, built from the same path.
    let bag_a = corridor(d.path(), "11", &store);
    let o = build(&store, &d.path().join("ref-a"));
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let bag_b = corridor(d.path(), "12", &store);
    let o = build(&store, &d.path().join("ref-b"));
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let (ref_a, ref_b) = (tree(&d.path().join("ref-a")), tree(&d.path().join("ref-b")));
    assert!(ref_a != ref_b);
    let (mut whole, mut failed) = (0, 0);
    for rep in 0..8 {
        let bag = if rep % 2 == 0 { &bag_a } else { &bag_b };
        let writer = spawn(&[
            "ingest",
            s(bag),
            "--pipeline",
            s(&corridor_recipe()),
            "--out",
            s(&store),
            "--force",
        ]);
        let ds = d.path().join(format!("ds{rep}"));
        let o = build(&store, &ds);
        let w = writer.wait_with_output().unwrap();
        assert_eq!(code(&w), 0, "{}", stderr(&w));
        if code(&o) == 0 {
            let t = tree(&ds);
            assert!(
                t == ref_a || t == ref_b,
                "rep {rep}: a dataset of a mixed store"
            );
            whole += 1;
        } else {
            let err = stderr(&o);
            assert!(
                err.contains("was replaced while it was being read"),
                "rep {rep}: {err}"
            );
            assert!(!ds.exists());
            failed += 1;
        }
    }
    eprintln!("{whole} builds read one store whole, {failed} stopped on the replace");
}

#[test]
fn concurrent_runs_into_different_outputs_equal_sequential_runs() {
    let d = tempdir();
    let bags: Vec<PathBuf> = ["test1.bag", "test2.bag", "example.bag", "example-lz4.bag"]
        .iter()
        .map(|b| fixtures().join("ros1").join(b))
        .collect();
    let seq: Vec<_> = bags
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let out = d.path().join(format!("seq{i}"));
            let (c, _, err) = run_text(&["ingest", s(b), "--out", s(&out)]);
            assert_eq!(c, 0, "{err}");
            store_content(&out)
        })
        .collect();
    let par = d.path().join("par");
    std::fs::create_dir(&par).unwrap();
    let children: Vec<(usize, Child)> = (0..8)
        .map(|k| {
            let i = k % bags.len();
            let out = par.join(format!("drive{k}"));
            (i, spawn(&["ingest", s(&bags[i]), "--out", s(&out)]))
        })
        .collect();
    for (k, (i, c)) in children.into_iter().enumerate() {
        let o = c.wait_with_output().unwrap();
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        assert!(
            store_content(&par.join(format!("drive{k}"))) == seq[i],
            "drive{k}"
        );
    }
    assert!(hidden(&par).is_empty(), "{:?}", hidden(&par));
}
