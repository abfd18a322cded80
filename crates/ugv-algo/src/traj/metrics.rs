//! Pose errors with evo's definitions. RPE: `E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)` for index pairs
//! chosen by a delta in frames, metres (evo's rules) or seconds (Burgard et al. 2009: all pose
//! pairs Δt apart); translation error ‖t(E)‖ in metres, rotation error ∠R(E) in degrees.
//! APE: ‖p_est − p_ref‖ after optional alignment. Statistics as numpy computes them.

use serde::Serialize;

use super::pose::{norm3, Pose};
use super::{TrajError, Trajectory};

/// Unit of an RPE delta.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeltaUnit {
    /// Pose index distance.
    Frames,
    /// Travelled path length.
    Meters,
    /// Time between the poses.
    Seconds,
}

impl DeltaUnit {
    /// The unit's name in messages and reports.
    pub fn name(self) -> &'static str {
        match self {
            DeltaUnit::Frames => "frames",
            DeltaUnit::Meters => "m",
            DeltaUnit::Seconds => "s",
        }
    }
}

/// How RPE pairs are picked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairRule {
    /// The delta.
    pub delta: f64,
    /// Its unit.
    pub unit: DeltaUnit,
    /// Every start pose (`true`) or consecutive, non-overlapping pairs.
    pub all_pairs: bool,
    /// Tolerance relative to `delta` for all-pairs metre and second deltas (evo: 0.1).
    pub rel_tol: f64,
}

impl PairRule {
    /// evo's default: 1 frame, consecutive pairs.
    pub fn frames(delta: usize) -> PairRule {
        PairRule {
            delta: delta as f64,
            unit: DeltaUnit::Frames,
            all_pairs: false,
            rel_tol: 0.1,
        }
    }
}

/// Index pairs `(i, j)`, `i < j`, for `rule` on `traj` (evo picks them on the estimate).
pub fn pair_ids(traj: &Trajectory, rule: &PairRule) -> Result<Vec<(usize, usize)>, TrajError> {
    pair_ids_of(traj.len(), &traj.stamps, |i| traj.poses[i].t, rule)
}

