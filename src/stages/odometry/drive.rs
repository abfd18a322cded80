//! The drive form: for each drive, every odometry source on its own, a rigid EKF (λ = all
//! ones) and environment-aware fusion (λ per class at each time) scored against ground
//! truth; grouped by route into the seed study's tables; written with plots and TUM files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::{json, Value};
use ugv_algo::odometry::fusion::{replay, Fused, OdomSample, SensorCounts};
use ugv_algo::traj::align::Alignment;
use ugv_algo::traj::associate::{associate, SyncMethod};
use ugv_algo::traj::metrics::{PairRule, Stats};
use ugv_algo::traj::{Pose, Trajectory};

use super::config::OdometryConfig;
use super::report;
use super::standalone::{metrics, ApeStats, RpeStats};
use super::trajio::{read_odometry, read_pose_stream, tum_of};
use super::OdometryError;
use crate::config::dataset::EnvironmentSource;
use crate::config::{PipelineConfig, Role};
use crate::output::{OutputKind, Staging};
use crate::shared::labels::{label_path, Intervals, Prediction, Predictions, Regions, Track};
use crate::shared::{DataError, DriveSpec};
use crate::store::reader::Drive;

use super::methods::{Estimate, MethodInput, Runner, METHODS};

/// Schema id of `report.json`.
pub const SCHEMA: &str = "ugvdata/odometry-report/1";

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct Request {
    /// Pipeline file with `[odometry]`.
    pub pipeline: PathBuf,
    /// Drive stores (with optional route tags).
    pub drives: Vec<DriveSpec>,
    /// Report directory.
    pub out: PathBuf,
    /// GeoJSON regions or CSV intervals (overrides the config's path).
    pub labels: Option<PathBuf>,
    /// Classifier predictions CSV.
    pub predictions: Option<PathBuf>,
    /// Scene classifier (ONNX) run over each drive's camera frames: EASF picks λ from it.
    pub classifier: Option<PathBuf>,
    /// The classifier looks at most at one frame per this many seconds.
    pub classify_every_s: f64,
    /// Overrides the config's RPE pairing.
    pub rule: Option<PairRule>,
    /// Association tolerance (s) when `rule` overrides the config.
    pub t_max_diff: f64,
    /// Replace an earlier report in `out`.
    pub force: bool,
}

/// A report directory, recognised by its `report.json`.
pub const OUTPUT: OutputKind = OutputKind {
    command: "evaluate-odometry",
    manifest: "report.json",
    recognise: is_report_json,
};

fn is_report_json(v: &Value) -> bool {
    v["schema"] == SCHEMA
}

/// The result: the JSON summary and its text rendering.
#[derive(Debug)]
pub struct Outcome {
    /// `report.json`'s content.
    pub summary: Value,
    /// What the CLI prints.
    pub text: String,
}

/// Scores of one method on one drive.
#[derive(Debug, Clone, Serialize)]
pub struct MethodResult {
    /// Method name.
    pub method: String,
    /// Poses matched with the ground truth.
    pub matched: usize,
    /// RPE statistics.
    pub rpe: RpeStats,
    /// APE after SE(3) alignment.
    pub ape: ApeStats,
    /// RPE translation per class at the pair's start.
    pub per_class: BTreeMap<String, Stats>,
    /// Per pair: end time since the drive's start (s), translation (m), rotation (deg), class.
    #[serde(skip)]
    pub series: Vec<(f64, f64, f64, Option<usize>)>,
    /// The evaluated trajectory.
    #[serde(skip)]
    pub traj: Trajectory,
    /// What the filter did with each sensor (fused methods).
    pub sensors: Option<BTreeMap<String, SensorCounts>>,
}

