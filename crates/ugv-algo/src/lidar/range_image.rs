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
        Some((
            self.row(ring)?,
            self.column(self.vehicle_azimuth_deg(x, y))?,
        ))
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
        let mut n = 0;
        for i in 0..p.len() {
            let r = p.range_m[i];
            if r.is_nan() || r <= 0.0 {
                continue;
            }
            let Some((row, col)) = cfg.project(p.x[i], p.y[i], p.ring[i]) else {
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
