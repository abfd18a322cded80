//! Per-channel statistics that merge exactly in any grouping (Chan et al.'s parallel
//! variance), so shards can be summarised in parallel and combined in a fixed order.

use serde::{Deserialize, Serialize};

/// Count, mean, sum of squared deviations, min and max of a set of values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Moments {
    /// Values seen.
    pub count: u64,
    /// Their mean (0 when empty).
    pub mean: f64,
    /// Sum of squared deviations from the mean.
    pub m2: f64,
    /// Smallest value (+inf when empty).
    pub min: f64,
    /// Largest value (−inf when empty).
    pub max: f64,
}

impl Default for Moments {
    fn default() -> Self {
        Moments {
            count: 0,
            mean: 0.0,
            m2: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }
    }
}

impl Moments {
    /// Moments of `values` by two passes (mean, then squared deviations): accurate for one block.
    pub fn of<I>(values: I) -> Self
    where
        I: Iterator<Item = f64> + Clone,
    {
        let mut n = 0u64;
        let mut sum = 0.0;
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.clone() {
            n += 1;
            sum += v;
            min = min.min(v);
            max = max.max(v);
        }
        if n == 0 {
            return Moments::default();
        }
        let mean = sum / n as f64;
        let m2 = values.map(|v| (v - mean) * (v - mean)).sum();
        Moments {
            count: n,
            mean,
            m2,
            min,
            max,
        }
    }

    /// Moments of each channel of interleaved 8-bit pixels (`channels` values per pixel),
    /// from a 256-bin histogram per channel: one pass, exact sums, and the squared
    /// deviations summed over at most 256 bins instead of every pixel.
    pub fn of_u8_channels(px: &[u8], channels: usize) -> Vec<Moments> {
        let mut hist = vec![[0u64; 256]; channels];
        for p in px.chunks_exact(channels) {
            for (h, &v) in hist.iter_mut().zip(p) {
                h[v as usize] += 1;
            }
        }
        hist.iter()
            .map(|h| {
                let n: u64 = h.iter().sum();
                if n == 0 {
                    return Moments::default();
                }
                let sum: u64 = h.iter().enumerate().map(|(v, &c)| v as u64 * c).sum();
                let mean = sum as f64 / n as f64;
                let m2 = h
                    .iter()
                    .enumerate()
                    .filter(|(_, &c)| c > 0)
                    .map(|(v, &c)| c as f64 * (v as f64 - mean) * (v as f64 - mean))
                    .sum();
                let min = h.iter().position(|&c| c > 0).expect("n > 0") as f64;
                let max = 255 - h.iter().rev().position(|&c| c > 0).expect("n > 0");
                Moments {
                    count: n,
                    mean,
                    m2,
                    min,
                    max: max as f64,
                }
            })
            .collect()
    }

    /// Folds `other` in (Chan, Golub & LeVeque 1979).
    pub fn merge(&mut self, other: &Moments) {
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = *other;
            return;
        }
        let (na, nb) = (self.count as f64, other.count as f64);
        let n = na + nb;
        let delta = other.mean - self.mean;
        self.mean += delta * nb / n;
        self.m2 += other.m2 + delta * delta * na * nb / n;
        self.count += other.count;
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }

    /// Population variance (numpy's default `ddof=0`).
    pub fn variance(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.m2 / self.count as f64
        }
    }

    /// Population standard deviation.
    pub fn std(&self) -> f64 {
        self.variance().sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn known_values() {
        let m = Moments::of([2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0].into_iter());
        assert_eq!(m.count, 8);
        assert_eq!(m.mean, 5.0);
        assert_eq!(m.std(), 2.0);
        assert_eq!((m.min, m.max), (2.0, 9.0));
        assert_eq!(Moments::of(std::iter::empty()).count, 0);
    }

    proptest! {
        #[test]
        fn merge_equals_whole(vals in proptest::collection::vec(-1e6f64..1e6, 1..300), cuts in proptest::collection::vec(0usize..300, 0..6)) {
            let whole = Moments::of(vals.iter().copied());
            let mut cuts: Vec<usize> = cuts.into_iter().map(|c| c % (vals.len() + 1)).collect();
            cuts.push(0);
            cuts.push(vals.len());
            cuts.sort();
            let mut merged = Moments::default();
            for w in cuts.windows(2) {
                merged.merge(&Moments::of(vals[w[0]..w[1]].iter().copied()));
            }
            prop_assert_eq!(merged.count, whole.count);
            let scale = whole.mean.abs().max(1.0);
            prop_assert!((merged.mean - whole.mean).abs() <= 1e-9 * scale);
            prop_assert!((merged.m2 - whole.m2).abs() <= 1e-9 * whole.m2.max(1.0));
            prop_assert_eq!(merged.min, whole.min);
            prop_assert_eq!(merged.max, whole.max);
        }
    }

    #[test]
    fn u8_channels_match_the_two_pass_moments() {
        let px: Vec<u8> = (0..3000u32).map(|i| ((i * 7919) % 251) as u8).collect();
        let got = Moments::of_u8_channels(&px, 3);
        for (c, m) in got.iter().enumerate() {
            let want = Moments::of(px.iter().skip(c).step_by(3).map(|&v| v as f64));
            assert_eq!((m.count, m.min, m.max), (want.count, want.min, want.max));
            assert!(
                (m.mean - want.mean).abs() < 1e-12,
                "{} {}",
                m.mean,
                want.mean
            );
            assert!(
                (m.m2 - want.m2).abs() < 1e-9 * want.m2,
                "{} {}",
                m.m2,
                want.m2
            );
        }
        assert_eq!(Moments::of_u8_channels(&[], 3), vec![Moments::default(); 3]);
    }
}