/// Everything evaluated on one drive.
#[derive(Debug, Clone)]
pub struct DriveResult {
    /// Drive name (directory name).
    pub name: String,
    /// Route tag, or the drive name.
    pub route: String,
    /// First ground-truth stamp (s).
    pub t0: f64,
    /// Ground truth (projected to the plane when the filter is planar); emptied once the
    /// drive's files are written.
    pub gt: Trajectory,
    /// Seconds from the first to the last ground-truth pose.
    pub duration_s: f64,
    /// Length of the ground-truth path (m).
    pub distance_m: f64,
    /// Seconds with each class (by ground-truth pose).
    pub class_seconds: BTreeMap<String, f64>,
    /// Methods in report order.
    pub methods: Vec<MethodResult>,
    /// Per-segment best configuration.
    pub autolabels: Vec<(f64, f64, String, f64)>,
    /// Wall-distance scores by direction of travel, when configured.
    pub quality: Option<BTreeMap<String, super::quality::Direction>>,
    /// The scene classifier's agreement with the labels, when both were given.
    pub classifier: Option<ClassifierScore>,
}

/// How often the scene classifier agrees with the label source, over its frames.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct ClassifierScore {
    /// Frames classified.
    pub frames: usize,
    /// Frames that have a label.
    pub labelled: usize,
    /// Share of labelled frames whose class is the label's.
    pub accuracy: f64,
    /// confusion[label][predicted], in the environment's class order.
    pub confusion: Vec<Vec<usize>>,
}

/// Environment class (and confidence) at a time.
enum Classes {
    None,
    Regions(Regions, Track),
    Intervals(Intervals, String),
    Predictions(Vec<Prediction>),
}

impl Classes {
    fn at(&self, t_ns: i64) -> Option<(usize, f64)> {
        match self {
            Classes::None => None,
            Classes::Regions(r, track) => track
                .at(t_ns)
                .and_then(|(x, y)| r.class_at(x, y))
                .map(|c| (c, 1.0)),
            Classes::Intervals(i, drive) => i.class_at(drive, t_ns).map(|c| (c, 1.0)),
            Classes::Predictions(p) => {
                let k = p.partition_point(|r| r.0 <= t_ns);
                k.checked_sub(1).map(|k| (p[k].1, p[k].2))
            }
        }
    }
}

/// A drive's rows of a classifier-predictions CSV ([`Predictions`]), by time.
fn read_predictions(
    path: &Path,
    classes: &[String],
    drive: &str,
) -> Result<Vec<Prediction>, OdometryError> {
    let lab = |source: DataError| OdometryError::Labels {
        path: path.to_path_buf(),
        source,
    };
    let p = Predictions::load(path, classes).map_err(lab)?;
    p.check_covers(drive).map_err(lab)?;
    Ok(p.of_drive(drive))
}

/// Drops height and tilt: the planar filter is scored in the plane (evo's `--project_to_plane xy`).
pub(super) fn project_xy(t: &Trajectory) -> Trajectory {
    Trajectory {
        stamps: t.stamps.clone(),
        poses: t
            .poses
            .iter()
            .map(|p| Pose::planar(p.t[0], p.t[1], 0.0, p.yaw()))
            .collect(),
        quats_wxyz: None,
    }
}

pub(super) fn fused_traj(f: &Fused) -> Trajectory {
    Trajectory {
        stamps: f.stamps.clone(),
        poses: f
            .poses
            .iter()
            .map(|p| Pose::planar(p[0], p[1], 0.0, p[2]))
            .collect(),
        quats_wxyz: None,
    }
}

fn drive_name(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "drive".into())
}

/// What an evaluation needs besides its drives: the config, the RPE pairing, the
/// association and the label file.
pub(super) struct Setup {
    pub(super) cfg: OdometryConfig,
    pub(super) rule: PairRule,
    pub(super) t_max_diff: f64,
    pub(super) sync: SyncMethod,
    pub(super) label_file: Option<PathBuf>,
    pub(super) classifier: Option<crate::models::TractModel>,
}

