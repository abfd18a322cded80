//! `ugvdata evaluate-odometry --est E --ref R`: evo-compatible metrics of one trajectory
//! against another.

use std::path::PathBuf;

use serde::Serialize;
use ugv_algo::traj::align::{align, Alignment};
use ugv_algo::traj::associate::{associate, SyncMethod};
use ugv_algo::traj::kitti::{segment_drift, Drift};
use ugv_algo::traj::metrics::{
    ape_translation, pair_ids, rpe, DeltaUnit, PairRule, RelativeErrors, Stats,
};
use ugv_algo::traj::{TrajError, Trajectory};

use super::trajio::{read_file, TrajFormat};
use super::OdometryError;

/// What to compare and how.
#[derive(Debug, Clone)]
pub struct Request {
    /// Estimated trajectory file.
    pub est: PathBuf,
    /// Reference trajectory file.
    pub reference: PathBuf,
    /// File layout of both.
    pub format: TrajFormat,
    /// RPE pairing.
    pub pairs: PairRule,
    /// Pick RPE pairs on the reference instead of the estimate (evo's `--pairs_from_reference`).
    pub pairs_from_reference: bool,
    /// Alignment before APE (RPE is computed unaligned, as evo's RPE without `--align`).
    pub align: Alignment,
    /// Association tolerance (s).
    pub t_max_diff: f64,
    /// Added to the estimate's stamps before association (s).
    pub t_offset: f64,
    /// Nearest stamp or interpolation.
    pub sync: SyncMethod,
    /// Also compute KITTI segment drift (default for KITTI files).
    pub kitti_drift: bool,
    /// Accept repeated stamps (the earlier pose wins), as evo does.
    pub allow_duplicates: bool,
    /// Two passes over the files instead of holding them (`None`: by size, see
    /// [`STREAM_ABOVE_BYTES`]); KITTI files and KITTI drift are always held.
    pub streaming: Option<bool>,
}

/// Translation and rotation statistics of the RPE.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct RpeStats {
    /// Translation error (m).
    pub trans_m: Stats,
    /// Rotation error (deg).
    pub rot_deg: Stats,
}

/// Translation statistics of the APE.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct ApeStats {
    /// Position error (m).
    pub trans_m: Stats,
}

/// The `--json` summary of the standalone form.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Schema id.
    pub schema: &'static str,
    /// Estimate file.
    pub est: String,
    /// Reference file.
    pub reference: String,
    /// Poses read.
    pub est_poses: usize,
    /// Poses read.
    pub ref_poses: usize,
    /// Associated pose pairs.
    pub matched: usize,
    /// Poses of the sparser trajectory without a partner.
    pub unmatched: usize,
    /// Repeated stamps accepted with --allow-duplicate-stamps (estimate, reference).
    pub duplicate_stamps: [usize; 2],
    /// The delta and how pairs were chosen.
    pub delta: DeltaJson,
    /// Alignment used for APE.
    pub align: &'static str,
    /// Umeyama scale (1 without Sim(3)).
    pub align_scale: f64,
    /// Relative pose error.
    pub rpe: RpeStats,
    /// Absolute pose error.
    pub ape: ApeStats,
    /// KITTI drift over 100–800 m segments, when computed.
    pub kitti: Option<KittiJson>,
    /// Wall time of each phase (s): reading and parsing both files, association, metrics.
    pub timing_s: Timing,
}

/// Wall time per phase (not part of the result; varies run to run).
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    /// Reading and parsing both files.
    pub read: f64,
    /// Association by time.
    pub associate: f64,
    /// RPE, alignment, APE, statistics (and KITTI drift).
    pub metrics: f64,
}

/// How RPE pairs were chosen.
#[derive(Debug, Clone, Serialize)]
pub struct DeltaJson {
    /// Delta value.
    pub value: f64,
    /// Unit.
    pub unit: &'static str,
    /// All start poses or consecutive pairs.
    pub all_pairs: bool,
    /// Pairs evaluated.
    pub pairs: usize,
}

/// KITTI drift: the average and each segment length.
#[derive(Debug, Clone, Serialize)]
pub struct KittiJson {
    /// Over all segments.
    pub average: Drift,
    /// Per segment length.
    pub lengths: Vec<Drift>,
}

/// Schema id of the standalone report.
pub const SCHEMA: &str = "ugvdata/odometry-metrics/1";

