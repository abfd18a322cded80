//! Replaying odometry sources through the EKF. Each source is configured like a
//! robot_localization sensor: a 15-boolean vector `[x y z roll pitch yaw vx vy vz vroll
//! vpitch vyaw ax ay az]` of the fields it contributes, a differential flag (successive poses
//! become velocities) and a Mahalanobis gate. The sensor configuration λ scales each source's
//! covariance by 1/α at every measurement: α = 0 ignores it, α = 1 trusts its own covariance.

use nalgebra::DMatrix;
use thiserror::Error;

use super::ekf::{idx, wrap, Cov, Ekf, State, Update, N};

/// One odometry measurement (planar parts of a nav_msgs/Odometry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomSample {
    /// Seconds.
    pub t: f64,
    /// Pose `[x, y, yaw]` in the source's odometry frame.
    pub pose: [f64; 3],
    /// Covariance of `[x, y, yaw]` (row-major).
    pub pose_cov: [[f64; 3]; 3],
    /// Body twist `[vx, vyaw]`.
    pub twist: [f64; 2],
    /// Covariance of `[vx, vyaw]`.
    pub twist_cov: [[f64; 2]; 2],
}

/// The robot_localization field names, in order.
pub const FIELDS: [&str; 15] = [
    "x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "vroll", "vpitch", "vyaw", "ax", "ay",
    "az",
];

/// How one source feeds the filter.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    /// Name (`wheel`, `vo`, …), used for λ and in reports.
    pub name: String,
    /// Which fields are used.
    pub fields: [bool; 15],
    /// Turn successive poses into velocities instead of absolute poses.
    pub differential: bool,
    /// Mahalanobis threshold (standard deviations); `None` = no gate.
    pub gate: Option<f64>,
}

/// Filter-wide settings.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterConfig {
    /// Process noise density per state `[x, y, yaw, v, ω]` (variance per second).
    pub process_noise: [f64; N],
    /// Initial covariance diagonal.
    pub initial_cov: [f64; N],
}

/// A configuration the planar filter cannot run.
#[derive(Debug, Error, PartialEq)]
pub enum FusionError {
    /// A field outside the planar state.
    #[error("sensor `{sensor}`: field `{field}` is not in the planar filter's state (x, y, yaw, vx, vyaw)")]
    Unsupported {
        /// Sensor name.
        sensor: String,
        /// Field name.
        field: &'static str,
    },
    /// A sensor with nothing enabled.
    #[error("sensor `{0}` uses no fields: enable at least one of x, y, yaw, vx, vyaw")]
    NoFields(String),
    /// A covariance that is NaN, infinite or negative on the diagonal.
    #[error("sensor `{sensor}`, measurement {index} (t = {t:.6} s): covariance is not finite and non-negative")]
    BadCovariance {
        /// Sensor name.
        sensor: String,
        /// Index of the measurement.
        index: usize,
        /// Its time.
        t: f64,
    },
    /// No measurements at all.
    #[error("no measurements to fuse")]
    Empty,
}

/// Per-sensor counts of what happened to its measurements.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorCounts {
    /// Updates applied.
    pub used: usize,
    /// Refused by the gate.
    pub rejected: usize,
    /// Skipped because α = 0.
    pub ignored: usize,
    /// Skipped: singular innovation covariance, or the first differential sample.
    pub skipped: usize,
}

/// The fused trajectory.
#[derive(Debug, Clone, Default)]
pub struct Fused {
    /// Seconds, one per distinct measurement time.
    pub stamps: Vec<f64>,
    /// `[x, y, yaw]` after the measurements at that time.
    pub poses: Vec<[f64; 3]>,
    /// Counts per sensor, in input order.
    pub counts: Vec<SensorCounts>,
}

