//! `ugvdata build-dataset`: drive stores → aligned, labelled, normalised, sharded datasets.
//!
//! Two passes per drive. The plan pass reads only index columns (and assembles LiDAR scans
//! to learn their times and completeness): it picks each sample's camera frame, steering
//! value and class, and counts every dropped sample by reason. Rebalancing and the failure
//! schedule need the whole training split, so they run between the passes. The write pass
//! decodes only the frames that made it into a sample, in parallel batches whose results
//! are written in sample order, so output is byte-identical on any thread count. Everything
//! is written to a temporary directory that is renamed into place when complete.

pub mod camera;
/// The `[dataset]` section (defined with the other configs, which odometry reads too).
pub use crate::config::dataset as config;
pub mod schedule;
pub mod shards;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;
use serde_json::{json, Value};
use ugv_algo::align::{choose, Miss};
use ugv_algo::stats::Moments;
use ugv_formats::write::npy::npy_f32;

use crate::config::{ConfigError, PipelineConfig, Role};
use crate::dataset_manifest::{
    self, Balance, BalanceReport, ChannelStats, DatasetManifest, DriveEntry, EvaluationVariant,
    FailureSchedule, Normalisation, PipelineEntry, SampleFormat, SampleIndex, Skew, SourceEntry,
    SplitEntry, Tool,
};
use crate::output::{OutputError, OutputKind, Staging};
use crate::shared::labels::{self, Intervals, Regions, Steering, Track, STEERING_CLASSES};
use crate::shared::{scans, DataError};
use crate::store::kind::Kind;
use crate::store::reader::{Drive, StoreError};
use camera::CameraIndex;
use config::{
    DatasetConfig, EnvironmentSource, Input, JpegScaling, Label, RangeFormat, Rebalance, SplitBy,
    Trigger,
};
use schedule::Corruption;
use shards::{FormatSet, ParquetRow, SampleRecord, ShardEntry, SplitShards};

/// Schema id of `manifest.json`.
pub use crate::dataset_manifest::DATASET_SCHEMA;
/// Samples decoded per parallel batch.
const BATCH: usize = 16;

