//! The standalone comparison of two TUM files without holding either trajectory: two passes
//! over each file instead of a copy of each in memory, so 10 M poses fit in well under
//! 1.5 GB (the in-memory form needs ~5.7 GB: text, rows and 3×3 matrices of both files).
//!
//! Pass 1 keeps stamps and positions (32 B a pose): association, the RPE pairs (from stamps
//! or travelled distance), the Umeyama alignment and the APE need nothing else. Pass 2 parses
//! both files again and feeds the matched full poses through a window as long as one RPE
//! pair. Every number is computed by the same functions, in the same order, as
//! [`super::standalone::metrics`], so the report is bit for bit the in-memory one (a test
//! compares them on every sync method, alignment and pair rule).

use std::borrow::Cow;

use ugv_algo::traj::align::{umeyama, Alignment};
use ugv_algo::traj::associate::{lerp3, matching, Matching, Pick};
use ugv_algo::traj::metrics::{pair_ids_of, rpe_streamed, RelativeErrors, Stats};
use ugv_algo::traj::pose::{norm3, slerp_wxyz};
use ugv_algo::traj::{check_stamps, duplicate_stamps, Pose, TrajError};
use ugv_formats::trajfile::TumRow;

use super::standalone::{ApeStats, Request, RpeStats, Summary};
use super::trajio::TumStream;
use super::OdometryError;

/// What pass 1 keeps of a file.
#[derive(Default)]
struct Lean {
    stamps: Vec<f64>,
    pos: Vec<[f64; 3]>,
    /// Size and modification time when pass 1 read it: pass 2 refuses a file that changed.
    identity: Option<(u64, std::time::SystemTime)>,
}

/// A file's size and modification time.
fn identity(path: &std::path::Path) -> Result<Option<(u64, std::time::SystemTime)>, OdometryError> {
    let m = std::fs::metadata(path).map_err(|e| OdometryError::Io(path.to_path_buf(), e))?;
    Ok(m.modified().ok().map(|t| (m.len(), t)))
}

/// Runs the comparison of `req` (TUM files) in two passes.
pub fn evaluate(req: &Request) -> Result<Summary, OdometryError> {
    let t0 = std::time::Instant::now();
    let (est, reference) = rayon::join(
        || scan(&req.est, req.allow_duplicates),
        || scan(&req.reference, req.allow_duplicates),
    );
    let (est, reference) = (est?, reference?);
    let ctx = |e: TrajError| OdometryError::Metric {
        what: format!("{} against {}", req.est.display(), req.reference.display()),
        source: e,
    };
    let t1 = std::time::Instant::now();
    let m = matching(
        &reference.stamps,
        &est.stamps,
        req.t_max_diff,
        req.t_offset,
        req.sync,
        req.allow_duplicates,
    )
    .map_err(ctx)?;
    let matched = m.matched;
    let (pick_ref, pick_est) = m.picks();
    let ref_pos = positions(&reference, pick_ref);
    let est_pos = positions(&est, pick_est);
    let t2 = std::time::Instant::now();
    if matched < 2 {
        return Err(ctx(TrajError::TooFew {
            what: "evaluation",
            needed: 2,
            got: matched,
        }));
    }
    // The pairs are picked on the matched poses of one side, from what the rules read.
    let (side, pick, pos) = if req.pairs_from_reference {
        (&reference, pick_ref, &ref_pos)
    } else {
        (&est, pick_est, &est_pos)
    };
    let ids = pair_ids_of(matched, &stamps(side, pick), |k| pos[k], &req.pairs);
    let (rpe_part, ape_part) = rayon::join(
        || -> Result<_, OdometryError> {
            let ids = ids.map_err(ctx)?;
            for (path, lean) in [(&req.est, &est), (&req.reference, &reference)] {
                if identity(path)? != lean.identity {
                    return Err(OdometryError::File {
                        path: path.clone(),
                        detail: "changed between the two passes of the evaluation (its size \
                                 or modification time differs): run it again"
                            .into(),
                    });
                }
            }
            let r = second_pass(req, &m, ids)?;
            let stats = RpeStats {
                trans_m: Stats::of(&r.trans_m),
                rot_deg: Stats::of(&r.rot_deg),
            };
            Ok((stats, r.pairs.len()))
        },
        || ape(&ref_pos, &est_pos, req.align).map_err(ctx),
    );
    let (rpe, pairs) = rpe_part?;
    let (ape_errors, scale) = ape_part?;
    Ok(Summary {
        est_poses: est.stamps.len(),
        ref_poses: reference.stamps.len(),
        matched,
        unmatched: m.unmatched,
        duplicate_stamps: [
            duplicate_stamps(&est.stamps),
            duplicate_stamps(&reference.stamps),
        ],
        rpe,
        ape: ApeStats {
            trans_m: Stats::of(&ape_errors),
        },
        pairs,
        scale,
        kitti: None,
        read_s: (t1 - t0).as_secs_f64(),
        associate_s: (t2 - t1).as_secs_f64(),
        metrics_s: t2.elapsed().as_secs_f64(),
    })
}