/// Fuses `sources` in time order (ties in input order). `alpha(t, k)` is α of sensor `k` at
/// time `t`. The filter starts at `start` (`[x, y, yaw]`) with zero velocity.
pub fn replay(
    sources: &[(SensorConfig, &[OdomSample])],
    filter: &FilterConfig,
    start: [f64; 3],
    mut alpha: impl FnMut(f64, usize) -> f64,
) -> Result<Fused, FusionError> {
    let mut plans = Vec::with_capacity(sources.len());
    for (cfg, samples) in sources {
        plans.push(Plan::new(cfg)?);
        for (i, s) in samples.iter().enumerate() {
            let ok = |c: f64| c.is_finite();
            let diag_ok =
                (0..3).all(|k| s.pose_cov[k][k] >= 0.0) && (0..2).all(|k| s.twist_cov[k][k] >= 0.0);
            if !(s.pose_cov.iter().flatten().all(|&c| ok(c))
                && s.twist_cov.iter().flatten().all(|&c| ok(c))
                && diag_ok)
            {
                return Err(FusionError::BadCovariance {
                    sensor: cfg.name.clone(),
                    index: i,
                    t: s.t,
                });
            }
        }
    }
    if sources.iter().all(|(_, s)| s.is_empty()) {
        return Err(FusionError::Empty);
    }
    let mut ekf = Ekf::new(
        State::from([start[0], start[1], start[2], 0.0, 0.0]),
        Cov::from_diagonal(&State::from(filter.initial_cov)),
        filter.process_noise,
    );
    let mut cursor = vec![0usize; sources.len()];
    let mut out = Fused {
        counts: vec![SensorCounts::default(); sources.len()],
        ..Default::default()
    };
    let mut now: Option<f64> = None;
    loop {
        // The next measurement: earliest time, lowest sensor index on ties.
        let mut next: Option<(usize, f64)> = None;
        for (k, (_, samples)) in sources.iter().enumerate() {
            if let Some(s) = samples.get(cursor[k]) {
                if next.is_none_or(|(_, t)| s.t < t) {
                    next = Some((k, s.t));
                }
            }
        }
        let Some((k, t)) = next else { break };
        let i = cursor[k];
        cursor[k] += 1;
        if let Some(t0) = now {
            ekf.predict(t - t0);
        }
        now = Some(now.map_or(t, |t0| t0.max(t)));
        let (cfg, samples) = &sources[k];
        let a = alpha(t, k).clamp(0.0, 1.0);
        let counts = &mut out.counts[k];
        if a == 0.0 {
            counts.ignored += 1;
        } else {
            let prev = i.checked_sub(1).map(|j| &samples[j]);
            match plans[k].measurement(&samples[i], prev) {
                None => counts.skipped += 1,
                Some((rows, z, r)) => match ekf.update(&rows, &z, &(r / a), cfg.gate) {
                    Update::Accepted { .. } => counts.used += 1,
                    Update::Rejected { .. } => counts.rejected += 1,
                    Update::Singular => counts.skipped += 1,
                },
            }
        }
        let pose = [ekf.x[idx::X], ekf.x[idx::Y], ekf.x[idx::YAW]];
        if out.stamps.last() == Some(&t) {
            *out.poses.last_mut().unwrap() = pose;
        } else {
            out.stamps.push(t);
            out.poses.push(pose);
        }
    }
    Ok(out)
}

/// Which rows of the state a sensor's measurement fills, decided once from its fields.
#[derive(Debug, Clone)]
struct Plan {
    pose: Vec<usize>,
    twist: Vec<usize>,
    differential: bool,
}

impl Plan {
    fn new(cfg: &SensorConfig) -> Result<Plan, FusionError> {
        for (f, name) in cfg.fields.iter().zip(FIELDS) {
            if *f && !matches!(name, "x" | "y" | "yaw" | "vx" | "vyaw") {
                return Err(FusionError::Unsupported {
                    sensor: cfg.name.clone(),
                    field: name,
                });
            }
        }
        // Pose components as indices into [x, y, yaw]; twist into [vx, vyaw].
        let pose: Vec<usize> = [(0, 0), (1, 1), (5, 2)]
            .iter()
            .filter(|(f, _)| cfg.fields[*f])
            .map(|p| p.1)
            .collect();
        let twist: Vec<usize> = [(6, 0), (11, 1)]
            .iter()
            .filter(|(f, _)| cfg.fields[*f])
            .map(|p| p.1)
            .collect();
        if pose.is_empty() && twist.is_empty() {
            return Err(FusionError::NoFields(cfg.name.clone()));
        }
        Ok(Plan {
            pose,
            twist,
            differential: cfg.differential,
        })
    }

