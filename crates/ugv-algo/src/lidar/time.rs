//! Clocks: the device's µs-past-the-hour counter resolved against host time, offset and drift
//! statistics, and position packets (NMEA `$GPRMC` plus PPS status).
//!
//! The device counter says nothing about which hour it is. [`ClockResolver`] takes the hour
//! nearest to the packet's host time (pcap capture time or message stamp): correct while
//! host and device clocks differ by less than 30 minutes, and across the top-of-hour rollover
//! by construction. Without a host time it follows continuity from the previous packet
//! (first packet: the hour starting at the Unix epoch), so raw payload dumps still get
//! monotonic times — µs past an unknown hour.

use crate::lidar::error::{LidarError, Result};

/// One hour in ns.
pub const HOUR_NS: i64 = 3_600_000_000_000;

/// Device time (ns since epoch) for `device_us` past the hour nearest to `reference_ns`.
pub fn resolve_nearest_hour(device_us: u32, reference_ns: i64) -> i64 {
    let dev_ns = device_us as i64 * 1000;
    let hour_start = (reference_ns - dev_ns + HOUR_NS / 2).div_euclid(HOUR_NS) * HOUR_NS;
    hour_start + dev_ns
}

/// Resolves device times packet by packet.
#[derive(Debug, Clone, Default)]
pub struct ClockResolver {
    last_device_ns: Option<i64>,
}

impl ClockResolver {
    /// A resolver with no history.
    pub fn new() -> Self {
        Self::default()
    }

    /// Device time of a packet, ns since epoch: against `host_ns` when given, else against
    /// the previous packet's device time.
    pub fn resolve(&mut self, device_us: u32, host_ns: Option<i64>) -> i64 {
        let reference = host_ns
            .or(self.last_device_ns)
            .unwrap_or(device_us as i64 * 1000);
        let t = resolve_nearest_hour(device_us, reference);
        self.last_device_ns = Some(t);
        t
    }
}

/// Initial width of the envelope's time bins, ns of device time (10 ms: several packets of
/// any Velodyne per bin, and enough bins on a capture of a fraction of a second).
pub const CLOCK_BIN_NS: i64 = 10_000_000;
/// Most occupied bins kept; past it the bin width doubles and neighbours merge.
pub const CLOCK_MAX_BINS: usize = 512;
/// Samples kept (uniformly, reproducibly) for the jitter percentiles.
pub const CLOCK_JITTER_SAMPLES: usize = 4096;

/// The sample with the smallest offset in one time bin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Bin {
    /// Bin index: `floor(t / width)`.
    key: i64,
    /// Device time of the minimum, ns since the first sample.
    t: i64,
    /// Its host − device offset, ns.
    off: i64,
}

impl Bin {
    fn take_min(&mut self, other: Bin) {
        if other.off < self.off || (other.off == self.off && other.t < self.t) {
            self.t = other.t;
            self.off = other.off;
        }
    }
}

/// Streaming host − device clock statistics for one drive, with a robust drift estimate.
///
/// Network and capture latency only ever add delay, so the true offset between the clocks is
/// the **lower envelope** of host − device over time; everything above it is latency. The
/// envelope is estimated as follows:
///
/// 1. Samples whose host stamp repeats the previous sample's are left out of the envelope: a
///    host clock that did not tick says those packets arrived *earlier* than they did (a
///    coarse capture clock — rust-lidar-utils' `velodyne_example.pcap` ticks every
///    ~15.6 ms), the one case where the offset lies below the envelope. The first sample after each tick is at most
///    one packet spacing stale.
/// 2. Device time is cut into fixed bins (10 ms to start with); each bin keeps its sample of
///    smallest offset (time and offset of that very sample, so wide bins are not biased).
///    At most [`CLOCK_MAX_BINS`] bins are kept: past that the width doubles and neighbouring
///    bins merge, which is exact for minima, so memory stays bounded on any drive length.
/// 3. Drift is the Theil–Sen slope (median of all pairwise slopes) of the bin minima: a
///    bin holding only delayed packets (a capture stall, a burst after a hole) is an outlier
///    the median ignores up to ~29 % of bins. The offset is the median of the bin minima's
///    intercepts on that slope.
/// 4. Jitter is the distribution of every sample's residual above that line, from a
///    reproducible uniform sample of at most [`CLOCK_JITTER_SAMPLES`] samples (exact below).
///
/// State is bounded (about 80 KB at most); [`ClockStats::summary`] costs O(bins²).
#[derive(Debug, Clone)]
pub struct ClockStats {
    n: u64,
    first: Option<(i64, i64)>,
    last: (i64, i64),
    min: i64,
    max: i64,
    /// Sum of (offset − first offset), for the mean.
    s_o: f64,
    last_host: Option<i64>,
    repeats: u64,
    width: i64,
    cur: Option<Bin>,
    /// Closed bins, sorted by key; `cur` is not in here.
    bins: Vec<Bin>,
    /// Samples offered to the jitter reservoir.
    kept: u64,
    reservoir: Vec<(i64, i64)>,
    rng: u64,
}

