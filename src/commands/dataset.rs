//! `ugvdata build-dataset`: drive stores → training shards.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;

use ugvdata::exit;
use ugvdata::stages::dataset;

use super::term::{print_json, print_out, with_threads};

/// Arguments of `build-dataset`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata build-dataset --pipeline pipelines/corridor-steering.toml --drives drives/c1 drives/c2 --out datasets/steer\n  \
ugvdata build-dataset --pipeline pipelines/campus-environment.toml --drives drives/a@training drives/b@unseen \\\n      --labels sim/a/regions.geojson --out datasets/env --format parquet --json\n\n\
Each LiDAR scan (or camera frame, per the recipe) is a candidate sample: its camera frame is \
chosen by the [dataset.camera] policy within max_skew_ms, its steering and class labels at the \
sample time; every dropped candidate is counted by reason. Splits are whole drives or routes. \
Normalisation statistics come from the training split only. Written to a temporary directory \
and renamed when complete; re-running with the same inputs reports `up to date`.\n\n\
Work units (docs/scale.md): `--part` does the costly half for some drives and writes a part \
directory; `--merge PART...` turns parts into the dataset `build-dataset` builds over the same \
drives, byte for byte:\n  \
ugvdata build-dataset --pipeline P --part --drives drives/c1 --out parts/c1\n  \
ugvdata build-dataset --pipeline P --merge parts/c1 parts/c2 --out datasets/steer\n\n\
From raw logs in one run: `--ingest LOG... --store DIR` ingests one drive's logs into DIR (as \
`ugvdata ingest LOG... --pipeline P --out DIR` would) and builds the dataset from it and any \
--drives; the samples are made while the logs are still being hashed, so this is faster than \
the two commands one after the other, and both outputs are the same bytes:\n  \
ugvdata build-dataset --pipeline pipelines/corridor-steering.toml --ingest drive.bag velodyne.pcap \\\n      --store drives/d1 --out datasets/steer")]
pub struct DatasetArgs {
    /// Pipeline config with a [dataset] section (pipelines/*.toml).
    #[arg(long)]
    pipeline: PathBuf,
    /// Drive stores (from `ugvdata ingest`), optionally tagged with a route: DIR@ROUTE.
    #[arg(long, required_unless_present_any = ["merge", "ingest"], num_args = 1..)]
    drives: Vec<String>,
    /// Raw logs of one drive (files or rosbag2 directories) to ingest into --store first.
    #[arg(long, num_args = 1.., value_name = "LOG", requires = "store", conflicts_with_all = ["merge", "part"])]
    ingest: Vec<PathBuf>,
    /// The drive store --ingest writes, optionally tagged with a route: DIR@ROUTE.
    #[arg(long, value_name = "DIR", requires = "ingest")]
    store: Option<String>,
    /// With --ingest: copy every payload into the store instead of referencing the logs.
    #[arg(long, requires = "ingest")]
    copy_payloads: bool,
    /// Dataset directory to create (a part directory with --part).
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long, value_parser = dataset::shards::FormatSet::parse,
          help = format!("{} [default: both; with --merge: the parts']", dataset::shards::FormatSet::help()))]
    format: Option<dataset::shards::FormatSet>,
    /// GeoJSON regions or CSV intervals for environment labels (overrides the config's path).
    #[arg(long, conflicts_with = "merge")]
    labels: Option<PathBuf>,
    /// Write a part (the map step) for --drives instead of a dataset.
    #[arg(long, conflicts_with = "merge")]
    part: bool,
    /// Merge part directories (the reduce step) into the dataset at --out.
    #[arg(long, num_args = 1.., value_name = "PART", conflicts_with = "drives")]
    merge: Vec<PathBuf>,
    /// Worker threads (default: all cores); output is identical for any count.
    #[arg(long)]
    threads: Option<usize>,
    /// Rebuild even when an existing dataset is there (only an earlier dataset is replaced;
    /// with --ingest, also an earlier drive store at --store).
    #[arg(long)]
    force: bool,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Builds the dataset at `a.out`, on `a.threads` workers when given.
