//! `ugvdata evaluate-odometry`: score trajectories (standalone form) or replay fusion over
//! drives (drive form).

use std::path::PathBuf;

use anyhow::Context;

use ugv_algo::traj::align::Alignment;
use ugv_algo::traj::associate::SyncMethod;
use ugv_algo::traj::metrics::{DeltaUnit, PairRule};
use ugvdata::exit;
use ugvdata::stages::odometry::standalone;
use ugvdata::stages::{dataset, odometry};

use super::term::{print_json, print_out};

/// Arguments of `evaluate-odometry` (drive form or standalone form).
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata evaluate-odometry --est est.tum --ref gt.tum                      # RPE over 10 s, all pairs\n  \
ugvdata evaluate-odometry --est vo.tum --ref gt.tum --delta 1 --delta-unit frames --align se3 --json\n  \
ugvdata evaluate-odometry --est 00_est.txt --ref 00_gt.txt --format kitti   # + KITTI segment drift\n  \
ugvdata evaluate-odometry --est big_est.tum --ref big_gt.tum --stream always # two passes, flat memory\n  \
ugvdata evaluate-odometry --pipeline pipelines/campus-odometry.toml --drives drives/a@training drives/b@unseen \\\n      --labels sim/a/regions.geojson --out reports/easf\n  \
ugvdata evaluate-odometry --pipeline P --part --drives drives/a --out parts/a   # work units (docs/scale.md)\n  \
ugvdata evaluate-odometry --pipeline P --merge parts/a parts/b --out reports/easf\n\n\
Metrics follow evo's definitions (association by nearest stamp within --t-max-diff, RPE \
E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j) unaligned, APE after optional Umeyama alignment) and agree \
with evo 1.38.1 to rounding; deltas in seconds pair poses Δt apart as in Burgard et al. 2009. \
The drive form runs wheel odometry, visual odometry, a rigid EKF (λ = all ones) and \
environment-aware fusion (λ per class from --labels or --predictions) and writes report.md, \
report.json, SVG/PNG plots and every trajectory as TUM.")]
pub struct OdoArgs {
    /// Estimated trajectory file (standalone form).
    #[arg(long, requires = "reference", conflicts_with_all = ["pipeline", "drives"])]
    est: Option<PathBuf>,
    /// Reference (ground-truth) trajectory file (standalone form).
    #[arg(long = "ref", requires = "est")]
    reference: Option<PathBuf>,
    /// Layout of --est and --ref.
    #[arg(long, value_enum, default_value = "tum")]
    format: odometry::trajio::TrajFormat,
    /// RPE delta [default: 10 s for TUM, 1 frame for KITTI].
    #[arg(long)]
    delta: Option<f64>,
    /// Unit of --delta: s, m or frames.
    #[arg(long, value_parser = ["s", "m", "frames"])]
    delta_unit: Option<String>,
    /// RPE pairs: every start pose, or consecutive non-overlapping pairs [default: all for s, consecutive otherwise, as evo].
    #[arg(long, value_parser = ["all", "consecutive"])]
    pairs: Option<String>,
    /// Tolerance of metre and second deltas, relative to the delta.
    #[arg(long, default_value_t = 0.1)]
    rel_tol: f64,
    /// Choose RPE pairs on the reference instead of the estimate.
    #[arg(long)]
    pairs_from_reference: bool,
    /// Alignment before APE.
    #[arg(long, value_parser = ["none", "se3", "sim3"], default_value = "none")]
    align: String,
    /// Association tolerance in seconds.
    #[arg(long, default_value_t = 0.01)]
    t_max_diff: f64,
    /// Seconds added to the estimate's stamps before association.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    t_offset: f64,
    /// Association: nearest stamp, or interpolation of the denser trajectory.
    #[arg(long, value_parser = ["nearest", "interpolate"], default_value = "nearest")]
    sync: String,
    /// Also report KITTI segment drift (always for --format kitti).
    #[arg(long)]
    kitti_drift: bool,
    /// Accept repeated stamps (the earlier pose is matched, as evo does) instead of refusing them.
    #[arg(long)]
    allow_duplicate_stamps: bool,
    /// Standalone TUM form: read each file twice instead of holding both trajectories
    /// (~100 MB instead of ~580 MB per million poses, same numbers); auto above 512 MiB of text.
    #[arg(long, value_parser = ["auto", "always", "never"], default_value = "auto")]
    stream: String,
    /// Pipeline config with an [odometry] section (drive form).
    #[arg(long)]
    pipeline: Option<PathBuf>,
    /// Drive stores, optionally tagged with a route: DIR@ROUTE (drive form).
    #[arg(long, num_args = 1.., requires = "pipeline")]
    drives: Vec<String>,
    /// Report directory to create (drive form).
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// Replace an earlier report in --out (drive form).
    #[arg(long)]
    force: bool,
    /// GeoJSON regions or CSV intervals giving each time's environment class.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Classifier predictions CSV (time_s,class[,confidence[,drive]]) instead of --labels.
    #[arg(long, conflicts_with = "labels")]
    predictions: Option<PathBuf>,
    /// Scene classifier (ONNX, examples/train/train_classifier.py) run over each drive's camera
    /// frames: EASF selects λ from it (`easf_classifier`, beside `easf` when --labels is given,
    /// with the classifier's accuracy against the labels).
    #[arg(long, conflicts_with = "predictions", value_name = "MODEL")]
    classifier: Option<PathBuf>,
    /// The classifier looks at most at one frame per this many seconds (the study: 15 Hz).
    #[arg(long, default_value_t = 1.0 / 15.0, value_name = "SECONDS")]
    classify_every: f64,
    /// Write a part (the map step: each drive's results, no report) for --drives.
    #[arg(long, requires = "drives")]
    part: bool,
    /// Merge parts (the reduce step) into the report at --out; drives are listed in the
    /// parts' order, as a single run lists them in --drives order.
    #[arg(long, num_args = 1.., value_name = "PART", conflicts_with_all = ["drives", "labels", "predictions"], requires = "pipeline")]
    merge: Vec<PathBuf>,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Runs the standalone form when --est and --ref are given, else the drive form.
pub fn run(a: OdoArgs) -> anyhow::Result<i32> {
    let rule = pair_rule(&a)?;
    if let (Some(est), Some(reference)) = (a.est.clone(), a.reference.clone()) {
        return standalone(&a, est, reference, rule);
    }
    drive(&a, rule)
}

/// The RPE pairing from --delta, --delta-unit, --pairs and --rel-tol, with evo's defaults.
fn pair_rule(a: &OdoArgs) -> anyhow::Result<PairRule> {
    let kitti = a.format == odometry::trajio::TrajFormat::Kitti;
    let unit = match a.delta_unit.as_deref() {
        Some(u) => standalone::unit_of(u).context("bad --delta-unit")?,
        None if kitti => DeltaUnit::Frames,
        None => DeltaUnit::Seconds,
    };
    let delta = a.delta.unwrap_or(match unit {
        DeltaUnit::Seconds => 10.0,
        DeltaUnit::Meters => 10.0,
        DeltaUnit::Frames => 1.0,
    });
    if !(delta > 0.0 && delta.is_finite()) || (unit == DeltaUnit::Frames && delta.fract() != 0.0) {
        anyhow::bail!("--delta {delta}: expected a positive number (a whole number of frames)");
    }
    let all_pairs = match a.pairs.as_deref() {
        Some(p) => p == "all",
        None => unit == DeltaUnit::Seconds,
    };
    Ok(PairRule {
        delta,
        unit,
        all_pairs,
        rel_tol: a.rel_tol,
    })
}

/// The standalone form: compare the trajectory files `est` and `reference`.
fn standalone(
    a: &OdoArgs,
    est: PathBuf,
    reference: PathBuf,
    rule: PairRule,
) -> anyhow::Result<i32> {
    let align = match a.align.as_str() {
        "se3" => Alignment::Se3,
        "sim3" => Alignment::Sim3,
        _ => Alignment::None,
    };
    let sync = if a.sync == "interpolate" {
        SyncMethod::Interpolate
    } else {
        SyncMethod::Nearest
    };
    let kitti = a.format == odometry::trajio::TrajFormat::Kitti || a.kitti_drift;
    if a.stream == "always" && kitti {
        anyhow::bail!(
            "--stream always reads TUM files twice instead of holding them; KITTI files and \
             --kitti-drift need every pose held (segment drift looks up to 800 m ahead)"
        );
    }
    let req = standalone::Request {
        est,
        reference,
        format: a.format,
        pairs: rule,
        pairs_from_reference: a.pairs_from_reference,
        align,
        t_max_diff: a.t_max_diff,
        t_offset: a.t_offset,
        sync,
        kitti_drift: a.kitti_drift,
        allow_duplicates: a.allow_duplicate_stamps,
        streaming: match a.stream.as_str() {
            "always" => Some(true),
            "never" => Some(false),
            _ => None,
        },
    };
    let r = standalone::evaluate(&req)?;
    if a.json {
        print_json(&r)?;
    } else {
        print_out(&standalone::text(&r))?;
    }
    Ok(exit::OK)
}

/// The drive form: replay odometry and fusion over drive stores and write a report directory.
fn drive(a: &OdoArgs, rule: PairRule) -> anyhow::Result<i32> {
    let (Some(pipeline), Some(out)) = (a.pipeline.clone(), a.out.clone()) else {
        anyhow::bail!(
            "give either --est FILE --ref FILE, or --pipeline FILE --drives DIR... --out DIR"
        );
    };
    // Without --delta the pipeline config's [odometry] pairing applies.
    let rule = a.delta.map(|_| rule);
    if !a.merge.is_empty() {
        let req = odometry::part::MergeRequest {
            pipeline,
            parts: a.merge.clone(),
            out: out.clone(),
            rule,
            t_max_diff: a.t_max_diff,
            force: a.force,
        };
        let r = odometry::part::merge(&req)
            .with_context(|| format!("merging odometry parts into {}", out.display()))?;
        if a.json {
            print_json(&r.summary)?;
        } else {
            print_out(&r.text)?;
        }
        return Ok(exit::OK);
    }
    if a.drives.is_empty() {
        anyhow::bail!("--pipeline needs --drives DIR... (or --merge PART...)");
    }
    let req = odometry::drive::Request {
        pipeline,
        drives: a
            .drives
            .iter()
            .map(|d| dataset::DriveSpec::parse(d))
            .collect(),
        out: out.clone(),
        labels: a.labels.clone(),
        predictions: a.predictions.clone(),
        classifier: a.classifier.clone(),
        classify_every_s: a.classify_every,
        rule,
        t_max_diff: a.t_max_diff,
        force: a.force,
    };
    if a.part {
        let o = odometry::part::evaluate_part(&req)
            .with_context(|| format!("evaluating odometry part {}", out.display()))?;
        if a.json {
            print_json(&o)?;
        } else {
            print_out(&format!(
                "{}: part with drives {}\n",
                o.out,
                o.drives.join(", ")
            ))?;
        }
        return Ok(exit::OK);
    }
    let r = odometry::drive::evaluate(&req)
        .with_context(|| format!("evaluating odometry into {}", out.display()))?;
    if a.json {
        print_json(&r.summary)?;
    } else {
        print_out(&r.text)?;
    }
    Ok(exit::OK)
}