/// Name of an alignment in reports.
pub fn align_name(a: Alignment) -> &'static str {
    match a {
        Alignment::None => "none",
        Alignment::Se3 => "se3",
        Alignment::Sim3 => "sim3",
    }
}

/// Metrics of `est` against `reference` once associated: the shared core of both forms.
/// Returns the statistics, the per-pair errors and the alignment scale.
pub fn metrics(
    reference: &Trajectory,
    est: &Trajectory,
    pairs: &PairRule,
    pairs_from_reference: bool,
    how: Alignment,
) -> Result<(RpeStats, ApeStats, RelativeErrors, f64), TrajError> {
    if est.len() < 2 {
        return Err(TrajError::TooFew {
            what: "evaluation",
            needed: 2,
            got: est.len(),
        });
    }
    // RPE and APE do not depend on each other: one core each. Every number is computed as it
    // would be sequentially, so the report is the same on any thread count.
    let (rpe_part, ape_part) = rayon::join(
        || -> Result<_, TrajError> {
            let ids = pair_ids(if pairs_from_reference { reference } else { est }, pairs)?;
            let r = rpe(reference, est, &ids)?;
            let stats = RpeStats {
                trans_m: Stats::of(&r.trans_m),
                rot_deg: Stats::of(&r.rot_deg),
            };
            Ok((stats, r))
        },
        || -> Result<_, TrajError> {
            let (aligned, u) = align(reference, est, how)?;
            let ape = ape_translation(reference, &aligned)?;
            Ok((Stats::of(&ape), u.s))
        },
    );
    let (rpe_stats, r) = rpe_part?;
    let (ape_stats, scale) = ape_part?;
    Ok((rpe_stats, ApeStats { trans_m: ape_stats }, r, scale))
}

/// What either evaluator found, before it is put in a [`Report`].
#[derive(Debug, Clone)]
pub struct Summary {
    /// Poses read from the estimate.
    pub est_poses: usize,
    /// Poses read from the reference.
    pub ref_poses: usize,
    /// Associated pose pairs.
    pub matched: usize,
    /// Poses of the sparser trajectory without a partner.
    pub unmatched: usize,
    /// Repeated stamps (estimate, reference).
    pub duplicate_stamps: [usize; 2],
    /// RPE statistics.
    pub rpe: RpeStats,
    /// APE statistics.
    pub ape: ApeStats,
    /// RPE pairs evaluated.
    pub pairs: usize,
    /// Umeyama scale.
    pub scale: f64,
    /// KITTI drift, when computed.
    pub kitti: Option<KittiJson>,
    /// Seconds reading, associating, computing metrics.
    pub read_s: f64,
    /// See `read_s`.
    pub associate_s: f64,
    /// See `read_s`.
    pub metrics_s: f64,
}

/// Text bytes of both files above which TUM files are evaluated in two passes instead of in
/// memory: the in-memory form holds ~580 MB per million poses, the two-pass one ~100 MB, and
/// takes longer by a second parse of each file.
pub const STREAM_ABOVE_BYTES: u64 = 512 << 20;

/// Runs the standalone comparison: TUM files above [`STREAM_ABOVE_BYTES`] in two passes
/// ([`super::streamed`]), others (and KITTI drift, which needs every pose) in memory. Both
/// give the same report.
pub fn evaluate(req: &Request) -> Result<Report, OdometryError> {
    let size = |p: &std::path::Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let kitti = req.kitti_drift || req.format == TrajFormat::Kitti;
    let stream = match req.streaming {
        Some(on) => on && !kitti,
        None => !kitti && size(&req.est) + size(&req.reference) > STREAM_ABOVE_BYTES,
    };
    let s = if stream {
        super::streamed::evaluate(req)?
    } else {
        in_memory(req)?
    };
    Ok(Report {
        schema: SCHEMA,
        est: req.est.display().to_string(),
        reference: req.reference.display().to_string(),
        est_poses: s.est_poses,
        ref_poses: s.ref_poses,
        matched: s.matched,
        unmatched: s.unmatched,
        duplicate_stamps: s.duplicate_stamps,
        delta: DeltaJson {
            value: req.pairs.delta,
            unit: req.pairs.unit.name(),
            all_pairs: req.pairs.all_pairs,
            pairs: s.pairs,
        },
        align: align_name(req.align),
        align_scale: s.scale,
        rpe: s.rpe,
        ape: s.ape,
        kitti: s.kitti,
        timing_s: Timing {
            read: s.read_s,
            associate: s.associate_s,
            metrics: s.metrics_s,
        },
    })
}

