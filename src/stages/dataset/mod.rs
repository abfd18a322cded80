//! `ugvdata build-dataset`: drive stores → aligned, labelled, normalised, sharded datasets.
//!
//! Two passes per drive. The plan pass reads only index columns (and assembles LiDAR scans
//! to learn their times and completeness): it picks each sample's camera frame, steering
//! value and class, and counts every dropped sample by reason. Rebalancing and the failure
//! schedule need the whole training split, so they run between the passes. The write pass
//! decodes only the frames that made it into a sample, in parallel batches whose results
//! are written in sample order, so output is byte-identical on any thread count. Everything
//! is written to a temporary directory that is renamed into place when complete.

mod finish;
mod meta;
pub mod part;
mod plan;
mod sample;
mod write;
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
    self, Balance, BalanceReport, ChannelStats, ClassBalance, DatasetManifest, DriveEntry,
    EvaluationVariant, FailureSchedule, Normalisation, PipelineEntry, SampleFormat, SampleIndex,
    Skew, SourceEntry, SplitEntry, Tool,
};
use crate::output::{OutputError, OutputKind, Staging};
use crate::shared::camera::{self, CameraIndex};
use crate::shared::labels::{
    self, Intervals, Predictions, Regions, Steering, Track, STEERING_CLASSES,
};
use crate::shared::progress_bar;
use crate::shared::{scans, DataError};
use crate::store::kind::Kind;
use crate::store::reader::{Drive, StoreError};
use config::{
    DatasetConfig, EnvironmentSource, Input, JpegScaling, Label, RangeFormat, Rebalance, SplitBy,
    Trigger,
};
use finish::*;
use meta::DriveMeta;
use plan::*;
use sample::{Built, Made, SampleCore};
use schedule::Corruption;
use shards::{FormatSet, ParquetRow, SampleRecord, ShardEntry, SplitShards};
use write::*;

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
    /// A dataset part (`build-dataset --part`) is damaged or does not fit the merge.
    #[error("{path}: byte {offset}: {detail}")]
    Part {
        /// The part's `part.json` or `samples.bin`.
        path: PathBuf,
        /// Where in the file.
        offset: u64,
        /// What was expected.
        detail: String,
    },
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
    /// Keep every sample: no rebalancing and no class cap, whatever the recipe says (an
    /// evaluation scores every scan; `evaluate-steering --pipeline`).
    pub keep_all: bool,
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

/// The summary of the dataset a manifest describes.
fn outcome(out: &Path, m: &DatasetManifest, up_to_date: bool) -> BuildOutcome {
    BuildOutcome {
        out: out.display().to_string(),
        up_to_date,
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
        inputs_hash: m.inputs_hash.clone(),
    }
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
    Predictions(Predictions),
}

impl LabelSource {
    fn sha256(&self) -> Option<&str> {
        match self {
            LabelSource::None => None,
            LabelSource::Regions(r) => Some(&r.sha256),
            LabelSource::Intervals(i) => Some(&i.sha256),
            LabelSource::Predictions(p) => Some(&p.sha256),
        }
    }
}

/// The pipeline file and its `[dataset]` section.
fn load_config(pipeline: &Path) -> Result<(PipelineConfig, DatasetConfig), BuildError> {
    let p = PipelineConfig::load(pipeline)?;
    let cfg = DatasetConfig::from_value(p.other.get("dataset"))
        .map_err(|d| BuildError::Config(format!("{}: {d}", pipeline.display())))?;
    Ok((p, cfg))
}

