//! A dataset's `manifest.json` and `stats.json` as types, defined once: build-dataset writes
//! them, release and verify read them back (as mcap's `records.rs` serves its reader and
//! writer). The JSON Schema is `schemas/dataset-manifest.schema.json`; field meanings are in
//! docs/formats.md.
//!
//! Keys are written in sorted order (through `serde_json::Value`, whose maps are ordered), so
//! the bytes do not depend on the order fields are declared in here.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::config::dataset::{DatasetConfig, Input, Label, Rebalance};
use crate::store::manifest::SourceFile;

/// Schema identifier of a dataset manifest.
pub const DATASET_SCHEMA: &str = "ugvdata/dataset/1";

/// Schema identifier of `stats.json`.
pub const STATS_SCHEMA: &str = "ugvdata/dataset-stats/1";

/// Top level of a dataset's `manifest.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DatasetManifest {
    /// Always [`DATASET_SCHEMA`].
    pub schema: String,
    /// The tool that wrote it.
    pub tool: Tool,
    /// sha256 over the recipe, formats, labels, drives and decoder: equal means up to date.
    pub inputs_hash: String,
    /// The recipe.
    pub pipeline: PipelineEntry,
    /// sha256 of the label file (GeoJSON regions or CSV intervals), if any.
    pub labels_sha256: Option<String>,
    /// Drives, in input order.
    pub drives: Vec<DriveEntry>,
    /// Samples in the dataset.
    pub samples: u64,
    /// Per split: sample count and class balance.
    pub splits: BTreeMap<String, SplitEntry>,
    /// What a sample holds.
    pub sample_format: SampleFormat,
    /// Every shard file, in write order.
    pub shards: Vec<ShardEntry>,
    /// `index.parquet`: one row per sample.
    pub sample_index: SampleIndex,
    /// Training-split statistics for normalisation.
    pub normalisation: Normalisation,
    /// Class balance before and after rebalancing.
    pub balance: BalanceReport,
    /// Camera − LiDAR skew statistics (null without pairs).
    pub skew: Option<Skew>,
    /// Candidates dropped, by reason.
    pub dropped: BTreeMap<String, u64>,
    /// The per-epoch failure schedule (training samples with both inputs).
    pub failure_schedule: Option<FailureSchedule>,
    /// Evaluation variants (both sensors, one failed), with the schedule.
    pub evaluation_variants: Option<Vec<EvaluationVariant>>,
}

/// Program name and version.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Tool {
    /// `ugvdata`.
    pub name: String,
    /// Crate version.
    pub version: String,
}

/// The recipe a dataset was built with.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PipelineEntry {
    /// The pipeline's name.
    pub name: Option<String>,
    /// Its description.
    pub description: Option<String>,
    /// The `[dataset]` section, defaults filled in.
    pub config: DatasetConfig,
    /// sha256 of `config` as compact JSON.
    pub config_sha256: String,
}

/// One drive of a dataset.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DriveEntry {
    /// Drive name (the store directory's name).
    pub name: String,
    /// Route tag.
    pub route: Option<String>,
    /// Split it went to.
    pub split: String,
    /// The drive store's inputs hash.
    pub inputs_hash: String,
    /// sha256 of its `drive.json`.
    pub drive_json_sha256: String,
    /// True when ingest lost data to damage.
    pub lossy: bool,
    /// Detected LiDAR model.
    pub lidar_model: Option<String>,
    /// LiDAR scans assembled.
    pub scans_seen: u64,
    /// Camera frames in the store.
    pub camera_frames: Option<u64>,
    /// Samples taken from it.
    pub samples: u64,
    /// Its source logs.
    pub sources: Vec<SourceEntry>,
}

/// A source log of a drive (file name only: paths are the user's).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SourceEntry {
    /// File or directory name.
    pub path: Option<String>,
    /// Container format.
    pub format: ugv_formats::Format,
    /// Files with size and sha256.
    pub files: Vec<SourceFile>,
}

