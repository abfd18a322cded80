//! The blob store: heavy payloads (image bytes, LiDAR packets) in zstd-compressed chunks with
//! a chunk index in the footer, so one payload is fetched by decompressing one chunk.
//!
//! Layout (all integers little endian):
//! `b"UGVBLOB1"` · one stored chunk after another · index: per chunk (offset u64, stored
//! size u32, raw size u32, codec u32: 0 = stored raw, 1 = one zstd frame) · chunk count u32 ·
//! `b"UGVBLOB1"`.
//!
//! Chunks that zstd cannot shrink by 5% (JPEG frames) are stored raw, and the next
//! [`RAW_RUN`] chunks of that stream skip the attempt: compressing them again would cost
//! more time than it saves space.

use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Chunks stored raw without trying zstd after one that did not compress.
pub const RAW_RUN: u32 = 15;
/// Bytes per index entry.
const ENTRY: usize = 20;
/// Codec of a chunk stored as is.
const CODEC_RAW: u32 = 0;
/// Codec of a chunk stored as one zstd frame.
const CODEC_ZSTD: u32 = 1;

/// Magic at both ends of a blob file.
pub const MAGIC: &[u8; 8] = b"UGVBLOB1";

/// Where a payload lives: chunk number, offset and length inside the decompressed chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlobRef {
    /// Chunk number (0-based).
    pub chunk: u32,
    /// Byte offset inside the decompressed chunk.
    pub offset: u32,
    /// Payload length.
    pub len: u32,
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
}

/// Appends payloads; full chunks are compressed and written by a worker thread so parsing
/// and compression overlap (two cores: the reader keeps one, zstd gets the other).
pub struct BlobWriter {
    chunk: Vec<u8>,
    target: usize,
    chunks: u32,
    to_worker: Option<std::sync::mpsc::SyncSender<Vec<u8>>>,
    spare: std::sync::mpsc::Receiver<Vec<u8>>,
    worker: Option<std::thread::JoinHandle<Result<(u64, String), BlobError>>>,
}

/// The worker: compresses chunks in arrival order and appends them, then the footer.
fn compress_worker(
    path: PathBuf,
    file: std::fs::File,
    level: i32,
    chunks: std::sync::mpsc::Receiver<Vec<u8>>,
    spare: std::sync::mpsc::SyncSender<Vec<u8>>,
) -> Result<(u64, String), BlobError> {
    let io = |source| BlobError::Io {
        path: path.clone(),
        source,
    };
    let (file, hash) = crate::hash::HashingWriter::new(file);
    let mut out = BufWriter::with_capacity(1 << 20, file);
    out.write_all(MAGIC).map_err(io)?;
    let mut compressor = zstd::bulk::Compressor::new(level).map_err(io)?;
    let mut scratch = Vec::new();
    let mut pos = MAGIC.len() as u64;
    let mut index: Vec<(u64, u32, u32, u32)> = Vec::new();
    let mut raw_left = 0u32;
    for mut chunk in chunks {
        let mut codec = CODEC_RAW;
        if level == 0 {
            // stored raw by request
        } else if raw_left > 0 {
            raw_left -= 1;
        } else {
            scratch.clear();
            scratch.reserve(zstd::zstd_safe::compress_bound(chunk.len()));
            compressor
                .compress_to_buffer(&chunk, &mut scratch)
                .map_err(io)?;
            if scratch.len() * 100 < chunk.len() * 95 {
                codec = CODEC_ZSTD;
            } else {
                raw_left = RAW_RUN;
            }
        }
        let stored: &[u8] = if codec == CODEC_ZSTD {
            &scratch
        } else {
            &chunk
        };
        out.write_all(stored).map_err(io)?;
        index.push((pos, stored.len() as u32, chunk.len() as u32, codec));
        pos += stored.len() as u64;
        chunk.clear();
        // Hand the buffer back for reuse; the writer may already be gone.
        let _ = spare.try_send(chunk);
    }
    let mut footer = Vec::with_capacity(index.len() * ENTRY + 12);
    for (off, c, r, codec) in &index {
        footer.extend_from_slice(&off.to_le_bytes());
        footer.extend_from_slice(&c.to_le_bytes());
        footer.extend_from_slice(&r.to_le_bytes());
        footer.extend_from_slice(&codec.to_le_bytes());
    }
    footer.extend_from_slice(&(index.len() as u32).to_le_bytes());
    footer.extend_from_slice(MAGIC);
    out.write_all(&footer).map_err(io)?;
    out.flush().map_err(io)?;
    drop(out.into_inner().map_err(|e| io(e.into_error()))?);
    Ok(hash.finish())
}

