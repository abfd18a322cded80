//! `ugvdata release`: publish a built dataset as a versioned, checksummed release.

use std::path::PathBuf;

use ugvdata::exit;
use ugvdata::stages::release;

use super::term::{print_json, print_out};

/// Arguments of `release`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata release --dataset datasets/steer --version 1.0.0 --out releases --license CC-BY-4.0\n  \
ugvdata release --dataset datasets/steer2 --version 1.1.0 --out releases --license CC-BY-4.0 --previous releases/corridor-steering-1.0.0\n\n\
Writes <out>/<name>-<version>/ with the shards, manifest.json, stats.json, index.parquet, the JSON \
Schemas, LICENSE, a dataset card README.md, release.json, CHANGELOG.md (with --previous) and \
SHA256SUMS (checkable with `sha256sum -c`). Everything is staged and verified beside the target \
first; an existing version is never overwritten.")]
pub struct ReleaseArgs {
    /// Dataset directory from build-dataset.
    #[arg(long)]
    dataset: PathBuf,
    /// Semantic version X.Y.Z.
    #[arg(long)]
    version: String,
    /// Directory that holds releases.
    #[arg(long, short)]
    out: PathBuf,
    /// Previous release, for the changelog.
    #[arg(long)]
    previous: Option<PathBuf>,
    /// SPDX licence id of the data (e.g. CC-BY-4.0, CC0-1.0).
    #[arg(long)]
    license: Option<String>,
    /// A licence text to ship as LICENSE.
    #[arg(long)]
    license_file: Option<PathBuf>,
    /// Release name [default: the pipeline's name].
    #[arg(long)]
    name: Option<String>,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Stages, verifies and renames the release of `a.dataset` into `a.out`.
pub fn run(a: ReleaseArgs) -> anyhow::Result<i32> {
    let o = release::release(&release::ReleaseRequest {
        dataset: a.dataset,
        version: a.version,
        out: a.out,
        previous: a.previous,
        license: a.license,
        license_file: a.license_file,
        name: a.name,
    })?;
    if a.json {
        print_json(&o)?;
    } else {
        print_out(&format!(
            "{}: {} {} released: {} files, {} bytes, {} samples; sha256 of SHA256SUMS {}\n",
            o.path, o.name, o.version, o.files, o.bytes, o.samples, o.sums_sha256
        ))?;
    }
    Ok(exit::OK)
}
