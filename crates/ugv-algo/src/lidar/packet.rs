//! Velodyne data packets (1206 bytes) → points.
//!
//! Layout: 12 blocks of 100 bytes (flag `FF EE`, read little endian as `0xEEFF`; azimuth u16
//! in 0.01°; 32 × (u16 distance in LSB units, u8 reflectivity)), then the u32 device time in
//! µs past the top of the hour at byte 1200 (time of the first firing of block 0), the
//! return-mode byte at 1204 (0x37 strongest, 0x38 last, 0x39 dual) and the product id at 1205.
//!
//! VLP-16: each block holds two firing sequences of 16 lasers (55.296 µs per sequence,
//! 2.304 µs per laser). In dual mode blocks come in pairs with the same azimuth: the even
//! block carries the last return, the odd one the strongest (or second strongest when the
//! strongest is also the last). HDL-32E: one firing of 32 lasers per block (46.08 µs,
//! 1.152 µs per laser). VLP-32C: one firing per block, lasers fire in pairs (55.296 µs,
//! 2.304 µs per pair).
//!
//! A block azimuth of 36000 (a full turn, written by some firmware) is read as 0.
//! Azimuth interpolation ([`AzimuthInterpolation`]) is per firing and rounded to 0.01°, as
//! every reference decoder does; decoding appends to a caller-provided [`PointBuffer`] and
//! allocates nothing per point.

use crate::lidar::calib::Calibration;
use crate::lidar::error::{LidarError, Result};
use crate::lidar::geometry::{Geometry, PointBuffer, RangeFilter};

/// Size of a data packet.
pub const PACKET_LEN: usize = 1206;
/// Firing blocks per packet.
pub const BLOCKS: usize = 12;
/// Bytes per block.
pub const BLOCK_LEN: usize = 100;
/// Upper-bank block flag, as read little endian.
pub const BLOCK_FLAG: u16 = 0xEEFF;
/// Azimuth units in a turn.
pub const AZIMUTH_UNITS: u16 = 36000;

/// Sensor models this crate decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// VLP-16 (Puck), product id 0x22 (early firmware: 0x21).
    Vlp16,
    /// VLP-32C (Ultra Puck), product id 0x28.
    Vlp32c,
    /// HDL-32E, product id 0x21.
    Hdl32e,
}

impl Model {
    /// Display name, e.g. `VLP-16`.
    pub fn name(self) -> &'static str {
        match self {
            Model::Vlp16 => "VLP-16",
            Model::Vlp32c => "VLP-32C",
            Model::Hdl32e => "HDL-32E",
        }
    }

    /// Number of lasers.
    pub fn lasers(self) -> usize {
        match self {
            Model::Vlp16 => 16,
            Model::Vlp32c | Model::Hdl32e => 32,
        }
    }

    /// Time between consecutive azimuth samples (one block in single-return mode), ns.
    pub fn group_period_ns(self) -> i64 {
        match self {
            Model::Vlp16 => 110_592,
            Model::Vlp32c => 55_296,
            Model::Hdl32e => 46_080,
        }
    }

    /// Nominal spacing of consecutive packets' device times, ns.
    pub fn packet_spacing_ns(self, mode: ReturnMode) -> i64 {
        self.group_period_ns() * groups(mode) as i64
    }

    /// Product-id bytes accepted for this model.
    fn accepts(self, product: u8) -> bool {
        match self {
            // Early VLP-16 firmware writes the HDL-32E's id.
            Model::Vlp16 => product == 0x22 || product == 0x21,
            // HDL-32E firmware before 2.2.20 leaves the byte 0.
            Model::Hdl32e => product == 0x21 || product == 0x00,
            Model::Vlp32c => product == 0x28,
        }
    }

    fn accepted_ids(self) -> &'static str {
        match self {
            Model::Vlp16 => "0x22 (or 0x21, early firmware)",
            Model::Hdl32e => "0x21 (or 0x00, early firmware)",
            Model::Vlp32c => "0x28",
        }
    }

    /// Time of channel `ch` within its firing group, ns.
    fn channel_offset_ns(self, ch: usize) -> i64 {
        let ch = ch as i64;
        match self {
            Model::Vlp16 => (ch / 16) * 55_296 + (ch % 16) * 2_304,
            Model::Vlp32c => (ch / 2) * 2_304,
            Model::Hdl32e => ch * 1_152,
        }
    }

    /// Same as [`Self::channel_offset_ns`] in µs as f32, computed the way ROS/nebula do.
    fn channel_offset_us_f32(self, ch: usize) -> f32 {
        match self {
            Model::Vlp16 => (ch % 16) as f32 * 2.304f32 + (ch / 16) as f32 * 55.296f32,
            Model::Vlp32c => (ch / 2) as f32 * 2.304f32,
            Model::Hdl32e => ch as f32 * 1.152f32,
        }
    }

    /// velodyne_decoder's timing table entry (s, f32) for firing group `g`, channel `ch`.
    fn vd_timing(self, g: usize, ch: usize) -> f32 {
        let (g, ch) = (g as f64, ch as f64);
        match self {
            Model::Vlp16 => {
                let seq = 2.0 * g + (ch / 16.0).floor();
                (55.296e-6 * seq + 2.304e-6 * (ch % 16.0)) as f32
            }
            Model::Vlp32c => (55.296e-6 * g + 2.304e-6 * (ch / 2.0).floor()) as f32,
            Model::Hdl32e => (46.080e-6 * g + 1.152e-6 * ch) as f32,
        }
    }
}

/// What the product-id byte says, for messages.
fn product_name(product: u8) -> String {
    match product {
        0x21 => "HDL-32E (or early VLP-16)".into(),
        0x22 => "VLP-16".into(),
        0x24 => "Puck Hi-Res".into(),
        0x28 => "VLP-32C".into(),
        0x31 => "Velarray".into(),
        0xA1 => "VLS-128".into(),
        p => format!("an unknown product (0x{p:02X})"),
    }
}

