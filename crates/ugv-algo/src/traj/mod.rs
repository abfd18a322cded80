//! Trajectory evaluation with evo's definitions: association by time, Umeyama alignment,
//! relative pose error (frames, metres, seconds), absolute pose error, KITTI segment drift.
//! Numbers agree with evo 1.38.1 to rounding; where evo has no definition (seconds deltas)
//! the rule is documented on the function.

pub mod align;
pub mod associate;
pub mod kitti;
pub mod metrics;
pub mod pose;

pub use pose::Pose;

use thiserror::Error;

/// A timed (or, for KITTI files, untimed) sequence of poses.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// Seconds; empty for untimed paths.
    pub stamps: Vec<f64>,
    /// One pose per entry.
    pub poses: Vec<Pose>,
    /// Orientations as read (`[w, x, y, z]`, any norm), kept because evo interpolates them
    /// rather than the matrices; `None` when poses came as matrices.
    pub quats_wxyz: Option<Vec<[f64; 4]>>,
}

impl Trajectory {
    /// Poses whose stamp equals the previous one.
    pub fn duplicate_stamps(&self) -> usize {
        duplicate_stamps(&self.stamps)
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// No poses at all.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Whether poses carry stamps.
    pub fn is_timed(&self) -> bool {
        !self.stamps.is_empty()
    }

    /// The poses at `ids`, in that order.
    pub fn select(&self, ids: &[usize]) -> Trajectory {
        Trajectory {
            stamps: if self.is_timed() {
                ids.iter().map(|&i| self.stamps[i]).collect()
            } else {
                Vec::new()
            },
            poses: ids.iter().map(|&i| self.poses[i]).collect(),
            quats_wxyz: self
                .quats_wxyz
                .as_ref()
                .map(|q| ids.iter().map(|&i| q[i]).collect()),
        }
    }

    /// Travelled distance from the first pose to each pose (evo's `distances`).
    pub fn distances(&self) -> Vec<f64> {
        distances_of(self.len(), |i| self.poses[i].t)
    }

    /// Checks stamps are finite and strictly increasing (non-decreasing with
    /// `allow_duplicates`, where nearest association takes the earlier pose, as evo does);
    /// names the first offending index.
    pub fn check_stamps(&self, allow_duplicates: bool) -> Result<(), TrajError> {
        check_stamps(&self.stamps, allow_duplicates)
    }
}

/// Travelled distance from the first of `n` positions to each (evo's `distances`); the
/// positions come from `pos` so that a trajectory and a bare list of positions share it.
pub fn distances_of(n: usize, pos: impl Fn(usize) -> [f64; 3]) -> Vec<f64> {
    let mut out = Vec::with_capacity(n);
    let mut acc = 0.0;
    let mut prev = [0.0; 3];
    for i in 0..n {
        let p = pos(i);
        if i > 0 {
            acc += pose::norm3([prev[0] - p[0], prev[1] - p[1], prev[2] - p[2]]);
        }
        out.push(acc);
        prev = p;
    }
    out
}

/// Checks stamps are finite and strictly increasing (non-decreasing with `allow_duplicates`);
/// names the first offending index.
pub fn check_stamps(stamps: &[f64], allow_duplicates: bool) -> Result<(), TrajError> {
    for (i, &s) in stamps.iter().enumerate() {
        if !s.is_finite() {
            return Err(TrajError::BadStamp { index: i, stamp: s });
        }
        if i > 0 && (s < stamps[i - 1] || (s == stamps[i - 1] && !allow_duplicates)) {
            return Err(TrajError::Unordered {
                index: i,
                previous: stamps[i - 1],
                stamp: s,
            });
        }
    }
    Ok(())
}

/// Number of poses whose stamp repeats the one before.
pub fn duplicate_stamps(stamps: &[f64]) -> usize {
    stamps.windows(2).filter(|w| w[0] == w[1]).count()
}

/// Why a trajectory evaluation cannot be computed.
#[derive(Debug, Error, PartialEq)]
pub enum TrajError {
    /// Association found nothing within the tolerance.
    #[error(
        "no pose of the estimate is within {max_diff} s of a reference pose: the reference spans \
         {ref_start:.6} … {ref_end:.6} s, the estimate {est_start:.6} … {est_end:.6} s \
         (is one of them in another clock, or does it need --t-offset?)"
    )]
    NoOverlap {
        /// Tolerance used.
        max_diff: f64,
        /// First reference stamp.
        ref_start: f64,
        /// Last reference stamp.
        ref_end: f64,
        /// First estimate stamp.
        est_start: f64,
        /// Last estimate stamp.
        est_end: f64,
    },
    /// Too few poses for the requested metric.
    #[error("{what} needs at least {needed} poses, got {got}")]
    TooFew {
        /// The metric or step.
        what: &'static str,
        /// Minimum count.
        needed: usize,
        /// Count available.
        got: usize,
    },
    /// Two trajectories that must pair index by index do not.
    #[error("the trajectories differ in length ({reference} reference poses, {estimate} estimated); untimed paths are compared pose by pose")]
    LengthMismatch {
        /// Reference length.
        reference: usize,
        /// Estimate length.
        estimate: usize,
    },
    /// A stamp is NaN or infinite.
    #[error("pose {index}: stamp {stamp} is not finite")]
    BadStamp {
        /// Index of the pose.
        index: usize,
        /// Its stamp.
        stamp: f64,
    },
    /// Stamps repeat or go backwards.
    #[error("pose {index}: stamp {stamp} does not follow {previous} (stamps must increase; two poses at one time are ambiguous; --allow-duplicate-stamps takes the earlier, as evo does)")]
    Unordered {
        /// Index of the pose.
        index: usize,
        /// Stamp before it.
        previous: f64,
        /// Its stamp.
        stamp: f64,
    },
    /// A delta produced no pairs.
    #[error("delta {delta} {unit} produced no pose pairs (the trajectory spans {span:.3} {unit}); try a smaller delta")]
    NoPairs {
        /// Requested delta.
        delta: f64,
        /// Its unit.
        unit: &'static str,
        /// Extent of the trajectory in that unit.
        span: f64,
    },
    /// Alignment impossible (all points collinear or identical).
    #[error(
        "Umeyama alignment is degenerate: the matched positions span fewer than two dimensions"
    )]
    Degenerate,
    /// A delta unit needs stamps the trajectory lacks.
    #[error("a delta in seconds needs timed trajectories (KITTI files have no stamps)")]
    Untimed,
}
