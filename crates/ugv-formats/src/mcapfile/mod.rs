//! Plain MCAP files (<https://mcap.dev/spec>), read from a memory map.
//!
//! Record framing, record bodies and chunk decompression are done here with bounds-checked
//! code rather than through `mcap::read`, for three reasons: every message needs its byte
//! offset (truncation recovery, tests), a damaged file must yield everything before the
//! damage instead of one error, and no input may panic or make the parser reserve gigabytes
//! because of a garbled length (`mcap::parse_record` slices attachment bodies unchecked and
//! its binrw strings `reserve_exact` the declared length). The `mcap` crate still supplies
//! the record types ([`mcap::records::Record`] and friends) and opcodes, so records read here
//! are the same values its own readers produce.
//!
//! Message order: always file order — chunk by chunk, messages in chunk order, messages
//! outside chunks where they sit. Indexed reads visit chunks sorted by file offset, so they
//! deliver the same order as a linear scan (minus skipped chunks). Not log-time order: MCAP
//! writers may interleave, callers that need global time order sort.
//!
//! One concern per file, as in foxglove/mcap's `sans_io` readers: `parse.rs` frames and
//! parses record bodies; `summary.rs` reads the summary section through the footer;
//! `linear.rs` walks every record in file order (the fallback without a usable summary,
//! and the recovery from damage); `chunks.rs` decompresses and visits one chunk;
//! `indexed.rs` picks and locates the chunks the summary's chunk indexes point at; and
//! `read_ahead.rs` prepares those chunks on worker threads. This file holds [`McapFile`]
//! itself: opening, the connection table, and the [`LogReader`] entry points that choose
//! between the indexed and the linear path.

mod chunks;
mod indexed;
mod linear;
mod parse;
mod read_ahead;
mod summary;

use std::collections::{BTreeMap, HashMap};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use mcap::records::{self, Record};

use crate::error::{Error, Result};
use crate::reader::{LogReader, Sink};
use crate::types::{
    Connection, DefinitionFormat, Encoding, Filter, Format, Message, ReadReport, Summary,
    TopicStats,
};
use crate::util::{map_file, Mapped};

pub use linear::{read_records, RecordAt, RecordDump};

use linear::{walk, Item, Scan, WalkOpts};
use parse::read_header;
use summary::{read_summary, Index};

/// The 8-byte magic that starts and ends every MCAP file.
const MAGIC: &[u8] = mcap::MAGIC;
/// opcode (1) + length (8).
const RECORD_PREFIX: usize = 9;

/// A plain MCAP file opened for reading.
pub struct McapFile {
    paths: Vec<PathBuf>,
    buf: Buf,
    connections: Vec<Connection>,
    by_channel: HashMap<u16, u32>,
    index: Option<Index>,
    /// Why the summary section was not used, when the file has one.
    index_problem: Option<String>,
    /// Full linear pass, done at open when the summary cannot supply the channels, or by
    /// `summary()` when the index cannot supply exact per-topic figures.
    scan: Option<Scan>,
    header: Option<records::Header>,
    /// See [`LogReader::set_prefault`].
    prefault: bool,
}

enum Buf {
    Map(Mapped),
    Owned(Vec<u8>),
}

impl std::ops::Deref for Buf {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Buf::Map(m) => m,
            Buf::Owned(v) => v,
        }
    }
}

/// A schema as kept by the reader (data copied out of the map/chunk).
#[derive(Debug, Clone)]
struct SchemaDef {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

fn check_magic(path: &Path, buf: &[u8]) -> Result<()> {
    if buf.len() < MAGIC.len() || &buf[..MAGIC.len()] != MAGIC {
        return Err(Error::Malformed {
            path: path.to_path_buf(),
            offset: 0,
            what: format!(
                "not an MCAP file: expected magic 89 4d 43 41 50 30 0d 0a, found {}",
                crate::util::hex_prefix(buf, 8)
            ),
        });
    }
    Ok(())
}

impl McapFile {
    /// Opens and memory-maps an MCAP file; reads its summary section when usable.
    pub fn open(path: &Path) -> Result<McapFile> {
        let buf = map_file(path)?;
        Self::from_buf(path.to_path_buf(), Buf::Map(buf))
    }

    /// Opens an MCAP image already in memory (e.g. a decompressed `.mcap.zstd`); `path` is
    /// used in messages only.
    pub fn from_bytes(path: impl Into<PathBuf>, bytes: Vec<u8>) -> Result<McapFile> {
        Self::from_buf(path.into(), Buf::Owned(bytes))
    }

