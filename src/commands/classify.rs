//! `ugvdata classify`: the scene classifier over drives' camera frames → predictions CSV.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context as _;
use ugvdata::config::PipelineConfig;
use ugvdata::exit;
use ugvdata::shared::DriveSpec;
use ugvdata::stages::classify;

use super::term::{print_json, print_out, with_threads};

/// Arguments of `classify`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata classify --model fixtures/models/scene.onnx --pipeline pipelines/campus-odometry.toml \\\n      \
--drives drives/campus-unseen --out predictions.csv\n  \
ugvdata evaluate-odometry --pipeline pipelines/campus-odometry.toml --drives drives/campus-unseen \\\n      \
--predictions predictions.csv --out reports/easf-classifier\n\n\
Each camera frame (at most one per --every seconds; the study classifies at 15 Hz) is decoded \
and resized as the model's training frames were, normalised with the model's statistics and \
classified. The CSV has one line per frame: time_s (header stamp), class, confidence (its \
probability), drive. An existing file is replaced only if this command wrote it, and only with \
--force. The same inputs give the same file on any thread count.")]
pub struct ClassifyArgs {
    /// Scene model (ONNX exported by examples/train/train_classifier.py).
    #[arg(long)]
    model: PathBuf,
    /// Pipeline whose environment classes the model's must equal ([odometry.environment] or
    /// [dataset.environment]).
    #[arg(long)]
    pipeline: Option<PathBuf>,
    /// Drive stores (from `ugvdata ingest`).
    #[arg(long, num_args = 1.., required = true)]
    drives: Vec<String>,
    /// Predictions CSV to write.
    #[arg(short, long)]
    out: PathBuf,
    /// At most one frame per this many seconds.
    #[arg(long, default_value_t = 1.0 / 15.0, value_name = "SECONDS")]
    every: f64,
    /// Worker threads (default: all cores); the CSV is identical for any count.
    #[arg(long)]
    threads: Option<usize>,
    /// Replace an earlier CSV of this command at --out.
    #[arg(long)]
    force: bool,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// The environment classes a pipeline names, if it has an environment section.
pub fn pipeline_classes(p: &std::path::Path) -> anyhow::Result<Option<Vec<String>>> {
    let cfg = PipelineConfig::load(p)?;
    let section = |name: &str| -> Option<Vec<String>> {
        let env = cfg.other.get(name)?.get("environment")?;
        let classes = env.get("classes")?.as_array()?;
        classes
            .iter()
            .map(|c| c.as_str().map(String::from))
            .collect()
    };
    Ok(section("odometry").or_else(|| section("dataset")))
}

/// Runs the classifier.
pub fn run(a: ClassifyArgs) -> anyhow::Result<i32> {
    let classes = match &a.pipeline {
        Some(p) => pipeline_classes(p).with_context(|| format!("reading {}", p.display()))?,
        None => None,
    };
    let req = classify::Request {
        model: a.model,
        classes,
        drives: a.drives.iter().map(|d| DriveSpec::parse(d)).collect(),
        out: a.out.clone(),
        every_s: a.every,
        force: a.force,
        progress: !a.json && std::io::stderr().is_terminal(),
    };
    let o = with_threads(a.threads, || classify::run(&req))?
        .with_context(|| format!("classifying frames into {}", a.out.display()))?;
    if a.json {
        print_json(&o)?;
        return Ok(exit::OK);
    }
    let mut s = format!("{}:", o.out);
    for (d, n) in &o.frames {
        s += &format!(" {d} {n} frames;");
    }
    s += " classes";
    for (c, n) in &o.per_class {
        s += &format!(" {c} {n}");
    }
    print_out(&(s + "\n"))?;
    Ok(exit::OK)
}
