//! Read-ahead: two worker threads frame and decompress (or CRC-check and prefault) the
//! selected chunks while the calling thread visits them in order, reusing a small pool of
//! decompression buffers.

use std::ops::ControlFlow;

use mcap::records;

use super::chunks::decompress_whole;
use super::indexed::{locate_chunk, Selected};
use super::parse::crc32;
use super::{Buf, McapFile};
use crate::util::Fetch;

/// Decompression buffers kept for reuse by the read-ahead workers: as many as can be in
/// flight at once (two workers × (two queued + one blocked in send) + the one visited), so a
/// steady read allocates none; fewer left a fresh ~1 MiB buffer, page faults and all, for
/// some chunk every round.
pub(super) const POOLED_BUFFERS: usize = 8;

impl McapFile {
    /// Hands every chunk of `selected` to `visit_one` in order, each with what a worker did
    /// to it ahead of the visit; stops when `visit_one` breaks.
    pub(super) fn visit_ahead(
        &self,
        selected: &[&records::ChunkIndex],
        pool: &std::sync::Mutex<Vec<Vec<u8>>>,
        visit_one: &mut impl FnMut(&records::ChunkIndex, Ready<'_>) -> ControlFlow<()>,
    ) {
        let buf: &[u8] = &self.buf;
        // Workers prepare chunks two ahead each while this thread visits them in order.
        if selected.len() >= 4 {
            std::thread::scope(|scope| {
                const WORKERS: usize = 2;
                let mut rxs = Vec::new();
                for w in 0..WORKERS {
                    let (tx, rx) = std::sync::mpsc::sync_channel::<Ready<'_>>(2);
                    rxs.push(rx);
                    let sel = &selected;
                    let pool = &pool;
                    let pf = self.prefault;
                    let map = &self.buf;
                    scope.spawn(move || {
                        let (mut zstd_ctx, mut fetch) = (None, Fetch::new());
                        let mut comp = Vec::new();
                        for ci in sel.iter().skip(w).step_by(WORKERS) {
                            let ready = locate_chunk(buf, ci).map(|c| {
                                let ahead = prepare_chunk(
                                    &c,
                                    map,
                                    &mut fetch,
                                    pf,
                                    pool,
                                    &mut zstd_ctx,
                                    &mut comp,
                                );
                                (c, ahead)
                            });
                            if tx.send(ready).is_err() {
                                return;
                            }
                        }
                    });
                }
                for (i, ci) in selected.iter().enumerate() {
                    let ready = rxs[i % WORKERS]
                        .recv()
                        .unwrap_or_else(|_| locate_chunk(buf, ci).map(|c| (c, Ahead::Failed)));
                    if visit_one(ci, ready).is_break() {
                        break;
                    }
                }
                // Dropping the receivers stops the workers.
                drop(rxs);
            });
        } else {
            for ci in selected {
                let ready = locate_chunk(buf, ci).map(|c| (c, Ahead::Failed));
                if visit_one(ci, ready).is_break() {
                    break;
                }
            }
        }
    }
}

/// A chunk framed at its indexed offset and what a worker did to it, or why no chunk record
/// is there.
pub(super) type Ready<'b> = Result<(Selected<'b>, Ahead), String>;

