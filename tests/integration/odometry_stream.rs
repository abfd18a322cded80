//! `evaluate-odometry --stream`: the two-pass form gives the in-memory form's report bit for
//! bit (every sync method, alignment and pair rule, real and synthetic trajectories), the same
//! errors, and holds a fraction of the memory.

use std::path::{Path, PathBuf};

use crate::util::{shared, ugv, Dir};

/// A wandering planar drive at `hz` from `t0` for `n` poses, with a drift `k` and gaps where
/// `gap(i)` holds; yaw in the quaternion, a little height.
fn drive(n: usize, hz: f64, t0: f64, k: f64, gap: impl Fn(usize) -> bool) -> String {
    let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..n {
        let f = i as f64;
        yaw += 0.01 * (f / 37.0).sin() + k * 1e-3;
        x += 0.05 * yaw.cos() * (1.0 + k);
        y += 0.05 * yaw.sin();
        if gap(i) {
            continue;
        }
        let z = 0.02 * (f / 50.0).sin();
        let (qz, qw) = ((yaw / 2.0).sin(), (yaw / 2.0).cos());
        s += &format!(
            "{:.6} {x:.9} {y:.9} {z:.9} 0.001 -0.002 {qz:.9} {qw:.9}\n",
            t0 + f / hz
        );
    }
    s
}

/// The report of one run without its wall times.
fn report(est: &Path, reference: &Path, stream: &str, extra: &[&str]) -> serde_json::Value {
    let mut v = ugv![
        "evaluate-odometry",
        "--est",
        est,
        "--ref",
        reference,
        "--json",
        "--stream",
        stream
    ]
    .args(extra)
    .ok()
    .json();
    v.as_object_mut().unwrap().remove("timing_s");
    v
}

const FLAG_SETS: &[&[&str]] = &[
    &["--delta", "1", "--delta-unit", "frames", "--align", "se3"],
    &["--delta", "5", "--delta-unit", "frames", "--pairs", "all"],
    &["--delta", "2", "--delta-unit", "m", "--align", "sim3"],
    &["--delta", "2", "--delta-unit", "m", "--pairs", "all"],
    &["--delta", "1.5", "--pairs-from-reference", "--align", "se3"],
    &[
        "--delta",
        "1",
        "--pairs",
        "consecutive",
        "--sync",
        "interpolate",
    ],
    &["--delta", "3", "--sync", "interpolate", "--align", "sim3"],
    &[
        "--delta",
        "1",
        "--delta-unit",
        "frames",
        "--t-offset",
        "0.004",
        "--t-max-diff",
        "0.02",
    ],
];

fn assert_same_reports(est: &Path, reference: &Path, what: &str) {
    for flags in FLAG_SETS {
        let held = report(est, reference, "never", flags);
        let streamed = report(est, reference, "always", flags);
        assert_eq!(streamed, held, "{what} {flags:?}");
        assert!(held["matched"].as_u64().unwrap() > 10, "{what} {flags:?}");
    }
}

#[test]
fn two_passes_give_the_in_memory_report_bit_for_bit() {
    let d = Dir::new();
    // One clock, every pose matched in order (the borrowed case).
    let gt = d.write("gt.tum", drive(3000, 100.0, 1.7e9, 0.0, |_| false));
    let est = d.write("est.tum", drive(3000, 100.0, 1.7e9, 0.02, |_| false));
    assert_same_reports(&est, &gt, "same clock");
    // A sparser estimate with gaps: the estimate is walked, the reference selected or
    // interpolated.
    let sparse = d.write(
        "sparse.tum",
        drive(1000, 30.0, 1.7e9 + 0.003, 0.02, |i| i % 97 < 9),
    );
    assert_same_reports(&sparse, &gt, "sparse estimate");
    // A denser estimate: the reference is walked.
    let dense = d.write(
        "dense.tum",
        drive(6000, 200.0, 1.7e9 - 0.001, 0.03, |i| i % 501 < 40),
    );
    assert_same_reports(&dense, &gt, "dense estimate");
}

#[test]
fn two_passes_agree_on_real_trajectories() {
    let Some(shared) = shared() else {
        eprintln!("skipped: ../shared is absent (real TUM trajectories)");
        return;
    };
    let t = shared.join("trajectories");
    let pairs: [(&str, &str, &[&str]); 2] = [
        (
            "freiburg1_xyz-rgbdslam.txt",
            "freiburg1_xyz-groundtruth.txt",
            &[],
        ),
        (
            "fr2_desk_ORB.txt",
            "fr2_desk_groundtruth.txt",
            &["--allow-duplicate-stamps"],
        ),
    ];
    for (est, gt, extra) in pairs {
        let (e, g) = (t.join(est), t.join(gt));
        for flags in FLAG_SETS {
            let flags: Vec<&str> = flags.iter().chain(extra.iter()).copied().collect();
            let held = report(&e, &g, "never", &flags);
            assert_eq!(report(&e, &g, "always", &flags), held, "{est} {flags:?}");
        }
    }
}

