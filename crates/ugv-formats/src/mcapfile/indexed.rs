//! The indexed read: which chunks the summary's chunk indexes select for a filter, where
//! each one is (read through its index when its own record prefix is damaged), and their
//! visit in file order with damage and repairs reported at the right chunk.

use std::borrow::Cow;
use std::ops::ControlFlow;

use mcap::records::{self, op, Record};

use super::chunks::{decode_chunk, ChunkPos};
use super::linear::{damage, Visit};
use super::parse::{chunk_header, frame_at, parse_record, Cur, Frame};
use super::read_ahead::{Ahead, Ready, POOLED_BUFFERS};
use super::{compression_name, McapFile, RECORD_PREFIX};
use crate::types::ReadReport;
use crate::util::le_u64;

impl McapFile {
    /// Reads the chunks of `chunks` (sorted by offset) that `want` and `time_ok` select,
    /// visiting their records in file order; chunks are prepared ahead by
    /// [`McapFile::visit_ahead`].
    pub(super) fn read_indexed(
        &self,
        chunks: Vec<&records::ChunkIndex>,
        want: &[bool],
        time_ok: &impl Fn(u64, u64) -> bool,
        report: &mut ReadReport,
        visit: &mut Visit<'_>,
    ) {
        let by_channel = &self.by_channel;
        let path = self.paths[0].as_path();
        let release = |s: usize, e: usize| self.release(s, e);
        let wanted_chans: Vec<u16> = by_channel
            .iter()
            .filter(|(_, &cid)| want[cid as usize])
            .map(|(&ch, _)| ch)
            .collect();
        // Select the chunks to read from the index alone, then frame and decompress (or
        // CRC-check and prefault) them on worker threads while this thread visits them in
        // file order. Framing them all up front touched every chunk's first page, and the
        // kernel's fault-around kept ~64 KiB per chunk resident until it was visited.
        let selected: Vec<&records::ChunkIndex> = chunks
            .into_iter()
            .filter(|ci| {
                time_ok(ci.message_start_time, ci.message_end_time)
                        // Without message indexes the chunk's channels are unknown: read it.
                        && (ci.message_index_offsets.is_empty()
                            || wanted_chans
                                .iter()
                                .any(|c| ci.message_index_offsets.contains_key(c)))
            })
            .collect();
        let mut scratch = Vec::new();
        // Buffers of visited chunks go back to the workers: a fresh chunk-sized buffer
        // per chunk costs page faults and zeroing.
        let pool: std::sync::Mutex<Vec<Vec<u8>>> = std::sync::Mutex::new(Vec::new());
        let mut visit_one = |ci: &records::ChunkIndex, ready: Ready<'_>| -> ControlFlow<()> {
            let (c, pre) = match ready {
                Ok(r) => r,
                Err(what) => {
                    report
                        .damage
                        .push(damage(path, ci.chunk_start_offset, what));
                    return ControlFlow::Continue(());
                }
            };
            let pos = ChunkPos {
                chunk: c.start as u64,
                data: (c.end - c.data.len()) as u64,
                end: c.end as u64,
            };

            // A chunk decompressed or verified ahead is visited as stored bytes; anything
            // the one-shot path could not decode goes through the recovering decoder.
            let r = match pre {
                Ahead::Bytes(bytes) => {
                    let mut raw = c.header.clone();
                    raw.compression = String::new();
                    let r = decode_chunk(&mut scratch, &raw, &bytes, true, pos, false, &mut *visit);
                    let mut p = pool.lock().expect("pool lock");
                    if p.len() < POOLED_BUFFERS {
                        p.push(bytes);
                    }
                    r
                }
                Ahead::Verified => decode_chunk(
                    &mut scratch,
                    &c.header,
                    &c.data,
                    true,
                    pos,
                    false,
                    &mut *visit,
                ),
                Ahead::Failed => decode_chunk(
                    &mut scratch,
                    &c.header,
                    &c.data,
                    true,
                    pos,
                    true,
                    &mut *visit,
                ),
            };
            match (r.error, c.repaired) {
                (Some(e), None) => report.damage.push(damage(path, c.start as u64, e)),
                (Some(e), Some(how)) => {
                    report
                        .damage
                        .push(damage(path, c.start as u64, format!("{how}; then {e}")))
                }
                (None, Some(how)) => report.repaired.push(damage(
                    path,
                    c.start as u64,
                    format!("{how}; nothing was lost"),
                )),
                (None, None) => {}
            }
            release(c.start, c.end);
            r.flow
        };
        self.visit_ahead(&selected, &pool, &mut visit_one);
    }
}

