//! The rigid EKF: every source fused with α = 1 always.

use super::{counts, fused_traj, Estimate, MethodInput, OdometryMethod};
use crate::stages::odometry::OdometryError;

/// Fusion with fixed weights.
pub struct RigidEkf;

impl OdometryMethod for RigidEkf {
    fn estimate(&self, input: &MethodInput) -> Result<Vec<Estimate>, OdometryError> {
        let f = (input.run)(&|_, _| 1.0)?;
        Ok(vec![Estimate {
            name: "rigid_ekf".into(),
            traj: fused_traj(&f),
            counts: Some(counts(input.cfg, &f)),
        }])
    }
}