/// The return-mode byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReturnMode {
    /// 0x37.
    Strongest,
    /// 0x38.
    Last,
    /// 0x39: blocks in pairs (last, strongest).
    Dual,
}

impl ReturnMode {
    /// From the byte at 1204.
    pub fn from_byte(b: u8) -> Option<Self> {
        match b {
            0x37 => Some(ReturnMode::Strongest),
            0x38 => Some(ReturnMode::Last),
            0x39 => Some(ReturnMode::Dual),
            _ => None,
        }
    }
}

fn groups(mode: ReturnMode) -> usize {
    if mode == ReturnMode::Dual {
        BLOCKS / 2
    } else {
        BLOCKS
    }
}

/// Which return a point is.
///
/// In dual mode the two returns of a firing are compared: *first* is the nearer, *last* the
/// farther; *strongest* has the higher reflectivity (on a tie the nearer one). When both
/// returns coincide (or one is missing) a single point is emitted as [`ReturnType::Identical`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[repr(u8)]
pub enum ReturnType {
    /// Single-return strongest mode.
    Strongest = 1,
    /// Single-return last mode.
    Last = 2,
    /// Dual mode, both returns are the same echo.
    Identical = 3,
    /// Dual mode, nearer and stronger.
    FirstStrongest = 4,
    /// Dual mode, nearer and weaker.
    FirstWeak = 5,
    /// Dual mode, farther and stronger.
    LastStrongest = 6,
    /// Dual mode, farther and weaker.
    LastWeak = 7,
}

impl ReturnType {
    /// The code nebula writes in its `return_type` field for the same point.
    ///
    /// nebula (`drivers::ReturnType`: LAST 1, STRONGEST 3, FIRST_WEAK 4, LAST_WEAK 5,
    /// IDENTICAL 6, FIRST_STRONGEST 9, LAST_STRONGEST 10) calls the *farther* return of a dual
    /// pair "first" (its VLP-16 decoder sets `first = distance > other_distance`), so the
    /// first/last halves are swapped relative to the physical names used here.
    pub fn nebula_code(self) -> u8 {
        match self {
            ReturnType::Strongest => 3,
            ReturnType::Last => 1,
            ReturnType::Identical => 6,
            ReturnType::FirstStrongest => 10,
            ReturnType::FirstWeak => 5,
            ReturnType::LastStrongest => 9,
            ReturnType::LastWeak => 4,
        }
    }

    /// Short stable name (`strongest`, `last`, `identical`, `first-strongest`, ...).
    pub fn name(self) -> &'static str {
        match self {
            ReturnType::Strongest => "strongest",
            ReturnType::Last => "last",
            ReturnType::Identical => "identical",
            ReturnType::FirstStrongest => "first-strongest",
            ReturnType::FirstWeak => "first-weak",
            ReturnType::LastStrongest => "last-strongest",
            ReturnType::LastWeak => "last-weak",
        }
    }
}

/// How the azimuth of each firing is interpolated between block azimuths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AzimuthInterpolation {
    /// From the next block's (dual: next pair's) azimuth, the 36000 wrap handled; the last
    /// block reuses the previous difference. VeloView and ROS `velodyne_pointcloud`.
    #[default]
    NextBlock,
    /// One rotation rate per packet, from the first to the last block (velodyne_decoder 3.x).
    PacketRate,
    /// Reproduces nebula's VLP-16 decoder for comparisons with its ground truth: the last
    /// block (dual: last pair) is not interpolated, and the strongest block of each dual pair
    /// takes the *next* pair's azimuth without interpolation. Wrong by ~0.4° on those points;
    /// never use it for data.
    Nebula,
}

/// Decoder settings besides the calibration.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct DecoderOptions {
    /// Kept distances.
    pub range: RangeFilter,
    /// Firing azimuth rule.
    pub interpolation: AzimuthInterpolation,
    /// Fill only the packet info (trailer, block azimuths) and decode no points: scan
    /// boundaries, completeness and times at a fraction of the cost (a planning pass).
    #[serde(default)]
    pub azimuths_only: bool,
}

/// The packet trailer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct PacketHeader {
    /// µs past the top of the hour, device clock, at the first firing of block 0.
    pub device_time_us: u32,
    /// Return mode.
    pub return_mode: ReturnMode,
    /// Product id byte.
    pub product_id: u8,
}

/// Reads the trailer of a data packet (length, device time, return mode) without decoding.
pub fn parse_header(index: u64, packet: &[u8]) -> Result<PacketHeader> {
    header(index, packet, true)
}

fn header(index: u64, packet: &[u8], strict_mode: bool) -> Result<PacketHeader> {
    if packet.len() != PACKET_LEN {
        return Err(LidarError::PacketLength {
            index,
            len: packet.len(),
            expected: PACKET_LEN,
        });
    }
    let device_time_us =
        u32::from_le_bytes([packet[1200], packet[1201], packet[1202], packet[1203]]);
    if device_time_us >= 3_600_000_000 {
        return Err(LidarError::DeviceTime {
            index,
            found: device_time_us,
        });
    }
    let return_mode = match ReturnMode::from_byte(packet[1204]) {
        Some(m) => m,
        None if !strict_mode => ReturnMode::Strongest,
        None => {
            return Err(LidarError::ReturnMode {
                index,
                found: packet[1204],
            })
        }
    };
    Ok(PacketHeader {
        device_time_us,
        return_mode,
        product_id: packet[1205],
    })
}

/// Clockwise step from azimuth `from` to `to` (both in 0..36000), 0.01° units.
#[inline(always)]
pub fn azimuth_step(from: u16, to: u16) -> u16 {
    ((AZIMUTH_UNITS as u32 + to as u32 - from as u32) % AZIMUTH_UNITS as u32) as u16
}

