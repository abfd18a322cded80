//! Inputs the fuzz targets found crashing, replayed as the velodyne_packet target does.

use ugv_algo::lidar::{time::parse_position_packet, Model, PacketDecoder, PointBuffer};

#[test]
fn crash_inputs_decode_without_panicking() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions");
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
