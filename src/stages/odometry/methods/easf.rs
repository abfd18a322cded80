//! Environment-aware sensor fusion: α per sensor from the λ of the scene's class at each time.

use super::{counts, fused_traj, Estimate, MethodInput, OdometryMethod};
use crate::stages::odometry::OdometryError;

/// Fusion with λ chosen by the environment class; needs classes and configurations.
pub struct Easf;

impl OdometryMethod for Easf {
    fn estimate(&self, input: &MethodInput) -> Result<Vec<Estimate>, OdometryError> {
        let mut out = Vec::new();
        // `easf`: λ from the labels (or, alone, the classifier); `easf_classifier`: λ from
        // the classifier beside the labels, so a report shows both.
        for (name, lambda_at) in [
            ("easf", input.lambda_at),
            ("easf_classifier", input.classifier_lambda_at),
        ] {
            let Some(lambda_at) = lambda_at else {
                continue;
            };
            let f = (input.run)(&|t, k| lambda_at(t)[k])?;
            out.push(Estimate {
                name: name.into(),
                traj: fused_traj(&f),
                counts: Some(counts(input.cfg, &f)),
            });
        }
        Ok(out)
    }
}
