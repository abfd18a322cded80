//! Streaming per-stream statistics: counts, time ranges, rate, gaps and disorder, in
//! bounded memory.

use serde::Serialize;

/// Intervals used to estimate a stream's nominal period before gaps are judged.
const PERIOD_SAMPLES: usize = 1024;
/// A gap is an interval longer than this many nominal periods.
const GAP_PERIODS: i64 = 3;
/// Gaps listed in the manifest per stream (the count is always exact).
const MAX_LISTED_GAPS: usize = 100;

/// A time range in ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Range {
    /// First time.
    pub first_ns: i64,
    /// Last time.
    pub last_ns: i64,
}

/// A pause in a stream longer than three nominal periods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Gap {
    /// Time of the message before the gap.
    pub after_ns: i64,
    /// Length of the gap.
    pub gap_ns: i64,
}

/// Time statistics of one clock of one stream.
#[derive(Debug, Clone, Default)]
pub struct TimeStats {
    count: u64,
    first: i64,
    last: i64,
    min: i64,
    max: i64,
    prev: Option<i64>,
    out_of_order: u64,
    head: Vec<i64>,
    period: Option<i64>,
    gaps: Vec<Gap>,
    gap_count: u64,
}

/// Final figures of a [`TimeStats`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimeSummary {
    /// Earliest and latest time seen.
    pub range: Option<Range>,
    /// Mean rate (messages per second over the range).
    pub rate_hz: Option<f64>,
    /// Median interval of the first messages, ns.
    pub period_ns: Option<i64>,
    /// Messages whose time is before their predecessor's.
    pub out_of_order: u64,
    /// Number of gaps longer than three periods.
    pub gap_count: u64,
    /// The first gaps.
    pub gaps: Vec<Gap>,
}

impl TimeStats {
    /// Adds one time.
    pub fn push(&mut self, t: i64) {
        if self.count == 0 {
            self.first = t;
            self.min = t;
            self.max = t;
        }
        self.count += 1;
        self.last = t;
        self.min = self.min.min(t);
        self.max = self.max.max(t);
        if let Some(p) = self.prev {
            if t < p {
                self.out_of_order += 1;
            }
            match self.period {
                Some(period) => self.check_gap(p, t, period),
                None => {
                    self.head.push(t);
                    if self.head.len() > PERIOD_SAMPLES {
                        self.settle_period();
                    }
                }
            }
        } else {
            self.head.push(t);
        }
        self.prev = Some(t);
    }

    fn check_gap(&mut self, prev: i64, t: i64, period: i64) {
        let dt = t - prev;
        if period > 0 && dt > GAP_PERIODS * period {
            self.gap_count += 1;
            if self.gaps.len() < MAX_LISTED_GAPS {
                self.gaps.push(Gap {
                    after_ns: prev,
                    gap_ns: dt,
                });
            }
        }
    }

    fn settle_period(&mut self) {
        let head = std::mem::take(&mut self.head);
        let mut dts: Vec<i64> = head
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|&d| d > 0)
            .collect();
        if dts.is_empty() {
            self.period = Some(0);
            return;
        }
        dts.sort_unstable();
        let period = dts[dts.len() / 2];
        self.period = Some(period);
        for w in head.windows(2) {
            self.check_gap(w[0], w[1], period);
        }
    }

    /// The figures for the manifest.
    pub fn finish(mut self) -> TimeSummary {
        if self.period.is_none() && self.head.len() >= 3 {
            self.settle_period();
        }
        let range = (self.count > 0).then_some(Range {
            first_ns: self.min,
            last_ns: self.max,
        });
        let rate_hz = (self.count > 1 && self.max > self.min)
            .then(|| (self.count - 1) as f64 / ((self.max - self.min) as f64 * 1e-9));
        TimeSummary {
            range,
            rate_hz,
            period_ns: self.period.filter(|&p| p > 0),
            out_of_order: self.out_of_order,
            gap_count: self.gap_count,
            gaps: self.gaps,
        }
    }

    /// Messages seen.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// True when a non-zero time was seen (a header stamp that is actually set).
    pub fn any_nonzero(&self) -> bool {
        self.count > 0 && (self.min != 0 || self.max != 0)
    }

    /// First time pushed.
    pub fn first(&self) -> Option<i64> {
        (self.count > 0).then_some(self.first)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_and_rate() {
        let mut s = TimeStats::default();
        let mut t = 0i64;
        for i in 0..3000 {
            t += if i == 2000 || i == 10 {
                500_000_000
            } else {
                100_000_000
            };
            s.push(t);
        }
        let f = s.finish();
        assert_eq!(f.period_ns, Some(100_000_000));
        assert_eq!(f.gap_count, 2);
        assert_eq!(f.gaps[0].gap_ns, 500_000_000);
        assert_eq!(f.out_of_order, 0);
        let r = f.rate_hz.unwrap();
        assert!((r - 2999.0 / 300.7999).abs() < 0.1, "{r}");
    }

    #[test]
    fn disorder_counted() {
        let mut s = TimeStats::default();
        for t in [1, 3, 2, 4, 0] {
            s.push(t);
        }
        let f = s.finish();
        assert_eq!(f.out_of_order, 2);
        assert_eq!(
            f.range,
            Some(Range {
                first_ns: 0,
                last_ns: 4
            })
        );
    }
}
