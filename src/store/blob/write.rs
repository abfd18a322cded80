//! Writing a blob file: payloads are appended to chunks (or referenced in the source log
//! they came from), and a worker thread compresses, checksums and writes the chunks.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::Arc;

use super::{
    BlobError, BlobRef, Entry, CODEC_RAW, CODEC_SOURCE, CODEC_ZSTD, ENTRY_V1, ENTRY_V2, MAGIC,
    MAGIC_V2, RAW_RUN,
};

/// A payload further than this past the end of the current source range starts a new range:
/// ranges then cover little besides their payloads, so loading one reads (and checks) little
/// of the other topics' bytes in between.
const SPAN_GAP: u64 = 64 << 10;

/// Where the payloads of one log can be referenced instead of copied: the log reader's
/// [`ugv_formats::Locator`] and, for each of the reader's files, its drive file number and
/// path.
#[derive(Debug, Clone)]
pub struct Origin {
    locator: Arc<ugv_formats::Locator>,
    files: Arc<[(u32, Arc<Path>)]>,
}

impl Origin {
    /// `files[i]` is the drive file number and the path of the reader's `paths()[i]`.
    pub fn new(locator: ugv_formats::Locator, files: Vec<(u32, PathBuf)>) -> Origin {
        Origin {
            locator: Arc::new(locator),
            files: files.into_iter().map(|(n, p)| (n, Arc::from(p))).collect(),
        }
    }

    /// The drive file number, path and offset of `bytes`, when they lie in the log.
    fn locate(&self, bytes: &[u8]) -> Option<(u32, &Arc<Path>, u64)> {
        let (i, off) = self.locator.locate(bytes)?;
        let (file, path) = self.files.get(i)?;
        Some((*file, path, off))
    }
}

/// The source range being gathered into one chunk.
struct Span {
    no: u32,
    file: u32,
    path: Arc<Path>,
    start: u64,
    end: u64,
}

/// Work for the writer's worker thread.
enum Job {
    /// Chunk `no`, held in the file.
    Held(u32, Vec<u8>),
    /// Chunk `no`, a range of a source log: read back and checksummed by the worker.
    Source(Span),
}

/// A finished blob file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FinishedBlob {
    /// Chunks in the index.
    pub chunks: u32,
    /// Bytes on disk.
    pub size: u64,
    /// sha256 of the file.
    pub sha256: String,
    /// Drive source file numbers its chunks reference.
    pub sources: BTreeSet<u32>,
}

/// Appends payloads; full chunks are compressed and written by a worker thread so parsing
/// and compression overlap (two cores: the reader keeps one, zstd gets the other).
pub struct BlobWriter {
    chunk: Vec<u8>,
    target: usize,
    /// Number of the chunk `chunk` fills, once it has a payload.
    held_no: Option<u32>,
    /// The source range being gathered.
    span: Option<Span>,
    /// Next chunk number to hand out.
    next: u32,
    origin: Option<Origin>,
    sources: BTreeSet<u32>,
    /// Jobs, each with the number of chunks handed out when it was sent.
    to_worker: Option<SyncSender<(Job, u32)>>,
    spare: Receiver<Vec<u8>>,
    worker: Option<std::thread::JoinHandle<Result<(u64, String), BlobError>>>,
}

/// An input the worker checksums source ranges of, and a buffer to read them through.
struct SourceLog {
    file: std::fs::File,
    /// Its size when opened: a range past it means the log changed under the ingest.
    len: u64,
}

/// The chunk index while the file is written: entries leave memory for a spool file beside
/// the blob file as soon as every entry before them is known (chunks are numbered when opened
/// and written when full, so a few arrive early), and are copied behind the chunks at the
/// end. Held in a map, an hour-long drive's indexes were 8 MB of ingest's peak RSS (a camera
/// frame between two point clouds is a chunk of its own: 108,000 an hour).
struct IndexSpool {
    path: PathBuf,
    out: BufWriter<std::fs::File>,
    /// Entries that arrived before an earlier one.
    early: BTreeMap<u32, Entry>,
    /// Entries spooled (all numbers below this).
    done: u32,
    /// Whether any entry is a source range (the second layout).
    sources: bool,
    /// One encoded entry.
    buf: Vec<u8>,
}