/// Pass 1 over a file: its stamps (checked as [`super::trajio::read_file`] checks them) and
/// positions.
fn scan(path: &std::path::Path, allow_duplicates: bool) -> Result<Lean, OdometryError> {
    let mut lean = Lean {
        identity: identity(path)?,
        ..Lean::default()
    };
    let mut rows = TumStream::open(path)?;
    while let Some(batch) = rows.next_batch()? {
        if lean.stamps.is_empty() {
            // Once, from the first batch's bytes per row: growing 10 M-pose vectors by
            // doubling copied them ~twice over; pages reserved and never written cost nothing.
            let hint = batch.len() + rows.rows_left_hint();
            lean.stamps.reserve(hint);
            lean.pos.reserve(hint);
        }
        lean.stamps.extend(batch.iter().map(|r| r.t));
        lean.pos.extend(batch.iter().map(|r| r.xyz));
    }
    check_stamps(&lean.stamps, allow_duplicates)
        .map_err(|e| super::trajio::stamp_error(path, &e))?;
    Ok(lean)
}

/// The matched positions of one side.
fn positions<'a>(lean: &'a Lean, pick: Pick) -> Cow<'a, [[f64; 3]]> {
    match pick {
        Pick::All => Cow::Borrowed(&lean.pos),
        Pick::Ids(ids) => ids.iter().map(|&i| lean.pos[i]).collect(),
        Pick::Interpolate { weights, .. } => weights
            .iter()
            .map(|&(i, f)| lerp3(&lean.pos[i - 1], &lean.pos[i], f))
            .collect(),
    }
}

/// The matched stamps of one side.
fn stamps<'a>(lean: &'a Lean, pick: Pick<'a>) -> Cow<'a, [f64]> {
    match pick {
        Pick::All => Cow::Borrowed(&lean.stamps),
        Pick::Ids(ids) => ids.iter().map(|&i| lean.stamps[i]).collect(),
        Pick::Interpolate { at, .. } => Cow::Borrowed(at),
    }
}

/// Translation APE after alignment, as `align` then `ape_translation` compute it, from the
/// positions alone (the aligned translation does not depend on the rotation); and the scale.
fn ape(
    reference: &[[f64; 3]],
    estimate: &[[f64; 3]],
    how: Alignment,
) -> Result<(Vec<f64>, f64), TrajError> {
    let err = |e: [f64; 3], r: &[f64; 3]| norm3([e[0] - r[0], e[1] - r[1], e[2] - r[2]]);
    if how == Alignment::None {
        let errors = estimate.iter().zip(reference).map(|(e, r)| err(*e, r));
        return Ok((errors.collect(), 1.0));
    }
    let u = umeyama(estimate, reference, how == Alignment::Sim3)?;
    let tf = Pose { r: u.r, t: u.t };
    let errors = estimate
        .iter()
        .zip(reference)
        .map(|(e, r)| err(tf.apply([e[0] * u.s, e[1] * u.s, e[2] * u.s]), r))
        .collect();
    Ok((errors, u.s))
}