impl BlobWriter {
    /// Creates a blob file; chunks of about `target` bytes compressed at zstd `level`
    /// (0: every chunk stored raw).
    pub fn create(path: &Path, target: usize, level: i32) -> Result<Self, BlobError> {
        let file = std::fs::File::create(path).map_err(|source| BlobError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let target = target.clamp(1 << 12, 1 << 30);
        // Two chunks in flight bound memory at ~3 chunks per stream.
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(2);
        let (spare_tx, spare_rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(2);
        let p = path.to_path_buf();
        let worker = std::thread::Builder::new()
            .name("blob-zstd".into())
            .spawn(move || compress_worker(p, file, level, rx, spare_tx))
            .map_err(|source| BlobError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(BlobWriter {
            chunk: Vec::with_capacity(target + (1 << 16)),
            target,
            chunks: 0,
            to_worker: Some(tx),
            spare: spare_rx,
            worker: Some(worker),
        })
    }

    /// Stores one payload and returns where it went.
    pub fn put(&mut self, bytes: &[u8]) -> Result<BlobRef, BlobError> {
        if !self.chunk.is_empty() && self.chunk.len() + bytes.len() > self.target {
            self.flush_chunk()?;
        }
        let r = BlobRef {
            chunk: self.chunks,
            offset: self.chunk.len() as u32,
            len: bytes.len() as u32,
        };
        self.chunk.extend_from_slice(bytes);
        Ok(r)
    }

    fn flush_chunk(&mut self) -> Result<(), BlobError> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let next = self
            .spare
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(self.target + (1 << 16)));
        let full = std::mem::replace(&mut self.chunk, next);
        let sent = self
            .to_worker
            .as_ref()
            .is_some_and(|tx| tx.send(full).is_ok());
        if !sent {
            // The worker stopped: its error says why.
            return Err(self.join().err().unwrap_or_else(|| BlobError::Corrupt {
                path: PathBuf::new(),
                what: "compression worker stopped".into(),
            }));
        }
        self.chunks += 1;
        Ok(())
    }

    fn join(&mut self) -> Result<(u64, String), BlobError> {
        self.to_worker.take();
        match self.worker.take() {
            Some(h) => h.join().expect("blob worker does not panic"),
            None => Ok((0, String::new())),
        }
    }

    /// Writes the last chunk and the footer; returns (chunks, bytes on disk, file sha256).
    pub fn finish(mut self) -> Result<(u32, u64, String), BlobError> {
        self.flush_chunk()?;
        let (size, sha) = self.join()?;
        Ok((self.chunks, size, sha))
    }
}

impl Drop for BlobWriter {
    fn drop(&mut self) {
        let _ = self.join();
    }
}

/// Reads payloads back, caching the last decompressed chunk.
pub struct BlobReader {
    path: PathBuf,
    file: std::fs::File,
    index: Vec<Entry>,
    /// Chunk whose bytes `data` holds.
    cached: Option<u32>,
    /// The decompressed chunk; reused, so reading a drive does not allocate (and page-fault)
    /// a fresh chunk-sized buffer per chunk.
    data: Vec<u8>,
    /// The compressed bytes of the chunk being loaded; reused likewise.
    comp: Vec<u8>,
    /// One decompression context for the whole file.
    dctx: Option<zstd::bulk::Decompressor<'static>>,
    /// The helpers loading the next chunks, when reading front to back.
    ahead: Option<ReadAhead>,
    /// Chunks served from read-ahead (tests check the helpers are really used).
    #[cfg(test)]
    ahead_hits: u32,
}

/// A chunk index entry: offset, stored size, raw size, codec.
type Entry = (u64, u32, u32, u32);

/// Loads chunk `n` (entry `e`) of `file` into `data`, decompressing through `comp`.
fn load_chunk(
    path: &Path,
    file: &mut std::fs::File,
    n: u32,
    e: Entry,
    data: &mut Vec<u8>,
    comp: &mut Vec<u8>,
    dctx: &mut Option<zstd::bulk::Decompressor<'static>>,
) -> Result<(), BlobError> {
    let (off, csize, rsize, codec) = e;
    let io = |source| BlobError::Io {
        path: path.to_path_buf(),
        source,
    };
    let corrupt = |what: String| BlobError::Corrupt {
        path: path.to_path_buf(),
        what,
    };
    let target = if codec == CODEC_RAW {
        &mut *data
    } else {
        &mut *comp
    };
    target.resize(csize as usize, 0);
    file.seek(SeekFrom::Start(off)).map_err(io)?;
    file.read_exact(target).map_err(io)?;
    if codec != CODEC_RAW {
        let dctx = match dctx {
            Some(d) => d,
            None => dctx.insert(zstd::bulk::Decompressor::new().map_err(io)?),
        };
        data.clear();
        data.reserve(rsize as usize);
        // Writes into the spare capacity: no zeroing, and never past `rsize`.
        dctx.decompress_to_buffer(&comp[..], data)
            .map_err(|e| corrupt(format!("chunk {n} does not decompress: {e}")))?;
    }
    if data.len() != rsize as usize {
        return Err(corrupt(format!(
            "chunk {n} decompressed to {} bytes, index says {rsize}",
            data.len()
        )));
    }
    Ok(())
}

/// Helper threads that load the chunks after the current one while the caller works on the
/// current one: a front-to-back pass (the dataset plan's LiDAR scan) then decompresses on
/// both cores. Chunk `n` is always loaded by helper `n % AHEAD`.
struct ReadAhead {
    helpers: Vec<Helper>,
}

/// Chunks loaded ahead of the one in use (one helper thread each).
const AHEAD: usize = 2;

/// One read-ahead thread, with its own file handle and decompression context.
struct Helper {
    /// Requests: chunk number, its index entry and a buffer to reuse.
    tx: Option<std::sync::mpsc::SyncSender<(u32, Entry, Vec<u8>)>>,
    rx: std::sync::mpsc::Receiver<(u32, Result<Vec<u8>, BlobError>)>,
    /// The chunk requested and not yet received.
    pending: Option<u32>,
    /// A buffer to hand to the next request.
    spare: Vec<u8>,
    worker: Option<std::thread::JoinHandle<()>>,
}

impl ReadAhead {
    fn start(path: &Path) -> Result<ReadAhead, BlobError> {
        let helpers = (0..AHEAD)
            .map(|_| Helper::start(path))
            .collect::<Result<_, _>>()?;
        Ok(ReadAhead { helpers })
    }