#[inline(always)]
fn block_azimuth(packet: &[u8], b: usize) -> u16 {
    u16::from_le_bytes([packet[b * BLOCK_LEN + 2], packet[b * BLOCK_LEN + 3]])
}

/// `v.round() as i64` (half away from zero) without the libm call: the baseline x86-64
/// target has no `roundss`, and a call in the per-point loop spills every live register.
/// Exact for every f32: below 2^23 the fraction `v - trunc(v)` is exact, above it `v` is an
/// integer; NaN gives 0 and out-of-range values saturate, as the cast does.
#[inline(always)]
fn round_f32(v: f32) -> i64 {
    let t = v as i64;
    let f = v - t as f32;
    t.saturating_add((f >= 0.5) as i64 - (f <= -0.5) as i64)
}

/// What one decoded packet held, for scan assembly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PacketInfo {
    /// Trailer fields.
    pub header: PacketHeader,
    /// Firing groups: 12 blocks, or 6 pairs in dual mode.
    pub groups: usize,
    /// Block azimuth of each group (0.01°); entries past `groups` are 0.
    pub group_azimuth: [u16; BLOCKS],
    /// Index in the output buffer of each group's first point; `group_start[groups]` is the end.
    pub group_start: [usize; BLOCKS + 1],
    /// Points of each group that passed the range filter, decoded or not (see
    /// [`PacketDecoder::restrict_to_azimuths`]); 0 with `azimuths_only`.
    pub group_points: [u16; BLOCKS],
    /// Firing time of each group's first and last such point, ns (when it has any).
    pub group_first_ns: [i64; BLOCKS],
    /// See `group_first_ns`.
    pub group_last_ns: [i64; BLOCKS],
}

impl PacketInfo {
    /// Points this packet added.
    pub fn points(&self) -> usize {
        self.group_start[self.groups] - self.group_start[0]
    }

    /// Points this packet held after the range filter, whether decoded or not.
    pub fn counted(&self) -> usize {
        self.group_points[..self.groups]
            .iter()
            .map(|&n| n as usize)
            .sum()
    }
}

/// Firing azimuths (0.01°) whose points can land inside an azimuth window: prefix counts of
/// a 36,000-entry mask, so any arc is tested in O(1).
#[derive(Debug, Clone, PartialEq, Eq)]
struct FiringMask {
    prefix: Vec<u32>,
}

impl FiringMask {
    /// Whether any azimuth of the arc `[lo, lo + len]` (wrapping at 360°) is kept.
    fn any(&self, lo: i64, len: i64) -> bool {
        let n = AZIMUTH_UNITS as i64;
        if len + 1 >= n {
            return self.prefix[n as usize] > 0;
        }
        let a = lo.rem_euclid(n);
        let b = a + len + 1;
        let count = |x: i64, y: i64| self.prefix[y as usize] - self.prefix[x as usize];
        if b <= n {
            count(a, b) > 0
        } else {
            count(a, n) > 0 || count(0, b - n) > 0
        }
    }
}

/// A packet decoder for one model and calibration; cheap to share, holds no stream state.
#[derive(Debug, Clone)]
pub struct PacketDecoder {
    model: Model,
    calibration: Calibration,
    options: DecoderOptions,
    geometry: Geometry,
    /// Per channel: time within the firing group, ns.
    offset_ns: [i64; 32],
    /// Per channel: the same in µs (f32), for the ROS-style interpolation.
    offset_us: [f32; 32],
    /// velodyne_decoder's timing table, `[group][channel]`, s.
    vd_timing: [[f32; 32]; BLOCKS],
    /// Smallest and largest `offset_us`.
    offset_us_range: (f32, f32),
    /// Per group: smallest and largest `vd_timing[g][ch] - vd_timing[g][0]`.
    vd_dt_range: [(f32, f32); BLOCKS],
    /// Blocks whose firings cannot reach the window are counted, not decoded.
    mask: Option<std::sync::Arc<FiringMask>>,
}

