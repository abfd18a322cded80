//! Points: the structure-of-arrays buffer decoders append to, and polar → Cartesian.
//!
//! Frame: ROS sensor frame, x forward, y left, z up. With azimuth α clockwise from forward
//! (Velodyne's convention) and elevation ω, a laser with no offsets gives
//! `x = d·cosω·cosα`, `y = −d·cosω·sinα`, `z = d·sinω`. VeloView writes the same point as
//! `(x_vv, y_vv, z) = (−y, x, z)` (its x points right, y forward).
//!
//! Zero-range returns (distance count 0 = no echo) are always dropped; [`RangeFilter`]
//! keeps `min_m <= d <= max_m` on the corrected distance.

use crate::lidar::calib::{Calibration, OffsetModel};
use crate::lidar::packet::ReturnType;

/// Decoded points as parallel columns; one index is one point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointBuffer {
    /// Forward, metres.
    pub x: Vec<f32>,
    /// Left, metres.
    pub y: Vec<f32>,
    /// Up, metres.
    pub z: Vec<f32>,
    /// Calibrated reflectivity byte (0–255) as the sensor reports it.
    pub intensity: Vec<u8>,
    /// Ring: rank by elevation, 0 = lowest beam.
    pub ring: Vec<u16>,
    /// Laser id (channel within a firing, 0..lasers).
    pub laser: Vec<u8>,
    /// Firing time, ns since the Unix epoch on the caller's clock.
    pub time_ns: Vec<i64>,
    /// Interpolated firing azimuth, 0.01° clockwise from forward, before per-laser correction.
    pub azimuth: Vec<u16>,
    /// Corrected measured distance, metres.
    pub range_m: Vec<f32>,
    /// Which return this is.
    pub return_type: Vec<ReturnType>,
}

impl PointBuffer {
    /// An empty buffer with room for `n` points.
    pub fn with_capacity(n: usize) -> Self {
        let mut b = PointBuffer::default();
        b.reserve(n);
        b
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Makes room for `n` more points (the only place the buffer grows).
    pub fn reserve(&mut self, n: usize) {
        self.x.reserve(n);
        self.y.reserve(n);
        self.z.reserve(n);
        self.intensity.reserve(n);
        self.ring.reserve(n);
        self.laser.reserve(n);
        self.time_ns.reserve(n);
        self.azimuth.reserve(n);
        self.range_m.reserve(n);
        self.return_type.reserve(n);
    }

    /// Removes every point, keeping the allocation.
    pub fn clear(&mut self) {
        self.truncate(0);
    }

    /// Keeps the first `n` points.
    pub fn truncate(&mut self, n: usize) {
        self.x.truncate(n);
        self.y.truncate(n);
        self.z.truncate(n);
        self.intensity.truncate(n);
        self.ring.truncate(n);
        self.laser.truncate(n);
        self.time_ns.truncate(n);
        self.azimuth.truncate(n);
        self.range_m.truncate(n);
        self.return_type.truncate(n);
    }

    /// Appends points `from..` of `other`.
    pub fn extend_from(&mut self, other: &PointBuffer, from: usize) {
        self.extend_range(other, from, other.len());
    }

    /// Appends points `from..to` of `other`.
    pub fn extend_range(&mut self, other: &PointBuffer, from: usize, to: usize) {
        self.x.extend_from_slice(&other.x[from..to]);
        self.y.extend_from_slice(&other.y[from..to]);
        self.z.extend_from_slice(&other.z[from..to]);
        self.intensity.extend_from_slice(&other.intensity[from..to]);
        self.ring.extend_from_slice(&other.ring[from..to]);
        self.laser.extend_from_slice(&other.laser[from..to]);
        self.time_ns.extend_from_slice(&other.time_ns[from..to]);
        self.azimuth.extend_from_slice(&other.azimuth[from..to]);
        self.range_m.extend_from_slice(&other.range_m[from..to]);
        self.return_type
            .extend_from_slice(&other.return_type[from..to]);
    }

    /// Moves points `from..` into `dest` (appended) and drops them here.
    pub fn split_off_into(&mut self, from: usize, dest: &mut PointBuffer) {
        dest.extend_from(self, from);
        self.truncate(from);
    }

    /// One point at a time: tests only, the decoder appends a block at once.
    #[cfg(test)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn push(
        &mut self,
        x: f32,
        y: f32,
        z: f32,
        intensity: u8,
        ring: u16,
        laser: u8,
        time_ns: i64,
        azimuth: u16,
        range_m: f32,
        return_type: ReturnType,
    ) {
        self.x.push(x);
        self.y.push(y);
        self.z.push(z);
        self.intensity.push(intensity);
        self.ring.push(ring);
        self.laser.push(laser);
        self.time_ns.push(time_ns);
        self.azimuth.push(azimuth);
        self.range_m.push(range_m);
        self.return_type.push(return_type);
    }
}

/// Distance limits, applied to the corrected distance; both ends inclusive.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RangeFilter {
    /// Nearest kept distance, metres.
    pub min_m: f32,
    /// Farthest kept distance, metres.
    pub max_m: f32,
}

