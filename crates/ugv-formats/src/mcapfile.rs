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

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use mcap::records::{self, op, Record};

use crate::error::{Error, Result};
use crate::reader::{LogReader, Sink};
use crate::types::{
    Connection, Damage, DefinitionFormat, Encoding, Filter, Format, Message, ReadReport, Summary,
    TopicStats,
};
use crate::util::{le_u32, le_u64, map_file, Fetch, Mapped};

/// The 8-byte magic that starts and ends every MCAP file.
const MAGIC: &[u8] = mcap::MAGIC;
/// opcode (1) + length (8).
const RECORD_PREFIX: usize = 9;
/// Footer record: prefix + summary_start (8) + summary_offset_start (8) + summary_crc (4).
const FOOTER_RECORD_LEN: usize = RECORD_PREFIX + 20;
/// Decompression buffers kept for reuse by the read-ahead workers: as many as can be in
/// flight at once (two workers × (two queued + one blocked in send) + the one visited), so a
/// steady read allocates none; fewer left a fresh ~1 MiB buffer, page faults and all, for
/// some chunk every round.
const POOLED_BUFFERS: usize = 8;
/// Capacity reserved up front for a decompressed chunk; larger chunks grow the buffer as
/// they really decompress, so a garbled `uncompressed_size` cannot allocate gigabytes.
const MAX_RESERVE: u64 = 64 << 20;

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

/// What the summary section holds.
#[derive(Debug, Default)]
struct Index {
    stats: Option<records::Statistics>,
    schemas: BTreeMap<u16, SchemaDef>,
    channels: BTreeMap<u16, records::Channel>,
    chunk_indexes: Vec<records::ChunkIndex>,
    attachment_indexes: usize,
    metadata_indexes: usize,
}

/// Result of a full linear pass.
#[derive(Debug, Default)]
struct Scan {
    header: Option<records::Header>,
    schemas: BTreeMap<u16, SchemaDef>,
    channels: BTreeMap<u16, records::Channel>,
    stats: BTreeMap<u16, TopicStats>,
    compression: BTreeMap<String, u64>,
    attachments: u64,
    metadata: u64,
    damage: Vec<Damage>,
}

/// One record of a file's flattened record stream, with where it lies.
#[derive(Debug)]
pub struct RecordAt {
    /// Offset of the top-level record (for records inside a chunk: of the chunk).
    pub offset: u64,
    /// File offset from which the record is complete: its own end for top-level records and
    /// records inside uncompressed chunks, the chunk's end inside compressed chunks.
    pub end: u64,
    /// True when the record came out of a chunk.
    pub in_chunk: bool,
    /// The record (chunks themselves are not listed, their contents are).
    pub record: Record<'static>,
}

/// Every record of a file in file order, chunks opened, plus the damage that ended the pass.
#[derive(Debug, Default)]
pub struct RecordDump {
    /// Records in file order; chunk contents replace the chunk records.
    pub records: Vec<RecordAt>,
    /// Damage found; records before it are all listed.
    pub damage: Vec<Damage>,
}

