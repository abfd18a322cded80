//! Streaming scan assembly: packets in, one [`Scan`] per revolution out.
//!
//! A scan ends where the firing azimuth crosses the cut azimuth (default 180°, behind the
//! vehicle, so the front half is never split; 0° reproduces the usual split at the azimuth
//! wrap, VeloView's frames). With [`CutGranularity::Block`] the cut falls between firing
//! blocks (a packet may feed two scans); with [`CutGranularity::Packet`] the packet whose last
//! block crosses the cut is the last of its scan (ROS `velodyne_driver`, velodyne_decoder).
//! A crossing is a drop of the coverage `(azimuth − cut) mod 360°` after it passed 180°, so
//! jitter near the cut never cuts twice.
//!
//! Device-time gaps longer than `gap_tolerance` nominal packet spacings count missing
//! packets; a gap of `split_gap_ms` or more, or time running backwards, ends the scan there.
//! Every scan says whether it is complete: begun and ended at a cut, nothing missing. The
//! first scan of a stream (and any after a split gap) is `partial_start`; the one
//! [`ScanAssembler::finish`] flushes (and any before a split gap) is `partial_end`.
//! Output depends only on the packets and their host times: deterministic.

use std::collections::VecDeque;

use crate::lidar::error::{LidarError, Result};
use crate::lidar::geometry::PointBuffer;
use crate::lidar::packet::{
    azimuth_step, parse_header, Model, PacketDecoder, PacketInfo, ReturnMode,
};
use crate::lidar::time::{ClockResolver, ClockStats, ClockSummary};

/// Where in the sweep a scan's timestamp is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StampAt {
    /// First point's firing time.
    Start,
    /// Midpoint of first and last point times.
    Middle,
    /// Last point's firing time.
    #[default]
    End,
}

/// Where a scan may end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CutGranularity {
    /// Between firing blocks: a packet may feed two scans.
    #[default]
    Block,
    /// Whole packets: the packet whose last block crosses the cut ends the scan.
    Packet,
    /// Whole packets as the ROS `velodyne_driver` cuts them into VelodyneScan messages: the
    /// packet whose *first* block's azimuth passes the cut (from the previous packet's first
    /// block) is the last of its scan.
    Driver,
}

/// The clock point times are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimeBase {
    /// The device clock, hour resolved against host time ([`crate::lidar::time`]).
    #[default]
    Device,
    /// The packet's host time plus the firing offsets (device time when no host time).
    Host,
}

/// The default scan cut: 180° is behind the vehicle, so the front is never split.
pub const DEFAULT_CUT_ANGLE_DEG: f64 = 180.0;

/// The values a cut angle may take, as error messages state them.
pub const CUT_ANGLE_RANGE: &str = "0 to 360 (exclusive)";

/// The one check of a cut angle (degrees clockwise from forward), wherever it is configured.
pub fn valid_cut_angle(deg: f64) -> bool {
    (0.0..360.0).contains(&deg)
}

/// Scan assembly settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScanConfig {
    /// Cut angle, degrees clockwise from forward (Velodyne convention), [0, 360).
    pub cut_angle_deg: f64,
    /// Block- or packet-level cuts.
    pub granularity: CutGranularity,
    /// Which point time stamps the scan.
    pub stamp_at: StampAt,
    /// Clock of point times.
    pub time_base: TimeBase,
    /// A device-time step above this many nominal packet spacings means missing packets.
    pub gap_tolerance: f64,
    /// A device-time gap at least this long (ms) ends the scan.
    pub split_gap_ms: f64,
}

impl Default for ScanConfig {
    fn default() -> Self {
        ScanConfig {
            cut_angle_deg: DEFAULT_CUT_ANGLE_DEG,
            granularity: CutGranularity::Block,
            stamp_at: StampAt::End,
            time_base: TimeBase::Device,
            gap_tolerance: 1.5,
            split_gap_ms: 100.0,
        }
    }
}

