//! Issue #16, item 12: every shipped recipe with steering labels labels left turns negative
//! (the study's convention), checked against the ground-truth yaw rate of a simulated drive.

use std::path::{Path, PathBuf};

use polars::prelude::*;

use crate::util::*;

/// `pipelines/*.toml` whose `[dataset] labels` include steering.
fn steering_recipes() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let mut out: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .filter(|p| {
            let v: toml::Value = toml::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
            v.get("dataset")
                .and_then(|d| d.get("labels"))
                .and_then(|l| l.as_array())
                .is_some_and(|l| l.iter().any(|x| x.as_str() == Some("steering")))
        })
        .collect();
    out.sort();
    out
}

/// (time s, yaw rad) of a TUM trajectory.
fn yaw_track(tum: &Path) -> Vec<(f64, f64)> {
    std::fs::read_to_string(tum)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            let (qx, qy, qz, qw) = (v[4], v[5], v[6], v[7]);
            let yaw = (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz));
            (v[0], yaw)
        })
        .collect()
}

/// Yaw at `t` (nearest pose at or after it).
fn yaw_at(track: &[(f64, f64)], t: f64) -> Option<f64> {
    let i = track.partition_point(|p| p.0 < t);
    track.get(i).map(|p| p.1)
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

#[test]
fn every_shipped_recipe_labels_left_turns_negative() {
    let recipes = steering_recipes();
    assert!(!recipes.is_empty(), "the corridor recipe labels steering");
    let d = Dir::new();
    let sim = d.join("sim");
    ugv![
        "simulate",
        "--world",
        "corridor",
        "--seconds",
        "60",
        "--seed",
        "4242",
        "--camera-subsample",
        "4",
        "--truth-seconds",
        "0",
        "--out",
        sim
    ]
    .ok();
    let track = yaw_track(&sim.join("gt.tum"));
    for recipe in recipes {
        let name = recipe.file_stem().unwrap().to_string_lossy().into_owned();
        let store = d.join(format!("drive-{name}"));
        let ds = d.join(format!("ds-{name}"));
        ugv![
            "ingest",
            sim.join("drive.bag"),
            "--pipeline",
            recipe,
            "--out",
            store
        ]
        .ok();
        ugv![
            "build-dataset",
            "--pipeline",
            recipe,
            "--drives",
            store,
            "--out",
            ds,
            "--format",
            "parquet"
        ]
        .ok();
        let df = ParquetReader::new(std::fs::File::open(ds.join("index.parquet")).unwrap())
            .finish()
            .unwrap();
        let times = df
            .column("time_ns")
            .unwrap()
            .cast(&DataType::Int64)
            .unwrap();
        let steering = df
            .column("steering")
            .unwrap()
            .cast(&DataType::Float64)
            .unwrap();
        let times = times.i64().unwrap();
        let steering = steering.f64().unwrap();
        let (mut turning, mut agree, mut left_label_left_turn) = (0usize, 0usize, 0usize);
        for i in 0..df.height() {
            let (Some(t), Some(st)) = (times.get(i), steering.get(i)) else {
                continue;
            };
            let t = t as f64 * 1e-9;
            // The command leads the motion (driver lag, vehicle response): look 0.5 s ahead.
            let (Some(a), Some(b)) = (yaw_at(&track, t), yaw_at(&track, t + 0.5)) else {
                continue;
            };
            let rate = wrap(b - a) / 0.5;
            if rate.abs() < 0.15 {
                continue; // not clearly turning
            }
            turning += 1;
            // REP-103: positive yaw rate = counter-clockwise = left; labels: negative = left.
            if st != 0.0 && st.signum() == -rate.signum() {
                agree += 1;
            }
            if st < 0.0 && rate > 0.0 {
                left_label_left_turn += 1;
            }
        }
        assert!(turning > 50, "{name}: only {turning} turning samples");
        let share = agree as f64 / turning as f64;
        eprintln!("{name}: sign agrees on {agree} of {turning} turning samples");
        assert!(
            share >= 0.95,
            "{name}: the label's sign opposes the yaw rate on {agree} of {turning} turning samples ({:.1} %); negative must be left",
            100.0 * share
        );
        assert!(
            left_label_left_turn > 0,
            "{name}: no left turns labelled left"
        );
    }
}