    /// The bytes of chunk `n` if they were loaded ahead (an unwanted chunk loaded ahead by
    /// the same helper is dropped).
    fn take(&mut self, n: u32) -> Option<Result<Vec<u8>, BlobError>> {
        self.helpers[n as usize % AHEAD].take(n)
    }

    /// Hands back the buffer of a chunk no longer in use.
    fn recycle(&mut self, n: u32, buf: Vec<u8>) {
        self.helpers[n as usize % AHEAD].spare = buf;
    }

    /// Asks for the chunks after `n` in `index` that no helper is loading yet.
    fn request_after(&mut self, n: u32, index: &[Entry]) {
        for next in (n as usize + 1..index.len()).take(AHEAD) {
            self.helpers[next % AHEAD].request(next as u32, index[next]);
        }
    }
}

impl Helper {
    fn start(path: &Path) -> Result<Helper, BlobError> {
        let io = |source| BlobError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let (tx, req) = std::sync::mpsc::sync_channel::<(u32, Entry, Vec<u8>)>(1);
        let (done, rx) = std::sync::mpsc::sync_channel(1);
        let path_buf = path.to_path_buf();
        let worker = std::thread::Builder::new()
            .name("blob-read-ahead".into())
            .spawn(move || {
                let (mut comp, mut dctx) = (Vec::new(), None);
                for (n, entry, mut data) in req {
                    let r = load_chunk(
                        &path_buf, &mut file, n, entry, &mut data, &mut comp, &mut dctx,
                    );
                    if done.send((n, r.map(|()| data))).is_err() {
                        return;
                    }
                }
            })
            .map_err(io)?;
        Ok(Helper {
            tx: Some(tx),
            rx,
            pending: None,
            spare: Vec::new(),
            worker: Some(worker),
        })
    }

