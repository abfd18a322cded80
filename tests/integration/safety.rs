//! Issue #16 (data safety): `--force` replaces only earlier outputs of the same command,
//! nothing is written when `--out` is a file, interrupted runs clean up after themselves (or,
//! after SIGKILL, leave only hidden partial directories that the next run sweeps), and the
//! same recording given twice is refused.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::util::*;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn bag() -> PathBuf {
    fixtures().join("ros1/test1.bag")
}

/// Names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn hidden(dir: &Path) -> Vec<String> {
    names(dir)
        .into_iter()
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn regression_force_deleted_the_directory_holding_the_input() {
    let d = tempdir();
    let x = d.path().join("x");
    std::fs::create_dir(&x).unwrap();
    let input = x.join("some.bag");
    std::fs::copy(bag(), &input).unwrap();
    let (code, _, err) = run_text(&["ingest", s(&input), "--out", s(&x), "--force"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("not replaced"), "{err}");
    assert_eq!(
        std::fs::read(&input).unwrap(),
        std::fs::read(bag()).unwrap(),
        "the input is untouched"
    );
    assert_eq!(names(&x), vec!["some.bag"]);
    assert!(hidden(d.path()).is_empty(), "{:?}", names(d.path()));

    // Even when the directory is an earlier drive store: an input inside it is never deleted.
    let store = d.path().join("store");
    let (code, _, err) = run_text(&["ingest", s(&bag()), "--out", s(&store)]);
    assert_eq!(code, 0, "{err}");
    let inside = store.join("copy.bag");
    std::fs::copy(bag(), &inside).unwrap();
    let (code, _, err) = run_text(&["ingest", s(&inside), "--out", s(&store), "--force"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("holds the input"), "{err}");
    assert!(inside.is_file());
}

#[test]
fn regression_force_deleted_a_directory_of_the_users_own_files() {
    let d = tempdir();
    let mine = d.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("thesis.tex"), "years of work").unwrap();
    for args in [
        vec!["ingest", s(&bag()), "--out", s(&mine), "--force"],
        vec![
            "lidar",
            "fixtures/pcap/velodyne_vlp16.pcap",
            "--out",
            s(&mine),
            "--force",
        ],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_ugvdata"))
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("--force replaces only an earlier `ugvdata")
                && err.contains("nothing was changed"),
            "{err}"
        );
        assert_eq!(
            std::fs::read_to_string(mine.join("thesis.tex")).unwrap(),
            "years of work"
        );
    }
    // A different command's output is not "an earlier output" either.
    let store = d.path().join("store");
    let (code, _, err) = run_text(&["ingest", s(&bag()), "--out", s(&store)]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run_text(&[
        "lidar",
        &format!(
            "{}/fixtures/pcap/velodyne_vlp16.pcap",
            env!("CARGO_MANIFEST_DIR")
        ),
        "--out",
        s(&store),
        "--force",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("has no scans.json"), "{err}");
    assert!(store.join("drive.json").is_file());
    assert!(hidden(d.path()).is_empty(), "{:?}", names(d.path()));
}

#[test]
fn force_still_replaces_an_earlier_output_of_the_same_command() {
    let d = tempdir();
    let store = d.path().join("store");
    let (code, _, err) = run_text(&["ingest", s(&bag()), "--out", s(&store)]);
    assert_eq!(code, 0, "{err}");
    let first = tree(&store);
    let (code, _, err) = run_text(&["ingest", s(&bag()), "--out", s(&store)]);
    assert_eq!(code, 1);
    assert!(err.contains("already exists (use --force"), "{err}");
    let (code, _, err) = run_text(&["ingest", s(&bag()), "--out", s(&store), "--force"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(tree(&store), first, "same inputs, same bytes");
    assert_eq!(
        names(d.path()),
        vec!["store"],
        "no lock, temp or old copy left"
    );
}

#[test]
fn regression_out_naming_a_file_with_force_renamed_the_users_file() {
    let d = tempdir();
    let f = d.path().join("notes.txt");
    std::fs::write(&f, "mine").unwrap();
    let b = bag();
    for force in [false, true] {
        let mut args = vec!["ingest", s(&b), "--out", s(&f)];
        if force {
            args.push("--force");
        }
        let (code, _, err) = run_text(&args);
        assert_eq!(code, 1, "{err}");
        assert!(
            err.contains("is a file, not a directory") && err.contains("nothing was changed"),
            "{err}"
        );
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "mine");
        assert_eq!(names(d.path()), vec!["notes.txt"]);
    }
}

/// A simulation long enough to be interrupted mid-run.
fn long_simulation(out: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_ugvdata"))
        .args([
            "simulate",
            "--world",
            "corridor",
            "--seconds",
            "600",
            "--seed",
            "5",
            "--out",
            s(out),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits until the run's staging directory holds a file (it is working).
fn wait_for_staging(parent: &Path, child: &mut Child) -> PathBuf {
    let tmp = parent.join(format!(".sim.tmp-{}", child.id()));
    let t = Instant::now();
    while !(tmp.is_dir() && std::fs::read_dir(&tmp).unwrap().count() > 1) {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the simulation ended early"
        );
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no staging directory"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    tmp
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill with a pid this test spawned and has not reaped yet.
    let rc = unsafe { libc::kill(child.id() as i32, sig) };
    assert_eq!(rc, 0);
}

#[test]
fn regression_interrupted_runs_left_their_temp_directory_forever() {
    for (sig, code) in [(libc::SIGINT, 130), (libc::SIGTERM, 143)] {
        let d = tempdir();
        let out = d.path().join("sim");
        let mut child = long_simulation(&out);
        let tmp = wait_for_staging(d.path(), &mut child);
        signal(&child, sig);
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{err}");
        assert!(err.contains("removed the partial output"), "{err}");
        assert!(!tmp.exists());
        assert!(names(d.path()).is_empty(), "{:?}", names(d.path()));
    }
}

#[test]
fn regression_killed_runs_leave_nothing_complete_and_the_next_run_sweeps() {
    let d = tempdir();
    let out = d.path().join("sim");
    let mut child = long_simulation(&out);
    let tmp = wait_for_staging(d.path(), &mut child);
    signal(&child, libc::SIGKILL);
    child.wait().unwrap();
    assert!(!out.exists(), "nothing at --out");
    assert!(tmp.is_dir(), "the hidden partial directory is what remains");
    assert!(
        !tmp.join("simulate.json").exists(),
        "it does not look complete"
    );
    // A run of another command writing beside it sweeps it (its writer is gone).
    let (code, _, err) = run_text(&["ingest", s(&bag()), "--out", s(&d.path().join("drive"))]);
    assert_eq!(code, 0, "{err}");
    assert!(!tmp.exists(), "swept");
    assert_eq!(names(d.path()), vec!["drive"]);
}

#[test]
fn regression_duplicate_inputs_were_ingested_twice() {
    let d = tempdir();
    let out = d.path().join("drive");
    let b = bag();
    let link = d.path().join("same.bag");
    std::os::unix::fs::symlink(&b, &link).unwrap();
    let talker = fixtures().join("rosbag2/rosbag2/sqlite3/talker");
    let cases: Vec<(Vec<PathBuf>, &str)> = vec![
        (vec![b.clone(), b.clone()], "is given twice"),
        (vec![b.clone(), link.clone()], "are the same file"),
        (
            vec![talker.clone(), talker.join("talker.db3")],
            "is part of the bag",
        ),
        (
            vec![talker.join("talker.db3"), talker.clone()],
            "is part of the bag",
        ),
    ];
    for (inputs, what) in cases {
        let mut args = vec!["ingest".to_string()];
        args.extend(inputs.iter().map(|p| p.display().to_string()));
        args.extend(["--out".into(), out.display().to_string()]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, _, err) = run_text(&args);
        assert_eq!(code, 1, "{inputs:?}: {err}");
        assert!(
            err.contains("duplicate input") && err.contains(what),
            "{inputs:?}: {err}"
        );
        assert!(!out.exists());
    }
    assert_eq!(names(d.path()), vec!["same.bag"], "nothing written");
}