/// The environment labels the recipe asks for, from `--labels` or the config's path.
fn load_labels(req: &BuildRequest, cfg: &DatasetConfig) -> Result<LabelSource, BuildError> {
    if !cfg.labels.contains(&Label::Environment) {
        if let Some(l) = &req.labels {
            // It was ignored once: a user who passes labels expects them in the samples.
            return Err(BuildError::Config(format!(
                "--labels {}: the recipe {} labels no environments ([dataset] labels has no \"environment\"), so the file would not be used",
                l.display(),
                req.pipeline.display()
            )));
        }
        return Ok(LabelSource::None);
    }
    let path = labels::label_path(req.labels.as_deref(), cfg.environment.path.as_deref(), &req.pipeline)
        .ok_or_else(|| BuildError::Config(format!(
            "{}: [dataset.environment] path: environment labels need a GeoJSON or CSV file (set path, or pass --labels FILE)",
            req.pipeline.display()
        )))?;
    Ok(match cfg.environment.source {
        EnvironmentSource::Geojson => LabelSource::Regions(Regions::load(&path, &cfg.environment)?),
        EnvironmentSource::Csv => LabelSource::Intervals(Intervals::load(&path, &cfg.environment)?),
        EnvironmentSource::Predictions => {
            LabelSource::Predictions(Predictions::load(&path, &cfg.environment.classes)?)
        }
    })
}

/// The plan pass over every drive: the planned samples in drive order, and each drive's
/// dropped candidates. The label signals are released afterwards, and each drive's camera
/// index keeps only the frames samples use.
fn plan_drives(
    ctxs: &mut [DriveCtx],
    cfg: &DatasetConfig,
    label_source: &LabelSource,
) -> Result<(Vec<Planned>, Vec<Drops>), BuildError> {
    if let LabelSource::Predictions(p) = label_source {
        for ctx in ctxs.iter() {
            p.check_covers(&ctx.name)?;
        }
    }
    let mut drops = Vec::new();
    let mut plan: Vec<Planned> = Vec::new();
    for (i, ctx) in ctxs.iter_mut().enumerate() {
        let mut d = Drops::default();
        plan_drive(i, ctx, cfg, label_source, &mut d, &mut plan)?;
        drops.push(d);
    }
    for ctx in ctxs.iter_mut() {
        // Labels are in the plan now; their signals are not needed again.
        ctx.steering = None;
        ctx.track = None;
    }
    Ok((plan, drops))
}

/// Keeps only the camera frames samples use (the plan lives through the whole write pass).
fn keep_used_frames(plan: &mut [Planned], ctxs: &mut [DriveCtx]) {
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
}

/// The error when no candidate sample survived.
fn no_samples(drops: &Drops) -> BuildError {
    BuildError::Empty(format!(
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
    ))
}

/// Sums per-drive drop counts.
fn total_drops(per_drive: impl IntoIterator<Item = BTreeMap<String, u64>>) -> Drops {
    let mut all = Drops::default();
    for d in per_drive {
        for (k, v) in d {
            *all.0.entry(k).or_default() += v;
        }
    }
    all
}

/// True when the recipe has both sensors, so training samples get a failure schedule.
fn schedule_applies(cfg: &DatasetConfig) -> bool {
    cfg.inputs.contains(&Input::Camera) && cfg.inputs.contains(&Input::Range)
}

/// Runs a build.
pub fn build(req: &BuildRequest) -> Result<BuildOutcome, BuildError> {
    build_inner(req, None::<Staged<'_, fn() -> Result<(), BuildError>>>).map_err(|e| match e {
        StagedError::Build(e) => e,
        StagedError::Publish(e) => e,
    })
}

/// A drive store the same run is still writing (`build-dataset --ingest`): `req.drives`
/// names it by the directory it will be published to (`dir`), its files are read where they
/// are staged, and `publish` publishes it once every sample is written — before the
/// manifest, which records the published `drive.json`'s sha256.
pub struct Staged<'a, P> {
    /// The drive's directory once published (as in `req.drives`).
    pub dir: &'a Path,
    /// Where it can be read now.
    pub staged: &'a Path,
    /// Publishes it (waits for whatever it still computes).
    pub publish: P,
}

/// An error of [`build_staged`]: the build's, or the staged drive's publishing.
#[derive(Debug)]
pub enum StagedError<E> {
    /// The build failed.
    Build(BuildError),
    /// Publishing the staged drive failed.
    Publish(E),
}

