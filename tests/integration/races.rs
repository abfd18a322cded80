//! Issue #22: runs that race for one output. Real processes, real file system: exactly one of
//! two racing writers wins and the loser says so; `--force` never deletes another run's output
//! half-way; a reader of a store being replaced reads the old or the new store whole, or fails
//! clearly; many concurrent runs into different outputs give what sequential runs give.

use std::path::{Path, PathBuf};

use crate::util::*;

/// Everything under `dir` except `drive.json` (which names its own path), plus the manifest's
/// inputs hash.
/// A drive store's files (bytes) and its manifest.
type StoreContent = (Vec<(String, Vec<u8>)>, serde_json::Value);

fn store_content(dir: &Path) -> StoreContent {
    let m = read_json(dir.join("drive.json"));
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

/// Two fixture bags and the content of each one's drive store, ingested alone (the reference
/// a raced store must equal).
fn two_bags_and_their_stores(d: &Dir) -> ([PathBuf; 2], Vec<StoreContent>) {
    let bags = [
        fixtures().join("ros1/test1.bag"),
        fixtures().join("ros1/example.bag"),
    ];
    let refs = bags
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let out = d.join(format!("ref{i}"));
            ugv!["ingest", b, "--out", out].ok();
            store_content(&out)
        })
        .collect();
    (bags, refs)
}

#[test]
fn two_racing_ingests_exactly_one_wins_and_its_drive_survives_whole() {
    let d = Dir::new();
    let (bags, refs) = two_bags_and_their_stores(&d);
    let arena = d.mkdir("arena");
    let mut wins = [0usize; 2];
    for rep in 0..20 {
        let out = arena.join(format!("drive{rep}"));
        // Alternate who starts first.
        let order = if rep % 2 == 0 { [0, 1] } else { [1, 0] };
        let children: Vec<(usize, Running)> = order
            .iter()
            .map(|&i| (i, ugv!["ingest", bags[i], "--out", out].spawn()))
            .collect();
        let outs: Vec<(usize, Out)> = children.into_iter().map(|(i, c)| (i, c.wait())).collect();
        let winners: Vec<usize> = outs
            .iter()
            .filter(|(_, o)| o.code == 0)
            .map(|p| p.0)
            .collect();
        assert_eq!(
            winners.len(),
            1,
            "rep {rep}: {:?}",
            outs.iter().map(|(_, o)| &o.stderr).collect::<Vec<_>>()
        );
        for (_, o) in outs.iter().filter(|(_, o)| o.code != 0) {
            assert_eq!(o.code, 1, "rep {rep}: {}", o.stderr);
            assert!(lost(&o.stderr), "rep {rep}: {}", o.stderr);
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
    let d = Dir::new();
    let (bags, refs) = two_bags_and_their_stores(&d);
    let arena = d.mkdir("arena");
    let out = arena.join("drive");
    ugv!["ingest", bags[0], "--out", out].ok();
    for rep in 0..10 {
        let children: Vec<(usize, Running)> = [0usize, 1]
            .iter()
            .map(|&i| (i, ugv!["ingest", bags[i], "--out", out, "--force"].spawn()))
            .collect();
        let mut last_ok = None;
        for (i, c) in children {
            let o = c.wait();
            match o.code {
                0 => last_ok = Some(i),
                1 => assert!(
                    o.stderr.contains("another run is writing it"),
                    "{}",
                    o.stderr
                ),
                c => panic!("rep {rep}: exit {c}: {}", o.stderr),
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
    ugv![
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
        sim
    ]
    .ok();
    let bag = sim.join("drive.bag");
    ugv![
        "ingest",
        bag,
        "--pipeline",
        corridor_recipe(),
        "--out",
        out,
        "--force"
    ]
    .ok();
    bag
}

/// `build-dataset` of `store` into `out` (parquet, `--force`), run to the end.
fn build(store: &Path, out: &Path) -> Out {
    ugv![
        "build-dataset",
        "--pipeline",
        corridor_recipe(),
        "--drives",
        store,
        "--out",
        out,
        "--format",
        "parquet",
        "--force",
    ]
    .run()
}

#[test]
fn a_reader_during_a_replace_reads_one_store_whole_or_fails_clearly() {
    let d = Dir::new();
    let store = d.join("drive");
    // Reference datasets of each version of the store, built from the same path.
    let bag_a = corridor(d.path(), "11", &store);
    build(&store, &d.join("ref-a")).expect_code(0);
    let bag_b = corridor(d.path(), "12", &store);
    build(&store, &d.join("ref-b")).expect_code(0);
    let (ref_a, ref_b) = (tree(&d.join("ref-a")), tree(&d.join("ref-b")));
    assert!(ref_a != ref_b);
    let (mut whole, mut failed) = (0, 0);
    for rep in 0..8 {
        let bag = if rep % 2 == 0 { &bag_a } else { &bag_b };
        let writer = ugv![
            "ingest",
            bag,
            "--pipeline",
            corridor_recipe(),
            "--out",
            store,
            "--force"
        ]
        .spawn();
        let ds = d.join(format!("ds{rep}"));
        let o = build(&store, &ds);
        let w = writer.wait();
        assert_eq!(w.code, 0, "{}", w.stderr);
        if o.code == 0 {
            let t = tree(&ds);
            assert!(
                t == ref_a || t == ref_b,
                "rep {rep}: a dataset of a mixed store"
            );
            whole += 1;
        } else {
            let err = o.stderr;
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
    let d = Dir::new();
    let bags: Vec<PathBuf> = ["test1.bag", "test2.bag", "example.bag", "example-lz4.bag"]
        .iter()
        .map(|b| fixtures().join("ros1").join(b))
        .collect();
    let seq: Vec<_> = bags
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let out = d.join(format!("seq{i}"));
            ugv!["ingest", b, "--out", out].ok();
            store_content(&out)
        })
        .collect();
    let par = d.mkdir("par");
    let children: Vec<(usize, Running)> = (0..8)
        .map(|k| {
            let i = k % bags.len();
            let out = par.join(format!("drive{k}"));
            (i, ugv!["ingest", bags[i], "--out", out].spawn())
        })
        .collect();
    for (k, (i, c)) in children.into_iter().enumerate() {
        let o = c.wait();
        assert_eq!(o.code, 0, "{}", o.stderr);
        assert!(
            store_content(&par.join(format!("drive{k}"))) == seq[i],
            "drive{k}"
        );
    }
    assert!(hidden(&par).is_empty(), "{:?}", hidden(&par));
}