/// [`pair_ids`] on `n` poses given by their stamps (empty when untimed) and positions: what
/// the rules read, so a caller holding no rotations picks the same pairs. `i` increases.
pub fn pair_ids_of(
    n: usize,
    stamps: &[f64],
    pos: impl Fn(usize) -> [f64; 3],
    rule: &PairRule,
) -> Result<Vec<(usize, usize)>, TrajError> {
    let pairs = match rule.unit {
        DeltaUnit::Frames => {
            let d = rule.delta as usize;
            if d == 0 {
                Vec::new()
            } else if rule.all_pairs {
                (0..n.saturating_sub(d)).map(|i| (i, i + d)).collect()
            } else {
                let ids: Vec<usize> = (0..n).step_by(d).collect();
                ids.windows(2).map(|w| (w[0], w[1])).collect()
            }
        }
        DeltaUnit::Meters => {
            if rule.all_pairs {
                let dist = super::distances_of(n, &pos);
                let tol = rule.delta * rule.rel_tol;
                let mut out = Vec::new();
                for i in 0..n.saturating_sub(1) {
                    // The j > i whose path distance from i is nearest delta; on ties and on
                    // plateaus (standing still) the first such j, as numpy's argmin picks.
                    let from = |j: usize| dist[j] - dist[i];
                    let k = dist[i + 1..].partition_point(|&x| x - dist[i] < rule.delta) + i + 1;
                    let mut best: Option<(usize, f64)> = None;
                    if k > i + 1 {
                        let below = dist[k - 1];
                        let j = dist[i + 1..].partition_point(|&x| x < below) + i + 1;
                        best = Some((j, (from(j) - rule.delta).abs()));
                    }
                    if k < n {
                        let e = (from(k) - rule.delta).abs();
                        if best.is_none_or(|(_, be)| e < be) {
                            best = Some((k, e));
                        }
                    }
                    if let Some((j, e)) = best {
                        if e <= tol {
                            out.push((i, j));
                        }
                    }
                }
                out
            } else {
                let mut ids = vec![0usize];
                let mut path = 0.0;
                for i in 1..n {
                    let (a, b) = (pos(i), pos(i - 1));
                    path += norm3([a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
                    if path >= rule.delta {
                        ids.push(i);
                        path = 0.0;
                    }
                }
                ids.windows(2).map(|w| (w[0], w[1])).collect()
            }
        }
        DeltaUnit::Seconds => {
            if stamps.is_empty() {
                return Err(TrajError::Untimed);
            }
            let s = stamps;
            let tol = rule.delta * rule.rel_tol;
            let mut out = Vec::new();
            let mut i = 0;
            while i + 1 < n {
                let target = s[i] + rule.delta;
                let k = s.partition_point(|&x| x < target);
                let mut best: Option<(usize, f64)> = None;
                for j in [k.saturating_sub(1), k] {
                    if j <= i || j >= n {
                        continue;
                    }
                    let e = (s[j] - target).abs();
                    if best.is_none_or(|(_, be)| e < be) {
                        best = Some((j, e));
                    }
                }
                match best {
                    Some((j, e)) if e <= tol => {
                        out.push((i, j));
                        i = if rule.all_pairs { i + 1 } else { j };
                    }
                    _ => i += 1,
                }
            }
            out
        }
    };
    if pairs.is_empty() {
        let span = match rule.unit {
            DeltaUnit::Frames => n.saturating_sub(1) as f64,
            DeltaUnit::Meters => super::distances_of(n, &pos).last().copied().unwrap_or(0.0),
            DeltaUnit::Seconds => stamps.last().unwrap_or(&0.0) - stamps.first().unwrap_or(&0.0),
        };
        return Err(TrajError::NoPairs {
            delta: rule.delta,
            unit: rule.unit.name(),
            span,
        });
    }
    Ok(pairs)
}

/// Per-pair relative errors.
#[derive(Debug, Clone, Default)]
pub struct RelativeErrors {
    /// The pairs, as indices into the associated trajectories.
    pub pairs: Vec<(usize, usize)>,
    /// Translation error (m).
    pub trans_m: Vec<f64>,
    /// Rotation error (degrees).
    pub rot_deg: Vec<f64>,
}

/// RPE of `estimate` against `reference` (corresponding poses) over `pairs`.
pub fn rpe(
    reference: &Trajectory,
    estimate: &Trajectory,
    pairs: &[(usize, usize)],
) -> Result<RelativeErrors, TrajError> {
    if reference.len() != estimate.len() {
        return Err(TrajError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    let mut out = RelativeErrors {
        pairs: pairs.to_vec(),
        trans_m: Vec::with_capacity(pairs.len()),
        rot_deg: Vec::with_capacity(pairs.len()),
    };
    for &(i, j) in pairs {
        let e = relative_error(
            &reference.poses[i],
            &reference.poses[j],
            &estimate.poses[i],
            &estimate.poses[j],
        );
        out.trans_m.push(e.translation_norm());
        out.rot_deg.push(e.rotation_angle().to_degrees());
    }
    Ok(out)
}

/// [`rpe`] over `pairs` (as [`pair_ids_of`] gives them: `i` increasing) with the matched
/// (reference, estimate) poses produced in order by `next`, holding only the poses between
/// the ends of the pair at hand: memory grows with the delta, not with the trajectory.
/// Errors are those of [`rpe`], bit for bit; `next` returning `None` early is `ended(k)`.
pub fn rpe_streamed<E>(
    pairs: Vec<(usize, usize)>,
    mut next: impl FnMut() -> Result<Option<(Pose, Pose)>, E>,
    ended: impl Fn(usize) -> E,
) -> Result<RelativeErrors, E> {
    let mut window: std::collections::VecDeque<(Pose, Pose)> = Default::default();
    // Matched index of window[0].
    let mut base = 0usize;
    let mut trans_m = Vec::with_capacity(pairs.len());
    let mut rot_deg = Vec::with_capacity(pairs.len());
    for &(i, j) in &pairs {
        debug_assert!(i >= base && j > i, "pairs must start in increasing order");
        while base < i {
            if window.pop_front().is_none() {
                // Nothing held: skip the poses before `i` as they come.
                match next()? {
                    Some(_) => {}
                    None => return Err(ended(base)),
                }
            }
            base += 1;
        }
        while base + window.len() <= j {
            match next()? {
                Some(p) => window.push_back(p),
                None => return Err(ended(base + window.len())),
            }
        }
        let (a, b) = (&window[0], &window[j - base]);
        let e = relative_error(&a.0, &b.0, &a.1, &b.1);
        trans_m.push(e.translation_norm());
        rot_deg.push(e.rotation_angle().to_degrees());
    }
    Ok(RelativeErrors {
        pairs,
        trans_m,
        rot_deg,
    })
}

/// `(Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)`: the motion error between two pose pairs.
pub fn relative_error(q_i: &Pose, q_j: &Pose, p_i: &Pose, p_j: &Pose) -> Pose {
    Pose::between(&Pose::between(q_i, q_j), &Pose::between(p_i, p_j))
}

/// Translation APE: ‖p_est − p_ref‖ per pose.
pub fn ape_translation(
    reference: &Trajectory,
    estimate: &Trajectory,
) -> Result<Vec<f64>, TrajError> {
    if reference.len() != estimate.len() {
        return Err(TrajError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    Ok(reference
        .poses
        .iter()
        .zip(&estimate.poses)
        .map(|(r, e)| norm3([e.t[0] - r.t[0], e.t[1] - r.t[1], e.t[2] - r.t[2]]))
        .collect())
}

/// Summary statistics of an error vector (numpy's definitions; `std` is the population one).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Stats {
    /// √(mean of squares).
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median (mean of the two middle values for an even count).
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// Count.
    pub n: usize,
}

impl Stats {
    /// Statistics of `e`; all zeros (n = 0) when empty.
    pub fn of(e: &[f64]) -> Stats {
        let n = e.len();
        if n == 0 {
            return Stats {
                rmse: 0.0,
                mean: 0.0,
                median: 0.0,
                std: 0.0,
                min: 0.0,
                max: 0.0,
                n: 0,
            };
        }
        let mean = pairwise_sum(e) / n as f64;
        // The squares are summed as they are made: two vectors as long as `e` were 160 MB
        // at 10 M errors, for the same additions in the same order.
        let rmse = (pairwise_sum_by(e, |x| x * x) / n as f64).sqrt();
        let std = (pairwise_sum_by(e, |x| (x - mean) * (x - mean)) / n as f64).sqrt();
        // The order statistics of a sort without the sort (O(n) selection; 3 of them per
        // report over 1 M errors were 0.15 s): values equal under `total_cmp` are the same
        // bits, so these are exactly the sorted array's elements.
        let mut work = e.to_vec();
        let (lower, &mut mid, _) = work.select_nth_unstable_by(n / 2, f64::total_cmp);
        let median = if n % 2 == 1 {
            mid
        } else {
            // The largest of the lower half is sorted[n/2 - 1]; numpy's median averages with
            // mean() of the two, i.e. (a + b) / 2.
            let below = lower
                .iter()
                .copied()
                .max_by(f64::total_cmp)
                .expect("n >= 2");
            (below + mid) / 2.0
        };
        let min = e.iter().copied().min_by(f64::total_cmp).expect("n >= 1");
        let max = e.iter().copied().max_by(f64::total_cmp).expect("n >= 1");
        Stats {
            rmse,
            mean,
            median,
            std,
            min,
            max,
            n,
        }
    }
}

/// numpy's pairwise summation (8-way unrolled blocks of ≤ 128), so means agree bit for bit
/// in the common case.
pub fn pairwise_sum(a: &[f64]) -> f64 {
    pairwise_sum_by(a, |x| x)
}

/// [`pairwise_sum`] of `f(x)` over `a`: the same additions in the same order as summing a
/// vector of the `f(x)`, without making it.
pub fn pairwise_sum_by(a: &[f64], f: impl Fn(f64) -> f64 + Copy) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut s = -0.0;
        for &x in a {
            s += f(x);
        }
        s
    } else if n <= 128 {
        let mut r = [
            f(a[0]),
            f(a[1]),
            f(a[2]),
            f(a[3]),
            f(a[4]),
            f(a[5]),
            f(a[6]),
            f(a[7]),
        ];
        let mut i = 8;
        while i + 8 <= n {
            for k in 0..8 {
                r[k] += f(a[i + k]);
            }
            i += 8;
        }
        let mut s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            s += f(a[i]);
            i += 1;
        }
        s
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum_by(&a[..n2], f) + pairwise_sum_by(&a[n2..], f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(n: usize, noise: f64) -> Trajectory {
        let poses = (0..n)
            .map(|i| {
                let a = i as f64 * 0.05;
                let wobble = noise * ((i * 7919 % 13) as f64 - 6.0);
                Pose::planar(
                    10.0 * a.cos() + wobble,
                    10.0 * a.sin(),
                    0.0,
                    a + std::f64::consts::FRAC_PI_2 + wobble * 0.1,
                )
            })
            .collect();
        Trajectory {
            stamps: (0..n).map(|i| i as f64 * 0.1).collect(),
            poses,
            quats_wxyz: None,
        }
    }

    #[test]
    fn perfect_estimate_has_zero_error() {
        let r = circle(200, 0.0);
        let pairs = pair_ids(&r, &PairRule::frames(1)).unwrap();
        assert_eq!(pairs.len(), 199);
        let e = rpe(&r, &r, &pairs).unwrap();
        assert!(e.trans_m.iter().all(|&x| x < 1e-12));
        assert!(e.rot_deg.iter().all(|&x| x < 1e-6));
    }

    #[test]
    fn a_constant_offset_is_invisible_to_rpe_but_not_ape() {
        let r = circle(100, 0.0);
        let mut e = r.clone();
        for p in &mut e.poses {
            p.t[0] += 1.0;
        }
        let pairs = pair_ids(&r, &PairRule::frames(1)).unwrap();
        let rel = rpe(&r, &e, &pairs).unwrap();
        assert!(Stats::of(&rel.trans_m).max < 1e-12);
        let ape = Stats::of(&ape_translation(&r, &e).unwrap());
        assert!((ape.mean - 1.0).abs() < 1e-12 && ape.std < 1e-12);
    }

    #[test]
    fn pair_rules() {
        let r = circle(101, 0.0);
        // Frames, consecutive: 0-10, 10-20, ... 90-100.
        let p = pair_ids(
            &r,
            &PairRule {
                delta: 10.0,
                ..PairRule::frames(10)
            },
        )
        .unwrap();
        assert_eq!(p.len(), 10);
        // Seconds, all pairs: every start with a pose 1 s later.
        let s = pair_ids(
            &r,
            &PairRule {
                delta: 1.0,
                unit: DeltaUnit::Seconds,
                all_pairs: true,
                rel_tol: 0.05,
            },
        )
        .unwrap();
        assert_eq!(s.len(), 91);
        // With 10 % tolerance the start 0.1 s before the end pairs 0.9 s on.
        let s10 = pair_ids(
            &r,
            &PairRule {
                delta: 1.0,
                unit: DeltaUnit::Seconds,
                all_pairs: true,
                rel_tol: 0.1,
            },
        )
        .unwrap();
        assert_eq!(s10.len(), 92);
        assert!(s.iter().all(|&(i, j)| j == i + 10));
        let s = pair_ids(
            &r,
            &PairRule {
                delta: 1.0,
                unit: DeltaUnit::Seconds,
                all_pairs: false,
                rel_tol: 0.1,
            },
        )
        .unwrap();
        assert_eq!(s.len(), 10);
        // Metres: each step is 0.5 m of arc (chord slightly less).
        let m = pair_ids(
            &r,
            &PairRule {
                delta: 5.0,
                unit: DeltaUnit::Meters,
                all_pairs: false,
                rel_tol: 0.1,
            },
        )
        .unwrap();
        assert_eq!(m[0], (0, 11));
        let err = pair_ids(
            &r,
            &PairRule {
                delta: 100.0,
                unit: DeltaUnit::Seconds,
                all_pairs: true,
                rel_tol: 0.1,
            },
        )
        .unwrap_err();
        assert!(err.to_string().contains("spans 10.000 s"), "{err}");
    }

    proptest::proptest! {
        /// Selection gives exactly the sorted array's median, min and max (duplicates, ±0,
        /// odd and even counts).
        #[test]
        fn order_statistics_equal_a_full_sort(
            v in proptest::collection::vec(proptest::prop_oneof![
                -3.0f64..3.0,
                proptest::strategy::Just(0.0),
                proptest::strategy::Just(-0.0),
                proptest::strategy::Just(1.5),
            ], 1..200)
        ) {
            let s = Stats::of(&v);
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            let n = sorted.len();
            let median = if n % 2 == 1 { sorted[n / 2] } else { (sorted[n / 2 - 1] + sorted[n / 2]) / 2.0 };
            proptest::prop_assert_eq!(s.median.to_bits(), median.to_bits());
            proptest::prop_assert_eq!(s.min.to_bits(), sorted[0].to_bits());
            proptest::prop_assert_eq!(s.max.to_bits(), sorted[n - 1].to_bits());
        }
    }

    #[test]
    fn statistics_like_numpy() {
        let s = Stats::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        assert_eq!(s.median, 2.5);
        assert!((s.std - 1.25f64.sqrt()).abs() < 1e-15);
        assert!((s.rmse - 7.5f64.sqrt()).abs() < 1e-15);
        assert_eq!((s.min, s.max, s.n), (1.0, 4.0, 4));
        let v: Vec<f64> = (0..1000).map(|i| (i as f64).sqrt()).collect();
        let naive: f64 = v.iter().sum();
        assert!((pairwise_sum(&v) - naive).abs() < 1e-9);
    }

    fn rules() -> Vec<PairRule> {
        let r = |delta, unit, all_pairs| PairRule {
            delta,
            unit,
            all_pairs,
            rel_tol: 0.1,
        };
        vec![
            PairRule::frames(1),
            PairRule::frames(7),
            r(5.0, DeltaUnit::Frames, true),
            r(2.0, DeltaUnit::Meters, false),
            r(2.0, DeltaUnit::Meters, true),
            r(1.5, DeltaUnit::Seconds, false),
            r(1.5, DeltaUnit::Seconds, true),
        ]
    }

    proptest::proptest! {
        /// The streaming RPE is the in-memory one, bit for bit, for every pair rule.
        #[test]
        fn streamed_rpe_equals_the_in_memory_one(n in 2usize..300, noise in 0.0f64..0.5) {
            let reference = circle(n, 0.0);
            let estimate = circle(n, noise);
            for rule in rules() {
                let Ok(pairs) = pair_ids(&estimate, &rule) else { continue };
                let whole = rpe(&reference, &estimate, &pairs).unwrap();
                let mut k = 0;
                let streamed = rpe_streamed(
                    pairs.clone(),
                    || -> Result<_, usize> {
                        k += 1;
                        Ok((k <= n).then(|| (reference.poses[k - 1], estimate.poses[k - 1])))
                    },
                    |at| at,
                )
                .unwrap();
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                proptest::prop_assert_eq!(&streamed.pairs, &pairs);
                proptest::prop_assert_eq!(bits(&streamed.trans_m), bits(&whole.trans_m));
                proptest::prop_assert_eq!(bits(&streamed.rot_deg), bits(&whole.rot_deg));
            }
        }

        /// Summing `f(x)` as it is made is summing the vector of them.
        #[test]
        fn pairwise_sum_by_equals_the_sum_of_the_mapped_vector(
            v in proptest::collection::vec(-1e3f64..1e3, 0..700)
        ) {
            let sq: Vec<f64> = v.iter().map(|x| x * x).collect();
            proptest::prop_assert_eq!(pairwise_sum_by(&v, |x| x * x).to_bits(), pairwise_sum(&sq).to_bits());
        }
    }

    #[test]
    fn a_stream_that_ends_before_a_pair_names_where() {
        let r = circle(10, 0.0);
        let mut k = 0;
        let err = rpe_streamed(
            vec![(0, 1), (5, 12)],
            || -> Result<_, usize> {
                k += 1;
                Ok((k <= 10).then(|| (r.poses[k - 1], r.poses[k - 1])))
            },
            |at| at,
        )
        .unwrap_err();
        assert_eq!(err, 10);
    }
}