    /// Asks for chunk `n` (index entry `e`) unless a request is outstanding.
    fn request(&mut self, n: u32, e: Entry) {
        if self.pending.is_some() {
            return;
        }
        if let Some(tx) = &self.tx {
            if tx.send((n, e, std::mem::take(&mut self.spare))).is_ok() {
                self.pending = Some(n);
            }
        }
    }

    /// The outstanding chunk's bytes, if it is `n`; any other outstanding chunk is dropped.
    fn take(&mut self, n: u32) -> Option<Result<Vec<u8>, BlobError>> {
        let p = self.pending.take()?;
        let (got, r) = self.rx.recv().ok()?;
        debug_assert_eq!(got, p);
        if p == n {
            Some(r)
        } else {
            if let Ok(buf) = r {
                self.spare = buf;
            }
            None
        }
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        // Closing the request channel ends the helper's loop; its one reply has room.
        self.tx = None;
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

impl BlobReader {
    /// Opens a blob file and loads its chunk index.
    pub fn open(path: &Path) -> Result<Self, BlobError> {
        let io = |source| BlobError::Io {
            path: path.to_path_buf(),
            source,
        };
        let corrupt = |what: &str| BlobError::Corrupt {
            path: path.to_path_buf(),
            what: what.into(),
        };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        if len < 20 {
            return Err(corrupt("shorter than header and footer"));
        }
        let mut head = [0u8; 8];
        file.read_exact(&mut head).map_err(io)?;
        let mut tail = [0u8; 12];
        file.seek(SeekFrom::End(-12)).map_err(io)?;
        file.read_exact(&mut tail).map_err(io)?;
        if &head != MAGIC || &tail[4..] != MAGIC {
            return Err(corrupt("missing UGVBLOB1 magic (file cut short?)"));
        }
        let n = u32::from_le_bytes(tail[..4].try_into().unwrap()) as u64;
        let index_len = n * ENTRY as u64;
        if index_len + 20 > len {
            return Err(corrupt("chunk index larger than the file"));
        }
        file.seek(SeekFrom::End(-12 - index_len as i64))
            .map_err(io)?;
        let mut raw = vec![0u8; index_len as usize];
        file.read_exact(&mut raw).map_err(io)?;
        let data_end = len - 12 - index_len;
        let word = |c: &[u8], at: usize| u32::from_le_bytes(c[at..at + 4].try_into().unwrap());
        let index: Vec<(u64, u32, u32, u32)> = raw
            .chunks_exact(ENTRY)
            .map(|c| {
                (
                    u64::from_le_bytes(c[..8].try_into().unwrap()),
                    word(c, 8),
                    word(c, 12),
                    word(c, 16),
                )
            })
            .collect();
        if index.iter().any(|&(o, c, r, codec)| {
            o < 8 || o + c as u64 > data_end || codec > CODEC_ZSTD || (codec == CODEC_RAW && c != r)
        }) {
            return Err(corrupt(
                "chunk index points outside the data or names an unknown codec",
            ));
        }
        Ok(BlobReader {
            path: path.to_path_buf(),
            file,
            index,
            cached: None,
            data: Vec::new(),
            comp: Vec::new(),
            dctx: None,
            ahead: None,
            #[cfg(test)]
            ahead_hits: 0,
        })
    }

    /// Loads the next two chunks on helper threads whenever a chunk is loaded, for
    /// callers that read the file front to back. The bytes returned are the same; random access still
    /// works (an unwanted chunk read ahead is dropped).
    pub fn read_ahead(&mut self) -> Result<(), BlobError> {
        if self.ahead.is_none() && self.index.len() > 1 {
            self.ahead = Some(ReadAhead::start(&self.path)?);
        }
        Ok(())
    }

    /// Number of chunks.
    pub fn chunks(&self) -> usize {
        self.index.len()
    }

    /// Fetches one payload.
    pub fn get(&mut self, r: BlobRef) -> Result<&[u8], BlobError> {
        let bad = || BlobError::BadRef {
            path: self.path.clone(),
            chunk: r.chunk,
            offset: r.offset,
            len: r.len,
        };
        let &(off, csize, rsize, codec) = self.index.get(r.chunk as usize).ok_or_else(bad)?;
        if r.offset as u64 + r.len as u64 > rsize as u64 {
            return Err(bad());
        }
        if self.cached != Some(r.chunk) {
            let previous = self.cached.take();
            let entry = (off, csize, rsize, codec);
            match self.ahead.as_mut().and_then(|a| a.take(r.chunk)) {
                Some(loaded) => {
                    let old = std::mem::replace(&mut self.data, loaded?);
                    #[cfg(test)]
                    {
                        self.ahead_hits += 1;
                    }
                    if let (Some(a), Some(p)) = (self.ahead.as_mut(), previous) {
                        // The helper that loaded the chunk before serves the one after next.
                        a.recycle(p, old);
                    }
                }
                None => load_chunk(
                    &self.path,
                    &mut self.file,
                    r.chunk,
                    entry,
                    &mut self.data,
                    &mut self.comp,
                    &mut self.dctx,
                )?,
            }
            self.cached = Some(r.chunk);
            if let Some(a) = self.ahead.as_mut() {
                a.request_after(r.chunk, &self.index);
            }
        }
        let data = &self.data;
        Ok(&data[r.offset as usize..(r.offset + r.len) as usize])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_across_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.ublob");
        let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
        let payloads: Vec<Vec<u8>> = (0..200u32)
            .map(|i| (0..(i * 37 % 1500)).map(|j| (i ^ j) as u8).collect())
            .collect();
        let refs: Vec<BlobRef> = payloads.iter().map(|p| w.put(p).unwrap()).collect();
        let (chunks, size, sha) = w.finish().unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().len(), size);
        assert_eq!(crate::hash::sha256_file(&p).unwrap().1, sha);
        assert!(chunks > 10);
        let mut r = BlobReader::open(&p).unwrap();
        assert_eq!(r.chunks(), chunks as usize);
        for (i, rf) in refs.iter().enumerate().rev() {
            assert_eq!(r.get(*rf).unwrap(), &payloads[i][..]);
        }
        let bad = BlobRef {
            chunk: chunks,
            offset: 0,
            len: 1,
        };
        assert!(r.get(bad).is_err());
    }

    #[test]
    fn read_ahead_returns_the_same_bytes_in_any_order() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.ublob");
        let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
        let payloads: Vec<Vec<u8>> = (0..300u32)
            .map(|i| (0..(i * 53 % 1700)).map(|j| ((i * 7) ^ j) as u8).collect())
            .collect();
        let refs: Vec<BlobRef> = payloads.iter().map(|p| w.put(p).unwrap()).collect();
        let (chunks, _, _) = w.finish().unwrap();
        assert!(chunks > 20);
        let mut r = BlobReader::open(&p).unwrap();
        r.read_ahead().unwrap();
        for (i, rf) in refs.iter().enumerate() {
            assert_eq!(r.get(*rf).unwrap(), &payloads[i][..], "forward {i}");
        }
        // Every chunk after the first came from a helper.
        assert_eq!(r.ahead_hits, chunks - 1);
        // Out of order (chunks read ahead and never wanted are dropped), then forward again.
        let order: Vec<usize> = (0..refs.len())
            .rev()
            .step_by(7)
            .chain(0..refs.len())
            .collect();
        for i in order {
            assert_eq!(r.get(refs[i]).unwrap(), &payloads[i][..], "mixed {i}");
        }
        drop(r); // joins the helpers
    }

