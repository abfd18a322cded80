//! Host − device clock envelope ([`ugv_algo::lidar::ClockStats`]) on real captures: the
//! fixtures (`my.pcap` with its two ~156 ms holes, rust-lidar-utils' VLP-16 samples) and,
//! when present, VeloView's sample and the HDL-32E capture from `../shared/realdata`.

mod common;

use std::path::Path;

use ugv_algo::lidar::{ClockSummary, Model, PacketDecoder, ScanAssembler, ScanConfig};

fn clock(path: &Path, model: Model) -> ClockSummary {
    let (data, _, _) = common::read_pcap(path);
    let mut asm = ScanAssembler::new(PacketDecoder::builtin(model), ScanConfig::default()).unwrap();
    for p in &data {
        asm.push(&p.data, Some(p.host_ns)).unwrap();
        while asm.pop().is_some() {}
    }
    let c = asm.clock_summary().unwrap();
    eprintln!(
        "{}: {} samples over {:.3} s, offset {:.3} ms, drift {:.1} ppm (95 % {}), jitter p50/p90/p99 {:.0}/{:.0}/{:.0} µs, {} bins of {} ms, {} repeated host stamps",
        path.file_name().unwrap().to_string_lossy(),
        c.samples,
        c.span_s,
        c.offset_ns * 1e-6,
        c.drift_ppm,
        c.drift_ci95_ppm
            .map_or("n/a".into(), |(lo, hi)| format!("{lo:.1}..{hi:.1}")),
        c.jitter_p50_ns * 1e-3,
        c.jitter_p90_ns * 1e-3,
        c.jitter_p99_ns * 1e-3,
        c.envelope_bins,
        c.bin_width_ms,
        c.host_repeats
    );
    c
}

#[test]
fn my_pcap_drift_ignores_the_holes() {
    let c = clock(&common::fixture("pcap/my.pcap"), Model::Vlp16);
    assert_eq!(c.samples, 41);
    // The least-squares fit said −124,495 ppm: two packets arrive ~156 ms late.
    assert!(c.drift_ppm.abs() < 1000.0, "{c:?}");
    let (lo, hi) = c.drift_ci95_ppm.unwrap();
    assert!(
        lo < c.drift_ppm && c.drift_ppm < hi && lo < 0.0 && hi > 0.0,
        "{c:?}"
    );
    // The envelope runs along the packets that were not late: 9 µs median residual, while
    // the two late ones sit ~156 ms above it.
    assert!(c.jitter_p50_ns < 50_000.0, "{c:?}");
    assert!(c.jitter_p99_ns > 150e6, "{c:?}");
    // Within tens of µs of the least-delayed packet (the line is evaluated at the first
    // packet, 0.36 s before the last).
    let above_min = c.offset_ns - c.min_offset_ns as f64;
    assert!(above_min.abs() < 30e3, "{c:?}");
    assert_eq!(c.host_repeats, 0);
}

/// Sanity of a summary from any capture.
fn plausible(c: &ClockSummary) {
    assert!(c.drift_ppm.is_finite() && c.offset_ns.is_finite(), "{c:?}");
    if let Some((lo, hi)) = c.drift_ci95_ppm {
        assert!(lo <= c.drift_ppm && c.drift_ppm <= hi, "{c:?}");
    }
    assert!(c.jitter_p50_ns <= c.jitter_p90_ns && c.jitter_p90_ns <= c.jitter_p99_ns);
    assert!(c.offset_ns <= c.max_offset_ns as f64, "{c:?}");
}

#[test]
fn other_captures() {
    // 0.11 s each: too short to pin drift down (the 95 % intervals span hundreds to
    // thousands of ppm); the summaries must still be sane.
    let c = clock(&common::fixture("pcap/velodyne_vlp16.pcap"), Model::Vlp16);
    plausible(&c);
    assert_eq!(c.host_repeats, 0);
    // Captured with a ~15.6 ms host clock: most stamps repeat.
    let c = clock(&common::fixture("pcap/velodyne_example.pcap"), Model::Vlp16);
    plausible(&c);
    assert_eq!(c.host_repeats, 68);
    for (rel, model) in [
        (
            "velodyne-pcap/veloview/vlp-16-test-90deg-1-50-frames.pcap",
            Model::Vlp16,
        ),
        (
            "velodyne-pcap/rust-lidar-utils/velodyne_vlp32.pcap",
            Model::Hdl32e,
        ),
    ] {
        match common::shared(rel) {
            Some(p) => {
                let c = clock(&p, model);
                plausible(&c);
                if c.span_s > 2.0 {
                    // VeloView's 2.5 s sample.
                    assert!(c.drift_ppm.abs() < 100.0, "{c:?}");
                }
            }
            None => common::skip(&format!("../shared/realdata/{rel} is absent")),
        }
    }
}
