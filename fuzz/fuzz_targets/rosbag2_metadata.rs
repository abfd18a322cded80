//! rosbag2 metadata.yaml parser (versions 3-9) on arbitrary UTF-8.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use ugv_formats::rosbag2::BagMetadata;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = std::hint::black_box(BagMetadata::parse(Path::new("metadata.yaml"), text));
    }
});
