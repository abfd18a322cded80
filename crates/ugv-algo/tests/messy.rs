//! Messy real captures: `my.pcap` (ARP frame, two ~156 ms holes in the data stream, a
//! truncated last record, NMEA position packets) and einride's `recording.bin` (1000 raw
//! 1206-byte payloads, no pcap framing) through the raw-payload API.

mod common;

use ugv_algo::lidar::packet::packets_from_raw_payloads;
use ugv_algo::lidar::time::parse_position_packet;
use ugv_algo::lidar::{
    detect_model, Model, PacketDecoder, PpsStatus, Scan, ScanAssembler, ScanConfig,
};

fn assemble(
    packets: impl Iterator<Item = (Vec<u8>, Option<i64>)>,
    cfg: ScanConfig,
) -> (Vec<Scan>, ScanAssembler) {
    let mut asm = ScanAssembler::new(PacketDecoder::builtin(Model::Vlp16), cfg).unwrap();
    let mut scans = Vec::new();
    for (p, host) in packets {
        asm.push(&p, host).unwrap();
        scans.extend(std::iter::from_fn(|| asm.pop()));
    }
    scans.extend(std::iter::from_fn(|| asm.finish()));
    (scans, asm)
}

#[test]
fn my_pcap_dropped_packets_are_flagged() {
    let path = common::fixture("pcap/my.pcap");
    let (data, pos, report) = common::read_pcap(&path);
    assert_eq!(data.len(), 41);
    assert_eq!(pos.len(), 36);
    assert_eq!(report.skipped.get("arp"), Some(&1));
    assert_eq!(report.damage.len(), 1, "truncated last record");
    assert_eq!(
        detect_model(data.iter().map(|p| &p.data[..]))
            .unwrap()
            .model,
        Model::Vlp16
    );

    // Position packets: PPS locked, a valid GPRMC fix over Lviv dated 2021-05-20.
    for p in &pos {
        let pp = parse_position_packet(&p.data).unwrap();
        assert_eq!(pp.pps, PpsStatus::Locked);
        let g = pp.gprmc.expect("GPRMC");
        assert!(g.valid && g.checksum_ok);
        assert!((g.latitude_deg.unwrap() - 49.835).abs() < 0.01);
        assert_eq!(g.date, Some((2021, 5, 20)));
    }

    let packets = data.iter().map(|p| (p.data.clone(), Some(p.host_ns)));
    let (scans, asm) = assemble(packets, ScanConfig::default());
    for s in &scans {
        eprintln!(
            "my.pcap scan {}: {} packets, {} points, coverage {:.1}°, missing {}, partial {}/{}, complete {}",
            s.meta.index,
            s.meta.packets,
            s.meta.points,
            s.meta.coverage_deg,
            s.meta.missing_packets,
            s.meta.partial_start,
            s.meta.partial_end,
            s.meta.complete
        );
    }
    let st = asm.stats();
    // The two holes are longer than 100 ms (a revolution): each ends a scan.
    assert_eq!(st.split_gaps, 2, "{st:?}");
    assert!(
        scans.iter().all(|s| !s.meta.complete),
        "no scan of my.pcap is whole"
    );
    assert_eq!(scans.iter().map(|s| s.meta.points).sum::<usize>(), 15744);
    assert_eq!(scans.iter().filter(|s| s.meta.partial_end).count(), 3);

    // With a longer split threshold the holes stay inside scans as missing packets.
    let cfg = ScanConfig {
        split_gap_ms: 1000.0,
        ..ScanConfig::default()
    };
    let packets = data.iter().map(|p| (p.data.clone(), Some(p.host_ns)));
    let (scans, asm) = assemble(packets, cfg);
    let missing: u32 = scans.iter().map(|s| s.meta.missing_packets).sum();
    assert_eq!(missing as u64, asm.stats().missing_packets);
    // ~156 ms at 1327 µs per packet, twice.
    assert!((220..=250).contains(&missing), "{missing}");
    assert!(scans.iter().all(|s| !s.meta.complete));
    let clock = asm.clock_summary().unwrap();
    eprintln!("my.pcap clock: {clock:?}");
    assert_eq!(clock.samples, 41);
}

#[test]
fn einride_raw_payloads() {
    let Some(path) = common::shared("velodyne-pcap/einride-vlp16-go/recording.bin") else {
        common::skip("../shared/realdata/velodyne-pcap/einride-vlp16-go/recording.bin is absent");
        return;
    };
    let bytes = std::fs::read(path).unwrap();
    let packets: Vec<&[u8]> = packets_from_raw_payloads(&bytes).unwrap().collect();
    assert_eq!(packets.len(), 1000);
    assert_eq!(
        detect_model(packets.iter().copied()).unwrap().model,
        Model::Vlp16
    );
    let (scans, asm) = assemble(
        packets.iter().map(|p| (p.to_vec(), None)),
        ScanConfig::default(),
    );
    assert_eq!(asm.stats().bad_packets, 0);
    assert_eq!(asm.stats().missing_packets, 0);
    assert!(
        asm.clock_summary().is_none(),
        "no host clock in raw payloads"
    );
    let complete: Vec<&Scan> = scans.iter().filter(|s| s.meta.complete).collect();
    eprintln!(
        "einride: {} scans, {} complete, packets per complete scan {:?}",
        scans.len(),
        complete.len(),
        complete.iter().map(|s| s.meta.packets).collect::<Vec<_>>()
    );
    // 1.33 s at 10 Hz: 12 whole revolutions between a partial first and last scan.
    assert_eq!(complete.len(), scans.len() - 2);
    assert!(complete.len() >= 12);
    for s in &complete {
        assert!((s.meta.coverage_deg - 360.0).abs() < 1.0, "{:?}", s.meta);
        assert_eq!(s.meta.missing_packets, 0);
        assert!(s.points.time_ns.windows(2).all(|w| w[0] <= w[1]));
        let span = (s.meta.last_point_ns - s.meta.first_point_ns) as f64 * 1e-9;
        assert!((0.095..0.105).contains(&span), "{span}");
    }
    // Device times are µs past an unknown hour, followed by continuity.
    let all: Vec<i64> = scans
        .iter()
        .flat_map(|s| s.points.time_ns.iter().copied())
        .collect();
    assert!(all.windows(2).all(|w| w[0] <= w[1]));
    // A truncated dump is an error naming the leftover bytes.
    let e = packets_from_raw_payloads(&bytes[..bytes.len() - 7]).unwrap_err();
    assert!(e.to_string().contains("1199 trailing bytes"), "{e}");
}