/// Lists every record of an MCAP file in file order (chunks decompressed and flattened,
/// message indexes and summary records included). Damage stops the listing and is reported,
/// not returned as an error; only a missing/bad start magic is an error.
pub fn read_records(path: &Path) -> Result<RecordDump> {
    let buf = map_file(path)?;
    check_magic(path, &buf)?;
    let mut out = Vec::new();
    let outcome = walk(
        &buf,
        path,
        &WalkOpts {
            decode_chunks: true,
            verify_crc: true,
            want_chunk: None,
            release: None,
        },
        &mut |it: Item<'_>| {
            out.push(RecordAt {
                offset: it.offset,
                end: it.end,
                in_chunk: it.in_chunk,
                record: it.record.into_owned(),
            });
            ControlFlow::Continue(())
        },
    );
    Ok(RecordDump {
        records: out,
        damage: outcome.damage,
    })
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

    /// Chunk indexes sorted by offset, when an indexed read covers every message: the
    /// summary lists chunk indexes and (when it has statistics) all of the file's chunks.
    fn indexed_chunks(&self) -> Option<Vec<&records::ChunkIndex>> {
        let ix = self.index.as_ref()?;
        if ix.chunk_indexes.is_empty() {
            return None;
        }
        if let Some(st) = &ix.stats {
            if st.chunk_count as usize != ix.chunk_indexes.len() {
                return None;
            }
        }
        let mut v: Vec<&records::ChunkIndex> = ix.chunk_indexes.iter().collect();
        v.sort_by_key(|c| c.chunk_start_offset);
        Some(v)
    }

    fn run_scan(&self) -> Scan {
        let mut scan = Scan::default();
        let mut attachments = 0u64;
        let mut metadata = 0u64;
        let mut header = None;
        let mut schemas = BTreeMap::new();
        let mut channels = BTreeMap::new();
        let mut stats: BTreeMap<u16, TopicStats> = BTreeMap::new();
        let outcome = walk(
            &self.buf,
            self.path(),
            &WalkOpts {
                decode_chunks: true,
                verify_crc: true,
                want_chunk: None,
                release: Some(&|s, e| self.release(s, e)),
            },
            &mut |it: Item<'_>| {
                match it.record {
                    Record::Header(h) if header.is_none() => header = Some(h),
                    Record::Schema { header: h, data } => {
                        add_schema(&mut schemas, h, &data);
                    }
                    Record::Channel(c) => {
                        channels.entry(c.id).or_insert(c);
                    }
                    Record::Message { header: h, .. } => {
                        add_stat(stats.entry(h.channel_id).or_default(), h.log_time);
                    }
                    Record::Attachment { .. } => attachments += 1,
                    Record::Metadata(_) => metadata += 1,
                    _ => {}
                }
                ControlFlow::Continue(())
            },
        );
        scan.header = header;
        scan.schemas = schemas;
        scan.channels = channels;
        scan.stats = stats;
        scan.attachments = attachments;
        scan.metadata = metadata;
        scan.compression = outcome.compression;
        scan.damage = outcome.damage;
        scan
    }

    fn summary_from_scan(&self, scan: &Scan) -> Summary {
        let mut topics = BTreeMap::new();
        for (chan, &cid) in &self.by_channel {
            topics.insert(cid, scan.stats.get(chan).cloned().unwrap_or_default());
        }
        Summary {
            topics,
            compression: scan.compression.clone(),
            from_index: false,
        }
    }

    /// Exact per-channel figures from statistics + message indexes, or `None` when the index
    /// cannot give them (no statistics, missing message indexes, counts that disagree).
    fn summary_from_index(&self) -> Option<Summary> {
        let ix = self.index.as_ref()?;
        let st = ix.stats.as_ref()?;
        let mut compression = BTreeMap::new();
        for c in &ix.chunk_indexes {
            *compression
                .entry(compression_name(&c.compression).to_string())
                .or_insert(0u64) += 1;
        }
        let mut per: BTreeMap<u16, TopicStats> = BTreeMap::new();
        if st.message_count > 0 {
            let chunks = self.indexed_chunks()?;
            for c in chunks {
                if c.message_index_offsets.is_empty() {
                    return None;
                }
                for (&chan, &off) in &c.message_index_offsets {
                    let mi = match parse_at(&self.buf, off)? {
                        Record::MessageIndex(mi) if mi.channel_id == chan => mi,
                        _ => return None,
                    };
                    let ts = per.entry(chan).or_default();
                    for e in &mi.records {
                        add_stat(ts, e.log_time);
                    }
                }
            }
            // Messages outside chunks, or a chunk missing an index, would make these disagree.
            let total: u64 = per.values().map(|t| t.count).sum();
            if total != st.message_count {
                return None;
            }
            for (chan, ts) in &per {
                if st.channel_message_counts.get(chan).copied().unwrap_or(0) != ts.count {
                    return None;
                }
            }
        }
        let mut topics = BTreeMap::new();
        for (chan, &cid) in &self.by_channel {
            topics.insert(cid, per.get(chan).cloned().unwrap_or_default());
        }
        Some(Summary {
            topics,
            compression,
            from_index: true,
        })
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
        let encoding = match ch.message_encoding.as_str() {
            "ros1" => Encoding::Ros1,
            "cdr" => Encoding::Cdr,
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

fn read_header(buf: &[u8]) -> Option<records::Header> {
    match frame_at(buf, MAGIC.len()) {
        Frame::Rec {
            opcode: op::HEADER,
            body,
            ..
        } => match parse_record(op::HEADER, body) {
            Ok(Record::Header(h)) => Some(h),
            _ => None,
        },
        _ => None,
    }
}

/// Parses the complete record at `offset`, `None` when anything is off.
fn parse_at(buf: &[u8], offset: u64) -> Option<Record<'_>> {
    let off = usize::try_from(offset).ok()?;
    match frame_at(buf, off) {
        Frame::Rec { opcode, body, .. } => parse_record(opcode, body).ok(),
        _ => None,
    }
}

/// Reads the summary section through the footer. `Ok(None)`: the file has no summary.
/// `Err`: it claims one but it is missing, truncated or fails its CRC.
fn read_summary(buf: &[u8]) -> std::result::Result<Option<Index>, String> {
    let n = buf.len();
    if n < MAGIC.len() + FOOTER_RECORD_LEN + MAGIC.len() {
        return Err("file too short for a footer".into());
    }
    if &buf[n - MAGIC.len()..] != MAGIC {
        return Err("no end magic (file truncated?)".into());
    }
    let footer_off = n - MAGIC.len() - FOOTER_RECORD_LEN;
    if buf[footer_off] != op::FOOTER || le_u64(buf, footer_off + 1) != Some(20) {
        return Err(format!("no footer record at byte {footer_off}"));
    }
    let footer = match parse_record(
        op::FOOTER,
        &buf[footer_off + RECORD_PREFIX..n - MAGIC.len()],
    ) {
        Ok(Record::Footer(f)) => f,
        _ => return Err("bad footer".into()),
    };
    if footer.summary_start == 0 {
        return Ok(None);
    }
    let start = usize::try_from(footer.summary_start)
        .ok()
        .filter(|&s| s >= MAGIC.len() && s <= footer_off)
        .ok_or_else(|| format!("summary_start {} out of range", footer.summary_start))?;
    if footer.summary_crc != 0 {
        // The CRC covers the summary section and the footer up to summary_crc itself.
        let crc = crc32(&buf[start..footer_off + RECORD_PREFIX + 16]);
        if crc != footer.summary_crc {
            return Err(format!(
                "summary CRC mismatch (footer says {:08x}, computed {crc:08x})",
                footer.summary_crc
            ));
        }
    }
    let mut ix = Index::default();
    let mut pos = start;
    while pos < footer_off {
        let (opcode, body, end) = match frame_at(&buf[..footer_off], pos) {
            Frame::Rec { opcode, body, end } => (opcode, body, end),
            Frame::End => break,
            Frame::Truncated { what, .. } => return Err(format!("summary at byte {pos}: {what}")),
        };
        let rec =
            parse_record(opcode, body).map_err(|e| format!("summary record at byte {pos}: {e}"))?;
        match rec {
            Record::Schema { header, data } => add_schema(&mut ix.schemas, header, &data),
            Record::Channel(c) => {
                ix.channels.entry(c.id).or_insert(c);
            }
            Record::Statistics(s) => ix.stats = Some(s),
            Record::ChunkIndex(c) => ix.chunk_indexes.push(c),
            Record::AttachmentIndex(_) => ix.attachment_indexes += 1,
            Record::MetadataIndex(_) => ix.metadata_indexes += 1,
            _ => {}
        }
        pos = end;
    }
    Ok(Some(ix))
}

// ---------------------------------------------------------------------------------------
// Framing and record bodies.

enum Frame<'a> {
    /// A complete record.
    Rec {
        opcode: u8,
        body: &'a [u8],
        end: usize,
    },
    /// No bytes left.
    End,
    /// The record starting here does not fit; `partial` is its opcode and the bytes present.
    Truncated {
        what: String,
        partial: Option<(u8, &'a [u8])>,
    },
}

fn frame_at(buf: &[u8], pos: usize) -> Frame<'_> {
    let remaining = buf.len().saturating_sub(pos);
    if remaining == 0 {
        return Frame::End;
    }
    if remaining < RECORD_PREFIX {
        return Frame::Truncated {
            what: format!("record header needs 9 bytes, only {remaining} remain"),
            partial: None,
        };
    }
    let opcode = buf[pos];
    let len = le_u64(buf, pos + 1).unwrap_or(u64::MAX);
    let avail = (remaining - RECORD_PREFIX) as u64;
    if len > avail {
        return Frame::Truncated {
            what: format!(
                "record (opcode {opcode:#04x}) declares {len} bytes but only {avail} remain"
            ),
            partial: Some((opcode, &buf[pos + RECORD_PREFIX..])),
        };
    }
    let end = pos + RECORD_PREFIX + len as usize;
    Frame::Rec {
        opcode,
        body: &buf[pos + RECORD_PREFIX..end],
        end,
    }
}