impl IndexSpool {
    fn create(blob: &Path) -> Result<IndexSpool, BlobError> {
        let mut name = blob.as_os_str().to_owned();
        name.push(".index-spool");
        let path = PathBuf::from(name);
        let file = std::fs::File::create(&path).map_err(|source| BlobError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(IndexSpool {
            path,
            out: BufWriter::with_capacity(64 << 10, file),
            early: BTreeMap::new(),
            done: 0,
            sources: false,
            buf: Vec::with_capacity(ENTRY_V2),
        })
    }

    fn io(&self) -> impl Fn(std::io::Error) -> BlobError + '_ {
        |source| BlobError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Records chunk `no`'s entry (each number once).
    fn put(&mut self, no: u32, e: Entry) -> Result<(), BlobError> {
        self.sources |= e.codec == CODEC_SOURCE;
        self.early.insert(no, e);
        while let Some(e) = self.early.remove(&self.done) {
            self.buf.clear();
            e.encode(true, &mut self.buf);
            let r = self.out.write_all(&self.buf);
            r.map_err(self.io())?;
            self.done += 1;
        }
        Ok(())
    }

    /// Appends the whole index to `out`, in the first layout when no entry is a source
    /// range, and removes the spool; returns the entry count and whether it used the second
    /// layout.
    fn copy_into(mut self, out: &mut impl Write) -> Result<(u32, bool), BlobError> {
        if !self.early.is_empty() {
            return Err(BlobError::Corrupt {
                path: self.path.clone(),
                what: format!("chunk {} was handed out and never written", self.done),
            });
        }
        let r = self.out.flush();
        r.map_err(self.io())?;
        let spool = std::fs::File::open(&self.path).map_err(self.io())?;
        let mut entries = std::io::BufReader::with_capacity(64 << 10, spool);
        let mut e = [0u8; ENTRY_V2];
        let keep = if self.sources { ENTRY_V2 } else { ENTRY_V1 };
        for _ in 0..self.done {
            let r = entries.read_exact(&mut e);
            r.map_err(self.io())?;
            // The first layout is the second without its last two words.
            out.write_all(&e[..keep]).map_err(self.io())?;
        }
        drop(entries);
        let _ = std::fs::remove_file(&self.path);
        Ok((self.done, self.sources))
    }
}

/// The worker's state: the output, the index so far and what it needs to fill it.
struct Worker {
    path: PathBuf,
    out: BufWriter<crate::hash::HashingWriter<std::fs::File>>,
    pos: u64,
    index: IndexSpool,
    level: i32,
    raw_left: u32,
    compressor: zstd::bulk::Compressor<'static>,
    scratch: Vec<u8>,
    /// The inputs, open, to checksum source ranges.
    logs: BTreeMap<u32, SourceLog>,
    /// What a source range is read through, [`crate::hash::READ_STEP`] bytes at a time.
    range_buf: Vec<u8>,
    hash: crate::hash::HashHandle,
}

impl Worker {
    fn io(&self) -> impl Fn(std::io::Error) -> BlobError + '_ {
        |source| BlobError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Compresses (or not) and appends a held chunk.
    fn held(&mut self, no: u32, chunk: &[u8]) -> Result<(), BlobError> {
        let mut codec = CODEC_RAW;
        if self.level == 0 {
            // stored raw by request
        } else if self.raw_left > 0 {
            self.raw_left -= 1;
        } else {
            self.scratch.clear();
            self.scratch
                .reserve(zstd::zstd_safe::compress_bound(chunk.len()));
            let r = self.compressor.compress_to_buffer(chunk, &mut self.scratch);
            r.map_err(self.io())?;
            if self.scratch.len() * 100 < chunk.len() * 95 {
                codec = CODEC_ZSTD;
            } else {
                self.raw_left = RAW_RUN;
            }
        }
        let stored: &[u8] = if codec == CODEC_ZSTD {
            &self.scratch
        } else {
            chunk
        };
        let r = self.out.write_all(stored);
        r.map_err(self.io())?;
        let entry = Entry {
            offset: self.pos,
            stored: stored.len() as u32,
            raw: chunk.len() as u32,
            codec,
            file: 0,
            crc: 0,
        };
        self.pos += stored.len() as u64;
        self.index.put(no, entry)
    }