impl PacketDecoder {
    /// A decoder for `model` with `calibration` (whose laser count must match).
    pub fn new(model: Model, calibration: Calibration, options: DecoderOptions) -> Result<Self> {
        calibration.check_model(model)?;
        if options.range.min_m.is_nan()
            || options.range.max_m.is_nan()
            || options.range.min_m > options.range.max_m
        {
            return Err(LidarError::Config {
                key: "range",
                value: format!("{}..{}", options.range.min_m, options.range.max_m),
                what: "min must be <= max",
            });
        }
        let geometry = Geometry::new(&calibration);
        let mut offset_ns = [0i64; 32];
        let mut offset_us = [0f32; 32];
        let mut vd_timing = [[0f32; 32]; BLOCKS];
        for ch in 0..32 {
            offset_ns[ch] = model.channel_offset_ns(ch);
            offset_us[ch] = model.channel_offset_us_f32(ch);
            for (g, row) in vd_timing.iter_mut().enumerate() {
                row[ch] = model.vd_timing(g, ch);
            }
        }
        Ok(PacketDecoder {
            model,
            calibration,
            options,
            geometry,
            offset_ns,
            offset_us_range: offset_us
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, z), &v| {
                    (a.min(v), z.max(v))
                }),
            vd_dt_range: std::array::from_fn(|g| {
                vd_timing[g]
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, z), &v| {
                        let dt = v - vd_timing[g][0];
                        (a.min(dt), z.max(dt))
                    })
            }),
            offset_us,
            vd_timing,
            mask: None,
        })
    }

    /// Decodes from now on only the firing blocks whose points can land within
    /// `[min_deg, max_deg]` of vehicle azimuth θ = atan2(y, x) + `yaw_deg` (degrees,
    /// counter-clockwise, 0 = forward; the range image's convention). Points of the other
    /// blocks are still range-filtered and counted ([`PacketInfo::group_points`], first and
    /// last times) but not decoded, so scans keep their counts, times and cuts while holding
    /// only the points near the window (some outside it: whole blocks are kept or skipped).
    ///
    /// The bound is analytic: a laser's point lies at θ = −(α − rot) + atan2(h, xy(d)) + yaw
    /// for firing azimuth α, azimuth correction rot, horizontal offset h and in-plane
    /// distance xy(d) = d·cos ω + offset, monotone in d over the range filter, so each
    /// laser's offset from −α spans a known interval; 0.1° of slack covers the f32 tables.
    /// A calibration whose in-plane distance can reach zero (any angle possible) keeps all.
    pub fn restrict_to_azimuths(&mut self, min_deg: f64, max_deg: f64, yaw_deg: f64) {
        const SLACK_DEG: f64 = 0.1;
        let span = max_deg - min_deg;
        let r = self.options.range;
        let (dmin, dmax) = (r.min_m.max(0.0) as f64, r.max_m.min(1e4) as f64);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut bounded = span.is_finite() && span < 360.0 && yaw_deg.is_finite();
        for l in &self.geometry.lasers {
            let rot = (l.sin_rot as f64).atan2(l.cos_rot as f64).to_degrees();
            let xy = |d: f64| d * l.cos_el as f64 + l.xy_off as f64;
            if !(xy(dmin) > 0.0 && xy(dmax) > 0.0) {
                bounded = false;
                break;
            }
            let h = l.h_off as f64;
            for phi in [h.atan2(xy(dmin)), h.atan2(xy(dmax))] {
                let off = rot + phi.to_degrees();
                lo = lo.min(off);
                hi = hi.max(off);
            }
        }
        if !bounded {
            self.mask = None;
            return;
        }
        let (lo, hi) = (lo - SLACK_DEG, hi + SLACK_DEG);
        let mut prefix = Vec::with_capacity(AZIMUTH_UNITS as usize + 1);
        prefix.push(0u32);
        for a in 0..AZIMUTH_UNITS {
            // The arc of θ this firing azimuth can give, relative to the window's start.
            let from = (-(a as f64) / 100.0 + lo + yaw_deg - min_deg).rem_euclid(360.0);
            let width = hi - lo;
            let hit = from <= span || from + width >= 360.0;
            prefix.push(prefix[a as usize] + hit as u32);
        }
        self.mask = Some(std::sync::Arc::new(FiringMask { prefix }));
    }

    /// A decoder with the model's built-in calibration and default options.
    pub fn builtin(model: Model) -> Self {
        Self::new(
            model,
            Calibration::builtin(model),
            DecoderOptions::default(),
        )
        .expect("built-in calibrations fit their model")
    }

    /// The model decoded.
    pub fn model(&self) -> Model {
        self.model
    }

    /// The calibration used.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The options used.
    pub fn options(&self) -> DecoderOptions {
        self.options
    }

    /// Number of rings (lasers).
    pub fn rings(&self) -> usize {
        self.calibration.lasers.len()
    }

    /// Validates `packet` and appends its points to `out`, the first firing at
    /// `packet_time_ns` (the packet's device or host time, ns since epoch). On error nothing is
    /// appended; `index` only labels messages.
    //
    // One long function on purpose: it is the innermost loop of every LiDAR stage (~300 k
    // points per second of drive), measured against velodyne_decoder in docs/performance.md;
    // validation, the per-model block layout and the per-point arithmetic stay in one body so
    // the compiler sees the whole loop (calibration lookups hoisted, no calls per point). A
    // split would have to be re-measured before it lands.
    pub fn decode(
        &self,
        index: u64,
        packet: &[u8],
        packet_time_ns: i64,
        out: &mut PointBuffer,
    ) -> Result<PacketInfo> {
        let header = header(index, packet, self.model != Model::Hdl32e)?;
        if !self.model.accepts(header.product_id) {
            return Err(LidarError::ModelMismatch {
                index,
                product: header.product_id,
                model: self.model.name(),
                expected: self.model.accepted_ids(),
            });
        }
        let mut az = [0u16; BLOCKS];
        for (b, a) in az.iter_mut().enumerate() {
            let off = b * BLOCK_LEN;
            let flag = u16::from_le_bytes([packet[off], packet[off + 1]]);
            if flag != BLOCK_FLAG {
                return Err(LidarError::BlockFlag {
                    index,
                    block: b,
                    offset: off,
                    found: flag,
                });
            }
            *a = block_azimuth(packet, b);
            // Some VLP-16 firmware reports a full turn as 36000 (seen in VeloView's sample).
            if *a == AZIMUTH_UNITS {
                *a = 0;
            }
            if *a >= AZIMUTH_UNITS {
                return Err(LidarError::BlockAzimuth {
                    index,
                    block: b,
                    offset: off + 2,
                    found: *a,
                });
            }
        }
        let dual = header.return_mode == ReturnMode::Dual;
        if dual {
            for b in (1..BLOCKS).step_by(2) {
                if az[b] != az[b - 1] {
                    return Err(LidarError::DualPair {
                        index,
                        block: b,
                        pair: b - 1,
                        offset: b * BLOCK_LEN + 2,
                        found: az[b],
                        expected: az[b - 1],
                    });
                }
            }
        }
        let ngroups = groups(header.return_mode);
        let step = if dual { 2 } else { 1 };
        let mut info = PacketInfo {
            header,
            groups: ngroups,
            group_azimuth: [0; BLOCKS],
            group_start: [out.len(); BLOCKS + 1],
            group_points: [0; BLOCKS],
            group_first_ns: [0; BLOCKS],
            group_last_ns: [0; BLOCKS],
        };
        for g in 0..ngroups {
            info.group_azimuth[g] = az[g * step];
        }
        if self.options.azimuths_only {
            return Ok(info);
        }
        out.reserve(BLOCKS * 32);

        // Per block: base azimuth and the difference the firings are interpolated over.
        let mut base = [0u16; BLOCKS];
        let mut diff = [0f32; BLOCKS];
        let wrap = |a: u16, b: u16| azimuth_step(b, a) as f32;
        match self.options.interpolation {
            AzimuthInterpolation::NextBlock | AzimuthInterpolation::PacketRate => {
                let mut gdiff = [0f32; BLOCKS];
                for g in 0..ngroups {
                    gdiff[g] = if g + 1 < ngroups {
                        wrap(info.group_azimuth[g + 1], info.group_azimuth[g])
                    } else if g > 0 {
                        gdiff[g - 1]
                    } else {
                        0.0
                    };
                }
                for b in 0..BLOCKS {
                    base[b] = az[b];
                    diff[b] = gdiff[b / step];
                }
            }
            AzimuthInterpolation::Nebula => {
                let d = step - 1;
                let mut next = 0u16;
                let mut last_diff = 0f32;
                for b in 0..BLOCKS {
                    base[b] = if b == 0 { az[0] } else { next };
                    if b < BLOCKS - (1 + d) {
                        next = az[b + 1 + d];
                        diff[b] = wrap(next, base[b]);
                        last_diff = diff[b];
                    } else {
                        diff[b] = if b == BLOCKS - d - 1 { 0.0 } else { last_diff };
                    }
                }
            }
        }
        let rate = if self.options.interpolation == AzimuthInterpolation::PacketRate {
            let span = wrap(az[BLOCKS - 1], az[0]);
            let last = if dual { (BLOCKS - 1) / 2 } else { BLOCKS - 1 };
            span / (self.vd_timing[last][0] - self.vd_timing[0][0])
        } else {
            0.0
        };

        let lasers = self.model.lasers();
        let geo = &self.geometry;
        let range = self.options.range;
        let mode = header.return_mode;
        let single_type = if mode == ReturnMode::Last {
            ReturnType::Last
        } else {
            ReturnType::Strongest
        };
        let period = (self.model.group_period_ns() as f32) / 1000.0;
        // Which blocks to decode: the arc of firing azimuths a block spans (its base plus the
        // largest interpolation step, a unit of rounding either side) against the mask.
        let mut keep = [true; BLOCKS];
        if let Some(mask) = &self.mask {
            for (b, k) in keep.iter_mut().enumerate() {
                let g = b / step;
                // Both factors are >= 0, so the extremes come from the extreme channels.
                let (lo, hi) = match self.options.interpolation {
                    AzimuthInterpolation::PacketRate => {
                        let (a, z) = self.vd_dt_range[g];
                        ((rate * a) as f64, (rate * z) as f64)
                    }
                    _ => {
                        let (a, z) = self.offset_us_range;
                        (
                            ((diff[b] * a) / period) as f64,
                            ((diff[b] * z) / period) as f64,
                        )
                    }
                };
                let (lo, hi) = (lo.min(hi), lo.max(hi));
                let from = base[b] as i64 + lo.floor() as i64 - 1;
                let to = base[b] as i64 + hi.ceil() as i64 + 1;
                *k = mask.any(from, to - from);
            }
        }
        // One block's points, column by column, appended to `out` with one copy per column:
        // ten `Vec::push` per point cost more than the rest of the loop.
        let mut col_x = [0f32; 32];
        let mut col_y = [0f32; 32];
        let mut col_z = [0f32; 32];
        let mut col_int = [0u8; 32];
        let mut col_ring = [0u16; 32];
        let mut col_laser = [0u8; 32];
        let mut col_time = [0i64; 32];
        let mut col_az = [0u16; 32];
        let mut col_range = [0f32; 32];
        let mut col_type = [single_type; 32];
        for b in 0..BLOCKS {
            let g = b / step;
            if b % step == 0 {
                info.group_start[g] = out.len();
            }
            let block = &packet[b * BLOCK_LEN + 4..(b + 1) * BLOCK_LEN];
            let other = if dual {
                Some(&packet[(b ^ 1) * BLOCK_LEN + 4..((b ^ 1) + 1) * BLOCK_LEN])
            } else {
                None
            };
            let group_time = packet_time_ns + g as i64 * self.model.group_period_ns();
            let mut n = 0usize;
            let mut counted = 0u16;
            let (mut first_ns, mut last_ns) = (0i64, 0i64);
            for ch in 0..32 {
                let raw = u16::from_le_bytes([block[ch * 3], block[ch * 3 + 1]]);
                if raw == 0 {
                    continue;
                }
                let intensity = block[ch * 3 + 2];
                let return_type = match other {
                    None => single_type,
                    Some(o) => {
                        let oraw = u16::from_le_bytes([o[ch * 3], o[ch * 3 + 1]]);
                        if b % 2 == 1 && oraw == raw {
                            // The strongest return is the last one: already emitted once.
                            continue;
                        }
                        if oraw == 0 || oraw == raw {
                            ReturnType::Identical
                        } else {
                            let oint = o[ch * 3 + 2];
                            let first = raw < oraw;
                            let strongest = if intensity == oint {
                                first
                            } else {
                                intensity > oint
                            };
                            match (first, strongest) {
                                (true, true) => ReturnType::FirstStrongest,
                                (true, false) => ReturnType::FirstWeak,
                                (false, true) => ReturnType::LastStrongest,
                                (false, false) => ReturnType::LastWeak,
                            }
                        }
                    }
                };
                let laser = if lasers == 16 { ch % 16 } else { ch };
                let l = &geo.lasers[laser];
                let d = raw as f32 * geo.lsb + l.dist_off;
                if !(d >= range.min_m && d <= range.max_m) {
                    continue;
                }
                let time = group_time + self.offset_ns[ch];
                if counted == 0 {
                    first_ns = time;
                }
                last_ns = time;
                counted += 1;
                if !keep[b] {
                    continue;
                }
                let v = match self.options.interpolation {
                    AzimuthInterpolation::PacketRate => {
                        let dt = self.vd_timing[g][ch] - self.vd_timing[g][0];
                        (base[b] as f32 + rate * dt) + 36000.0f32
                    }
                    _ => base[b] as f32 + (diff[b] * self.offset_us[ch]) / period,
                };
                let azimuth = round_f32(v).rem_euclid(36000) as u16;
                let (x, y, z) = geo.point(l, d, azimuth);
                // n < 32 here: the mask only spares the bounds check.
                let k = n & 31;
                col_x[k] = x;
                col_y[k] = y;
                col_z[k] = z;
                col_int[k] = intensity;
                col_ring[k] = l.ring;
                col_laser[k] = laser as u8;
                col_time[k] = time;
                col_az[k] = azimuth;
                col_range[k] = d;
                col_type[k] = return_type;
                n += 1;
            }
            out.x.extend_from_slice(&col_x[..n]);
            out.y.extend_from_slice(&col_y[..n]);
            out.z.extend_from_slice(&col_z[..n]);
            out.intensity.extend_from_slice(&col_int[..n]);
            out.ring.extend_from_slice(&col_ring[..n]);
            out.laser.extend_from_slice(&col_laser[..n]);
            out.time_ns.extend_from_slice(&col_time[..n]);
            out.azimuth.extend_from_slice(&col_az[..n]);
            out.range_m.extend_from_slice(&col_range[..n]);
            out.return_type.extend_from_slice(&col_type[..n]);
            if counted > 0 {
                if info.group_points[g] == 0 {
                    info.group_first_ns[g] = first_ns;
                }
                info.group_last_ns[g] = last_ns;
                info.group_points[g] += counted;
            }
        }
        info.group_start[ngroups] = out.len();
        Ok(info)
    }
}

