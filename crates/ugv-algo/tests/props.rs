//! Property tests: range-image round trips, azimuth interpolation, hour rollover, and the
//! decoder never panicking on arbitrary bytes.

mod common;

use proptest::prelude::*;
use ugv_algo::lidar::packet::DecoderOptions;
use ugv_algo::lidar::time::{resolve_nearest_hour, ClockResolver, HOUR_NS};
use ugv_algo::lidar::{
    AzimuthInterpolation, Calibration, Model, PacketDecoder, PointBuffer, RangeImageConfig,
};

/// VLP-16 with each interpolation rule, then HDL-32E and VLP-32C; built once (each holds a
/// 36000-entry trig table).
fn decoders() -> &'static [PacketDecoder] {
    static D: std::sync::OnceLock<Vec<PacketDecoder>> = std::sync::OnceLock::new();
    D.get_or_init(|| {
        let mut v: Vec<PacketDecoder> = [
            AzimuthInterpolation::NextBlock,
            AzimuthInterpolation::PacketRate,
            AzimuthInterpolation::Nebula,
        ]
        .into_iter()
        .map(|interpolation| {
            let opts = DecoderOptions {
                interpolation,
                ..DecoderOptions::default()
            };
            PacketDecoder::new(Model::Vlp16, Calibration::vlp16(), opts).unwrap()
        })
        .collect();
        v.push(PacketDecoder::builtin(Model::Hdl32e));
        v.push(PacketDecoder::builtin(Model::Vlp32c));
        v
    })
}

fn image_cfg(columns: usize, fov: (f64, f64), yaw: f64) -> RangeImageConfig {
    RangeImageConfig {
        columns,
        fov_min_deg: fov.0,
        fov_max_deg: fov.1,
        mounting_yaw_deg: yaw,
        ..RangeImageConfig::new(Calibration::vlp16().ring_elevations_deg())
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// project → unproject → project lands in the same cell, and the unprojected point is
    /// within half a cell of the original direction.
    #[test]
    fn range_image_round_trip(
        ring in 0u16..16,
        theta_frac in 0.0f64..1.0,
        range in 0.5f32..120.0,
        columns in 16usize..2000,
        fov_min in -180.0f64..0.0,
        fov_width in 10.0f64..360.0,
        yaw in -30.0f64..30.0,
    ) {
        let cfg = image_cfg(columns, (fov_min, fov_min + fov_width), yaw);
        let el = cfg.ring_elevations_deg[ring as usize].to_radians();
        // A vehicle azimuth inside the field of view, expressed in the sensor frame.
        let theta = fov_min + theta_frac * fov_width * 0.999_999;
        let s = (theta - yaw).to_radians();
        let r = range as f64;
        let (x, y, z) = ((r * el.cos() * s.cos()) as f32, (r * el.cos() * s.sin()) as f32, (r * el.sin()) as f32);
        let (row, col) = cfg.project(x, y, ring).expect("inside the image");
        prop_assert_eq!(row, 15 - ring as usize);
        let (x2, y2, z2) = cfg.unproject(row, col, range).unwrap();
        prop_assert_eq!(cfg.project(x2, y2, ring), Some((row, col)));
        let dtheta = (cfg.vehicle_azimuth_deg(x2, y2) - cfg.vehicle_azimuth_deg(x, y) + 540.0).rem_euclid(360.0) - 180.0;
        prop_assert!(dtheta.abs() <= cfg.column_width_deg() / 2.0 + 1e-3, "dθ {dtheta} width {}", cfg.column_width_deg());
        prop_assert!((z2 - z).abs() < 1e-3 * range.max(1.0));
    }

    /// Within a firing block the interpolated azimuths never go backwards (unwrapped), for
    /// every interpolation rule, single and dual return, across the 36000 wrap.
    #[test]
    fn azimuth_monotonic_within_block(
        az0 in 0u16..36000,
        step in 0u16..120,
        dual in any::<bool>(),
        rule in 0usize..3,
    ) {
        let dec = &decoders()[rule];
        let p = common::synth_packet(az0, step, 5000, 0, if dual { 0x39 } else { 0x37 });
        let mut out = PointBuffer::default();
        let info = dec.decode(0, &p, 0, &mut out).unwrap();
        for g in 0..info.groups {
            let (s, e) = (info.group_start[g], info.group_start[g + 1]);
            let base = out.azimuth[s];
            let rel: Vec<u32> = out.azimuth[s..e]
                .iter()
                .map(|&a| (36000 + a as u32 - base as u32) % 36000)
                .collect();
            // Single return: firing order. Dual: each of the two blocks in firing order.
            let half = if dual { rel.len() / 2 } else { rel.len() };
            for part in [&rel[..half], &rel[half..]] {
                prop_assert!(part.windows(2).all(|w| w[0] <= w[1]), "group {g}: {part:?}");
                // Never more than one block step ahead of the block azimuth.
                prop_assert!(part.iter().all(|&r| r <= step as u32 + 1), "group {g}: {part:?}");
            }
        }
    }

    /// The hour is resolved correctly at every minute of the hour, host ahead or behind.
    #[test]
    fn hour_rollover_every_minute(
        hour in 400_000i64..500_000,
        minute in 0i64..60,
        second_us in 0i64..60_000_000,
        host_minus_device_ms in -600_000i64..600_000,
    ) {
        let truth_ns = hour * HOUR_NS + minute * 60_000_000_000 + second_us * 1000;
        let device_us = (truth_ns.rem_euclid(HOUR_NS) / 1000) as u32;
        let host = truth_ns + host_minus_device_ms * 1_000_000;
        prop_assert_eq!(resolve_nearest_hour(device_us, host), truth_ns);
    }
}

/// The same at every minute exhaustively, including the packets right around the top of the
/// hour, and continuity without host time across the rollover.
#[test]
fn hour_rollover_each_minute_exhaustive() {
    let h = 474_000 * HOUR_NS;
    for minute in 0..60i64 {
        for delta_s in [-1799i64, -60, -1, 0, 1, 60, 1799] {
            let truth = h + minute * 60_000_000_000 + 123_456_000;
            let dev = (truth.rem_euclid(HOUR_NS) / 1000) as u32;
            assert_eq!(
                resolve_nearest_hour(dev, truth + delta_s * 1_000_000_000),
                truth
            );
        }
    }
    let mut r = ClockResolver::new();
    let mut last = i64::MIN;
    for k in 0..10_000i64 {
        // 1327 µs steps through a top of the hour.
        let truth = h - 5_000_000_000 + k * 1_327_104;
        let t = r.resolve((truth.rem_euclid(HOUR_NS) / 1000) as u32, None);
        assert!(t > last);
        last = t;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Arbitrary bytes and corrupted packets are errors, never panics.
    #[test]
    fn decoder_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..1300), flip in 0usize..1206, val in any::<u8>()) {
        let dec = &decoders()[0];
        let mut out = PointBuffer::default();
        let _ = dec.decode(0, &bytes, 0, &mut out);
        let mut p = common::synth_packet(35_950, 40, 5000, 3_599_999_000, 0x39);
        p[flip] = val;
        let _ = dec.decode(0, &p, 0, &mut out);
        for d in &decoders()[1..] {
            let _ = d.decode(0, &p, 0, &mut out);
        }
        for d in &decoders()[3..] {
            let _ = d.decode(0, &bytes, 0, &mut out);
        }
    }
}
