//! pcap/pcapng reader on arbitrary bytes: open, summary, full and filtered reads.
#![no_main]

use std::hint::black_box;
use std::ops::ControlFlow;
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use ugv_formats::pcap::{
    PcapFile, PcapOptions, DATA_CONNECTION, DATA_PACKET_LEN, POSITION_CONNECTION,
    POSITION_PACKET_LEN, POSITION_TOPIC,
};
use ugv_formats::{Filter, LogReader};

fuzz_target!(|data: &[u8]| {
    let Ok(mut cap) = PcapFile::from_bytes(
        data.to_vec(),
        Path::new("fuzz.pcap"),
        PcapOptions::default(),
    ) else {
        return;
    };
    let _ = cap.summary();
    let scanned = cap.scan_report().messages;

    let mut delivered = 0u64;
    let full = cap.read(&Filter::default(), &mut |m| {
        // The connection decides the packet size: a mismatch would corrupt every consumer.
        match m.connection {
            DATA_CONNECTION => assert_eq!(m.data.len(), DATA_PACKET_LEN),
            POSITION_CONNECTION => assert_eq!(m.data.len(), POSITION_PACKET_LEN),
            other => panic!("unknown connection {other}"),
        }
        delivered += 1;
        black_box((m.data.first(), m.data.last()));
        ControlFlow::Continue(())
    });
    if let Ok(report) = &full {
        assert_eq!(report.messages, delivered, "report miscounts delivered messages");
        assert_eq!(scanned, delivered, "scan at open and read disagree");
    }

    let filter = Filter {
        topics: Some(vec![POSITION_TOPIC.to_string()]),
        start_ns: Some(1),
        end_ns: Some(u64::MAX / 2),
    };
    let mut seen = 0u32;
    let _ = cap.read(&filter, &mut |m| {
        black_box(m.data.len());
        seen += 1;
        if seen >= 2 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
});