/// What a scan holds besides its points.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ScanMeta {
    /// 0-based, in stream order.
    pub index: u64,
    /// Packets that contributed firings.
    pub packets: u32,
    /// Points after the range filter (all of them, also when the decoder was restricted to
    /// an azimuth window and `Scan::points` holds fewer).
    pub points: usize,
    /// Timestamp per [`ScanConfig::stamp_at`], ns on the time base.
    pub stamp_ns: i64,
    /// First firing time, ns.
    pub first_point_ns: i64,
    /// Last firing time, ns.
    pub last_point_ns: i64,
    /// Block azimuth of the first firing group, degrees.
    pub start_azimuth_deg: f64,
    /// Block azimuth of the last firing group plus its extent, degrees (may exceed 360).
    pub end_azimuth_deg: f64,
    /// Azimuth covered by firings present, degrees (missing packets excluded).
    pub coverage_deg: f64,
    /// Packets estimated missing from device-time gaps inside the scan.
    pub missing_packets: u32,
    /// The scan did not begin at a cut (stream start or after a split gap).
    pub partial_start: bool,
    /// The scan did not end at a cut (stream end or a split gap).
    pub partial_end: bool,
    /// Begun and ended at a cut and nothing missing.
    pub complete: bool,
    /// Host time of the first packet, ns (None for raw payloads).
    pub first_packet_host_ns: Option<i64>,
    /// Host time of the last packet, ns.
    pub last_packet_host_ns: Option<i64>,
    /// Resolved device time of the first packet, ns.
    pub first_packet_device_ns: i64,
    /// Resolved device time of the last packet, ns.
    pub last_packet_device_ns: i64,
    /// Return mode of the packets.
    pub return_mode: ReturnMode,
    /// Sensor model.
    pub model: Model,
}

/// One revolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Counts, times, coverage and flags.
    pub meta: ScanMeta,
    /// The points, in firing order.
    pub points: PointBuffer,
}

/// Counters over the whole stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct AssemblerStats {
    /// Packets handed to [`ScanAssembler::push`].
    pub packets: u64,
    /// Packets rejected (the error was returned).
    pub bad_packets: u64,
    /// Scans emitted.
    pub scans: u64,
    /// Gaps that ended a scan.
    pub split_gaps: u64,
    /// Packets estimated missing.
    pub missing_packets: u64,
}

struct Building {
    points: PointBuffer,
    counted: usize,
    packets: u32,
    first_point_ns: Option<i64>,
    last_point_ns: i64,
    first_group_ns: i64,
    last_group_ns: i64,
    start_az: Option<u16>,
    last_az: u16,
    unwrapped: f64,
    covered: f64,
    last_step: f64,
    missing: u32,
    partial_start: bool,
    first_host: Option<i64>,
    last_host: Option<i64>,
    first_dev: i64,
    last_dev: i64,
    return_mode: ReturnMode,
}

/// Largest azimuth step between consecutive firing groups that counts as covered (5°).
const MAX_STEP: u16 = 500;

impl Building {
    fn new(capacity: usize, partial_start: bool, mode: ReturnMode) -> Self {
        Building {
            points: PointBuffer::with_capacity(capacity),
            counted: 0,
            packets: 0,
            first_point_ns: None,
            last_point_ns: 0,
            first_group_ns: 0,
            last_group_ns: 0,
            start_az: None,
            last_az: 0,
            unwrapped: 0.0,
            covered: 0.0,
            last_step: 0.0,
            missing: 0,
            partial_start,
            first_host: None,
            last_host: None,
            first_dev: 0,
            last_dev: 0,
            return_mode: mode,
        }
    }

    fn add_packet(&mut self, host: Option<i64>, dev: i64) {
        if self.packets == 0 {
            self.first_host = host;
            self.first_dev = dev;
        }
        self.packets += 1;
        self.last_host = host;
        self.last_dev = dev;
    }