/// Bounds-checked little-endian cursor over one record body.
struct Cur<'a> {
    b: &'a [u8],
    p: usize,
}

type PResult<T> = std::result::Result<T, String>;

impl<'a> Cur<'a> {
    fn new(b: &'a [u8]) -> Self {
        Cur { b, p: 0 }
    }
    fn take(&mut self, n: u64) -> PResult<&'a [u8]> {
        let left = (self.b.len() - self.p) as u64;
        if n > left {
            return Err(format!(
                "field at byte {} needs {n} bytes, record has {left} left",
                self.p
            ));
        }
        let s = &self.b[self.p..self.p + n as usize];
        self.p += n as usize;
        Ok(s)
    }
    fn u8(&mut self) -> PResult<u8> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> PResult<u16> {
        let s = self.take(2)?;
        Ok(u16::from_le_bytes([s[0], s[1]]))
    }
    fn u32(&mut self) -> PResult<u32> {
        let p = self.p;
        self.take(4)?;
        Ok(le_u32(self.b, p).unwrap_or(0))
    }
    fn u64(&mut self) -> PResult<u64> {
        let p = self.p;
        self.take(8)?;
        Ok(le_u64(self.b, p).unwrap_or(0))
    }
    fn string(&mut self) -> PResult<String> {
        let n = self.u32()?;
        let s = self.take(u64::from(n))?;
        std::str::from_utf8(s)
            .map(str::to_owned)
            .map_err(|_| format!("string ending at byte {} is not UTF-8", self.p))
    }
    fn rest(&mut self) -> &'a [u8] {
        let s = &self.b[self.p..];
        self.p = self.b.len();
        s
    }
    /// A u32 byte-length-prefixed region, as a sub-cursor.
    fn sub(&mut self) -> PResult<Cur<'a>> {
        let n = self.u32()?;
        Ok(Cur::new(self.take(u64::from(n))?))
    }
    fn done(&self) -> bool {
        self.p >= self.b.len()
    }
    fn string_map(&mut self) -> PResult<BTreeMap<String, String>> {
        let mut c = self.sub()?;
        let mut m = BTreeMap::new();
        while !c.done() {
            let k = c.string()?;
            let v = c.string()?;
            if m.contains_key(&k) {
                return Err(format!("duplicate map key `{k}`"));
            }
            m.insert(k, v);
        }
        Ok(m)
    }
}