    /// The state rows, values and covariance of one measurement; `None` when it cannot be
    /// formed (the first sample of a differential source, or zero elapsed time).
    fn measurement(
        &self,
        s: &OdomSample,
        prev: Option<&OdomSample>,
    ) -> Option<(Vec<usize>, Vec<f64>, DMatrix<f64>)> {
        // Each entry: (state row, value, source of its variance: (block, index)).
        let mut rows = Vec::new();
        let mut z = Vec::new();
        let mut var: Vec<(u8, usize)> = Vec::new();
        let mut diff: Option<([f64; 2], [[f64; 3]; 3], f64)> = None;
        if !self.pose.is_empty() {
            if self.differential {
                let p = prev?;
                let dt = s.t - p.t;
                if dt <= 0.0 {
                    return None;
                }
                let (sn, c) = p.pose[2].sin_cos();
                let (dx, dy) = (s.pose[0] - p.pose[0], s.pose[1] - p.pose[1]);
                let fwd = c * dx + sn * dy;
                let dyaw = wrap(s.pose[2] - p.pose[2]);
                // Integrated odometry's covariance grows: the increment's is the difference.
                // Where it does not grow, the current covariance stands in for it.
                let mut inc = s.pose_cov;
                for (row, prow) in inc.iter_mut().zip(&p.pose_cov) {
                    for (v, pv) in row.iter_mut().zip(prow) {
                        *v -= pv;
                    }
                }
                if !(0..3).all(|k| inc[k][k] > 0.0) {
                    inc = s.pose_cov;
                }
                diff = Some(([fwd / dt, dyaw / dt], inc, dt));
                for &j in &self.pose {
                    match j {
                        0 => {
                            rows.push(idx::V);
                            z.push(fwd / dt);
                            var.push((2, 0));
                        }
                        2 => {
                            rows.push(idx::W);
                            z.push(dyaw / dt);
                            var.push((2, 2));
                        }
                        _ => {} // lateral motion has no planar-state counterpart
                    }
                }
            } else {
                for &j in &self.pose {
                    rows.push([idx::X, idx::Y, idx::YAW][j]);
                    z.push(s.pose[j]);
                    var.push((0, j));
                }
            }
        }
        for &j in &self.twist {
            rows.push([idx::V, idx::W][j]);
            z.push(s.twist[j]);
            var.push((1, j));
        }
        if rows.is_empty() {
            return None;
        }
        let m = rows.len();
        let mut r = DMatrix::zeros(m, m);
        for a in 0..m {
            for b in 0..m {
                let (ba, ia) = var[a];
                let (bb, ib) = var[b];
                if ba != bb {
                    continue;
                }
                r[(a, b)] = match ba {
                    0 => s.pose_cov[ia][ib],
                    1 => s.twist_cov[ia][ib],
                    _ => {
                        let (_, inc, dt) = diff.as_ref().unwrap();
                        inc[ia][ib] / (dt * dt)
                    }
                };
            }
        }
        Some((rows, z, r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields(names: &[&str]) -> [bool; 15] {
        let mut f = [false; 15];
        for n in names {
            f[FIELDS.iter().position(|x| x == n).unwrap()] = true;
        }
        f
    }

    fn straight(rate: f64, secs: f64, speed: f64, var: f64) -> Vec<OdomSample> {
        (0..=(rate * secs) as usize)
            .map(|i| {
                let t = i as f64 / rate;
                OdomSample {
                    t,
                    pose: [speed * t, 0.0, 0.0],
                    pose_cov: [
                        [var * (1.0 + t), 0.0, 0.0],
                        [0.0, var * (1.0 + t), 0.0],
                        [0.0, 0.0, var * (1.0 + t)],
                    ],
                    twist: [speed, 0.0],
                    twist_cov: [[var, 0.0], [0.0, var]],
                }
            })
            .collect()
    }

    fn filter() -> FilterConfig {
        FilterConfig {
            process_noise: [1e-4, 1e-4, 1e-4, 0.5, 0.5],
            initial_cov: [1e-6, 1e-6, 1e-6, 1.0, 1.0],
        }
    }

    #[test]
    fn fusion_of_two_speeds_lands_between_them_by_their_variances() {
        let a = straight(50.0, 10.0, 1.0, 0.01);
        let b = straight(50.0, 10.0, 2.0, 0.04);
        let tw = |n: &str| SensorConfig {
            name: n.into(),
            fields: fields(&["vx", "vyaw"]),
            differential: false,
            gate: None,
        };
        let f = replay(
            &[(tw("a"), &a), (tw("b"), &b)],
            &filter(),
            [0.0; 3],
            |_, _| 1.0,
        )
        .unwrap();
        let end = f.poses.last().unwrap()[0];
        // Inverse-variance weights 0.8 / 0.2 → 1.2 m/s over 10 s (minus the start-up).
        assert!((end - 12.0).abs() < 0.3, "{end}");
        assert_eq!(f.counts[0].used, 501);
        // α = 0 ignores the second source entirely: speed 1.
        let f = replay(
            &[(tw("a"), &a), (tw("b"), &b)],
            &filter(),
            [0.0; 3],
            |_, k| if k == 1 { 0.0 } else { 1.0 },
        )
        .unwrap();
        assert!((f.poses.last().unwrap()[0] - 10.0).abs() < 0.1);
        assert_eq!(f.counts[1].ignored, 501);
        // α = 0.25 inflates b's variance 4×: weights 16:1 … nearer to a.
        let g = replay(
            &[(tw("a"), &a), (tw("b"), &b)],
            &filter(),
            [0.0; 3],
            |_, k| if k == 1 { 0.25 } else { 1.0 },
        )
        .unwrap();
        let e = g.poses.last().unwrap()[0];
        assert!(e > 10.0 && e < 11.0, "{e}");
    }

    #[test]
    fn differential_poses_become_velocities() {
        let a = straight(20.0, 5.0, 1.5, 1e-4);
        let cfg = SensorConfig {
            name: "vo".into(),
            fields: fields(&["x", "yaw"]),
            differential: true,
            gate: None,
        };
        let f = replay(&[(cfg, &a)], &filter(), [0.0; 3], |_, _| 1.0).unwrap();
        assert_eq!(f.counts[0].skipped, 1);
        assert!((f.poses.last().unwrap()[0] - 7.5).abs() < 0.2);
    }

    #[test]
    fn bad_configs_and_covariances_are_named() {
        let a = straight(10.0, 1.0, 1.0, 0.01);
        let cfg = SensorConfig {
            name: "imu".into(),
            fields: fields(&["ax"]),
            differential: false,
            gate: None,
        };
        assert_eq!(
            replay(&[(cfg, &a)], &filter(), [0.0; 3], |_, _| 1.0)
                .unwrap_err()
                .to_string(),
            "sensor `imu`: field `ax` is not in the planar filter's state (x, y, yaw, vx, vyaw)"
        );
        let mut b = a.clone();
        b[3].twist_cov[0][0] = f64::NAN;
        let cfg = SensorConfig {
            name: "wheel".into(),
            fields: fields(&["vx"]),
            differential: false,
            gate: None,
        };
        let e = replay(&[(cfg, &b)], &filter(), [0.0; 3], |_, _| 1.0).unwrap_err();
        assert_eq!(
            e,
            FusionError::BadCovariance {
                sensor: "wheel".into(),
                index: 3,
                t: 0.3
            }
        );
    }
}
