//! Velodyne packet decoding and scan assembly on arbitrary bytes: the input is cut into
//! 1206-byte data packets (and one 512-byte position packet) fed to every built-in model.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_algo::lidar::{
    detect_model, time::parse_position_packet, Model, PacketDecoder, PointBuffer, ScanAssembler,
    ScanConfig,
};

/// Decoders are built once: their trigonometry tables dominate the cost of constructing one.
fn decoders() -> &'static [PacketDecoder] {
    static D: std::sync::OnceLock<Vec<PacketDecoder>> = std::sync::OnceLock::new();
    D.get_or_init(|| {
        [Model::Vlp16, Model::Hdl32e, Model::Vlp32c]
            .into_iter()
            .map(PacketDecoder::builtin)
            .collect()
    })
}

fuzz_target!(|data: &[u8]| {
    let packets: Vec<&[u8]> = data.chunks_exact(1206).collect();
    let _ = detect_model(packets.iter().copied());
    let _ = parse_position_packet(&data[..data.len().min(512)]);
    for (k, dec) in decoders().iter().enumerate() {
        let mut out = PointBuffer::default();
        for (i, p) in packets.iter().enumerate() {
            let before = out.len();
            if dec.decode(i as u64, p, i as i64 * 1_327_000, &mut out).is_err() {
                assert_eq!(out.len(), before, "a failed decode appends nothing");
            }
        }
        // Scan assembly is model-independent: once, with the VLP-16, keeps runs fast.
        if k > 0 {
            continue;
        }
        let Ok(mut asm) = ScanAssembler::new(dec.clone(), ScanConfig::default()) else {
            continue;
        };
        for (i, p) in packets.iter().enumerate() {
            let host = (i % 3 != 0).then_some(1_700_000_000_000_000_000 + i as i64 * 1_327_000);
            let _ = asm.push(p, host);
            while let Some(s) = asm.pop() {
                assert_eq!(s.points.len(), s.meta.points);
            }
        }
        if let Some(s) = asm.finish() {
            assert_eq!(s.points.len(), s.meta.points);
        }
    }
});
