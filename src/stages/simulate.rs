//! `ugvdata simulate`: a synthetic drive in real log formats, written beside its final
//! directory and renamed into place when complete, with a `simulate.json` that records the
//! options, what the drive contains and the sha256 of every file.

use std::path::{Path, PathBuf};

use serde::Serialize;
use ugv_sim::{SimOptions, SimSummary};

use crate::fsutil::{publish, temp_sibling};
use crate::hash::sha256_file;

/// Simulation failures.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// The output exists and `force` was not given.
    #[error("{0}: already exists; pass --force to replace it")]
    Exists(PathBuf),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] ugv_sim::SimError),
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// One output file with its size and hash.
#[derive(Debug, Clone, Serialize)]
pub struct FileEntry {
    /// Path relative to the drive directory.
    pub path: String,
    /// Size in bytes.
    pub bytes: u64,
    /// sha256 (hex).
    pub sha256: String,
}

/// What `simulate` wrote (`simulate.json`, also the `--json` output).
#[derive(Debug, Clone, Serialize)]
pub struct SimulateReport {
    /// Schema id of this document.
    pub schema: &'static str,
    /// ugvdata version that wrote it.
    pub ugvdata_version: &'static str,
    /// The drive directory.
    pub out: String,
    /// Options that determine the output (same options → same bytes).
    pub options: serde_json::Value,
    /// What the drive contains.
    #[serde(flatten)]
    pub summary: SimSummary,
    /// Every file with size and sha256.
    pub outputs: Vec<FileEntry>,
}

/// The options that determine a drive's bytes, as recorded in `simulate.json`.
pub fn options_json(o: &SimOptions) -> serde_json::Value {
    serde_json::json!({
        "world": o.world.name(),
        "route": if o.world == ugv_sim::world::WorldKind::Campus { Some(o.route.as_str()) } else { None },
        "seconds": o.seconds,
        "seed": o.seed,
        "start_ns": o.start_ns,
        "bag": o.bag.map(|c| format!("{c:?}").to_lowercase()),
        "mcap": o.mcap.map(|c| c.name()),
        "pcap": o.pcap,
        "raw_image_hz": o.raw_image_hz,
        "camera": {
            "width": o.camera.width, "height": o.camera.height, "hfov_deg": o.camera.hfov_deg,
            "subsample": o.camera.subsample, "jpeg_quality": o.camera.quality,
        },
        "truth_seconds": o.truth_seconds,
        "odometry_only": o.odometry_only,
        "jpeg_encoder": ugv_sim::sensors::jpeg::ENCODER,
    })
}

/// Simulates into `out`; `progress` receives simulated seconds done.
pub fn simulate(
    opts: &SimOptions,
    out: &Path,
    force: bool,
    progress: &dyn Fn(f64),
) -> Result<SimulateReport, SimulateError> {
    if out.exists() && !force {
        return Err(SimulateError::Exists(out.to_path_buf()));
    }
    let tmp = temp_sibling(out, "simulating");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| SimulateError::Io {
            path: tmp.clone(),
            source: e,
        })?;
    }
    let result = (|| {
        let summary = ugv_sim::simulate(opts, &tmp, progress)?;
        let mut outputs = Vec::new();
        for f in &summary.files {
            let p = tmp.join(f);
            let (bytes, sha256) = sha256_file(&p).map_err(|e| SimulateError::Io {
                path: p.clone(),
                source: e,
            })?;
            outputs.push(FileEntry {
                path: f.clone(),
                bytes,
                sha256,
            });
        }
        let report = SimulateReport {
            schema: "https://ugvdata.dev/schemas/simulate-summary.schema.json",
            ugvdata_version: env!("CARGO_PKG_VERSION"),
            out: out.display().to_string(),
            options: options_json(opts),
            summary,
            outputs,
        };
        let p = tmp.join("simulate.json");
        let text = serde_json::to_string_pretty(&report).expect("plain values") + "\n";
        std::fs::write(&p, text).map_err(|e| SimulateError::Io { path: p, source: e })?;
        publish(&tmp, out).map_err(|(path, source)| SimulateError::Io { path, source })?;
        Ok(report)
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}
