//! Reads every message of a log and decodes the typed ones: the read/decode floor that the
//! benchmark (`bench/ingest_vs_peers.py`) sets beside the Python peers.
//!
//! `read_decode FILE [--raw] [--types pkg/Type,...]` prints one JSON line:
//! `{"messages": n, "decoded": n, "bytes": n, "seconds": s}`. With `--raw` every payload byte
//! is read (folded into a checksum), as a peer that copies payloads out must do too.

use std::ops::ControlFlow;
use std::time::Instant;

use ugv_formats::msg::{decode_typed, TypedKind};
use ugv_formats::Filter;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .expect("usage: read_decode FILE [--raw] [--types a,b]");
    let raw = args.iter().any(|a| a == "--raw");
    let types: Option<Vec<String>> = args
        .iter()
        .position(|a| a == "--types")
        .and_then(|i| args.get(i + 1))
        .map(|t| t.split(',').map(|s| s.replace("/msg/", "/")).collect());
    let t0 = Instant::now();
    let mut r = ugv_formats::open(std::path::Path::new(path)).unwrap_or_else(|e| panic!("{e}"));
    let conns = r.connections().to_vec();
    let kinds: Vec<Option<TypedKind>> = conns.iter().map(TypedKind::of).collect();
    let filter = Filter {
        topics: types.as_ref().map(|ts| {
            conns
                .iter()
                .filter(|c| ts.contains(&c.msg_type.replace("/msg/", "/")))
                .map(|c| c.topic.clone())
                .collect()
        }),
        ..Filter::default()
    };
    let (mut n, mut decoded, mut bytes, mut fold) = (0u64, 0u64, 0u64, 0u64);
    r.read(&filter, &mut |m| {
        n += 1;
        bytes += m.data.len() as u64;
        if raw {
            // Touch every byte, 8 at a time: zero-copy delivery alone would not read them.
            let mut it = m.data.chunks_exact(8);
            for c in &mut it {
                fold = fold.wrapping_add(u64::from_le_bytes(c.try_into().unwrap()));
            }
            for &b in it.remainder() {
                fold = fold.wrapping_add(b as u64);
            }
        } else {
            if let Some(k) = kinds[m.connection as usize] {
                let enc = conns[m.connection as usize].encoding;
                if decode_typed(k, enc, &m.data).is_ok() {
                    decoded += 1;
                }
            }
        }
        ControlFlow::Continue(())
    })
    .unwrap_or_else(|e| panic!("{e}"));
    println!(
        "{{\"messages\": {n}, \"decoded\": {decoded}, \"bytes\": {bytes}, \"checksum\": {fold}, \"seconds\": {:.6}}}",
        t0.elapsed().as_secs_f64()
    );
}
