//! `ugvdata evaluate-steering`: runs trained steering networks over a dataset's samples in
//! the study's three conditions (both sensors, camera failed, LiDAR failed) and scores them
//! against the human command, per drive and overall.
//!
//! Samples stream from the shards in chunks ([`CHUNK`]); only the predictions (4 bytes a
//! sample, model and condition) and each sample's key and times are kept, so memory is flat
//! in the dataset's length. Inference is batched and parallel ([`crate::models::run_all`]);
//! the predictions are the same for any thread count.

pub mod metrics;
pub mod report;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::dataset::{Input, Label};
use crate::dataset_manifest::{DatasetManifest, ManifestError};
use crate::dataset_samples::{for_each_sample, RawSample, Sample, SampleError};
use crate::models::{self, input, Model, ModelError, Task, TractModel};
use crate::output::{OutputError, OutputKind, Staging};

/// `report.json`'s schema.
pub const SCHEMA: &str = "ugvdata/steering-report/1";

/// Samples decoded and run at a time.
pub const CHUNK: usize = 256;

/// The study's three conditions: what is zeroed (after normalisation) in each.
pub const CONDITIONS: [(&str, bool, bool); 3] = [
    ("both", false, false),
    ("camera_failed", true, false),
    ("lidar_failed", false, true),
];

/// A report directory, recognised by its `report.json`.
pub const OUTPUT: OutputKind = OutputKind {
    command: "evaluate-steering",
    manifest: "report.json",
    recognise: |v| v["schema"] == SCHEMA,
};

/// What can stop an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum SteeringError {
    /// The dataset manifest is unreadable.
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    /// A shard is unreadable.
    #[error(transparent)]
    Sample(#[from] SampleError),
    /// A model cannot be loaded, does not fit the dataset, or failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The dataset or the arguments cannot be used (the message says why).
    #[error("{0}")]
    Config(String),
    /// The report cannot be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A report file cannot be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The predictions table cannot be written.
    #[error("{}: {detail}", path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// polars' message.
        detail: String,
    },
}

/// An evaluation.
#[derive(Debug, Clone)]
pub struct Request {
    /// Model files (ONNX with a steering contract), compared side by side.
    pub models: Vec<PathBuf>,
    /// Dataset directory (build-dataset's output or a release).
    pub dataset: PathBuf,
    /// What the report names as the samples' source instead of `dataset` (when the dataset
    /// was made for this run from drive stores).
    pub origin: Option<String>,
    /// Only these splits (all when empty).
    pub splits: Vec<String>,
    /// Report directory.
    pub out: PathBuf,
    /// Replace an earlier report.
    pub force: bool,
    /// Show progress.
    pub progress: bool,
    /// Run the whole graph in every condition instead of sharing each sensor's trunk.
    pub whole_graph: bool,
}

/// The samples' identities and the human command, in dataset order.
#[derive(Debug, Default)]
pub struct SampleRows {
    /// Sample keys.
    pub keys: Vec<String>,
    /// Index into `drives` of each sample.
    pub drive: Vec<u32>,
    /// Drive names, in first-seen order.
    pub drives: Vec<String>,
    /// Sample times, ns.
    pub time_ns: Vec<i64>,
    /// Human command, [-100, 100].
    pub human: Vec<f64>,
}

/// One model's predictions: `pred[c][i]` under condition `c` for sample `i`, in [-100, 100].
#[derive(Debug)]
pub struct ModelRun {
    /// Display name (the file stem).
    pub name: String,
    /// The model file.
    pub path: PathBuf,
    /// Network name from the contract.
    pub network: String,
    /// The training mean command (the mean predictor), if the contract gives it.
    pub mean_steering: Option<f64>,
    /// Predictions per condition.
    pub pred: Vec<Vec<f64>>,
    /// How the conditions were run (trunks shared or the whole graph each time).
    pub inference: models::Inference,
}