/// What can stop a build.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The pipeline file is unusable.
    #[error(transparent)]
    Pipeline(#[from] ConfigError),
    /// A `[dataset]` value is invalid (the message names the key and what is allowed).
    #[error("{0}")]
    Config(String),
    /// A drive lacks a stream the recipe needs.
    #[error("{path}: no `{role}` stream, which {needed}; the drive has: {have}")]
    MissingRole {
        /// The drive store directory.
        path: PathBuf,
        /// The stream role looked for (`camera`, `lidar`, `steering`, `ground_truth`).
        role: String,
        /// What in the recipe needs it, phrased to follow "which" in the message.
        needed: String,
        /// The drive's streams as `name (topic)`, comma-separated.
        have: String,
    },
    /// The drive store could not be read.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A camera frame could not be decoded.
    #[error("{path}: camera frame {frame} (table row {row}): {detail}")]
    Frame {
        /// The drive store directory.
        path: PathBuf,
        /// Position of the frame among all of the stream's frames sorted by time.
        frame: usize,
        /// Row of the frame in the camera stream's table.
        row: usize,
        /// The decoder's error message.
        detail: String,
    },
    /// File system trouble.
    #[error("{path}: {source}")]
    Io {
        /// File or directory the operation was on.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Writing a Parquet shard failed.
    #[error("{path}: parquet: {detail}")]
    Parquet {
        /// The Parquet file being written (a shard or the sample index).
        path: PathBuf,
        /// Polars' error message.
        detail: String,
    },
    /// No sample survived.
    #[error("no samples: {0}")]
    Empty(String),
    /// The output exists, built from other inputs.
    #[error("{0}: already exists and was built from other inputs or settings (use --force to replace it)")]
    Exists(PathBuf),
    /// The output cannot be written (busy, not replaceable, not a directory).
    #[error(transparent)]
    Output(OutputError),
    /// A drive cannot serve this recipe, or its labels or scans cannot be read.
    #[error(transparent)]
    Data(#[from] DataError),
}

impl From<OutputError> for BuildError {
    fn from(e: OutputError) -> Self {
        match e {
            OutputError::Exists(p) => BuildError::Exists(p),
            e => BuildError::Output(e),
        }
    }
}

/// A dataset, recognised by its `manifest.json`.
pub const OUTPUT: OutputKind = OutputKind {
    command: "build-dataset",
    manifest: "manifest.json",
    recognise: is_dataset_manifest,
};

fn is_dataset_manifest(v: &Value) -> bool {
    v["schema"] == DATASET_SCHEMA
}

impl From<crate::store::blob::BlobError> for BuildError {
    fn from(e: crate::store::blob::BlobError) -> Self {
        BuildError::Store(StoreError::Blob(e))
    }
}

pub use crate::shared::DriveSpec;

/// A build.
#[derive(Debug, Clone)]
pub struct BuildRequest {
    /// The pipeline file.
    pub pipeline: PathBuf,
    /// Drives.
    pub drives: Vec<DriveSpec>,
    /// Dataset directory.
    pub out: PathBuf,
    /// Shard formats.
    pub format: FormatSet,
    /// Label file (GeoJSON regions or CSV intervals), overriding the config's.
    pub labels: Option<PathBuf>,
    /// Replace an existing dataset.
    pub force: bool,
    /// Show a progress bar.
    pub progress: bool,
}

/// The `--json` summary.
#[derive(Debug, Clone, Serialize)]
pub struct BuildOutcome {
    /// Dataset directory.
    pub out: String,
    /// True when the existing dataset was up to date and nothing was written.
    pub up_to_date: bool,
    /// Samples written.
    pub samples: u64,
    /// Samples per split.
    pub splits: BTreeMap<String, u64>,
    /// Dropped samples by reason.
    pub dropped: BTreeMap<String, u64>,
    /// Shards written.
    pub shards: Vec<ShardSummary>,
    /// The manifest's `inputs_hash`.
    pub inputs_hash: String,
}

/// One shard in the summary.
#[derive(Debug, Clone, Serialize)]
pub struct ShardSummary {
    /// File name in the dataset directory.
    pub path: String,
    /// Samples.
    pub samples: u64,
    /// sha256 of the file.
    pub sha256: String,
}

struct DriveCtx {
    drive: Drive,
    name: String,
    route: Option<String>,
    split: String,
    lidar: Option<String>,
    camera: Option<(String, CameraIndex)>,
    steering: Option<Steering>,
    track: Option<Track>,
    drive_json_sha256: String,
    scans_seen: u64,
    lidar_model: Option<String>,
}

/// One planned sample. Kept small and free of heap allocations: the plan is the only part
/// of a build that grows with the drive (72 bytes a sample instead of ~220 plus two
/// allocations), which keeps peak memory flat between a 10- and a 60-minute drive.
/// (`cam` and `class` as u32: 4 billion frames or classes are beyond any drive.)
#[derive(Debug, Clone)]
struct Planned {
    drive: u32,
    /// LiDAR trigger: `seq` is the scan number and the time the scan's.
    lidar: bool,
    /// Scan number (LiDAR trigger) or frame number (camera trigger): the key's number.
    seq: u64,
    time_ns: i64,
    /// The camera frame, an index into the drive's [`CameraIndex`].
    cam: Option<u32>,
    steering: Option<f64>,
    class: Option<u32>,
    corruption: Corruptions,
}

impl Planned {
    /// Index of the sample's drive.
    fn di(&self) -> usize {
        self.drive as usize
    }

    /// The sample key, `{drive}-{number:06}`.
    fn key(&self, ctxs: &[DriveCtx]) -> String {
        self.key_in(&ctxs[self.di()])
    }

    /// The same, given the sample's drive.
    fn key_in(&self, ctx: &DriveCtx) -> String {
        format!("{}-{:06}", ctx.name, self.seq)
    }

    fn cam(&self) -> Option<usize> {
        self.cam.map(|c| c as usize)
    }

    /// The LiDAR scan.
    fn scan(&self) -> Option<u64> {
        self.lidar.then_some(self.seq)
    }

    /// Camera time − scan time (LiDAR trigger with a camera).
    fn skew_ns(&self, ctx: &DriveCtx) -> Option<i64> {
        match (self.lidar, self.cam(), &ctx.camera) {
            (true, Some(c), Some((_, idx))) => Some(idx.times[c] - self.time_ns),
            _ => None,
        }
    }

    fn class(&self) -> Option<usize> {
        self.class.map(|c| c as usize)
    }
}

/// A sample's corruption per epoch: two bits an epoch inline up to 32 epochs, else boxed.
#[derive(Debug, Clone, Default)]
enum Corruptions {
    #[default]
    Empty,
    Packed {
        bits: u64,
        len: u8,
    },
    // A thin pointer keeps the enum at 16 bytes; a bare Vec (24) or Box<[_]> (16 + tag) would not.
    #[allow(clippy::box_collection)]
    Boxed(Box<Vec<Corruption>>),
}

impl Corruptions {
    const INLINE: usize = 32;

    fn code(c: Corruption) -> u64 {
        match c {
            Corruption::None => 0,
            Corruption::Camera => 1,
            Corruption::Lidar => 2,
        }
    }

    fn push(&mut self, c: Corruption) {
        *self = match std::mem::take(self) {
            Corruptions::Empty => Corruptions::Packed {
                bits: Self::code(c),
                len: 1,
            },
            Corruptions::Packed { bits, len } if (len as usize) < Self::INLINE => {
                Corruptions::Packed {
                    bits: bits | Self::code(c) << (2 * len as u64),
                    len: len + 1,
                }
            }
            other => {
                let mut v: Vec<Corruption> = other.iter().collect();
                v.push(c);
                Corruptions::Boxed(Box::new(v))
            }
        };
    }

    fn len(&self) -> usize {
        match self {
            Corruptions::Empty => 0,
            Corruptions::Packed { len, .. } => *len as usize,
            Corruptions::Boxed(b) => b.len(),
        }
    }

    fn get(&self, e: usize) -> Corruption {
        match self {
            Corruptions::Packed { bits, len } if e < *len as usize => match (bits >> (2 * e)) & 3 {
                0 => Corruption::None,
                1 => Corruption::Camera,
                _ => Corruption::Lidar,
            },
            Corruptions::Boxed(b) => b[e],
            _ => panic!("epoch {e} of {} scheduled", self.len()),
        }
    }

    fn iter(&self) -> impl Iterator<Item = Corruption> + '_ {
        (0..self.len()).map(|e| self.get(e))
    }
}

/// Drop counters by reason, in a fixed order of names.
#[derive(Default)]
struct Drops(BTreeMap<String, u64>);

impl Drops {
    fn add(&mut self, reason: &str) {
        *self.0.entry(reason.to_string()).or_default() += 1;
    }
}

/// Characters of a drive name kept in sample keys (WebDataset splits keys at the first dot).
fn key_safe(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> BuildError + '_ {
    move |source| BuildError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn pick_stream(
    drive: &Drive,
    role: Role,
    named: Option<&str>,
    needed: &str,
    prefer_kind: Option<Kind>,
) -> Result<String, BuildError> {
    if let Some(n) = named {
        return match drive.manifest.streams.get(n) {
            Some(s) if s.rows > 0 => Ok(n.to_string()),
            _ => Err(BuildError::Data(DataError::Drive {
                path: drive.dir.clone(),
                detail: format!(
                    "no stream `{n}` with rows (streams: {})",
                    drive
                        .manifest
                        .streams
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            })),
        };
    }
    let found = drive.streams_with_role(role);
    if let Some(k) = prefer_kind {
        if let Some((n, _)) = found.iter().find(|(_, s)| s.kind == k) {
            return Ok(n.to_string());
        }
    }
    match found.first() {
        Some((n, _)) => Ok(n.to_string()),
        None => Err(BuildError::MissingRole {
            path: drive.dir.clone(),
            role: role.name().into(),
            needed: needed.into(),
            have: drive
                .manifest
                .streams
                .iter()
                .map(|(n, s)| format!("{n} ({})", s.topic))
                .collect::<Vec<_>>()
                .join(", "),
        }),
    }
}

enum LabelSource {
    None,
    Regions(Regions),
    Intervals(Intervals),
}

impl LabelSource {
    fn sha256(&self) -> Option<&str> {
        match self {
            LabelSource::None => None,
            LabelSource::Regions(r) => Some(&r.sha256),
            LabelSource::Intervals(i) => Some(&i.sha256),
        }
    }
}

/// Runs a build.
pub fn build(req: &BuildRequest) -> Result<BuildOutcome, BuildError> {
    let pipeline = PipelineConfig::load(&req.pipeline)?;
    let cfg = DatasetConfig::from_value(pipeline.other.get("dataset"))
        .map_err(|d| BuildError::Config(format!("{}: {d}", req.pipeline.display())))?;
    if req.drives.is_empty() {
        return Err(BuildError::Config(
            "no drives given (--drives DIR[@ROUTE]...)".into(),
        ));
    }
    let label_source = if cfg.labels.contains(&Label::Environment) {
        let path = labels::label_path(req.labels.as_deref(), cfg.environment.path.as_deref(), &req.pipeline)
            .ok_or_else(|| BuildError::Config(format!(
                "{}: [dataset.environment] path: environment labels need a GeoJSON or CSV file (set path, or pass --labels FILE)",
                req.pipeline.display()
            )))?;
        match cfg.environment.source {
            EnvironmentSource::Geojson => {
                LabelSource::Regions(Regions::load(&path, &cfg.environment)?)
            }
            EnvironmentSource::Csv => {
                LabelSource::Intervals(Intervals::load(&path, &cfg.environment)?)
            }
        }
    } else {
        LabelSource::None
    };

    let mut ctxs = open_drives(req, &cfg, &label_source)?;
    let inputs_hash = inputs_hash(&cfg, &ctxs, &label_source, req.format);
    if !req.force && req.out.is_dir() {
        if let Some(o) = up_to_date(&req.out, &inputs_hash) {
            return Ok(o);
        }
    }
    let mut inputs: Vec<PathBuf> = req.drives.iter().map(|d| d.dir.clone()).collect();
    inputs.push(req.pipeline.clone());
    inputs.extend(req.labels.clone());
    let staging = Staging::begin(&req.out, OUTPUT, req.force, &inputs)?;

    // Plan pass.
    let mut drops = Drops::default();
    let mut plan: Vec<Planned> = Vec::new();
    for (i, ctx) in ctxs.iter_mut().enumerate() {
        plan_drive(i, ctx, &cfg, &label_source, &mut drops, &mut plan)?;
    }
    let balance_before = balance(&plan, &ctxs, &cfg);
    rebalance(&mut plan, &ctxs, &cfg, &mut drops);
    // The plan lives through the whole write pass: drop the slack of its doublings, and
    // keep only the camera frames samples use.
    plan.shrink_to_fit();
    for ctx in ctxs.iter_mut() {
        // Labels are in the plan now; their signals are not needed again.
        ctx.steering = None;
        ctx.track = None;
    }
    // A drive's samples are contiguous in the plan (the write pass relies on it too).
    for run in plan.chunk_by_mut(|a, b| a.drive == b.drive) {
        let Some((_, idx)) = ctxs[run[0].di()].camera.as_mut() else {
            continue;
        };
        let mut used: Vec<usize> = run.iter().filter_map(|p| p.cam()).collect();
        used.sort_unstable();
        used.dedup();
        idx.keep_only(&used);
        for p in run.iter_mut() {
            if let Some(c) = p.cam() {
                p.cam = Some(used.binary_search(&c).expect("a used frame is kept") as u32);
            }
        }
    }
    if plan.is_empty() {
        return Err(BuildError::Empty(format!(
            "every candidate sample was dropped ({}); check the alignment and label settings",
            if drops.0.is_empty() {
                "no scans or frames".to_string()
            } else {
                drops
                    .0
                    .iter()
                    .map(|(k, v)| format!("{k}: {v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        )));
    }
    let schedule_applies =
        cfg.inputs.contains(&Input::Camera) && cfg.inputs.contains(&Input::Range);
    if schedule_applies {
        assign_schedule(&mut plan, &ctxs, &cfg);
    }

    let tmp = staging.dir().to_path_buf();
    let outcome = write_all(req, &cfg, &ctxs, &plan, &tmp).and_then(|w| {
        finish(
            req,
            &cfg,
            &pipeline,
            &ctxs,
            &plan,
            w,
            drops,
            balance_before,
            &label_source,
            &inputs_hash,
            &tmp,
            schedule_applies,
        )
    })?;
    staging.publish()?;
    Ok(outcome)
}

fn open_drives(
    req: &BuildRequest,
    cfg: &DatasetConfig,
    label_source: &LabelSource,
) -> Result<Vec<DriveCtx>, BuildError> {
    let mut ctxs = Vec::new();
    for spec in &req.drives {
        let drive = Drive::open(&spec.dir)?;
        let base = spec
            .dir
            .canonicalize()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "drive".into());
        let name = key_safe(&base);
        let split = match cfg.splits.by {
            SplitBy::Drive => cfg.splits.assign.get(&name).or(cfg.splits.assign.get(&base)).cloned(),
            SplitBy::Route => {
                let r = spec.route.as_ref().ok_or_else(|| BuildError::Config(format!(
                    "{}: [dataset.splits] by = \"route\" needs a route tag per drive: --drives {}@ROUTE",
                    spec.dir.display(),
                    spec.dir.display()
                )))?;
                cfg.splits.assign.get(r).cloned()
            }
        }
        .or_else(|| (!cfg.splits.default.is_empty()).then(|| cfg.splits.default.clone()))
        .ok_or_else(|| BuildError::Config(format!(
            "{}: [dataset.splits] assign has no split for this drive ({}) and default is empty",
            spec.dir.display(),
            match cfg.splits.by {
                SplitBy::Drive => format!("drive `{name}`"),
                SplitBy::Route => format!("route `{}`", spec.route.as_deref().unwrap_or("")),
            }
        )))?;
        let dj = drive.dir.join("drive.json");
        let drive_json_sha256 = crate::hash::sha256_file(&dj).map_err(io_err(&dj))?.1;
        let lidar = (cfg.trigger == Trigger::Lidar || cfg.inputs.contains(&Input::Range))
            .then(|| {
                pick_stream(
                    &drive,
                    Role::Lidar,
                    cfg.lidar.stream.as_deref(),
                    "LiDAR-triggered samples and range images need",
                    None,
                )
            })
            .transpose()?;
        let camera = if cfg.inputs.contains(&Input::Camera) {
            let n = pick_stream(
                &drive,
                Role::Camera,
                cfg.camera.stream.as_deref(),
                "the camera input needs",
                Some(Kind::CompressedImage),
            )?;
            let idx = CameraIndex::load(&drive, &drive.manifest.streams[&n], cfg.camera.clock)?;
            Some((n, idx))
        } else {
            None
        };
        let steering = if cfg.labels.contains(&Label::Steering) {
            let n = pick_stream(
                &drive,
                Role::Steering,
                cfg.steering.stream.as_deref(),
                "steering labels need",
                None,
            )?;
            Some(Steering::load(
                &drive,
                &drive.manifest.streams[&n],
                &cfg.steering,
            )?)
        } else {
            None
        };
        let track = if matches!(label_source, LabelSource::Regions(_)) {
            let n = pick_stream(
                &drive,
                Role::GroundTruth,
                cfg.environment.stream.as_deref(),
                "region labels (point-in-polygon of the ground-truth pose) need",
                None,
            )?;
            Some(Track::load(
                &drive,
                &drive.manifest.streams[&n],
                &cfg.environment,
            )?)
        } else {
            None
        };
        ctxs.push(DriveCtx {
            drive,
            name,
            route: spec.route.clone(),
            split,
            lidar,
            camera,
            steering,
            track,
            drive_json_sha256,
            scans_seen: 0,
            lidar_model: None,
        });
    }
    ctxs.sort_by(|a, b| a.name.cmp(&b.name));
    for w in ctxs.windows(2) {
        if w[0].name == w[1].name {
            return Err(BuildError::Config(format!(
                "two drives are named `{}` ({} and {}): sample keys would collide; rename one directory",
                w[0].name,
                w[0].drive.dir.display(),
                w[1].drive.dir.display()
            )));
        }
    }
    Ok(ctxs)
}

fn inputs_hash(
    cfg: &DatasetConfig,
    ctxs: &[DriveCtx],
    labels: &LabelSource,
    format: FormatSet,
) -> String {
    let v = json!({
        "tool": env!("CARGO_PKG_VERSION"),
        "config": cfg,
        "format": format,
        "labels_sha256": labels.sha256(),
        "drives": ctxs.iter().map(|c| json!({"name": c.name, "route": c.route, "drive_json_sha256": c.drive_json_sha256})).collect::<Vec<_>>(),
        "jpeg_decoder": jpeg_decoder(cfg),
    });
    schedule::rank_hash(&v.to_string())
}

/// The JPEG decoder whose pixels the dataset holds: part of the inputs hash and the manifest,
/// since another JPEG library could round the reduced IDCT differently.
fn jpeg_decoder(cfg: &DatasetConfig) -> String {
    match cfg.camera.jpeg_scaling {
        JpegScaling::None => "zune-jpeg 0.5 (full size) + Pillow-exact BILINEAR".into(),
        JpegScaling::Dct => format!(
            "{} (DCT-scaled, Pillow draft rule) + Pillow-exact BILINEAR",
            ugv_jpeg::LIBRARY
        ),
    }
}

fn up_to_date(out: &Path, inputs_hash: &str) -> Option<BuildOutcome> {
    let m = DatasetManifest::read(out).ok()?;
    if m.inputs_hash != inputs_hash {
        return None;
    }
    // Every shard must still be there with its size; `ugvdata verify` checks the hashes.
    for s in &m.shards {
        if std::fs::metadata(out.join(&s.path)).ok()?.len() != s.bytes {
            return None;
        }
    }
    Some(BuildOutcome {
        out: out.display().to_string(),
        up_to_date: true,
        samples: m.samples,
        splits: m
            .splits
            .iter()
            .map(|(k, v)| (k.clone(), v.samples))
            .collect(),
        dropped: m.dropped.clone(),
        shards: m
            .shards
            .iter()
            .map(|s| ShardSummary {
                path: s.path.clone(),
                samples: s.samples,
                sha256: s.sha256.clone(),
            })
            .collect(),
        inputs_hash: inputs_hash.to_string(),
    })
}

fn label_sample(
    ctx: &DriveCtx,
    labels: &LabelSource,
    t: i64,
    drops: &mut Drops,
) -> Option<(Option<f64>, Option<usize>)> {
    let steering = match &ctx.steering {
        Some(s) => match s.at(t) {
            Ok(v) => Some(v),
            Err(Miss::NoSample) => {
                drops.add("no_steering");
                return None;
            }
            Err(Miss::Stale) => {
                drops.add("stale_steering");
                return None;
            }
        },
        None => None,
    };
    let class = match labels {
        LabelSource::None => None,
        LabelSource::Regions(r) => {
            let Some((x, y)) = ctx.track.as_ref().and_then(|tr| tr.at(t)) else {
                drops.add("no_pose");
                return None;
            };
            match r.class_at(x, y) {
                Some(c) => Some(c),
                None => {
                    drops.add("unlabelled");
                    return None;
                }
            }
        }
        LabelSource::Intervals(iv) => match iv.class_at(&ctx.name, t) {
            Some(c) => Some(c),
            None => {
                drops.add("unlabelled");
                return None;
            }
        },
    };
    Some((steering, class))
}

fn plan_drive(
    di: usize,
    ctx: &mut DriveCtx,
    cfg: &DatasetConfig,
    labels: &LabelSource,
    drops: &mut Drops,
    plan: &mut Vec<Planned>,
) -> Result<(), BuildError> {
    let max_skew = (cfg.camera.max_skew_ms * 1e6).round() as i64;
    match cfg.trigger {
        Trigger::Lidar => {
            let stream =
                &ctx.drive.manifest.streams[ctx.lidar.as_ref().expect("lidar stream picked")];
            let mut src = scans::ScanSource::new(&ctx.drive, stream, &cfg.lidar, false)?;
            // The plan runs alone: give the packets' decompression the other core (1.5 s of
            // one core on the 10-minute peer drive otherwise).
            src.read_ahead()?;
            let mut seen = 0;
            while let Some(item) = src.next_scan()? {
                seen += 1;
                let t = item.time_ns;
                if cfg.lidar.drop_incomplete && !item.scan.meta.complete {
                    drops.add("incomplete_scan");
                    continue;
                }
                let cam = match &ctx.camera {
                    Some((_, idx)) => match choose(&idx.times, t, cfg.camera.policy) {
                        None => {
                            drops.add("no_camera");
                            continue;
                        }
                        Some(i) => {
                            let skew = idx.times[i] - t;
                            if skew.unsigned_abs() > max_skew as u64 {
                                drops.add("camera_skew");
                                continue;
                            }
                            Some(i)
                        }
                    },
                    None => None,
                };
                let Some((steering, class)) = label_sample(ctx, labels, t, drops) else {
                    continue;
                };
                plan.push(Planned {
                    drive: di as u32,
                    lidar: true,
                    seq: item.scan.meta.index,
                    time_ns: t,
                    cam: cam.map(|c| c as u32),
                    steering,
                    class: class.map(|c| c as u32),
                    corruption: Corruptions::Empty,
                });
            }
            ctx.scans_seen = seen;
            ctx.lidar_model = src.model.clone();
        }
        Trigger::Camera => {
            let (_, idx) = ctx.camera.as_ref().expect("camera stream picked");
            let every = (cfg.camera.every_s * 1e9).round() as i64;
            let mut last: Option<i64> = None;
            for (i, &t) in idx.times.iter().enumerate() {
                if last.is_some_and(|l| t - l < every) {
                    continue;
                }
                let Some((steering, class)) = label_sample(ctx, labels, t, drops) else {
                    continue;
                };
                last = Some(t);
                plan.push(Planned {
                    drive: di as u32,
                    lidar: false,
                    seq: i as u64,
                    time_ns: t,
                    cam: Some(i as u32),
                    steering,
                    class: class.map(|c| c as u32),
                    corruption: Corruptions::Empty,
                });
            }
        }
    }
    Ok(())
}

/// Class of a sample for balance: steering class, else environment class.
fn balance_class(p: &Planned, cfg: &DatasetConfig) -> Option<usize> {
    if let Some(s) = p.steering {
        return Some(labels::steering_class(s, cfg.steering.straight_threshold));
    }
    p.class()
}

/// Per split: steering class counts and environment class counts.
fn balance(plan: &[Planned], ctxs: &[DriveCtx], cfg: &DatasetConfig) -> BTreeMap<String, Balance> {
    let mut out: BTreeMap<String, Balance> = BTreeMap::new();
    for p in plan {
        let e = out.entry(ctxs[p.di()].split.clone()).or_default();
        if let Some(s) = p.steering {
            let class =
                STEERING_CLASSES[labels::steering_class(s, cfg.steering.straight_threshold)];
            *e.steering.entry(class.to_string()).or_default() += 1;
        }
        if let Some(c) = p.class() {
            *e.classes
                .entry(cfg.environment.classes[c].clone())
                .or_default() += 1;
        }
    }
    out
}

fn rebalance(plan: &mut Vec<Planned>, ctxs: &[DriveCtx], cfg: &DatasetConfig, drops: &mut Drops) {
    if cfg.steering.rebalance != Rebalance::Downsample || !cfg.labels.contains(&Label::Steering) {
        return;
    }
    let train: Vec<usize> = (0..plan.len())
        .filter(|&i| ctxs[plan[i].di()].split == cfg.splits.train)
        .collect();
    let keys: Vec<String> = train.iter().map(|&i| plan[i].key(ctxs)).collect();
    let classes: Vec<usize> = train
        .iter()
        .map(|&i| balance_class(&plan[i], cfg).unwrap_or(1))
        .collect();
    let mut counts = BTreeMap::<usize, usize>::new();
    for &c in &classes {
        *counts.entry(c).or_default() += 1;
    }
    let Some(&smallest) = counts.values().min() else {
        return;
    };
    let cap = ((smallest as f64) * cfg.steering.max_ratio).floor() as usize;
    let keep = schedule::downsample(&keys, &classes, cfg.seed, cap);
    let mut drop_idx = vec![false; plan.len()];
    for (j, &i) in train.iter().enumerate() {
        if !keep[j] {
            drop_idx[i] = true;
            drops.add("rebalanced");
        }
    }
    let mut i = 0;
    plan.retain(|_| {
        i += 1;
        !drop_idx[i - 1]
    });
}

fn assign_schedule(plan: &mut [Planned], ctxs: &[DriveCtx], cfg: &DatasetConfig) {
    let train: Vec<usize> = (0..plan.len())
        .filter(|&i| ctxs[plan[i].di()].split == cfg.splits.train)
        .collect();
    let keys: Vec<String> = train.iter().map(|&i| plan[i].key(ctxs)).collect();
    for epoch in 0..cfg.failures.epochs {
        let s = schedule::epoch_schedule(
            &keys,
            cfg.seed,
            epoch,
            cfg.failures.fraction,
            cfg.failures.camera_share,
        );
        for (j, &i) in train.iter().enumerate() {
            plan[i].corruption.push(s[j]);
        }
    }
}

/// One sample's work for the parallel part of the write pass.
struct Job<'p> {
    p: &'p Planned,
    jpeg: Option<Vec<u8>>,
    scan: Option<(
        ugv_algo::lidar::Scan,
        std::sync::Arc<ugv_algo::lidar::RangeImager>,
    )>,
}

fn missing_scan(ctx: &DriveCtx, want: u64) -> BuildError {
    BuildError::Data(DataError::Drive {
        path: ctx.drive.dir.clone(),
        detail: format!(
            "LiDAR scan {want} seen when planning is missing when writing (the drive changed?)"
        ),
    })
}

/// Reads the camera bytes and assembles the scans of a drive's samples, in batches.
fn produce<'p>(
    ctx: &DriveCtx,
    cfg: &DatasetConfig,
    items: &'p [Planned],
    tx: &std::sync::mpsc::SyncSender<Result<Vec<Job<'p>>, BuildError>>,
) -> Result<(), BuildError> {
    let mut cam_blobs = match &ctx.camera {
        Some((n, _)) => Some(ctx.drive.blobs(&ctx.drive.manifest.streams[n])?),
        None => None,
    };
    let mut src = match (&ctx.lidar, cfg.inputs.contains(&Input::Range)) {
        (Some(n), true) => {
            let mut s = scans::ScanSource::new(
                &ctx.drive,
                &ctx.drive.manifest.streams[n],
                &cfg.lidar,
                true,
            )?;
            // Only range images are made of the points: the rear half need not be decoded.
            s.restrict_to_image(&cfg.lidar);
            Some(s)
        }
        _ => None,
    };
    let mut image_cfg: Option<std::sync::Arc<ugv_algo::lidar::RangeImager>> = None;
    for chunk in items.chunks(BATCH) {
        let mut jobs = Vec::with_capacity(chunk.len());
        for p in chunk {
            let jpeg = match (p.cam(), &ctx.camera, cam_blobs.as_mut()) {
                (Some(ci), Some((_, idx)), Some(b)) => Some(b.get(idx.blobs[ci])?.to_vec()),
                _ => None,
            };
            let mut scan = None;
            if let (Some(src), Some(want)) = (src.as_mut(), p.scan()) {
                let item = loop {
                    let item = src.next_scan()?.ok_or_else(|| missing_scan(ctx, want))?;
                    match item.scan.meta.index.cmp(&want) {
                        std::cmp::Ordering::Less => continue,
                        std::cmp::Ordering::Equal => break item,
                        std::cmp::Ordering::Greater => return Err(missing_scan(ctx, want)),
                    }
                };
                if image_cfg.is_none() {
                    let elev = src.ring_elevations_deg().expect("a scan came out");
                    image_cfg = Some(std::sync::Arc::new(scans::image_config(&cfg.lidar, elev)?));
                }
                scan = Some((item.scan, image_cfg.clone().expect("set above")));
            }
            jobs.push(Job { p, jpeg, scan });
        }
        if tx.send(Ok(jobs)).is_err() {
            // The consumer stopped on an error of its own.
            return Ok(());
        }
    }
    Ok(())
}

struct Made {
    rec: SampleRecord,
    moments: Vec<Moments>,
    range_shape: Option<[usize; 3]>,
}

/// The `.json` member of a sample.
#[derive(Serialize)]
struct SampleJson<'a> {
    key: &'a str,
    drive: &'a str,
    route: Option<&'a str>,
    split: &'a str,
    time_ns: i64,
    lidar_time_ns: Option<i64>,
    lidar_scan: Option<u64>,
    lidar_points: Option<usize>,
    camera_time_ns: Option<i64>,
    camera_frame: Option<usize>,
    skew_ms: Option<f64>,
    steering: Option<f64>,
    steering_class: Option<&'a str>,
    class: Option<&'a str>,
    class_index: Option<usize>,
    corruption: Vec<&'static str>,
}

struct Written {
    shards: Vec<ShardEntry>,
    channels: Vec<(String, Moments)>,
    skews: Vec<i64>,
    range_shape: Option<[usize; 3]>,
}

/// One sample's members and statistics; `rows` also fills the Parquet row's pixel columns.
fn make(
    job: &Job,
    ctx: &DriveCtx,
    cfg: &DatasetConfig,
    train: bool,
    rows: bool,
) -> Result<Made, BuildError> {
    let p = job.p;
    let key = p.key_in(ctx);
    let mut members: Vec<(&'static str, Vec<u8>)> = Vec::new();
    let mut moments = Vec::new();
    let mut row = ParquetRow {
        key: key.clone(),
        drive: ctx.name.clone(),
        route: ctx.route.clone(),
        lidar_time_ns: p.scan().map(|_| p.time_ns),
        lidar_scan: p.scan().map(|s| s as i64),
        camera_time_ns: None,
        camera_frame: None,
        skew_ns: p.skew_ns(ctx),
        steering: p.steering,
        steering_class: p.steering.map(|s| {
            STEERING_CLASSES[labels::steering_class(s, cfg.steering.straight_threshold)].to_string()
        }),
        class: p.class().map(|c| cfg.environment.classes[c].clone()),
        class_index: p.class().map(|c| c as i64),
        corruption: p.corruption.iter().map(|c| c.name().to_string()).collect(),
        rgb: None,
        range: None,
    };
    let mut camera_frame = None;
    let mut range_shape = None;
    let mut camera_time = None;
    if let (Some(ci), Some(bytes), Some((_, idx))) = (p.cam(), &job.jpeg, &ctx.camera) {
        let (w, h) = (cfg.camera.width, cfg.camera.height);
        let px = camera::prepare(bytes, idx.kind(ci), w, h, cfg.camera.jpeg_scaling).map_err(
            |detail| BuildError::Frame {
                path: ctx.drive.dir.clone(),
                frame: idx.frame(ci),
                row: idx.rows[ci] as usize,
                detail,
            },
        )?;
        if train {
            moments.extend(Moments::of_u8_channels(&px, 3));
        }
        members.push(("rgb.png", camera::png_rgb(&px, w, h)));
        camera_frame = Some(idx.rows[ci] as usize);
        camera_time = Some(idx.times[ci]);
        if rows {
            row.rgb = Some(px);
        }
    }
    row.camera_time_ns = camera_time;
    row.camera_frame = camera_frame.map(|f| f as i64);
    let range = match &job.scan {
        Some((scan, ic)) => Some(scans::range_image(scan, ic)?),
        None => None,
    };
    if let Some(img) = &range {
        if train {
            moments.push(Moments::of(
                img.range_m.iter().filter(|&&r| r > 0.0).map(|&r| r as f64),
            ));
            if cfg.lidar.intensity {
                moments.push(Moments::of(
                    img.range_m
                        .iter()
                        .zip(&img.intensity)
                        .filter(|(r, _)| **r > 0.0)
                        .map(|(_, &i)| i as f64),
                ));
            }
        }
        let mut vals = img.range_m.clone();
        let channels = if cfg.lidar.intensity {
            vals.extend_from_slice(&img.intensity);
            2
        } else {
            1
        };
        let shape = [channels, img.rows, img.columns];
        let npy = npy_f32(&shape, &vals);
        let hdr = npy.len() - vals.len() * 4;
        range_shape = Some(shape);
        if rows {
            row.range = Some(npy[hdr..].to_vec());
        }
        match cfg.lidar.range_format {
            RangeFormat::Npy => members.push(("range.npy", npy)),
            RangeFormat::Png16 => {
                members.push((
                    "range.png",
                    camera::png_gray16(&img.to_u16(), img.columns as u32, img.rows as u32),
                ));
                if cfg.lidar.intensity {
                    let iv: Vec<u16> = img
                        .intensity
                        .iter()
                        .map(|&i| i.round().clamp(0.0, 65535.0) as u16)
                        .collect();
                    members.push((
                        "intensity.png",
                        camera::png_gray16(&iv, img.columns as u32, img.rows as u32),
                    ));
                }
            }
        }
    }
    let sj = SampleJson {
        key: &key,
        drive: &ctx.name,
        route: ctx.route.as_deref(),
        split: &ctx.split,
        time_ns: p.time_ns,
        lidar_time_ns: p.scan().map(|_| p.time_ns),
        lidar_scan: p.scan(),
        lidar_points: job.scan.as_ref().map(|(s, _)| s.meta.points),
        camera_time_ns: camera_time,
        camera_frame,
        skew_ms: p.skew_ns(ctx).map(|s| s as f64 / 1e6),
        steering: p.steering,
        steering_class: p
            .steering
            .map(|s| STEERING_CLASSES[labels::steering_class(s, cfg.steering.straight_threshold)]),
        class: p.class().map(|c| cfg.environment.classes[c].as_str()),
        class_index: p.class(),
        corruption: p.corruption.iter().map(|c| c.name()).collect(),
    };
    let mut js = serde_json::to_vec(&sj).expect("sample json");
    js.push(b'\n');
    members.push(("json", js));
    Ok(Made {
        rec: SampleRecord { key, members, row },
        moments,
        range_shape,
    })
}

fn write_all(
    req: &BuildRequest,
    cfg: &DatasetConfig,
    ctxs: &[DriveCtx],
    plan: &[Planned],
    tmp: &Path,
) -> Result<Written, BuildError> {
    let bar = if req.progress {
        indicatif::ProgressBar::new(plan.len() as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} build-dataset [{bar:30}] {pos}/{len} samples {per_sec} eta {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        )
    } else {
        indicatif::ProgressBar::hidden()
    };
    let target = (cfg.shards.target_mb * 1e6) as u64;
    let mut skews = Vec::new();
    // Three stages run at once: a producer thread per drive reads frames and assembles scans,
    // the rayon workers turn a batch into samples, and a writer thread appends the previous
    // batch to the shards (tar, Parquet, sha256) in sample order, so the output does not
    // depend on the thread count.
    let (splits, channels, range_shape) = std::thread::scope(|scope| {
        let (wtx, wrx) = std::sync::mpsc::sync_channel::<(usize, Vec<Made>)>(1);
        let bar_w = bar.clone();
        let writer = scope.spawn(move || -> Result<_, BuildError> {
            let mut splits: BTreeMap<String, SplitShards> = BTreeMap::new();
            let mut channels: Vec<Moments> = Vec::new();
            let mut range_shape = None;
            for (di, made) in wrx {
                let ctx = &ctxs[di];
                let train = ctx.split == cfg.splits.train;
                let shards = splits.entry(ctx.split.clone()).or_insert_with(|| {
                    SplitShards::new(tmp, &ctx.split, req.format, target, cfg.shards.max_samples)
                });
                for m in made {
                    if train {
                        if channels.is_empty() {
                            channels = vec![Moments::default(); m.moments.len()];
                        }
                        for (a, b) in channels.iter_mut().zip(&m.moments) {
                            a.merge(b);
                        }
                    }
                    if m.range_shape.is_some() {
                        range_shape = m.range_shape;
                    }
                    shards.push(m.rec)?;
                    bar_w.inc(1);
                }
            }
            Ok((splits, channels, range_shape))
        });
        let mut failed: Option<BuildError> = None;
        let mut start = 0;
        'drives: while start < plan.len() {
            let di = plan[start].di();
            let end = start + plan[start..].iter().take_while(|p| p.di() == di).count();
            let ctx = &ctxs[di];
            let items = &plan[start..end];
            let train = ctx.split == cfg.splits.train;
            let rows = req.format.needs_row();
            let r = std::thread::scope(|inner| -> Result<bool, BuildError> {
                let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Vec<Job>, BuildError>>(1);
                inner.spawn(move || {
                    if let Err(e) = produce(ctx, cfg, items, &tx) {
                        let _ = tx.send(Err(e));
                    }
                });
                for batch in rx {
                    let jobs = batch?;
                    let made: Result<Vec<Made>, BuildError> = jobs
                        .par_iter()
                        .map(|j| make(j, ctx, cfg, train, rows))
                        .collect();
                    drop(jobs);
                    if wtx.send((di, made?)).is_err() {
                        // The writer stopped on an error; join() below reports it.
                        return Ok(false);
                    }
                }
                Ok(true)
            });
            match r {
                Ok(true) => {}
                Ok(false) => break 'drives,
                Err(e) => {
                    failed = Some(e);
                    break 'drives;
                }
            }
            skews.extend(items.iter().filter_map(|p| p.skew_ns(ctx)));
            start = end;
        }
        drop(wtx);
        let written = writer.join().expect("the shard writer does not panic");
        match (failed, written) {
            (Some(e), _) => Err(e),
            (None, w) => w,
        }
    })?;
    let mut channels = channels;
    let mut all = Vec::new();
    for (_, mut s) in splits {
        s.close()?;
        all.extend(s.done);
    }
    bar.finish_and_clear();
    let mut names = Vec::new();
    if cfg.inputs.contains(&Input::Camera) {
        names.extend(["rgb_r", "rgb_g", "rgb_b"].map(String::from));
    }
    if cfg.inputs.contains(&Input::Range) {
        names.push("range".into());
        if cfg.lidar.intensity {
            names.push("intensity".into());
        }
    }
    if channels.is_empty() {
        channels = vec![Moments::default(); names.len()];
    }
    Ok(Written {
        shards: all,
        channels: names.into_iter().zip(channels).collect(),
        skews,
        range_shape,
    })
}

fn channel_stats(m: &Moments) -> ChannelStats {
    // Non-finite values (an empty channel's std) are written as null, as JSON has no NaN.
    let finite = |v: f64| v.is_finite().then_some(v);
    ChannelStats {
        count: m.count,
        mean: finite(m.mean),
        std: finite(m.std()),
        min: (m.count > 0).then_some(m.min),
        max: (m.count > 0).then_some(m.max),
    }
}

fn skew_stats(skews: &[i64]) -> Option<Skew> {
    if skews.is_empty() {
        return None;
    }
    let mut ms: Vec<f64> = skews.iter().map(|&s| s as f64 / 1e6).collect();
    let m = Moments::of(ms.iter().copied());
    ms.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| ms[(((ms.len() - 1) as f64) * p).round() as usize];
    // Histogram of |skew| in 5 ms bins up to the largest.
    let mut hist: BTreeMap<String, u64> = BTreeMap::new();
    for v in &ms {
        let b = (v.abs() / 5.0).floor() as u64 * 5;
        *hist.entry(format!("{b:03}-{:03}", b + 5)).or_default() += 1;
    }
    Some(Skew {
        count: m.count,
        mean_ms: m.mean,
        std_ms: m.std(),
        min_ms: m.min,
        p50_ms: q(0.5),
        p90_ms: q(0.9),
        p99_ms: q(0.99),
        max_ms: m.max,
        abs_histogram_ms: hist,
    })
}

#[allow(clippy::too_many_arguments)]
fn finish(
    req: &BuildRequest,
    cfg: &DatasetConfig,
    pipeline: &PipelineConfig,
    ctxs: &[DriveCtx],
    plan: &[Planned],
    w: Written,
    drops: Drops,
    balance_before: BTreeMap<String, Balance>,
    labels: &LabelSource,
    inputs_hash: &str,
    tmp: &Path,
    schedule_applies: bool,
) -> Result<BuildOutcome, BuildError> {
    let mut split_counts: BTreeMap<String, u64> = BTreeMap::new();
    for p in plan {
        *split_counts.entry(ctxs[p.di()].split.clone()).or_default() += 1;
    }
    let balance_after = balance(plan, ctxs, cfg);
    let channels = w
        .channels
        .iter()
        .map(|(n, m)| (n.clone(), channel_stats(m)))
        .collect();
    let normalisation = Normalisation {
        split: cfg.splits.train.clone(),
        rule: "per channel over every training sample after resizing: rgb_* over all pixels in 0–255 units of the uint8 image; range (and intensity) over cells with a return (range > 0); population std (numpy ddof=0); computed per sample and merged with the parallel-variance formula".into(),
        channels,
    };
    // Index of samples (the manifest's per-sample record), as Parquet beside the shards.
    let index_path = tmp.join("index.parquet");
    let (index_bytes, index_sha) = write_index(&index_path, plan, ctxs, &w.shards)?;
    let mut per_epoch = Vec::new();
    if schedule_applies {
        for e in 0..cfg.failures.epochs as usize {
            let mut c = BTreeMap::<String, u64>::new();
            for p in plan
                .iter()
                .filter(|p| ctxs[p.di()].split == cfg.splits.train)
            {
                *c.entry(p.corruption.get(e).name().to_string()).or_default() += 1;
            }
            per_epoch.push(c);
        }
    }
    let manifest = DatasetManifest {
        schema: DATASET_SCHEMA.into(),
        tool: Tool {
            name: "ugvdata".into(),
            version: env!("CARGO_PKG_VERSION").into(),
        },
        inputs_hash: inputs_hash.into(),
        pipeline: PipelineEntry {
            name: pipeline.name.clone(),
            description: pipeline.description.clone(),
            config: cfg.clone(),
            config_sha256: schedule::rank_hash(&serde_json::to_string(cfg).expect("config json")),
        },
        labels_sha256: labels.sha256().map(String::from),
        drives: ctxs
            .iter()
            .map(|c| drive_entry(c, plan, ctxs))
            .collect(),
        samples: plan.len() as u64,
        splits: split_counts
            .iter()
            .map(|(k, v)| {
                let balance = balance_after.get(k).cloned();
                (k.clone(), SplitEntry { samples: *v, balance })
            })
            .collect(),
        sample_format: sample_format(cfg, w.range_shape),
        shards: w.shards.clone(),
        sample_index: SampleIndex {
            path: "index.parquet".into(),
            bytes: index_bytes,
            sha256: index_sha,
            columns: "key, split, shard, drive, time_ns, lidar_time_ns, camera_time_ns, skew_ns, steering, class".into(),
        },
        normalisation,
        balance: BalanceReport {
            threshold: cfg.steering.straight_threshold,
            before_rebalancing: balance_before,
            after: balance_after,
            rebalance: cfg.steering.rebalance,
        },
        skew: skew_stats(&w.skews),
        dropped: drops.0.clone(),
        failure_schedule: schedule_applies.then(|| FailureSchedule {
            split: cfg.splits.train.clone(),
            fraction: cfg.failures.fraction,
            camera_share: cfg.failures.camera_share,
            epochs: cfg.failures.epochs,
            seed: cfg.seed,
            rule: "per epoch e: rank the training keys by sha256(f\"{seed}:{e}:{key}\").hexdigest() (ties by key); of n samples the first c = floor(n*fraction + 0.5) are corrupted, the first floor(c*camera_share + 0.5) of those with the camera zeroed ('camera'), the rest with the LiDAR zeroed ('lidar'); samples[\"corruption\"][e] stores it; epochs beyond `epochs` reuse the rule".into(),
            per_epoch,
        }),
        evaluation_variants: schedule_applies.then(|| {
            let v = |name: &str, zero: &[&str], meaning: Option<&str>| EvaluationVariant {
                name: name.into(),
                zero: zero.iter().map(|z| z.to_string()).collect(),
                meaning: meaning.map(String::from),
            };
            vec![
                v("both", &[], None),
                v("camera_only", &["range"], Some("LiDAR failed: range image set to 0")),
                v("lidar_only", &["rgb"], Some("camera failed: normalised image set to 0")),
            ]
        }),
    };
    for (name, bytes) in [
        ("stats.json", dataset_manifest::to_bytes(&manifest.stats())),
        ("manifest.json", dataset_manifest::to_bytes(&manifest)),
    ] {
        let p = tmp.join(name);
        std::fs::write(&p, bytes).map_err(io_err(&p))?;
    }
    Ok(BuildOutcome {
        out: req.out.display().to_string(),
        up_to_date: false,
        samples: plan.len() as u64,
        splits: split_counts,
        dropped: drops.0,
        shards: w
            .shards
            .iter()
            .map(|s| ShardSummary {
                path: s.path.clone(),
                samples: s.samples,
                sha256: s.sha256.clone(),
            })
            .collect(),
        inputs_hash: inputs_hash.to_string(),
    })
}

fn drive_entry(c: &DriveCtx, plan: &[Planned], ctxs: &[DriveCtx]) -> DriveEntry {
    DriveEntry {
        name: c.name.clone(),
        route: c.route.clone(),
        split: c.split.clone(),
        inputs_hash: c.drive.manifest.inputs_hash.clone(),
        drive_json_sha256: c.drive_json_sha256.clone(),
        lossy: c.drive.manifest.lossy,
        lidar_model: c.lidar_model.clone(),
        scans_seen: c.scans_seen,
        camera_frames: c.camera.as_ref().map(|(_, i)| i.total() as u64),
        samples: plan.iter().filter(|p| ctxs[p.di()].name == c.name).count() as u64,
        // File names only: the manifest is published, the user's directories are not.
        sources: c
            .drive
            .manifest
            .sources
            .iter()
            .map(|s| SourceEntry {
                path: Path::new(&s.path)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned()),
                format: s.format,
                files: s.files.clone(),
            })
            .collect(),
    }
}

fn sample_format(cfg: &DatasetConfig, range_shape: Option<[usize; 3]>) -> SampleFormat {
    let mut members = BTreeMap::new();
    if cfg.inputs.contains(&Input::Camera) {
        members.insert("rgb.png".into(), format!("RGB8 PNG, {} wide × {} high, stored height × width × 3 (the network's 3×{}×{} is its transpose); decoded with {}", cfg.camera.width, cfg.camera.height, cfg.camera.height, cfg.camera.width, jpeg_decoder(cfg)));
    }
    if let Some(shape) = range_shape {
        match cfg.lidar.range_format {
            RangeFormat::Npy => {
                members.insert("range.npy".into(), format!("float32 {:?} (channels: range m{}; 0 = no return); rows = rings, row 0 = highest; column 0 = +{}° (left); schemas/range-image-encoding.md", shape, if cfg.lidar.intensity { ", intensity" } else { "" }, cfg.lidar.half_fov_deg));
            }
            RangeFormat::Png16 => {
                if cfg.lidar.intensity {
                    members.insert(
                        "intensity.png".into(),
                        "16-bit grayscale PNG, the reflectivity byte 0–255 of the kept return"
                            .into(),
                    );
                }
                members.insert("range.png".into(), "16-bit grayscale PNG, 4 mm per count, 0 = no return (schemas/range-image-encoding.md)".into());
            }
        }
    }
    members.insert("json".into(), "labels and times: key, drive, route, split, time_ns, lidar_time_ns, lidar_scan, lidar_points, camera_time_ns, camera_frame, skew_ms, steering, steering_class, class, class_index, corruption[epoch]".into());
    SampleFormat {
        key: "<drive>-<scan or frame number, 6 digits>".into(),
        inputs: cfg.inputs.clone(),
        labels: cfg.labels.clone(),
        rgb_shape_hwc: cfg
            .inputs
            .contains(&Input::Camera)
            .then_some([cfg.camera.height, cfg.camera.width, 3]),
        range_shape,
        tar_members: members,
        parquet_columns: "key, drive, route, split, lidar_time_ns, lidar_scan, camera_time_ns, camera_frame, skew_ns, steering, steering_class, class, class_index, corruption (list per epoch), rgb (binary uint8 H×W×3), range (binary float32 LE, range_shape)".into(),
        steering: "[-100, 100], negative = left".into(),
        classes: cfg
            .labels
            .contains(&Label::Environment)
            .then(|| cfg.environment.classes.clone()),
    }
}

fn write_index(
    path: &Path,
    plan: &[Planned],
    ctxs: &[DriveCtx],
    shards: &[ShardEntry],
) -> Result<(u64, String), BuildError> {
    use polars::prelude::*;
    let pe = |e: PolarsError| BuildError::Parquet {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    // Which shard holds each sample: the plan is in write order, so walk each split's
    // shards (of the first format written; both formats cut at the same samples).
    let first_fmt = shards.first().map(|s| s.format.as_str());
    let mut by_split: BTreeMap<&str, Vec<(&str, usize)>> = BTreeMap::new();
    for s in shards
        .iter()
        .filter(|s| Some(s.format.as_str()) == first_fmt)
    {
        let stem = s.path.trim_end_matches(".tar").trim_end_matches(".parquet");
        by_split
            .entry(s.split.as_str())
            .or_default()
            .push((stem, s.samples as usize));
    }
    // Per split: (shard, samples of it taken so far).
    let mut cursor: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    let mut shard_of = Vec::with_capacity(plan.len());
    for p in plan {
        let split = ctxs[p.di()].split.as_str();
        let list = by_split.get(split).map_or(&[][..], |l| &l[..]);
        let (si, n) = cursor.entry(split).or_default();
        while list.get(*si).is_some_and(|&(_, len)| *n >= len) {
            *si += 1;
            *n = 0;
        }
        let Some(&(stem, _)) = list.get(*si) else {
            return Err(BuildError::Config(format!(
                "internal: sample {} is in no {split} shard",
                p.key(ctxs)
            )));
        };
        shard_of.push(stem);
        *n += 1;
    }
    let mut df = DataFrame::new(
        plan.len(),
        vec![
            Column::new(
                "key".into(),
                plan.iter().map(|p| p.key(ctxs)).collect::<Vec<_>>(),
            ),
            Column::new(
                "split".into(),
                plan.iter()
                    .map(|p| ctxs[p.di()].split.as_str())
                    .collect::<Vec<_>>(),
            ),
            Column::new("shard".into(), shard_of),
            Column::new(
                "drive".into(),
                plan.iter()
                    .map(|p| ctxs[p.di()].name.as_str())
                    .collect::<Vec<_>>(),
            ),
            Column::new(
                "time_ns".into(),
                plan.iter().map(|p| p.time_ns).collect::<Vec<_>>(),
            ),
            Column::new(
                "lidar_time_ns".into(),
                plan.iter()
                    .map(|p| p.scan().map(|_| p.time_ns))
                    .collect::<Vec<_>>(),
            ),
            Column::new(
                "camera_time_ns".into(),
                plan.iter()
                    .map(|p| {
                        p.cam()
                            .and_then(|c| ctxs[p.di()].camera.as_ref().map(|(_, i)| i.times[c]))
                    })
                    .collect::<Vec<_>>(),
            ),
            Column::new(
                "skew_ns".into(),
                plan.iter()
                    .map(|p| p.skew_ns(&ctxs[p.di()]))
                    .collect::<Vec<_>>(),
            ),
            Column::new(
                "steering".into(),
                plan.iter().map(|p| p.steering).collect::<Vec<_>>(),
            ),
            Column::new(
                "class_index".into(),
                plan.iter()
                    .map(|p| p.class().map(|c| c as i64))
                    .collect::<Vec<_>>(),
            ),
        ],
    )
    .map_err(pe)?;
    let f = std::fs::File::create(path).map_err(io_err(path))?;
    let (wr, h) = crate::hash::HashingWriter::new(std::io::BufWriter::new(f));
    ParquetWriter::new(wr)
        .with_compression(ParquetCompression::Zstd(None))
        .set_parallel(false)
        .finish(&mut df)
        .map_err(pe)?;
    Ok(h.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planned_samples_stay_small() {
        // The plan is what grows with the drive; see the note on `Planned`.
        assert!(size_of::<Planned>() <= 72, "{}", size_of::<Planned>());
        assert_eq!(size_of::<Corruptions>(), 16);
    }

    #[test]
    fn corruptions_round_trip_inline_and_boxed() {
        let all = [Corruption::None, Corruption::Camera, Corruption::Lidar];
        let want: Vec<Corruption> = (0..70).map(|i| all[(i * 7 + i / 3) % 3]).collect();
        let mut c = Corruptions::default();
        for (n, &x) in want.iter().enumerate() {
            c.push(x);
            assert_eq!(c.len(), n + 1);
            assert_eq!(
                c.iter().collect::<Vec<_>>(),
                want[..=n],
                "after {} epochs",
                n + 1
            );
            let inline = matches!(c, Corruptions::Packed { .. });
            assert_eq!(inline, n < Corruptions::INLINE, "epoch {n}");
        }
    }
}