/// What a read-ahead worker does to a chunk before the visiting thread gets it: decompress
/// it into a pooled buffer, or CRC-check a stored one (checking the CRC on bytes still in
/// this core's cache). Bytes read through the mapping are faulted in here or, once `fetch`
/// finds faults expensive, copied out with `pread` (stored chunks only with
/// `prefault_stored`; compressed input into `comp`).
fn prepare_chunk(
    c: &Selected<'_>,
    map: &Buf,
    fetch: &mut Fetch,
    prefault_stored: bool,
    pool: &std::sync::Mutex<Vec<Vec<u8>>>,
    zstd_ctx: &mut Option<zstd::bulk::Decompressor<'static>>,
    comp: &mut Vec<u8>,
) -> Ahead {
    let crc = c.header.uncompressed_crc;
    let crc_ok = |b: &[u8]| crc == 0 || crc32(b) == crc;
    let take = || pool.lock().expect("pool lock").pop().unwrap_or_default();
    if c.header.compression.is_empty() {
        if c.data.len() as u64 != c.header.uncompressed_size {
            return Ahead::Failed;
        }
        if let (true, Buf::Map(m)) = (prefault_stored, map) {
            // The pages need mapping (or the bytes copying out) before the visit, better
            // here than on the visiting thread; rosbags writes no CRC to check them with.
            if fetch.copying() {
                let mut out = take();
                if m.copy_out(&c.data, &mut out) {
                    return if crc_ok(&out) {
                        Ahead::Bytes(out)
                    } else {
                        Ahead::Failed
                    };
                }
            }
            if crc == 0 {
                fetch.fault_in(&c.data);
            }
        }
        return if crc_ok(&c.data) {
            Ahead::Verified
        } else {
            Ahead::Failed
        };
    }
    // Compressed bytes are read through the mapping like stored ones, so the same choice
    // applies: fault them in (probing the cost) or copy them into this worker's buffer.
    let mut src: &[u8] = &c.data;
    if let Buf::Map(m) = map {
        if fetch.copying() && m.copy_out(&c.data, comp) {
            src = comp;
        } else {
            fetch.fault_in(&c.data);
        }
    }
    let mut out = take();
    if decompress_whole(&c.header, src, zstd_ctx, &mut out) && crc_ok(&out) {
        Ahead::Bytes(out)
    } else {
        Ahead::Failed
    }
}

/// What a worker did to a chunk ahead of the visiting thread.
pub(super) enum Ahead {
    /// Decompressed bytes whose CRC matched (or that have none).
    Bytes(Vec<u8>),
    /// A stored (uncompressed) chunk whose CRC matched, or that has none, read in place.
    Verified,
    /// Neither: the visiting thread takes the recovering path, which reports the damage.
    Failed,
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::reader::LogReader;
    use crate::types::{Filter, ReadReport};

