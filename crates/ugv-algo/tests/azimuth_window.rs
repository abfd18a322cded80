//! `PacketDecoder::restrict_to_azimuths` on real captures: the blocks it skips hold no point
//! of the window. Every scan keeps its metadata (counts, times, cuts), every point inside the
//! window is decoded exactly as without the restriction, and the range images are the same,
//! for windows of several widths and yaws, with and without per-laser azimuth corrections and
//! horizontal offsets, and for every interpolation rule.

mod common;

use ugv_algo::lidar::{
    AzimuthInterpolation, Calibration, CutGranularity, DecoderOptions, Model, PacketDecoder,
    PointBuffer, RangeFilter, RangeImageConfig, RangeImager, Scan, ScanAssembler, ScanConfig,
};

fn assemble(packets: &[common::Packet], dec: PacketDecoder, cut: CutGranularity) -> Vec<Scan> {
    let cfg = ScanConfig {
        cut_angle_deg: 180.0,
        granularity: cut,
        ..ScanConfig::default()
    };
    let mut asm = ScanAssembler::new(dec, cfg).unwrap();
    let mut scans = Vec::new();
    for p in packets {
        let _ = asm.push(&p.data, Some(p.host_ns));
        scans.extend(std::iter::from_fn(|| asm.pop()));
    }
    scans.extend(std::iter::from_fn(|| asm.finish()));
    scans
}

/// Indices of the points whose vehicle azimuth lies in `[lo, hi]` (the range image's rule).
fn inside(p: &PointBuffer, lo: f64, hi: f64, yaw: f64) -> Vec<usize> {
    (0..p.len())
        .filter(|&i| {
            let th = (p.y[i] as f64).atan2(p.x[i] as f64).to_degrees() + yaw;
            lo + (th - lo).rem_euclid(360.0) <= hi
        })
        .collect()
}

/// A VLP-16 calibration with the corrections the bound has to cover.
fn skewed() -> Calibration {
    let mut c = Calibration::vlp16();
    for (i, l) in c.lasers.iter_mut().enumerate() {
        l.azimuth_offset_deg = [-4.2, 1.4, 2.8, -1.4][i % 4];
        l.horizontal_offset_m = [0.0, 0.026, -0.026, 0.05][i % 4];
        l.distance_offset_m = 0.01 * (i % 3) as f64;
    }
    c.source = "test: skewed".into();
    c
}

