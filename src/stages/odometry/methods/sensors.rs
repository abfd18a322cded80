//! Each odometry source alone (wheel, VO, ...): its own trajectory, unfused.

use super::{Estimate, MethodInput, OdometryMethod};
use crate::stages::odometry::OdometryError;

/// Every configured sensor's own trajectory.
pub struct EachSensor;

impl OdometryMethod for EachSensor {
    fn estimate(&self, input: &MethodInput) -> Result<Vec<Estimate>, OdometryError> {
        Ok(input
            .cfg
            .sensors
            .iter()
            .zip(input.sources)
            .map(|(s, (traj, _))| Estimate {
                name: s.name.clone(),
                traj: super::super::drive::project_xy(traj),
                counts: None,
            })
            .collect())
    }
}