impl Default for ClockStats {
    fn default() -> Self {
        ClockStats {
            n: 0,
            first: None,
            last: (0, 0),
            min: 0,
            max: 0,
            s_o: 0.0,
            last_host: None,
            repeats: 0,
            width: CLOCK_BIN_NS,
            cur: None,
            bins: Vec::new(),
            kept: 0,
            reservoir: Vec::new(),
            rng: 0x5EED_C10C_D81F_7000,
        }
    }
}

/// What [`ClockStats`] found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClockSummary {
    /// Samples.
    pub samples: u64,
    /// Mean host − device offset, ns (latency included).
    pub mean_offset_ns: f64,
    /// Smallest offset, ns.
    pub min_offset_ns: i64,
    /// Largest offset, ns.
    pub max_offset_ns: i64,
    /// Offset at the first sample, ns.
    pub first_offset_ns: i64,
    /// Offset at the last sample, ns.
    pub last_offset_ns: i64,
    /// Device time of the first sample, ns since epoch (where `offset_ns` applies).
    pub first_device_ns: i64,
    /// Lower envelope of host − device at `first_device_ns`, ns: the clock offset without
    /// latency (plus the smallest latency the capture ever saw). With a coarse host clock
    /// (`host_repeats` > 0) up to one packet spacing below the truth.
    pub offset_ns: f64,
    /// Slope of the lower envelope over device time: host clock rate minus device clock rate,
    /// parts per million (Theil–Sen over the bin minima; 0 with fewer than two bins).
    pub drift_ppm: f64,
    /// 95 % confidence interval of `drift_ppm` (Sen's distribution-free interval over the
    /// pairwise slopes, treating bins as independent), ppm; `None` with too few bins (< 6).
    /// Short captures cannot pin drift down: on 0.1 s, 20 µs of latency noise is 200 ppm.
    pub drift_ci95_ppm: Option<(f64, f64)>,
    /// Median residual of the samples above the envelope (typical latency), ns.
    pub jitter_p50_ns: f64,
    /// 90th percentile of the residuals, ns.
    pub jitter_p90_ns: f64,
    /// 99th percentile of the residuals, ns.
    pub jitter_p99_ns: f64,
    /// Bin minima the envelope was fitted through.
    pub envelope_bins: usize,
    /// Width of those bins, ms of device time.
    pub bin_width_ms: f64,
    /// Samples whose host stamp repeated the previous one (coarse host clock), left out of
    /// the envelope and the jitter.
    pub host_repeats: u64,
    /// Device time span covered, s.
    pub span_s: f64,
}

impl ClockSummary {
    /// A device-clock time on the host clock: the lower-envelope offset (latency removed)
    /// plus the drift since `first_device_ns`.
    pub fn device_to_host_ns(&self, device_ns: i64) -> i64 {
        let dt = (device_ns - self.first_device_ns) as f64;
        device_ns + (self.offset_ns + self.drift_ppm * 1e-6 * dt).round() as i64
    }
}

impl ClockStats {
    /// No samples yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one packet's host and resolved device time.
    pub fn push(&mut self, host_ns: i64, device_ns: i64) {
        let off = host_ns - device_ns;
        let (t0, o0) = *self.first.get_or_insert((device_ns, off));
        if self.n == 0 {
            self.min = off;
            self.max = off;
        }
        self.n += 1;
        self.last = (device_ns, off);
        self.min = self.min.min(off);
        self.max = self.max.max(off);
        self.s_o += (off - o0) as f64;
        if self.last_host.replace(host_ns) == Some(host_ns) {
            self.repeats += 1;
            return;
        }
        let t = device_ns - t0;
        let bin = Bin {
            key: t.div_euclid(self.width),
            t,
            off,
        };
        match &mut self.cur {
            Some(c) if c.key == bin.key => c.take_min(bin),
            cur => {
                if let Some(done) = cur.replace(bin) {
                    self.close(done);
                }
            }
        }
        self.sample(t, off);
    }

