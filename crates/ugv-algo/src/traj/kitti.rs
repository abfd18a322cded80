//! KITTI odometry benchmark drift (Geiger et al. 2012, the devkit's `evaluate_odometry`):
//! for every 10th frame and each segment length 100…800 m, the relative pose error over the
//! segment divided by its length; reported as % translation and degrees per metre.

use serde::Serialize;

use super::pose::Pose;
use super::{TrajError, Trajectory};

/// The devkit's segment lengths (m).
pub const SEGMENT_LENGTHS: [f64; 8] = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0];

/// Drift for one segment length, or over all of them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Drift {
    /// Segment length (m); 0 for the average over all lengths.
    pub length_m: f64,
    /// Segments evaluated.
    pub segments: usize,
    /// Mean translation error over segment length (%).
    pub trans_pct: f64,
    /// Mean rotation error over segment length (deg/m).
    pub rot_deg_per_m: f64,
}

/// Segment drift of `estimate` against `reference` (pose i ↔ pose i), first frames every
/// `step` poses (the devkit uses 10).
pub fn segment_drift(
    reference: &Trajectory,
    estimate: &Trajectory,
    step: usize,
) -> Result<(Drift, Vec<Drift>), TrajError> {
    if reference.len() != estimate.len() {
        return Err(TrajError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    let dist = reference.distances();
    let n = dist.len();
    let mut per: Vec<(usize, f64, f64)> = vec![(0, 0.0, 0.0); SEGMENT_LENGTHS.len()];
    let (mut count, mut t_sum, mut r_sum) = (0usize, 0.0, 0.0);
    for first in (0..n).step_by(step.max(1)) {
        for (k, &len) in SEGMENT_LENGTHS.iter().enumerate() {
            // First frame more than `len` metres further along the reference path.
            let last = dist[first..].partition_point(|&d| d <= dist[first] + len) + first;
            if last >= n {
                continue;
            }
            let dg = general_between(&reference.poses[first], &reference.poses[last]);
            let de = general_between(&estimate.poses[first], &estimate.poses[last]);
            let err = general_between(&de, &dg);
            let r = err.r;
            // The devkit's angle: acos of the clamped half trace minus one.
            let c = (0.5 * (r[0][0] + r[1][1] + r[2][2] - 1.0)).clamp(-1.0, 1.0);
            let r_err = c.acos() / len;
            let t_err = err.translation_norm() / len;
            per[k].0 += 1;
            per[k].1 += t_err;
            per[k].2 += r_err;
            count += 1;
            t_sum += t_err;
            r_sum += r_err;
        }
    }
    if count == 0 {
        return Err(TrajError::NoPairs {
            delta: SEGMENT_LENGTHS[0],
            unit: "m",
            span: dist.last().copied().unwrap_or(0.0),
        });
    }
    let mk = |length_m: f64, segments: usize, t: f64, r: f64| Drift {
        length_m,
        segments,
        trans_pct: 100.0 * t / segments as f64,
        rot_deg_per_m: (r / segments as f64).to_degrees(),
    };
    let lengths = per
        .iter()
        .zip(SEGMENT_LENGTHS)
        .filter(|(p, _)| p.0 > 0)
        .map(|(p, len)| mk(len, p.0, p.1, p.2))
        .collect();
    Ok((mk(0.0, count, t_sum, r_sum), lengths))
}

/// `a⁻¹·b` with a general matrix inverse, as the devkit computes it: KITTI files round their
/// rotations, and the transpose is not their inverse to the precision the angle needs.
fn general_between(a: &Pose, b: &Pose) -> Pose {
    let m = |p: &Pose| {
        nalgebra::Matrix4::new(
            p.r[0][0], p.r[0][1], p.r[0][2], p.t[0], p.r[1][0], p.r[1][1], p.r[1][2], p.t[1],
            p.r[2][0], p.r[2][1], p.r[2][2], p.t[2], 0.0, 0.0, 0.0, 1.0,
        )
    };
    let Some(inv) = m(a).try_inverse() else {
        return Pose::between(a, b);
    };
    let c = inv * m(b);
    Pose {
        r: [
            [c[(0, 0)], c[(0, 1)], c[(0, 2)]],
            [c[(1, 0)], c[(1, 1)], c[(1, 2)]],
            [c[(2, 0)], c[(2, 1)], c[(2, 2)]],
        ],
        t: [c[(0, 3)], c[(1, 3)], c[(2, 3)]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scaled_estimate_drifts_by_its_scale_error() {
        let n: usize = 1200;
        let reference = Trajectory {
            stamps: Vec::new(),
            poses: (0..n)
                .map(|i| Pose::planar(i as f64, 0.0, 0.0, 0.0))
                .collect(),
            quats_wxyz: None,
        };
        let mut estimate = reference.clone();
        for p in &mut estimate.poses {
            p.t[0] *= 1.01;
        }
        let (all, per) = segment_drift(&reference, &estimate, 10).unwrap();
        // Segments end at the first frame *more* than len further: len + 1 frames of 1 m.
        assert!((all.trans_pct - per[0].trans_pct).abs() < 0.01);
        assert!(
            (per[0].trans_pct - 1.0 * 101.0 / 100.0).abs() < 1e-9,
            "{:?}",
            per[0]
        );
        assert_eq!(all.rot_deg_per_m, 0.0);
        assert_eq!(per.len(), 8);
        assert_eq!(per[7].segments, (n - 801).div_ceil(10));
    }
}