/// [`build`], with one drive read while it is staged and published before the manifest is
/// written: the dataset is byte for byte the one `build` makes from the published drive.
/// Never reports `up to date` (the drive's hash is not known before its samples are made).
pub fn build_staged<E, P: FnOnce() -> Result<(), E>>(
    req: &BuildRequest,
    staged: Staged<'_, P>,
) -> Result<BuildOutcome, StagedError<E>> {
    build_inner(req, Some(staged))
}

impl<E> From<BuildError> for StagedError<E> {
    fn from(e: BuildError) -> Self {
        StagedError::Build(e)
    }
}

fn build_inner<E, P: FnOnce() -> Result<(), E>>(
    req: &BuildRequest,
    staged: Option<Staged<'_, P>>,
) -> Result<BuildOutcome, StagedError<E>> {
    let (pipeline, mut cfg) = load_config(&req.pipeline)?;
    if req.keep_all {
        cfg.steering.rebalance = Rebalance::None;
        cfg.environment.rebalance = Rebalance::None;
        cfg.environment.max_per_class = 0;
    }
    if req.drives.is_empty() {
        return Err(BuildError::Config("no drives given (--drives DIR[@ROUTE]...)".into()).into());
    }
    let label_source = load_labels(req, &cfg)?;
    let at = staged.as_ref().map(|s| (s.dir, s.staged));
    let mut ctxs = open_drives(req, &cfg, &label_source, at)?;
    let mut inputs_hash = inputs_hash(&cfg, &ctxs, label_source.sha256(), req.format);
    if staged.is_none() && !req.force && req.out.is_dir() {
        if let Some(o) = up_to_date(&req.out, &inputs_hash) {
            return Ok(o);
        }
    }
    let mut inputs: Vec<PathBuf> = req.drives.iter().map(|d| d.dir.clone()).collect();
    inputs.push(req.pipeline.clone());
    inputs.extend(req.labels.clone());
    let staging = Staging::begin(&req.out, OUTPUT, req.force, &inputs).map_err(BuildError::from)?;

    let (mut plan, per_drive) = plan_drives(&mut ctxs, &cfg, &label_source)?;
    let mut drops = total_drops(per_drive.into_iter().map(|d| d.0));
    let balance_before = balance(&plan, &ctxs, &cfg);
    rebalance(&mut plan, &ctxs, &cfg, &mut drops);
    let class_cap = balance_classes(&mut plan, &ctxs, &cfg, &mut drops);
    // The plan lives through the whole write pass: drop the slack of its doublings.
    plan.shrink_to_fit();
    keep_used_frames(&mut plan, &mut ctxs);
    if plan.is_empty() {
        return Err(no_samples(&drops).into());
    }
    let schedule_applies = schedule_applies(&cfg);
    if schedule_applies {
        assign_schedule(&mut plan, &ctxs, &cfg);
    }

    let tmp = staging.dir().to_path_buf();
    let sink = ShardSink::new(&ctxs, &cfg, req.format, &tmp);
    let written = write_all(req.progress, req.format, &cfg, &ctxs, &plan, sink)
        .and_then(|(sink, skews)| sink.close(skews))?;
    if let Some(st) = staged {
        (st.publish)().map_err(StagedError::Publish)?;
        reopen_published(&mut ctxs, st.staged, st.dir)?;
        inputs_hash = self::inputs_hash(&cfg, &ctxs, label_source.sha256(), req.format);
    }
    let f = Finish {
        out: &req.out,
        cfg: &cfg,
        pipeline: &pipeline,
        drives: &ctxs,
        plan: &plan,
        drops,
        balance_before,
        labels_sha256: label_source.sha256(),
        inputs_hash: &inputs_hash,
        tmp: &tmp,
        schedule_applies,
        class_cap,
    };
    let outcome = finish(f, written)?;
    staging.publish().map_err(BuildError::from)?;
    Ok(outcome)
}

