//! Range images: one row per ring, columns over a horizontal field of view.
//!
//! Definition (also in `schemas/range-image-encoding.md`):
//! - **Rows**: one per ring, ordered by elevation, row 0 = the highest laser
//!   (VLP-16: +15°), row `rings − 1` = the lowest (−15°). Row = `rings − 1 − ring`.
//! - **Columns**: `columns` equal cells over `[fov_min_deg, fov_max_deg]` of the vehicle
//!   azimuth θ, measured counter-clockwise from the vehicle's forward axis (ROS convention,
//!   left positive): θ = atan2(y, x) of the point in the sensor frame + `mounting_yaw_deg`
//!   (the sensor's yaw in the vehicle frame). Column 0 is the left edge (θ = `fov_max_deg`),
//!   so the image reads like a camera image; column c spans
//!   θ ∈ (fov_max − (c+1)·w, fov_max − c·w] with w = (fov_max − fov_min) / columns.
//!   Default: 900 columns over −90°..+90° (0.2° per column).
//! - **Cell value**: the point's measured (corrected) distance in metres as f32; 0 = no return.
//! - **Several returns in one cell**: [`CellRule::Nearest`] (default) keeps the smallest
//!   range — a near obstacle is never hidden by a far one; ties keep the first point in
//!   firing order. [`CellRule::Farthest`] and [`CellRule::Strongest`] (highest intensity,
//!   ties nearest) are the alternatives.
//! - **Intensity channel**: the reflectivity (0–255, as f32) of the point kept in the cell.
//! - **16-bit encoding** ([`encode_range_u16`]): `u16 = round(range_m / 0.004)`, 0 = no
//!   return, 4 mm per count (the VLP-32C's LSB, twice the VLP-16's), saturating at 65535
//!   (262.14 m and beyond; no Velodyne reaches that); decoding is `u16 × 0.004` m.

use crate::lidar::error::{LidarError, Result};
use crate::lidar::geometry::PointBuffer;

/// Metres per count of the 16-bit range encoding.
pub const RANGE_U16_M: f32 = 0.004;

/// Which point a cell keeps when several fall into it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CellRule {
    /// Smallest range.
    #[default]
    Nearest,
    /// Largest range.
    Farthest,
    /// Highest intensity, ties nearest.
    Strongest,
}

/// Range image geometry.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RangeImageConfig {
    /// Columns across the field of view.
    pub columns: usize,
    /// Right edge of the field of view, degrees (counter-clockwise from forward).
    pub fov_min_deg: f64,
    /// Left edge of the field of view, degrees.
    pub fov_max_deg: f64,
    /// Sensor yaw in the vehicle frame, degrees counter-clockwise.
    pub mounting_yaw_deg: f64,
    /// Rule for several points in a cell.
    pub rule: CellRule,
    /// Elevation of each ring, degrees, lowest first (sets the row count; for unprojecting).
    pub ring_elevations_deg: Vec<f64>,
}

impl RangeImageConfig {
    /// The default 900 columns over −90°..+90° for the given ring elevations (lowest first).
    pub fn new(ring_elevations_deg: Vec<f64>) -> Self {
        RangeImageConfig {
            columns: 900,
            fov_min_deg: -90.0,
            fov_max_deg: 90.0,
            mounting_yaw_deg: 0.0,
            rule: CellRule::Nearest,
            ring_elevations_deg,
        }
    }

    /// Number of rows (= rings).
    pub fn rows(&self) -> usize {
        self.ring_elevations_deg.len()
    }

    /// Column width, degrees.
    pub fn column_width_deg(&self) -> f64 {
        (self.fov_max_deg - self.fov_min_deg) / self.columns as f64
    }

    /// Checks the values make an image.
    pub fn validate(&self) -> Result<()> {
        if self.columns == 0 || self.columns > 1 << 20 {
            return Err(LidarError::Config {
                key: "columns",
                value: self.columns.to_string(),
                what: "1 to 1048576",
            });
        }
        let span = self.fov_max_deg - self.fov_min_deg;
        if !(span > 0.0 && span <= 360.0) {
            return Err(LidarError::Config {
                key: "fov",
                value: format!("{}..{}", self.fov_min_deg, self.fov_max_deg),
                what: "min < max and at most 360° wide",
            });
        }
        if self.rows() == 0 || !self.mounting_yaw_deg.is_finite() {
            return Err(LidarError::Config {
                key: "ring_elevations_deg/mounting_yaw_deg",
                value: format!("{} rings, yaw {}", self.rows(), self.mounting_yaw_deg),
                what: "at least one ring and a finite yaw",
            });
        }
        Ok(())
    }