    fn from_buf(path: PathBuf, buf: Buf) -> Result<McapFile> {
        check_magic(&path, &buf)?;
        let (index, index_problem) = match read_summary(&buf) {
            Ok(ix) => (ix, None),
            Err(why) => (None, Some(why)),
        };
        let mut file = McapFile {
            paths: vec![path],
            buf,
            connections: Vec::new(),
            by_channel: HashMap::new(),
            index,
            index_problem,
            scan: None,
            header: None,
            prefault: true,
        };
        file.header = read_header(&file.buf);
        let index_has_channels = file.index.as_ref().is_some_and(|ix| {
            if !ix.channels.is_empty() {
                // A summary that repeats channels repeats all of them (spec); a count mismatch
                // means a writer that did not, so scan instead. Repeated channels without
                // repeated schemas (conformance variant `rch` without `rsh`) need the scan too.
                ix.stats
                    .as_ref()
                    .is_none_or(|s| s.channel_count as usize <= ix.channels.len())
                    && ix
                        .channels
                        .values()
                        .all(|c| c.schema_id == 0 || ix.schemas.contains_key(&c.schema_id))
            } else {
                ix.stats
                    .as_ref()
                    .is_some_and(|s| s.channel_count == 0 && s.message_count == 0)
            }
        });
        if index_has_channels {
            let ix = file.index.as_ref().expect("checked above");
            let (conns, map) = build_connections(&ix.channels, &ix.schemas);
            file.connections = conns;
            file.by_channel = map;
        } else {
            let scan = file.run_scan();
            let (conns, map) = build_connections(&scan.channels, &scan.schemas);
            file.connections = conns;
            file.by_channel = map;
            if file.header.is_none() {
                file.header = scan.header.clone();
            }
            file.scan = Some(scan);
        }
        Ok(file)
    }

    /// The MCAP profile from the header record (`ros1`, `ros2`, ... or empty).
    pub fn profile(&self) -> &str {
        self.header
            .as_ref()
            .map(|h| h.profile.as_str())
            .unwrap_or("")
    }

    /// The writing library from the header record.
    pub fn library(&self) -> &str {
        self.header
            .as_ref()
            .map(|h| h.library.as_str())
            .unwrap_or("")
    }

    /// Number of attachment records, when known without reading the data section.
    pub fn attachment_count(&self) -> Option<u64> {
        if let Some(s) = &self.scan {
            return Some(s.attachments);
        }
        let ix = self.index.as_ref()?;
        match &ix.stats {
            Some(st) => Some(u64::from(st.attachment_count)),
            None => Some(ix.attachment_indexes as u64),
        }
    }

    /// Number of metadata records, when known without reading the data section.
    pub fn metadata_count(&self) -> Option<u64> {
        if let Some(s) = &self.scan {
            return Some(s.metadata);
        }
        let ix = self.index.as_ref()?;
        match &ix.stats {
            Some(st) => Some(u64::from(st.metadata_count)),
            None => Some(ix.metadata_indexes as u64),
        }
    }

    /// True when reads go through the summary's chunk indexes.
    pub fn is_indexed(&self) -> bool {
        self.indexed_chunks().is_some()
    }

    /// Why the summary section was unusable, if the file has a damaged one.
    pub fn summary_problem(&self) -> Option<&str> {
        self.index_problem.as_deref()
    }

    fn path(&self) -> &Path {
        &self.paths[0]
    }

    /// Drops the mapped pages of a consumed byte range from the resident set (the page
    /// cache keeps them), so a long read does not show the whole file as RSS.
    fn release(&self, start: usize, end: usize) {
        if let Buf::Map(m) = &self.buf {
            m.release(start, end);
        }
    }
}

fn add_stat(ts: &mut TopicStats, t: u64) {
    if ts.count == 0 {
        ts.first_ns = t;
        ts.last_ns = t;
    } else {
        ts.first_ns = ts.first_ns.min(t);
        ts.last_ns = ts.last_ns.max(t);
    }
    ts.count += 1;
}

fn add_schema(schemas: &mut BTreeMap<u16, SchemaDef>, h: records::SchemaHeader, data: &[u8]) {
    // Schema id 0 is reserved for "no schema"; a record claiming it is ignored.
    if h.id == 0 {
        return;
    }
    schemas.entry(h.id).or_insert_with(|| SchemaDef {
        name: h.name,
        encoding: h.encoding,
        data: data.to_vec(),
    });
}

fn compression_name(c: &str) -> &str {
    if c.is_empty() {
        "none"
    } else {
        c
    }
}

/// Connections sorted by channel id, ids dense from 0.
fn build_connections(
    channels: &BTreeMap<u16, records::Channel>,
    schemas: &BTreeMap<u16, SchemaDef>,
) -> (Vec<Connection>, HashMap<u16, u32>) {
    let mut conns = Vec::with_capacity(channels.len());
    let mut map = HashMap::with_capacity(channels.len());
    for (i, (id, ch)) in channels.iter().enumerate() {
        let schema = if ch.schema_id == 0 {
            None
        } else {
            schemas.get(&ch.schema_id)
        };
        let (msg_type, definition, definition_format) = match schema {
            Some(s) => (
                s.name.clone(),
                String::from_utf8_lossy(&s.data).into_owned(),
                match s.encoding.as_str() {
                    // An empty definition is no definition: the decoder must fall back to
                    // its built-in types rather than parse "".
                    _ if s.data.is_empty() => DefinitionFormat::None,
                    "ros1msg" => DefinitionFormat::Ros1Msg,
                    "ros2msg" => DefinitionFormat::Ros2Msg,
                    "ros2idl" => DefinitionFormat::Ros2Idl,
                    _ => DefinitionFormat::None,
                },
            ),
            None => (String::new(), String::new(), DefinitionFormat::None),
        };
        let encoding = match (ch.message_encoding.as_str(), schema) {
            ("ros1", _) => Encoding::Ros1,
            ("cdr", _) => Encoding::Cdr,
            // No message encoding (the spec requires one; some writers leave it empty): the
            // schema's encoding says which serialisation its messages use, as rosbag2's
            // metadata does for a bag.
            ("", Some(s)) if s.encoding == "ros1msg" => Encoding::Ros1,
            ("", Some(s)) if s.encoding == "ros2msg" || s.encoding == "ros2idl" => Encoding::Cdr,
            _ => Encoding::Other,
        };
        conns.push(Connection {
            id: i as u32,
            topic: ch.topic.clone(),
            msg_type,
            encoding,
            definition,
            definition_format,
            md5sum: ch.metadata.get("md5sum").cloned(),
        });
        map.insert(*id, i as u32);
    }
    (conns, map)
}

impl LogReader for McapFile {
    fn format(&self) -> Format {
        Format::Mcap
    }