/// Splits raw concatenated 1206-byte payloads (no pcap or UDP framing) into packets.
///
/// Errors when the length is not a whole number of packets; the intact prefix is
/// `&bytes[..offset]` of the error.
pub fn packets_from_raw_payloads(bytes: &[u8]) -> Result<std::slice::ChunksExact<'_, u8>> {
    let rest = bytes.len() % PACKET_LEN;
    if rest != 0 {
        return Err(LidarError::RawPayloadLength {
            len: bytes.len(),
            packet: PACKET_LEN,
            rest,
            offset: bytes.len() - rest,
        });
    }
    Ok(bytes.chunks_exact(PACKET_LEN))
}

/// The model a packet stream comes from, and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Detection {
    /// Detected model.
    pub model: Model,
    /// Product-id byte of the first valid packet.
    pub product_id: u8,
    /// Return mode of the first valid packet.
    pub return_mode: ReturnMode,
    /// Median spacing of consecutive device times, µs, when two or more packets were seen.
    pub packet_spacing_us: Option<f64>,
    /// Median azimuth step between firing groups, degrees.
    pub group_step_deg: Option<f64>,
    /// How the decision was made.
    pub reason: String,
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Detects the model from the first packets of a stream (consecutive, in order; up to 64
/// are read). Product 0x22 is a VLP-16 and 0x28 a VLP-32C; 0x21 is an HDL-32E or an early
/// VLP-16, told apart by packet spacing (VLP-16 1327 µs, HDL-32E 553 µs in single-return
/// mode) or, from one packet, by which model's rotation rate the azimuth step implies is
/// plausible (5–20 Hz).
pub fn detect_model<'a, I: IntoIterator<Item = &'a [u8]>>(packets: I) -> Result<Detection> {
    let mut first: Option<PacketHeader> = None;
    // Index of the packet `first` came from, for messages.
    let mut first_index = 0u64;
    let mut spacings = Vec::new();
    let mut steps = Vec::new();
    let mut last_time: Option<u32> = None;
    let mut seen = 0;
    for (i, p) in packets.into_iter().take(64).enumerate() {
        let Ok(h) = header(i as u64, p, false) else {
            last_time = None;
            continue;
        };
        seen += 1;
        if first.is_none() {
            first = Some(h);
            first_index = i as u64;
        }
        if let Some(t) = last_time {
            let dt = (h.device_time_us as i64 - t as i64).rem_euclid(3_600_000_000);
            if dt > 0 && dt < 100_000 {
                spacings.push(dt as f64);
            }
        }
        last_time = Some(h.device_time_us);
        let step = if h.return_mode == ReturnMode::Dual {
            2
        } else {
            1
        };
        for b in (step..BLOCKS).step_by(step) {
            let (a0, a1) = (
                block_azimuth(p, b - step) % AZIMUTH_UNITS,
                block_azimuth(p, b) % AZIMUTH_UNITS,
            );
            if a0 < AZIMUTH_UNITS && a1 < AZIMUTH_UNITS {
                steps.push(azimuth_step(a0, a1) as f64 / 100.0);
            }
        }
    }
    let Some(h) = first else {
        return Err(LidarError::Detection(format!(
            "no valid 1206-byte data packet among the first {} packets",
            seen.max(1)
        )));
    };
    let spacing = median(&mut spacings);
    let step = median(&mut steps);
    let done = |model: Model, reason: String| {
        Ok(Detection {
            model,
            product_id: h.product_id,
            return_mode: h.return_mode,
            packet_spacing_us: spacing,
            group_step_deg: step,
            reason,
        })
    };
    match h.product_id {
        0x22 => done(Model::Vlp16, "product id 0x22".into()),
        0x28 => done(Model::Vlp32c, "product id 0x28".into()),
        0x21 | 0x00 => {
            let candidates = [Model::Vlp16, Model::Hdl32e];
            if let Some(s) = spacing {
                let score = |m: Model| {
                    (s / (m.packet_spacing_ns(h.return_mode) as f64 / 1000.0))
                        .ln()
                        .abs()
                };
                let best = if score(Model::Vlp16) <= score(Model::Hdl32e) {
                    Model::Vlp16
                } else {
                    Model::Hdl32e
                };
                if score(best) < 0.3 {
                    return done(
                        best,
                        format!(
                            "product id 0x{:02X}, packet spacing {s:.0} µs (VLP-16 1327, HDL-32E 553)",
                            h.product_id
                        ),
                    );
                }
            }
            if let Some(st) = step {
                let hz = |m: Model| st / 360.0 / (m.group_period_ns() as f64 * 1e-9);
                let plausible: Vec<Model> = candidates
                    .into_iter()
                    .filter(|&m| (4.5..=21.0).contains(&hz(m)))
                    .collect();
                if let [m] = plausible[..] {
                    return done(
                        m,
                        format!(
                            "product id 0x{:02X}, azimuth step {st:.2}° per firing group = {:.1} Hz",
                            h.product_id,
                            hz(m)
                        ),
                    );
                }
            }
            Err(LidarError::Detection(format!(
                "product id 0x{:02X} is an HDL-32E or an early VLP-16, and neither packet spacing ({}) nor azimuth step ({}) decides; give the model explicitly",
                h.product_id,
                spacing.map_or("n/a".into(), |s| format!("{s:.0} µs")),
                step.map_or("n/a".into(), |s| format!("{s:.2}°")),
            )))
        }
        p => Err(LidarError::UnsupportedModel {
            index: first_index,
            product: p,
            name: product_name(p),
        }),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A synthetic VLP-16 packet: every channel at `raw` distance, azimuth `az0 + b*step`.
    pub(crate) fn synth(az0: u16, step: u16, raw: u16, time_us: u32, mode: u8) -> Vec<u8> {
        let mut p = vec![0u8; PACKET_LEN];
        for b in 0..BLOCKS {
            let o = b * BLOCK_LEN;
            p[o] = 0xFF;
            p[o + 1] = 0xEE;
            let g = if mode == 0x39 { b / 2 } else { b };
            let a = ((az0 as u32 + g as u32 * step as u32) % 36000) as u16;
            p[o + 2..o + 4].copy_from_slice(&a.to_le_bytes());
            for ch in 0..32 {
                let r = if mode == 0x39 && b % 2 == 1 && ch % 2 == 1 {
                    raw + 100
                } else {
                    raw
                };
                p[o + 4 + ch * 3..o + 6 + ch * 3].copy_from_slice(&r.to_le_bytes());
                p[o + 6 + ch * 3] = (ch * 7) as u8;
            }
        }
        p[1200..1204].copy_from_slice(&time_us.to_le_bytes());
        p[1204] = mode;
        p[1205] = 0x22;
        p
    }

    #[test]
    fn decodes_single_return() {
        let d = PacketDecoder::builtin(Model::Vlp16);
        let p = synth(100, 40, 5000, 1_000_000, 0x37);
        let mut out = PointBuffer::default();
        let info = d.decode(0, &p, 1_000_000_000, &mut out).unwrap();
        assert_eq!(out.len(), 384);
        assert_eq!(info.points(), 384);
        assert_eq!(info.groups, 12);
        // Laser 15 of the second sequence of block 11: 11*110.592 + 55.296 + 15*2.304 µs.
        assert_eq!(
            out.time_ns[383] - 1_000_000_000,
            11 * 110_592 + 55_296 + 15 * 2_304
        );
        // Second sequence starts half a block later: +20 hundredths.
        assert_eq!(out.azimuth[16], 120);
        assert!(out.range_m.iter().all(|&r| (r - 10.0).abs() < 1e-5));
        assert!(out.return_type.iter().all(|&r| r == ReturnType::Strongest));
    }

    #[test]
    fn restricted_decoding_counts_what_it_skips() {
        // A whole turn of single and dual packets: the restricted decoder reports the same
        // counts and first/last times per group, and decodes every point of the window.
        let full = PacketDecoder::builtin(Model::Vlp16);
        let mut part = full.clone();
        part.restrict_to_azimuths(-45.0, 45.0, 0.0);
        for mode in [0x37u8, 0x39] {
            let step = if mode == 0x39 { 40 } else { 20 };
            let per_packet = if mode == 0x39 { 6 } else { 12 } * step;
            let (mut a_n, mut b_n) = (0, 0);
            for k in 0..(36000 / per_packet as u32) {
                let p = synth((k * per_packet as u32) as u16, step, 5000, k * 1000, mode);
                let (mut a, mut b) = (PointBuffer::default(), PointBuffer::default());
                let ia = full.decode(0, &p, 7, &mut a).unwrap();
                let ib = part.decode(0, &p, 7, &mut b).unwrap();
                assert_eq!(ia.group_points, ib.group_points, "packet {k}");
                assert_eq!(ia.group_first_ns, ib.group_first_ns, "packet {k}");
                assert_eq!(ia.group_last_ns, ib.group_last_ns, "packet {k}");
                assert_eq!(ia.counted(), a.len());
                let front = |pb: &PointBuffer| {
                    (0..pb.len())
                        .filter(|&i| pb.azimuth[i] <= 4500 || pb.azimuth[i] >= 31500)
                        .map(|i| (pb.x[i], pb.y[i], pb.time_ns[i], pb.return_type[i]))
                        .collect::<Vec<_>>()
                };
                assert_eq!(front(&a), front(&b), "packet {k}");
                a_n += a.len();
                b_n += b.len();
            }
            assert!(b_n * 3 < a_n, "mode {mode:#x}: decoded {b_n} of {a_n}");
        }
    }

    #[test]
    fn decodes_dual_return_pairs() {
        let d = PacketDecoder::builtin(Model::Vlp16);
        let p = synth(100, 40, 5000, 0, 0x39);
        let mut out = PointBuffer::default();
        let info = d.decode(0, &p, 0, &mut out).unwrap();
        assert_eq!(info.groups, 6);
        // Per pair: 32 points from the last block, 16 differing strongest points.
        assert_eq!(out.len(), 6 * 48);
        let counts = |t| out.return_type.iter().filter(|&&r| r == t).count();
        assert_eq!(counts(ReturnType::Identical), 6 * 16);
        assert_eq!(
            counts(ReturnType::FirstStrongest) + counts(ReturnType::FirstWeak),
            6 * 16
        );
        assert_eq!(
            counts(ReturnType::LastStrongest) + counts(ReturnType::LastWeak),
            6 * 16
        );
        // Pairs share the firing time.
        assert_eq!(out.time_ns[32], 2_304); // strongest block, channel 1
    }

    #[test]
    fn azimuth_wraps() {
        let d = PacketDecoder::builtin(Model::Vlp16);
        let p = synth(35_990, 40, 5000, 0, 0x37);
        let mut out = PointBuffer::default();
        d.decode(0, &p, 0, &mut out).unwrap();
        assert!(out.azimuth.iter().all(|&a| a < 36000));
        assert_eq!(out.azimuth[16], 10); // 35990 + 20 wraps to 10
    }

    #[test]
    fn bad_packets_are_errors_not_panics() {
        let d = PacketDecoder::builtin(Model::Vlp16);
        let mut out = PointBuffer::default();
        let e = d.decode(7, &[0u8; 10], 0, &mut out).unwrap_err();
        assert!(
            e.to_string().contains("packet 7: 10 bytes, expected 1206"),
            "{e}"
        );
        let mut p = synth(0, 40, 5000, 0, 0x37);
        p[300] = 0;
        let e = d.decode(3, &p, 0, &mut out).unwrap_err();
        assert!(e.to_string().contains("block 3 at byte 300"), "{e}");
        let mut p = synth(0, 40, 5000, 0, 0x37);
        p[1204] = 0x40;
        assert!(matches!(
            d.decode(0, &p, 0, &mut out),
            Err(LidarError::ReturnMode { .. })
        ));
        let mut p = synth(0, 40, 5000, 0, 0x37);
        p[1205] = 0xA1;
        assert!(matches!(
            d.decode(0, &p, 0, &mut out),
            Err(LidarError::ModelMismatch { .. })
        ));
        let mut p = synth(0, 40, 5000, 0, 0x39);
        p[102] ^= 1;
        assert!(matches!(
            d.decode(0, &p, 0, &mut out),
            Err(LidarError::DualPair { .. })
        ));
        let mut p = synth(0, 40, 5000, 0, 0x37);
        p[2..4].copy_from_slice(&36001u16.to_le_bytes());
        assert!(matches!(
            d.decode(0, &p, 0, &mut out),
            Err(LidarError::BlockAzimuth { .. })
        ));
        assert!(out.is_empty());
    }

    #[test]
    fn detection() {
        let a = synth(0, 40, 5000, 1000, 0x37);
        let b = synth(480, 40, 5000, 2327, 0x37);
        let det = detect_model([&a[..], &b[..]]).unwrap();
        assert_eq!(det.model, Model::Vlp16);
        let mut a21 = a.clone();
        let mut b21 = b.clone();
        a21[1205] = 0x21;
        b21[1205] = 0x21;
        b21[1200..1204].copy_from_slice(&1553u32.to_le_bytes());
        assert_eq!(
            detect_model([&a21[..], &b21[..]]).unwrap().model,
            Model::Hdl32e
        );
        b21[1200..1204].copy_from_slice(&2327u32.to_le_bytes());
        assert_eq!(
            detect_model([&a21[..], &b21[..]]).unwrap().model,
            Model::Vlp16
        );
        // One packet: 0.4° per 110.592 µs is 10 Hz for a VLP-16, 24 Hz for an HDL-32E.
        assert_eq!(detect_model([&a21[..]]).unwrap().model, Model::Vlp16);
        let mut c = a.clone();
        c[1205] = 0xA1;
        assert!(detect_model([&c[..]])
            .unwrap_err()
            .to_string()
            .contains("VLS-128"));
    }

    #[test]
    fn round_f32_is_f32_round() {
        let check = |v: f32| {
            let want = v.round() as i64;
            assert_eq!(round_f32(v), want, "{v:e} ({:#x})", v.to_bits());
        };
        // Every 997th bit pattern: all exponents, both signs, NaNs and infinities.
        for bits in (0..=u32::MAX).step_by(997) {
            check(f32::from_bits(bits));
        }
        // Halves and their neighbours over the azimuth range and beyond 2^23.
        for k in (0..120_000).chain((1 << 23) - 4..(1 << 23) + 4) {
            let h = k as f32 + 0.5;
            let (up, down) = (
                f32::from_bits(h.to_bits() + 1),
                f32::from_bits(h.to_bits() - 1),
            );
            for v in [h, up, down, -h, -up, -down] {
                check(v);
            }
        }
        for v in [
            0.0,
            -0.0,
            0.49999997,
            -0.49999997,
            f32::MAX,
            f32::MIN,
            9.3e18,
            -9.3e18,
        ] {
            check(v);
        }
    }

    #[test]
    fn raw_payloads() {
        let v = vec![0u8; PACKET_LEN * 3];
        assert_eq!(packets_from_raw_payloads(&v).unwrap().count(), 3);
        let e = packets_from_raw_payloads(&v[..PACKET_LEN * 2 + 5]).unwrap_err();
        assert!(
            e.to_string().contains("5 trailing bytes at offset 2412"),
            "{e}"
        );
    }
}