fn chunk_header(c: &mut Cur<'_>) -> PResult<records::ChunkHeader> {
    Ok(records::ChunkHeader {
        message_start_time: c.u64()?,
        message_end_time: c.u64()?,
        uncompressed_size: c.u64()?,
        uncompressed_crc: c.u32()?,
        compression: c.string()?,
        compressed_size: c.u64()?,
    })
}

/// Parses one record body. Extra trailing bytes are allowed (the spec lets records grow).
fn parse_record(opcode: u8, body: &[u8]) -> PResult<Record<'_>> {
    let mut c = Cur::new(body);
    let c = &mut c;
    Ok(match opcode {
        op::HEADER => Record::Header(records::Header {
            profile: c.string()?,
            library: c.string()?,
        }),
        op::FOOTER => Record::Footer(records::Footer {
            summary_start: c.u64()?,
            summary_offset_start: c.u64()?,
            summary_crc: c.u32()?,
        }),
        op::SCHEMA => {
            let header = records::SchemaHeader {
                id: c.u16()?,
                name: c.string()?,
                encoding: c.string()?,
            };
            let n = c.u32()?;
            let data = c.take(u64::from(n))?;
            Record::Schema {
                header,
                data: Cow::Borrowed(data),
            }
        }
        op::CHANNEL => Record::Channel(records::Channel {
            id: c.u16()?,
            schema_id: c.u16()?,
            topic: c.string()?,
            message_encoding: c.string()?,
            metadata: c.string_map()?,
        }),
        op::MESSAGE => {
            let header = records::MessageHeader {
                channel_id: c.u16()?,
                sequence: c.u32()?,
                log_time: c.u64()?,
                publish_time: c.u64()?,
            };
            Record::Message {
                header,
                data: Cow::Borrowed(c.rest()),
            }
        }
        op::CHUNK => {
            let header = chunk_header(c)?;
            let data = c.take(header.compressed_size)?;
            Record::Chunk {
                header,
                data: Cow::Borrowed(data),
            }
        }
        op::MESSAGE_INDEX => {
            let channel_id = c.u16()?;
            let mut s = c.sub()?;
            let mut recs = Vec::new();
            while !s.done() {
                recs.push(records::MessageIndexEntry {
                    log_time: s.u64()?,
                    offset: s.u64()?,
                });
            }
            Record::MessageIndex(records::MessageIndex {
                channel_id,
                records: recs,
            })
        }
        op::CHUNK_INDEX => {
            let message_start_time = c.u64()?;
            let message_end_time = c.u64()?;
            let chunk_start_offset = c.u64()?;
            let chunk_length = c.u64()?;
            let mut s = c.sub()?;
            let mut offsets = BTreeMap::new();
            while !s.done() {
                let k = s.u16()?;
                let v = s.u64()?;
                if offsets.insert(k, v).is_some() {
                    return Err(format!("duplicate channel {k} in chunk index"));
                }
            }
            Record::ChunkIndex(records::ChunkIndex {
                message_start_time,
                message_end_time,
                chunk_start_offset,
                chunk_length,
                message_index_offsets: offsets,
                message_index_length: c.u64()?,
                compression: c.string()?,
                compressed_size: c.u64()?,
                uncompressed_size: c.u64()?,
            })
        }
        op::ATTACHMENT => {
            let header = records::AttachmentHeader {
                log_time: c.u64()?,
                create_time: c.u64()?,
                name: c.string()?,
                media_type: c.string()?,
            };
            let n = c.u64()?;
            let data = c.take(n)?;
            let covered = c.p;
            let crc = c.u32()?;
            if crc != 0 {
                let got = crc32(&body[..covered]);
                if got != crc {
                    return Err(format!(
                        "attachment CRC mismatch (record says {crc:08x}, computed {got:08x})"
                    ));
                }
            }
            Record::Attachment {
                header,
                data: Cow::Borrowed(data),
                crc,
            }
        }
        op::ATTACHMENT_INDEX => Record::AttachmentIndex(records::AttachmentIndex {
            offset: c.u64()?,
            length: c.u64()?,
            log_time: c.u64()?,
            create_time: c.u64()?,
            data_size: c.u64()?,
            name: c.string()?,
            media_type: c.string()?,
        }),
        op::STATISTICS => {
            let message_count = c.u64()?;
            let schema_count = c.u16()?;
            let channel_count = c.u32()?;
            let attachment_count = c.u32()?;
            let metadata_count = c.u32()?;
            let chunk_count = c.u32()?;
            let message_start_time = c.u64()?;
            let message_end_time = c.u64()?;
            let mut s = c.sub()?;
            let mut counts = BTreeMap::new();
            while !s.done() {
                let k = s.u16()?;
                let v = s.u64()?;
                if counts.insert(k, v).is_some() {
                    return Err(format!("duplicate channel {k} in statistics"));
                }
            }
            Record::Statistics(records::Statistics {
                message_count,
                schema_count,
                channel_count,
                attachment_count,
                metadata_count,
                chunk_count,
                message_start_time,
                message_end_time,
                channel_message_counts: counts,
            })
        }
        op::METADATA => Record::Metadata(records::Metadata {
            name: c.string()?,
            metadata: c.string_map()?,
        }),
        op::METADATA_INDEX => Record::MetadataIndex(records::MetadataIndex {
            offset: c.u64()?,
            length: c.u64()?,
            name: c.string()?,
        }),
        op::SUMMARY_OFFSET => Record::SummaryOffset(records::SummaryOffset {
            group_opcode: c.u8()?,
            group_start: c.u64()?,
            group_length: c.u64()?,
        }),
        op::DATA_END => Record::DataEnd(records::DataEnd {
            data_section_crc: c.u32()?,
        }),
        opcode => Record::Unknown {
            opcode,
            data: Cow::Borrowed(body),
        },
    })
}

