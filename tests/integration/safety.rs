//! Issue #16 (data safety): `--force` replaces only earlier outputs of the same command,
//! nothing is written when `--out` is a file, interrupted runs clean up after themselves (or,
//! after SIGKILL, leave only hidden partial directories that the next run sweeps), and the
//! same recording given twice is refused.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::util::*;

fn bag() -> PathBuf {
    fixtures().join("ros1/test1.bag")
}

fn hidden(dir: &Path) -> Vec<String> {
    names(dir)
        .into_iter()
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn regression_force_deleted_the_directory_holding_the_input() {
    let d = Dir::new();
    let x = d.mkdir("x");
    let input = x.join("some.bag");
    std::fs::copy(bag(), &input).unwrap();
    let err = ugv!["ingest", input, "--out", x, "--force"].code(1).stderr;
    assert!(err.contains("not replaced"), "{err}");
    assert_eq!(
        std::fs::read(&input).unwrap(),
        std::fs::read(bag()).unwrap(),
        "the input is untouched"
    );
    assert_eq!(names(&x), vec!["some.bag"]);
    assert!(hidden(d.path()).is_empty(), "{:?}", d.names());

    // Even when the directory is an earlier drive store: an input inside it is never deleted.
    let store = d.join("store");
    ugv!["ingest", bag(), "--out", store].ok();
    let inside = store.join("copy.bag");
    std::fs::copy(bag(), &inside).unwrap();
    let err = ugv!["ingest", inside, "--out", store, "--force"]
        .code(1)
        .stderr;
    assert!(err.contains("holds the input"), "{err}");
    assert!(inside.is_file());
}

#[test]
fn regression_force_deleted_a_directory_of_the_users_own_files() {
    let d = Dir::new();
    let mine = d.mkdir("mine");
    std::fs::write(mine.join("thesis.tex"), "years of work").unwrap();
    for cmd in [
        ugv!["ingest", bag(), "--out", mine, "--force"],
        ugv![
            "lidar",
            "fixtures/pcap/velodyne_vlp16.pcap",
            "--out",
            mine,
            "--force",
        ],
    ] {
        let err = cmd.current_dir(env!("CARGO_MANIFEST_DIR")).code(1).stderr;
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
    let store = d.join("store");
    ugv!["ingest", bag(), "--out", store].ok();
    let err = ugv![
        "lidar",
        &format!(
            "{}/fixtures/pcap/velodyne_vlp16.pcap",
            env!("CARGO_MANIFEST_DIR")
        ),
        "--out",
        store,
        "--force"
    ]
    .code(1)
    .stderr;
    assert!(err.contains("has no scans.json"), "{err}");
    assert!(store.join("drive.json").is_file());
    assert!(hidden(d.path()).is_empty(), "{:?}", d.names());
}

#[test]
fn force_still_replaces_an_earlier_output_of_the_same_command() {
    let d = Dir::new();
    let store = d.join("store");
    ugv!["ingest", bag(), "--out", store].ok();
    let first = tree(&store);
    let err = ugv!["ingest", bag(), "--out", store].code(1).stderr;
    assert!(err.contains("already exists (use --force"), "{err}");
    ugv!["ingest", bag(), "--out", store, "--force"].ok();
    assert_eq!(tree(&store), first, "same inputs, same bytes");
    assert_eq!(d.names(), vec!["store"], "no lock, temp or old copy left");
}

#[test]
fn regression_out_naming_a_file_with_force_renamed_the_users_file() {
    let d = Dir::new();
    let f = d.write("notes.txt", "mine");
    for force in [false, true] {
        let mut cmd = ugv!["ingest", bag(), "--out", f];
        if force {
            cmd = cmd.arg("--force");
        }
        let err = cmd.code(1).stderr;
        assert!(
            err.contains("is a file, not a directory") && err.contains("nothing was changed"),
            "{err}"
        );
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "mine");
        assert_eq!(d.names(), vec!["notes.txt"]);
    }
}

/// A simulation long enough to be interrupted mid-run.
fn long_simulation(out: &Path) -> Running {
    ugv![
        "simulate",
        "--world",
        "corridor",
        "--seconds",
        "600",
        "--seed",
        "5",
        "--out",
        out,
    ]
    .spawn()
}

/// Waits until the run's staging directory holds a file (it is working).
fn wait_for_staging(parent: &Path, run: &mut Running) -> PathBuf {
    let child = &mut run.child;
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

fn signal(run: &Running, sig: i32) {
    // SAFETY: kill with a pid this test spawned and has not reaped yet.
    let rc = unsafe { libc::kill(run.child.id() as i32, sig) };
    assert_eq!(rc, 0);
}

#[test]
fn regression_interrupted_runs_left_their_temp_directory_forever() {
    for (sig, code) in [(libc::SIGINT, 130), (libc::SIGTERM, 143)] {
        let d = Dir::new();
        let out = d.join("sim");
        let mut child = long_simulation(&out);
        let tmp = wait_for_staging(d.path(), &mut child);
        signal(&child, sig);
        let err = child.wait().expect_code(code).stderr;
        assert!(err.contains("removed the partial output"), "{err}");
        assert!(!tmp.exists());
        assert!(d.names().is_empty(), "{:?}", d.names());
    }
}

#[test]
fn regression_killed_runs_leave_nothing_complete_and_the_next_run_sweeps() {
    let d = Dir::new();
    let out = d.join("sim");
    let mut child = long_simulation(&out);
    let tmp = wait_for_staging(d.path(), &mut child);
    signal(&child, libc::SIGKILL);
    child.wait();
    assert!(!out.exists(), "nothing at --out");
    assert!(tmp.is_dir(), "the hidden partial directory is what remains");
    assert!(
        !tmp.join("simulate.json").exists(),
        "it does not look complete"
    );
    // A run of another command writing beside it sweeps it (its writer is gone).
    ugv!["ingest", bag(), "--out", d.join("drive")].ok();
    assert!(!tmp.exists(), "swept");
    assert_eq!(d.names(), vec!["drive"]);
}

#[test]
fn regression_duplicate_inputs_were_ingested_twice() {
    let d = Dir::new();
    let out = d.join("drive");
    let b = bag();
    let link = d.join("same.bag");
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
        let err = ugv!["ingest"]
            .args(&inputs)
            .arg("--out")
            .arg(&out)
            .code(1)
            .stderr;
        assert!(
            err.contains("duplicate input") && err.contains(what),
            "{inputs:?}: {err}"
        );
        assert!(!out.exists());
    }
    assert_eq!(d.names(), vec!["same.bag"], "nothing written");
}
