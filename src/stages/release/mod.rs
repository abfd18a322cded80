//! `ugvdata release`: a built dataset → a versioned, checksummed, documented release
//! directory, published by plan/commit: everything is written and verified in a staging
//! directory beside the target, then renamed into place. A version is never overwritten; a
//! failure leaves no visible release (a crashed run's staging directory is swept by the next
//! run; `crate::output` has the protocol).

pub mod card;
pub mod verify;

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::Value;

use crate::dataset_manifest::{DatasetManifest, ManifestError};
use crate::output::{OutputError, OutputKind, Staging};

/// What to release.
#[derive(Debug, Clone)]
pub struct ReleaseRequest {
    /// Dataset directory (from build-dataset).
    pub dataset: PathBuf,
    /// Semantic version `X.Y.Z`.
    pub version: String,
    /// Directory holding releases.
    pub out: PathBuf,
    /// The previous release, for the changelog.
    pub previous: Option<PathBuf>,
    /// SPDX licence id.
    pub license: Option<String>,
    /// A licence text to ship as LICENSE.
    pub license_file: Option<PathBuf>,
    /// Release name (default: the pipeline's name).
    pub name: Option<String>,
}

/// What was published.
#[derive(Debug, Clone, Serialize)]
pub struct ReleaseOutcome {
    /// Schema id.
    pub schema: &'static str,
    /// The release directory.
    pub path: String,
    /// Name.
    pub name: String,
    /// Version.
    pub version: String,
    /// Files (as in SHA256SUMS) and their total size.
    pub files: usize,
    /// Bytes.
    pub bytes: u64,
    /// Samples.
    pub samples: u64,
    /// sha256 of SHA256SUMS: one value that pins the whole release.
    pub sums_sha256: String,
}

/// Why a release was refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum ReleaseError {
    /// Bad arguments.
    #[error("{0}")]
    Usage(String),
    /// The dataset does not verify.
    #[error("{path}: the dataset does not verify; first problem: {file}{sample}: {detail}")]
    BadDataset {
        /// Dataset directory.
        path: PathBuf,
        /// File.
        file: String,
        /// Sample, when known.
        sample: String,
        /// What.
        detail: String,
    },
    /// The version exists.
    #[error("{0} already exists: a released version is never overwritten (release a new version)")]
    Exists(PathBuf),
    /// The release directory cannot be written (busy, not a directory).
    #[error(transparent)]
    Output(OutputError),
    /// I/O.
    #[error("{0}: {1}")]
    Io(PathBuf, #[source] std::io::Error),
    /// The staged release failed its own verification.
    #[error("the staged release {path} does not verify: {file}: {detail}")]
    Staged {
        /// Staging directory (left for inspection).
        path: PathBuf,
        /// File.
        file: String,
        /// What.
        detail: String,
    },
}

/// A release, recognised by its `release.json` (never replaced).
pub const OUTPUT: OutputKind = OutputKind {
    command: "release",
    manifest: "release.json",
    recognise: is_release_json,
};

fn is_release_json(v: &Value) -> bool {
    v["schema"] == SCHEMA
}

/// Schema id of the `--json` summary.
pub const SCHEMA: &str = "ugvdata/release/1";

/// The JSON Schemas a release ships, by file name.
pub const SCHEMAS: [(&str, &str); 3] = [
    (
        "dataset-manifest.schema.json",
        include_str!("../../../schemas/dataset-manifest.schema.json"),
    ),
    (
        "dataset-stats.schema.json",
        include_str!("../../../schemas/dataset-stats.schema.json"),
    ),
    (
        "release.schema.json",
        include_str!("../../../schemas/release.schema.json"),
    ),
];

fn io(p: &Path) -> impl FnOnce(std::io::Error) -> ReleaseError + '_ {
    move |e| ReleaseError::Io(p.to_path_buf(), e)
}

fn semver(v: &str) -> bool {
    let parts: Vec<&str> = v.split('.').collect();
    parts.len() == 3
        && parts.iter().all(|p| {
            !p.is_empty()
                && p.bytes().all(|b| b.is_ascii_digit())
                && (p.len() == 1 || !p.starts_with('0'))
        })
}

fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// Links `src` to `dst`, copying when the file system cannot link (shards are large).
fn link_or_copy(src: &Path, dst: &Path) -> Result<(), ReleaseError> {
    if std::fs::hard_link(src, dst).is_err() {
        std::fs::copy(src, dst).map_err(io(dst))?;
    }
    Ok(())
}

