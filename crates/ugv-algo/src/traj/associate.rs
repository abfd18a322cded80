//! Pairing an estimate with its reference in time, as evo's `associate_trajectories` does
//! (nearest stamp within `max_diff`, walking the shorter trajectory), or by interpolating the
//! longer one at the shorter one's matched stamps (linear position, slerp orientation).

use std::borrow::Cow;

use super::pose::{slerp_wxyz, Pose};
use super::{TrajError, Trajectory};

/// How matched poses are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SyncMethod {
    /// The nearest stamp within `max_diff`.
    Nearest,
    /// Interpolated at the matched stamps of the sparser trajectory.
    Interpolate,
}

/// Two trajectories of equal length whose poses correspond; borrowed when every pose of both
/// matched in order (the common case of one stamp clock, where copying 1 M poses twice was a
/// quarter of the run).
#[derive(Debug, Clone)]
pub struct Associated<'a> {
    /// Reference poses.
    pub reference: Cow<'a, Trajectory>,
    /// Estimated poses.
    pub estimate: Cow<'a, Trajectory>,
    /// Poses of the sparser trajectory without a partner.
    pub unmatched: usize,
    /// Which trajectory was walked (the one with fewer poses; the estimate on a tie).
    pub walked: &'static str,
}

/// Indices `(i in a, j in b)` of the nearest `b` stamp (shifted by `offset_b`) within `max_diff`
/// of each `a` stamp. Ties go to the earlier `b` stamp, as evo's binary search resolves them.
pub fn matching_indices(a: &[f64], b: &[f64], max_diff: f64, offset_b: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::with_capacity(a.len().min(b.len()));
    if b.is_empty() {
        return out;
    }
    let bs = |k: usize| b[k] + offset_b;
    let (first, last) = (bs(0), bs(b.len() - 1));
    for (i, &s) in a.iter().enumerate() {
        if s < first - max_diff || s > last + max_diff {
            continue;
        }
        // First index whose stamp is > s (searchsorted side="right"), clamped.
        let mut j = b.partition_point(|&x| x + offset_b <= s);
        if j >= b.len() {
            j = b.len() - 1;
        }
        let ub = bs(j) - s;
        let lb = if j > 0 { s - bs(j - 1) } else { f64::INFINITY };
        let best = if ub <= max_diff && ub < lb {
            j
        } else if lb <= max_diff && lb <= ub {
            j - 1
        } else {
            continue;
        };
        out.push((i, best));
    }
    out
}

/// Associates `estimate` with `reference`; `offset` is added to the estimate's stamps.
/// Stamps must increase (or not decrease, with `allow_duplicates`).
pub fn associate<'a>(
    reference: &'a Trajectory,
    estimate: &'a Trajectory,
    max_diff: f64,
    offset: f64,
    method: SyncMethod,
    allow_duplicates: bool,
) -> Result<Associated<'a>, TrajError> {
    if !reference.is_timed() || !estimate.is_timed() {
        return Err(TrajError::Untimed);
    }
    reference.check_stamps(allow_duplicates)?;
    estimate.check_stamps(allow_duplicates)?;
    let est_longer = estimate.len() > reference.len();
    let (short, long, off) = if est_longer {
        (reference, estimate, offset)
    } else {
        (estimate, reference, -offset)
    };
    let pairs = matching_indices(&short.stamps, &long.stamps, max_diff, off);
    if pairs.is_empty() {
        return Err(TrajError::NoOverlap {
            max_diff,
            ref_start: reference.stamps[0],
            ref_end: *reference.stamps.last().unwrap(),
            est_start: estimate.stamps[0] + offset,
            est_end: *estimate.stamps.last().unwrap() + offset,
        });
    }
    let unmatched = short.len() - pairs.len();
    let walked = if est_longer { "reference" } else { "estimate" };
    let identity = method == SyncMethod::Nearest
        && short.len() == long.len()
        && pairs.len() == short.len()
        && pairs
            .iter()
            .enumerate()
            .all(|(k, &(i, j))| i == k && j == k);
    if identity {
        // Selecting every pose in order is a copy of each: borrow them instead.
        return Ok(Associated {
            reference: Cow::Borrowed(reference),
            estimate: Cow::Borrowed(estimate),
            unmatched,
            walked,
        });
    }
    let short_ids: Vec<usize> = pairs.iter().map(|p| p.0).collect();
    let short_sel = short.select(&short_ids);
    let long_sel = match method {
        SyncMethod::Nearest => long.select(&pairs.iter().map(|p| p.1).collect::<Vec<_>>()),
        SyncMethod::Interpolate => {
            let at: Vec<f64> = short_sel.stamps.iter().map(|s| s - off).collect();
            interpolate(long, &at)?
        }
    };
    let (reference, estimate) = if est_longer {
        (short_sel, long_sel)
    } else {
        (long_sel, short_sel)
    };
    Ok(Associated {
        reference: Cow::Owned(reference),
        estimate: Cow::Owned(estimate),
        unmatched,
        walked,
    })
}