    fn add_group(&mut self, az: u16, group_ns: i64) {
        match self.start_az {
            None => {
                self.start_az = Some(az);
                self.first_group_ns = group_ns;
            }
            Some(_) => {
                let step = azimuth_step(self.last_az, az);
                self.unwrapped += step as f64 / 100.0;
                if step <= MAX_STEP {
                    self.covered += step as f64 / 100.0;
                    self.last_step = step as f64 / 100.0;
                }
            }
        }
        self.last_az = az;
        self.last_group_ns = group_ns;
    }

    /// Records group `g`'s points (decoded or only counted).
    fn note_points(&mut self, info: &PacketInfo, g: usize) {
        let n = info.group_points[g] as usize;
        if n > 0 {
            if self.first_point_ns.is_none() {
                self.first_point_ns = Some(info.group_first_ns[g]);
            }
            self.last_point_ns = info.group_last_ns[g];
            self.counted += n;
        }
    }
}

/// Turns a packet stream into scans; see the module docs for the rules.
pub struct ScanAssembler {
    decoder: PacketDecoder,
    cfg: ScanConfig,
    cut: u16,
    resolver: ClockResolver,
    clock: ClockStats,
    current: Option<Building>,
    ready: VecDeque<Scan>,
    prev_cov: Option<u16>,
    prev_last_az: Option<u16>,
    last_dev: Option<i64>,
    next_index: u64,
    last_len: usize,
    scratch: PointBuffer,
    stats: AssemblerStats,
}

impl ScanAssembler {
    /// An assembler decoding with `decoder`.
    pub fn new(decoder: PacketDecoder, cfg: ScanConfig) -> Result<Self> {
        if !valid_cut_angle(cfg.cut_angle_deg) {
            return Err(LidarError::Config {
                key: "cut_angle_deg",
                value: cfg.cut_angle_deg.to_string(),
                what: CUT_ANGLE_RANGE,
            });
        }
        let bad = |v: f64, min: f64| v.is_nan() || v < min;
        if bad(cfg.gap_tolerance, 1.0) || bad(cfg.split_gap_ms, f64::MIN_POSITIVE) {
            return Err(LidarError::Config {
                key: "gap_tolerance/split_gap_ms",
                value: format!("{}/{}", cfg.gap_tolerance, cfg.split_gap_ms),
                what: "gap_tolerance >= 1 and split_gap_ms > 0",
            });
        }
        // Hundredths of a degree, as packets carry azimuths; 359.996 rounds to 0.
        let cut = ((cfg.cut_angle_deg * 100.0).round() as i64 % 36000) as u16;
        Ok(ScanAssembler {
            decoder,
            cfg,
            cut,
            resolver: ClockResolver::new(),
            clock: ClockStats::new(),
            current: None,
            ready: VecDeque::new(),
            prev_cov: None,
            prev_last_az: None,
            last_dev: None,
            next_index: 0,
            last_len: 0,
            scratch: PointBuffer::with_capacity(384),
            stats: AssemblerStats::default(),
        })
    }

    /// The decoder in use.
    pub fn decoder(&self) -> &PacketDecoder {
        &self.decoder
    }

    /// Stream counters so far.
    pub fn stats(&self) -> AssemblerStats {
        self.stats
    }

    /// Host − device clock statistics so far (None without host times).
    pub fn clock_summary(&self) -> Option<ClockSummary> {
        self.clock.summary()
    }

    /// Adds one data packet received at `host_ns` (None for raw payloads). A bad packet is
    /// returned as an error and skipped; the stream goes on with the next one.
    pub fn push(&mut self, packet: &[u8], host_ns: Option<i64>) -> Result<()> {
        let index = self.stats.packets;
        self.stats.packets += 1;
        let r = self.push_inner(index, packet, host_ns);
        if r.is_err() {
            self.stats.bad_packets += 1;
        }
        r
    }

    /// The next finished scan, oldest first.
    pub fn pop(&mut self) -> Option<Scan> {
        self.ready.pop_front()
    }

    /// Ends the stream: the scan being built is flushed as `partial_end`; returns the next
    /// finished scan (call [`Self::pop`] for any others).
    pub fn finish(&mut self) -> Option<Scan> {
        self.close(true);
        self.prev_cov = None;
        self.prev_last_az = None;
        self.last_dev = None;
        self.pop()
    }