// ---------------------------------------------------------------------------------------
// The linear walker and chunk decoding.

/// A record handed to a walk visitor.
struct Item<'r> {
    offset: u64,
    end: u64,
    in_chunk: bool,
    record: Record<'r>,
}

type Visit<'v> = dyn for<'r> FnMut(Item<'r>) -> ControlFlow<()> + 'v;

struct WalkOpts<'o> {
    decode_chunks: bool,
    verify_crc: bool,
    /// Chunks for which this returns false are not decompressed.
    want_chunk: Option<&'o dyn Fn(&records::ChunkHeader) -> bool>,
    /// Called with consumed byte ranges so their mapped pages can leave the resident set.
    release: Option<&'o dyn Fn(usize, usize)>,
}

/// Consumed bytes are handed back to the kernel in steps of this size (not per record:
/// unchunked files have records of a few bytes).
const RELEASE_STEP: usize = 32 << 20;

#[derive(Default)]
struct WalkOutcome {
    damage: Vec<Damage>,
    compression: BTreeMap<String, u64>,
    broke: bool,
}

fn damage(path: &Path, offset: u64, what: impl Into<String>) -> Damage {
    Damage {
        path: path.to_path_buf(),
        offset,
        what: what.into(),
    }
}

/// Scans every top-level record from just after the start magic. Framing damage (a record
/// that does not fit, a file without footer and end magic) ends the walk; a record whose
/// body is malformed, or a chunk that fails to decode, is reported and skipped, since its
/// length still delimits it.
fn walk(buf: &[u8], path: &Path, opts: &WalkOpts<'_>, visit: &mut Visit<'_>) -> WalkOutcome {
    let mut out = WalkOutcome::default();
    let mut scratch = Vec::new();
    let mut pos = MAGIC.len();
    let mut released = 0usize;
    loop {
        if let Some(r) = opts.release {
            if pos - released >= RELEASE_STEP {
                r(released, pos);
                released = pos;
            }
        }
        let (opcode, body, end) = match frame_at(buf, pos) {
            Frame::Rec { opcode, body, end } => (opcode, body, end),
            Frame::End => {
                out.damage.push(damage(
                    path,
                    pos as u64,
                    "file ends without a footer record and end magic (truncated?)",
                ));
                break;
            }
            Frame::Truncated { what, partial } => {
                let mut what = format!("{what} (file truncated?)");
                if let Some((op::CHUNK, part)) = partial {
                    if opts.decode_chunks {
                        let mut c = Cur::new(part);
                        if let Ok(h) = chunk_header(&mut c) {
                            let data_start = pos + RECORD_PREFIX + c.p;
                            let data = c.rest();
                            let data = &data[..data.len().min(h.compressed_size as usize)];
                            if opts.want_chunk.is_none_or(|f| f(&h)) {
                                let r = decode_chunk(
                                    &mut scratch,
                                    &h,
                                    data,
                                    false,
                                    ChunkPos {
                                        chunk: pos as u64,
                                        data: data_start as u64,
                                        end: buf.len() as u64,
                                    },
                                    opts.verify_crc,
                                    visit,
                                );
                                what = format!(
                                    "truncated chunk: {what}; recovered {} complete records \
                                     from its first {} bytes",
                                    r.records, r.decoded
                                );
                                if r.flow.is_break() {
                                    out.broke = true;
                                }
                            }
                        }
                    }
                }
                out.damage.push(damage(path, pos as u64, what));
                break;
            }
        };
        if opcode == op::CHUNK {
            match parse_record(opcode, body) {
                Ok(Record::Chunk { header, data }) => {
                    *out.compression
                        .entry(compression_name(&header.compression).to_string())
                        .or_insert(0) += 1;
                    if opts.decode_chunks && opts.want_chunk.is_none_or(|f| f(&header)) {
                        let data_off = end - data.len();
                        let r = decode_chunk(
                            &mut scratch,
                            &header,
                            &data,
                            true,
                            ChunkPos {
                                chunk: pos as u64,
                                data: data_off as u64,
                                end: end as u64,
                            },
                            opts.verify_crc,
                            visit,
                        );
                        if let Some(e) = r.error {
                            out.damage.push(damage(path, pos as u64, e));
                        }
                        if r.flow.is_break() {
                            out.broke = true;
                            break;
                        }
                    }
                }
                Ok(_) => unreachable!("parse_record(CHUNK) yields a chunk"),
                Err(e) => {
                    out.damage
                        .push(damage(path, pos as u64, format!("bad chunk record: {e}")))
                }
            }
        } else {
            match parse_record(opcode, body) {
                Ok(record) => {
                    let is_footer = matches!(record, Record::Footer(_));
                    let flow = visit(Item {
                        offset: pos as u64,
                        end: end as u64,
                        in_chunk: false,
                        record,
                    });
                    if flow.is_break() {
                        out.broke = true;
                        break;
                    }
                    if is_footer {
                        if &buf[end..] != MAGIC {
                            out.damage.push(damage(
                                path,
                                end as u64,
                                format!(
                                    "expected end magic after the footer, found {} bytes",
                                    buf.len() - end
                                ),
                            ));
                        }
                        break;
                    }
                }
                Err(e) => out.damage.push(damage(
                    path,
                    pos as u64,
                    format!("malformed record (opcode {opcode:#04x}): {e}"),
                )),
            }
        }
        pos = end;
    }
    out
}

