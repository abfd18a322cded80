//! `ugvdata evaluate-steering`: trained steering networks over a dataset, in the study's
//! three conditions.

use std::io::IsTerminal;
use std::path::PathBuf;

use ugvdata::exit;
use ugvdata::stages::steering;

use super::term::{print_json, print_out, with_threads};

/// Arguments of `evaluate-steering`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata evaluate-steering --model fixtures/models/netgated.onnx --dataset datasets/held-out --out reports/steer\n  \
ugvdata evaluate-steering --model fixtures/models/netemb.onnx fixtures/models/netconemb.onnx \\\n      \
fixtures/models/netgated.onnx --dataset releases/corridor-steering-1.0.0 --split test --out reports/compare --json\n\n\
Each model (ONNX with a steering contract, see docs/models.md) runs over every sample of the \
dataset's WebDataset shards three times: both sensors, camera failed (normalised image zeroed), \
LiDAR failed (range image zeroed). report.md is the comparison table (RMSE, MAE, left/straight/\
right accuracy per condition); report.json adds every drive; predictions.parquet holds every \
prediction; plots/ the predicted and human steering over time. The same inputs give the same \
report on any thread count.")]
pub struct SteeringArgs {
    /// Model files (ONNX exported by examples/train/train_steering.py), compared side by side.
    #[arg(long, num_args = 1.., required = true, value_name = "MODEL")]
    model: Vec<PathBuf>,
    /// Dataset or release directory (build-dataset's output, with WebDataset shards).
    #[arg(long)]
    dataset: PathBuf,
    /// Only these splits (default: every split).
    #[arg(long, num_args = 1.., value_name = "SPLIT")]
    split: Vec<String>,
    /// Report directory to create.
    #[arg(short, long)]
    out: PathBuf,
    /// Worker threads (default: all cores); predictions are identical for any count.
    #[arg(long)]
    threads: Option<usize>,
    /// Replace an earlier report at --out (only a directory this command wrote).
    #[arg(long)]
    force: bool,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Runs the evaluation.
pub fn run(a: SteeringArgs) -> anyhow::Result<i32> {
    let req = steering::Request {
        models: a.model,
        dataset: a.dataset,
        splits: a.split,
        out: a.out,
        force: a.force,
        progress: !a.json && std::io::stderr().is_terminal(),
    };
    let o = with_threads(a.threads, || steering::run(&req))??;
    if a.json {
        print_json(&o)?;
        return Ok(exit::OK);
    }
    let mut s = format!("{}: {} samples\n", o.out, o.samples);
    s += &format!(
        "{:<24} {:>14} {:>14} {:>14}\n",
        "model (RMSE)", "both", "camera failed", "LiDAR failed"
    );
    for (name, c) in &o.models {
        s += &format!(
            "{:<24} {:>14.2} {:>14.2} {:>14.2}\n",
            name, c["both"].rmse, c["camera_failed"].rmse, c["lidar_failed"].rmse
        );
    }
    for (name, r) in &o.mean_predictor_rmse {
        s += &format!("mean predictor of {name}: RMSE {r:.2}\n");
    }
    print_out(&s)?;
    Ok(exit::OK)
}
