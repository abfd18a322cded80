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
/// Neither `a` nor `b` may decrease (what [`super::check_stamps`] checks).
pub fn matching_indices(a: &[f64], b: &[f64], max_diff: f64, offset_b: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::with_capacity(a.len().min(b.len()));
    if b.is_empty() {
        return out;
    }
    let bs = |k: usize| b[k] + offset_b;
    let (first, last) = (bs(0), bs(b.len() - 1));
    // `a` does not decrease, so the search index only moves forward: a cursor instead of a
    // binary search per stamp (the same index: both are the count of `b` stamps ≤ s).
    let mut cursor = 0usize;
    for (i, &s) in a.iter().enumerate() {
        if s < first - max_diff || s > last + max_diff {
            continue;
        }
        // First index whose stamp is > s (searchsorted side="right"), clamped.
        while cursor < b.len() && b[cursor] + offset_b <= s {
            cursor += 1;
        }
        let mut j = cursor;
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

/// How the longer trajectory's matched poses are obtained.
#[derive(Debug, Clone, PartialEq)]
pub enum LongPick {
    /// The poses at these indices.
    Nearest(Vec<usize>),
    /// Poses interpolated at stamps `at`: between poses `idx - 1` and `idx` with weight `f`
    /// (see [`interp_weight`]).
    Interpolate {
        /// The stamps, in the longer trajectory's clock.
        at: Vec<f64>,
        /// `(idx, f)` per stamp.
        weights: Vec<(usize, f64)>,
    },
}

/// Which poses of two trajectories correspond, decided from their stamps alone (so that a
/// caller holding only stamps, or streaming the poses, pairs them exactly as [`associate`]).
#[derive(Debug, Clone)]
pub struct Matching {
    /// The estimate has more poses than the reference (the reference is walked).
    pub est_longer: bool,
    /// Every pose of both matched in order: nothing to select.
    pub identity: bool,
    /// Matched indices into the shorter trajectory (empty when `identity`).
    pub short_ids: Vec<usize>,
    /// The longer trajectory's partners (empty when `identity`).
    pub long: LongPick,
    /// Matched pose pairs.
    pub matched: usize,
    /// Poses of the sparser trajectory without a partner.
    pub unmatched: usize,
    /// Which trajectory was walked.
    pub walked: &'static str,
}

/// Which poses of one trajectory make up its matched sequence.
#[derive(Debug, Clone, Copy)]
pub enum Pick<'a> {
    /// All of them, in order.
    All,
    /// The poses at these indices.
    Ids(&'a [usize]),
    /// Interpolated: `(idx, f)` per matched pose, at stamps `at`.
    Interpolate {
        /// The stamps.
        at: &'a [f64],
        /// `(idx, f)` per stamp.
        weights: &'a [(usize, f64)],
    },
}

impl Matching {
    /// What to take from (the reference, the estimate).
    pub fn picks(&self) -> (Pick<'_>, Pick<'_>) {
        if self.identity {
            return (Pick::All, Pick::All);
        }
        let short = Pick::Ids(&self.short_ids);
        let long = match &self.long {
            LongPick::Nearest(ids) => Pick::Ids(ids),
            LongPick::Interpolate { at, weights } => Pick::Interpolate { at, weights },
        };
        if self.est_longer {
            (short, long)
        } else {
            (long, short)
        }
    }
}

/// Decides the association of `estimate` stamps with `reference` stamps as [`associate`]
/// does; `offset` is added to the estimate's stamps.
pub fn matching(
    reference: &[f64],
    estimate: &[f64],
    max_diff: f64,
    offset: f64,
    method: SyncMethod,
    allow_duplicates: bool,
) -> Result<Matching, TrajError> {
    if reference.is_empty() || estimate.is_empty() {
        return Err(TrajError::Untimed);
    }
    super::check_stamps(reference, allow_duplicates)?;
    super::check_stamps(estimate, allow_duplicates)?;
    let est_longer = estimate.len() > reference.len();
    let (short, long, off) = if est_longer {
        (reference, estimate, offset)
    } else {
        (estimate, reference, -offset)
    };
    let pairs = matching_indices(short, long, max_diff, off);
    if pairs.is_empty() {
        return Err(TrajError::NoOverlap {
            max_diff,
            ref_start: reference[0],
            ref_end: *reference.last().unwrap(),
            est_start: estimate[0] + offset,
            est_end: *estimate.last().unwrap() + offset,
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
        return Ok(Matching {
            est_longer,
            identity,
            short_ids: Vec::new(),
            long: LongPick::Nearest(Vec::new()),
            matched: pairs.len(),
            unmatched,
            walked,
        });
    }
    let short_ids: Vec<usize> = pairs.iter().map(|p| p.0).collect();
    let long = match method {
        SyncMethod::Nearest => LongPick::Nearest(pairs.iter().map(|p| p.1).collect()),
        SyncMethod::Interpolate => {
            if long.len() < 2 {
                return Err(TrajError::TooFew {
                    what: "interpolation",
                    needed: 2,
                    got: long.len(),
                });
            }
            let at: Vec<f64> = short_ids.iter().map(|&i| short[i] - off).collect();
            let weights = at.iter().map(|&s| interp_weight(long, s)).collect();
            LongPick::Interpolate { at, weights }
        }
    };
    Ok(Matching {
        est_longer,
        identity,
        matched: short_ids.len(),
        short_ids,
        long,
        unmatched,
        walked,
    })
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
    let m = matching(
        &reference.stamps,
        &estimate.stamps,
        max_diff,
        offset,
        method,
        allow_duplicates,
    )?;
    if m.identity {
        // Selecting every pose in order is a copy of each: borrow them instead.
        return Ok(Associated {
            reference: Cow::Borrowed(reference),
            estimate: Cow::Borrowed(estimate),
            unmatched: m.unmatched,
            walked: m.walked,
        });
    }
    let (short, long) = if m.est_longer {
        (reference, estimate)
    } else {
        (estimate, reference)
    };
    let short_sel = short.select(&m.short_ids);
    let long_sel = match &m.long {
        LongPick::Nearest(ids) => long.select(ids),
        LongPick::Interpolate { at, weights } => interpolate_with(long, at, weights),
    };
    let (reference, estimate) = if m.est_longer {
        (short_sel, long_sel)
    } else {
        (long_sel, short_sel)
    };
    Ok(Associated {
        reference: Cow::Owned(reference),
        estimate: Cow::Owned(estimate),
        unmatched: m.unmatched,
        walked: m.walked,
    })
}

/// Where stamp `s` falls in `stamps` (at least two): the pose `idx` after it and the weight
/// `f` of that pose against `idx - 1`, clamped to the ends.
pub fn interp_weight(stamps: &[f64], s: f64) -> (usize, f64) {
    let n = stamps.len();
    let idx = stamps.partition_point(|&x| x < s).clamp(1, n - 1);
    let (t0, t1) = (stamps[idx - 1], stamps[idx]);
    let dt = t1 - t0;
    let f = if dt > 0.0 {
        ((s - t0) / dt).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (idx, f)
}

/// The position a fraction `f` of the way from `a` to `b`.
pub fn lerp3(a: &[f64; 3], b: &[f64; 3], f: f64) -> [f64; 3] {
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
    ]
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
    let weights: Vec<(usize, f64)> = stamps
        .iter()
        .map(|&s| interp_weight(&traj.stamps, s))
        .collect();
    Ok(interpolate_with(traj, stamps, &weights))
}

/// Poses of `traj` (at least two) at `stamps` with their [`interp_weight`]s.
fn interpolate_with(traj: &Trajectory, stamps: &[f64], weights: &[(usize, f64)]) -> Trajectory {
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
    for &(idx, f) in weights {
        let t = lerp3(&traj.poses[idx - 1].t, &traj.poses[idx].t, f);
        let q = slerp_wxyz(quats[idx - 1], quats[idx], f);
        poses.push(Pose::from_quat_wxyz(t, q));
        out_q.push(q);
    }
    Trajectory {
        stamps: stamps.to_vec(),
        poses,
        quats_wxyz: Some(out_q),
    }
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

    /// `matching` on stamps alone selects what `associate` selects, for both sync methods,
    /// either trajectory longer, offsets and gaps.
    #[test]
    fn matching_from_stamps_is_what_associate_selects() {
        let r = line(&[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7, 0.8]);
        for est in [
            line(&[0.1, 0.3, 0.31, 0.52]),
            line(&[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7, 0.8]),
            line(&[0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.6]),
        ] {
            for method in [SyncMethod::Nearest, SyncMethod::Interpolate] {
                for offset in [0.0, 0.004] {
                    let a = associate(&r, &est, 0.01, offset, method, false).unwrap();
                    let m = matching(&r.stamps, &est.stamps, 0.01, offset, method, false).unwrap();
                    let (pr, pe) = m.picks();
                    let take = |t: &Trajectory, p: Pick| -> Vec<[f64; 3]> {
                        match p {
                            Pick::All => t.poses.iter().map(|p| p.t).collect(),
                            Pick::Ids(ids) => ids.iter().map(|&i| t.poses[i].t).collect(),
                            Pick::Interpolate { weights, .. } => weights
                                .iter()
                                .map(|&(i, f)| lerp3(&t.poses[i - 1].t, &t.poses[i].t, f))
                                .collect(),
                        }
                    };
                    let want = |t: &Trajectory| t.poses.iter().map(|p| p.t).collect::<Vec<_>>();
                    assert_eq!(take(&r, pr), want(&a.reference), "{method:?} {offset}");
                    assert_eq!(take(&est, pe), want(&a.estimate), "{method:?} {offset}");
                    assert_eq!((m.unmatched, m.walked), (a.unmatched, a.walked));
                }
            }
        }
    }

    proptest::proptest! {
        /// The forward cursor finds what a binary search per stamp (evo's searchsorted) finds.
        #[test]
        fn the_cursor_finds_what_a_binary_search_finds(
            mut a in proptest::collection::vec(0.0f64..10.0, 0..60),
            mut b in proptest::collection::vec(0.0f64..10.0, 1..60),
            max_diff in 0.0f64..0.5,
            offset in -1.0f64..1.0,
        ) {
            a.sort_by(f64::total_cmp);
            b.sort_by(f64::total_cmp);
            let mut want = Vec::new();
            let (first, last) = (b[0] + offset, b[b.len() - 1] + offset);
            for (i, &s) in a.iter().enumerate() {
                if s < first - max_diff || s > last + max_diff {
                    continue;
                }
                let j = b.partition_point(|&x| x + offset <= s).min(b.len() - 1);
                let ub = b[j] + offset - s;
                let lb = if j > 0 { s - (b[j - 1] + offset) } else { f64::INFINITY };
                if ub <= max_diff && ub < lb {
                    want.push((i, j));
                } else if lb <= max_diff && lb <= ub {
                    want.push((i, j - 1));
                }
            }
            proptest::prop_assert_eq!(matching_indices(&a, &b, max_diff, offset), want);
        }
    }
}