/// Pass 2: both files again, their matched poses in order through the RPE window.
fn second_pass(
    req: &Request,
    m: &Matching,
    pairs: Vec<(usize, usize)>,
) -> Result<RelativeErrors, OdometryError> {
    let (pick_ref, pick_est) = m.picks();
    let mut reference = MatchedPoses::new(TumStream::open(&req.reference)?, pick_ref);
    let mut est = MatchedPoses::new(TumStream::open(&req.est)?, pick_est);
    rpe_streamed(
        pairs,
        || Ok(reference.next()?.zip(est.next()?)),
        |k| OdometryError::File {
            path: req.est.clone(),
            detail: format!(
                "the second read ended before matched pose {k}: did {} or {} change during \
                 the evaluation?",
                req.est.display(),
                req.reference.display()
            ),
        },
    )
}

/// One side's matched poses, built in order from a second read of its file.
struct MatchedPoses<'a> {
    rows: TumStream,
    pick: Pick<'a>,
    /// Next matched index.
    k: usize,
    /// The batch being read and the file index of its first row.
    batch: Vec<TumRow>,
    batch_start: usize,
    /// The rows at file indices `at - 1` and `at` (interpolation needs both).
    prev: Option<TumRow>,
    cur: Option<TumRow>,
    at: Option<usize>,
}

impl<'a> MatchedPoses<'a> {
    fn new(rows: TumStream, pick: Pick<'a>) -> MatchedPoses<'a> {
        MatchedPoses {
            rows,
            pick,
            k: 0,
            batch: Vec::new(),
            batch_start: 0,
            prev: None,
            cur: None,
            at: None,
        }
    }

    /// Moves to file index `i` (never backwards); false when the file has fewer rows.
    fn seek(&mut self, i: usize) -> Result<bool, OdometryError> {
        if let Some(at) = self.at {
            if i < at {
                return Err(OdometryError::File {
                    path: self.rows.path().to_path_buf(),
                    detail: format!("matched pose {i} comes after pose {at} (association order)"),
                });
            }
        }
        while self.at != Some(i) {
            let next = self.at.map_or(0, |a| a + 1);
            while next >= self.batch_start + self.batch.len() {
                self.batch_start += self.batch.len();
                match self.rows.next_batch()? {
                    Some(b) => self.batch = b,
                    None => return Ok(false),
                }
            }
            self.prev = self.cur.take();
            self.cur = Some(self.batch[next - self.batch_start]);
            self.at = Some(next);
        }
        Ok(true)
    }

    /// The next matched pose; `None` after the last.
    fn next(&mut self) -> Result<Option<Pose>, OdometryError> {
        let k = self.k;
        self.k += 1;
        let wxyz = |r: &TumRow| [r.q_xyzw[3], r.q_xyzw[0], r.q_xyzw[1], r.q_xyzw[2]];
        let file_index = match self.pick {
            Pick::All => k,
            Pick::Ids(ids) => match ids.get(k) {
                Some(&i) => i,
                None => return Ok(None),
            },
            Pick::Interpolate { weights, .. } => {
                let Some(&(i, f)) = weights.get(k) else {
                    return Ok(None);
                };
                if !self.seek(i)? {
                    return Ok(None);
                }
                let (a, b) = (self.prev.as_ref(), self.cur.as_ref());
                let (Some(a), Some(b)) = (a, b) else {
                    return Ok(None);
                };
                let t = lerp3(&a.xyz, &b.xyz, f);
                let q = slerp_wxyz(wxyz(a), wxyz(b), f);
                return Ok(Some(Pose::from_quat_wxyz(t, q)));
            }
        };
        if !self.seek(file_index)? {
            return Ok(None);
        }
        let r = self.cur.as_ref().expect("seek succeeded");
        Ok(Some(Pose::from_quat_wxyz(r.xyz, wxyz(r))))
    }
}