/// Reads the pipeline's `[odometry]` section and resolves the pairing and label file.
pub(super) fn setup(
    pipeline_path: &Path,
    labels: Option<&Path>,
    classifier: Option<&Path>,
    rule: Option<PairRule>,
    t_max_diff: f64,
) -> Result<Setup, OdometryError> {
    let pipeline = PipelineConfig::load(pipeline_path)?;
    let cfg = OdometryConfig::from_value(pipeline.other.get("odometry"))
        .map_err(|e| OdometryError::Config(format!("{}: {e}", pipeline_path.display())))?;
    let t_max_diff = if rule.is_some() {
        t_max_diff
    } else {
        cfg.t_max_diff_ms / 1000.0
    };
    let rule = rule.unwrap_or_else(|| cfg.pair_rule());
    let sync = if cfg.association == "interpolate" {
        SyncMethod::Interpolate
    } else {
        SyncMethod::Nearest
    };
    let label_file = label_path(labels, cfg.environment.path.as_deref(), pipeline_path);
    let classifier = match classifier {
        None => None,
        Some(p) => {
            let m = crate::models::load(p, crate::models::Task::Scene)
                .map_err(|e| OdometryError::Config(e.to_string()))?;
            let classes = crate::models::Model::contract(&m)
                .classes
                .clone()
                .unwrap_or_default();
            if classes != cfg.environment.classes {
                return Err(OdometryError::Config(format!(
                    "{}: the classifier's classes are [{}], [odometry.environment] of {} has [{}]",
                    p.display(),
                    classes.join(", "),
                    pipeline_path.display(),
                    cfg.environment.classes.join(", ")
                )));
            }
            Some(m)
        }
    };
    Ok(Setup {
        cfg,
        rule,
        t_max_diff,
        sync,
        label_file,
        classifier,
    })
}

/// Evaluates drive `spec` of `req`.
pub(super) fn evaluate_drive_of(
    req: &Request,
    s: &Setup,
    spec: &DriveSpec,
) -> Result<DriveResult, OdometryError> {
    evaluate_drive(
        spec,
        &s.cfg,
        &s.rule,
        s.t_max_diff,
        s.sync,
        s.label_file.as_deref(),
        req.predictions.as_deref(),
        s.classifier.as_ref().map(|m| (m, req.classify_every_s)),
    )
}

/// The drive form's start, for a report or a part (`kind`): the setup, the drives checked,
/// the output staged.
pub(super) fn begin(req: &Request, kind: OutputKind) -> Result<(Setup, Staging), OdometryError> {
    let s = setup(
        &req.pipeline,
        req.labels.as_deref(),
        req.classifier.as_deref(),
        req.rule,
        req.t_max_diff,
    )?;
    if req.drives.is_empty() {
        return Err(OdometryError::Config(
            "no drives given (--drives DIR[@ROUTE]...)".into(),
        ));
    }
    let staging = Staging::begin(&req.out, kind, req.force, &inputs_of(req, &s))?;
    Ok((s, staging))
}

/// The inputs `--force` must never replace.
fn inputs_of(req: &Request, s: &Setup) -> Vec<PathBuf> {
    let mut inputs: Vec<PathBuf> = req.drives.iter().map(|d| d.dir.clone()).collect();
    inputs.push(req.pipeline.clone());
    inputs.extend(s.label_file.clone());
    inputs.extend(req.predictions.clone());
    inputs.extend(req.classifier.clone());
    inputs
}

/// Evaluates every drive and writes the report directory.
pub fn evaluate(req: &Request) -> Result<Outcome, OdometryError> {
    let (s, staging) = begin(req, OUTPUT)?;
    let mut report = ReportWriter::new(staging)?;
    for spec in &req.drives {
        report.add(evaluate_drive_of(req, &s, spec)?, &s.rule)?;
    }
    let names = ReportNames {
        pipeline: req.pipeline.display().to_string(),
        labels: s.label_file.as_ref().map(|p| p.display().to_string()),
        predictions: req.predictions.as_ref().map(|p| p.display().to_string()),
        classifier: req.classifier.as_ref().map(|p| p.display().to_string()),
    };
    report.finish(&s, &names, &req.out)
}

/// The paths a report names as its inputs (as given, so a merge names what a single run does).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct ReportNames {
    /// The pipeline file.
    pub pipeline: String,
    /// The label file, when one was used.
    pub labels: Option<String>,
    /// The predictions CSV, when one was used.
    pub predictions: Option<String>,
    /// The scene classifier, when one ran.
    #[serde(default)]
    pub classifier: Option<String>,
}

