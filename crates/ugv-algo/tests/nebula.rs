//! nebula's decoded ground truth for its dual-return VLP-16 bag: the 4th VelodyneScan with
//! `VLP16.yaml` must match `1673400472138016708.pcd` (14831 points) within 1 mm, return
//! types included. nebula's test config: dual return, min_range 0.3, max_range 300,
//! cloud_min_angle 0, cloud_max_angle 359, scan_phase 0.
//!
//! How nebula builds that cloud, reproduced here: packets are decoded in stream order and the
//! cloud runs from one azimuth wrap to the next (scan_phase 0 = our cut at 0° with block
//! granularity, which starts it in the 3rd message's last packet), keeping firings with
//! azimuth ≤ 359.00° (cloud_max_angle) and leaving the firings of the last block that passed
//! 0° to the next cloud (nebula cuts per point). Its VLP-16 decoder interpolates azimuths its own way
//! ([`AzimuthInterpolation::Nebula`]); with our default interpolation the points that
//! nebula does not interpolate differ, all others agree within 1 mm (checked below too).

mod common;

use std::collections::HashSet;

use ugv_algo::lidar::packet::DecoderOptions;
use ugv_algo::lidar::time::HOUR_NS;
use ugv_algo::lidar::{
    AzimuthInterpolation, Calibration, CutGranularity, Model, PacketDecoder, RangeFilter,
    ReturnType, Scan, ScanAssembler, ScanConfig, TimeBase,
};

struct PcdPoint {
    xyz: [f32; 3],
    intensity: u8,
    return_type: u8,
    channel: u16,
    azimuth: f32,
    distance: f32,
    time_stamp: u32,
}

/// Binary PCD v0.7 with nebula's fields (PROVENANCE §3).
fn read_pcd(bytes: &[u8]) -> Vec<PcdPoint> {
    let marker = b"DATA binary\n";
    let at = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .expect("binary PCD")
        + marker.len();
    let header = std::str::from_utf8(&bytes[..at]).unwrap();
    assert!(header.contains(
        "FIELDS x y z intensity return_type channel azimuth elevation distance time_stamp"
    ));
    assert!(header.contains("SIZE 4 4 4 1 1 2 4 4 4 4"));
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("POINTS "))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let body = &bytes[at..];
    assert_eq!(body.len(), n * 32);
    let f = |r: &[u8], o: usize| f32::from_le_bytes(r[o..o + 4].try_into().unwrap());
    body.chunks_exact(32)
        .map(|r| PcdPoint {
            xyz: [f(r, 0), f(r, 4), f(r, 8)],
            intensity: r[12],
            return_type: r[13],
            channel: u16::from_le_bytes([r[14], r[15]]),
            azimuth: f(r, 16),
            distance: f(r, 24),
            time_stamp: u32::from_le_bytes(r[28..32].try_into().unwrap()),
        })
        .collect()
}

/// nebula's cloud for the last message: the last scan that ends at a cut, cloud_max_angle
/// applied.
fn nebula_cloud(
    msgs: &[Vec<(i64, Vec<u8>)>],
    cal: &Calibration,
    interpolation: AzimuthInterpolation,
) -> (Scan, Vec<usize>) {
    let opts = DecoderOptions {
        range: RangeFilter {
            min_m: 0.3,
            max_m: 300.0,
        },
        azimuths_only: false,
        interpolation,
    };
    let dec = PacketDecoder::new(Model::Vlp16, cal.clone(), opts).unwrap();
    let cfg = ScanConfig {
        cut_angle_deg: 0.0,
        granularity: CutGranularity::Block,
        time_base: TimeBase::Device,
        ..ScanConfig::default()
    };
    let mut asm = ScanAssembler::new(dec, cfg).unwrap();
    let mut scans = Vec::new();
    for (stamp, data) in msgs.iter().flatten() {
        asm.push(data, Some(*stamp)).unwrap();
        scans.extend(std::iter::from_fn(|| asm.pop()));
    }
    scans.extend(std::iter::from_fn(|| asm.finish()));
    let last_cut = scans.iter().rposition(|s| !s.meta.partial_end).unwrap();
    let scan = scans.swap_remove(last_cut);
    let mut keep: Vec<usize> = (0..scan.points.len())
        .filter(|&i| scan.points.azimuth[i] <= 35_900)
        .collect();
    // nebula cuts at the point level: firings of the last block that already passed 0° go
    // to the next cloud (its get_pointcloud pops trailing points below 2°).
    while keep.last().is_some_and(|&i| scan.points.azimuth[i] < 200) {
        keep.pop();
    }
    (scan, keep)
}