/// Swaps the staged drive's store for the published one: same streams, the final
/// `drive.json` (inputs' sha256s filled in) and its sha256.
fn reopen_published(ctxs: &mut [DriveCtx], staged: &Path, dir: &Path) -> Result<(), BuildError> {
    for ctx in ctxs.iter_mut().filter(|c| c.drive.dir == staged) {
        let drive = Drive::open(dir)?;
        if drive.manifest.streams != ctx.drive.manifest.streams {
            return Err(BuildError::Config(format!(
                "{}: the published drive store's streams differ from the staged store's the samples were made from",
                dir.display()
            )));
        }
        let dj = dir.join("drive.json");
        ctx.drive_json_sha256 = crate::hash::sha256_file(&dj).map_err(io_err(&dj))?.1;
        ctx.drive = drive;
    }
    Ok(())
}

/// Opens every drive of the request; `staged` is (published dir, staged dir) of a drive
/// read before it is published.
fn open_drives(
    req: &BuildRequest,
    cfg: &DatasetConfig,
    label_source: &LabelSource,
    staged: Option<(&Path, &Path)>,
) -> Result<Vec<DriveCtx>, BuildError> {
    let mut ctxs = req
        .drives
        .iter()
        .map(|spec| {
            let at = staged.and_then(|(dir, at)| (spec.dir == dir).then_some(at));
            open_drive(spec, cfg, label_source, at)
        })
        .collect::<Result<Vec<_>, _>>()?;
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

/// Opens one drive store and the streams the recipe reads from it.
fn open_drive(
    spec: &DriveSpec,
    cfg: &DatasetConfig,
    label_source: &LabelSource,
    staged_at: Option<&Path>,
) -> Result<DriveCtx, BuildError> {
    let drive = Drive::open(staged_at.unwrap_or(&spec.dir))?;
    let base = dir_name(&spec.dir);
    let name = crate::shared::key_safe(&base);
    let split = split_of(spec, cfg, &name, &base)?;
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
    Ok(DriveCtx {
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
    })
}

/// A drive directory's name as the dataset calls it: its canonical path's last component
/// (so `.` and `d1/` name the drive), also for a directory not published yet.
fn dir_name(dir: &Path) -> String {
    let canonical = dir.canonicalize().ok().or_else(|| {
        let name = dir.file_name()?;
        let parent = match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        Some(parent.canonicalize().ok()?.join(name))
    });
    canonical
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| "drive".into())
}

/// The split a drive goes to: by its name (`name`, or the directory's `base` name) or its
/// route tag, else the default.
fn split_of(
    spec: &DriveSpec,
    cfg: &DatasetConfig,
    name: &str,
    base: &str,
) -> Result<String, BuildError> {
    let assigned = match cfg.splits.by {
        SplitBy::Drive => cfg
            .splits
            .assign
            .get(name)
            .or(cfg.splits.assign.get(base))
            .cloned(),
        SplitBy::Route => {
            let r = spec.route.as_ref().ok_or_else(|| BuildError::Config(format!(
                "{}: [dataset.splits] by = \"route\" needs a route tag per drive: --drives {}@ROUTE",
                spec.dir.display(),
                spec.dir.display()
            )))?;
            cfg.splits.assign.get(r).cloned()
        }
    };
    assigned
        .or_else(|| (!cfg.splits.default.is_empty()).then(|| cfg.splits.default.clone()))
        .ok_or_else(|| {
            BuildError::Config(format!(
                "{}: [dataset.splits] assign has no split for this drive ({}) and default is empty",
                spec.dir.display(),
                match cfg.splits.by {
                    SplitBy::Drive => format!("drive `{name}`"),
                    SplitBy::Route => format!("route `{}`", spec.route.as_deref().unwrap_or("")),
                }
            ))
        })
}

fn inputs_hash<D: DriveMeta>(
    cfg: &DatasetConfig,
    drives: &[D],
    labels_sha256: Option<&str>,
    format: FormatSet,
) -> String {
    let v = json!({
        "tool": env!("CARGO_PKG_VERSION"),
        "config": cfg,
        "format": format,
        "labels_sha256": labels_sha256,
        "drives": drives.iter().map(|c| json!({"name": c.name(), "route": c.route(), "drive_json_sha256": c.drive_json_sha256()})).collect::<Vec<_>>(),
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
    Some(outcome(out, &m, true))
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
