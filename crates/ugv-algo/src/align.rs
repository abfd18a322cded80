//! Time alignment of streams: which message of a stream goes with a sample time.
//!
//! Every function takes times sorted ascending (ns); callers sort once per drive.

use serde::{Deserialize, Serialize};

/// How a sample picks its frame of another stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Policy {
    /// The most recent frame at or before the sample time: what a running robot had.
    #[default]
    LatestBefore,
    /// The frame closest in time, before or after (ties go to the earlier frame).
    Nearest,
}

/// Index into `times` of the frame chosen for `t`, or `None` when there is none (an empty
/// stream, or no frame at or before `t` under [`Policy::LatestBefore`]).
pub fn choose(times: &[i64], t: i64, policy: Policy) -> Option<usize> {
    // First index with time > t.
    let after = times.partition_point(|&x| x <= t);
    match policy {
        Policy::LatestBefore => after.checked_sub(1),
        Policy::Nearest => {
            let before = after.checked_sub(1);
            match (before, times.get(after)) {
                (None, None) => None,
                (Some(b), None) => Some(b),
                (None, Some(_)) => Some(after),
                (Some(b), Some(&a)) => {
                    // i128: differences of extreme i64 stamps must not overflow.
                    if (a as i128 - t as i128) < (t as i128 - times[b] as i128) {
                        Some(after)
                    } else {
                        Some(b)
                    }
                }
            }
        }
    }
}

/// How a sampled signal is evaluated between its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interpolation {
    /// The last value at or before the time (causal).
    #[default]
    Hold,
    /// Linear between the values either side (uses the next command: not causal).
    Linear,
}

/// Why a signal has no value at a time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Miss {
    /// No sample at or before the time (or, linear, none after it).
    NoSample,
    /// The nearest usable sample is older (or, linear, further away) than the window.
    Stale,
}

/// A scalar signal: sorted times and their values.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Signal {
    /// Sample times, ns, ascending.
    pub t: Vec<i64>,
    /// Values.
    pub v: Vec<f64>,
}

impl Signal {
    /// A signal from unsorted (time, value) pairs; equal times keep their input order.
    pub fn from_pairs(mut pairs: Vec<(i64, f64)>) -> Self {
        pairs.sort_by_key(|p| p.0);
        let (t, v) = pairs.into_iter().unzip();
        Signal { t, v }
    }

    /// The value at `t`: hold-last needs a sample at most `window_ns` before `t`; linear needs
    /// samples either side, each at most `window_ns` away (an exact hit needs only itself).
    pub fn at(&self, t: i64, interp: Interpolation, window_ns: i64) -> Result<f64, Miss> {
        let after = self.t.partition_point(|&x| x <= t);
        let Some(b) = after.checked_sub(1) else {
            return Err(Miss::NoSample);
        };
        let age = t as i128 - self.t[b] as i128;
        match interp {
            Interpolation::Hold => {
                if age > window_ns as i128 {
                    Err(Miss::Stale)
                } else {
                    Ok(self.v[b])
                }
            }
            Interpolation::Linear => {
                if age == 0 {
                    return Ok(self.v[b]);
                }
                let Some(&ta) = self.t.get(after) else {
                    return Err(Miss::NoSample);
                };
                let lead = ta as i128 - t as i128;
                if age > window_ns as i128 || lead > window_ns as i128 {
                    return Err(Miss::Stale);
                }
                let w = age as f64 / (ta as i128 - self.t[b] as i128) as f64;
                Ok(self.v[b] + (self.v[after] - self.v[b]) * w)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn latest_before_and_nearest() {
        let t = [10, 20, 30];
        assert_eq!(choose(&t, 5, Policy::LatestBefore), None);
        assert_eq!(choose(&t, 10, Policy::LatestBefore), Some(0));
        assert_eq!(choose(&t, 29, Policy::LatestBefore), Some(1));
        assert_eq!(choose(&t, 99, Policy::LatestBefore), Some(2));
        assert_eq!(choose(&t, 5, Policy::Nearest), Some(0));
        assert_eq!(choose(&t, 24, Policy::Nearest), Some(1));
        assert_eq!(choose(&t, 25, Policy::Nearest), Some(1), "tie goes earlier");
        assert_eq!(choose(&t, 26, Policy::Nearest), Some(2));
        assert_eq!(choose(&[], 26, Policy::Nearest), None);
    }

    #[test]
    fn hold_and_linear() {
        let s = Signal::from_pairs(vec![(200, 3.0), (100, 1.0)]);
        assert_eq!(s.at(50, Interpolation::Hold, 1000), Err(Miss::NoSample));
        assert_eq!(s.at(150, Interpolation::Hold, 1000), Ok(1.0));
        assert_eq!(s.at(150, Interpolation::Hold, 40), Err(Miss::Stale));
        assert_eq!(s.at(150, Interpolation::Linear, 1000), Ok(2.0));
        assert_eq!(s.at(175, Interpolation::Linear, 1000), Ok(2.5));
        assert_eq!(s.at(200, Interpolation::Linear, 0), Ok(3.0));
        assert_eq!(s.at(250, Interpolation::Linear, 1000), Err(Miss::NoSample));
        assert_eq!(s.at(150, Interpolation::Linear, 49), Err(Miss::Stale));
    }

    proptest! {
        #[test]
        fn choose_matches_brute_force(mut times in proptest::collection::vec(-1000i64..1000, 0..40), t in -1100i64..1100) {
            times.sort();
            let lb = choose(&times, t, Policy::LatestBefore);
            let brute_lb = times.iter().rposition(|&x| x <= t);
            prop_assert_eq!(lb, brute_lb);
            let nn = choose(&times, t, Policy::Nearest);
            match nn {
                None => prop_assert!(times.is_empty()),
                Some(i) => {
                    let d = (times[i] - t).abs();
                    prop_assert!(times.iter().all(|&x| (x - t).abs() >= d));
                }
            }
        }

        #[test]
        fn linear_stays_between_neighbours(vals in proptest::collection::vec((0i64..10_000, -100.0f64..100.0), 2..30), t in 0i64..10_000) {
            let s = Signal::from_pairs(vals);
            if let Ok(v) = s.at(t, Interpolation::Linear, i64::MAX / 4) {
                let after = s.t.partition_point(|&x| x <= t);
                let b = after - 1;
                let hi = if s.t[b] == t { s.v[b] } else { s.v[after] };
                let (lo, hi) = (s.v[b].min(hi), s.v[b].max(hi));
                prop_assert!(v >= lo - 1e-9 && v <= hi + 1e-9);
            }
        }
    }
}