    fn cov(&self, az: u16) -> u16 {
        azimuth_step(self.cut, az)
    }

    fn close(&mut self, partial_end: bool) {
        let Some(b) = self.current.take() else {
            return;
        };
        if b.packets == 0 {
            return;
        }
        let first = b.first_point_ns.unwrap_or(b.first_group_ns);
        let last = if b.first_point_ns.is_some() {
            b.last_point_ns
        } else {
            b.last_group_ns
        };
        let stamp_ns = match self.cfg.stamp_at {
            StampAt::Start => first,
            StampAt::End => last,
            StampAt::Middle => first + (last - first) / 2,
        };
        let start = b.start_az.unwrap_or(0) as f64 / 100.0;
        let meta = ScanMeta {
            index: self.next_index,
            packets: b.packets,
            points: b.counted,
            stamp_ns,
            first_point_ns: first,
            last_point_ns: last,
            start_azimuth_deg: start,
            end_azimuth_deg: start + b.unwrapped + b.last_step,
            coverage_deg: b.covered + b.last_step,
            missing_packets: b.missing,
            partial_start: b.partial_start,
            partial_end,
            complete: !b.partial_start && !partial_end && b.missing == 0,
            first_packet_host_ns: b.first_host,
            last_packet_host_ns: b.last_host,
            first_packet_device_ns: b.first_dev,
            last_packet_device_ns: b.last_dev,
            return_mode: b.return_mode,
            model: self.decoder.model(),
        };
        self.next_index += 1;
        self.stats.scans += 1;
        self.last_len = b.points.len();
        self.ready.push_back(Scan {
            meta,
            points: b.points,
        });
    }

    fn open(&mut self, partial_start: bool, mode: ReturnMode) -> &mut Building {
        let cap = self.last_len + self.last_len / 8 + 384;
        self.current.insert(Building::new(cap, partial_start, mode))
    }