#[test]
fn nebula_vlp16_dual_ground_truth() {
    let base = "nebula_velodyne/vlp16";
    let (Some(bag), Some(pcd), Some(yaml)) = (
        common::fixture_or_shared(
            &format!("rosbag2/{base}/1673400471837873222"),
            &format!("ros2-bag/{base}/1673400471837873222"),
        ),
        common::fixture_or_shared(
            &format!("rosbag2/{base}/1673400472138016708.pcd"),
            &format!("ros2-bag/{base}/1673400472138016708.pcd"),
        ),
        common::fixture_or_shared(
            &format!("rosbag2/{base}/VLP16.yaml"),
            &format!("ros2-bag/{base}/VLP16.yaml"),
        ),
    ) else {
        common::skip("nebula VLP-16 fixtures are absent");
        return;
    };
    let truth = read_pcd(&std::fs::read(pcd).unwrap());
    assert_eq!(truth.len(), 14831);
    let cal = Calibration::from_ros_yaml(&std::fs::read_to_string(yaml).unwrap()).unwrap();
    let msgs = common::read_velodyne_scans(&bag);
    assert_eq!(msgs.len(), 4);
    assert_eq!(msgs[3].len(), 150);
    assert!(msgs
        .iter()
        .flatten()
        .all(|(_, d)| d[1204] == 0x39 && d[1205] == 0x22));

    let (scan, keep) = nebula_cloud(&msgs, &cal, AzimuthInterpolation::Nebula);
    assert!(!scan.meta.partial_start && !scan.meta.partial_end);
    let p = &scan.points;
    assert_eq!(keep.len(), truth.len());
    let mut packets: Vec<(i64, &[u8])> = msgs
        .iter()
        .flatten()
        .map(|(_, d)| {
            let dev = u32::from_le_bytes(d[1200..1204].try_into().unwrap()) as i64 * 1000;
            (dev, &d[..])
        })
        .collect();
    packets.sort_by_key(|&(t, _)| t);
    let mut max_mm = 0f64;
    let mut max_t_ns = 0i64;
    let mut seen = HashSet::new();
    let mut blocks = Vec::with_capacity(keep.len());
    for (k, (&i, t)) in keep.iter().zip(&truth).enumerate() {
        let err = (0..3)
            .map(|a| ([p.x[i], p.y[i], p.z[i]][a] as f64 - t.xyz[a] as f64).abs())
            .fold(0.0, f64::max);
        max_mm = max_mm.max(err * 1000.0);
        assert!(err < 1e-3, "point {k}: {err} m");
        assert_eq!(p.intensity[i], t.intensity, "point {k}");
        assert_eq!(p.ring[i], t.channel, "point {k}");
        assert_eq!(p.return_type[i].nebula_code(), t.return_type, "point {k}");
        assert!((p.range_m[i] - t.distance).abs() < 1e-6, "point {k}");
        let az = (p.azimuth[i] as f64 * 0.01).to_radians();
        assert!(
            (az - t.azimuth as f64).abs() < 1e-6,
            "point {k}: {az} vs {}",
            t.azimuth
        );
        // nebula's time_stamp is relative to the packet's stamp and uses its single-return
        // timing table for dual packets: (2·block + sequence)·55.296 + laser·2.304 µs. Our
        // times are the packet's device time plus the firing offset; the strongest block of
        // a pair repeats its firing's time, or is alone when the last return is empty.
        let t_hour = p.time_ns[i].rem_euclid(HOUR_NS);
        let at = packets.partition_point(|&(d, _)| d <= t_hour) - 1;
        let (dev, raw) = packets[at];
        let off = t_hour - dev;
        let (g, r) = (off / 110_592, off % 110_592);
        let (seq, laser) = (r / 55_296, (r % 55_296) / 2_304);
        let ch = (seq * 16 + laser) as usize;
        let o = (2 * g as usize) * 100 + 4 + ch * 3;
        let last_raw = u16::from_le_bytes([raw[o], raw[o + 1]]);
        let from_last_block = seen.insert(p.time_ns[i]) && last_raw as f32 * 0.002 == p.range_m[i];
        let block = 2 * g + i64::from(!from_last_block);
        blocks.push(block);
        let nebula_ns = (2 * block + seq) * 55_296 + laser * 2_304;
        let dt = (t.time_stamp as i64 - nebula_ns).abs();
        max_t_ns = max_t_ns.max(dt);
        // nebula's stamps are epoch seconds in f64 (238 ns steps).
        assert!(dt <= 300, "point {k}: time {} vs {nebula_ns}", t.time_stamp);
    }
    eprintln!(
        "nebula: {} points, max |xyz error| {max_mm:.4} mm, max |time error| {max_t_ns} ns",
        keep.len()
    );

    // Return types as nebula counts them: 6 identical, 4/5/9/10 the two halves of a pair.
    let count = |c: u8| {
        keep.iter()
            .filter(|&&i| p.return_type[i].nebula_code() == c)
            .count()
    };
    assert_eq!(
        [count(4), count(5), count(6), count(9), count(10)],
        [99, 89, 14455, 89, 99]
    );
    assert_eq!(
        keep.iter()
            .filter(|&&i| p.return_type[i] == ReturnType::Identical)
            .count(),
        14455
    );

    // Our default interpolation: only the firings nebula leaves uninterpolated (the last
    // pair of each packet) or shifts (strongest blocks) differ; every other point agrees.
    let (own, own_keep) = nebula_cloud(&msgs, &cal, AzimuthInterpolation::NextBlock);
    let q = &own.points;
    let by_firing: std::collections::HashMap<(i64, u32), usize> = own_keep
        .iter()
        .map(|&i| ((q.time_ns[i], q.range_m[i].to_bits()), i))
        .collect();
    let (mut compared, mut worst) = (0, 0f32);
    for ((&i, t), &block) in keep.iter().zip(&truth).zip(&blocks) {
        if block % 2 == 1 || block >= 10 {
            continue;
        }
        let j = by_firing[&(p.time_ns[i], p.range_m[i].to_bits())];
        let err = (0..3)
            .map(|a| ([q.x[j], q.y[j], q.z[j]][a] - t.xyz[a]).abs())
            .fold(0.0, f32::max);
        worst = worst.max(err);
        compared += 1;
    }
    eprintln!(
        "nebula vs our default interpolation: {compared} interpolated last-return points, max |xyz error| {:.4} mm",
        worst * 1e3
    );
    assert!(worst < 1e-3, "{worst}");
    assert!(compared > 12_000, "{compared}");
}
