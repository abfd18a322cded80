//! The blob store: heavy payloads (image bytes, LiDAR packets, point clouds) in chunks with a
//! chunk index in the footer, so one payload is fetched by loading one chunk.
//!
//! A chunk is either held in the blob file (stored raw or as one zstd frame) or is a range
//! of one of the drive's source logs: payloads that lie verbatim in a log (uncompressed bag
//! and MCAP chunks, pcap packets) are not copied by default, only referenced (issue #21).
//!
//! Layout (all integers little endian): `b"UGVBLOB1"` · the chunks held in the file, one
//! after another · the index · chunk count u32 · a trailing magic naming the index layout:
//! - `b"UGVBLOB1"`: entries of 20 bytes (offset u64, stored size u32, raw size u32, codec
//!   u32); codec 0 = stored raw, 1 = one zstd frame. Every chunk is in the file.
//! - `b"UGVBLOB2"`: entries of 28 bytes, the same four fields then file u32 and crc u32.
//!   Codec 2 = a range of a source log: `offset` is the byte offset in the drive's source
//!   file number `file` (counting every file of every source in `drive.json`), the stored
//!   size is 0, the raw size is the range's length and `crc` its CRC-32. Chunks of codecs 0
//!   and 1 have file 0 and crc 0 (not checked).
//!
//! A writer that referenced nothing writes the first layout, byte for byte what versions
//! before references wrote. Chunks that zstd cannot shrink by 5% (JPEG frames) are stored
//! raw, and the next [`RAW_RUN`] chunks of that stream skip the attempt: compressing them
//! again would cost more time than it saves space.

mod read;
mod write;

#[cfg(test)]
mod tests;

use std::path::PathBuf;

pub use read::{BlobReader, OpenSource};
pub use write::{BlobWriter, FinishedBlob, Origin};

/// Chunks stored raw without trying zstd after one that did not compress.
pub const RAW_RUN: u32 = 15;
/// Bytes per index entry of the first layout.
const ENTRY_V1: usize = 20;
/// Bytes per index entry of the second layout.
const ENTRY_V2: usize = 28;
/// Codec of a chunk stored as is.
const CODEC_RAW: u32 = 0;
/// Codec of a chunk stored as one zstd frame.
const CODEC_ZSTD: u32 = 1;
/// Codec of a chunk that is a range of a source log.
const CODEC_SOURCE: u32 = 2;

/// Magic at the start of every blob file, and at the end of one whose chunks it all holds.
pub const MAGIC: &[u8; 8] = b"UGVBLOB1";
/// Magic at the end of a blob file whose index has source references.
const MAGIC_V2: &[u8; 8] = b"UGVBLOB2";

/// Where a payload lives: chunk number, offset and length inside the (decompressed) chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlobRef {
    /// Chunk number (0-based).
    pub chunk: u32,
    /// Byte offset inside the decompressed chunk.
    pub offset: u32,
    /// Payload length.
    pub len: u32,
}

/// One chunk's index entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Entry {
    /// Byte offset in the blob file, or in the source file for [`CODEC_SOURCE`].
    offset: u64,
    /// Bytes held in the blob file (0 for a source range).
    stored: u32,
    /// Bytes of the chunk once loaded.
    raw: u32,
    /// How the chunk is held.
    codec: u32,
    /// Drive source file number of a source range.
    file: u32,
    /// CRC-32 of a source range.
    crc: u32,
}

impl Entry {
    fn encode(&self, v2: bool, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.offset.to_le_bytes());
        for w in [self.stored, self.raw, self.codec] {
            out.extend_from_slice(&w.to_le_bytes());
        }
        if v2 {
            out.extend_from_slice(&self.file.to_le_bytes());
            out.extend_from_slice(&self.crc.to_le_bytes());
        }
    }

    fn decode(c: &[u8]) -> Entry {
        let word = |at: usize| u32::from_le_bytes(c[at..at + 4].try_into().unwrap());
        let v2 = c.len() >= ENTRY_V2;
        Entry {
            offset: u64::from_le_bytes(c[..8].try_into().unwrap()),
            stored: word(8),
            raw: word(12),
            codec: word(16),
            file: if v2 { word(20) } else { 0 },
            crc: if v2 { word(24) } else { 0 },
        }
    }
}

/// Errors of the blob store.
#[derive(Debug, thiserror::Error)]
pub enum BlobError {
    /// I/O failure on the named file.
    #[error("{path}: {source}")]
    Io {
        /// The blob file being read or written.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a complete blob file.
    #[error("{path}: not a complete blob file: {what}")]
    Corrupt {
        /// The blob file (empty when the compression worker stopped).
        path: PathBuf,
        /// What is wrong: bad magic, a truncated chunk or index, a failed decompression.
        what: String,
    },
    /// A reference outside what the file holds.
    #[error("{path}: blob chunk {chunk} offset {offset} len {len} is outside the file's data")]
    BadRef {
        /// The blob file.
        path: PathBuf,
        /// Chunk number (0-based) the reference names.
        chunk: u32,
        /// Byte offset inside the decompressed chunk the reference names.
        offset: u32,
        /// Payload length in bytes the reference names.
        len: u32,
    },
    /// A source log the store references cannot be found or opened.
    #[error("{what}")]
    SourceMissing {
        /// Which log, where it was looked for and what to do.
        what: String,
    },
    /// A source log the store references is not what was ingested any more.
    #[error("{path}: bytes {start}..{end} are not what was ingested ({what}): the log changed after ingest; ingest it again (`ingest --copy-payloads` keeps a copy that does not depend on the log)")]
    SourceChanged {
        /// The source log.
        path: PathBuf,
        /// First byte of the range checked.
        start: u64,
        /// End of the range checked.
        end: u64,
        /// What differs: the CRC, or the file ends early.
        what: String,
    },
}

/// Reads `buf.len()` bytes of `file` at `offset` without moving a shared cursor, so helper
/// threads can read one open file at once.
fn read_at(file: &std::fs::File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileExt;
        file.read_exact_at(buf, offset)
    }
    #[cfg(windows)]
    {
        use std::os::windows::fs::FileExt;
        let mut done = 0;
        while done < buf.len() {
            match file.seek_read(&mut buf[done..], offset + done as u64)? {
                0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
                n => done += n,
            }
        }
        Ok(())
    }
}