#[test]
fn skipped_blocks_hold_no_point_of_the_window() {
    let windows = [
        (-90.0, 90.0, 0.0),
        (-90.0, 90.0, 35.0),
        (-30.0, 10.0, -120.0),
        (0.0, 0.2, 0.0),
        (170.0, 190.0, 0.0),
        (-179.0, 179.0, 0.0),
    ];
    let mut checked_points = 0usize;
    for file in ["velodyne_vlp16.pcap", "velodyne_example.pcap", "my.pcap"] {
        let (packets, _, _) = common::read_pcap(&common::fixture(&format!("pcap/{file}")));
        for (cal_name, cal) in [
            ("builtin", Calibration::builtin(Model::Vlp16)),
            ("skewed", skewed()),
        ] {
            for interp in [
                AzimuthInterpolation::NextBlock,
                AzimuthInterpolation::Nebula,
                AzimuthInterpolation::PacketRate,
            ] {
                let opts = DecoderOptions {
                    range: RangeFilter {
                        min_m: 0.3,
                        max_m: 250.0,
                    },
                    interpolation: interp,
                    azimuths_only: false,
                };
                let full_dec = PacketDecoder::new(Model::Vlp16, cal.clone(), opts).unwrap();
                let cut = if interp == AzimuthInterpolation::PacketRate {
                    CutGranularity::Packet
                } else {
                    CutGranularity::Block
                };
                let full = assemble(&packets, full_dec.clone(), cut);
                assert!(!full.is_empty());
                for &(lo, hi, yaw) in &windows {
                    let what =
                        format!("{file} {cal_name} {interp:?} window [{lo}, {hi}] yaw {yaw}");
                    let mut dec = full_dec.clone();
                    dec.restrict_to_azimuths(lo, hi, yaw);
                    let part = assemble(&packets, dec, cut);
                    assert_eq!(part.len(), full.len(), "{what}: scan count");
                    let (mut decoded, mut total) = (0usize, 0usize);
                    for (a, b) in full.iter().zip(&part) {
                        assert_eq!(a.meta, b.meta, "{what}: scan {} metadata", a.meta.index);
                        assert_eq!(a.meta.points, a.points.len());
                        let ia = inside(&a.points, lo, hi, yaw);
                        let ib = inside(&b.points, lo, hi, yaw);
                        assert_eq!(
                            ia.len(),
                            ib.len(),
                            "{what}: scan {} window points",
                            a.meta.index
                        );
                        for (&i, &j) in ia.iter().zip(&ib) {
                            let pa = (
                                a.points.x[i],
                                a.points.y[i],
                                a.points.z[i],
                                a.points.time_ns[i],
                            );
                            let pb = (
                                b.points.x[j],
                                b.points.y[j],
                                b.points.z[j],
                                b.points.time_ns[j],
                            );
                            assert_eq!(pa, pb, "{what}: scan {} point", a.meta.index);
                            assert_eq!(a.points.intensity[i], b.points.intensity[j]);
                            assert_eq!(a.points.ring[i], b.points.ring[j]);
                        }
                        checked_points += ia.len();
                        decoded += b.points.len();
                        total += a.points.len();
                    }
                    // The restriction has to save work where the window is narrow (my.pcap
                    // holds only short arcs of a turn, all of them in front).
                    if hi - lo <= 180.0 && file != "my.pcap" {
                        // Rounding to whole blocks, plus the corrections' spread (4.2° and
                        // atan(5 cm / 0.3 m) either side) for the skewed table.
                        let spread = if cal_name == "skewed" { 60.0 } else { 30.0 };
                        let share = (hi - lo + spread) / 360.0;
                        assert!(
                            (decoded as f64) < share * total as f64,
                            "{what}: decoded {decoded} of {total}"
                        );
                    }
                }
            }
        }
    }
    assert!(checked_points > 100_000, "{checked_points}");
}

#[test]
fn range_images_are_the_same() {
    let (packets, _, _) = common::read_pcap(&common::fixture("pcap/velodyne_vlp16.pcap"));
    let cal = skewed();
    let dec = PacketDecoder::new(Model::Vlp16, cal.clone(), DecoderOptions::default()).unwrap();
    for yaw in [0.0, 12.5, -90.0] {
        let mut c = RangeImageConfig::new(cal.ring_elevations_deg());
        c.mounting_yaw_deg = yaw;
        let imager = RangeImager::new(c).unwrap();
        let mut restricted = dec.clone();
        restricted.restrict_to_azimuths(-90.0, 90.0, yaw);
        let full = assemble(&packets, dec.clone(), CutGranularity::Driver);
        let part = assemble(&packets, restricted, CutGranularity::Driver);
        let mut filled = 0;
        for (a, b) in full.iter().zip(&part) {
            let (ia, ib) = (imager.image(&a.points), imager.image(&b.points));
            assert_eq!(ia, ib, "yaw {yaw} scan {}", a.meta.index);
            filled += ia.range_m.iter().filter(|&&r| r > 0.0).count();
        }
        assert!(filled > 5_000, "yaw {yaw}: {filled} cells");
    }
}

#[test]
fn a_calibration_without_a_bound_decodes_everything() {
    // An in-plane distance that can reach zero allows any azimuth: nothing is skipped.
    let mut cal = Calibration::vlp16_without_offsets();
    cal.lasers[3].horizontal_offset_m = 0.05;
    cal.lasers[3].distance_offset_m = -1.0;
    let opts = DecoderOptions {
        range: RangeFilter {
            min_m: 0.0,
            max_m: 200.0,
        },
        ..DecoderOptions::default()
    };
    let (packets, _, _) = common::read_pcap(&common::fixture("pcap/velodyne_vlp16.pcap"));
    let dec = PacketDecoder::new(Model::Vlp16, cal, opts).unwrap();
    let mut restricted = dec.clone();
    restricted.restrict_to_azimuths(-10.0, 10.0, 0.0);
    let full = assemble(&packets, dec, CutGranularity::Block);
    let part = assemble(&packets, restricted, CutGranularity::Block);
    assert_eq!(full, part);
}
