//! Scores of predicted against human steering: RMSE, MAE and left/straight/right accuracy.

use serde::Serialize;

use crate::shared::labels::steering_class;

/// One model's scores under one condition, over a set of samples.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Scores {
    /// Samples scored.
    pub n: usize,
    /// Root-mean-square error, steering units ([-100, 100]).
    pub rmse: f64,
    /// Mean absolute error, steering units.
    pub mae: f64,
    /// Share of samples whose predicted class (left / straight / right) is the human's.
    pub class_accuracy: f64,
}

/// Scores of `pred` against `truth` (same length); classes cut at ±`threshold`.
pub fn score(pred: &[f64], truth: &[f64], threshold: f64) -> Scores {
    let n = pred.len();
    if n == 0 {
        return Scores {
            n,
            rmse: f64::NAN,
            mae: f64::NAN,
            class_accuracy: f64::NAN,
        };
    }
    let (mut se, mut ae, mut hit) = (0.0, 0.0, 0usize);
    for (&p, &t) in pred.iter().zip(truth) {
        se += (p - t) * (p - t);
        ae += (p - t).abs();
        hit += usize::from(steering_class(p, threshold) == steering_class(t, threshold));
    }
    Scores {
        n,
        rmse: (se / n as f64).sqrt(),
        mae: ae / n as f64,
        class_accuracy: hit as f64 / n as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_by_hand() {
        let s = score(&[0.0, 20.0, -30.0], &[0.0, 10.0, -30.0], 10.0);
        assert_eq!(s.n, 3);
        assert!((s.rmse - (100.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((s.mae - 10.0 / 3.0).abs() < 1e-12);
        // 20 is right, 10 is straight (not beyond the threshold): one miss of three.
        assert!((s.class_accuracy - 2.0 / 3.0).abs() < 1e-12);
        assert!(score(&[], &[], 10.0).rmse.is_nan());
    }
}