/// Poses of `traj` at `stamps`: linear in position, slerp in orientation, clamped to the ends.
pub fn interpolate(traj: &Trajectory, stamps: &[f64]) -> Result<Trajectory, TrajError> {
    let n = traj.len();
    if n < 2 {
        return Err(TrajError::TooFew {
            what: "interpolation",
            needed: 2,
            got: n,
        });
    }
    let quats: Vec<[f64; 4]> = match &traj.quats_wxyz {
        Some(q) => q.clone(),
        None => traj
            .poses
            .iter()
            .map(|p| {
                let q = p.quat_xyzw();
                [q[3], q[0], q[1], q[2]]
            })
            .collect(),
    };
    let mut poses = Vec::with_capacity(stamps.len());
    let mut out_q = Vec::with_capacity(stamps.len());
    for &s in stamps {
        let idx = traj.stamps.partition_point(|&x| x < s).clamp(1, n - 1);
        let (t0, t1) = (traj.stamps[idx - 1], traj.stamps[idx]);
        let dt = t1 - t0;
        let f = if dt > 0.0 {
            ((s - t0) / dt).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (a, b) = (&traj.poses[idx - 1].t, &traj.poses[idx].t);
        let t = [
            a[0] + f * (b[0] - a[0]),
            a[1] + f * (b[1] - a[1]),
            a[2] + f * (b[2] - a[2]),
        ];
        let q = slerp_wxyz(quats[idx - 1], quats[idx], f);
        poses.push(Pose::from_quat_wxyz(t, q));
        out_q.push(q);
    }
    Ok(Trajectory {
        stamps: stamps.to_vec(),
        poses,
        quats_wxyz: Some(out_q),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(stamps: &[f64]) -> Trajectory {
        Trajectory {
            stamps: stamps.to_vec(),
            poses: stamps
                .iter()
                .map(|&s| Pose::planar(s, 0.0, 0.0, 0.1 * s))
                .collect(),
            quats_wxyz: None,
        }
    }

    #[test]
    fn every_pose_matched_in_order_is_borrowed_not_copied() {
        let a = line(&[0.0, 1.0, 2.0, 3.0]);
        let b = line(&[0.001, 1.0, 2.002, 3.0]);
        let r = associate(&a, &b, 0.01, 0.0, SyncMethod::Nearest, false).unwrap();
        assert!(matches!(r.reference, Cow::Borrowed(_)) && matches!(r.estimate, Cow::Borrowed(_)));
        assert_eq!(
            (r.reference.len(), r.estimate.len(), r.unmatched),
            (4, 4, 0)
        );
        assert_eq!(r.estimate.stamps, b.stamps);
        // One pose without a partner: the matched ones are selected (copied).
        let c = line(&[0.0, 1.0, 2.5, 3.0]);
        let r = associate(&a, &c, 0.01, 0.0, SyncMethod::Nearest, false).unwrap();
        assert!(matches!(r.estimate, Cow::Owned(_)));
        assert_eq!(r.estimate.stamps, vec![0.0, 1.0, 3.0]);
        assert_eq!(r.reference.stamps, vec![0.0, 1.0, 3.0]);
        assert_eq!(r.unmatched, 1);
    }

    #[test]
    fn nearest_within_tolerance_and_ties_to_the_earlier() {
        let m = matching_indices(&[0.0, 1.005, 2.5, 3.0], &[0.0, 1.0, 1.01, 3.02], 0.01, 0.0);
        // 1.005 is 0.005 from both 1.0 and 1.01: the earlier wins; 2.5 has nothing; 3.0 is 0.02 away.
        assert_eq!(m, vec![(0, 0), (1, 1)]);
    }

    #[test]
    fn walks_the_shorter_trajectory() {
        let r = line(&[0.0, 0.1, 0.2, 0.3, 0.4]);
        let e = line(&[0.1, 0.3]);
        let a = associate(&r, &e, 0.01, 0.0, SyncMethod::Nearest, false).unwrap();
        assert_eq!(a.reference.stamps, vec![0.1, 0.3]);
        assert_eq!(a.walked, "estimate");
        assert_eq!(a.unmatched, 0);
    }

    #[test]
    fn no_overlap_names_both_ranges() {
        let r = line(&[0.0, 1.0]);
        let e = line(&[100.0, 101.0]);
        let err = associate(&r, &e, 0.01, 0.0, SyncMethod::Nearest, false).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("0.000000 … 1.000000") && text.contains("100.000000 … 101.000000"),
            "{text}"
        );
        // The offset shifts the estimate onto the reference.
        let a = associate(&r, &e, 0.01, -100.0, SyncMethod::Nearest, false).unwrap();
        assert_eq!(a.estimate.len(), 2);
    }

    #[test]
    fn duplicate_stamps_are_refused() {
        let r = line(&[0.0, 1.0, 1.0]);
        let e = line(&[0.0, 1.0]);
        let err = associate(&r, &e, 0.01, 0.0, SyncMethod::Nearest, false).unwrap_err();
        assert!(
            matches!(err, TrajError::Unordered { index: 2, .. }),
            "{err}"
        );
        // Allowed, the earlier of the two poses at t = 1 is taken.
        let a = associate(&r, &e, 0.01, 0.0, SyncMethod::Nearest, true).unwrap();
        assert_eq!(a.reference.poses[1], r.poses[1]);
        assert_eq!(r.duplicate_stamps(), 1);
    }

    #[test]
    fn interpolation_is_linear_and_slerped() {
        let r = line(&[0.0, 1.0, 2.0]);
        let t = interpolate(&r, &[0.5, 1.25, 5.0]).unwrap();
        assert!((t.poses[0].t[0] - 0.5).abs() < 1e-15);
        assert!((t.poses[1].yaw() - 0.125).abs() < 1e-12);
        // Clamped past the end.
        assert!((t.poses[2].t[0] - 2.0).abs() < 1e-15);
    }
}