    /// Files a finished bin, merging with one of the same key; coarsens past the cap.
    fn close(&mut self, bin: Bin) {
        match self.bins.last_mut() {
            None => self.bins.push(bin),
            Some(l) if l.key < bin.key => self.bins.push(bin),
            Some(l) if l.key == bin.key => l.take_min(bin),
            Some(_) => match self.bins.binary_search_by_key(&bin.key, |b| b.key) {
                Ok(i) => self.bins[i].take_min(bin),
                Err(i) => self.bins.insert(i, bin),
            },
        }
        while self.bins.len() > CLOCK_MAX_BINS {
            self.width *= 2;
            coarsen(&mut self.bins);
            if let Some(c) = &mut self.cur {
                c.key = c.key.div_euclid(2);
            }
        }
    }

    /// Reservoir sampling (algorithm R) with a fixed-seed generator: reproducible.
    fn sample(&mut self, t: i64, off: i64) {
        self.kept += 1;
        if self.reservoir.len() < CLOCK_JITTER_SAMPLES {
            self.reservoir.push((t, off));
            return;
        }
        // splitmix64
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        let j = ((z as u128 * self.kept as u128) >> 64) as usize;
        if j < CLOCK_JITTER_SAMPLES {
            self.reservoir[j] = (t, off);
        }
    }

    /// Number of samples.
    pub fn samples(&self) -> u64 {
        self.n
    }

    /// Summary, `None` before the first sample.
    pub fn summary(&self) -> Option<ClockSummary> {
        let (t0, o0) = self.first?;
        let mut bins = self.bins.clone();
        if let Some(c) = self.cur {
            match bins.binary_search_by_key(&c.key, |b| b.key) {
                Ok(i) => bins[i].take_min(c),
                Err(i) => bins.insert(i, c),
            }
        }
        // Offsets relative to the first sample's: f64 keeps every ns.
        let pts: Vec<(f64, f64)> = bins
            .iter()
            .map(|b| (b.t as f64, (b.off - o0) as f64))
            .collect();
        let (slope, ci) = match theil_sen(&pts) {
            Some((m, ci)) => (m, ci),
            None => (0.0, None),
        };
        let mut icept: Vec<f64> = pts.iter().map(|&(t, o)| o - slope * t).collect();
        let intercept = median(&mut icept).unwrap_or(0.0);
        let mut res: Vec<f64> = self
            .reservoir
            .iter()
            .map(|&(t, o)| (o - o0) as f64 - (intercept + slope * t as f64))
            .collect();
        res.sort_by(f64::total_cmp);
        let q = |p: f64| quantile_sorted(&res, p).unwrap_or(0.0);
        Some(ClockSummary {
            samples: self.n,
            mean_offset_ns: o0 as f64 + self.s_o / self.n as f64,
            min_offset_ns: self.min,
            max_offset_ns: self.max,
            first_offset_ns: o0,
            last_offset_ns: self.last.1,
            first_device_ns: t0,
            offset_ns: o0 as f64 + intercept,
            // ns of offset per ns of device time, ×1e6 → ppm.
            drift_ppm: slope * 1e6,
            drift_ci95_ppm: ci.map(|(lo, hi)| (lo * 1e6, hi * 1e6)),
            jitter_p50_ns: q(0.50),
            jitter_p90_ns: q(0.90),
            jitter_p99_ns: q(0.99),
            envelope_bins: bins.len(),
            bin_width_ms: self.width as f64 * 1e-6,
            host_repeats: self.repeats,
            span_s: (self.last.0 - t0) as f64 * 1e-9,
        })
    }
}

/// Halves the resolution of sorted bins: keys `k` → `floor(k / 2)`, equal keys merged.
fn coarsen(bins: &mut Vec<Bin>) {
    let mut w = 0usize;
    for r in 0..bins.len() {
        let mut b = bins[r];
        b.key = b.key.div_euclid(2);
        if w > 0 && bins[w - 1].key == b.key {
            bins[w - 1].take_min(b);
        } else {
            bins[w] = b;
            w += 1;
        }
    }
    bins.truncate(w);
}