    #[test]
    fn a_damaged_chunk_read_ahead_fails_when_it_is_wanted() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.ublob");
        let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
        // Compressible payloads: every chunk is a zstd frame.
        let payloads: Vec<Vec<u8>> = (0..200u32).map(|i| vec![(i % 7) as u8; 900]).collect();
        let refs: Vec<BlobRef> = payloads.iter().map(|p| w.put(p).unwrap()).collect();
        w.finish().unwrap();
        let clean = BlobReader::open(&p).unwrap();
        let victim = 5u32;
        let (off, csize, _, codec) = clean.index[victim as usize];
        assert_eq!(codec, CODEC_ZSTD);
        let mut bytes = std::fs::read(&p).unwrap();
        for b in &mut bytes[off as usize..(off + csize as u64) as usize] {
            *b ^= 0xA5;
        }
        std::fs::write(&p, &bytes).unwrap();
        let mut r = BlobReader::open(&p).unwrap();
        r.read_ahead().unwrap();
        for (i, rf) in refs.iter().enumerate() {
            match r.get(*rf) {
                Ok(got) => {
                    assert_ne!(rf.chunk, victim, "payload {i}");
                    assert_eq!(got, &payloads[i][..]);
                }
                Err(e) => {
                    assert_eq!(rf.chunk, victim, "payload {i}: {e}");
                    assert!(e.to_string().contains("chunk 5"), "{e}");
                }
            }
        }
    }