/// Writes a report directory one drive at a time: each drive's TUM files and plots as it
/// comes, keeping only what the tables need (statistics and per-pair errors; its
/// trajectories are dropped), then autolabels.csv, report.json and report.md.
pub(super) struct ReportWriter {
    staging: Staging,
    files: Vec<String>,
    kept: Vec<DriveResult>,
}

fn write_file(p: &Path, data: &[u8]) -> Result<(), OdometryError> {
    std::fs::write(p, data).map_err(|e| OdometryError::Io(p.to_path_buf(), e))
}

fn make_dir(p: &Path) -> Result<(), OdometryError> {
    std::fs::create_dir_all(p).map_err(|e| OdometryError::Io(p.to_path_buf(), e))
}

impl ReportWriter {
    /// A report in `staging`.
    pub(super) fn new(staging: Staging) -> Result<Self, OdometryError> {
        let tmp = staging.dir();
        make_dir(&tmp.join("trajectories"))?;
        make_dir(&tmp.join("plots"))?;
        Ok(ReportWriter {
            staging,
            files: Vec::new(),
            kept: Vec::new(),
        })
    }

    /// Writes drive `d`'s TUM files and plots (call in report order: `--drives` order).
    pub(super) fn add(&mut self, mut d: DriveResult, rule: &PairRule) -> Result<(), OdometryError> {
        let tmp = self.staging.dir().to_path_buf();
        let dir = tmp.join("trajectories").join(&d.name);
        make_dir(&dir)?;
        write_file(&dir.join("ground_truth.tum"), tum_of(&d.gt).as_bytes())?;
        self.files
            .push(format!("trajectories/{}/ground_truth.tum", d.name));
        for m in &d.methods {
            write_file(
                &dir.join(format!("{}.tum", m.method)),
                tum_of(&m.traj).as_bytes(),
            )?;
            self.files
                .push(format!("trajectories/{}/{}.tum", d.name, m.method));
        }
        for (stem, plot) in [
            ("rpe", super::plot::error_over_time(&d, rule)),
            ("trajectories", super::plot::top_view(&d)),
            ("rpe-summary", super::plot::rpe_summary(&d, rule)),
        ] {
            let base = format!("plots/{}-{stem}", d.name);
            write_file(&tmp.join(format!("{base}.svg")), plot.svg().as_bytes())?;
            write_file(&tmp.join(format!("{base}.png")), &plot.png())?;
            self.files.push(format!("{base}.svg"));
            self.files.push(format!("{base}.png"));
        }
        // The tables need the per-pair errors, not the poses: a report over many drives
        // holds one drive's trajectories at a time.
        d.gt = Trajectory::default();
        for m in &mut d.methods {
            m.traj = Trajectory::default();
        }
        self.kept.push(d);
        Ok(())
    }

    /// Writes autolabels.csv, report.json and report.md, and publishes the directory.
    pub(super) fn finish(
        mut self,
        s: &Setup,
        names: &ReportNames,
        out: &Path,
    ) -> Result<Outcome, OdometryError> {
        let tmp = self.staging.dir().to_path_buf();
        let autolabel_rows: Vec<String> = self
            .kept
            .iter()
            .flat_map(|d| {
                d.autolabels
                    .iter()
                    .map(move |(a, b, c, _)| format!("{a:.3},{b:.3},{c},{}", d.name))
            })
            .collect();
        if !autolabel_rows.is_empty() {
            let mut text = String::from("start_s,end_s,class,drive\n");
            for r in &autolabel_rows {
                text += r;
                text.push('\n');
            }
            write_file(&tmp.join("autolabels.csv"), text.as_bytes())?;
            self.files.push("autolabels.csv".into());
        }
        let results = &self.kept;
        let summary = report::summary(results, &s.cfg, &s.rule, s.t_max_diff, names, &self.files);
        write_file(
            &tmp.join("report.json"),
            (serde_json::to_string_pretty(&summary).expect("json") + "\n").as_bytes(),
        )?;
        let md = report::markdown(results, &summary);
        write_file(&tmp.join("report.md"), md.as_bytes())?;
        let text = report::text(results, out);
        self.staging.publish()?;
        Ok(Outcome { text, summary })
    }
}