    /// Vehicle azimuth θ (degrees, counter-clockwise from forward) of a sensor-frame point.
    pub fn vehicle_azimuth_deg(&self, x: f32, y: f32) -> f64 {
        (y as f64).atan2(x as f64).to_degrees() + self.mounting_yaw_deg
    }

    /// Column of vehicle azimuth `theta_deg`, None outside the field of view.
    pub fn column(&self, theta_deg: f64) -> Option<usize> {
        // Bring θ into the turn that starts at the right edge of the field of view.
        let t = self.fov_min_deg + (theta_deg - self.fov_min_deg).rem_euclid(360.0);
        if t > self.fov_max_deg {
            return None;
        }
        let c = ((self.fov_max_deg - t) / self.column_width_deg()).floor();
        Some((c.max(0.0) as usize).min(self.columns - 1))
    }

    /// Vehicle azimuth of a column's centre, degrees.
    pub fn column_center_deg(&self, col: usize) -> f64 {
        self.fov_max_deg - (col as f64 + 0.5) * self.column_width_deg()
    }

    /// Row of a ring (row 0 = highest ring).
    pub fn row(&self, ring: u16) -> Option<usize> {
        let rows = self.rows();
        (usize::from(ring) < rows).then(|| rows - 1 - usize::from(ring))
    }

    /// Cell of a sensor-frame point of `ring`: (row, column), None outside the image.
    pub fn project(&self, x: f32, y: f32, ring: u16) -> Option<(usize, usize)> {
        Some((self.row(ring)?, self.point_column(x, y)?))
    }

    /// `column(vehicle_azimuth_deg(x, y))`, always the same answer, at a fraction of the cost:
    /// libm's correctly rounded `atan2` was the largest single cost of building range images.
    /// A polynomial within 2e-8 rad gives the column unless the azimuth lies within
    /// [`EXACT_MARGIN_DEG`] of a column edge or the wrap, where the exact path decides.
    pub fn point_column(&self, x: f32, y: f32) -> Option<usize> {
        Columns::new(self).of(self, x, y)
    }

    /// Sensor-frame point at the centre of cell (row, col) at `range_m` (beam offsets ignored).
    pub fn unproject(&self, row: usize, col: usize, range_m: f32) -> Option<(f32, f32, f32)> {
        if row >= self.rows() || col >= self.columns {
            return None;
        }
        let el = self.ring_elevations_deg[self.rows() - 1 - row].to_radians();
        let th = (self.column_center_deg(col) - self.mounting_yaw_deg).to_radians();
        let r = range_m as f64;
        Some((
            (r * el.cos() * th.cos()) as f32,
            (r * el.cos() * th.sin()) as f32,
            (r * el.sin()) as f32,
        ))
    }
}

/// Azimuths closer than this to a column edge take the exact `atan2` (40× the polynomial's
/// error bound of 2e-8 rad = 1.15e-6°).
pub const EXACT_MARGIN_DEG: f64 = 5e-5;

/// atan(a) for a ∈ [0, 1]: Abramowitz & Stegun 4.4.49, |error| ≤ 2e-8. Evaluated in
/// Estrin's scheme: a Horner chain of 16 dependent multiply-adds was the cost of the call.
#[inline(always)]
fn atan_unit(a: f64) -> f64 {
    const C: [f64; 8] = [
        -0.333_331_452_8,
        0.199_935_508_5,
        -0.142_088_994_4,
        0.106_562_639_3,
        -0.075_289_640_0,
        0.042_909_613_8,
        -0.016_165_736_7,
        0.002_866_225_7,
    ];
    let s = a * a;
    let s2 = s * s;
    let s4 = s2 * s2;
    let p01 = C[0] + C[1] * s;
    let p23 = C[2] + C[3] * s;
    let p45 = C[4] + C[5] * s;
    let p67 = C[6] + C[7] * s;
    let p = (p01 + p23 * s2) + (p45 + p67 * s2) * s4;
    a + a * s * p
}

