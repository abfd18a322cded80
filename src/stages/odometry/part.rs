//! `evaluate-odometry --part` (map) and `--merge` (reduce): drives scored as independent work
//! units, merged into the report one `evaluate-odometry` run over the same drives writes.
//!
//! Each drive's evaluation only reads that drive; only the report (route tables pooled over
//! drives, plots, TUM files) needs them all. A part holds each of its drives' full
//! [`DriveResult`] — trajectories, per-pair errors, statistics — in MessagePack, which keeps
//! every f64 bit for bit (NaN and infinities included); the merge hands the results, in the
//! order the parts are given, to the same report writer. Drives appear in a report in
//! `--drives` order, so merging parts in that order gives the single run's files byte for byte.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;
use ugv_algo::odometry::fusion::SensorCounts;
use ugv_algo::traj::metrics::{PairRule, Stats};
use ugv_algo::traj::{Pose, Trajectory};

use super::drive::{
    begin, evaluate_drive_of, setup, DriveResult, MethodResult, Outcome, ReportNames, ReportWriter,
    Request,
};
use super::quality::Direction;
use super::standalone::{ApeStats, RpeStats};
use super::OdometryError;
use crate::output::{OutputKind, Staging};

/// Schema id of an odometry part's `part.json`.
pub const PART_SCHEMA: &str = "ugvdata/odometry-part/1";
const RESULTS_FILE: &str = "results.msgpack";

/// An odometry part, recognised by its `part.json`.
pub const PART_OUTPUT: OutputKind = OutputKind {
    command: "evaluate-odometry --part",
    manifest: "part.json",
    recognise: is_part,
};

fn is_part(v: &Value) -> bool {
    v["schema"] == PART_SCHEMA
}

/// `part.json`: what the results were computed with, checked by the merge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartManifest {
    /// [`PART_SCHEMA`].
    pub schema: String,
    /// Version of the tool that wrote it; a merge needs the same.
    pub version: String,
    /// The `[odometry]` section as JSON, sha256.
    pub config_sha256: String,
    /// The RPE pairing: delta, unit, all pairs, relative tolerance, association tolerance.
    pub metric: Value,
    /// The input paths the report names.
    pub names: ReportNames,
    /// Drives, in the order evaluated.
    pub drives: Vec<String>,
    /// sha256 of `results.msgpack`.
    pub results_sha256: String,
}

#[derive(Serialize, Deserialize)]
struct TrajPart {
    stamps: Vec<f64>,
    poses: Vec<([[f64; 3]; 3], [f64; 3])>,
    quats_wxyz: Option<Vec<[f64; 4]>>,
}

impl TrajPart {
    fn of(t: &Trajectory) -> Self {
        TrajPart {
            stamps: t.stamps.clone(),
            poses: t.poses.iter().map(|p| (p.r, p.t)).collect(),
            quats_wxyz: t.quats_wxyz.clone(),
        }
    }

    fn into_traj(self) -> Trajectory {
        Trajectory {
            stamps: self.stamps,
            poses: self.poses.into_iter().map(|(r, t)| Pose { r, t }).collect(),
            quats_wxyz: self.quats_wxyz,
        }
    }
}

/// Series rows: end time (s), translation (m), rotation (deg), class.
type SeriesRow = (f64, f64, f64, Option<usize>);

#[derive(Serialize, Deserialize)]
struct MethodPart {
    method: String,
    matched: usize,
    rpe: RpeStats,
    ape: ApeStats,
    per_class: BTreeMap<String, Stats>,
    series: Vec<SeriesRow>,
    traj: TrajPart,
    sensors: Option<BTreeMap<String, SensorCounts>>,
}

#[derive(Serialize, Deserialize)]
struct DrivePart {
    name: String,
    route: String,
    t0: f64,
    duration_s: f64,
    distance_m: f64,
    gt: TrajPart,
    class_seconds: BTreeMap<String, f64>,
    methods: Vec<MethodPart>,
    autolabels: Vec<(f64, f64, String, f64)>,
    quality: Option<BTreeMap<String, Direction>>,
    #[serde(default)]
    classifier: Option<super::drive::ClassifierScore>,
}