    fn push_inner(&mut self, index: u64, packet: &[u8], host_ns: Option<i64>) -> Result<()> {
        // Decode before touching any state: a bad packet leaves the stream as it was.
        let device_us = parse_header(index, packet)
            .map(|h| h.device_time_us)
            .or_else(|e| match e {
                // HDL-32E firmware may leave the return-mode byte unset; the decoder copes.
                LidarError::ReturnMode { .. } if self.decoder.model() == Model::Hdl32e => {
                    Ok(u32::from_le_bytes([
                        packet[1200],
                        packet[1201],
                        packet[1202],
                        packet[1203],
                    ]))
                }
                e => Err(e),
            })?;
        let mut resolver = self.resolver.clone();
        let dev = resolver.resolve(device_us, host_ns);
        let packet_time = match self.cfg.time_base {
            TimeBase::Device => dev,
            TimeBase::Host => host_ns.unwrap_or(dev),
        };
        self.scratch.clear();
        let info = self
            .decoder
            .decode(index, packet, packet_time, &mut self.scratch)?;
        self.resolver = resolver;
        if let Some(h) = host_ns {
            self.clock.push(h, dev);
        }
        let mode = info.header.return_mode;

        let nominal = self.decoder.model().packet_spacing_ns(mode);
        let mut missing = 0u32;
        let mut split = self.current.as_ref().is_some_and(|b| b.return_mode != mode);
        if let Some(last) = self.last_dev {
            let dt = dev - last;
            if dt < 0 || dt as f64 >= self.cfg.split_gap_ms * 1e6 {
                split = true;
                self.stats.split_gaps += 1;
            } else if dt as f64 > self.cfg.gap_tolerance * nominal as f64 {
                missing = ((dt as f64 / nominal as f64).round() as u32).saturating_sub(1);
            }
        }
        self.last_dev = Some(dev);
        if split {
            self.close(true);
            self.prev_cov = None;
            self.prev_last_az = None;
            missing = 0;
        }
        self.stats.missing_packets += missing as u64;

        // Firing groups where a new scan begins (block cuts), or whether this packet is the
        // last of its scan (packet cuts).
        let mut cuts = [false; 12];
        let mut ends_scan = false;
        match self.cfg.granularity {
            CutGranularity::Block => {
                for (g, cut) in cuts.iter_mut().enumerate().take(info.groups) {
                    let c = self.cov(info.group_azimuth[g]);
                    if let Some(p) = self.prev_cov {
                        *cut = p > 18000 && c < p;
                    }
                    self.prev_cov = Some(c);
                }
            }
            CutGranularity::Packet | CutGranularity::Driver => {
                let g = if self.cfg.granularity == CutGranularity::Driver {
                    0
                } else {
                    info.groups - 1
                };
                let c = self.cov(info.group_azimuth[g]);
                ends_scan = self.prev_cov.is_some_and(|p| p > 18000 && c < p);
                self.prev_cov = Some(c);
            }
        }

        // Missing packets before this one: split between the scans on each side of a cut
        // in proportion to the azimuth arc the gap spans on each side.
        let mut missing_before = missing;
        if missing > 0 && cuts[0] {
            if let Some(prev) = self.prev_last_az {
                let arc = azimuth_step(prev, info.group_azimuth[0]);
                let to_cut = azimuth_step(prev, self.cut);
                if arc > 0 {
                    missing_before =
                        ((missing as f64 * to_cut as f64 / arc as f64).round() as u32).min(missing);
                }
            }
        }
        let period = self.decoder.model().group_period_ns();
        let base = info.group_start[0];
        let mut g = 0;
        while g < info.groups {
            let mut end = g + 1;
            while end < info.groups && !cuts[end] {
                end += 1;
            }
            if cuts[g] {
                if let Some(b) = self.current.as_mut() {
                    b.missing += missing_before;
                }
                self.close(false);
                self.open(false, mode).missing += missing - missing_before;
            } else if g == 0 {
                match self.current.as_mut() {
                    Some(b) => b.missing += missing,
                    None => self.open(true, mode).missing += missing,
                }
            }
            let b = self.current.as_mut().expect("a scan is open");
            b.add_packet(host_ns, dev);
            let (s, e) = (info.group_start[g] - base, info.group_start[end] - base);
            b.points.extend_range(&self.scratch, s, e);
            for gg in g..end {
                b.note_points(&info, gg);
                b.add_group(info.group_azimuth[gg], packet_time + gg as i64 * period);
            }
            g = end;
        }
        if ends_scan {
            self.close(false);
            // The next packet begins a scan at the cut, not a partial one.
            self.open(false, mode);
        }
        self.prev_last_az = Some(info.group_azimuth[info.groups - 1]);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::packet::tests::synth;

    /// Packets of a 10 Hz VLP-16: 0.4° per block, 1327 µs apart, starting at `az0`.
    fn stream(n: usize, az0: u32) -> Vec<(Vec<u8>, i64)> {
        (0..n)
            .map(|i| {
                let az = ((az0 + i as u32 * 480) % 36000) as u16;
                let t_us = 1_000_000 + (i as u64 * 1_327_104 / 1000) as u32;
                let host = 1_700_000_000_000_000_000i64 + t_us as i64 * 1000 + 500_000;
                (synth(az, 40, 5000, t_us, 0x37), host)
            })
            .collect()
    }

    fn run(cfg: ScanConfig, pk: &[(Vec<u8>, i64)], skip: &[usize]) -> Vec<Scan> {
        let mut a = ScanAssembler::new(PacketDecoder::builtin(Model::Vlp16), cfg).unwrap();
        let mut out = vec![];
        for (i, (p, h)) in pk.iter().enumerate() {
            if skip.contains(&i) {
                continue;
            }
            a.push(p, Some(*h)).unwrap();
            while let Some(s) = a.pop() {
                out.push(s);
            }
        }
        while let Some(s) = a.finish() {
            out.push(s);
        }
        out
    }

    #[test]
    fn cut_angles_outside_0_to_360_are_refused_with_the_range() {
        for bad in [-90.0, 360.0, f64::NAN, f64::INFINITY] {
            let cfg = ScanConfig {
                cut_angle_deg: bad,
                ..ScanConfig::default()
            };
            let e = ScanAssembler::new(PacketDecoder::builtin(Model::Vlp16), cfg)
                .err()
                .expect("refused");
            assert!(e.to_string().contains(CUT_ANGLE_RANGE), "{bad}: {e}");
        }
        for good in [0.0, 180.0, 359.99] {
            assert!(valid_cut_angle(good));
        }
        assert_eq!(ScanConfig::default().cut_angle_deg, DEFAULT_CUT_ANGLE_DEG);
    }

    #[test]
    fn block_cut_at_180() {
        // 75 packets per turn; start at 100°, run 3 turns.
        let scans = run(ScanConfig::default(), &stream(225, 10_000), &[]);
        assert_eq!(scans.len(), 4);
        assert!(scans[0].meta.partial_start && !scans[0].meta.complete);
        assert!(scans[1].meta.complete && scans[2].meta.complete);
        assert!(scans[3].meta.partial_end);
        for s in &scans[1..3] {
            assert_eq!(s.meta.points, 900 * 32);
            assert!(
                (s.meta.coverage_deg - 360.0).abs() < 0.01,
                "{}",
                s.meta.coverage_deg
            );
            assert!((s.meta.start_azimuth_deg - 180.0).abs() < 0.4);
            assert!(s.meta.first_point_ns < s.meta.last_point_ns);
            assert_eq!(s.meta.stamp_ns, s.meta.last_point_ns);
            assert!(s.points.azimuth[0] >= 18_000);
            assert!(*s.points.azimuth.last().unwrap() < 18_000);
        }
        let total: usize = scans.iter().map(|s| s.meta.points).sum();
        assert_eq!(total, 225 * 384);
    }

    #[test]
    fn packet_cut_and_missing() {
        let cfg = ScanConfig {
            granularity: CutGranularity::Packet,
            cut_angle_deg: 0.0,
            ..ScanConfig::default()
        };
        let scans = run(cfg, &stream(225, 10_000), &[100, 101, 102]);
        assert_eq!(scans.len(), 4);
        let s = &scans[1];
        assert_eq!(s.meta.missing_packets, 3);
        assert!(!s.meta.complete && !s.meta.partial_start && !s.meta.partial_end);
        assert!(
            (s.meta.coverage_deg - (360.0 - 3.0 * 4.8)).abs() < 0.5,
            "{}",
            s.meta.coverage_deg
        );
        assert_eq!(s.meta.points % 384, 0);
        assert!(scans[2].meta.complete);
    }

    #[test]
    fn long_gap_splits() {
        let mut pk = stream(150, 0);
        // Shift the second half 0.5 s later.
        for (i, (p, h)) in pk.iter_mut().enumerate().skip(60) {
            let t = u32::from_le_bytes(p[1200..1204].try_into().unwrap()) + 500_000;
            p[1200..1204].copy_from_slice(&t.to_le_bytes());
            *h += 500_000_000;
            let _ = i;
        }
        let scans = run(ScanConfig::default(), &pk, &[]);
        assert!(scans.iter().any(|s| s.meta.partial_end && s.meta.index < 2));
        let total: usize = scans.iter().map(|s| s.meta.points).sum();
        assert_eq!(total, 150 * 384);
    }

    #[test]
    fn deterministic_and_bad_packets_skipped() {
        let pk = stream(100, 5_000);
        let a = run(ScanConfig::default(), &pk, &[]);
        let b = run(ScanConfig::default(), &pk, &[]);
        assert_eq!(a, b);
        let mut asm =
            ScanAssembler::new(PacketDecoder::builtin(Model::Vlp16), ScanConfig::default())
                .unwrap();
        assert!(asm.push(&[1, 2, 3], Some(0)).is_err());
        asm.push(&pk[0].0, Some(pk[0].1)).unwrap();
        assert_eq!(asm.stats().bad_packets, 1);
        assert_eq!(asm.stats().packets, 2);
    }
}