/// atan2(y, x) within 2e-8 rad; None on an axis (zeros, signed zeros), left to libm.
#[inline(always)]
fn fast_atan2(y: f64, x: f64) -> Option<f64> {
    if y == 0.0 || x == 0.0 || !x.is_finite() || !y.is_finite() {
        return None;
    }
    let (ax, ay) = (x.abs(), y.abs());
    let mut r = if ay > ax {
        std::f64::consts::FRAC_PI_2 - atan_unit(ax / ay)
    } else {
        atan_unit(ay / ax)
    };
    if x < 0.0 {
        r = std::f64::consts::PI - r;
    }
    Some(if y < 0.0 { -r } else { r })
}

/// The per-image constants of [`RangeImageConfig::point_column`], computed once per scan.
#[derive(Debug, Clone, Copy)]
struct Columns {
    lo: f64,
    hi: f64,
    width: f64,
    inv_width: f64,
    yaw: f64,
    columns: usize,
}

impl Columns {
    fn new(cfg: &RangeImageConfig) -> Self {
        let width = cfg.column_width_deg();
        Columns {
            lo: cfg.fov_min_deg,
            hi: cfg.fov_max_deg,
            width,
            inv_width: 1.0 / width,
            yaw: cfg.mounting_yaw_deg,
            columns: cfg.columns,
        }
    }

    #[inline(always)]
    fn of(&self, cfg: &RangeImageConfig, x: f32, y: f32) -> Option<usize> {
        let exact = || cfg.column(cfg.vehicle_azimuth_deg(x, y));
        let Some(a) = fast_atan2(y as f64, x as f64) else {
            return exact();
        };
        let mut t = a.to_degrees() + self.yaw;
        if t < self.lo {
            t += 360.0;
        } else if t >= self.lo + 360.0 {
            t -= 360.0;
        }
        if !(t >= self.lo && t < self.lo + 360.0) {
            return exact();
        }
        // Degrees left of the left edge; column c covers d ∈ [c·w, (c+1)·w).
        let d = self.hi - t;
        if d < 0.0 {
            // Right of the field of view, unless the azimuth is close to the left edge or
            // to the wrap back to the right edge.
            if d > -EXACT_MARGIN_DEG || self.lo + 360.0 - t < EXACT_MARGIN_DEG {
                return exact();
            }
            return None;
        }
        let u = d * self.inv_width;
        // Truncation is floor here (u ≥ 0), without the libm call `floor` is on baseline x86-64.
        let c = u as usize;
        let frac = u - c as f64;
        if frac * self.width < EXACT_MARGIN_DEG
            || (1.0 - frac) * self.width < EXACT_MARGIN_DEG
            || c >= self.columns
        {
            return exact();
        }
        Some(c)
    }
}

/// Half-width of the cone about a point's firing azimuth inside which its column is read
/// from [`RangeImager`]'s table, degrees (the firing azimuths are 0.01° apart).
const AZIMUTH_CONE_DEG: f64 = 0.005;

/// Range images of many scans with one configuration: [`RangeImage::add_points`]'s answer
/// cell for cell, faster. Each firing azimuth (0.01° steps) has its column precomputed; a
/// point takes it when its direction lies within 0.005° of that azimuth (checked with a
/// cross product: true whenever the laser has no horizontal offset or rotation correction,
/// as on the VLP-16) and the azimuth is at least 0.006° from every column edge. Every
/// other point (about 1 in 20 on a VLP-16 at 0.2° columns: azimuths on an edge) goes the
/// exact way.
#[derive(Debug, Clone)]
pub struct RangeImager {
    cfg: RangeImageConfig,
    columns: Columns,
    /// Per firing azimuth: sensor-frame direction (cos, sin) and column code
    /// (`>= 0` column, [`OUTSIDE`] out of view, [`ON_EDGE`] decide exactly).
    table: Vec<(f32, f32, i32)>,
}

const OUTSIDE: i32 = -1;
const ON_EDGE: i32 = -2;

