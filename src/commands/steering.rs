//! `ugvdata evaluate-steering`: trained steering networks over a dataset, in the study's
//! three conditions.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context as _;
use ugvdata::exit;
use ugvdata::stages::{dataset, steering};

use super::term::{print_json, print_out, with_threads};

/// Arguments of `evaluate-steering`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata evaluate-steering --model fixtures/models/netgated.onnx --dataset datasets/held-out --out reports/steer\n  \
ugvdata evaluate-steering --model fixtures/models/netemb.onnx fixtures/models/netconemb.onnx \\\n      \
fixtures/models/netgated.onnx --dataset releases/corridor-steering-1.0.0 --split test --out reports/compare --json\n  \
ugvdata evaluate-steering --model fixtures/models/netgated.onnx --pipeline pipelines/corridor-steering.toml \\\n      \
--drives drives/c7 --out reports/c7   # samples made from the drive store, every scan\n\n\
Each model (ONNX with a steering contract, see docs/models.md) runs over every sample of the \
dataset's WebDataset shards three times: both sensors, camera failed (normalised image zeroed), \
LiDAR failed (range image zeroed). report.md is the comparison table (RMSE, MAE, left/straight/\
right accuracy per condition); report.json adds every drive; predictions.parquet holds every \
prediction; plots/ the predicted and human steering over time. The same inputs give the same \
report on any thread count. A network with one branch per sensor runs each branch once per \
sample and only its fusion head per condition (--whole-graph runs the whole graph each time).")]
pub struct SteeringArgs {
    /// Model files (ONNX exported by examples/train/train_steering.py), compared side by side.
    #[arg(long, num_args = 1.., required = true, value_name = "MODEL")]
    model: Vec<PathBuf>,
    /// Dataset or release directory (build-dataset's output, with WebDataset shards).
    #[arg(long, required_unless_present = "pipeline", conflicts_with_all = ["pipeline", "drives"])]
    dataset: Option<PathBuf>,
    /// Pipeline whose [dataset] recipe makes the samples from --drives (every scan: the
    /// recipe's rebalancing is not applied).
    #[arg(long, requires = "drives")]
    pipeline: Option<PathBuf>,
    /// Drive stores (from `ugvdata ingest`), DIR[@ROUTE], with --pipeline.
    #[arg(long, num_args = 1.., requires = "pipeline")]
    drives: Vec<String>,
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
    /// Run the whole graph in every condition. By default each sensor's trunk runs once per
    /// sample and only the fusion head per condition (checked against the whole graph when
    /// the model loads; report.json says which ran): slower, for checking and benchmarks.
    #[arg(long)]
    whole_graph: bool,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// A dataset made from drive stores for one evaluation, removed when it is done.
struct Samples(PathBuf);

impl Drop for Samples {
    fn drop(&mut self) {
        // Our own directory: this run built it where nothing was (samples_of).
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The samples to score: --dataset, or a dataset built from --drives with --pipeline's
/// recipe into a hidden directory beside --out (every scan, WebDataset only).
fn samples_of(a: &SteeringArgs, progress: bool) -> anyhow::Result<(PathBuf, Option<Samples>)> {
    if let Some(d) = &a.dataset {
        return Ok((d.clone(), None));
    }
    let pipeline = a
        .pipeline
        .clone()
        .context("give --dataset DS or --pipeline P --drives D...")?;
    let name = a
        .out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // A fixed name, refused when something is there: the guard below removes the directory,
    // so it must be one this run made (an interrupted run's leftover is named, not deleted).
    let dir = a.out.with_file_name(format!(".{name}.steering-samples"));
    if std::fs::symlink_metadata(&dir).is_ok() {
        anyhow::bail!(
            "{} exists: evaluate-steering makes the drives' samples there and removes them after; \
             it is not replaced (remove it if it is left from an interrupted run)",
            dir.display()
        );
    }
    let req = dataset::BuildRequest {
        pipeline,
        drives: a
            .drives
            .iter()
            .map(|d| dataset::DriveSpec::parse(d))
            .collect(),
        out: dir.clone(),
        format: dataset::shards::FormatSet::parse("webdataset").expect("a format name"),
        labels: None,
        force: false,
        progress,
        keep_all: true,
    };
    with_threads(a.threads, || dataset::build(&req))?
        .with_context(|| format!("making the samples of {}", a.drives.join(", ")))?;
    Ok((dir.clone(), Some(Samples(dir))))
}

/// Runs the evaluation.
pub fn run(a: SteeringArgs) -> anyhow::Result<i32> {
    let progress = !a.json && std::io::stderr().is_terminal();
    let (dataset, _samples) = samples_of(&a, progress)?;
    let req = steering::Request {
        models: a.model.clone(),
        dataset,
        origin: a.pipeline.as_ref().map(|p| {
            format!(
                "drives {} with the recipe of {} (every scan)",
                a.drives.join(" "),
                p.display()
            )
        }),
        splits: a.split.clone(),
        out: a.out.clone(),
        force: a.force,
        progress,
        whole_graph: a.whole_graph,
    };
    let o = with_threads(a.threads, || steering::run(&req))?
        .with_context(|| format!("evaluating steering into {}", a.out.display()))?;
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