    /// Records a source range with its CRC, which a reader checks before using the range.
    /// The range is read with `pread` in [`crate::hash::READ_STEP`] pieces (its pages are in
    /// the page cache: the log is being read), so the copy stays in the core's cache: on the
    /// 655 MB peer bag 0.10 s against 0.29 s through a mapping (page faults) and 0.31 s with
    /// one read per range (point clouds of ~100 KB and more stream the copy through memory).
    fn source(&mut self, s: Span) -> Result<(), BlobError> {
        use std::os::unix::fs::FileExt;
        let io = |source| BlobError::Io {
            path: s.path.to_path_buf(),
            source,
        };
        let log = match self.logs.entry(s.file) {
            std::collections::btree_map::Entry::Occupied(o) => o.into_mut(),
            std::collections::btree_map::Entry::Vacant(v) => {
                let file = std::fs::File::open(&s.path).map_err(io)?;
                let len = file.metadata().map_err(io)?.len();
                v.insert(SourceLog { file, len })
            }
        };
        let changed = |what: String| BlobError::SourceChanged {
            path: s.path.to_path_buf(),
            start: s.start,
            end: s.end,
            what,
        };
        if s.end > log.len {
            return Err(changed(format!("the file is {} bytes now", log.len)));
        }
        let mut crc = crc32fast::Hasher::new();
        let mut at = s.start;
        while at < s.end {
            let want = ((s.end - at) as usize).min(self.range_buf.len());
            let n = match log.file.read_at(&mut self.range_buf[..want], at) {
                Ok(0) => return Err(changed(format!("it ends at byte {at} now"))),
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(io(e)),
            };
            crc.update(&self.range_buf[..n]);
            at += n as u64;
        }
        let crc = crc.finalize();
        let entry = Entry {
            offset: s.start,
            stored: 0,
            raw: (s.end - s.start) as u32,
            codec: CODEC_SOURCE,
            file: s.file,
            crc,
        };
        self.index.put(s.no, entry)
    }

