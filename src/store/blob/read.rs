//! Reading payloads back from a blob file, and from the source logs its chunks reference.

use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::{
    read_at, BlobError, BlobRef, Entry, CODEC_RAW, CODEC_SOURCE, CODEC_ZSTD, ENTRY_V1, ENTRY_V2,
    MAGIC, MAGIC_V2,
};

/// A source log a blob file references, found and opened (by the drive store, which knows
/// where its logs are).
#[derive(Debug)]
pub struct OpenSource {
    /// Where it was found.
    pub path: PathBuf,
    /// The open file.
    pub file: std::fs::File,
}

/// The source logs of one blob file, by drive file number.
type Sources = Arc<BTreeMap<u32, OpenSource>>;

/// Reads payloads back, caching the last loaded chunk.
pub struct BlobReader {
    path: PathBuf,
    file: std::fs::File,
    index: Vec<Entry>,
    sources: Sources,
    /// Chunk whose bytes `data` holds.
    cached: Option<u32>,
    /// The loaded chunk; reused, so reading a drive does not allocate (and page-fault) a
    /// fresh chunk-sized buffer per chunk.
    data: Vec<u8>,
    /// The compressed bytes of the chunk being loaded; reused likewise.
    comp: Vec<u8>,
    /// One decompression context for the whole file.
    dctx: Option<zstd::bulk::Decompressor<'static>>,
    /// The helpers loading the next chunks, when reading front to back.
    ahead: Option<ReadAhead>,
    /// Chunks served from read-ahead (tests check the helpers are really used).
    #[cfg(test)]
    pub(super) ahead_hits: u32,
}

/// What loading a chunk needs besides its entry: the blob file and its source logs.
struct Files<'a> {
    path: &'a Path,
    file: &'a std::fs::File,
    sources: &'a BTreeMap<u32, OpenSource>,
}

