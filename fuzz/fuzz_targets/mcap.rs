//! Plain MCAP reader on arbitrary bytes: open (summary or scan), summary, full and filtered reads.
#![no_main]

use std::hint::black_box;
use std::ops::ControlFlow;

use libfuzzer_sys::fuzz_target;
use ugv_formats::mcapfile::McapFile;
use ugv_formats::{Filter, LogReader};

fuzz_target!(|data: &[u8]| {
    let Ok(mut f) = McapFile::from_bytes("fuzz.mcap", data.to_vec()) else {
        return;
    };
    let n_conns = f.connections().len() as u32;
    let _ = f.summary();
    let mut delivered = 0u64;
    if let Ok(report) = f.read(&Filter::default(), &mut |m| {
        assert!(m.connection < n_conns, "message names an unknown connection");
        delivered += 1;
        black_box((m.data.first(), m.log_time_ns));
        ControlFlow::Continue(())
    }) {
        assert_eq!(report.messages, delivered, "report miscounts delivered messages");
    }
    let filter = Filter {
        topics: f.connections().first().map(|c| vec![c.topic.clone()]),
        start_ns: Some(1),
        end_ns: Some(u64::MAX / 2),
    };
    let mut seen = 0u32;
    let _ = f.read(&filter, &mut |_| {
        seen += 1;
        if seen >= 3 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
});