    fn paths(&self) -> &[PathBuf] {
        &self.paths
    }

    fn connections(&self) -> &[Connection] {
        &self.connections
    }

    fn summary(&mut self) -> Result<Summary> {
        if let Some(s) = self.summary_from_index() {
            return Ok(s);
        }
        if self.a_chunk_contradicts_the_index() {
            // The linear scan would stop at the garbled chunk; the read recovers it through
            // the chunk index, so its figures are what a read delivers.
            let mut per: BTreeMap<u32, TopicStats> = BTreeMap::new();
            self.read(&Filter::default(), &mut |m: Message<'_>| {
                add_stat(per.entry(m.connection).or_default(), m.log_time_ns);
                ControlFlow::Continue(())
            })?;
            let compression = self.chunk_compressions();
            let topics = (0..self.connections.len() as u32)
                .map(|cid| (cid, per.get(&cid).cloned().unwrap_or_default()))
                .collect();
            return Ok(Summary {
                topics,
                compression,
                from_index: false,
            });
        }
        if let Some(scan) = &self.scan {
            return Ok(self.summary_from_scan(scan));
        }
        let scan = self.run_scan();
        let s = self.summary_from_scan(&scan);
        self.scan = Some(scan);
        Ok(s)
    }

    fn set_prefault(&mut self, on: bool) {
        self.prefault = on;
    }

    fn locator(&self) -> crate::reader::Locator {
        match &self.buf {
            Buf::Map(m) => crate::reader::Locator::of(0, m),
            Buf::Owned(_) => crate::reader::Locator::default(),
        }
    }

    fn read(&mut self, filter: &Filter, sink: &mut Sink<'_>) -> Result<ReadReport> {
        let want: Vec<bool> = self
            .connections
            .iter()
            .map(|c| filter.accepts_topic(&c.topic))
            .collect();
        let by_channel = &self.by_channel;
        let mut report = ReadReport::default();
        let mut messages = 0u64;
        let mut unknown = 0u64;
        let mut visit = |it: Item<'_>| -> ControlFlow<()> {
            if let Record::Message { header, data } = it.record {
                match by_channel.get(&header.channel_id) {
                    Some(&cid) => {
                        if want[cid as usize] && filter.accepts_time(header.log_time) {
                            messages += 1;
                            return sink(Message {
                                connection: cid,
                                log_time_ns: header.log_time,
                                data,
                            });
                        }
                    }
                    None => unknown += 1,
                }
            }
            ControlFlow::Continue(())
        };
        let time_ok = |start: u64, end: u64| {
            filter.start_ns.is_none_or(|s| end >= s) && filter.end_ns.is_none_or(|e| start < e)
        };
        let path = self.paths[0].as_path();
        let buf: &[u8] = &self.buf;
        let release = |s: usize, e: usize| self.release(s, e);
        if let Buf::Map(m) = &self.buf {
            // Both paths move forward through the file (chunk indexes are sorted).
            m.advise_sequential();
        }
        if let Some(chunks) = self.indexed_chunks() {
            self.read_indexed(chunks, &want, &time_ok, &mut report, &mut visit);
        } else {
            report.scanned = true;
            let want_chunk =
                |h: &records::ChunkHeader| time_ok(h.message_start_time, h.message_end_time);
            let outcome = walk(
                buf,
                path,
                &WalkOpts {
                    decode_chunks: true,
                    verify_crc: true,
                    want_chunk: Some(&want_chunk),
                    release: Some(&release),
                },
                &mut visit,
            );
            report.damage.extend(outcome.damage);
        }
        report.messages = messages;
        if unknown > 0 {
            report.skipped.insert("unknown-channel".into(), unknown);
        }
        Ok(report)
    }
}