pub fn run(a: DatasetArgs) -> anyhow::Result<i32> {
    let progress = !a.json && std::io::stderr().is_terminal();
    if !a.merge.is_empty() {
        let req = dataset::part::MergeRequest {
            pipeline: a.pipeline,
            parts: a.merge,
            out: a.out.clone(),
            format: a.format,
            force: a.force,
            progress,
        };
        let o = with_threads(a.threads, || dataset::part::merge(&req))?
            .with_context(|| format!("merging parts into dataset {}", a.out.display()))?;
        return finish(&o, a.json);
    }
    let mut drives: Vec<dataset::DriveSpec> = a
        .drives
        .iter()
        .map(|d| dataset::DriveSpec::parse(d))
        .collect();
    let store = a.store.as_deref().map(dataset::DriveSpec::parse);
    drives.extend(store.clone());
    let req = dataset::BuildRequest {
        pipeline: a.pipeline.clone(),
        drives,
        out: a.out.clone(),
        format: a.format.unwrap_or_else(dataset::shards::FormatSet::all),
        labels: a.labels.clone(),
        force: a.force,
        progress,
        keep_all: false,
    };
    if let Some(store) = store {
        return from_logs(&a, &store.dir, &req);
    }
    if a.part {
        let o = with_threads(a.threads, || dataset::part::build_part(&req))?
            .with_context(|| format!("building dataset part {}", a.out.display()))?;
        if a.json {
            print_json(&o)?;
        } else {
            print_out(&render_part(&o))?;
        }
        return Ok(exit::OK);
    }
    let o = with_threads(a.threads, || dataset::build(&req))?
        .with_context(|| format!("building dataset {}", a.out.display()))?;
    finish(&o, a.json)
}

/// `--ingest`: the drive store and the dataset in one run; exit 3 when damaged input lost
/// data, as `ingest`'s.
fn from_logs(
    a: &DatasetArgs,
    store: &std::path::Path,
    req: &dataset::BuildRequest,
) -> anyhow::Result<i32> {
    let config = ugvdata::config::PipelineConfig::load(&a.pipeline)?;
    let ingest = ugvdata::stages::ingest::IngestRequest {
        inputs: &a.ingest,
        out: store,
        config: &config.ingest,
        topics: None,
        force: a.force,
        copy_payloads: a.copy_payloads,
    };
    let bar = super::term::progress(!a.json, "ingest");
    let (drive, o) = with_threads(a.threads, || {
        ugvdata::stages::from_logs::run(&ingest, req, &bar)
    })?
    .with_context(|| format!("building dataset {}", a.out.display()))?;
    let m = &drive.manifest;
    if a.json {
        let mut v = serde_json::to_value(&o)?;
        v["drive"] = super::ingest::summary_json(&drive.dir, m);
        print_json(&v)?;
    } else {
        print_out(&(super::ingest::render(&drive.dir, m) + &render(&o)))?;
    }
    Ok(if m.lossy { exit::DATA_LOSS } else { exit::OK })
}

fn finish(o: &dataset::BuildOutcome, json: bool) -> anyhow::Result<i32> {
    if json {
        print_json(o)?;
    } else {
        print_out(&render(o))?;
    }
    Ok(exit::OK)
}

/// The text summary of a part.
fn render_part(o: &dataset::part::PartOutcome) -> String {
    let mut s = if o.up_to_date {
        format!("{}: up to date ({} planned samples)\n", o.out, o.samples)
    } else {
        format!(
            "{}: part with {} planned samples, {} bytes\n",
            o.out, o.samples, o.bytes
        )
    };
    for (k, v) in &o.drives {
        s += &format!("  drive {k:20} {v:8} samples\n");
    }
    for (k, v) in &o.dropped {
        s += &format!("  dropped {k:16} {v:8}\n");
    }
    s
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
