//! Single-thread decode throughput, without a benchmark framework:
//! `cargo bench -p ugv-algo --bench decode [-- PATH_TO_RAW_PAYLOADS]`.
//!
//! Input: raw concatenated 1206-byte payloads (einride's `recording.bin` from
//! `../shared/realdata` by default), repeated to at least 100 000 packets. Prints packets/s
//! and points/s for bare packet decoding and for scan assembly plus range images.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use ugv_algo::lidar::packet::packets_from_raw_payloads;
use ugv_algo::lidar::{
    Calibration, Model, PacketDecoder, PointBuffer, RangeImage, RangeImageConfig, ScanAssembler,
    ScanConfig,
};

fn main() {
    let path = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../../../shared/realdata/velodyne-pcap/einride-vlp16-go/recording.bin")
        });
    let Ok(bytes) = std::fs::read(&path) else {
        eprintln!(
            "bench: {} not found; pass a raw-payload file",
            path.display()
        );
        return;
    };
    let packets: Vec<&[u8]> = packets_from_raw_payloads(&bytes)
        .expect("whole packets")
        .collect();
    let reps = 100_000usize.div_ceil(packets.len());
    let n = packets.len() * reps;

    let dec = PacketDecoder::builtin(Model::Vlp16);
    let mut out = PointBuffer::with_capacity(400);
    let mut points = 0usize;
    let t = Instant::now();
    for r in 0..reps {
        for (i, p) in packets.iter().enumerate() {
            out.clear();
            let info = dec
                .decode(
                    i as u64,
                    p,
                    (r * packets.len() + i) as i64 * 1_327_104,
                    &mut out,
                )
                .unwrap();
            points += info.points();
        }
        black_box(&out);
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "decode: {n} packets in {s:.3} s = {:.0} packets/s, {:.2} M points/s",
        n as f64 / s,
        points as f64 / s / 1e6
    );

    let cfg = RangeImageConfig::new(Calibration::vlp16().ring_elevations_deg());
    let mut img = RangeImage::new(&cfg).unwrap();
    let mut scans = 0usize;
    let t = Instant::now();
    for _ in 0..reps {
        let mut asm = ScanAssembler::new(dec.clone(), ScanConfig::default()).unwrap();
        for p in &packets {
            asm.push(p, None).unwrap();
            while let Some(scan) = asm.pop() {
                img.clear();
                img.add_points(&scan.points, &cfg);
                black_box(&img);
                scans += 1;
            }
        }
        black_box(asm.finish());
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "scans + range images: {n} packets in {s:.3} s = {:.0} packets/s, {:.0} range images/s",
        n as f64 / s,
        scans as f64 / s
    );
}
