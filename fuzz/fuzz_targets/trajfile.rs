#![no_main]
//! TUM and KITTI text parsers: any bytes give rows or a named error, never a panic.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = ugv_formats::trajfile::parse_tum(data);
    let _ = ugv_formats::trajfile::parse_kitti(data);
});