/// Both trajectories read whole, associated and evaluated in memory.
fn in_memory(req: &Request) -> Result<Summary, OdometryError> {
    let t0 = std::time::Instant::now();
    // Both files at once: each parse is parallel, but their conversion to poses and the stamp
    // checks are not. An error in the estimate is reported first, as when read one by one.
    let (est_full, ref_full) = rayon::join(
        || read_file(&req.est, req.format, req.allow_duplicates),
        || read_file(&req.reference, req.format, req.allow_duplicates),
    );
    let (est_full, ref_full) = (est_full?, ref_full?);
    let ctx = |e: TrajError| OdometryError::Metric {
        what: format!("{} against {}", req.est.display(), req.reference.display()),
        source: e,
    };
    let t1 = std::time::Instant::now();
    let (reference, est, unmatched) = if est_full.is_timed() && ref_full.is_timed() {
        let a = associate(
            &ref_full,
            &est_full,
            req.t_max_diff,
            req.t_offset,
            req.sync,
            req.allow_duplicates,
        )
        .map_err(ctx)?;
        (a.reference, a.estimate, a.unmatched)
    } else {
        if est_full.len() != ref_full.len() {
            return Err(ctx(TrajError::LengthMismatch {
                reference: ref_full.len(),
                estimate: est_full.len(),
            }));
        }
        (
            std::borrow::Cow::Borrowed(&ref_full),
            std::borrow::Cow::Borrowed(&est_full),
            0,
        )
    };
    let t2 = std::time::Instant::now();
    let (rpe, ape, errs, scale) = metrics(
        &reference,
        &est,
        &req.pairs,
        req.pairs_from_reference,
        req.align,
    )
    .map_err(ctx)?;
    let kitti = if req.kitti_drift || req.format == TrajFormat::Kitti {
        match segment_drift(&reference, &est, 10) {
            Ok((average, lengths)) => Some(KittiJson { average, lengths }),
            Err(TrajError::NoPairs { .. }) => None, // shorter than 100 m: no segment
            Err(e) => return Err(ctx(e)),
        }
    } else {
        None
    };
    Ok(Summary {
        est_poses: est_full.len(),
        ref_poses: ref_full.len(),
        matched: est.len(),
        unmatched,
        duplicate_stamps: [est_full.duplicate_stamps(), ref_full.duplicate_stamps()],
        rpe,
        ape,
        pairs: errs.pairs.len(),
        scale,
        kitti,
        read_s: (t1 - t0).as_secs_f64(),
        associate_s: (t2 - t1).as_secs_f64(),
        metrics_s: t2.elapsed().as_secs_f64(),
    })
}

/// The human-readable summary.
pub fn text(r: &Report) -> String {
    let row = |name: &str, s: &Stats, unit: &str| {
        format!(
            "  {name:<14} rmse {:>10.6}  mean {:>10.6}  median {:>10.6}  std {:>10.6}  min {:>10.6}  max {:>10.6}  n {} {unit}\n",
            s.rmse, s.mean, s.median, s.std, s.min, s.max, s.n
        )
    };
    let mut s = format!(
        "{} vs {}: {} matched poses ({} of the sparser unmatched), {} pairs at delta {} {}\n",
        r.est, r.reference, r.matched, r.unmatched, r.delta.pairs, r.delta.value, r.delta.unit
    );
    s += &row("RPE trans (m)", &r.rpe.trans_m, "");
    s += &row("RPE rot (deg)", &r.rpe.rot_deg, "");
    s += &row(&format!("APE {} (m)", r.align), &r.ape.trans_m, "");
    if let Some(k) = &r.kitti {
        s += &format!(
            "  KITTI drift    {:.4} % translation, {:.6} deg/m over {} segments\n",
            k.average.trans_pct, k.average.rot_deg_per_m, k.average.segments
        );
    }
    s
}

/// The unit of a `--delta-unit` argument.
pub fn unit_of(s: &str) -> Option<DeltaUnit> {
    match s {
        "f" | "frames" => Some(DeltaUnit::Frames),
        "m" | "meters" | "metres" => Some(DeltaUnit::Meters),
        "s" | "seconds" => Some(DeltaUnit::Seconds),
        _ => None,
    }
}
