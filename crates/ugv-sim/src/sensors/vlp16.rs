//! A VLP-16 spinning at 600 rpm: firings ray-cast through the scene at their exact times,
//! written as real 1206-byte data packets (12 blocks × 2 firing sequences × 16 lasers,
//! 2 mm distance units, µs-past-the-hour device stamps, strongest return, product 0x22) and
//! 512-byte position packets (GPRMC + PPS status) at 1 Hz.

use crate::rng::{hash3, unit};
use crate::scene::{Cylinder, Hit};
use crate::world::World;

/// Elevation of each laser in firing order (deg), from the VLP-16 manual.
pub const ELEVATIONS: [f64; 16] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];
/// Data packet length.
pub const PACKET_LEN: usize = 1206;
/// One firing sequence (µs).
pub const SEQUENCE_US: f64 = 55.296;
/// One laser slot within a sequence (µs).
pub const LASER_US: f64 = 2.304;
/// One block = two firing sequences (µs).
pub const BLOCK_US: f64 = 2.0 * SEQUENCE_US;
/// One packet = 12 blocks (ns).
pub const PACKET_NS: f64 = 12.0 * BLOCK_US * 1000.0;
/// Maximum range (m).
pub const MAX_RANGE: f64 = 100.0;
/// Minimum range reported (m).
pub const MIN_RANGE: f64 = 0.4;

/// Ring (rank by elevation, 0 = lowest) of laser `j`.
pub fn ring_of(j: usize) -> u16 {
    if j % 2 == 0 {
        (j / 2) as u16
    } else {
        (8 + j / 2) as u16
    }
}

/// The LiDAR's clocks and spin.
#[derive(Debug, Clone, Copy)]
pub struct LidarClock {
    /// Drive start on the true (and host) clock, ns since the epoch.
    pub start_ns: i64,
    /// Device clock minus true time at the start (s): 0 with GPS, minutes free-running.
    pub device_offset_s: f64,
    /// Device clock drift (parts per million).
    pub drift_ppm: f64,
    /// Rotation rate (Hz).
    pub rate_hz: f64,
    /// Azimuth at the drive start (deg).
    pub azimuth0_deg: f64,
}

impl LidarClock {
    /// Device time (µs past the top of the hour) at drive time `t` (s).
    pub fn device_us_past_hour(&self, t: f64) -> u32 {
        let dev_ns = self.device_ns(t);
        (dev_ns.rem_euclid(3_600_000_000_000) / 1000) as u32
    }

    /// Device time (ns since the epoch, device clock) at drive time `t`.
    pub fn device_ns(&self, t: f64) -> i64 {
        let dev = t * (1.0 + self.drift_ppm * 1e-6) + self.device_offset_s;
        self.start_ns + (dev * 1e9).round() as i64
    }

    /// Azimuth (deg, [0, 360)) at drive time `t`.
    pub fn azimuth(&self, t: f64) -> f64 {
        (self.azimuth0_deg + 360.0 * self.rate_hz * t).rem_euclid(360.0)
    }
}

/// One simulated return, kept as the ray-cast truth for checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthPoint {
    /// Packet index in the drive.
    pub packet: u64,
    /// Laser (firing order).
    pub laser: u8,
    /// Device time of the firing (µs past the hour, fractional).
    pub device_us: f64,
    /// Firing azimuth (deg).
    pub azimuth_deg: f64,
    /// Ray-cast range before quantisation and noise (m).
    pub range_m: f64,
}

/// Sensor pose (map frame) at a time: position, height, yaw, roll, pitch.
pub type PoseFn<'a> = dyn Fn(f64) -> ([f64; 3], f64, f64, f64) + Sync + 'a;

