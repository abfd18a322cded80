//! VeloView's own expectations (`Testing/vlp-16.test`) for
//! `vlp-16-test-90deg-1-50-frames.pcap` with `VLP-16.xml`: frames split at the azimuth wrap.
//!
//! Coordinates: VeloView writes (x_vv, y_vv, z) with x_vv to the right and y_vv forward; ours
//! (ROS) are x forward, y left, so x_vv = −y and y_vv = x; z is the same.

mod common;

use ugv_algo::lidar::packet::DecoderOptions;
use ugv_algo::lidar::{
    detect_model, AzimuthInterpolation, Calibration, CutGranularity, Model, PacketDecoder,
    RangeFilter, Scan, ScanAssembler, ScanConfig,
};

struct Expect {
    frame_count: usize,
    counts: Vec<(usize, usize)>,
    values: Vec<(usize, usize, [f64; 3], u8)>,
}

/// Parses `vlp-16.test`: `frame_count N`, `frame F` / `point_count N`, and
/// `point_values id x y z intensity is_dual` rows.
fn parse_test(text: &str) -> Expect {
    let mut e = Expect {
        frame_count: 0,
        counts: vec![],
        values: vec![],
    };
    let mut frame = 0;
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        match f.first() {
            Some(&"frame_count") => e.frame_count = f[1].parse().unwrap(),
            Some(&"frame") => frame = f[1].parse().unwrap(),
            Some(&"point_count") => e.counts.push((frame, f[1].parse().unwrap())),
            Some(&"point_values") => e.values.push((
                frame,
                f[1].parse().unwrap(),
                [
                    f[2].parse().unwrap(),
                    f[3].parse().unwrap(),
                    f[4].parse().unwrap(),
                ],
                f[5].parse().unwrap(),
            )),
            _ => {}
        }
    }
    e
}

#[test]
fn veloview_vlp16_expectations() {
    let dir = "velodyne-pcap/veloview";
    let (Some(pcap), Some(xml), Some(test)) = (
        common::shared(&format!("{dir}/vlp-16-test-90deg-1-50-frames.pcap")),
        common::shared(&format!("{dir}/VLP-16.xml")),
        common::shared(&format!("{dir}/vlp-16.test")),
    ) else {
        common::skip("../shared/realdata/velodyne-pcap/veloview is absent");
        return;
    };
    let expect = parse_test(&std::fs::read_to_string(test).unwrap());
    let cal = Calibration::from_veloview_xml(&std::fs::read_to_string(xml).unwrap()).unwrap();
    assert_eq!(cal.lasers.len(), 16);
    assert!((cal.distance_lsb_m - 0.002).abs() < 1e-12);

    let (packets, _, _) = common::read_pcap(&pcap);
    assert_eq!(packets.len(), 1902);
    // Product byte 0x21 (early firmware): told apart from an HDL-32E by packet spacing.
    let det = detect_model(packets.iter().map(|p| &p.data[..])).unwrap();
    assert_eq!(det.model, Model::Vlp16, "{det:?}");
    assert_eq!(det.product_id, 0x21);
    let spacing = det.packet_spacing_us.unwrap();
    assert!((spacing - 1327.0).abs() < 2.0, "{spacing}");

    let opts = DecoderOptions {
        // VeloView drops only zero ranges.
        range: RangeFilter {
            min_m: 0.0,
            max_m: f32::MAX,
        },
        azimuths_only: false,
        interpolation: AzimuthInterpolation::NextBlock,
    };
    let dec = PacketDecoder::new(det.model, cal, opts).unwrap();
    let cfg = ScanConfig {
        cut_angle_deg: 0.0,
        granularity: CutGranularity::Block,
        ..ScanConfig::default()
    };
    let mut asm = ScanAssembler::new(dec, cfg).unwrap();
    let mut frames: Vec<Scan> = Vec::new();
    for p in &packets {
        asm.push(&p.data, Some(p.host_ns)).unwrap();
        frames.extend(std::iter::from_fn(|| asm.pop()));
    }
    frames.extend(std::iter::from_fn(|| asm.finish()));

    eprintln!(
        "VeloView: {} frames; counts {:?}",
        frames.len(),
        expect
            .counts
            .iter()
            .map(|&(f, _)| (f, frames[f].meta.points))
            .collect::<Vec<_>>()
    );
    assert_eq!(frames.len(), expect.frame_count);
    assert_eq!(expect.frame_count, 52);
    for &(f, n) in &expect.counts {
        assert_eq!(frames[f].meta.points, n, "frame {f}");
    }
    assert!(frames[0].meta.partial_start && frames[51].meta.partial_end);
    for f in &frames[1..51] {
        assert!(f.meta.complete, "frame {} {:?}", f.meta.index, f.meta);
        assert!(
            (f.meta.coverage_deg - 360.0).abs() < 1.0,
            "{}",
            f.meta.coverage_deg
        );
    }
    let mut max_err = 0f64;
    for &(f, id, [xv, yv, z], intensity) in &expect.values {
        let p = &frames[f].points;
        // VeloView (x right, y forward) from ours (x forward, y left).
        let ours = [-(p.y[id] as f64), p.x[id] as f64, p.z[id] as f64];
        for (o, e) in ours.iter().zip([xv, yv, z]) {
            max_err = max_err.max((o - e).abs());
            // The file prints 6 significant digits.
            assert!(
                (o - e).abs() < 1e-5 + e.abs() * 1e-6,
                "frame {f} point {id}: {ours:?} vs {xv} {yv} {z}"
            );
        }
        assert_eq!(p.intensity[id], intensity, "frame {f} point {id}");
    }
    assert_eq!(expect.values.len(), 2);
    eprintln!("VeloView point values: max |error| {max_err:.2e} m");
}
