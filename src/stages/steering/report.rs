//! evaluate-steering's report: `report.json` (scores per model, condition and drive),
//! `report.md` (the study's comparison table), `predictions.parquet` (every sample's
//! prediction per model and condition) and `plots/` (predicted against human steering over
//! time, per drive and condition: the study's Fig. 5/6).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde_json::{json, Value};

use super::metrics::{score, Scores};
use super::{ModelRun, Outcome, Request, SampleRows, SteeringError, CONDITIONS, SCHEMA};
use crate::dataset_manifest::DatasetManifest;
use crate::output::figure::{colors, Kind, Plot, Series};
use crate::output::Staging;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SteeringError + '_ {
    move |source| SteeringError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), SteeringError> {
    let p = dir.join(name);
    if let Some(parent) = p.parent() {
        std::fs::create_dir_all(parent).map_err(io(parent))?;
    }
    std::fs::write(&p, bytes).map_err(io(&p))
}

/// Scores of one model under condition `c`, over the samples `idx`.
fn scores_of(run: &ModelRun, c: usize, rows: &SampleRows, idx: &[usize], threshold: f64) -> Scores {
    let p: Vec<f64> = idx.iter().map(|&i| run.pred[c][i]).collect();
    let t: Vec<f64> = idx.iter().map(|&i| rows.human[i]).collect();
    score(&p, &t, threshold)
}

