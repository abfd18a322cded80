//! Opening one chunk: decompression (zstd, lz4, or stored), its CRC, and a visit of every
//! complete record inside, keeping what decodes before any damage.

use std::io::Read;
use std::ops::ControlFlow;

use mcap::records;

use super::linear::{Item, Visit};
use super::parse::{crc32, frame_at, parse_record, Frame};

/// Capacity reserved up front for a decompressed chunk; larger chunks grow the buffer as
/// they really decompress, so a garbled `uncompressed_size` cannot allocate gigabytes.
const MAX_RESERVE: u64 = 64 << 20;

/// Decompresses a whole chunk in one call into `out` (cleared first), or false when it cannot
/// (unknown compression, a declared size beyond the reservation bound, or damage): the
/// caller then uses the recovering decoder, which keeps whatever prefix decodes.
pub(super) fn decompress_whole(
    h: &records::ChunkHeader,
    data: &[u8],
    zstd_ctx: &mut Option<zstd::bulk::Decompressor<'static>>,
    out: &mut Vec<u8>,
) -> bool {
    out.clear();
    if h.uncompressed_size > MAX_RESERVE
        || h.uncompressed_size > (data.len() as u64).saturating_mul(64)
    {
        return false;
    }
    let size = h.uncompressed_size as usize;
    match h.compression.as_str() {
        "zstd" => {
            let ctx = match zstd_ctx {
                Some(c) => c,
                None => match zstd::bulk::Decompressor::new() {
                    Ok(c) => zstd_ctx.insert(c),
                    Err(_) => return false,
                },
            };
            out.reserve(size);
            // Writes into spare capacity (no zeroing); more than `size` bytes is an error.
            ctx.decompress_to_buffer(data, out).is_ok() && out.len() == size
        }
        "lz4" => {
            out.reserve(size);
            lz4_flex::frame::FrameDecoder::new(data)
                .take(h.uncompressed_size)
                .read_to_end(out)
                .is_ok()
                && out.len() == size
        }
        _ => false,
    }
}

/// Where a chunk lies in the file.
#[derive(Clone, Copy)]
pub(super) struct ChunkPos {
    pub(super) chunk: u64,
    /// Offset of the first compressed byte.
    pub(super) data: u64,
    /// End of the chunk record (of the file, for a truncated chunk).
    pub(super) end: u64,
}

pub(super) struct ChunkResult {
    pub(super) flow: ControlFlow<()>,
    pub(super) error: Option<String>,
    pub(super) records: u64,
    pub(super) decoded: usize,
}

/// Decompresses a chunk (all of it, or as much as decodes when `complete` is false) and
/// visits every complete record inside. For a complete chunk any shortfall, bad CRC or
/// truncated inner record is returned as an error; a bad CRC drops the whole chunk, since
/// its bytes cannot be trusted, while a shortfall keeps the complete records before it.
pub(super) fn decode_chunk(
    scratch: &mut Vec<u8>,
    h: &records::ChunkHeader,
    data: &[u8],
    complete: bool,
    at: ChunkPos,
    verify_crc: bool,
    visit: &mut Visit<'_>,
) -> ChunkResult {
    let mut error = None;
    let bytes: &[u8] = match h.compression.as_str() {
        "" => &data[..data.len().min(h.uncompressed_size as usize)],
        "zstd" | "lz4" => {
            scratch.clear();
            scratch.reserve(h.uncompressed_size.min(MAX_RESERVE) as usize);
            let bulk = complete
                && h.compression == "zstd"
                && h.uncompressed_size <= MAX_RESERVE
                && h.uncompressed_size <= (data.len() as u64).saturating_mul(64);
            // A complete chunk decodes in one call into a buffer of the declared size
            // (bounded above): about twice as fast as the streaming decoder. If that fails,
            // the streaming decoder below recovers whatever prefix does decode.
            let bulk_ok = bulk && {
                scratch.resize(h.uncompressed_size as usize, 0);
                match zstd::bulk::decompress_to_buffer(data, &mut scratch[..]) {
                    Ok(n) => {
                        scratch.truncate(n);
                        true
                    }
                    Err(_) => {
                        scratch.clear();
                        false
                    }
                }
            };
            let res = if bulk_ok {
                Ok(scratch.len())
            } else if h.compression == "zstd" {
                match zstd::stream::read::Decoder::with_buffer(data) {
                    // The default 128 MiB window cap stays: a garbled frame header must not
                    // make the decoder allocate gigabytes.
                    Ok(d) => d.take(h.uncompressed_size).read_to_end(scratch),
                    Err(e) => Err(e),
                }
            } else {
                lz4_flex::frame::FrameDecoder::new(data)
                    .take(h.uncompressed_size)
                    .read_to_end(scratch)
            };
            if let Err(e) = res {
                if complete {
                    error = Some(format!(
                        "chunk at byte {}: {} decompression failed after {} bytes: {e}",
                        at.chunk,
                        h.compression,
                        scratch.len()
                    ));
                }
            }
            scratch
        }
        other => {
            return ChunkResult {
                flow: ControlFlow::Continue(()),
                error: Some(format!(
                "chunk at byte {}: unsupported compression `{other}` (supported: none, lz4, zstd)",
                at.chunk
            )),
                records: 0,
                decoded: 0,
            }
        }
    };
    if complete && error.is_none() && bytes.len() as u64 != h.uncompressed_size {
        error = Some(format!(
            "chunk at byte {}: decompressed to {} bytes, header says {}",
            at.chunk,
            bytes.len(),
            h.uncompressed_size
        ));
    }
    if complete && error.is_none() && verify_crc && h.uncompressed_crc != 0 {
        let got = crc32(bytes);
        if got != h.uncompressed_crc {
            return ChunkResult {
                flow: ControlFlow::Continue(()),
                error: Some(format!(
                    "chunk at byte {}: CRC mismatch (header says {:08x}, computed {got:08x}); \
                     its records were skipped",
                    at.chunk, h.uncompressed_crc
                )),
                records: 0,
                decoded: bytes.len(),
            };
        }
    }
    let uncompressed = h.compression.is_empty();
    let mut pos = 0usize;
    let mut n = 0u64;
    let mut flow = ControlFlow::Continue(());
    loop {
        let (opcode, body, end) = match frame_at(bytes, pos) {
            Frame::Rec { opcode, body, end } => (opcode, body, end),
            Frame::End => break,
            Frame::Truncated { what, .. } => {
                if complete && error.is_none() {
                    error = Some(format!(
                        "chunk at byte {}: inner record at chunk offset {pos}: {what}",
                        at.chunk
                    ));
                }
                break;
            }
        };
        match parse_record(opcode, body) {
            Ok(record) => {
                let rec_end = if uncompressed {
                    at.data + end as u64
                } else {
                    at.end
                };
                n += 1;
                flow = visit(Item {
                    offset: at.chunk,
                    end: rec_end,
                    in_chunk: true,
                    record,
                });
                if flow.is_break() {
                    break;
                }
            }
            Err(e) => {
                // The inner length still delimits the record: report it and go on.
                if error.is_none() {
                    error = Some(format!(
                        "chunk at byte {}: malformed inner record (opcode {opcode:#04x}) at \
                         chunk offset {pos}: {e}",
                        at.chunk
                    ));
                }
            }
        }
        pos = end;
    }
    ChunkResult {
        flow,
        error,
        records: n,
        decoded: bytes.len(),
    }
}