impl RangeImager {
    /// Precomputes the azimuth table of `cfg` (36,000 entries, ~0.4 MB).
    pub fn new(cfg: RangeImageConfig) -> Result<Self> {
        cfg.validate()?;
        let columns = Columns::new(&cfg);
        let table = (0..36_000u32)
            .map(|a| {
                // Firing azimuths are clockwise; the image's θ is counter-clockwise.
                let th = -(a as f64) / 100.0;
                let (s, c) = th.to_radians().sin_cos();
                let v = th + cfg.mounting_yaw_deg;
                let t = cfg.fov_min_deg + (v - cfg.fov_min_deg).rem_euclid(360.0);
                let edge_dist = if t <= cfg.fov_max_deg {
                    let u = (cfg.fov_max_deg - t) / columns.width;
                    let f = u - u.floor();
                    f.min(1.0 - f) * columns.width
                } else {
                    (t - cfg.fov_max_deg).min(cfg.fov_min_deg + 360.0 - t)
                };
                let code = if edge_dist < AZIMUTH_CONE_DEG + 0.001 {
                    ON_EDGE
                } else {
                    cfg.column(v).map_or(OUTSIDE, |c| c as i32)
                };
                (c as f32, s as f32, code)
            })
            .collect();
        Ok(RangeImager {
            cfg,
            columns,
            table,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &RangeImageConfig {
        &self.cfg
    }

    /// The image of `points` (a scan).
    pub fn image(&self, points: &PointBuffer) -> RangeImage {
        let mut img = RangeImage::new(&self.cfg).expect("validated in new()");
        self.add_points(&mut img, points);
        img
    }

    /// Adds points to `img` (of this configuration); returns how many landed in it.
    pub fn add_points(&self, img: &mut RangeImage, p: &PointBuffer) -> usize {
        let cfg = &self.cfg;
        if p.azimuth.len() != p.len() {
            return img.add_points(p, cfg);
        }
        let k = AZIMUTH_CONE_DEG.to_radians().sin().powi(2);
        img.add_with(p, cfg, |i| {
            let (x, y) = (p.x[i] as f64, p.y[i] as f64);
            if let Some(&(c, s, code)) = self.table.get(p.azimuth[i] as usize) {
                let (c, s) = (c as f64, s as f64);
                let cross = c * y - s * x;
                if code != ON_EDGE && x * c + y * s > 0.0 && cross * cross <= k * (x * x + y * y) {
                    return (code >= 0).then_some(code as usize);
                }
            }
            self.columns.of(cfg, p.x[i], p.y[i])
        })
    }
}

/// A range image with its intensity channel, row-major `rows × columns`.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeImage {
    /// Rows (rings).
    pub rows: usize,
    /// Columns.
    pub columns: usize,
    /// Range, metres; 0 = no return.
    pub range_m: Vec<f32>,
    /// Reflectivity of the kept point, 0–255; 0 where there is no return.
    pub intensity: Vec<f32>,
}

impl RangeImage {
    /// An empty image.
    pub fn new(cfg: &RangeImageConfig) -> Result<Self> {
        cfg.validate()?;
        let n = cfg.rows() * cfg.columns;
        Ok(RangeImage {
            rows: cfg.rows(),
            columns: cfg.columns,
            range_m: vec![0.0; n],
            intensity: vec![0.0; n],
        })
    }

    /// The image of `points` (a scan).
    pub fn from_points(points: &PointBuffer, cfg: &RangeImageConfig) -> Result<Self> {
        let mut img = Self::new(cfg)?;
        img.add_points(points, cfg);
        Ok(img)
    }

    /// Clears every cell, keeping the allocation.
    pub fn clear(&mut self) {
        self.range_m.fill(0.0);
        self.intensity.fill(0.0);
    }

    /// Adds points with the configured cell rule; returns how many landed in the image.
    pub fn add_points(&mut self, p: &PointBuffer, cfg: &RangeImageConfig) -> usize {
        let columns = Columns::new(cfg);
        self.add_with(p, cfg, |i| columns.of(cfg, p.x[i], p.y[i]))
    }

    fn add_with(
        &mut self,
        p: &PointBuffer,
        cfg: &RangeImageConfig,
        column: impl Fn(usize) -> Option<usize>,
    ) -> usize {
        let mut n = 0;
        for i in 0..p.len() {
            let r = p.range_m[i];
            if r.is_nan() || r <= 0.0 {
                continue;
            }
            let Some(row) = cfg.row(p.ring[i]) else {
                continue;
            };
            let Some(col) = column(i) else {
                continue;
            };
            n += 1;
            let k = row * self.columns + col;
            let (old_r, old_i) = (self.range_m[k], self.intensity[k]);
            let inten = p.intensity[i] as f32;
            let take = old_r == 0.0
                || match cfg.rule {
                    CellRule::Nearest => r < old_r,
                    CellRule::Farthest => r > old_r,
                    CellRule::Strongest => inten > old_i || (inten == old_i && r < old_r),
                };
            if take {
                self.range_m[k] = r;
                self.intensity[k] = inten;
            }
        }
        n
    }

    /// Range at (row, col), metres.
    pub fn get(&self, row: usize, col: usize) -> f32 {
        self.range_m[row * self.columns + col]
    }

    /// The 16-bit range channel (see the module docs).
    pub fn to_u16(&self) -> Vec<u16> {
        self.range_m.iter().map(|&r| encode_range_u16(r)).collect()
    }
}

/// `round(range_m / 0.004)`, 0 for no return (≤ 0 or NaN), saturating at 65535.
pub fn encode_range_u16(range_m: f32) -> u16 {
    if range_m.is_nan() || range_m <= 0.0 {
        return 0;
    }
    let v = (range_m / RANGE_U16_M).round();
    // A positive range never encodes as "no return".
    v.clamp(1.0, 65535.0) as u16
}

/// Metres of a 16-bit range value (0 = no return).
pub fn decode_range_u16(v: u16) -> f32 {
    v as f32 * RANGE_U16_M
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::calib::Calibration;

    fn cfg() -> RangeImageConfig {
        RangeImageConfig::new(Calibration::vlp16().ring_elevations_deg())
    }

    #[test]
    fn columns_left_to_right() {
        let c = cfg();
        assert_eq!(c.column(90.0), Some(0));
        assert_eq!(c.column(0.0), Some(450));
        assert_eq!(c.column(0.1), Some(449));
        assert_eq!(c.column(-90.0), Some(899));
        assert_eq!(c.column(-90.1), None);
        assert_eq!(c.column(180.0), None);
        assert_eq!(c.row(15), Some(0));
        assert_eq!(c.row(0), Some(15));
        assert_eq!(c.row(16), None);
    }

    #[test]
    fn fast_atan2_is_within_its_bound() {
        let mut worst = 0f64;
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..2_000_000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let x = ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 200.0;
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let y = ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 200.0;
            if let Some(a) = fast_atan2(y, x) {
                worst = worst.max((a - y.atan2(x)).abs());
            }
        }
        assert!(worst < 2.5e-8, "worst error {worst:e} rad");
        assert_eq!(fast_atan2(0.0, -1.0), None);
        assert_eq!(fast_atan2(1.0, 0.0), None);
    }

    #[test]
    fn point_column_equals_the_exact_column() {
        // Random points, points on every column edge (and one ulp either side), and the
        // axes, for several fields of view and mounting yaws.
        let configs = [
            (900usize, -90.0, 90.0, 0.0),
            (1800, -180.0, 180.0, 0.0),
            (512, -45.0, 45.0, 10.0),
            (900, -90.0, 90.0, -135.0),
            (7, -10.0, 100.0, 3.3),
        ];
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for (columns, lo, hi, yaw) in configs {
            let mut c = cfg();
            (c.columns, c.fov_min_deg, c.fov_max_deg, c.mounting_yaw_deg) = (columns, lo, hi, yaw);
            let exact = |x: f32, y: f32| c.column(c.vehicle_azimuth_deg(x, y));
            let mut pts: Vec<(f32, f32)> = Vec::new();
            for _ in 0..200_000 {
                let r = 0.5 + next() * 100.0;
                let th = (next() - 0.5) * std::f64::consts::TAU;
                pts.push(((r * th.cos()) as f32, (r * th.sin()) as f32));
            }
            for k in 0..=columns {
                let th = (hi - k as f64 * c.column_width_deg() - yaw).to_radians();
                for r in [1.0f64, 7.3, 55.0] {
                    let (x, y) = ((r * th.cos()) as f32, (r * th.sin()) as f32);
                    for (dx, dy) in [(0i32, 0i32), (1, 0), (-1, 0), (0, 1), (0, -1)] {
                        let nx = f32::from_bits((x.to_bits() as i32 + dx) as u32);
                        let ny = f32::from_bits((y.to_bits() as i32 + dy) as u32);
                        pts.push((nx, ny));
                    }
                }
            }
            pts.extend([
                (1.0, 0.0),
                (-1.0, 0.0),
                (0.0, 1.0),
                (0.0, -1.0),
                (-1.0, -0.0),
            ]);
            for (x, y) in pts {
                assert_eq!(
                    c.point_column(x, y),
                    exact(x, y),
                    "({x}, {y}) in {columns} cols {lo}..{hi} yaw {yaw}"
                );
            }
        }
    }

    #[test]
    fn imager_equals_add_points() {
        use crate::lidar::geometry::Geometry;
        // Points as the decoder makes them (table azimuths, with and without the VLP-16's
        // offsets), plus points whose azimuth field disagrees with their direction.
        for calib in [Calibration::vlp16(), Calibration::vlp16_without_offsets()] {
            let g = Geometry::new(&calib);
            for (columns, lo, hi, yaw) in [
                (900usize, -90.0, 90.0, 0.0),
                (1024, -180.0, 180.0, 0.0),
                (300, -30.0, 60.0, 7.5),
            ] {
                let mut c = RangeImageConfig::new(calib.ring_elevations_deg());
                (c.columns, c.fov_min_deg, c.fov_max_deg, c.mounting_yaw_deg) =
                    (columns, lo, hi, yaw);
                let imager = RangeImager::new(c.clone()).unwrap();
                let mut p = PointBuffer::default();
                use crate::lidar::packet::ReturnType::Strongest as S;
                for az in (0..36_000u16).step_by(1) {
                    let laser = (az % 16) as usize;
                    let l = &g.lasers[laser];
                    let d = 1.0 + (az % 97) as f32 * 0.37;
                    let (x, y, z) = g.point(l, d, az);
                    p.push(x, y, z, 7, l.ring, laser as u8, 0, az, d, S);
                    // A wrong azimuth field must not change the answer.
                    p.push(
                        x,
                        y,
                        z,
                        9,
                        l.ring,
                        laser as u8,
                        0,
                        (az + 1234) % 36_000,
                        d + 0.01,
                        S,
                    );
                }
                let want = RangeImage::from_points(&p, &c).unwrap();
                let got = imager.image(&p);
                assert_eq!(got, want, "{columns} cols {lo}..{hi} yaw {yaw}");
                assert!(got.range_m.iter().filter(|&&r| r > 0.0).count() > 1000);
            }
        }
    }

    #[test]
    fn mounting_yaw_shifts_columns() {
        let mut c = cfg();
        c.mounting_yaw_deg = 10.0;
        // A point straight ahead of the sensor is 10° left in the vehicle frame.
        assert_eq!(c.project(1.0, 0.0, 8), Some((7, 400)));
    }

    #[test]
    fn nearest_wins() {
        let c = cfg();
        let mut p = PointBuffer::default();
        use crate::lidar::packet::ReturnType::Strongest as S;
        p.push(10.0, 0.0, 0.0, 50, 8, 1, 0, 0, 10.0, S);
        p.push(5.0, 0.0, 0.0, 90, 8, 1, 0, 0, 5.0, S);
        p.push(20.0, 0.0, 0.0, 200, 8, 1, 0, 0, 20.0, S);
        let img = RangeImage::from_points(&p, &c).unwrap();
        let (row, col) = c.project(1.0, 0.0, 8).unwrap();
        assert_eq!(img.get(row, col), 5.0);
        assert_eq!(img.intensity[row * 900 + col], 90.0);
        let mut c2 = c.clone();
        c2.rule = CellRule::Strongest;
        assert_eq!(
            RangeImage::from_points(&p, &c2).unwrap().get(row, col),
            20.0
        );
    }

    #[test]
    fn u16_encoding() {
        assert_eq!(encode_range_u16(0.0), 0);
        assert_eq!(encode_range_u16(f32::NAN), 0);
        assert_eq!(encode_range_u16(0.001), 1);
        assert_eq!(encode_range_u16(10.0), 2500);
        assert_eq!(encode_range_u16(1000.0), 65535);
        assert!((decode_range_u16(2500) - 10.0).abs() < 1e-6);
    }

    #[test]
    fn bad_config() {
        let mut c = cfg();
        c.columns = 0;
        assert!(RangeImage::new(&c).is_err());
        let mut c = cfg();
        c.fov_min_deg = 10.0;
        c.fov_max_deg = 10.0;
        assert!(c.validate().is_err());
    }
}