/// One split.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SplitEntry {
    /// Samples in it.
    pub samples: u64,
    /// Its class balance.
    pub balance: Option<Balance>,
}

/// Class counts of a split.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Balance {
    /// Steering classes (left, straight, right).
    pub steering: BTreeMap<String, u64>,
    /// Environment classes.
    pub classes: BTreeMap<String, u64>,
}

/// What a sample holds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SampleFormat {
    /// How keys are formed.
    pub key: String,
    /// Inputs.
    pub inputs: Vec<Input>,
    /// Labels.
    pub labels: Vec<Label>,
    /// RGB shape, height × width × 3 (with a camera input).
    pub rgb_shape_hwc: Option<[u32; 3]>,
    /// Range image shape, channels × rows × columns (with a range input).
    pub range_shape: Option<[usize; 3]>,
    /// WebDataset members by extension, described.
    pub tar_members: BTreeMap<String, String>,
    /// Parquet columns, described.
    pub parquet_columns: String,
    /// The steering convention.
    pub steering: String,
    /// Environment classes, in index order (with environment labels).
    pub classes: Option<Vec<String>>,
}

/// A shard file as the manifest lists it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ShardEntry {
    /// File name, relative to the dataset directory.
    pub path: String,
    /// The format's name (`webdataset`, `parquet`).
    pub format: String,
    /// Split.
    pub split: String,
    /// Samples in the shard.
    pub samples: u64,
    /// File size.
    pub bytes: u64,
    /// sha256 of the file.
    pub sha256: String,
    /// First sample key.
    pub first_key: String,
    /// Last sample key.
    pub last_key: String,
}

/// `index.parquet`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SampleIndex {
    /// File name.
    pub path: String,
    /// Size.
    pub bytes: u64,
    /// sha256.
    pub sha256: String,
    /// Its columns, described.
    pub columns: String,
}

/// Normalisation statistics.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Normalisation {
    /// The split they are computed on.
    pub split: String,
    /// How, in words.
    pub rule: String,
    /// Per channel.
    pub channels: BTreeMap<String, ChannelStats>,
}

/// One channel's moments.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ChannelStats {
    /// Values counted.
    pub count: u64,
    /// Mean (null when empty).
    pub mean: Option<f64>,
    /// Population standard deviation (null when empty).
    pub std: Option<f64>,
    /// Smallest (null when empty).
    pub min: Option<f64>,
    /// Largest (null when empty).
    pub max: Option<f64>,
}

/// Balance before and after rebalancing.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BalanceReport {
    /// |steering| below this is `straight`.
    pub threshold: f64,
    /// Per split, before.
    pub before_rebalancing: BTreeMap<String, Balance>,
    /// Per split, after.
    pub after: BTreeMap<String, Balance>,
    /// The rule applied.
    pub rebalance: Rebalance,
    /// The environment classes' balance of the training split, when one was asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class_balance: Option<ClassBalance>,
}

/// How the training split's environment classes were balanced.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ClassBalance {
    /// The split balanced.
    pub split: String,
    /// `[dataset.environment] rebalance`.
    pub rebalance: Rebalance,
    /// `[dataset.environment] max_ratio`.
    pub max_ratio: f64,
    /// `[dataset.environment] max_per_class` (0: none).
    pub max_per_class: u64,
    /// Samples kept of each class at most.
    pub cap: u64,
    /// How the kept samples were chosen, reproducibly.
    pub rule: String,
}

/// Camera − LiDAR skew, ms.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Skew {
    /// Pairs.
    pub count: u64,
    /// Mean.
    pub mean_ms: f64,
    /// Population standard deviation.
    pub std_ms: f64,
    /// Smallest.
    pub min_ms: f64,
    /// Median.
    pub p50_ms: f64,
    /// 90th percentile.
    pub p90_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
    /// |skew| in 5 ms bins (`000-005`, ...).
    pub abs_histogram_ms: BTreeMap<String, u64>,
}

