//! Driving quality of the steering study: per LiDAR scan, the minimum distance to the left
//! and to the right wall among points beside the vehicle (a longitudinal and a height band);
//! over a drive, the variance of each, per direction of travel around the route.

use std::collections::BTreeMap;

use serde::Serialize;
use ugv_algo::traj::Trajectory;

use super::OdometryError;
use crate::config::dataset::LidarConfig;
pub use crate::config::odometry::QualityConfig;
use crate::shared::scans::ScanSource;
use crate::store::reader::Drive;

/// Distribution of one side's minimum distances.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Side {
    /// Scans with a wall point on this side.
    pub scans: usize,
    /// Mean minimum distance (m).
    pub mean_m: f64,
    /// Variance of the minimum distance (m²): the study's score, lower is steadier.
    pub variance_m2: f64,
    /// Smallest minimum distance (m).
    pub min_m: f64,
    /// Largest minimum distance (m).
    pub max_m: f64,
}

/// Scores for one direction of travel.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Direction {
    /// Scans evaluated.
    pub scans: usize,
    /// Left wall.
    pub left: Side,
    /// Right wall.
    pub right: Side,
}

fn side(v: &[f64]) -> Side {
    let n = v.len();
    if n == 0 {
        return Side {
            scans: 0,
            mean_m: f64::NAN,
            variance_m2: f64::NAN,
            min_m: f64::NAN,
            max_m: f64::NAN,
        };
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
    Side {
        scans: n,
        mean_m: mean,
        variance_m2: var,
        min_m: v.iter().copied().fold(f64::INFINITY, f64::min),
        max_m: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    }
}

/// Direction of travel around the route: the sign of the area swept about the route's
/// centroid over a window, so the odd corner that turns the other way in a non-convex loop
/// does not flip it; "stopped" where the vehicle barely moves.
struct Directions {
    stamps: Vec<f64>,
    prefix: Vec<f64>,
    speed: Vec<f64>,
    half: f64,
}

impl Directions {
    fn new(gt: &Trajectory, window_s: f64) -> Directions {
        let n = gt.len();
        let (sx, sy) = gt
            .poses
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.t[0], a.1 + p.t[1]));
        let c = [sx / n as f64, sy / n as f64];
        let mut prefix = vec![0.0; n + 1];
        let mut speed = vec![0.0; n];
        for k in 0..n {
            let (a, b) = (
                &gt.poses[k.saturating_sub(1)].t,
                &gt.poses[(k + 1).min(n - 1)].t,
            );
            let dt = gt.stamps[(k + 1).min(n - 1)] - gt.stamps[k.saturating_sub(1)];
            let p = &gt.poses[k].t;
            let (rx, ry, vx, vy) = (p[0] - c[0], p[1] - c[1], b[0] - a[0], b[1] - a[1]);
            prefix[k + 1] = prefix[k] + (rx * vy - ry * vx);
            speed[k] = if dt > 0.0 { vx.hypot(vy) / dt } else { 0.0 };
        }
        Directions {
            stamps: gt.stamps.clone(),
            prefix,
            speed,
            half: window_s / 2.0,
        }
    }

    fn at(&self, t: f64) -> &'static str {
        let n = self.stamps.len();
        let k = self.stamps.partition_point(|&s| s < t).min(n - 1);
        if self.speed[k] < 0.05 {
            return "stopped";
        }
        let a = self.stamps.partition_point(|&s| s < t - self.half);
        let b = self.stamps.partition_point(|&s| s <= t + self.half);
        if self.prefix[b] - self.prefix[a] >= 0.0 {
            "counterclockwise"
        } else {
            "clockwise"
        }
    }
}

/// Scores a drive: `all` plus each direction of travel found with the ground truth.
pub fn evaluate(
    drive: &Drive,
    cfg: &QualityConfig,
    gt: Option<&Trajectory>,
) -> Result<BTreeMap<String, Direction>, OdometryError> {
    let lidar = LidarConfig::default();
    let stream = drive
        .streams_with_role(crate::config::Role::Lidar)
        .first()
        .map(|(_, s)| (*s).clone())
        .ok_or_else(|| {
            OdometryError::Config(format!(
                "{}: no `lidar` stream, which driving_quality needs",
                drive.dir.display()
            ))
        })?;
    let mut src = ScanSource::new(drive, &stream, &lidar, true)?;
    let directions = gt
        .filter(|g| g.len() >= 2)
        .map(|g| Directions::new(g, cfg.direction_window_s));
    let mut by: BTreeMap<String, (Vec<f64>, Vec<f64>, usize)> = BTreeMap::new();
    let min_r2 = (cfg.min_range_m * cfg.min_range_m) as f32;
    while let Some(item) = src.next_scan()? {
        if cfg.complete_scans_only && !item.scan.meta.complete {
            continue;
        }
        let p = &item.scan.points;
        let (mut left, mut right) = (f32::INFINITY, f32::INFINITY);
        for i in 0..p.len() {
            let (x, y, z) = (p.x[i], p.y[i], p.z[i]);
            if (x as f64) < cfg.x_band_m[0]
                || (x as f64) > cfg.x_band_m[1]
                || (z as f64) < cfg.z_band_m[0]
                || (z as f64) > cfg.z_band_m[1]
            {
                continue;
            }
            if x * x + y * y + z * z < min_r2 {
                continue;
            }
            if y > 0.0 {
                left = left.min(y);
            } else {
                right = right.min(-y);
            }
        }
        let wall = cfg.max_wall_m as f32;
        if left > wall {
            left = f32::INFINITY;
        }
        if right > wall {
            right = f32::INFINITY;
        }
        let t = item.time_ns as f64 * 1e-9;
        let mut keys = vec!["all"];
        if let Some(d) = &directions {
            keys.push(d.at(t));
        }
        for k in keys {
            let e = by.entry(k.to_string()).or_default();
            e.2 += 1;
            if left.is_finite() {
                e.0.push(left as f64);
            }
            if right.is_finite() {
                e.1.push(right as f64);
            }
        }
    }
    Ok(by
        .into_iter()
        .map(|(k, (l, r, n))| {
            (
                k,
                Direction {
                    scans: n,
                    left: side(&l),
                    right: side(&r),
                },
            )
        })
        .collect())
}
