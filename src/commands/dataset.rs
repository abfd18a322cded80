//! `ugvdata build-dataset`: drive stores → training shards.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;

use ugvdata::exit;
use ugvdata::stages::dataset;

use super::term::{print_json, print_out};

/// Arguments of `build-dataset`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata build-dataset --pipeline pipelines/corridor-steering.toml --drives drives/c1 drives/c2 --out datasets/steer\n  \
ugvdata build-dataset --pipeline pipelines/campus-environment.toml --drives drives/a@training drives/b@unseen \\\n      --labels sim/a/regions.geojson --out datasets/env --format parquet --json\n\n\
Each LiDAR scan (or camera frame, per the recipe) is a candidate sample: its camera frame is \
chosen by the [dataset.camera] policy within max_skew_ms, its steering and class labels at the \
sample time; every dropped candidate is counted by reason. Splits are whole drives or routes. \
Normalisation statistics come from the training split only. Written to a temporary directory \
and renamed when complete; re-running with the same inputs reports `up to date`.")]
pub struct DatasetArgs {
    /// Pipeline config with a [dataset] section (pipelines/*.toml).
    #[arg(long)]
    pipeline: PathBuf,
    /// Drive stores (from `ugvdata ingest`), optionally tagged with a route: DIR@ROUTE.
    #[arg(long, required = true, num_args = 1..)]
    drives: Vec<String>,
    /// Dataset directory to create.
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long, default_value = "both", value_parser = dataset::shards::FormatSet::parse,
          help = dataset::shards::FormatSet::help())]
    format: dataset::shards::FormatSet,
    /// GeoJSON regions or CSV intervals for environment labels (overrides the config's path).
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Worker threads (default: all cores); output is identical for any count.
    #[arg(long)]
    threads: Option<usize>,
    /// Rebuild even when an existing dataset is there (only an earlier dataset is replaced).
    #[arg(long)]
    force: bool,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Builds the dataset at `a.out`, on `a.threads` workers when given.
pub fn run(a: DatasetArgs) -> anyhow::Result<i32> {
    let req = dataset::BuildRequest {
        pipeline: a.pipeline,
        drives: a
            .drives
            .iter()
            .map(|d| dataset::DriveSpec::parse(d))
            .collect(),
        out: a.out.clone(),
        format: a.format,
        labels: a.labels,
        force: a.force,
        progress: !a.json && std::io::stderr().is_terminal(),
    };
    let run = || dataset::build(&req);
    let o = match a.threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build()
            .context("starting worker threads")?
            .install(run),
        None => run(),
    }
    .with_context(|| format!("building dataset {}", a.out.display()))?;
    if a.json {
        print_json(&o)?;
    } else {
        print_out(&render(&o))?;
    }
    Ok(exit::OK)
}

/// The text summary: sample counts per split, drops by reason, and the shards.
fn render(o: &dataset::BuildOutcome) -> String {
    let mut s = if o.up_to_date {
        format!("{}: up to date ({} samples)\n", o.out, o.samples)
    } else {
        format!("{}: {} samples\n", o.out, o.samples)
    };
    for (k, v) in &o.splits {
        s += &format!("  split {k:10} {v:8} samples\n");
    }
    for (k, v) in &o.dropped {
        s += &format!("  dropped {k:16} {v:8}\n");
    }
    for sh in &o.shards {
        s += &format!("  {} ({} samples)\n", sh.path, sh.samples);
    }
    s
}
