//! `ugvdata simulate`: a synthetic drive in real log formats, written beside its final
//! directory and renamed into place when complete, with a `simulate.json` that records the
//! options, what the drive contains and the sha256 of every file.

use std::path::{Path, PathBuf};

use serde::Serialize;
use ugv_sim::{SimOptions, SimSummary};

use crate::hash::sha256_file;
use crate::output::{OutputError, OutputKind, Staging};

/// The `schema` of `simulate.json`.
pub const SCHEMA: &str = "https://ugvdata.dev/schemas/simulate-summary.schema.json";

/// Simulation failures.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// The output cannot be written (exists, busy, not replaceable).
    #[error(transparent)]
    Output(#[from] OutputError),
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
    let staging = Staging::begin(out, OUTPUT, force, &[])?;
    let tmp = staging.dir().to_path_buf();
    let result = (|| -> Result<SimulateReport, SimulateError> {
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
            schema: SCHEMA,
            ugvdata_version: env!("CARGO_PKG_VERSION"),
            out: out.display().to_string(),
            options: options_json(opts),
            summary,
            outputs,
        };
        let p = tmp.join("simulate.json");
        let text = serde_json::to_string_pretty(&report).expect("plain values") + "\n";
        std::fs::write(&p, text).map_err(|e| SimulateError::Io { path: p, source: e })?;
        Ok(report)
    })()?;
    staging.publish()?;
    Ok(result)
}

/// A simulated drive, recognised by its `simulate.json`.
pub const OUTPUT: OutputKind = OutputKind {
    command: "simulate",
    manifest: "simulate.json",
    recognise: is_simulate_json,
};

fn is_simulate_json(v: &serde_json::Value) -> bool {
    v["schema"] == SCHEMA
}