/// Publishes a release.
pub fn release(req: &ReleaseRequest) -> Result<ReleaseOutcome, ReleaseError> {
    if !semver(&req.version) {
        return Err(ReleaseError::Usage(format!(
            "--version {}: expected a semantic version X.Y.Z (e.g. 1.0.0)",
            req.version
        )));
    }
    let check = verify::verify(&req.dataset);
    if let Some(p) = check.problems.first() {
        return Err(ReleaseError::BadDataset {
            path: req.dataset.clone(),
            file: p.file.clone(),
            sample: p
                .sample
                .as_ref()
                .map(|s| format!(" (sample {s})"))
                .unwrap_or_default(),
            detail: p.detail.clone(),
        });
    }
    if check.kind == "release" {
        return Err(ReleaseError::Usage(format!(
            "{} is already a release; give the dataset directory",
            req.dataset.display()
        )));
    }
    let manifest = DatasetManifest::read(&req.dataset).map_err(|e| match e {
        ManifestError::Io { path, source } => ReleaseError::Io(path, source),
        e => ReleaseError::Usage(e.to_string()),
    })?;
    let name = sanitize(
        req.name
            .as_deref()
            .or(manifest.pipeline.name.as_deref())
            .unwrap_or("dataset"),
    );
    let target = req.out.join(format!("{name}-{}", req.version));
    if target.exists() {
        return Err(ReleaseError::Exists(target));
    }
    let license = match (&req.license, &req.license_file) {
        (Some(id), file) => (id.clone(), file.clone()),
        (None, Some(f)) => ("LicenseRef-file".to_string(), Some(f.clone())),
        (None, None) => return Err(ReleaseError::Usage("no licence: give --license SPDX-ID (e.g. CC-BY-4.0) and/or --license-file FILE; a dataset without one cannot be reused".into())),
    };
    let previous = match &req.previous {
        None => None,
        Some(p) => {
            let v = verify::verify(p);
            if v.kind != "release" || !v.ok {
                return Err(ReleaseError::Usage(format!(
                    "--previous {}: not a verified release ({})",
                    p.display(),
                    v.problems
                        .first()
                        .map(|x| format!("{}: {}", x.file, x.detail))
                        .unwrap_or_else(|| "no SHA256SUMS".into())
                )));
            }
            Some(p.clone())
        }
    };
    let mut inputs = vec![req.dataset.clone()];
    inputs.extend(req.license_file.clone());
    inputs.extend(previous.clone());
    // A release is never replaced: force is off. Staging directories of interrupted runs are
    // swept here.
    let staging = Staging::begin(&target, OUTPUT, false, &inputs).map_err(|e| match e {
        OutputError::Exists(p) => ReleaseError::Exists(p),
        e => ReleaseError::Output(e),
    })?;
    let stage = staging.dir().to_path_buf();
    std::fs::create_dir_all(stage.join("schemas")).map_err(io(&stage))?;
    let mut data_files: Vec<String> = manifest.shards.iter().map(|s| s.path.clone()).collect();
    data_files.extend(["manifest.json", "stats.json"].map(String::from));
    data_files.push(manifest.sample_index.path.clone());
    for f in &data_files {
        link_or_copy(&req.dataset.join(f), &stage.join(f))?;
    }
    for (f, text) in SCHEMAS {
        std::fs::write(stage.join("schemas").join(f), text).map_err(io(&stage))?;
    }
    let license_text = match &license.1 {
        Some(f) => std::fs::read_to_string(f).map_err(io(f))?,
        None => format!(
            "SPDX-License-Identifier: {id}\n\nThis dataset is released under {id}: https://spdx.org/licenses/{id}.html\n",
            id = license.0
        ),
    };
    std::fs::write(stage.join("LICENSE"), &license_text).map_err(io(&stage))?;
    let info = serde_json::json!({
        "schema": SCHEMA,
        "name": name,
        "version": req.version,
        "license": license.0,
        "dataset_inputs_hash": manifest.inputs_hash,
        "tool": {"name": "ugvdata", "version": env!("CARGO_PKG_VERSION")},
        "samples": manifest.samples,
        "previous": previous.as_ref().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()),
    });
    std::fs::write(
        stage.join("release.json"),
        serde_json::to_string_pretty(&info).expect("json") + "\n",
    )
    .map_err(io(&stage))?;
    std::fs::write(
        stage.join("README.md"),
        card::card(&name, &req.version, &license.0, &manifest),
    )
    .map_err(io(&stage))?;
    if let Some(p) = &previous {
        let text = card::changelog(p, &stage, &req.version, &manifest).map_err(io(p))?;
        std::fs::write(stage.join("CHANGELOG.md"), text).map_err(io(&stage))?;
    }
    // SHA256SUMS last, over every other file, in sorted order (`sha256sum -c` reads it).
    let mut sums = String::new();
    let mut bytes = 0;
    let files = verify::files_under(&stage).map_err(io(&stage))?;
    for f in &files {
        let (h, n) = verify::sha256_file(&stage.join(f)).map_err(io(&stage))?;
        bytes += n;
        sums += &format!("{h}  {f}\n");
    }
    std::fs::write(stage.join("SHA256SUMS"), &sums).map_err(io(&stage))?;
    let check = verify::verify(&stage);
    if let Some(p) = check.problems.first() {
        staging.keep();
        return Err(ReleaseError::Staged {
            path: stage,
            file: p.file.clone(),
            detail: p.detail.clone(),
        });
    }
    // A test hook: stop as a crash would, after staging and before the commit.
    if std::env::var_os("UGVDATA_RELEASE_CRASH_BEFORE_COMMIT").is_some() {
        std::process::exit(70);
    }
    staging.publish().map_err(|e| match e {
        OutputError::Taken(p) => ReleaseError::Exists(p),
        e => ReleaseError::Output(e),
    })?;
    Ok(ReleaseOutcome {
        schema: SCHEMA,
        path: target.display().to_string(),
        name,
        version: req.version.clone(),
        files: files.len(),
        bytes,
        samples: manifest.samples,
        sums_sha256: crate::hash::sha256_hex(sums.as_bytes()),
    })
}