impl Default for RangeFilter {
    /// 0.3 m (inside the housing's near-field clutter) to 300 m (beyond any Velodyne).
    fn default() -> Self {
        RangeFilter {
            min_m: 0.3,
            max_m: 300.0,
        }
    }
}

/// Per-laser constants of the polar → Cartesian step, precomputed once per decoder.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LaserGeometry {
    pub cos_el: f32,
    pub sin_el: f32,
    /// Added to `d·cosω` (Full model: `−v·sinω`).
    pub xy_off: f32,
    /// Added to `d·sinω` (Full: `v·cosω`; ZOnly: `v`).
    pub z_off: f32,
    pub h_off: f32,
    pub cos_rot: f32,
    pub sin_rot: f32,
    pub dist_off: f32,
    pub ring: u16,
}

/// Everything the hot loop needs: laser constants and a sin/cos table per 0.01°.
#[derive(Debug, Clone)]
pub(crate) struct Geometry {
    pub lasers: Vec<LaserGeometry>,
    pub lsb: f32,
    pub cos_table: Vec<f32>,
    pub sin_table: Vec<f32>,
}

impl Geometry {
    pub fn new(cal: &Calibration) -> Self {
        let rings = cal.rings();
        let lasers = cal
            .lasers
            .iter()
            .zip(rings)
            .map(|(l, ring)| {
                let el = l.elevation_deg.to_radians();
                let rot = l.azimuth_offset_deg.to_radians();
                let v = l.vertical_offset_m;
                let (xy_off, z_off) = match cal.offset_model {
                    OffsetModel::Full => (-v * el.sin(), v * el.cos()),
                    OffsetModel::ZOnly => (0.0, v),
                };
                LaserGeometry {
                    cos_el: el.cos() as f32,
                    sin_el: el.sin() as f32,
                    xy_off: xy_off as f32,
                    z_off: z_off as f32,
                    h_off: l.horizontal_offset_m as f32,
                    cos_rot: rot.cos() as f32,
                    sin_rot: rot.sin() as f32,
                    dist_off: l.distance_offset_m as f32,
                    ring,
                }
            })
            .collect();
        let (cos_table, sin_table) = (0..36000)
            .map(|i| {
                let a = (i as f64 * 0.01).to_radians();
                (a.cos() as f32, a.sin() as f32)
            })
            .unzip();
        Geometry {
            lasers,
            lsb: cal.distance_lsb_m as f32,
            cos_table,
            sin_table,
        }
    }

    /// Cartesian point of `laser` at corrected distance `d` and firing azimuth `az` (0.01°).
    #[inline(always)]
    pub fn point(&self, l: &LaserGeometry, d: f32, az: u16) -> (f32, f32, f32) {
        let (ca, sa) = (self.cos_table[az as usize], self.sin_table[az as usize]);
        // cos/sin of (α − rot) by the angle-difference identities: no trig per point.
        let c = ca * l.cos_rot + sa * l.sin_rot;
        let s = sa * l.cos_rot - ca * l.sin_rot;
        let xy = d * l.cos_el + l.xy_off;
        let x = xy * c + l.h_off * s;
        let y = -xy * s + l.h_off * c;
        let z = d * l.sin_el + l.z_off;
        (x, y, z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn azimuth_is_clockwise_from_forward() {
        let g = Geometry::new(&Calibration::vlp16_without_offsets());
        let l = g.lasers[1]; // +1°
        let (x, y, _) = g.point(&l, 10.0, 0);
        assert!(x > 9.9 && y.abs() < 1e-5);
        let (x, y, _) = g.point(&l, 10.0, 9000); // 90° clockwise = right = −y
        assert!(x.abs() < 1e-4 && y < -9.9);
    }

    #[test]
    fn offsets_models() {
        let mut c = Calibration::vlp16();
        let g = Geometry::new(&c);
        let (_, _, z) = g.point(&g.lasers[0], 10.0, 0);
        let expect = 10.0 * (-15f32).to_radians().sin() + 0.04191 * 15f32.to_radians().tan();
        assert!((z - expect).abs() < 1e-5);
        c.offset_model = OffsetModel::Full;
        let g = Geometry::new(&c);
        let (x, _, _) = g.point(&g.lasers[0], 10.0, 0);
        let v = c.lasers[0].vertical_offset_m as f32;
        let expect = 10.0 * 15f32.to_radians().cos() - v * (-15f32).to_radians().sin();
        assert!((x - expect).abs() < 1e-5);
    }

    #[test]
    fn buffer_split() {
        let mut a = PointBuffer::default();
        for i in 0..5 {
            a.push(i as f32, 0., 0., 0, 0, 0, i, 0, 1., ReturnType::Strongest);
        }
        let mut b = PointBuffer::default();
        a.split_off_into(3, &mut b);
        assert_eq!(a.len(), 3);
        assert_eq!(b.x, vec![3.0, 4.0]);
        assert_eq!(b.time_ns, vec![3, 4]);
    }
}