/// Oscillation: the mean absolute change between consecutive predictions of a drive
/// (steering units per sample), over all drives; the study's "oscillates less".
fn jitter(values: impl Fn(usize) -> f64, by_drive: &[Vec<usize>]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for idx in by_drive {
        for w in idx.windows(2) {
            sum += (values(w[1]) - values(w[0])).abs();
            n += 1;
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Writes the report into `staging` and publishes it.
pub fn write(
    staging: Staging,
    req: &Request,
    manifest: &DatasetManifest,
    rows: &SampleRows,
    runs: &[ModelRun],
    threshold: f64,
) -> Result<Outcome, SteeringError> {
    let dir = staging.dir().to_path_buf();
    let all: Vec<usize> = (0..rows.keys.len()).collect();
    let by_drive: Vec<Vec<usize>> = (0..rows.drives.len())
        .map(|d| {
            all.iter()
                .copied()
                .filter(|&i| rows.drive[i] as usize == d)
                .collect()
        })
        .collect();
    let mut models_json = Vec::new();
    let mut outcome_models = BTreeMap::new();
    let mut mean_rmse = BTreeMap::new();
    for run in runs {
        let mut overall = BTreeMap::new();
        for (c, (name, _, _)) in CONDITIONS.iter().enumerate() {
            overall.insert(name.to_string(), scores_of(run, c, rows, &all, threshold));
        }
        let mut per_drive = BTreeMap::new();
        for (d, idx) in by_drive.iter().enumerate() {
            let mut m = BTreeMap::new();
            for (c, (name, _, _)) in CONDITIONS.iter().enumerate() {
                m.insert(name.to_string(), scores_of(run, c, rows, idx, threshold));
            }
            per_drive.insert(rows.drives[d].clone(), m);
        }
        let mean_pred = run
            .mean_steering
            .map(|m| score(&vec![m; rows.human.len()], &rows.human, threshold));
        if let Some(mp) = mean_pred {
            mean_rmse.insert(run.name.clone(), mp.rmse);
        }
        let both = overall["both"].rmse;
        let mut jit = BTreeMap::new();
        for (c, (name, _, _)) in CONDITIONS.iter().enumerate() {
            jit.insert(name.to_string(), jitter(|i| run.pred[c][i], &by_drive));
        }
        let (sha, bytes) = crate::hash::sha256_file(&run.path)
            .map(|(b, s)| (s, b))
            .map_err(io(&run.path))?;
        models_json.push(json!({
            "name": run.name,
            "file": run.path.display().to_string(),
            "sha256": sha,
            "bytes": bytes,
            "network": run.network,
            "mean_steering": run.mean_steering,
            "inference": run.inference,
            "overall": overall,
            "mean_predictor": mean_pred,
            "jitter": jit,
            "rmse_ratio_to_both": {
                "camera_failed": overall["camera_failed"].rmse / both,
                "lidar_failed": overall["lidar_failed"].rmse / both,
            },
            "per_drive": per_drive,
        }));
        outcome_models.insert(run.name.clone(), overall);
    }
    let conditions: Vec<Value> = CONDITIONS
        .iter()
        .map(|(n, cam, lidar)| json!({"name": n, "camera_zeroed": cam, "lidar_zeroed": lidar}))
        .collect();
    let report = json!({
        "schema": SCHEMA,
        "tool": {"name": "ugvdata", "version": env!("CARGO_PKG_VERSION")},
        "dataset": {
            "path": req.origin.clone().unwrap_or_else(|| req.dataset.display().to_string()),
            "inputs_hash": manifest.inputs_hash,
            "pipeline": manifest.pipeline.name,
        },
        "splits": if req.splits.is_empty() { manifest.splits.keys().cloned().collect() } else { req.splits.clone() },
        "samples": rows.keys.len(),
        "drives": rows.drives,
        "straight_threshold": threshold,
        "human_jitter": jitter(|i| rows.human[i], &by_drive),
        "conditions": conditions,
        "models": models_json,
        "files": ["report.json", "report.md", "predictions.parquet", "plots/"],
    });
    write_predictions(&dir.join("predictions.parquet"), rows, runs)?;
    for (d, idx) in by_drive.iter().enumerate() {
        for (c, (cname, _, _)) in CONDITIONS.iter().enumerate() {
            let plot = over_time(&rows.drives[d], cname, idx, rows, runs, c);
            let stem = format!("plots/{}-{cname}", crate::shared::key_safe(&rows.drives[d]));
            write_file(&dir, &format!("{stem}.png"), &plot.png())?;
            write_file(&dir, &format!("{stem}.svg"), plot.svg().as_bytes())?;
        }
    }
    let md = markdown(&report, runs);
    let mut js = serde_json::to_vec_pretty(&report).expect("json");
    js.push(b'\n');
    write_file(&dir, "report.md", md.as_bytes())?;
    write_file(&dir, "report.json", &js)?;
    staging.publish()?;
    Ok(Outcome {
        out: req.out.display().to_string(),
        samples: rows.keys.len(),
        models: outcome_models,
        mean_predictor_rmse: mean_rmse,
        inference: runs
            .iter()
            .map(|r| (r.name.clone(), r.inference.clone()))
            .collect(),
    })
}

/// The study's table: one row per model, RMSE / MAE / class accuracy per condition.
fn markdown(report: &Value, runs: &[ModelRun]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Steering evaluation\n");
    let _ = writeln!(
        s,
        "Dataset `{}` ({} samples, splits {}), straight within ±{} of 0. Steering in [-100, 100], negative = left.\n",
        report["dataset"]["path"].as_str().unwrap_or(""),
        report["samples"],
        report["splits"].as_array().map(|a| a.iter().filter_map(|v| v.as_str()).collect::<Vec<_>>().join(", ")).unwrap_or_default(),
        report["straight_threshold"]
    );
    let _ = writeln!(s, "| model | network | both: RMSE | MAE | acc | camera failed: RMSE | MAE | acc | LiDAR failed: RMSE | MAE | acc |");
    let _ = writeln!(
        s,
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for (m, run) in report["models"].as_array().into_iter().flatten().zip(runs) {
        let mut row = format!("| {} | {} |", run.name, run.network);
        for (c, _, _) in CONDITIONS {
            let o = &m["overall"][c];
            let _ = write!(
                row,
                " {:.2} | {:.2} | {:.1} % |",
                o["rmse"].as_f64().unwrap_or(f64::NAN),
                o["mae"].as_f64().unwrap_or(f64::NAN),
                100.0 * o["class_accuracy"].as_f64().unwrap_or(f64::NAN)
            );
        }
        let _ = writeln!(s, "{row}");
    }
    let _ = writeln!(s);
    for (m, run) in report["models"].as_array().into_iter().flatten().zip(runs) {
        if let Some(mp) = m["mean_predictor"]["rmse"].as_f64() {
            let _ = writeln!(
                s,
                "- `{}`: always predicting its training mean ({:.2}) gives RMSE {mp:.2}; RMSE with the camera failed is {:.2}× and with the LiDAR failed {:.2}× that with both.",
                run.name,
                run.mean_steering.unwrap_or(f64::NAN),
                m["rmse_ratio_to_both"]["camera_failed"].as_f64().unwrap_or(f64::NAN),
                m["rmse_ratio_to_both"]["lidar_failed"].as_f64().unwrap_or(f64::NAN),
            );
        }
    }
    let _ = writeln!(
        s,
        "\nOscillation (mean |change| between consecutive predictions, steering units; the human's: {:.2}):\n",
        report["human_jitter"].as_f64().unwrap_or(f64::NAN)
    );
    let _ = writeln!(s, "| model | both | camera failed | LiDAR failed |");
    let _ = writeln!(s, "| --- | ---: | ---: | ---: |");
    for (m, run) in report["models"].as_array().into_iter().flatten().zip(runs) {
        let j = |c: &str| m["jitter"][c].as_f64().unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {} | {:.2} | {:.2} | {:.2} |",
            run.name,
            j("both"),
            j("camera_failed"),
            j("lidar_failed")
        );
    }
    let _ = writeln!(s, "\nHow the conditions ran:\n");
    for run in runs {
        let i = &run.inference;
        let how = if i.trunks_shared {
            format!(
                "each sensor's trunk ({}) once per sample, the fusion head per condition (checked against the whole graph at load: max |Δ| {})",
                i.trunks.join(", "),
                match i.check_max_abs_diff {
                    Some(0.0) => "0".to_string(),
                    Some(d) => format!("{d:.1e}"),
                    None => "not measured".to_string(),
                }
            )
        } else {
            format!(
                "the whole graph per condition: {}",
                i.reason.as_deref().unwrap_or("")
            )
        };
        let _ = writeln!(s, "- `{}`: {how}.", run.name);
    }
    let _ = writeln!(s, "\nPer drive: `report.json` (`models[].per_drive`). Every prediction: `predictions.parquet`. Figures: `plots/<drive>-<condition>.png`.");
    s
}

/// Human and predicted steering over the drive's time, one line per model.
fn over_time(
    drive: &str,
    cond: &str,
    idx: &[usize],
    rows: &SampleRows,
    runs: &[ModelRun],
    c: usize,
) -> Plot {
    let t0 = idx.first().map_or(0, |&i| rows.time_ns[i]);
    let t = |i: usize| (rows.time_ns[i] - t0) as f64 * 1e-9;
    let tmax = idx.last().map_or(1.0, |&i| t(i)).max(1.0);
    let mut series = vec![Series {
        name: "human".into(),
        color: plotters::style::BLACK,
        width: 3,
        pts: idx.iter().map(|&i| (t(i), rows.human[i])).collect(),
    }];
    for (run, color) in runs.iter().zip(colors(runs.len())) {
        series.push(Series {
            name: run.name.clone(),
            color,
            width: 2,
            pts: idx
                .iter()
                .map(|&i| (t(i), run.pred[c][i].clamp(-110.0, 110.0)))
                .collect(),
        });
    }
    let what = match cond {
        "both" => "both sensors",
        "camera_failed" => "camera failed",
        _ => "LiDAR failed",
    };
    Plot {
        w: 1100,
        h: 480,
        title: format!("{drive}: steering, {what}"),
        kind: Kind::Lines {
            x: (0.0, tmax),
            y: (-105.0, 105.0),
            equal: false,
            xdesc: "time since the first sample [s]".into(),
            ydesc: "steering (negative = left)".into(),
            series,
        },
    }
}

/// `predictions.parquet`: key, drive, time_ns, steering (human), then one float column per
/// model and condition, `<model>/<condition>`.
fn write_predictions(
    path: &Path,
    rows: &SampleRows,
    runs: &[ModelRun],
) -> Result<(), SteeringError> {
    use polars::prelude::*;
    let pe = |e: PolarsError| SteeringError::Parquet {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let mut cols = vec![
        Column::new("key".into(), rows.keys.clone()),
        Column::new(
            "drive".into(),
            rows.drive
                .iter()
                .map(|&d| rows.drives[d as usize].clone())
                .collect::<Vec<_>>(),
        ),
        Column::new("time_ns".into(), rows.time_ns.clone()),
        Column::new("steering".into(), rows.human.clone()),
    ];
    for run in runs {
        for (c, (cname, _, _)) in CONDITIONS.iter().enumerate() {
            cols.push(Column::new(
                format!("{}/{cname}", run.name).into(),
                run.pred[c].iter().map(|&v| v as f32).collect::<Vec<f32>>(),
            ));
        }
    }
    let mut df = DataFrame::new(rows.keys.len(), cols).map_err(pe)?;
    let f = std::fs::File::create(path).map_err(io(path))?;
    ParquetWriter::new(std::io::BufWriter::new(f))
        .with_compression(ParquetCompression::Zstd(None))
        .set_parallel(false)
        .finish(&mut df)
        .map_err(pe)?;
    Ok(())
}