    #[test]
    fn incompressible_chunks_are_stored_raw() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.ublob");
        let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
        // xorshift noise does not compress; zeros do
        let mut x = 0x9e3779b97f4a7c15u64;
        let mut noise = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        };
        let payloads: Vec<Vec<u8>> = (0..240)
            .map(|i| {
                if i < 40 {
                    (0..1000).map(|_| noise()).collect()
                } else {
                    vec![0u8; 1000]
                }
            })
            .collect();
        let refs: Vec<BlobRef> = payloads.iter().map(|p| w.put(p).unwrap()).collect();
        let (_, size, _) = w.finish().unwrap();
        let raw: usize = payloads.iter().map(|p| p.len()).sum();
        assert!(size as usize > 40 * 1000, "noise is stored raw");
        assert!((size as usize) < raw / 2, "zeros compress");
        let mut r = BlobReader::open(&p).unwrap();
        let codecs: Vec<u32> = r.index.iter().map(|e| e.3).collect();
        assert_eq!(codecs[0], CODEC_RAW);
        assert_eq!(
            *codecs.last().unwrap(),
            CODEC_ZSTD,
            "zeros after the raw run compress: {codecs:?}"
        );
        for (i, rf) in refs.iter().enumerate() {
            assert_eq!(r.get(*rf).unwrap(), &payloads[i][..]);
        }
    }

    #[test]
    fn truncated_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.ublob");
        let mut w = BlobWriter::create(&p, 4096, 1).unwrap();
        w.put(&[1, 2, 3]).unwrap();
        w.finish().unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 3]).unwrap();
        let e = BlobReader::open(&p).err().unwrap().to_string();
        assert!(e.contains("not a complete blob file"), "{e}");
    }
}
