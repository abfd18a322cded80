//! The odometry methods a drive is scored on, as a list: each produces estimated trajectories
//! from the drive's odometry sources. A new method is a file here plus a line in [`METHODS`].

mod easf;
mod rigid_ekf;
mod sensors;

use std::collections::BTreeMap;

use ugv_algo::odometry::fusion::{Fused, OdomSample, SensorCounts};
use ugv_algo::traj::Trajectory;

use super::config::OdometryConfig;
use super::OdometryError;

/// Per-sensor measurement counts of a fused run, by sensor name.
pub type Counts = BTreeMap<String, SensorCounts>;

/// Runs the filter with an α(t, sensor) function.
pub type Runner<'a> = dyn Fn(&dyn Fn(f64, usize) -> f64) -> Result<Fused, OdometryError> + 'a;

/// What a method may use: the config, each sensor's trajectory and samples, the EKF replay,
/// and λ at a time (when the drive has environment classes).
pub struct MethodInput<'a> {
    /// The `[odometry]` section.
    pub cfg: &'a OdometryConfig,
    /// Per configured sensor, in λ order: its own trajectory (planar) and its samples.
    pub sources: &'a [(Trajectory, Vec<OdomSample>)],
    /// Replays the EKF over every source with the given α(t, sensor).
    pub run: &'a Runner<'a>,
    /// λ at a time (s), when the drive has classes and configurations.
    pub lambda_at: Option<&'a dyn Fn(f64) -> Vec<f64>>,
    /// λ at a time from the scene classifier, when one ran beside the labels.
    pub classifier_lambda_at: Option<&'a dyn Fn(f64) -> Vec<f64>>,
}

/// One estimated trajectory of a method.
pub struct Estimate {
    /// Name in reports and file names (`wheel`, `rigid_ekf`, ...).
    pub name: String,
    /// The trajectory.
    pub traj: Trajectory,
    /// Measurements used per sensor, for fused methods.
    pub counts: Option<Counts>,
}

/// An odometry method.
pub trait OdometryMethod: Sync {
    /// The estimates for a drive (none when the drive lacks what the method needs).
    fn estimate(&self, input: &MethodInput) -> Result<Vec<Estimate>, OdometryError>;
}

/// Every method, in report order: each sensor alone, the rigid EKF, EASF.
pub static METHODS: &[&dyn OdometryMethod] =
    &[&sensors::EachSensor, &rigid_ekf::RigidEkf, &easf::Easf];

use super::drive::fused_traj;

/// The per-sensor counts of a fused run, by sensor name.
pub fn counts(cfg: &OdometryConfig, f: &Fused) -> Counts {
    cfg.sensors
        .iter()
        .map(|s| s.name.clone())
        .zip(f.counts.iter().cloned())
        .collect()
}
