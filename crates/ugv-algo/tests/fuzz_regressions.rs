//! Inputs the fuzz targets found crashing, replayed as the velodyne_packet target does.

use ugv_algo::lidar::{time::parse_position_packet, Model, PacketDecoder, PointBuffer};

#[test]
fn crash_inputs_decode_without_panicking() {
    let dir = std::path::Path::new(&manifest_dir()).join("tests/fuzz-regressions");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let data = std::fs::read(e.unwrap().path()).unwrap();
        let _ = parse_position_packet(&data[..data.len().min(512)]);
        let dec = PacketDecoder::builtin(Model::Vlp16);
        let mut out = PointBuffer::default();
        for (i, p) in data.chunks_exact(1206).enumerate() {
            let _ = dec.decode(i as u64, p, 0, &mut out);
        }
        n += 1;
    }
    assert!(n >= 2);
}

/// The package directory: cargo's CARGO_MANIFEST_DIR at run time, so a test binary reused from
/// another checkout of the same sources (cargo's fingerprints ignore the path) reads this
/// checkout's fixtures; the compile-time value when run by hand.
#[allow(dead_code)]
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| env!("CARGO_MANIFEST_DIR").into())
}