/// Builds data packet `index` (first firing at drive time `t0`), appending truth if asked.
#[allow(clippy::too_many_arguments)]
pub fn data_packet(
    world: &World,
    clock: &LidarClock,
    index: u64,
    t0: f64,
    pose: &PoseFn,
    people: &[Cylinder],
    seed: u64,
    out: &mut [u8; PACKET_LEN],
    truth: Option<&mut Vec<TruthPoint>>,
) {
    let mut truth = truth;
    let mut hits: Vec<Hit> = Vec::with_capacity(8);
    let tan_up = (ELEVATIONS[15] + 6.0).to_radians().tan();
    let ceiling = world.scene.ceiling;
    for b in 0..12 {
        let tb = t0 + b as f64 * BLOCK_US * 1e-6;
        let az_block = clock.azimuth(tb);
        let az_units = ((az_block * 100.0).round() as u32 % 36000) as u16;
        let o = b * 100;
        out[o] = 0xFF;
        out[o + 1] = 0xEE;
        out[o + 2..o + 4].copy_from_slice(&az_units.to_le_bytes());
        for s in 0..2 {
            // One horizontal cast per firing sequence, at its middle laser's azimuth and pose;
            // lasers within a sequence are 0.13° apart, below the beam divergence.
            let ts_mid = tb + (s as f64 * SEQUENCE_US + 7.5 * LASER_US) * 1e-6;
            let (p, yaw, roll, pitch) = pose(ts_mid);
            let az = clock.azimuth(ts_mid).to_radians();
            // Velodyne azimuth is clockwise from forward; map heading is counter-clockwise.
            let heading = yaw - az;
            let d = [heading.cos(), heading.sin()];
            let z0 = p[2];
            world.scene.cast(
                [p[0], p[1]],
                d,
                MAX_RANGE,
                people,
                8,
                |h| h.lo <= 0.0 && h.hi >= z0 + h.t * tan_up,
                &mut hits,
            );
            // Tilt of the sensor seen along this azimuth (small-angle): pitch forward, roll sideways.
            let tilt = -pitch * az.cos() + roll * az.sin();
            for (j, el_deg) in ELEVATIONS.iter().enumerate() {
                let el = el_deg.to_radians();
                let el_world = el + tilt;
                let tan_e = el_world.tan();
                let cos_e = el_world.cos();
                let mut range = 0.0;
                let mut refl = 0u8;
                for h in &hits {
                    let z = z0 + h.t * tan_e;
                    if z < 0.0 || ceiling.is_some_and(|c| z > c) {
                        break;
                    }
                    if z >= h.lo && z <= h.hi {
                        range = h.t / cos_e;
                        refl = h.mat.reflectivity();
                        break;
                    }
                }
                if range == 0.0 {
                    // Ground in the vehicle's frame (locally planar terrain), or the ceiling.
                    let tan_v = el.tan();
                    if tan_v < 0.0 {
                        let t = z0 / -tan_v;
                        range = t / el.cos();
                        refl = 35;
                    } else if let Some(c) = ceiling {
                        let t = (c - z0) / tan_e.max(1e-9);
                        range = t / cos_e;
                        refl = 70;
                    }
                }
                let hsh = hash3(seed, index, (b * 32 + s * 16 + j) as u64, 77);
                let dropout = unit(hsh) < 0.002;
                let mut units = 0u16;
                if !dropout && (MIN_RANGE..=MAX_RANGE).contains(&range) {
                    // ±3 mm uniform noise, then 2 mm units: within 4 mm of the ray-cast truth.
                    let noisy = range + (unit(hsh >> 8) - 0.5) * 0.006;
                    units = (noisy / 0.002).round().clamp(1.0, 65535.0) as u16;
                    let r = refl as f64
                        * (0.85 + 0.3 * unit(hsh >> 20))
                        * (1.0 - 0.004 * range).max(0.3);
                    refl = r.clamp(1.0, 255.0) as u8;
                    if let Some(tr) = truth.as_deref_mut() {
                        let tf = tb + (s as f64 * SEQUENCE_US + j as f64 * LASER_US) * 1e-6;
                        let dev_ns = clock.device_ns(tf);
                        tr.push(TruthPoint {
                            packet: index,
                            laser: j as u8,
                            device_us: (dev_ns.rem_euclid(3_600_000_000_000)) as f64 / 1000.0,
                            azimuth_deg: clock.azimuth(tf),
                            range_m: range,
                        });
                    }
                } else {
                    refl = 0;
                }
                let k = o + 4 + (s * 16 + j) * 3;
                out[k..k + 2].copy_from_slice(&units.to_le_bytes());
                out[k + 2] = refl;
            }
        }
    }
    out[1200..1204].copy_from_slice(&clock.device_us_past_hour(t0).to_le_bytes());
    out[1204] = 0x37;
    out[1205] = 0x22;
}

/// A 512-byte position packet at drive time `t`: device stamp, PPS status and, with GPS,
/// a GPRMC sentence for the true time.
pub fn position_packet(
    clock: &LidarClock,
    t: f64,
    gps: bool,
    true_ns: i64,
    lat: f64,
    lon: f64,
) -> [u8; 512] {
    let mut p = [0u8; 512];
    p[198..202].copy_from_slice(&clock.device_us_past_hour(t).to_le_bytes());
    if gps {
        p[202] = 2; // PPS locked
        let secs = true_ns.div_euclid(1_000_000_000);
        let (days, sod) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
        let (y, m, d) = civil_from_days(days);
        let lat_d = lat.abs().floor();
        let lon_d = lon.abs().floor();
        let body = format!(
            "GPRMC,{:02}{:02}{:02},A,{:02}{:07.4},{},{:03}{:07.4},{},000.0,000.0,{:02}{:02}{:02},,,A",
            sod / 3600,
            (sod / 60) % 60,
            sod % 60,
            lat_d as i64,
            (lat.abs() - lat_d) * 60.0,
            if lat >= 0.0 { 'N' } else { 'S' },
            lon_d as i64,
            (lon.abs() - lon_d) * 60.0,
            if lon >= 0.0 { 'E' } else { 'W' },
            d,
            m,
            y % 100
        );
        let cs = body.bytes().fold(0u8, |a, b| a ^ b);
        let s = format!("${body}*{cs:02X}\r\n");
        p[206..206 + s.len()].copy_from_slice(s.as_bytes());
    }
    p
}

/// Proleptic Gregorian date of a day count since 1970-01-01 (Howard Hinnant's algorithm).
pub fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_844), (2024, 5, 1));
    }

    #[test]
    fn rings_rank_elevations() {
        let mut by_ring = [0.0; 16];
        for j in 0..16 {
            by_ring[ring_of(j) as usize] = ELEVATIONS[j];
        }
        assert!(by_ring.windows(2).all(|w| w[0] < w[1]));
    }
}