/// The `--json` summary.
#[derive(Debug, Serialize)]
pub struct Outcome {
    /// Report directory.
    pub out: String,
    /// Samples scored.
    pub samples: usize,
    /// Per model and condition, the overall scores.
    pub models: BTreeMap<String, BTreeMap<String, metrics::Scores>>,
    /// RMSE of always predicting each model's training mean.
    pub mean_predictor_rmse: BTreeMap<String, f64>,
    /// Per model, how the conditions ran (trunks shared or the whole graph).
    pub inference: BTreeMap<String, models::Inference>,
}

fn model_name(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// Checks the dataset holds what a steering model reads, in the model's shapes.
fn check_fit(dataset: &Path, m: &DatasetManifest, model: &TractModel) -> Result<(), SteeringError> {
    let f = &m.sample_format;
    let want = |x: Input| f.inputs.contains(&x);
    if !want(Input::Camera) || !want(Input::Range) || !f.labels.contains(&Label::Steering) {
        return Err(SteeringError::Config(format!(
            "{}: the dataset's samples must have the camera and range inputs and the steering label (its recipe has inputs {:?}, labels {:?})",
            dataset.display(),
            f.inputs,
            f.labels
        )));
    }
    let c = model.contract();
    let found_rgb = f
        .rgb_shape_hwc
        .map(|[h, w, ch]| vec![ch as usize, h as usize, w as usize]);
    let found_range = f.range_shape.map(|s| s.to_vec());
    for (spec, found) in c.inputs.iter().zip([found_rgb, found_range]) {
        let want = spec.sample_dims().unwrap_or_default();
        if found.as_ref() != Some(&want) {
            return Err(ModelError::Contract {
                path: model.path().to_path_buf(),
                detail: format!(
                    "input `{}` expects {}, the dataset {} holds {}",
                    spec.name,
                    dims(&want),
                    dataset.display(),
                    found.map_or("none".into(), |d| dims(&d))
                ),
            }
            .into());
        }
    }
    Ok(())
}

fn dims(d: &[usize]) -> String {
    d.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join("×")
}

/// Runs the evaluation and writes the report.
pub fn run(req: &Request) -> Result<Outcome, SteeringError> {
    if req.models.is_empty() {
        return Err(SteeringError::Config("give at least one --model".into()));
    }
    let manifest = DatasetManifest::read(&req.dataset)?;
    for s in &req.splits {
        if !manifest.splits.contains_key(s) {
            return Err(SteeringError::Config(format!(
                "{}: no split `{s}` (splits: {})",
                req.dataset.display(),
                manifest
                    .splits
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    let mut loaded = Vec::new();
    for p in &req.models {
        let mut m = models::load(p, Task::Steering)?;
        if req.whole_graph {
            m = m.without_shared_trunks();
        }
        check_fit(&req.dataset, &manifest, &m)?;
        if loaded
            .iter()
            .any(|(n, _): &(String, TractModel)| *n == model_name(p))
        {
            return Err(SteeringError::Config(format!(
                "two models are named `{}`: give files with different names",
                model_name(p)
            )));
        }
        loaded.push((model_name(p), m));
    }
    let mut inputs = vec![req.dataset.clone()];
    inputs.extend(req.models.iter().cloned());
    let staging = Staging::begin(&req.out, OUTPUT, req.force, &inputs)?;
    let total: u64 = manifest
        .splits
        .iter()
        .filter(|(s, _)| req.splits.is_empty() || req.splits.contains(s))
        .map(|(_, e)| e.samples)
        .sum();
    let bar = crate::shared::progress_bar(req.progress, total, "evaluate-steering", "samples");
    let mut rows = SampleRows::default();
    let mut runs: Vec<ModelRun> = loaded
        .iter()
        .map(|(name, m)| ModelRun {
            name: name.clone(),
            path: m.path().to_path_buf(),
            network: m.contract().network.clone(),
            mean_steering: m.contract().mean_steering,
            pred: vec![Vec::new(); CONDITIONS.len()],
            inference: m.inference().clone(),
        })
        .collect();
    let mut chunk: Vec<RawSample> = Vec::with_capacity(CHUNK);
    let keep = |s: &str| req.splits.is_empty() || req.splits.iter().any(|x| x == s);
    let flush = |chunk: &mut Vec<RawSample>, rows: &mut SampleRows, runs: &mut Vec<ModelRun>| {
        let r = decode_chunk(chunk).and_then(|decoded| run_chunk(&decoded, &loaded, runs));
        for s in chunk.iter() {
            let d = match rows.drives.iter().position(|d| *d == s.labels.drive) {
                Some(d) => d,
                None => {
                    rows.drives.push(s.labels.drive.clone());
                    rows.drives.len() - 1
                }
            };
            rows.keys.push(s.labels.key.clone());
            rows.drive.push(d as u32);
            rows.time_ns.push(s.labels.time_ns);
            rows.human.push(s.labels.steering.unwrap_or(f64::NAN));
        }
        bar.inc(chunk.len() as u64);
        chunk.clear();
        r
    };
    for_each_sample(&req.dataset, &manifest, &keep, &mut |s| {
        chunk.push(s);
        if chunk.len() == CHUNK {
            flush(&mut chunk, &mut rows, &mut runs).map_err(|e| SampleError {
                path: req.dataset.clone(),
                detail: e.to_string(),
            })?;
        }
        Ok(())
    })?;
    flush(&mut chunk, &mut rows, &mut runs)?;
    bar.finish_and_clear();
    if rows.keys.is_empty() {
        return Err(SteeringError::Config(format!(
            "{}: no samples in the selected splits",
            req.dataset.display()
        )));
    }
    let threshold = manifest.pipeline.config.steering.straight_threshold;
    report::write(staging, req, &manifest, &rows, &runs, threshold)
}

/// Decodes a chunk's images and range images on all threads; every sample must have both
/// and a steering label.
fn decode_chunk(chunk: &[RawSample]) -> Result<Vec<Sample>, SteeringError> {
    use rayon::prelude::*;
    let decoded: Vec<Sample> = chunk
        .par_iter()
        .map(|r| r.decode())
        .collect::<Result<_, _>>()?;
    for (s, r) in decoded.iter().zip(chunk) {
        if s.rgb.is_none() || s.range.is_none() || s.labels.steering.is_none() {
            return Err(SampleError {
                path: r.shard.clone(),
                detail: format!(
                    "sample `{}` lacks its image, range image or steering",
                    s.labels.key
                ),
            }
            .into());
        }
    }
    Ok(decoded)
}

/// Runs every model in every condition over one chunk and appends the predictions.
fn run_chunk(
    chunk: &[Sample],
    loaded: &[(String, TractModel)],
    runs: &mut [ModelRun],
) -> Result<(), SteeringError> {
    // Inputs in the contract's order (rgb, range): a condition's mask zeroes the failed ones.
    let masks: Vec<Vec<bool>> = CONDITIONS
        .iter()
        .map(|&(_, zero_cam, zero_lidar)| vec![zero_cam, zero_lidar])
        .collect();
    for ((_, m), run) in loaded.iter().zip(runs.iter_mut()) {
        let c = m.contract();
        let scale = c.output_scale.unwrap_or(1.0);
        let outs = models::run_all_masked(m, chunk.len(), &masks, |i, slices| {
            let s = &chunk[i];
            let (_, _, px) = s.rgb.as_ref().expect("checked");
            input::rgb_chw(px, c, slices[0]);
            input::range(s.range.as_ref().expect("checked"), c, slices[1]);
            Ok(())
        })?;
        for (pred, out) in run.pred.iter_mut().zip(outs) {
            pred.extend(out.iter().map(|&v| v as f64 * scale));
        }
    }
    Ok(())
}
