//! ROS1 bag reader on arbitrary bytes: open (index or scan), summary, full and filtered reads.
#![no_main]

use std::hint::black_box;
use std::ops::ControlFlow;
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use ugv_formats::ros1bag::Ros1Bag;
use ugv_formats::{Filter, LogReader};

fuzz_target!(|data: &[u8]| {
    let Ok(mut bag) = Ros1Bag::from_bytes(data.to_vec(), Path::new("fuzz.bag")) else {
        return;
    };
    let n_conns = bag.connections().len();
    for (i, c) in bag.connections().iter().enumerate() {
        assert_eq!(c.id as usize, i, "connection ids must be dense");
    }
    if let Ok(summary) = bag.summary() {
        for id in summary.topics.keys() {
            assert!((*id as usize) < n_conns, "summary names an unknown connection");
        }
    }

    let mut delivered = 0u64;
    let full = bag.read(&Filter::default(), &mut |m| {
        assert!((m.connection as usize) < n_conns, "message of unknown connection");
        delivered += 1;
        // Both ends of the payload: a bad borrow or length faults here, not in a consumer.
        // (A per-byte pass would cost more than the parse under coverage instrumentation.)
        black_box((m.data.first(), m.data.last()));
        ControlFlow::Continue(())
    });
    if let Ok(report) = &full {
        assert_eq!(report.messages, delivered, "report miscounts delivered messages");
    }

    // Topic and time filters and an early stop take other branches of both read paths.
    if let Some(first) = bag.connections().first() {
        let filter = Filter {
            topics: Some(vec![first.topic.clone()]),
            start_ns: Some(1),
            end_ns: Some(u64::MAX / 2),
        };
        let mut seen = 0u32;
        let _ = bag.read(&filter, &mut |m| {
            black_box(m.data.len());
            seen += 1;
            if seen >= 3 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        });
    }
});
