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