/// Loads chunk `n` (entry `e`) into `data`, decompressing through `comp`; a source range is
/// read from its log and must match the CRC taken at ingest.
fn load_chunk(
    f: &Files<'_>,
    n: u32,
    e: Entry,
    data: &mut Vec<u8>,
    comp: &mut Vec<u8>,
    dctx: &mut Option<zstd::bulk::Decompressor<'static>>,
) -> Result<(), BlobError> {
    let io = |source| BlobError::Io {
        path: f.path.to_path_buf(),
        source,
    };
    let corrupt = |what: String| BlobError::Corrupt {
        path: f.path.to_path_buf(),
        what,
    };
    if e.codec == CODEC_SOURCE {
        let src = f
            .sources
            .get(&e.file)
            .expect("every referenced log is opened with the blob file");
        data.resize(e.raw as usize, 0);
        let changed = |what: String| BlobError::SourceChanged {
            path: src.path.clone(),
            start: e.offset,
            end: e.offset + e.raw as u64,
            what,
        };
        match read_at(&src.file, data, e.offset) {
            Ok(()) => {}
            Err(err) if err.kind() == std::io::ErrorKind::UnexpectedEof => {
                return Err(changed("the file ends before them".into()))
            }
            Err(source) => {
                return Err(BlobError::Io {
                    path: src.path.clone(),
                    source,
                })
            }
        }
        let crc = crc32fast::hash(data);
        if crc != e.crc {
            return Err(changed(format!(
                "CRC-32 {crc:08x}, {:08x} at ingest",
                e.crc
            )));
        }
        return Ok(());
    }
    let target = if e.codec == CODEC_RAW {
        &mut *data
    } else {
        &mut *comp
    };
    target.resize(e.stored as usize, 0);
    read_at(f.file, target, e.offset).map_err(io)?;
    if e.codec != CODEC_RAW {
        let dctx = match dctx {
            Some(d) => d,
            None => dctx.insert(zstd::bulk::Decompressor::new().map_err(io)?),
        };
        data.clear();
        data.reserve(e.raw as usize);
        // Writes into the spare capacity: no zeroing, and never past `raw`.
        dctx.decompress_to_buffer(&comp[..], data)
            .map_err(|err| corrupt(format!("chunk {n} does not decompress: {err}")))?;
    }
    if data.len() != e.raw as usize {
        return Err(corrupt(format!(
            "chunk {n} decompressed to {} bytes, index says {}",
            data.len(),
            e.raw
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
    fn start(path: &Path, sources: &Sources) -> Result<ReadAhead, BlobError> {
        let helpers = (0..AHEAD)
            .map(|_| Helper::start(path, sources.clone()))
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
    fn start(path: &Path, sources: Sources) -> Result<Helper, BlobError> {
        let io = |source| BlobError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let (tx, req) = std::sync::mpsc::sync_channel::<(u32, Entry, Vec<u8>)>(1);
        let (done, rx) = std::sync::mpsc::sync_channel(1);
        let path_buf = path.to_path_buf();
        let worker = std::thread::Builder::new()
            .name("blob-read-ahead".into())
            .spawn(move || {
                let (mut comp, mut dctx) = (Vec::new(), None);
                let files = Files {
                    path: &path_buf,
                    file: &file,
                    sources: &sources,
                };
                for (n, entry, mut data) in req {
                    let r = load_chunk(&files, n, entry, &mut data, &mut comp, &mut dctx);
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

/// Reads and checks the chunk index of an open blob file.
fn read_index(path: &Path, file: &mut std::fs::File) -> Result<Vec<Entry>, BlobError> {
    let io = |source| BlobError::Io {
        path: path.to_path_buf(),
        source,
    };
    let corrupt = |what: &str| BlobError::Corrupt {
        path: path.to_path_buf(),
        what: what.into(),
    };
    let len = file.metadata().map_err(io)?.len();
    if len < 20 {
        return Err(corrupt("shorter than header and footer"));
    }
    let mut head = [0u8; 8];
    file.read_exact(&mut head).map_err(io)?;
    let mut tail = [0u8; 12];
    file.seek(SeekFrom::End(-12)).map_err(io)?;
    file.read_exact(&mut tail).map_err(io)?;
    let entry_len = match &tail[4..] {
        t if t == MAGIC => ENTRY_V1,
        t if t == MAGIC_V2 => ENTRY_V2,
        _ => 0,
    };
    if &head != MAGIC || entry_len == 0 {
        return Err(corrupt("missing UGVBLOB1/UGVBLOB2 magic (file cut short?)"));
    }
    let n = u32::from_le_bytes(tail[..4].try_into().unwrap()) as u64;
    let index_len = n * entry_len as u64;
    if index_len + 20 > len {
        return Err(corrupt("chunk index larger than the file"));
    }
    file.seek(SeekFrom::End(-12 - index_len as i64))
        .map_err(io)?;
    let mut raw = vec![0u8; index_len as usize];
    file.read_exact(&mut raw).map_err(io)?;
    let data_end = len - 12 - index_len;
    let index: Vec<Entry> = raw.chunks_exact(entry_len).map(Entry::decode).collect();
    let bad = |e: &Entry| match e.codec {
        CODEC_RAW | CODEC_ZSTD => {
            e.offset < 8
                || e.offset + e.stored as u64 > data_end
                || (e.codec == CODEC_RAW && e.stored != e.raw)
        }
        CODEC_SOURCE => e.stored != 0 || entry_len != ENTRY_V2,
        _ => true,
    };
    if index.iter().any(bad) {
        return Err(corrupt(
            "chunk index points outside the data or names an unknown codec",
        ));
    }
    Ok(index)
}

impl BlobReader {
    /// Opens a blob file that holds all its chunks (one that references a source log fails:
    /// see [`BlobReader::open_with`]).
    pub fn open(path: &Path) -> Result<Self, BlobError> {
        Self::open_with(path, &mut |n| {
            Err(BlobError::SourceMissing {
                what: format!(
                    "{}: chunks reference source file {n} of their drive store; open the blob file through its drive store",
                    path.display()
                ),
            })
        })
    }

    /// Opens a blob file and loads its chunk index; `resolve` opens each source log (by
    /// drive file number) that a chunk references.
    pub fn open_with(
        path: &Path,
        resolve: &mut dyn FnMut(u32) -> Result<OpenSource, BlobError>,
    ) -> Result<Self, BlobError> {
        let mut file = std::fs::File::open(path).map_err(|source| BlobError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let index = read_index(path, &mut file)?;
        let mut sources = BTreeMap::new();
        let mut lengths = BTreeMap::new();
        for e in index.iter().filter(|e| e.codec == CODEC_SOURCE) {
            if let std::collections::btree_map::Entry::Vacant(v) = sources.entry(e.file) {
                let src = v.insert(resolve(e.file)?);
                let len = src.file.metadata().map_err(|source| BlobError::Io {
                    path: src.path.clone(),
                    source,
                })?;
                lengths.insert(e.file, len.len());
            }
            // Checked before any chunk is loaded: a range past the end of its log (a log cut
            // short, or a damaged index) must not size a buffer.
            if e.offset + e.raw as u64 > lengths[&e.file] {
                return Err(BlobError::SourceChanged {
                    path: sources[&e.file].path.clone(),
                    start: e.offset,
                    end: e.offset + e.raw as u64,
                    what: format!("the file ends before them, at {} bytes", lengths[&e.file]),
                });
            }
        }
        Ok(BlobReader {
            path: path.to_path_buf(),
            file,
            index,
            sources: Arc::new(sources),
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
    /// callers that read the file front to back. The bytes returned are the same; random
    /// access still works (an unwanted chunk read ahead is dropped).
    pub fn read_ahead(&mut self) -> Result<(), BlobError> {
        if self.ahead.is_none() && self.index.len() > 1 {
            self.ahead = Some(ReadAhead::start(&self.path, &self.sources)?);
        }
        Ok(())
    }

    /// Number of chunks.
    pub fn chunks(&self) -> usize {
        self.index.len()
    }

    /// The chunk index, for tests.
    #[cfg(test)]
    pub(super) fn index(&self) -> &[Entry] {
        &self.index
    }

    /// Fetches one payload.
    pub fn get(&mut self, r: BlobRef) -> Result<&[u8], BlobError> {
        let bad = || BlobError::BadRef {
            path: self.path.clone(),
            chunk: r.chunk,
            offset: r.offset,
            len: r.len,
        };
        let entry = *self.index.get(r.chunk as usize).ok_or_else(bad)?;
        if r.offset as u64 + r.len as u64 > entry.raw as u64 {
            return Err(bad());
        }
        if self.cached != Some(r.chunk) {
            let previous = self.cached.take();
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
                None => {
                    let files = Files {
                        path: &self.path,
                        file: &self.file,
                        sources: &self.sources,
                    };
                    load_chunk(
                        &files,
                        r.chunk,
                        entry,
                        &mut self.data,
                        &mut self.comp,
                        &mut self.dctx,
                    )?
                }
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