/// A chunk picked for an indexed read.
pub(super) struct Selected<'b> {
    pub(super) header: records::ChunkHeader,
    pub(super) data: Cow<'b, [u8]>,
    pub(super) start: usize,
    pub(super) end: usize,
    /// Set when the chunk record's own framing was damaged and the chunk was read through
    /// its chunk index instead: what was wrong (nothing lost by it).
    pub(super) repaired: Option<String>,
}

/// Frames and parses the chunk record a chunk index points at. When the record's opcode or
/// length field is damaged, the chunk is read through the chunk index alone (as the `mcap`
/// Python reader does: it skips the record prefix and trusts the chunk header), provided
/// the chunk header found there agrees with the index on compression and both sizes, and
/// exactly fills the indexed length; its records' CRC is then checked as usual.
pub(super) fn locate_chunk<'b>(
    buf: &'b [u8],
    ci: &records::ChunkIndex,
) -> Result<Selected<'b>, String> {
    let start = usize::try_from(ci.chunk_start_offset).unwrap_or(usize::MAX);
    let (body, end) = match frame_at(buf, start) {
        Frame::Rec {
            opcode: op::CHUNK,
            body,
            end,
        } if (end - start) as u64 == ci.chunk_length => (body, end),
        _ => return chunk_by_index(buf, ci, start),
    };
    match parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, data }) => Ok(Selected {
            header,
            data,
            start,
            end,
            repaired: None,
        }),
        Ok(_) => unreachable!("parse_record(CHUNK) yields a chunk"),
        Err(e) => Err(format!("bad chunk record: {e}")),
    }
}

/// The chunk an index entry describes, read from the indexed offset and length when the
/// record prefix there does not frame it (see [`locate_chunk`]). Cold: damaged files only.
fn chunk_by_index<'b>(
    buf: &'b [u8],
    ci: &records::ChunkIndex,
    start: usize,
) -> Result<Selected<'b>, String> {
    let at = ci.chunk_start_offset;
    let opcode = buf.get(start).copied();
    let declared = start
        .checked_add(1)
        .and_then(|p| le_u64(buf, p))
        .map_or_else(|| "nothing".to_string(), |l| format!("{l} bytes"));
    let found = match opcode {
        None => format!("the file ends at byte {}", buf.len()),
        Some(o) => format!("a record with opcode {o:#04x} declaring {declared}"),
    };
    let expected = format!(
        "expected the chunk record (opcode {:#04x}) the chunk index lists at byte {at}, \
         declaring {} bytes",
        op::CHUNK,
        ci.chunk_length.saturating_sub(RECORD_PREFIX as u64)
    );
    let lost = || {
        format!(
            "{expected}, found {found}, and no chunk header there agrees with the index \
             ({} compression, {} bytes compressed, {} uncompressed): the chunk was not read",
            compression_name(&ci.compression),
            ci.compressed_size,
            ci.uncompressed_size
        )
    };
    let end = usize::try_from(ci.chunk_length)
        .ok()
        .and_then(|n| start.checked_add(n))
        .filter(|&e| e <= buf.len() && e >= start.saturating_add(RECORD_PREFIX))
        .ok_or_else(|| {
            format!(
                "{expected}, found {found}; the indexed chunk would end past the end of the \
                 file ({} bytes): the chunk was not read",
                buf.len()
            )
        })?;
    let body = &buf[start + RECORD_PREFIX..end];
    let mut c = Cur::new(body);
    let header = chunk_header(&mut c).map_err(|_| lost())?;
    let agrees = header.compression == ci.compression
        && header.compressed_size == ci.compressed_size
        && header.uncompressed_size == ci.uncompressed_size
        && (c.p as u64).checked_add(header.compressed_size) == Some(body.len() as u64);
    if !agrees {
        return Err(lost());
    }
    let data = c.take(header.compressed_size).map_err(|_| lost())?;
    Ok(Selected {
        header,
        data: Cow::Borrowed(data),
        start,
        end,
        repaired: Some(format!(
            "{expected}, found {found} (a damaged record prefix); read the chunk through the \
             chunk index instead, its header agreeing with the index"
        )),
    })
}