impl DrivePart {
    fn of(d: &DriveResult) -> Self {
        DrivePart {
            name: d.name.clone(),
            route: d.route.clone(),
            t0: d.t0,
            duration_s: d.duration_s,
            distance_m: d.distance_m,
            gt: TrajPart::of(&d.gt),
            class_seconds: d.class_seconds.clone(),
            methods: d
                .methods
                .iter()
                .map(|m| MethodPart {
                    method: m.method.clone(),
                    matched: m.matched,
                    rpe: m.rpe.clone(),
                    ape: m.ape.clone(),
                    per_class: m.per_class.clone(),
                    series: m.series.clone(),
                    traj: TrajPart::of(&m.traj),
                    sensors: m.sensors.clone(),
                })
                .collect(),
            autolabels: d.autolabels.clone(),
            quality: d.quality.clone(),
            classifier: d.classifier.clone(),
        }
    }

    fn into_result(self) -> DriveResult {
        DriveResult {
            name: self.name,
            route: self.route,
            t0: self.t0,
            duration_s: self.duration_s,
            distance_m: self.distance_m,
            gt: self.gt.into_traj(),
            class_seconds: self.class_seconds,
            methods: self
                .methods
                .into_iter()
                .map(|m| MethodResult {
                    method: m.method,
                    matched: m.matched,
                    rpe: m.rpe,
                    ape: m.ape,
                    per_class: m.per_class,
                    series: m.series,
                    traj: m.traj.into_traj(),
                    sensors: m.sensors,
                })
                .collect(),
            autolabels: self.autolabels,
            quality: self.quality,
            classifier: self.classifier,
        }
    }
}

fn metric_of(rule: &PairRule, t_max_diff: f64) -> Value {
    serde_json::json!({
        "delta": rule.delta,
        "delta_unit": rule.unit.name(),
        "all_pairs": rule.all_pairs,
        "rel_tol": rule.rel_tol,
        "t_max_diff_s": t_max_diff,
    })
}

fn config_sha256(cfg: &super::config::OdometryConfig) -> String {
    crate::hash::sha256_hex(serde_json::to_string(cfg).expect("config json").as_bytes())
}

fn bad(path: &Path, detail: impl Into<String>) -> OdometryError {
    OdometryError::File {
        path: path.to_path_buf(),
        detail: detail.into(),
    }
}

/// The `--json` summary of a part.
#[derive(Debug, Clone, Serialize)]
pub struct PartOutcome {
    /// Part directory.
    pub out: String,
    /// Drives evaluated.
    pub drives: Vec<String>,
    /// Size of the results file.
    pub bytes: u64,
}

/// Evaluates `req`'s drives and writes their results as a part (no report).
pub fn evaluate_part(req: &Request) -> Result<PartOutcome, OdometryError> {
    let (s, staging) = begin(req, PART_OUTPUT)?;
    let results = req
        .drives
        .iter()
        .map(|spec| evaluate_drive_of(req, &s, spec))
        .collect::<Result<Vec<_>, _>>()?;
    let parts: Vec<DrivePart> = results.iter().map(DrivePart::of).collect();
    let bytes = rmp_serde::to_vec(&parts).expect("results serialise");
    let rp = staging.dir().join(RESULTS_FILE);
    std::fs::write(&rp, &bytes).map_err(|e| OdometryError::Io(rp.clone(), e))?;
    let m = PartManifest {
        schema: PART_SCHEMA.into(),
        version: env!("CARGO_PKG_VERSION").into(),
        config_sha256: config_sha256(&s.cfg),
        metric: metric_of(&s.rule, s.t_max_diff),
        names: ReportNames {
            pipeline: req.pipeline.display().to_string(),
            labels: s.label_file.as_ref().map(|p| p.display().to_string()),
            predictions: req.predictions.as_ref().map(|p| p.display().to_string()),
            classifier: req.classifier.as_ref().map(|p| p.display().to_string()),
        },
        drives: results.iter().map(|d| d.name.clone()).collect(),
        results_sha256: crate::hash::sha256_hex(&bytes),
    };
    let mp = staging.dir().join("part.json");
    let json = serde_json::to_string_pretty(&m).expect("json") + "\n";
    std::fs::write(&mp, json).map_err(|e| OdometryError::Io(mp.clone(), e))?;
    staging.publish()?;
    Ok(PartOutcome {
        out: req.out.display().to_string(),
        drives: m.drives,
        bytes: bytes.len() as u64,
    })
}

/// A merge of odometry parts.
#[derive(Debug, Clone)]
pub struct MergeRequest {
    /// The pipeline file the parts were evaluated with.
    pub pipeline: PathBuf,
    /// Part directories, in the report's drive order.
    pub parts: Vec<PathBuf>,
    /// Report directory.
    pub out: PathBuf,
    /// The RPE pairing given on the command line, as for the parts.
    pub rule: Option<PairRule>,
    /// Association tolerance with `rule`.
    pub t_max_diff: f64,
    /// Replace an earlier report.
    pub force: bool,
}

