//! Environment-aware sensor fusion: α per sensor from the λ of the scene's class at each time.

use super::{counts, fused_traj, Estimate, MethodInput, OdometryMethod};
use crate::stages::odometry::OdometryError;

/// Fusion with λ chosen by the environment class; needs classes and configurations.
pub struct Easf;

impl OdometryMethod for Easf {
    fn estimate(&self, input: &MethodInput) -> Result<Vec<Estimate>, OdometryError> {
        let Some(lambda_at) = input.lambda_at else {
            return Ok(Vec::new());
        };
        let f = (input.run)(&|t, k| lambda_at(t)[k])?;
        Ok(vec![Estimate {
            name: "easf".into(),
            traj: fused_traj(&f),
            counts: Some(counts(input.cfg, &f)),
        }])
    }
}