    /// Writes the index and the trailer; returns (bytes on disk, sha256).
    fn finish(mut self, chunks: u32) -> Result<(u64, String), BlobError> {
        let (n, v2) = self.index.copy_into(&mut self.out)?;
        if n != chunks {
            return Err(BlobError::Corrupt {
                path: self.path.clone(),
                what: format!("{chunks} chunks handed out, {n} written"),
            });
        }
        let mut footer = Vec::with_capacity(12);
        footer.extend_from_slice(&n.to_le_bytes());
        footer.extend_from_slice(if v2 { MAGIC_V2 } else { MAGIC });
        let r = self.out.write_all(&footer).and_then(|()| self.out.flush());
        let path = self.path;
        r.map_err(|source| BlobError::Io {
            path: path.clone(),
            source,
        })?;
        let file = self.out.into_inner().map_err(|e| BlobError::Io {
            path,
            source: e.into_error(),
        })?;
        drop(file);
        Ok(self.hash.finish())
    }
}

/// The worker: handles jobs in arrival order, then writes the index.
fn run_worker(
    path: PathBuf,
    file: std::fs::File,
    level: i32,
    jobs: Receiver<(Job, u32)>,
    spare: SyncSender<Vec<u8>>,
) -> Result<(u64, String), BlobError> {
    let io = |source| BlobError::Io {
        path: path.clone(),
        source,
    };
    let (file, hash) = crate::hash::HashingWriter::new(file);
    let mut out = BufWriter::with_capacity(1 << 20, file);
    out.write_all(MAGIC).map_err(io)?;
    let compressor = zstd::bulk::Compressor::new(level).map_err(io)?;
    let mut w = Worker {
        path: path.clone(),
        out,
        pos: MAGIC.len() as u64,
        index: IndexSpool::create(&path)?,
        level,
        raw_left: 0,
        compressor,
        scratch: Vec::new(),
        logs: BTreeMap::new(),
        range_buf: vec![0; crate::hash::READ_STEP],
        hash,
    };
    let mut chunks = 0;
    for (job, handed_out) in jobs {
        chunks = handed_out;
        match job {
            Job::Held(no, mut chunk) => {
                w.held(no, &chunk)?;
                chunk.clear();
                // Hand the buffer back for reuse; the writer may already be gone.
                let _ = spare.try_send(chunk);
            }
            Job::Source(s) => w.source(s)?,
        }
    }
    w.finish(chunks)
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
        let (tx, rx) = std::sync::mpsc::sync_channel::<(Job, u32)>(2);
        let (spare_tx, spare_rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(2);
        let p = path.to_path_buf();
        let worker = std::thread::Builder::new()
            .name("blob-zstd".into())
            .spawn(move || run_worker(p, file, level, rx, spare_tx))
            .map_err(|source| BlobError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(BlobWriter {
            chunk: Vec::with_capacity(target + (1 << 16)),
            target,
            held_no: None,
            span: None,
            next: 0,
            origin: None,
            sources: BTreeSet::new(),
            to_worker: Some(tx),
            spare: spare_rx,
            worker: Some(worker),
        })
    }

    /// Payloads put from now on that lie verbatim in this log are referenced instead of
    /// copied (`None`: every payload is copied).
    pub fn set_origin(&mut self, origin: Option<Origin>) -> Result<(), BlobError> {
        self.flush_span()?;
        self.origin = origin;
        Ok(())
    }

    /// Stores one payload and returns where it went.
    pub fn put(&mut self, bytes: &[u8]) -> Result<BlobRef, BlobError> {
        let located = self
            .origin
            .as_ref()
            .and_then(|o| o.locate(bytes))
            .map(|(file, path, off)| (file, path.clone(), off));
        if let Some((file, path, off)) = located {
            return self.put_source(file, path, off, bytes.len() as u32);
        }
        if !self.chunk.is_empty() && self.chunk.len() + bytes.len() > self.target {
            self.flush_held()?;
        }
        let no = match self.held_no {
            Some(n) => n,
            None => {
                self.next += 1;
                *self.held_no.insert(self.next - 1)
            }
        };
        let r = BlobRef {
            chunk: no,
            offset: self.chunk.len() as u32,
            len: bytes.len() as u32,
        };
        self.chunk.extend_from_slice(bytes);
        Ok(r)
    }

    /// References `len` bytes at `off` of drive file `file`, extending the current range
    /// when they follow it closely.
    fn put_source(
        &mut self,
        file: u32,
        path: Arc<Path>,
        off: u64,
        len: u32,
    ) -> Result<BlobRef, BlobError> {
        let end = off + len as u64;
        let fits = |s: &Span| {
            s.file == file
                && off >= s.start
                && off <= s.end + SPAN_GAP
                && end - s.start <= self.target as u64
        };
        if self.span.as_ref().is_some_and(|s| !fits(s)) {
            self.flush_span()?;
        }
        let span = match &mut self.span {
            Some(s) => s,
            None => {
                self.next += 1;
                self.sources.insert(file);
                self.span.insert(Span {
                    no: self.next - 1,
                    file,
                    path,
                    start: off,
                    end,
                })
            }
        };
        span.end = span.end.max(end);
        Ok(BlobRef {
            chunk: span.no,
            offset: (off - span.start) as u32,
            len,
        })
    }

    fn send(&mut self, job: Job) -> Result<(), BlobError> {
        let sent = self
            .to_worker
            .as_ref()
            .is_some_and(|tx| tx.send((job, self.next)).is_ok());
        if !sent {
            // The worker stopped: its error says why.
            return Err(self.join().err().unwrap_or_else(|| BlobError::Corrupt {
                path: PathBuf::new(),
                what: "compression worker stopped".into(),
            }));
        }
        Ok(())
    }

    fn flush_held(&mut self) -> Result<(), BlobError> {
        let Some(no) = self.held_no.take() else {
            return Ok(());
        };
        let next = self
            .spare
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(self.target + (1 << 16)));
        let full = std::mem::replace(&mut self.chunk, next);
        self.send(Job::Held(no, full))
    }

    fn flush_span(&mut self) -> Result<(), BlobError> {
        match self.span.take() {
            Some(s) => self.send(Job::Source(s)),
            None => Ok(()),
        }
    }

    fn join(&mut self) -> Result<(u64, String), BlobError> {
        self.to_worker.take();
        match self.worker.take() {
            Some(h) => h.join().expect("blob worker does not panic"),
            None => Ok((0, String::new())),
        }
    }

    /// Writes the last chunks and the index.
    pub fn finish(mut self) -> Result<FinishedBlob, BlobError> {
        self.flush_held()?;
        self.flush_span()?;
        let (size, sha256) = self.join()?;
        Ok(FinishedBlob {
            chunks: self.next,
            size,
            sha256,
            sources: std::mem::take(&mut self.sources),
        })
    }
}

impl Drop for BlobWriter {
    fn drop(&mut self) {
        let _ = self.join();
    }
}