#[test]
fn two_passes_report_the_same_errors() {
    let d = Dir::new();
    let gt = d.write("gt.tum", drive(500, 100.0, 0.0, 0.0, |_| false));
    let good = drive(500, 100.0, 0.0, 0.01, |_| false);
    let mut lines: Vec<&str> = good.lines().collect();
    let bad_field = {
        let mut l = lines.clone();
        l[300] = "3.0 1 2 x 0 0 0 1";
        d.write("bad_field.tum", l.join("\n"))
    };
    let unordered = {
        lines.swap(200, 201);
        d.write("unordered.tum", lines.join("\n"))
    };
    let empty = d.write("empty.tum", "# nothing\n\n");
    let far = d.write("far.tum", drive(500, 100.0, 1000.0, 0.0, |_| false));
    let one = d.write("one.tum", "0.5 0 0 0 0 0 0 1\n");
    for est in [bad_field, unordered, empty, far, one] {
        let run = |stream: &str| {
            ugv![
                "evaluate-odometry",
                "--est",
                &est,
                "--ref",
                &gt,
                "--stream",
                stream
            ]
            .code(1)
            .stderr
        };
        let (held, streamed) = (run("never"), run("always"));
        assert_eq!(streamed, held, "{}", est.display());
    }
}

#[test]
fn two_passes_are_refused_where_every_pose_must_be_held() {
    let d = Dir::new();
    let gt = d.write("gt.tum", drive(300, 100.0, 0.0, 0.0, |_| false));
    let e = ugv![
        "evaluate-odometry",
        "--est",
        &gt,
        "--ref",
        &gt,
        "--kitti-drift",
        "--stream",
        "always"
    ]
    .code(1)
    .stderr;
    assert!(
        e.contains("KITTI files and --kitti-drift need every pose held"),
        "{e}"
    );
    // `auto` holds them.
    let out = ugv![
        "evaluate-odometry",
        "--est",
        &gt,
        "--ref",
        &gt,
        "--kitti-drift",
        "--delta",
        "1",
        "--delta-unit",
        "frames",
        "--json"
    ]
    .ok()
    .json();
    assert_eq!(out["matched"], 300);
}

/// Peak RSS of one standalone run.
fn peak_kib(est: &PathBuf, gt: &PathBuf, stream: &str) -> u64 {
    let (code, kib) = ugv![
        "evaluate-odometry",
        "--est",
        est,
        "--ref",
        gt,
        "--delta",
        "1",
        "--delta-unit",
        "frames",
        "--align",
        "se3",
        "--stream",
        stream
    ]
    .spawn()
    .wait_sampled_hwm_kib();
    assert_eq!(code, 0);
    kib
}

#[test]
#[cfg(target_os = "linux")]
fn regression_ten_million_poses_needed_six_gigabytes() {
    // 10 M poses took 5.66 GiB in memory (mapped text, parsed rows and 3×3 matrices of both
    // files, ~580 B a pose); two passes hold stamps, positions and the errors (~100 B a pose)
    // besides a few batches of rows (fixed size, full from ~200 k poses on). Compared as the
    // growth from 200 k to 1 M poses, so that neither the base RSS nor the batches count.
    let d = Dir::new();
    let mut peaks = Vec::new();
    for n in [200_000, 1_000_000] {
        let gt = d.write(format!("gt{n}.tum"), drive(n, 100.0, 1.7e9, 0.0, |_| false));
        let est = d.write(
            format!("est{n}.tum"),
            drive(n, 100.0, 1.7e9, 0.02, |_| false),
        );
        peaks.push((peak_kib(&est, &gt, "never"), peak_kib(&est, &gt, "always")));
    }
    eprintln!("peak RSS KiB (held, two passes) at 200 k and 1 M poses: {peaks:?}");
    let held = peaks[1].0.saturating_sub(peaks[0].0);
    let streamed = peaks[1].1.saturating_sub(peaks[0].1);
    assert!(
        held > 200_000 && streamed * 10 < held * 4,
        "from 200 k to 1 M poses two passes grew by {streamed} KiB, holding both files by \
         {held} KiB ({peaks:?})"
    );
}