/// Median of `v` (the mean of the two middle values for even lengths), `None` when empty.
/// Reorders `v`.
fn median(v: &mut [f64]) -> Option<f64> {
    let n = v.len();
    if n == 0 {
        return None;
    }
    let (_, &mut hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        return Some(hi);
    }
    let lo = v[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(0.5 * (lo + hi))
}

/// Linear-interpolated quantile `p` of sorted `v`.
fn quantile_sorted(v: &[f64], p: f64) -> Option<f64> {
    let last = v.len().checked_sub(1)?;
    let x = p.clamp(0.0, 1.0) * last as f64;
    let i = x.floor() as usize;
    let j = (i + 1).min(last);
    Some(v[i] + (v[j] - v[i]) * (x - i as f64))
}

/// Theil–Sen slope: the median of the slopes of all pairs with distinct x, and Sen's 95 %
/// confidence interval (ranks `(N ∓ C)/2` of the N sorted slopes, C = 1.96·√(n(n−1)(2n+5)/18),
/// ties ignored) when it exists. `None` with fewer than two distinct x.
#[allow(clippy::type_complexity)]
fn theil_sen(pts: &[(f64, f64)]) -> Option<(f64, Option<(f64, f64)>)> {
    let mut slopes = Vec::with_capacity(pts.len() * pts.len().saturating_sub(1) / 2);
    for (i, &(xi, yi)) in pts.iter().enumerate() {
        for &(xj, yj) in &pts[i + 1..] {
            if xj != xi {
                slopes.push((yj - yi) / (xj - xi));
            }
        }
    }
    slopes.sort_unstable_by(f64::total_cmp);
    let m = quantile_sorted(&slopes, 0.5)?;
    let n = pts.len() as f64;
    let big_n = slopes.len() as f64;
    let c = 1.96 * (n * (n - 1.0) * (2.0 * n + 5.0) / 18.0).sqrt();
    let lo = ((big_n - c) / 2.0).floor();
    let hi = ((big_n + c) / 2.0).ceil();
    let ci = (lo >= 1.0 && hi < big_n).then(|| (slopes[lo as usize - 1], slopes[hi as usize]));
    Some((m, ci))
}

/// Size of a position (telemetry) packet.
pub const POSITION_PACKET_LEN: usize = 512;

/// PPS status byte of a position packet (byte 202).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PpsStatus {
    /// 0: no PPS signal.
    Absent,
    /// 1: synchronizing to PPS.
    Synchronizing,
    /// 2: PPS locked.
    Locked,
    /// 3: error.
    Error,
    /// Anything else.
    Unknown(u8),
}

/// A decoded `$GPRMC` sentence.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Gprmc {
    /// UTC time of day, s (with fraction).
    pub utc_time_s: f64,
    /// `A` = valid fix, `V` = warning.
    pub valid: bool,
    /// Latitude, degrees north.
    pub latitude_deg: Option<f64>,
    /// Longitude, degrees east.
    pub longitude_deg: Option<f64>,
    /// Speed over ground, knots.
    pub speed_knots: Option<f64>,
    /// Course over ground, degrees true.
    pub course_deg: Option<f64>,
    /// Date as (year, month, day).
    pub date: Option<(i32, u32, u32)>,
    /// Date and time as ns since the Unix epoch, when both are present.
    pub unix_ns: Option<i64>,
    /// True when the `*hh` checksum was present and matched.
    pub checksum_ok: bool,
}

/// A decoded position packet.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PositionPacket {
    /// µs past the hour, device clock (bytes 198..202).
    pub device_time_us: u32,
    /// PPS status (byte 202).
    pub pps: PpsStatus,
    /// The NMEA sentence (from byte 206 up to the first NUL or line end), if any.
    pub nmea: Option<String>,
    /// The sentence decoded, when it is a `$GPRMC`/`$GNRMC`.
    pub gprmc: Option<Gprmc>,
}

/// Decodes a 512-byte position packet (VLP-16/HDL-32E/VLP-32C layout).
pub fn parse_position_packet(bytes: &[u8]) -> Result<PositionPacket> {
    if bytes.len() != POSITION_PACKET_LEN {
        return Err(LidarError::PositionPacket {
            what: format!("{} bytes, expected {POSITION_PACKET_LEN}", bytes.len()),
        });
    }
    let device_time_us = u32::from_le_bytes([bytes[198], bytes[199], bytes[200], bytes[201]]);
    if device_time_us >= 3_600_000_000 {
        return Err(LidarError::PositionPacket {
            what: format!(
                "device time {device_time_us} µs at byte 198 is not within an hour, expected < 3600000000"
            ),
        });
    }
    let pps = match bytes[202] {
        0 => PpsStatus::Absent,
        1 => PpsStatus::Synchronizing,
        2 => PpsStatus::Locked,
        3 => PpsStatus::Error,
        b => PpsStatus::Unknown(b),
    };
    let tail = &bytes[206..];
    let end = tail
        .iter()
        .position(|&b| b == 0 || b == b'\r' || b == b'\n')
        .unwrap_or(tail.len());
    let text = &tail[..end];
    let nmea = if text.first() == Some(&b'$') {
        Some(String::from_utf8_lossy(text).into_owned())
    } else {
        None
    };
    let gprmc = match &nmea {
        // `get`: lossy text may hold multi-byte replacement characters anywhere.
        Some(s) if s.get(3..6) == Some("RMC") => Some(parse_gprmc(s)?),
        _ => None,
    };
    Ok(PositionPacket {
        device_time_us,
        pps,
        nmea,
        gprmc,
    })
}