fn read_manifest(dir: &Path) -> Result<PartManifest, OdometryError> {
    let mp = dir.join("part.json");
    let text = std::fs::read(&mp).map_err(|e| OdometryError::Io(mp.clone(), e))?;
    let m: PartManifest = serde_json::from_slice(&text)
        .map_err(|e| bad(&mp, format!("not an odometry part manifest: {e}")))?;
    if m.schema != PART_SCHEMA {
        return Err(bad(
            &mp,
            format!("schema `{}`, expected `{PART_SCHEMA}`", m.schema),
        ));
    }
    Ok(m)
}

/// The part's results, checked against its manifest's sha256.
fn read_results(dir: &Path, m: &PartManifest) -> Result<Vec<DriveResult>, OdometryError> {
    let rp = dir.join(RESULTS_FILE);
    let bytes = std::fs::read(&rp).map_err(|e| OdometryError::Io(rp.clone(), e))?;
    let sha = crate::hash::sha256_hex(&bytes);
    if sha != m.results_sha256 {
        return Err(bad(
            &rp,
            format!(
                "{} bytes with sha256 {sha}; part.json says {} (damaged or replaced)",
                bytes.len(),
                m.results_sha256
            ),
        ));
    }
    let parts: Vec<DrivePart> = rmp_serde::from_slice(&bytes)
        .map_err(|e| bad(&rp, format!("not odometry results: {e}")))?;
    let results: Vec<DriveResult> = parts.into_iter().map(DrivePart::into_result).collect();
    let names: Vec<&str> = results.iter().map(|d| d.name.as_str()).collect();
    if names != m.drives {
        return Err(bad(
            &rp,
            format!("holds drives {names:?}, part.json lists {:?}", m.drives),
        ));
    }
    Ok(results)
}

/// Merges parts into the report a single `evaluate-odometry` over their drives writes.
pub fn merge(req: &MergeRequest) -> Result<Outcome, OdometryError> {
    if req.parts.is_empty() {
        return Err(OdometryError::Config(
            "no parts given (--merge PART...)".into(),
        ));
    }
    // The label file is the parts' (named in part.json), not looked up again.
    let s = setup(&req.pipeline, None, None, req.rule, req.t_max_diff)?;
    let want_cfg = config_sha256(&s.cfg);
    let want_metric = metric_of(&s.rule, s.t_max_diff);
    // First the manifests (small): every check before anything is written.
    let mut manifests = Vec::new();
    let mut names: Option<(PathBuf, ReportNames)> = None;
    let mut seen = std::collections::BTreeSet::new();
    for dir in &req.parts {
        let m = read_manifest(dir)?;
        let mp = dir.join("part.json");
        if m.version != env!("CARGO_PKG_VERSION") {
            return Err(bad(
                &mp,
                format!(
                    "made by ugvdata {}, this is {}",
                    m.version,
                    env!("CARGO_PKG_VERSION")
                ),
            ));
        }
        if m.config_sha256 != want_cfg {
            return Err(bad(
                &mp,
                format!(
                    "evaluated with another [odometry] section than {}",
                    req.pipeline.display()
                ),
            ));
        }
        if m.metric != want_metric {
            return Err(bad(&mp, format!("evaluated with the pairing {}, the merge has {want_metric}: pass the parts' --delta flags", m.metric)));
        }
        match &names {
            Some((p0, n0)) if *n0 != m.names => {
                return Err(bad(&mp, format!("made with inputs {:?}, {} with {:?}: every part needs the same pipeline path and labels", m.names, p0.display(), n0)));
            }
            Some(_) => {}
            None => names = Some((dir.clone(), m.names.clone())),
        }
        for d in &m.drives {
            if !seen.insert(d.clone()) {
                return Err(OdometryError::Config(format!(
                    "drive `{d}` is in two parts; give each drive to one part"
                )));
            }
        }
        manifests.push(m);
    }
    let (_, names) = names.expect("at least one part");
    let staging = Staging::begin(&req.out, super::drive::OUTPUT, req.force, &req.parts)?;
    // Then the results, one part at a time: the writer keeps each drive's tables, not its
    // trajectories.
    let mut report = ReportWriter::new(staging)?;
    for (dir, m) in req.parts.iter().zip(&manifests) {
        for d in read_results(dir, m)? {
            report.add(d, &s.rule)?;
        }
    }
    report.finish(&s, &names, &req.out)
}