    /// An MCAP written by the `mcap` crate with many small chunks, 40 messages of 1000 bytes.
    fn many_chunks(compression: Option<mcap::Compression>) -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(3000))
            .create(std::io::Cursor::new(Vec::new()))
            .unwrap();
        let ch = w
            .add_channel(0, "/blob", "application/octet-stream", &BTreeMap::new())
            .unwrap();
        for i in 0..40u64 {
            let header = records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: 1_000 + i,
                publish_time: 1_000 + i,
            };
            let data: Vec<u8> = (0..1000u64).map(|j| (i * 31 + j * 7) as u8).collect();
            w.write_to_known_channel(&header, &data).unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    fn read_bytes(bytes: Vec<u8>) -> (Vec<(u64, Vec<u8>)>, ReadReport) {
        read_image(bytes, false)
    }

    /// Reads an MCAP image from memory or, with `via_file`, from a memory-mapped file on disk
    /// (where the read-ahead workers prefault stored chunks and consumed pages are released).
    fn read_image(bytes: Vec<u8>, via_file: bool) -> (Vec<(u64, Vec<u8>)>, ReadReport) {
        static SEQ: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let tmp = std::env::temp_dir().join(format!(
            "ugv-mcap-test-{}-{}.mcap",
            std::process::id(),
            SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        let mut f = if via_file {
            std::fs::write(&tmp, &bytes).unwrap();
            McapFile::open(&tmp).unwrap()
        } else {
            McapFile::from_bytes("t.mcap", bytes).unwrap()
        };
        let mut got = Vec::new();
        let report = f
            .read(&Filter::default(), &mut |m| {
                got.push((m.log_time_ns, m.data.to_vec()));
                ControlFlow::Continue(())
            })
            .unwrap();
        drop(f);
        let _ = std::fs::remove_file(&tmp);
        (got, report)
    }

    #[test]
    fn a_damaged_chunk_read_ahead_is_reported_and_the_others_kept() {
        for via_file in [false, true] {
            damaged_chunk_read_ahead(via_file);
        }
    }

    #[test]
    fn stored_chunks_without_crc_read_from_a_file_are_delivered_whole() {
        // rosbags writes stored chunks with `uncompressed_crc = 0`: the workers have nothing
        // to check and only prefault the mapped pages; every message must still arrive whole.
        let clean = many_chunks(None);
        let (want, _) = read_bytes(clean.clone());
        let summary = mcap::Summary::read(&clean).unwrap().expect("summary");
        let mut no_crc = clean.clone();
        for ci in &summary.chunk_indexes {
            // opcode, record length, start time, end time, uncompressed size: then the CRC.
            let at = ci.chunk_start_offset as usize + 1 + 8 + 8 + 8 + 8;
            no_crc[at..at + 4].copy_from_slice(&[0; 4]);
        }
        let (got, report) = read_image(no_crc.clone(), true);
        assert!(report.damage.is_empty(), "{:?}", report.damage);
        assert_eq!(got.len(), 40);
        assert_eq!(got, want);
        // Workers that copy stored chunks out with pread (as after a probe of expensive
        // faults) deliver the same messages, and still find a damaged CRC-checked chunk.
        crate::util::FORCE_COPY.store(true, std::sync::atomic::Ordering::Relaxed);
        let (copied, report) = read_image(no_crc, true);
        assert!(report.damage.is_empty(), "{:?}", report.damage);
        assert_eq!(copied, want);
        damaged_chunk_read_ahead(true);
        crate::util::FORCE_COPY.store(false, std::sync::atomic::Ordering::Relaxed);
    }

    fn damaged_chunk_read_ahead(via_file: bool) {
        // The chunks are decompressed (or CRC-checked, when stored) on worker threads ahead of
        // the visit: damage found there must still be reported at the right chunk.
        for compression in [
            None,
            Some(mcap::Compression::Zstd),
            Some(mcap::Compression::Lz4),
        ] {
            let clean = many_chunks(compression);
            let (all, report) = read_image(clean.clone(), via_file);
            assert_eq!(all.len(), 40, "{via_file} {compression:?}");
            assert!(
                report.damage.is_empty(),
                "{via_file} {compression:?}: {:?}",
                report.damage
            );
            let summary = mcap::Summary::read(&clean).unwrap().expect("summary");
            let chunks = &summary.chunk_indexes;
            assert!(
                chunks.len() >= 8,
                "{via_file} {compression:?}: {} chunks",
                chunks.len()
            );
            let victim = &chunks[3];
            let mut bad = clean.clone();
            // A byte near the chunk's end: message payload (stored) or compressed stream.
            let at = (victim.chunk_start_offset + victim.chunk_length - 20) as usize;
            bad[at] ^= 0x5A;
            let (got, report) = read_image(bad, via_file);
            assert_eq!(
                report.damage.len(),
                1,
                "{via_file} {compression:?}: {:?}",
                report.damage
            );
            let d = &report.damage[0];
            assert_eq!(
                d.offset, victim.chunk_start_offset,
                "{via_file} {compression:?}: {d:?}"
            );
            // A bad CRC drops the whole chunk; a decompression failure keeps the records
            // before it. Either way the other chunks' messages are intact and in order.
            let (lo, hi) = (victim.message_start_time, victim.message_end_time);
            let outside: Vec<_> = all.iter().filter(|(t, _)| *t < lo || *t > hi).collect();
            let kept: Vec<_> = got.iter().filter(|(t, _)| *t < lo || *t > hi).collect();
            assert_eq!(kept, outside, "{via_file} {compression:?}");
            assert!(got.len() < all.len(), "{via_file} {compression:?}");
            for (t, data) in &got {
                assert_eq!(all.iter().find(|(u, _)| u == t).unwrap().1, *data);
            }
        }
    }
}