fn missing_role(drive: &Drive, role: Role, needed: &str) -> OdometryError {
    OdometryError::Config(format!(
        "{}: no `{role}` stream, which {needed}; the drive has: {}",
        drive.dir.display(),
        drive
            .manifest
            .streams
            .iter()
            .map(|(n, s)| format!("{n} ({})", s.topic))
            .collect::<Vec<_>>()
            .join(", ")
    ))
}

#[allow(clippy::too_many_arguments)]
fn evaluate_drive(
    spec: &DriveSpec,
    cfg: &OdometryConfig,
    rule: &PairRule,
    t_max_diff: f64,
    sync: SyncMethod,
    labels: Option<&Path>,
    predictions: Option<&Path>,
    classifier: Option<(&crate::models::TractModel, f64)>,
) -> Result<DriveResult, OdometryError> {
    let drive = Drive::open(&spec.dir)?;
    let name = drive_name(&spec.dir);
    let gt_stream = drive
        .streams_with_role(cfg.reference)
        .first()
        .map(|(_, s)| (*s).clone())
        .ok_or_else(|| {
            missing_role(
                &drive,
                cfg.reference,
                "is the reference every method is scored against",
            )
        })?;
    let gt_full = read_pose_stream(&drive, &gt_stream)?;
    if gt_full.len() < 2 {
        return Err(OdometryError::Config(format!(
            "{}: the ground truth has {} pose(s); at least 2 are needed",
            spec.dir.display(),
            gt_full.len()
        )));
    }
    let gt = project_xy(&gt_full);
    let t0 = gt.stamps[0];
    let mut sources: Vec<(Trajectory, Vec<OdomSample>)> = Vec::new();
    for s in &cfg.sensors {
        let st = drive
            .streams_with_role(s.role)
            .first()
            .map(|(_, s)| (*s).clone())
            .ok_or_else(|| missing_role(&drive, s.role, &format!("sensor `{}` reads", s.name)))?;
        sources.push(read_odometry(&drive, &st)?);
    }
    let env = &cfg.environment;
    let classes = if let Some(p) = predictions {
        Classes::Predictions(read_predictions(p, &env.classes, &name)?)
    } else if let Some(p) = labels {
        let lab = |source: DataError| OdometryError::Labels {
            path: p.to_path_buf(),
            source,
        };
        match env.source {
            EnvironmentSource::Geojson => Classes::Regions(
                Regions::load(p, env).map_err(lab)?,
                Track::load(&drive, &gt_stream, env).map_err(lab)?,
            ),
            EnvironmentSource::Csv => {
                Classes::Intervals(Intervals::load(p, env).map_err(lab)?, name.clone())
            }
            EnvironmentSource::Predictions => {
                Classes::Predictions(read_predictions(p, &env.classes, &name)?)
            }
        }
    } else {
        Classes::None
    };
    let scene = match classifier {
        None => None,
        Some((m, every_s)) => {
            let frames = crate::shared::scene::classify_drive(&drive, m, every_s, &|_, _| {})
                .map_err(|e| OdometryError::Config(e.to_string()))?;
            // The class selects λ, as in the study: blending α with the confidence (what
            // --predictions does) leaves slipping wheels a weight of 1 − c off-road, which
            // tripled the unseen route's error (docs/models.md).
            Some(
                frames
                    .into_iter()
                    .map(|f| (f.time_ns, f.class, 1.0))
                    .collect::<Vec<_>>(),
            )
        }
    };
    let classifier_score = match (&scene, &classes) {
        (Some(p), c) if !matches!(c, Classes::None) => Some(agreement(p, c, env.classes.len())),
        _ => None,
    };
    // Without labels, the classifier's classes are also the drive's (time per class, errors
    // per class); `easf` then needs labels, `easf_classifier` is the classifier's.
    let labelled = !matches!(classes, Classes::None);
    let (classes, scene) = match (classes, scene) {
        (Classes::None, Some(p)) => (
            Classes::Predictions(p.clone()),
            Some(Classes::Predictions(p)),
        ),
        (c, p) => (c, p.map(Classes::Predictions)),
    };
    let class_name = |c: usize| env.classes[c].clone();
    let mut class_seconds: BTreeMap<String, f64> = BTreeMap::new();
    for w in gt.stamps.windows(2) {
        if let Some((c, _)) = classes.at((w[0] * 1e9).round() as i64) {
            *class_seconds.entry(class_name(c)).or_default() += w[1] - w[0];
        }
    }
    let sensor_cfgs = cfg.sensor_configs();
    let start = {
        let p = &gt.poses[0];
        [p.t[0], p.t[1], p.yaw()]
    };
    let run = |alpha: &dyn Fn(f64, usize) -> f64| -> Result<Fused, OdometryError> {
        let srcs: Vec<_> = sensor_cfgs
            .iter()
            .cloned()
            .zip(sources.iter().map(|s| s.1.as_slice()))
            .collect();
        replay(&srcs, &cfg.filter_config(), start, alpha)
            .map_err(|e| OdometryError::Config(format!("{}: {e}", spec.dir.display())))
    };
    let default_l = cfg.default_lambda();
    let lambda_of = |classes: &Classes, t: f64| -> Vec<f64> {
        match classes.at((t * 1e9).round() as i64) {
            Some((c, conf)) => {
                let l = cfg
                    .configurations
                    .get(&env.classes[c])
                    .unwrap_or(&default_l);
                // With a confidence, α blends the class's configuration with the default one.
                l.iter()
                    .zip(&default_l)
                    .map(|(a, d)| conf * a + (1.0 - conf) * d)
                    .collect()
            }
            None => default_l.clone(),
        }
    };
    let lambda_at = |t: f64| lambda_of(&classes, t);
    let scene_lambda_at = |t: f64| lambda_of(scene.as_ref().unwrap_or(&Classes::None), t);
    let has_configs = !cfg.configurations.is_empty();
    let has_classes = !matches!(classes, Classes::None) && has_configs;
    let input = MethodInput {
        cfg,
        sources: &sources,
        run: &run,
        lambda_at: if labelled && has_configs {
            Some(&lambda_at)
        } else {
            None
        },
        classifier_lambda_at: if scene.is_some() && has_configs {
            Some(&scene_lambda_at)
        } else {
            None
        },
    };
    let mut trajs = Vec::new();
    for m in METHODS {
        trajs.extend(m.estimate(&input)?);
    }
    let ctx = |what: &str, e| OdometryError::Metric {
        what: format!("{}: {what} against {}", spec.dir.display(), cfg.reference),
        source: e,
    };
    let mut methods = Vec::new();
    for Estimate {
        name: mname,
        traj,
        counts: sensors,
    } in trajs
    {
        let a = associate(&gt, &traj, t_max_diff, 0.0, sync, false).map_err(|e| ctx(&mname, e))?;
        let (rpe_s, ape_s, errs, _) =
            metrics(&a.reference, &a.estimate, rule, false, Alignment::Se3)
                .map_err(|e| ctx(&mname, e))?;
        let ids = &errs.pairs;
        let mut series = Vec::with_capacity(ids.len());
        let mut by_class: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        for (k, &(i, j)) in ids.iter().enumerate() {
            let ti = a.estimate.stamps[i];
            let c = classes.at((ti * 1e9).round() as i64).map(|c| c.0);
            if let Some(c) = c {
                by_class
                    .entry(class_name(c))
                    .or_default()
                    .push(errs.trans_m[k]);
            }
            series.push((
                a.estimate.stamps[j] - t0,
                errs.trans_m[k],
                errs.rot_deg[k],
                c,
            ));
        }
        methods.push(MethodResult {
            method: mname,
            matched: a.estimate.len(),
            rpe: rpe_s,
            ape: ape_s,
            per_class: by_class
                .iter()
                .map(|(k, v)| (k.clone(), Stats::of(v)))
                .collect(),
            series,
            traj,
            sensors,
        });
    }
    let autolabels = if has_classes && cfg.autolabel.enabled {
        autolabel(cfg, &gt, t_max_diff, &run)?
    } else {
        Vec::new()
    };
    let quality = if cfg.driving_quality.enabled {
        Some(super::quality::evaluate(
            &drive,
            &cfg.driving_quality,
            Some(&gt),
        )?)
    } else {
        None
    };
    Ok(DriveResult {
        name,
        route: spec.route.clone().unwrap_or_else(|| drive_name(&spec.dir)),
        t0,
        duration_s: gt.stamps.last().unwrap_or(&t0) - t0,
        distance_m: gt.distances().last().copied().unwrap_or(0.0),
        gt,
        class_seconds,
        methods,
        autolabels,
        quality,
        classifier: classifier_score,
    })
}