/// The seeded failure schedule.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FailureSchedule {
    /// The split it applies to.
    pub split: String,
    /// Share of samples corrupted per epoch.
    pub fraction: f64,
    /// Share of those with the camera zeroed.
    pub camera_share: f64,
    /// Epochs listed.
    pub epochs: u32,
    /// Seed.
    pub seed: u64,
    /// The rule, in words precise enough to reimplement.
    pub rule: String,
    /// Per epoch: corruption name → samples.
    pub per_epoch: Vec<BTreeMap<String, u64>>,
}

/// An evaluation variant.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EvaluationVariant {
    /// Name.
    pub name: String,
    /// Inputs set to 0.
    pub zero: Vec<String>,
    /// What it simulates.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub meaning: Option<String>,
}

/// `stats.json`: the manifest's statistics, for tools that need only those.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DatasetStats {
    /// Always [`STATS_SCHEMA`].
    pub schema: String,
    /// The dataset's inputs hash.
    pub inputs_hash: String,
    /// As in the manifest.
    pub normalisation: Normalisation,
    /// As in the manifest.
    pub skew: Option<Skew>,
    /// As in the manifest.
    pub balance: BalanceReport,
    /// As in the manifest.
    pub dropped: BTreeMap<String, u64>,
    /// As in the manifest.
    pub splits: BTreeMap<String, SplitEntry>,
}

impl DatasetManifest {
    /// The statistics part, as `stats.json` holds it.
    pub fn stats(&self) -> DatasetStats {
        DatasetStats {
            schema: STATS_SCHEMA.into(),
            inputs_hash: self.inputs_hash.clone(),
            normalisation: self.normalisation.clone(),
            skew: self.skew.clone(),
            balance: self.balance.clone(),
            dropped: self.dropped.clone(),
            splits: self.splits.clone(),
        }
    }

    /// Reads `dir/manifest.json`, checking the schema.
    pub fn read(dir: &Path) -> Result<Self, ManifestError> {
        let path = dir.join("manifest.json");
        let bytes = std::fs::read(&path).map_err(|source| ManifestError::Io {
            path: path.clone(),
            source,
        })?;
        Self::parse(&bytes).map_err(|detail| ManifestError::Invalid { path, detail })
    }

    /// Parses manifest bytes: the schema first (so another tool's file is named as such),
    /// then the fields.
    pub fn parse(bytes: &[u8]) -> Result<Self, String> {
        let v: Value = serde_json::from_slice(bytes).map_err(|e| e.to_string())?;
        if v["schema"] != DATASET_SCHEMA {
            return Err(format!(
                "schema is {}, expected \"{DATASET_SCHEMA}\"",
                v["schema"]
            ));
        }
        serde_json::from_value(v).map_err(|e| e.to_string())
    }
}

/// Writes any of these as the files hold them: sorted keys, two-space indent, a final newline.
pub fn to_bytes<T: Serialize>(v: &T) -> Vec<u8> {
    let v = serde_json::to_value(v).expect("manifest types serialise");
    let mut bytes = serde_json::to_vec_pretty(&v).expect("json");
    bytes.push(b'\n');
    bytes
}

/// A manifest that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// Not readable.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not a dataset manifest of this schema.
    #[error("{}: {detail}", path.display())]
    Invalid {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        detail: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recipe_round_trips_through_the_manifest() {
        let cfg = DatasetConfig::default();
        let v = serde_json::to_value(&cfg).unwrap();
        let back: DatasetConfig = serde_json::from_value(v).unwrap();
        assert_eq!(back, cfg);
    }

    #[test]
    fn another_schema_is_named() {
        let e = DatasetManifest::parse(br#"{"schema": "ugvdata/release/1"}"#).unwrap_err();
        assert_eq!(
            e,
            r#"schema is "ugvdata/release/1", expected "ugvdata/dataset/1""#
        );
        let e = DatasetManifest::parse(br#"{"schema": "ugvdata/dataset/1"}"#).unwrap_err();
        assert!(e.contains("missing field"), "{e}");
    }
}