#[cfg(test)]
mod nmea_regressions {
    use super::*;

    /// Found by the velodyne_packet fuzz target: lossy NMEA text with a multi-byte
    /// replacement character inside the sentence name panicked on a byte-index slice.
    #[test]
    fn multibyte_text_in_position_packets_is_not_a_panic() {
        let mut p = vec![0u8; POSITION_PACKET_LEN];
        p[206..212].copy_from_slice(b"$G\xff\xfeMC");
        let _ = parse_position_packet(&p);
        let _ = parse_gprmc("\u{fffd}GPRMC,1*00");
        let _ = parse_gprmc("$\u{fffd}*");
    }
}

fn days_from_civil(y: i32, m: u32, d: u32) -> i64 {
    // Howard Hinnant's algorithm: exact for the proleptic Gregorian calendar.
    let y = if m <= 2 { y - 1 } else { y } as i64;
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Decodes `$GPRMC,hhmmss.ss,A,llll.ll,a,yyyyy.yy,a,x.x,x.x,ddmmyy,x.x,a[,m]*hh`.
pub fn parse_gprmc(sentence: &str) -> Result<Gprmc> {
    let err = |what: String| LidarError::Nmea { what };
    let s = sentence.trim_end();
    let (body, checksum_ok) = match s.rfind('*') {
        Some(star) => {
            let want =
                u8::from_str_radix(s.get(star + 1..).unwrap_or("").trim(), 16).map_err(|_| {
                    err(format!(
                        "checksum {:?} is not two hex digits",
                        &s[star + 1..]
                    ))
                })?;
            let body = s.get(1..star).unwrap_or("");
            let got = body.bytes().fold(0u8, |a, b| a ^ b);
            (body, got == want)
        }
        None => (s.get(1..).unwrap_or(""), false),
    };
    let f: Vec<&str> = body.split(',').collect();
    if f.len() < 10 || !f[0].ends_with("RMC") {
        return Err(err(format!(
            "{s:?} is not an RMC sentence with at least 10 fields"
        )));
    }
    let num = |i: usize, what: &str| -> Result<Option<f64>> {
        if f[i].is_empty() {
            return Ok(None);
        }
        f[i].parse::<f64>().map(Some).map_err(|_| {
            err(format!(
                "field {i} ({what}) is {:?}, expected a number",
                f[i]
            ))
        })
    };
    let hms = num(1, "time hhmmss")?.ok_or_else(|| err("field 1 (time) is empty".into()))?;
    let (hh, mm) = ((hms / 10000.0).floor(), ((hms / 100.0) % 100.0).floor());
    let ss = hms - hh * 10000.0 - mm * 100.0;
    if hh >= 24.0 || mm >= 60.0 || ss >= 61.0 {
        return Err(err(format!("field 1 (time) {:?} is not hhmmss", f[1])));
    }
    let utc_time_s = hh * 3600.0 + mm * 60.0 + ss;
    let coord = |i: usize, hemi: usize| -> Result<Option<f64>> {
        let Some(v) = num(i, "coordinate")? else {
            return Ok(None);
        };
        // ddmm.mmmm / dddmm.mmmm: the last two integer digits and the fraction are minutes.
        let deg = (v / 100.0).floor();
        let minutes = v - deg * 100.0;
        let mut out = deg + minutes / 60.0;
        match f[hemi] {
            "N" | "E" => {}
            "S" | "W" => out = -out,
            h => {
                return Err(err(format!(
                    "field {hemi} (hemisphere) is {h:?}, expected N/S/E/W"
                )))
            }
        }
        Ok(Some(out))
    };
    let date = if f[9].len() == 6 && f[9].bytes().all(|b| b.is_ascii_digit()) {
        let d: u32 = f[9][0..2].parse().unwrap_or(0);
        let m: u32 = f[9][2..4].parse().unwrap_or(0);
        let y: i32 = f[9][4..6].parse().unwrap_or(0);
        // Two-digit years: 80..99 → 19xx (GPS started in 1980), else 20xx.
        let y = if y >= 80 { 1900 + y } else { 2000 + y };
        if !(1..=12).contains(&m) || !(1..=31).contains(&d) {
            return Err(err(format!(
                "field 9 (date ddmmyy) {:?} is not a date",
                f[9]
            )));
        }
        Some((y, m, d))
    } else if f[9].is_empty() {
        None
    } else {
        return Err(err(format!(
            "field 9 (date ddmmyy) {:?} is not ddmmyy",
            f[9]
        )));
    };
    let unix_ns = date.map(|(y, m, d)| {
        days_from_civil(y, m, d) * 86_400_000_000_000 + (utc_time_s * 1e9).round() as i64
    });
    Ok(Gprmc {
        utc_time_s,
        valid: f[2] == "A",
        latitude_deg: coord(3, 4)?,
        longitude_deg: coord(5, 6)?,
        speed_knots: num(7, "speed")?,
        course_deg: num(8, "course")?,
        date,
        unix_ns,
        checksum_ok,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_hour_and_rollover() {
        let h = 1_714_564_800_000_000_000i64; // 2024-05-01T12:00:00Z, a top of the hour
                                              // Host just after the hour, device just before it (device 50 ms behind).
        let t = resolve_nearest_hour(3_599_990_000, h + 40_000_000);
        assert_eq!(t, h - 10_000_000);
        // Host just before, device just after (device ahead).
        let t = resolve_nearest_hour(5_000, h - 1_000_000);
        assert_eq!(t, h + 5_000_000);
        let mut r = ClockResolver::new();
        assert_eq!(r.resolve(3_599_999_000, None), 3_599_999_000_000);
        assert_eq!(r.resolve(1_000, None), HOUR_NS + 1_000_000);
    }

    #[test]
    fn drift() {
        let mut s = ClockStats::new();
        // Host runs 10 ppm fast: offset grows 10 µs per s.
        for i in 0..100i64 {
            let dev = 1_000_000_000_000 + i * 100_000_000;
            s.push(dev + 5_000_000 + i * 1_000, dev);
        }
        let sum = s.summary().unwrap();
        assert!((sum.drift_ppm - 10.0).abs() < 1e-6, "{sum:?}");
        assert!((sum.offset_ns - 5_000_000.0).abs() < 1e-3, "{sum:?}");
        assert!(sum.jitter_p99_ns.abs() < 1e-3, "{sum:?}");
        assert_eq!(sum.first_offset_ns, 5_000_000);
        assert_eq!(sum.max_offset_ns, 5_099_000);
        assert_eq!(sum.envelope_bins, 100);
        assert_eq!(sum.host_repeats, 0);
        let one = {
            let mut s = ClockStats::new();
            s.push(7, 3);
            s.summary().unwrap()
        };
        assert_eq!(
            (one.drift_ppm, one.offset_ns, one.envelope_bins),
            (0.0, 4.0, 1)
        );
        assert!(ClockStats::new().summary().is_none());
    }

    /// Deterministic uniform (0, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        /// Exponential with mean `m`.
        fn exp(&mut self, m: f64) -> f64 {
            -m * self.next().ln()
        }
    }

    const T0: i64 = 1_714_564_800_000_000_000;
    const SPACING: i64 = 1_327_104;

    /// A VLP-16 capture: (host, device) per packet in arrival order (as a pcap holds them)
    /// over `seconds`, host clock `ppm` fast and `offset` ns ahead, 30 µs + Exp(150 µs)
    /// latency, and every kind of outlier: 0.3 % of packets delayed 5–50 ms, ten
    /// my.pcap-style holes (a packet 156 ms late, then 156 ms of device time missing), a 3 s
    /// capture stall (packets held back, then delivered in a burst), 10 s of nothing. Host
    /// stamps are floored to `tick` ns.
    fn drive(seconds: i64, ppm: f64, offset: i64, tick: i64, seed: u64) -> Vec<(i64, i64)> {
        let mut r = Rng(seed);
        let n = seconds * 1_000_000_000 / SPACING;
        let hole_every = n / 11;
        let stall = (n / 3, n / 3 + 3_000_000_000 / SPACING);
        let silence = (n / 2, n / 2 + 10_000_000_000 / SPACING);
        let true_host = |dev: i64| dev + offset + ((dev - T0) as f64 * ppm * 1e-6).round() as i64;
        let mut out = Vec::with_capacity(n as usize);
        let mut skip_until = 0;
        for i in 0..n {
            if i < skip_until || (silence.0..silence.1).contains(&i) {
                continue;
            }
            let dev = T0 + i * SPACING;
            let mut lat = 30_000.0 + r.exp(150_000.0);
            if r.next() < 0.003 {
                lat += 5e6 + 45e6 * r.next();
            }
            if i > 0 && i % hole_every == 0 {
                lat += 156e6;
                skip_until = i + 1 + 156_000_000 / SPACING;
            }
            let mut host = true_host(dev) + lat as i64;
            if (stall.0..stall.1).contains(&i) {
                // Held until the stall ends, then released 2 µs apart.
                host = host.max(true_host(T0 + stall.1 * SPACING) + (i - stall.0) * 2_000);
            }
            out.push((host, dev));
        }
        out.sort_by_key(|&(h, _)| h);
        for (h, _) in &mut out {
            *h = h.div_euclid(tick) * tick;
        }
        out
    }

    fn summarize(samples: &[(i64, i64)]) -> ClockSummary {
        let mut s = ClockStats::new();
        for &(h, d) in samples {
            s.push(h, d);
        }
        s.summary().unwrap()
    }

    /// Plain least-squares slope, ppm, for comparison.
    fn lsq_ppm(samples: &[(i64, i64)]) -> f64 {
        let n = samples.len() as f64;
        let (t0, o0) = (samples[0].1, samples[0].0 - samples[0].1);
        let (mut st, mut so, mut stt, mut sto) = (0.0, 0.0, 0.0, 0.0);
        for &(h, d) in samples {
            let (t, o) = ((d - t0) as f64, (h - d - o0) as f64);
            st += t;
            so += o;
            stt += t * t;
            sto += t * o;
        }
        (n * sto - st * so) / (n * stt - st * st) * 1e6
    }

    #[test]
    fn device_times_map_to_the_host_clock_with_drift() {
        // 20 minutes, host 37.5 ppm fast, 5 ms ahead (plus the 30 µs latency floor).
        let d = drive(1200, 37.5, 5_000_000, 1, 1);
        let sum = summarize(&d);
        let t = sum.first_device_ns + 600_000_000_000; // ten minutes in
        let want = t + 5_030_000 + (37.5e-6 * 600e9) as i64;
        assert!(
            (sum.device_to_host_ns(t) - want).abs() < 20_000,
            "{} vs {want}",
            sum.device_to_host_ns(t)
        );
        assert_eq!(
            sum.device_to_host_ns(sum.first_device_ns),
            sum.first_device_ns + sum.offset_ns.round() as i64
        );
    }

    #[test]
    fn robust_drift_with_latency_and_outliers() {
        // 20 minutes, host 37.5 ppm fast, 5 ms ahead.
        let d = drive(1200, 37.5, 5_000_000, 1, 1);
        let sum = summarize(&d);
        eprintln!("{sum:?}; least squares {:.3} ppm", lsq_ppm(&d));
        assert!((sum.drift_ppm - 37.5).abs() < 0.05, "{sum:?}");
        // Envelope = offset + the 30 µs latency floor.
        assert!((sum.offset_ns - 5_030_000.0).abs() < 2_000.0, "{sum:?}");
        // Median latency above the floor: 150 µs · ln 2 = 104 µs.
        assert!((sum.jitter_p50_ns - 103_972.0).abs() < 10_000.0, "{sum:?}");
        assert!(sum.jitter_p90_ns > sum.jitter_p50_ns && sum.jitter_p99_ns > sum.jitter_p90_ns);
        assert!(sum.envelope_bins <= CLOCK_MAX_BINS && sum.envelope_bins > CLOCK_MAX_BINS / 4);
        assert_eq!(sum.host_repeats, 0);
        // The outliers would have thrown a least-squares fit off.
        assert!((lsq_ppm(&d) - 37.5).abs() > 1.0);

        // Slow host, other seed, a short drive.
        let d = drive(90, -80.0, -2_000_000_000, 1, 7);
        let sum = summarize(&d);
        assert!((sum.drift_ppm + 80.0).abs() < 0.5, "{sum:?}");
        assert!((sum.offset_ns + 1_999_970_000.0).abs() < 3_000.0, "{sum:?}");
    }

    #[test]
    fn coarse_host_clock() {
        // Windows-style 15.625 ms capture clock and a 1 ms one: repeated stamps are dropped,
        // the first packet after each tick is at most one spacing stale.
        for tick in [15_625_000, 1_000_000] {
            let d = drive(600, -12.0, 40_000_000, tick, 3);
            let sum = summarize(&d);
            eprintln!("tick {tick}: {sum:?}");
            assert!((sum.drift_ppm + 12.0).abs() < 0.2, "tick {tick}: {sum:?}");
            assert!(sum.host_repeats > 0);
            // Somewhere between offset + floor − one tick and offset + floor.
            assert!(
                sum.offset_ns > 40_030_000.0 - tick as f64 - 2_000.0
                    && sum.offset_ns < 40_032_000.0,
                "tick {tick}: {sum:?}"
            );
        }
    }

    #[test]
    fn out_of_order_and_bounded() {
        // Samples arriving out of device-time order (several interfaces, reordering) land in
        // their bins all the same.
        let mut d = drive(300, 5.0, 0, 1, 11);
        let mut r = Rng(5);
        for w in d.chunks_mut(997) {
            for i in (1..w.len()).rev() {
                w.swap(i, (r.next() * (i + 1) as f64) as usize);
            }
        }
        let sum = summarize(&d);
        assert!((sum.drift_ppm - 5.0).abs() < 0.1, "{sum:?}");
        assert!(sum.envelope_bins <= CLOCK_MAX_BINS);
        // One wild device time (a bad hour resolution) adds a bin, not a bias.
        d.insert(
            1000,
            (d[1000].0 + 3_600_000_000_000, d[1000].1 - 3_600_000_000_000),
        );
        let wild = summarize(&d);
        assert!((wild.drift_ppm - 5.0).abs() < 0.1, "{wild:?}");
    }

    #[test]
    fn coarsen_merges_minima() {
        let b = |key, t, off| Bin { key, t, off };
        let mut v = vec![
            b(-3, -25, 9),
            b(-2, -15, 4),
            b(2, 21, 7),
            b(3, 31, 5),
            b(8, 80, 1),
        ];
        coarsen(&mut v);
        assert_eq!(
            v,
            vec![b(-2, -25, 9), b(-1, -15, 4), b(1, 31, 5), b(4, 80, 1)]
        );
        assert_eq!(median(&mut [3.0, 1.0, 2.0, 10.0]), Some(2.5));
        assert_eq!(quantile_sorted(&[0.0, 10.0], 0.25), Some(2.5));
        let line = [(0.0, 0.0), (1.0, 2.0), (2.0, 4.0), (3.0, 6.0), (4.0, 100.0)];
        assert_eq!(theil_sen(&line), Some((2.0, None)));
        assert_eq!(theil_sen(&[(1.0, 0.0), (1.0, 5.0)]), None);
        let (m, ci) = theil_sen(
            &(0..20)
                .map(|i| (i as f64, 3.0 * i as f64))
                .collect::<Vec<_>>(),
        )
        .unwrap();
        assert_eq!((m, ci), (3.0, Some((3.0, 3.0))));
    }

    #[test]
    fn gprmc() {
        let g = parse_gprmc(
            "$GPRMC,081721.00,A,4950.1438294,N,02400.7076132,E,0.226,281.5,200521,0.0,E,A*3D",
        )
        .unwrap();
        assert!(g.valid && g.checksum_ok);
        assert!((g.latitude_deg.unwrap() - (49.0 + 50.1438294 / 60.0)).abs() < 1e-12);
        assert!((g.longitude_deg.unwrap() - (24.0 + 0.7076132 / 60.0)).abs() < 1e-12);
        assert_eq!(g.date, Some((2021, 5, 20)));
        // 2021-05-20T08:17:21Z
        assert_eq!(g.unix_ns, Some(1_621_498_641_000_000_000));
        let g =
            parse_gprmc("$GPRMC,214616,A,3708.3443,N,12139.4299,W,009.7,040.6,111212,013.8,E,D*0E")
                .unwrap();
        assert!(g.checksum_ok);
        assert!(g.longitude_deg.unwrap() < -121.0);
        assert!(parse_gprmc("$GPGGA,1,2").is_err());
        assert!(parse_gprmc("$GPRMC,99x,A,,,,,,,,,").is_err());
    }

    #[test]
    fn position_packet() {
        let mut p = vec![0u8; 512];
        p[198..202].copy_from_slice(&1_041_277_229u32.to_le_bytes());
        p[202] = 2;
        let s =
            b"$GPRMC,081721.00,A,4950.1438294,N,02400.7076132,E,0.226,281.5,200521,0.0,E,A*3D\r\n";
        p[206..206 + s.len()].copy_from_slice(s);
        let pp = parse_position_packet(&p).unwrap();
        assert_eq!(pp.pps, PpsStatus::Locked);
        assert!(pp.gprmc.unwrap().valid);
        let empty = parse_position_packet(&[0u8; 512]).unwrap();
        assert_eq!(empty.nmea, None);
        assert!(parse_position_packet(&[0u8; 511]).is_err());
    }
}
