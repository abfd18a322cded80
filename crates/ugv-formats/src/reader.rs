//! The one interface every log format implements.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::types::{Connection, Filter, Format, Message, ReadReport, Summary};

/// Receives each message; `Break` stops the read early (not an error).
pub type Sink<'s> = dyn FnMut(Message<'_>) -> ControlFlow<()> + 's;

/// A robot log opened for reading. Formats are plug-ins behind this trait.
///
/// Messages are delivered in file order (chunk by chunk), which for every recorder we know
/// is also receive order within a topic; callers that need a global time order sort.
pub trait LogReader {
    /// The detected container format.
    fn format(&self) -> Format;
    /// The files this log consists of (one, or several for split rosbag2).
    fn paths(&self) -> &[PathBuf];
    /// Every connection (topic) of the log, ids dense from 0.
    fn connections(&self) -> &[Connection];
    /// Per-topic counts and times: from the index/summary when the file has one (fast),
    /// otherwise by scanning every record.
    fn summary(&mut self) -> Result<Summary>;
    /// Streams every message passing `filter` to `sink`. Damage after intact data is not an
    /// error: it is listed in the report, and everything before it was delivered.
    fn read(&mut self, filter: &Filter, sink: &mut Sink<'_>) -> Result<ReadReport>;
    /// Whether read-ahead workers fault in the mapped pages of stored (uncompressed) chunks
    /// before the visit (on by default). That puts a plain read on both cores; a caller that
    /// keeps both busy itself (ingest hashes and compresses alongside) turns it off, since
    /// there the moved faults only add TLB shootdowns. Decompression ahead is unaffected.
    fn set_prefault(&mut self, _on: bool) {}
    /// Things the user should know that lost no data: choices the reader made about an
    /// ambiguous or inconsistent log (e.g. a rosbag2 topic with an empty
    /// `serialization_format` read as CDR, or metadata.yaml disagreeing with the storage
    /// file and which one was used). Known once the log is open; each names the file(s).
    /// Unlike [`ReadReport::damage`] they do not make a read lossy. Empty by default.
    fn warnings(&self) -> &[String] {
        &[]
    }
    /// Where the bytes this reader hands out lie verbatim in its files (see [`Locator`]).
    /// Empty by default: a reader that copies or decompresses every payload locates none.
    fn locator(&self) -> Locator {
        Locator::default()
    }
}

/// Maps a message's bytes back to the file they were read from, for callers that keep a
/// reference (file, offset, length) instead of a copy, as ingest does for bulky payloads.
///
/// Readers map their files and hand out slices of the mapping wherever a record is stored
/// as is (uncompressed bag and MCAP chunks, pcap packets); bytes that were decompressed or
/// copied lie elsewhere and locate to `None`. The locator holds the mappings' addresses
/// only, so it answers correctly while the reader that made it is alive; it never reads
/// memory. Whether a reader copies stored chunks out depends on
/// [`LogReader::set_prefault`]: with prefaulting off a stored chunk is always read in place,
/// so what locates is a function of the file alone.
#[derive(Debug, Clone, Default)]
pub struct Locator {
    /// (index into the reader's `paths()`, address of the mapping, its length).
    maps: Vec<(usize, usize, usize)>,
}

impl Locator {
    /// A locator for one mapped file image (`file` indexes the reader's `paths()`).
    pub fn of(file: usize, image: &[u8]) -> Locator {
        let mut l = Locator::default();
        l.add(file, image);
        l
    }

    /// Adds a mapped file image.
    pub(crate) fn add(&mut self, file: usize, image: &[u8]) {
        if !image.is_empty() {
            self.maps.push((file, image.as_ptr() as usize, image.len()));
        }
    }

    /// Adds another reader's locator with its file indices moved to `file`.
    pub(crate) fn extend_as(&mut self, file: usize, other: Locator) {
        self.maps
            .extend(other.maps.into_iter().map(|(_, a, n)| (file, a, n)));
    }

    /// The file (index into `paths()`) and byte offset where `bytes` lie, when they are a
    /// non-empty slice of one of the reader's mapped files.
    pub fn locate(&self, bytes: &[u8]) -> Option<(usize, u64)> {
        if bytes.is_empty() {
            return None;
        }
        let at = bytes.as_ptr() as usize;
        self.maps.iter().find_map(|&(file, base, len)| {
            let off = at.checked_sub(base)?;
            (off < len && bytes.len() <= len - off).then_some((file, off as u64))
        })
    }
}

/// A message copied out of its reader: (connection, log time ns, bytes).
pub type OwnedMessage = (u32, u64, Vec<u8>);

/// Reads every message into memory: for tests and small logs.
pub fn read_all(reader: &mut dyn LogReader) -> Result<(Vec<OwnedMessage>, ReadReport)> {
    let mut got = Vec::new();
    let rep = reader.read(&Filter::default(), &mut |m| {
        got.push((m.connection, m.log_time_ns, m.data.into_owned()));
        ControlFlow::Continue(())
    })?;
    Ok((got, rep))
}

/// Path of the first file, for messages.
pub(crate) fn first_path(paths: &[PathBuf]) -> &Path {
    paths.first().map(|p| p.as_path()).unwrap_or(Path::new(""))
}
