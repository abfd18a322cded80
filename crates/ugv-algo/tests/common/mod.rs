//! Helpers shared by the integration tests: fixture paths and pcap reading.
#![allow(dead_code)]

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use ugv_formats::msg::{decode_typed, Typed, TypedKind};
use ugv_formats::pcap::{PcapFile, DATA_TOPIC, POSITION_TOPIC};
use ugv_formats::{Filter, LogReader, ReadReport};

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(&manifest_dir()).join("../..")
}

/// `fixtures/<rel>` in the repository.
pub fn fixture(rel: &str) -> PathBuf {
    repo().join("fixtures").join(rel)
}

/// `../shared/realdata/<rel>` beside the repository, if present.
pub fn shared(rel: &str) -> Option<PathBuf> {
    let p = repo().join("../shared/realdata").join(rel);
    p.exists().then_some(p)
}

/// The fixture copy when it exists, else the `../shared/realdata` original.
pub fn fixture_or_shared(fixture_rel: &str, shared_rel: &str) -> Option<PathBuf> {
    let f = fixture(fixture_rel);
    if f.exists() {
        Some(f)
    } else {
        shared(shared_rel)
    }
}

/// Prints why a test did nothing.
pub fn skip(why: &str) {
    eprintln!("SKIP: {why}");
}

/// One packet from a capture: payload and capture time (ns).
pub struct Packet {
    /// UDP payload.
    pub data: Vec<u8>,
    /// Capture time, ns since epoch.
    pub host_ns: i64,
}

/// Data packets and position payloads of a pcap, in file order, with the read report.
pub fn read_pcap(path: &Path) -> (Vec<Packet>, Vec<Packet>, ReadReport) {
    let mut f = PcapFile::open(path).expect("open pcap");
    let conns: Vec<String> = f.connections().iter().map(|c| c.topic.clone()).collect();
    let mut data = Vec::new();
    let mut pos = Vec::new();
    let report = f
        .read(&Filter::default(), &mut |m| {
            let p = Packet {
                data: m.data.to_vec(),
                host_ns: m.log_time_ns as i64,
            };
            match conns[m.connection as usize].as_str() {
                t if t == DATA_TOPIC => data.push(p),
                t if t == POSITION_TOPIC => pos.push(p),
                _ => {}
            }
            ControlFlow::Continue(())
        })
        .expect("read pcap");
    (data, pos, report)
}

/// A synthetic VLP-16 single-return packet: block b at `az0 + b*step` (wrapping), all
/// channels at distance count `raw`.
pub fn synth_packet(az0: u16, step: u16, raw: u16, time_us: u32, mode: u8) -> Vec<u8> {
    let mut p = vec![0u8; 1206];
    for b in 0..12 {
        let o = b * 100;
        p[o] = 0xFF;
        p[o + 1] = 0xEE;
        let g = if mode == 0x39 { b / 2 } else { b };
        let a = ((az0 as u32 + g as u32 * step as u32) % 36000) as u16;
        p[o + 2..o + 4].copy_from_slice(&a.to_le_bytes());
        for ch in 0..32 {
            p[o + 4 + ch * 3..o + 6 + ch * 3].copy_from_slice(&raw.to_le_bytes());
            p[o + 6 + ch * 3] = 10;
        }
    }
    p[1200..1204].copy_from_slice(&time_us.to_le_bytes());
    p[1204] = mode;
    p[1205] = 0x22;
    p
}

/// Every VelodyneScan of a bag (any format `ugv_formats::open` reads) as lists of
/// (packet stamp ns, packet bytes).
pub fn read_velodyne_scans(path: &Path) -> Vec<Vec<(i64, Vec<u8>)>> {
    let mut reader = ugv_formats::open(path).unwrap();
    let conns = reader.connections().to_vec();
    let mut scans = Vec::new();
    reader
        .read(&Filter::default(), &mut |m| {
            let c = &conns[m.connection as usize];
            if !c.msg_type.ends_with("VelodyneScan") {
                return ControlFlow::Continue(());
            }
            let Typed::VelodyneScan(s) =
                decode_typed(TypedKind::VelodyneScan, c.encoding, &m.data).unwrap()
            else {
                panic!("not a VelodyneScan");
            };
            scans.push(
                s.packets
                    .iter()
                    .map(|p| (p.stamp_ns, p.data.to_vec()))
                    .collect(),
            );
            ControlFlow::Continue(())
        })
        .unwrap();
    scans
}

/// The package directory: cargo's CARGO_MANIFEST_DIR at run time, so a test binary reused from
/// another checkout of the same sources (cargo's fingerprints ignore the path) reads this
/// checkout's fixtures; the compile-time value when run by hand.
#[allow(dead_code)]
fn manifest_dir() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| env!("CARGO_MANIFEST_DIR").into())
}