/// A chunk picked for an indexed read.
struct Selected<'b> {
    header: records::ChunkHeader,
    data: Cow<'b, [u8]>,
    start: usize,
    end: usize,
    /// Set when the chunk record's own framing was damaged and the chunk was read through
    /// its chunk index instead: what was wrong (nothing lost by it).
    repaired: Option<String>,
}

/// Decompresses a whole chunk in one call into `out` (cleared first), or false when it cannot
/// (unknown compression, a declared size beyond the reservation bound, or damage): the
/// caller then uses the recovering decoder, which keeps whatever prefix decodes.
fn decompress_whole(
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

/// A chunk framed at its indexed offset and what a worker did to it, or why no chunk record
/// is there.
type Ready<'b> = std::result::Result<(Selected<'b>, Ahead), String>;

/// Frames and parses the chunk record a chunk index points at. When the record's opcode or
/// length field is damaged, the chunk is read through the chunk index alone (as the `mcap`
/// Python reader does: it skips the record prefix and trusts the chunk header), provided
/// the chunk header found there agrees with the index on compression and both sizes, and
/// exactly fills the indexed length; its records' CRC is then checked as usual.
fn locate_chunk<'b>(
    buf: &'b [u8],
    ci: &records::ChunkIndex,
) -> std::result::Result<Selected<'b>, String> {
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
) -> std::result::Result<Selected<'b>, String> {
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
enum Ahead {
    /// Decompressed bytes whose CRC matched (or that have none).
    Bytes(Vec<u8>),
    /// A stored (uncompressed) chunk whose CRC matched, or that has none, read in place.
    Verified,
    /// Neither: the visiting thread takes the recovering path, which reports the damage.
    Failed,
}