/// The classifier's frames scored against the label source at their times.
fn agreement(pred: &[(i64, usize, f64)], labels: &Classes, n: usize) -> ClassifierScore {
    let mut confusion = vec![vec![0usize; n]; n];
    let (mut labelled, mut agree) = (0, 0);
    for &(t, c, _) in pred {
        if let Some((l, _)) = labels.at(t) {
            labelled += 1;
            agree += usize::from(l == c);
            confusion[l][c] += 1;
        }
    }
    ClassifierScore {
        frames: pred.len(),
        labelled,
        accuracy: if labelled == 0 {
            f64::NAN
        } else {
            agree as f64 / labelled as f64
        },
        confusion,
    }
}

/// Per segment of `segment_s`, the class whose configuration (run on the whole drive) has
/// the lowest relative translation error over that segment against ground truth.
fn autolabel(
    cfg: &OdometryConfig,
    gt: &Trajectory,
    t_max_diff: f64,
    run: &Runner,
) -> Result<Vec<(f64, f64, String, f64)>, OdometryError> {
    let classes: Vec<&String> = cfg
        .environment
        .classes
        .iter()
        .filter(|c| cfg.configurations.contains_key(*c))
        .collect();
    let mut candidates: Vec<(String, Trajectory)> = Vec::new();
    for c in classes {
        let l = cfg.configurations[c].clone();
        if candidates.iter().any(|(n, _)| cfg.configurations[n] == l) {
            continue;
        }
        let f = run(&|_, k| l[k])?;
        candidates.push((c.clone(), fused_traj(&f)));
    }
    let mut assoc = Vec::new();
    for (n, t) in &candidates {
        let a = associate(gt, t, t_max_diff, 0.0, SyncMethod::Nearest, false).map_err(|e| {
            OdometryError::Metric {
                what: format!("autolabel candidate `{n}`"),
                source: e,
            }
        })?;
        assoc.push(a);
    }
    let (start, end) = (gt.stamps[0], *gt.stamps.last().unwrap());
    let seg = cfg.autolabel.segment_s;
    let mut out = Vec::new();
    let mut a = start;
    while a + seg <= end + 1e-9 {
        let b = a + seg;
        let mut best: Option<(usize, f64)> = None;
        for (k, asc) in assoc.iter().enumerate() {
            let s = &asc.estimate.stamps;
            let i = s.partition_point(|&x| x < a);
            let j = s.partition_point(|&x| x <= b).saturating_sub(1);
            if i >= s.len() || j <= i {
                continue;
            }
            let e = ugv_algo::traj::metrics::relative_error(
                &asc.reference.poses[i],
                &asc.reference.poses[j],
                &asc.estimate.poses[i],
                &asc.estimate.poses[j],
            )
            .translation_norm();
            if best.is_none_or(|(_, be)| e < be) {
                best = Some((k, e));
            }
        }
        if let Some((k, e)) = best {
            out.push((a, b, candidates[k].0.clone(), e));
        }
        a = b;
    }
    Ok(out)
}

/// A method's table cell: mean ± std of the RPE translation.
pub fn cell(s: &Stats) -> String {
    format!("{:.3} ± {:.3}", s.mean, s.std)
}

/// The `report.json` fragment of one method.
pub fn method_json(m: &MethodResult) -> Value {
    json!({
        "method": m.method,
        "matched": m.matched,
        "rpe": m.rpe,
        "ape": m.ape,
        "per_class": m.per_class,
        "sensors": m.sensors,
    })
}