/// Where a chunk lies in the file.
#[derive(Clone, Copy)]
struct ChunkPos {
    chunk: u64,
    /// Offset of the first compressed byte.
    data: u64,
    /// End of the chunk record (of the file, for a truncated chunk).
    end: u64,
}

struct ChunkResult {
    flow: ControlFlow<()>,
    error: Option<String>,
    records: u64,
    decoded: usize,
}

/// Decompresses a chunk (all of it, or as much as decodes when `complete` is false) and
/// visits every complete record inside. For a complete chunk any shortfall, bad CRC or
/// truncated inner record is returned as an error; a bad CRC drops the whole chunk, since
/// its bytes cannot be trusted, while a shortfall keeps the complete records before it.
fn decode_chunk(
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

// CRC-32 (IEEE), as MCAP uses.
fn crc32(data: &[u8]) -> u32 {
    // SIMD (PCLMULQDQ) CRC: the table-driven one cost a third of a chunk's decode time.
    crc32fast::hash(data)
}

// ---------------------------------------------------------------------------------------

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
                        let r =
                            decode_chunk(&mut scratch, &raw, &bytes, true, pos, false, &mut visit);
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
                        &mut visit,
                    ),
                    Ahead::Failed => decode_chunk(
                        &mut scratch,
                        &c.header,
                        &c.data,
                        true,
                        pos,
                        true,
                        &mut visit,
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
                for ci in &selected {
                    let ready = locate_chunk(buf, ci).map(|c| (c, Ahead::Failed));
                    if visit_one(ci, ready).is_break() {
                        break;
                    }
                }
            }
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

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn crc32_matches_reference() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        let long: Vec<u8> = (0..1000u32).map(|i| (i * 7 + 3) as u8).collect();
        // Same value as the bitwise definition.
        let mut crc = !0u32;
        for &b in &long {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    0xEDB8_8320 ^ (crc >> 1)
                } else {
                    crc >> 1
                };
            }
        }
        assert_eq!(crc32(&long), !crc);
    }

    fn rec(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut v = vec![opcode];
        v.extend_from_slice(&(body.len() as u64).to_le_bytes());
        v.extend_from_slice(body);
        v
    }

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    /// A tiny unchunked MCAP: header, schema, channel, `n` messages, data end, footer.
    fn tiny(n: u64, with_footer: bool) -> Vec<u8> {
        let mut f = MAGIC.to_vec();
        f.extend(rec(op::HEADER, &[string("ros2"), string("test")].concat()));
        let mut schema = 1u16.to_le_bytes().to_vec();
        schema.extend(string("std_msgs/msg/String"));
        schema.extend(string("ros2msg"));
        schema.extend(string("string data"));
        f.extend(rec(op::SCHEMA, &schema));
        let mut ch = 7u16.to_le_bytes().to_vec();
        ch.extend(1u16.to_le_bytes());
        ch.extend(string("/chatter"));
        ch.extend(string("cdr"));
        ch.extend(0u32.to_le_bytes());
        f.extend(rec(op::CHANNEL, &ch));
        for i in 0..n {
            let mut m = 7u16.to_le_bytes().to_vec();
            m.extend((i as u32).to_le_bytes());
            m.extend((100 + i).to_le_bytes());
            m.extend((100 + i).to_le_bytes());
            m.extend([1, 2, 3, i as u8]);
            f.extend(rec(op::MESSAGE, &m));
        }
        f.extend(rec(op::DATA_END, &0u32.to_le_bytes()));
        if with_footer {
            f.extend(rec(op::FOOTER, &[0u8; 20]));
            f.extend_from_slice(MAGIC);
        }
        f
    }

    fn read_all(f: &mut McapFile) -> (Vec<(u32, u64, Vec<u8>)>, ReadReport) {
        crate::reader::read_all(f).unwrap()
    }

    #[test]
    fn reads_unchunked_file_and_reports_truncation() {
        let full = tiny(5, true);
        let mut f = McapFile::from_bytes("t.mcap", full.clone()).unwrap();
        assert_eq!(f.connections().len(), 1);
        let c = &f.connections()[0];
        assert_eq!(
            (c.topic.as_str(), c.msg_type.as_str()),
            ("/chatter", "std_msgs/msg/String")
        );
        assert_eq!(c.encoding, Encoding::Cdr);
        assert_eq!(c.definition_format, DefinitionFormat::Ros2Msg);
        assert_eq!(f.profile(), "ros2");
        let (got, rep) = read_all(&mut f);
        assert_eq!(got.len(), 5);
        assert!(rep.damage.is_empty(), "{:?}", rep.damage);
        assert!(rep.scanned);
        let s = f.summary().unwrap();
        assert_eq!(
            s.topics[&0],
            TopicStats {
                count: 5,
                first_ns: 100,
                last_ns: 104
            }
        );

        // Every cut after the magic opens, reads without error, and reports damage.
        for cut in 8..full.len() - 1 {
            let mut f = McapFile::from_bytes("t.mcap", full[..cut].to_vec()).unwrap();
            let (got, rep) = read_all(&mut f);
            assert!(got.len() <= 5);
            assert!(!rep.damage.is_empty(), "cut {cut}");
        }
        assert!(McapFile::from_bytes("t.mcap", full[..7].to_vec()).is_err());
        assert!(McapFile::from_bytes("t.mcap", b"not an mcap file".to_vec()).is_err());
    }

    #[test]
    fn topic_and_time_filters() {
        let mut f = McapFile::from_bytes("t.mcap", tiny(5, true)).unwrap();
        let mut n = 0;
        let filter = Filter {
            topics: None,
            start_ns: Some(101),
            end_ns: Some(103),
        };
        f.read(&filter, &mut |_m: Message<'_>| {
            n += 1;
            ControlFlow::Continue(())
        })
        .unwrap();
        assert_eq!(n, 2);
        let filter = Filter {
            topics: Some(vec!["/other".into()]),
            ..Filter::default()
        };
        let rep = f
            .read(&filter, &mut |_m: Message<'_>| ControlFlow::Continue(()))
            .unwrap();
        assert_eq!(rep.messages, 0);
    }

    #[test]
    fn garbage_after_magic_never_panics() {
        // Deterministic pseudo-random bodies after a valid magic.
        let mut x = 0x1234_5678_9abc_def0u64;
        for len in 0..400usize {
            let mut f = MAGIC.to_vec();
            for _ in 0..len {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                f.push((x >> 24) as u8);
            }
            // Small record lengths make the walker go deeper than random u64 lengths would.
            if len > 9 {
                f[9..17].copy_from_slice(&((len as u64 - 9) / 2).to_le_bytes());
            }
            if let Ok(mut m) = McapFile::from_bytes("g.mcap", f.clone()) {
                let _ = read_all(&mut m);
                let _ = m.summary();
            }
            f.extend_from_slice(MAGIC);
            if let Ok(mut m) = McapFile::from_bytes("g.mcap", f) {
                let _ = read_all(&mut m);
                let _ = m.summary();
            }
        }
    }

    #[test]
    fn attachment_body_too_short_is_an_error_not_a_panic() {
        // mcap::parse_record would slice body[header_len..len-4] and panic on this.
        let mut body = vec![0u8; 16];
        body.extend(string("a"));
        body.extend(string("b"));
        body.extend(0u64.to_le_bytes());
        body.push(0);
        assert!(parse_record(op::ATTACHMENT, &body).is_err());
    }
}
