//! ROS1 bag v2.0: indexed reads through chunk info records, and a scanning reader for
//! unindexed or truncated bags (`.bag.active` after a crash) that recovers every complete
//! message before the damage.
//!
//! Written here rather than on the `rosbag` crate because recovery needs record-level
//! control: partial chunks are decompressed as far as they go and every complete message
//! record inside is kept.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::reader::{LogReader, Sink};
use crate::types::{
    Connection, Damage, DefinitionFormat, Encoding, Filter, Format, Message, ReadReport, Summary,
    TopicStats,
};
use crate::util::{le_u32, le_u64, map_file, Fetch, Mapped};

/// The 13 bytes every ROS1 bag v2.0 starts with.
pub const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

const OP_MSG_DATA: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_INDEX_DATA: u8 = 0x04;
const OP_CHUNK: u8 = 0x05;
const OP_CHUNK_INFO: u8 = 0x06;
const OP_CONNECTION: u8 = 0x07;

/// A ROS1 bag opened for reading.
pub struct Ros1Bag {
    paths: Vec<PathBuf>,
    map: Mapped,
    connections: Vec<Connection>,
    /// Bag connection id → dense id.
    dense: HashMap<u32, u32>,
    /// Chunk infos from the index, in file order; empty when scanning.
    chunks: Vec<ChunkInfo>,
    indexed: bool,
    /// Statistics and damage from the scan at open (unindexed bags only).
    scan_summary: Option<(Summary, Vec<Damage>)>,
    /// Why the index was not used, when it was not.
    index_problem: Option<Damage>,
    /// See [`LogReader::set_prefault`].
    prefault: bool,
}

#[derive(Debug, Clone)]
struct ChunkInfo {
    pos: u64,
    start_ns: u64,
    end_ns: u64,
    /// (bag connection id, message count)
    counts: Vec<(u32, u32)>,
}

/// Receives (bag connection id, time, payload) of each message record.
type RawSink<'s> = dyn FnMut(u32, u64, Cow<'_, [u8]>) -> ControlFlow<()> + 's;

/// One framed record: header bytes, data bytes, and where the next record starts.
struct Record<'a> {
    header: &'a [u8],
    data: &'a [u8],
    end: usize,
}

/// Why a record could not be framed.
enum Frame {
    /// The buffer ends before the record does.
    Truncated {
        what: &'static str,
        declared: u64,
        available: u64,
    },
}

/// Frames the record at `pos`; `Ok(None)` at a clean end of buffer.
fn frame(buf: &[u8], pos: usize) -> std::result::Result<Option<Record<'_>>, Frame> {
    if pos == buf.len() {
        return Ok(None);
    }
    let avail = |p: usize| buf.len().saturating_sub(p) as u64;
    // A u32 length at `p` and that many bytes after it: where those bytes start and end.
    let sized = |p: usize, what_len: &'static str, what: &'static str| {
        let len = le_u32(buf, p).ok_or(Frame::Truncated {
            what: what_len,
            declared: 4,
            available: avail(p),
        })? as usize;
        let start = p + 4;
        let end = start
            .checked_add(len)
            .filter(|&e| e <= buf.len())
            .ok_or(Frame::Truncated {
                what,
                declared: len as u64,
                available: avail(start),
            })?;
        Ok((start, end))
    };
    let (hstart, hend) = sized(pos, "record header length", "record header")?;
    let (dstart, dend) = sized(hend, "record data length", "record data")?;
    Ok(Some(Record {
        header: &buf[hstart..hend],
        data: &buf[dstart..dend],
        end: dend,
    }))
}

/// Looks up `name` in a record header (`len name=value` fields).
fn field<'a>(header: &'a [u8], name: &[u8]) -> Option<&'a [u8]> {
    let mut p = 0usize;
    while p < header.len() {
        let len = le_u32(header, p)? as usize;
        let f = header.get(p + 4..(p + 4).checked_add(len)?)?;
        let eq = f.iter().position(|&b| b == b'=')?;
        if &f[..eq] == name {
            return Some(&f[eq + 1..]);
        }
        p += 4 + len;
    }
    None
}

fn op_of(header: &[u8]) -> Option<u8> {
    field(header, b"op").and_then(|v| v.first().copied())
}

fn u32_field(header: &[u8], name: &[u8]) -> Option<u32> {
    field(header, name).and_then(|v| le_u32(v, 0))
}

fn u64_field(header: &[u8], name: &[u8]) -> Option<u64> {
    field(header, name).and_then(|v| le_u64(v, 0))
}

/// ROS1 time (u32 sec, u32 nsec) → ns.
fn time_at(b: &[u8], pos: usize) -> Option<u64> {
    let sec = le_u32(b, pos)? as u64;
    let nsec = le_u32(b, pos + 4)? as u64;
    Some(sec * 1_000_000_000 + nsec)
}

fn time_field(header: &[u8], name: &[u8]) -> Option<u64> {
    field(header, name).and_then(|v| time_at(v, 0))
}

fn text(v: &[u8]) -> String {
    String::from_utf8_lossy(v).into_owned()
}

/// Builds a connection from a connection record (header holds `conn` and `topic`; the data
/// is a second header with `type`, `md5sum`, `message_definition`).
fn parse_connection(rec: &Record<'_>) -> Option<(u32, Connection)> {
    let id = u32_field(rec.header, b"conn")?;
    let topic = text(field(rec.header, b"topic")?);
    let msg_type = text(field(rec.data, b"type").unwrap_or_default());
    let md5 = field(rec.data, b"md5sum").map(text);
    let def = field(rec.data, b"message_definition")
        .map(text)
        .unwrap_or_default();
    Some((
        id,
        Connection {
            id: 0,
            topic,
            msg_type,
            encoding: Encoding::Ros1,
            definition_format: if def.is_empty() {
                DefinitionFormat::None
            } else {
                DefinitionFormat::Ros1Msg
            },
            definition: def,
            md5sum: md5,
        },
    ))
}

/// Decompressed chunk contents: borrowed for uncompressed chunks, owned otherwise.
struct ChunkData<'a> {
    bytes: Cow<'a, [u8]>,
    /// Set when decompression stopped early (damaged or truncated chunk).
    damage: Option<String>,
}

/// Largest decompressed chunk read. roscpp drops any message over 10^9 bytes ("a message of
/// over a gigabyte was predicted in tcpros"), and a recorder's chunk is 768 KB or one large
/// message, so a bigger declared size is a damaged or hostile field: honouring it let a
/// 2.4 KB bz2 chunk of zeros allocate 4 GiB (found by the `ros1bag` fuzz target's OOM limit).
pub const MAX_CHUNK_LEN: usize = 1 << 30;

/// Reads at most `size` bytes into `out`, growing it by doubling but never past `size`, so
/// the declared size bounds the allocation (`read_to_end` alone may double past it).
fn read_capped(r: impl Read, size: usize, out: &mut Vec<u8>) -> std::io::Result<()> {
    let mut r = r.take(size as u64);
    loop {
        let grow = out.capacity().max(64 << 10).min(size - out.len());
        if grow == 0 {
            return Ok(());
        }
        out.reserve_exact(grow);
        let spare = out.capacity() - out.len();
        if (&mut r).take(spare as u64).read_to_end(out)? < spare {
            return Ok(());
        }
    }
}

/// Decompresses a chunk record's data. A truncated or corrupt chunk yields what could be
/// decompressed plus a damage note, so complete messages inside are still recovered.
fn decompress<'a>(
    path: &Path,
    offset: u64,
    header: &[u8],
    data: &'a [u8],
    truncated: bool,
) -> Result<ChunkData<'a>> {
    let compression = field(header, b"compression").unwrap_or(b"none");
    let size = u32_field(header, b"size").unwrap_or(0) as usize;
    // The declared size is only a hint: never reserve more than compressed data could
    // plausibly expand to, so a corrupt size field cannot force a huge allocation.
    let reserve = size.min(data.len().saturating_mul(32).saturating_add(4096));
    let mut out = Vec::with_capacity(reserve);
    let res = match compression {
        b"none" => {
            let damage = (truncated || data.len() < size).then(|| {
                format!(
                    "uncompressed chunk cut after {} of {} bytes",
                    data.len(),
                    size
                )
            });
            return Ok(ChunkData {
                bytes: Cow::Borrowed(data),
                damage,
            });
        }
        b"bz2" | b"lz4" if size > MAX_CHUNK_LEN => {
            return Ok(ChunkData {
                bytes: Cow::Borrowed(&[]),
                damage: Some(format!(
                    "{} chunk declares {size} bytes uncompressed, over the {MAX_CHUNK_LEN}-byte \
                     limit: not decompressed",
                    text(compression)
                )),
            })
        }
        b"bz2" => read_capped(bzip2::read::BzDecoder::new(data), size, &mut out),
        b"lz4" => read_capped(lz4_flex::frame::FrameDecoder::new(data), size, &mut out),
        other => {
            return Err(Error::UnsupportedCompression {
                path: path.to_path_buf(),
                offset,
                compression: text(other),
            })
        }
    };
    let mut damage = match res {
        Ok(_) => None,
        Err(e) => Some(format!(
            "{} chunk: decompression stopped after {} bytes: {e}",
            text(compression),
            out.len()
        )),
    };
    if damage.is_none() && out.len() < size {
        damage = Some(format!(
            "{} chunk decompressed to {} of {} bytes",
            text(compression),
            out.len(),
            size
        ));
    }
    if damage.is_none() && truncated {
        damage = Some("chunk record cut short".into());
    }
    Ok(ChunkData {
        bytes: Cow::Owned(out),
        damage,
    })
}

/// A chunk made ready for visiting: where its record ends and its records' bytes, or `None`
/// when no chunk record is at the indexed offset.
type Ready<'a> = Option<(usize, Result<ChunkData<'a>>)>;

/// Frames the chunk record at `pos` and makes it ready for visiting, on a read-ahead worker:
/// decompressed, or (stored, when `fetch` is given) with its mapped pages faulted in or its
/// bytes copied out into a pooled buffer, so the visiting thread only walks its records.
fn prepare_chunk<'a>(
    path: &Path,
    map: &'a Mapped,
    pos: u64,
    fetch: Option<(&mut Fetch, &Pool)>,
) -> Ready<'a> {
    let buf: &[u8] = map;
    let rec = match frame(buf, usize::try_from(pos).ok()?) {
        Ok(Some(r)) if op_of(r.header) == Some(OP_CHUNK) => r,
        _ => return None,
    };
    let d = decompress(path, pos, rec.header, rec.data, false).map(|mut d| {
        if let (Cow::Borrowed(b), Some((fetch, pool))) = (&d.bytes, fetch) {
            if fetch.copying() {
                let mut out = pool.lock().expect("pool lock").pop().unwrap_or_default();
                if map.copy_out(b, &mut out) {
                    d.bytes = Cow::Owned(out);
                    return d;
                }
            }
            fetch.fault_in(b);
        }
        d
    });
    Some((rec.end, d))
}

/// Buffers of visited chunks, for workers copying stored chunks out.
type Pool = std::sync::Mutex<Vec<Vec<u8>>>;

/// Buffers kept in the pool: as many as can be in flight (two workers × three, plus one).
const POOLED_BUFFERS: usize = 8;

/// What a pass over records inside one chunk found.
#[derive(Default)]
struct InnerResult {
    damage: Option<(u64, String)>,
}

impl Ros1Bag {
    /// Opens a bag, using its index when it is intact and scanning it otherwise.
    pub fn open(path: &Path) -> Result<Ros1Bag> {
        Self::from_mapped(map_file(path)?, path)
    }

    /// Reads a bag held in memory like [`Ros1Bag::open`]; `name` labels errors and damage.
    pub fn from_bytes(bytes: Vec<u8>, name: &Path) -> Result<Ros1Bag> {
        Self::from_mapped(Mapped::Owned(bytes), name)
    }

    fn from_mapped(map: Mapped, path: &Path) -> Result<Ros1Bag> {
        map.advise_sequential();
        if map.len() < MAGIC.len() || &map[..MAGIC.len()] != MAGIC {
            return Err(Error::Malformed {
                path: path.to_path_buf(),
                offset: 0,
                what: "expected the ROS1 bag magic `#ROSBAG V2.0`".into(),
            });
        }
        let mut bag = Ros1Bag {
            paths: vec![path.to_path_buf()],
            map,
            connections: Vec::new(),
            dense: HashMap::new(),
            chunks: Vec::new(),
            indexed: false,
            scan_summary: None,
            index_problem: None,
            prefault: true,
        };
        match bag.load_index() {
            Ok(()) => bag.indexed = true,
            Err(d) => {
                bag.scan_at_open()?;
                // An index that should be there but is not means the tail was lost; a bag
                // still being recorded (index_pos 0) only lost data if the scan found damage.
                if d.what.contains("truncated") {
                    if let Some((_, damage)) = bag.scan_summary.as_mut() {
                        if damage.is_empty() {
                            damage.push(d.clone());
                        }
                    }
                }
                bag.index_problem = Some(d);
            }
        }
        Ok(bag)
    }

    /// True when reads go through the bag's index.
    pub fn is_indexed(&self) -> bool {
        self.indexed
    }

    fn path(&self) -> &Path {
        &self.paths[0]
    }

    fn damage(&self, offset: u64, what: impl Into<String>) -> Damage {
        Damage {
            path: self.path().to_path_buf(),
            offset,
            what: what.into(),
        }
    }

    /// Reads the bag header and the index section (connections + chunk infos).
    fn load_index(&mut self) -> std::result::Result<(), Damage> {
        let buf: &[u8] = &self.map;
        let start = MAGIC.len();
        let hdr = match frame(buf, start) {
            Ok(Some(r)) if op_of(r.header) == Some(OP_BAG_HEADER) => r,
            _ => return Err(self.damage(start as u64, "bag header record missing or cut")),
        };
        let index_pos = u64_field(hdr.header, b"index_pos").unwrap_or(0);
        let conn_count = u32_field(hdr.header, b"conn_count").unwrap_or(0);
        let chunk_count = u32_field(hdr.header, b"chunk_count").unwrap_or(0);
        if index_pos == 0 {
            return Err(self.damage(
                start as u64,
                "bag has no index (index_pos = 0): an unfinished recording",
            ));
        }
        if index_pos > buf.len() as u64
            || (index_pos == buf.len() as u64 && (conn_count > 0 || chunk_count > 0))
        {
            return Err(self.damage(
                index_pos,
                format!("index_pos {index_pos} lies beyond the end of the file ({} bytes): file truncated", buf.len()),
            ));
        }
        let mut conns: BTreeMap<u32, Connection> = BTreeMap::new();
        let mut chunks = Vec::new();
        let mut pos = index_pos as usize;
        loop {
            let rec = match frame(buf, pos) {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(Frame::Truncated { what, .. }) => {
                    return Err(self.damage(pos as u64, format!("index section: {what} cut short")))
                }
            };
            match op_of(rec.header) {
                Some(OP_CONNECTION) => {
                    let (id, c) = parse_connection(&rec).ok_or_else(|| {
                        self.damage(pos as u64, "connection record without conn/topic")
                    })?;
                    conns.insert(id, c);
                }
                Some(OP_CHUNK_INFO) => {
                    let chunk_pos = u64_field(rec.header, b"chunk_pos")
                        .ok_or_else(|| self.damage(pos as u64, "chunk info without chunk_pos"))?;
                    let n = u32_field(rec.header, b"count").unwrap_or(0) as usize;
                    if n.checked_mul(8).is_none_or(|b| b > rec.data.len()) {
                        return Err(self.damage(pos as u64, "chunk info count exceeds its data"));
                    }
                    let counts = (0..n)
                        .map(|i| {
                            (
                                le_u32(rec.data, i * 8).unwrap(),
                                le_u32(rec.data, i * 8 + 4).unwrap(),
                            )
                        })
                        .collect();
                    chunks.push(ChunkInfo {
                        pos: chunk_pos,
                        start_ns: time_field(rec.header, b"start_time").unwrap_or(0),
                        end_ns: time_field(rec.header, b"end_time").unwrap_or(u64::MAX),
                        counts,
                    });
                }
                _ => {}
            }
            pos = rec.end;
        }
        if conns.len() != conn_count as usize || chunks.len() != chunk_count as usize {
            return Err(self.damage(
                index_pos,
                format!(
                    "index lists {} connections / {} chunks, bag header says {conn_count} / {chunk_count}",
                    conns.len(),
                    chunks.len()
                ),
            ));
        }
        if let Some(c) = chunks.iter().find(|c| c.pos >= index_pos) {
            return Err(self.damage(c.pos, "chunk info points into or past the index section"));
        }
        chunks.sort_by_key(|c| c.pos);
        self.set_connections(conns);
        self.chunks = chunks;
        Ok(())
    }

    fn set_connections(&mut self, conns: BTreeMap<u32, Connection>) {
        self.connections.clear();
        self.dense.clear();
        for (i, (bag_id, mut c)) in conns.into_iter().enumerate() {
            c.id = i as u32;
            self.dense.insert(bag_id, i as u32);
            self.connections.push(c);
        }
    }

    /// Unindexed bag: one pass to learn connections and statistics.
    fn scan_at_open(&mut self) -> Result<()> {
        let mut conns = BTreeMap::new();
        let mut stats: BTreeMap<u32, TopicStats> = BTreeMap::new();
        let mut compression = BTreeMap::new();
        let mut damage = Vec::new();
        self.scan(
            &mut conns,
            &mut compression,
            &mut damage,
            &mut |bag_conn, t, _| {
                let s = stats.entry(bag_conn).or_default();
                if s.count == 0 {
                    s.first_ns = t;
                    s.last_ns = t;
                }
                s.count += 1;
                s.first_ns = s.first_ns.min(t);
                s.last_ns = s.last_ns.max(t);
                ControlFlow::Continue(())
            },
        )?;
        let ids: Vec<u32> = conns.keys().copied().collect();
        self.set_connections(conns);
        let topics = ids
            .iter()
            .enumerate()
            .map(|(i, id)| (i as u32, stats.remove(id).unwrap_or_default()))
            .collect();
        self.scan_summary = Some((
            Summary {
                topics,
                compression,
                from_index: false,
            },
            damage,
        ));
        Ok(())
    }

    /// Walks every record from the start, decompressing chunks, and calls `on_msg` with
    /// (bag connection id, time, payload) for each message record. Stops at the first
    /// framing damage, which is recorded.
    fn scan(
        &self,
        conns: &mut BTreeMap<u32, Connection>,
        compression: &mut BTreeMap<String, u64>,
        damage: &mut Vec<Damage>,
        on_msg: &mut RawSink<'_>,
    ) -> Result<()> {
        let buf: &[u8] = &self.map;
        let mut pos = MAGIC.len();
        loop {
            let (rec, truncated) = match frame(buf, pos) {
                Ok(Some(r)) => (r, false),
                Ok(None) => break,
                Err(Frame::Truncated {
                    what,
                    declared,
                    available,
                }) => {
                    // A chunk cut mid-data still holds complete messages: salvage them.
                    match partial_chunk(buf, pos) {
                        Some(r) => (r, true),
                        None => {
                            damage.push(self.damage(
                                pos as u64,
                                format!("{what} declares {declared} bytes but only {available} remain (file truncated)"),
                            ));
                            break;
                        }
                    }
                }
            };
            match op_of(rec.header) {
                Some(OP_CHUNK) => {
                    let comp = text(field(rec.header, b"compression").unwrap_or(b"none"));
                    *compression.entry(comp).or_default() += 1;
                    let chunk =
                        decompress(self.path(), pos as u64, rec.header, rec.data, truncated)?;
                    let inner =
                        self.walk_chunk(&chunk.bytes, Some(conns), &mut |c, t, d| on_msg(c, t, d));
                    if let Some(what) = chunk.damage.or(inner
                        .damage
                        .map(|(o, w)| format!("inside chunk at +{o}: {w}")))
                    {
                        damage.push(self.damage(pos as u64, what));
                        if truncated {
                            break;
                        }
                    }
                }
                Some(OP_CONNECTION) => {
                    if let Some((id, c)) = parse_connection(&rec) {
                        conns.entry(id).or_insert(c);
                    }
                }
                Some(OP_MSG_DATA) => {
                    // Uncommon outside chunks, but legal.
                    if let (Some(c), Some(t)) = (
                        u32_field(rec.header, b"conn"),
                        time_field(rec.header, b"time"),
                    ) {
                        if on_msg(c, t, Cow::Borrowed(rec.data)).is_break() {
                            return Ok(());
                        }
                    }
                }
                Some(OP_BAG_HEADER | OP_INDEX_DATA | OP_CHUNK_INFO) => {}
                _ => {
                    damage.push(self.damage(pos as u64, "record with unknown op code"));
                    break;
                }
            }
            if truncated {
                break;
            }
            self.map.release(pos, rec.end);
            pos = rec.end;
        }
        Ok(())
    }

    /// Walks the records inside a decompressed chunk. Connection records are collected
    /// when `conns` is given. Returns where the chunk's content was damaged, if it was.
    fn walk_chunk(
        &self,
        bytes: &[u8],
        mut conns: Option<&mut BTreeMap<u32, Connection>>,
        on_msg: &mut RawSink<'_>,
    ) -> InnerResult {
        let mut p = 0usize;
        loop {
            let rec = match frame(bytes, p) {
                Ok(Some(r)) => r,
                Ok(None) => return InnerResult::default(),
                Err(Frame::Truncated { what, .. }) => {
                    return InnerResult {
                        damage: Some((p as u64, format!("{what} cut short"))),
                    }
                }
            };
            match op_of(rec.header) {
                Some(OP_MSG_DATA) => {
                    match (
                        u32_field(rec.header, b"conn"),
                        time_field(rec.header, b"time"),
                    ) {
                        (Some(c), Some(t)) => {
                            if on_msg(c, t, Cow::Borrowed(rec.data)).is_break() {
                                return InnerResult::default();
                            }
                        }
                        _ => {
                            return InnerResult {
                                damage: Some((p as u64, "message record without conn/time".into())),
                            }
                        }
                    }
                }
                Some(OP_CONNECTION) => {
                    if let (Some(cs), Some((id, c))) =
                        (conns.as_deref_mut(), parse_connection(&rec))
                    {
                        cs.entry(id).or_insert(c);
                    }
                }
                _ => {
                    return InnerResult {
                        damage: Some((p as u64, "unexpected record op inside chunk".into())),
                    }
                }
            }
            p = rec.end;
        }
    }

    /// Per-connection first/last times from the index data records after each chunk.
    ///
    /// Cross-checked against the chunk records as it goes, on bytes this walk reads anyway:
    /// each chunk info must point at a chunk record that frames within the file and is
    /// followed by index data records holding the times of as many messages as the chunk
    /// info counts. A chunk that fails contributes its chunk info's counts and time range
    /// instead, and the summary is marked as not from the index (`from_index: false`), as
    /// the MCAP reader does when its index disagrees, so `info` reads every chunk and
    /// reports the damage rather than calling the bag clean on the index's word.
    fn indexed_summary(&self) -> Summary {
        let buf: &[u8] = &self.map;
        let mut topics: BTreeMap<u32, TopicStats> = (0..self.connections.len() as u32)
            .map(|i| (i, TopicStats::default()))
            .collect();
        let mut compression = BTreeMap::new();
        let mut consistent = true;
        // This chunk's figures from its index data records: (dense id, stats).
        let mut found: Vec<(u32, TopicStats)> = Vec::new();
        for chunk in &self.chunks {
            let promised: u64 = chunk.counts.iter().map(|&(_, n)| u64::from(n)).sum();
            let rec = match frame(buf, chunk.pos as usize) {
                Ok(Some(r)) if op_of(r.header) == Some(OP_CHUNK) => r,
                _ => {
                    consistent = false;
                    self.add_promised(&mut topics, chunk);
                    continue;
                }
            };
            let comp = text(field(rec.header, b"compression").unwrap_or(b"none"));
            *compression.entry(comp).or_default() += 1;
            let mut p = rec.end;
            let mut seen = 0;
            found.clear();
            let mut times = 0u64;
            while seen < chunk.counts.len() {
                let Ok(Some(ix)) = frame(buf, p) else { break };
                if op_of(ix.header) != Some(OP_INDEX_DATA) {
                    break;
                }
                seen += 1;
                p = ix.end;
                let (Some(bag_conn), Some(n)) = (
                    u32_field(ix.header, b"conn"),
                    u32_field(ix.header, b"count"),
                ) else {
                    continue;
                };
                let Some(&id) = self.dense.get(&bag_conn) else {
                    continue;
                };
                found.push((id, TopicStats::default()));
                let s = &mut found.last_mut().expect("just pushed").1;
                for i in 0..n as usize {
                    let Some(t) = time_at(ix.data, i * 12) else {
                        break;
                    };
                    if s.count == 0 {
                        s.first_ns = t;
                        s.last_ns = t;
                    }
                    s.count += 1;
                    s.first_ns = s.first_ns.min(t);
                    s.last_ns = s.last_ns.max(t);
                }
                times += s.count;
            }
            if times == promised {
                for (id, f) in &found {
                    merge_stats(topics.get_mut(id).expect("dense id"), f);
                }
            } else {
                // The chunk record's lengths do not lead to the index data records the
                // chunk info promises: its header or data length is damaged.
                consistent = false;
                self.add_promised(&mut topics, chunk);
            }
            // The index records sit after every chunk: drop the pages this walk touched as
            // it goes, or a long bag would map a window per chunk.
            self.map.release(chunk.pos as usize, p);
        }
        Summary {
            topics,
            compression,
            from_index: consistent,
        }
    }

    /// Adds what a chunk info promises (counts, the chunk's time range) to `topics`.
    fn add_promised(&self, topics: &mut BTreeMap<u32, TopicStats>, chunk: &ChunkInfo) {
        let end = if chunk.end_ns == u64::MAX {
            chunk.start_ns
        } else {
            chunk.end_ns
        };
        for &(bag_conn, n) in &chunk.counts {
            let (Some(id), true) = (self.dense.get(&bag_conn), n > 0) else {
                continue;
            };
            if let Some(s) = topics.get_mut(id) {
                let promised = TopicStats {
                    count: u64::from(n),
                    first_ns: chunk.start_ns,
                    last_ns: end,
                };
                merge_stats(s, &promised);
            }
        }
    }

    /// Why no chunk record could be framed at `pos`, where the index lists one: what the
    /// record's length fields declare against what the file holds, and what the index says
    /// the chunk held (those messages are lost).
    fn missing_chunk(&self, pos: u64) -> String {
        let buf: &[u8] = &self.map;
        let lost: u64 = self
            .chunks
            .iter()
            .filter(|c| c.pos == pos)
            .flat_map(|c| c.counts.iter())
            .map(|&(_, n)| u64::from(n))
            .sum();
        let found = match usize::try_from(pos).map(|p| frame(buf, p)) {
            Ok(Ok(Some(r))) => match op_of(r.header) {
                Some(op) => format!("a record with op 0x{op:02x}"),
                None => "a record without an op field".into(),
            },
            Ok(Ok(None)) => "the end of the file".into(),
            Ok(Err(Frame::Truncated {
                what,
                declared,
                available,
            })) => format!(
                "a record whose {what} declares {declared} bytes but only {available} remain \
                 in the file (a damaged length field)"
            ),
            Err(_) => "an offset beyond this platform's address space".into(),
        };
        format!(
            "expected the chunk record (op 0x05) the index lists here, found {found}; \
             the {lost} messages the index lists in this chunk were not read"
        )
    }
}

/// Folds `add` into `s` (counts add up, times widen).
fn merge_stats(s: &mut TopicStats, add: &TopicStats) {
    if add.count == 0 {
        return;
    }
    if s.count == 0 {
        s.first_ns = add.first_ns;
        s.last_ns = add.last_ns;
    } else {
        s.first_ns = s.first_ns.min(add.first_ns);
        s.last_ns = s.last_ns.max(add.last_ns);
    }
    s.count += add.count;
}

/// Frames a chunk record whose data runs past the end of the buffer, keeping what is there.
fn partial_chunk(buf: &[u8], pos: usize) -> Option<Record<'_>> {
    let hlen = le_u32(buf, pos)? as usize;
    let hend = (pos + 4).checked_add(hlen).filter(|&e| e <= buf.len())?;
    let header = &buf[pos + 4..hend];
    if op_of(header) != Some(OP_CHUNK) {
        return None;
    }
    let dstart = hend + 4;
    let data = buf.get(dstart.min(buf.len())..)?;
    Some(Record {
        header,
        data,
        end: buf.len(),
    })
}

impl LogReader for Ros1Bag {
    fn format(&self) -> Format {
        Format::Ros1Bag
    }

    fn paths(&self) -> &[PathBuf] {
        &self.paths
    }

    fn connections(&self) -> &[Connection] {
        &self.connections
    }

    fn summary(&mut self) -> Result<Summary> {
        match &self.scan_summary {
            Some((s, _)) => Ok(s.clone()),
            None => Ok(self.indexed_summary()),
        }
    }

    fn set_prefault(&mut self, on: bool) {
        self.prefault = on;
    }

    fn locator(&self) -> crate::reader::Locator {
        match &self.map {
            Mapped::Map(..) => crate::reader::Locator::of(0, &self.map),
            _ => crate::reader::Locator::default(),
        }
    }

    fn read(&mut self, filter: &Filter, sink: &mut Sink<'_>) -> Result<ReadReport> {
        let wanted: Vec<bool> = self
            .connections
            .iter()
            .map(|c| filter.accepts_topic(&c.topic))
            .collect();
        let mut report = ReadReport {
            scanned: !self.indexed,
            ..Default::default()
        };
        let dense = &self.dense;
        let stop = std::cell::Cell::new(false);
        let mut deliver = |bag_conn: u32, t: u64, data: Cow<'_, [u8]>| -> ControlFlow<()> {
            let Some(&id) = dense.get(&bag_conn) else {
                return ControlFlow::Continue(());
            };
            if !wanted[id as usize] || !filter.accepts_time(t) {
                return ControlFlow::Continue(());
            }
            report.messages += 1;
            let flow = sink(Message {
                connection: id,
                log_time_ns: t,
                data,
            });
            if flow.is_break() {
                stop.set(true);
            }
            flow
        };
        let mut damage = Vec::new();
        if self.indexed {
            let this = &*self;
            let buf: &[u8] = &this.map;
            // Select the chunks to read from the index alone, then frame and decompress (or
            // prefault) them on worker threads, two ahead each, while this thread visits them
            // in file order. Framing here would touch every chunk's first page up front, and
            // the kernel's fault-around would keep ~64 KiB per chunk resident until visited.
            let selected: Vec<u64> = this
                .chunks
                .iter()
                .filter(|chunk| {
                    filter.start_ns.is_none_or(|s| chunk.end_ns >= s)
                        && filter.end_ns.is_none_or(|e| chunk.start_ns < e)
                        && chunk
                            .counts
                            .iter()
                            .any(|(c, _)| dense.get(c).is_some_and(|&i| wanted[i as usize]))
                })
                .map(|chunk| chunk.pos)
                .collect();
            let path = this.path();
            let pf = this.prefault;
            let pool: Pool = std::sync::Mutex::new(Vec::new());
            let map = &this.map;
            // Everything before this offset has been consumed; the index records between
            // chunks are dropped along with the chunks.
            let mut released = 0usize;
            let mut visit = |pos: u64, ready: Ready<'_>| -> Result<bool> {
                let Some((end, data)) = ready else {
                    damage.push(this.damage(pos, this.missing_chunk(pos)));
                    return Ok(false);
                };
                let data = data?;
                let inner = this.walk_chunk(&data.bytes, None, &mut deliver);
                if let Some(what) = data.damage.or(inner
                    .damage
                    .map(|(o, w)| format!("inside chunk at +{o}: {w}")))
                {
                    damage.push(this.damage(pos, what));
                }
                // Only copying workers take buffers from the pool (and only with prefault on).
                if let (true, Cow::Owned(b)) = (pf, data.bytes) {
                    let mut p = pool.lock().expect("pool lock");
                    if p.len() < POOLED_BUFFERS {
                        p.push(b);
                    }
                }
                this.map.release(released.min(pos as usize), end);
                released = end;
                Ok(stop.get())
            };
            // Workers pay off when there is work to move: decompression, or faulting in the
            // pages of stored chunks when the caller leaves a core free (a bag compresses all
            // its chunks alike; the first one tells).
            let stored = selected
                .first()
                .and_then(|&p| frame(buf, usize::try_from(p).ok()?).ok().flatten())
                .is_some_and(|r| field(r.header, b"compression").unwrap_or(b"none") == b"none");
            if selected.len() >= 4 && (pf || !stored) {
                std::thread::scope(|scope| -> Result<()> {
                    const WORKERS: usize = 2;
                    let mut rxs = Vec::new();
                    for w in 0..WORKERS {
                        let (tx, rx) = std::sync::mpsc::sync_channel(2);
                        rxs.push(rx);
                        let sel = &selected;
                        let pool = &pool;
                        scope.spawn(move || {
                            let mut fetch = Fetch::new();
                            for &pos in sel.iter().skip(w).step_by(WORKERS) {
                                let f = pf.then_some((&mut fetch, pool));
                                if tx.send(prepare_chunk(path, map, pos, f)).is_err() {
                                    return;
                                }
                            }
                        });
                    }
                    for (i, &pos) in selected.iter().enumerate() {
                        let ready = rxs[i % WORKERS]
                            .recv()
                            .unwrap_or_else(|_| prepare_chunk(path, map, pos, None));
                        if visit(pos, ready)? {
                            break;
                        }
                    }
                    // Dropping the receivers (here or on an early return) stops the workers.
                    Ok(())
                })?;
            } else {
                for &pos in &selected {
                    if visit(pos, prepare_chunk(path, map, pos, None))? {
                        break;
                    }
                }
            }
        } else {
            let mut conns = BTreeMap::new();
            let mut compression = BTreeMap::new();
            self.scan(&mut conns, &mut compression, &mut damage, &mut deliver)?;
        }
        if damage.is_empty() && !self.indexed {
            if let Some(d) = self
                .index_problem
                .as_ref()
                .filter(|d| d.what.contains("truncated"))
            {
                damage.push(d.clone());
            }
        }
        report.damage = damage;
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The package directory: cargo's CARGO_MANIFEST_DIR at run time, so a test binary reused from
    /// another checkout of the same sources (cargo's fingerprints ignore the path) reads this
    /// checkout's fixtures; the compile-time value when run by hand.
    #[allow(dead_code)]
    fn manifest_dir() -> PathBuf {
        std::env::var_os("CARGO_MANIFEST_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| env!("CARGO_MANIFEST_DIR").into())
    }

    fn rec(fields: &[(&str, &[u8])], data: &[u8]) -> Vec<u8> {
        let mut h = Vec::new();
        for (k, v) in fields {
            let f = [k.as_bytes(), b"=", v].concat();
            h.extend_from_slice(&(f.len() as u32).to_le_bytes());
            h.extend_from_slice(&f);
        }
        let mut out = (h.len() as u32).to_le_bytes().to_vec();
        out.extend_from_slice(&h);
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(data);
        out
    }

    fn time(sec: u32, nsec: u32) -> Vec<u8> {
        [sec.to_le_bytes(), nsec.to_le_bytes()].concat()
    }

    /// An unindexed bag with one uncompressed chunk holding a connection and `n` messages.
    fn unindexed_bag(n: u32) -> Vec<u8> {
        // A connection record's data is a bare field block (no length words around it).
        let mut hdr = Vec::new();
        for (k, v) in [
            ("type", &b"std_msgs/Float32"[..]),
            ("md5sum", b"73fcbf46b49191e672908e50842a83d4"),
            ("message_definition", b"float32 data\n"),
        ] {
            let f = [k.as_bytes(), b"=", v].concat();
            hdr.extend_from_slice(&(f.len() as u32).to_le_bytes());
            hdr.extend_from_slice(&f);
        }
        let mut inner = rec(
            &[
                ("op", &[OP_CONNECTION]),
                ("conn", &0u32.to_le_bytes()),
                ("topic", b"/x"),
            ],
            &hdr,
        );
        for i in 0..n {
            inner.extend(rec(
                &[
                    ("op", &[OP_MSG_DATA]),
                    ("conn", &0u32.to_le_bytes()),
                    ("time", &time(10 + i, 5)),
                ],
                &(i as f32).to_le_bytes(),
            ));
        }
        let mut bag = MAGIC.to_vec();
        let fields: [(&str, &[u8]); 4] = [
            ("op", &[OP_BAG_HEADER]),
            ("index_pos", &0u64.to_le_bytes()),
            ("conn_count", &0u32.to_le_bytes()),
            ("chunk_count", &0u32.to_le_bytes()),
        ];
        let unpadded = rec(&fields, &[]).len();
        // recorders pad the bag header record's data to 4096 bytes with spaces
        bag.extend(rec(&fields, &vec![b' '; 4096 - unpadded]));
        bag.extend(rec(
            &[
                ("op", &[OP_CHUNK]),
                ("compression", b"none"),
                ("size", &(inner.len() as u32).to_le_bytes()),
            ],
            &inner,
        ));
        bag
    }

    fn read_all(bytes: &[u8]) -> (Vec<(u32, u64, Vec<u8>)>, ReadReport) {
        let dir = std::env::temp_dir().join(format!(
            "ugv-ros1bag-{}-{}",
            std::process::id(),
            bytes.len()
        ));
        std::fs::write(&dir, bytes).unwrap();
        let mut bag = Ros1Bag::open(&dir).unwrap();
        let mut got = Vec::new();
        let rep = bag
            .read(&Filter::default(), &mut |m| {
                got.push((m.connection, m.log_time_ns, m.data.into_owned()));
                ControlFlow::Continue(())
            })
            .unwrap();
        std::fs::remove_file(&dir).ok();
        (got, rep)
    }

    #[test]
    fn unindexed_bag_is_scanned() {
        let bag = unindexed_bag(5);
        let (got, rep) = read_all(&bag);
        assert!(rep.scanned);
        assert!(!rep.lossy());
        assert_eq!(got.len(), 5);
        assert_eq!(got[3].1, 13_000_000_005);
        assert_eq!(got[3].2, 3.0f32.to_le_bytes());
    }

    #[test]
    fn truncated_uncompressed_chunk_keeps_complete_messages() {
        let bag = unindexed_bag(50);
        let full = read_all(&bag).0;
        // every cut inside the chunk keeps exactly the messages wholly before it
        for cut in (4200..bag.len()).step_by(7) {
            let (got, rep) = read_all(&bag[..cut]);
            assert!(rep.lossy(), "cut {cut} must report damage");
            assert!(got.len() <= full.len());
            assert_eq!(&full[..got.len()], &got[..]);
            // each message record is 4+hdr+4+4 bytes; losing more than one is a bug
            let expect_min = full.len().saturating_sub(1 + (bag.len() - cut) / 40);
            assert!(
                got.len() + 1 >= expect_min.min(full.len()),
                "cut {cut}: got {}",
                got.len()
            );
        }
    }

    #[test]
    fn from_bytes_reads_like_open() {
        for bag in [unindexed_bag(4), unindexed_bag(4)[..4400].to_vec()] {
            let (from_file, file_report) = read_all(&bag);
            let mut in_memory = Ros1Bag::from_bytes(bag, Path::new("mem.bag")).unwrap();
            let mut got = Vec::new();
            let report = in_memory
                .read(&Filter::default(), &mut |m| {
                    got.push((m.connection, m.log_time_ns, m.data.into_owned()));
                    ControlFlow::Continue(())
                })
                .unwrap();
            assert_eq!(got, from_file);
            assert_eq!(report.messages, file_report.messages);
            assert_eq!(report.damage.len(), file_report.damage.len());
            assert_eq!(in_memory.paths(), [PathBuf::from("mem.bag")]);
        }
        assert!(Ros1Bag::from_bytes(b"#ROSBAG V1.2\n".to_vec(), Path::new("x")).is_err());
    }

    /// The peer-written bags (Python rosbags, 13 chunks each: stored, lz4, bz2), so reads go
    /// through the read-ahead workers.
    fn peer_bags() -> Vec<(&'static str, Vec<u8>)> {
        let dir = Path::new(&manifest_dir()).join("../../fixtures/peer-written");
        ["ros1.bag", "ros1-lz4.bag", "ros1-bz2.bag"]
            .into_iter()
            .map(|n| (n, std::fs::read(dir.join(n)).unwrap()))
            .collect()
    }

    type Got = Vec<(u32, u64, Vec<u8>)>;

    /// Reads a bag image from a file (mapped), with read-ahead prefaulting on or off, keeping
    /// at most `limit` messages (the sink breaks after that many).
    fn read_file(bytes: &[u8], prefault: bool, limit: usize) -> (Got, ReadReport, Ros1Bag) {
        static SEQ: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let p = std::env::temp_dir().join(format!(
            "ugv-ros1bag-ahead-{}-{}.bag",
            std::process::id(),
            SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        std::fs::write(&p, bytes).unwrap();
        let mut bag = Ros1Bag::open(&p).unwrap();
        std::fs::remove_file(&p).ok();
        bag.set_prefault(prefault);
        let mut got = Vec::new();
        let rep = bag
            .read(&Filter::default(), &mut |m| {
                got.push((m.connection, m.log_time_ns, m.data.into_owned()));
                if got.len() >= limit {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            })
            .unwrap();
        (got, rep, bag)
    }

    #[test]
    fn read_ahead_delivers_what_a_sequential_read_does() {
        for (name, bytes) in peer_bags() {
            let (seq, rep, bag) = read_file(&bytes, false, usize::MAX);
            assert!(
                bag.indexed && bag.chunks.len() >= 4,
                "{name}: {} chunks",
                bag.chunks.len()
            );
            assert_eq!(seq.len(), 224, "{name}");
            assert!(rep.damage.is_empty(), "{name}: {:?}", rep.damage);
            let (ahead, rep, _) = read_file(&bytes, true, usize::MAX);
            assert_eq!(ahead, seq, "{name}");
            assert!(rep.damage.is_empty(), "{name}: {:?}", rep.damage);
            // A sink that stops early stops the read (and its workers) there.
            let (first, rep, _) = read_file(&bytes, true, 50);
            assert_eq!(first, seq[..50], "{name}");
            assert_eq!(rep.messages, 50, "{name}");
            // Workers that copy stored chunks out with pread (as after a probe of expensive
            // faults) deliver the same messages.
            crate::util::FORCE_COPY.store(true, std::sync::atomic::Ordering::Relaxed);
            let (copied, rep, _) = read_file(&bytes, true, usize::MAX);
            crate::util::FORCE_COPY.store(false, std::sync::atomic::Ordering::Relaxed);
            assert_eq!(copied, seq, "{name}");
            assert!(rep.damage.is_empty(), "{name}: {:?}", rep.damage);
        }
    }

    #[test]
    fn a_damaged_chunk_read_ahead_is_reported_and_the_others_kept() {
        for (name, clean) in peer_bags() {
            for prefault in [true, false] {
                let (all, _, bag) = read_file(&clean, prefault, usize::MAX);
                let k = 3;
                let victim = bag.chunks[k].pos;
                let before: usize = bag.chunks[..k]
                    .iter()
                    .map(|c| c.counts.iter().map(|&(_, n)| n as usize).sum::<usize>())
                    .sum();
                let lost: usize = bag.chunks[k].counts.iter().map(|&(_, n)| n as usize).sum();
                // Garble the start of the chunk's data: the compressed stream's magic, or
                // (stored) the first inner record's header length.
                let Ok(Some(rec)) = frame(&clean, victim as usize) else {
                    panic!("{name}: no chunk record at {victim}")
                };
                let at = rec.end - rec.data.len();
                let mut bad = clean.clone();
                bad[at..at + 4].copy_from_slice(&[0xff; 4]);
                let (got, rep, _) = read_file(&bad, prefault, usize::MAX);
                assert_eq!(rep.damage.len(), 1, "{name} {prefault}: {:?}", rep.damage);
                assert_eq!(rep.damage[0].offset, victim, "{name} {prefault}");
                let mut want = all[..before].to_vec();
                want.extend_from_slice(&all[before + lost..]);
                assert_eq!(got, want, "{name} {prefault}");
            }
        }
    }

    /// A chunk record holding `inner` compressed with bz2 and declaring `size`.
    fn bz2_chunk(inner: &[u8], size: u32) -> Vec<u8> {
        use std::io::Write;
        let mut enc = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::fast());
        enc.write_all(inner).unwrap();
        rec(
            &[
                ("op", &[OP_CHUNK]),
                ("compression", b"bz2"),
                ("size", &size.to_le_bytes()),
            ],
            &enc.finish().unwrap(),
        )
    }

    #[test]
    fn chunk_declaring_more_than_the_limit_is_damage_not_allocation() {
        // The fuzzer's case was 2.4 KB of bz2 expanding to 3 GB of zeros under size
        // 0xffffffff; any stream will do once the declared size is over the limit.
        let good = unindexed_bag(3);
        let chunk_at = MAGIC.len() + 4096;
        let mut bag = good[..chunk_at].to_vec();
        bag.extend(bz2_chunk(&[0; 1 << 16], u32::MAX));
        bag.extend(&good[chunk_at..]);
        let (got, rep) = read_all(&bag);
        assert_eq!(
            got.len(),
            3,
            "the chunk after the refused one is still read"
        );
        assert_eq!(rep.damage.len(), 1, "{:?}", rep.damage);
        assert_eq!(rep.damage[0].offset, chunk_at as u64);
        assert!(rep.damage[0].what.contains("over the"), "{:?}", rep.damage);
    }

    #[test]
    fn decompression_stops_at_the_declared_size() {
        let chunk = bz2_chunk(&[0; 300_000], 1000);
        let Ok(Some(r)) = frame(&chunk, 0) else {
            panic!("chunk does not frame")
        };
        let out = decompress(Path::new("x"), 0, r.header, r.data, false).unwrap();
        assert_eq!((out.bytes.len(), out.damage), (1000, None));
        let mut out = Vec::new();
        read_capped(std::io::repeat(7), 300_000, &mut out).unwrap();
        assert_eq!(out.len(), 300_000);
        assert!(out.capacity() <= 300_000, "grew to {}", out.capacity());
    }

    #[test]
    fn bad_magic_is_an_error() {
        let p = std::env::temp_dir().join(format!("ugv-badmagic-{}", std::process::id()));
        std::fs::write(&p, b"#ROSBAG V1.2\nxxxx").unwrap();
        let e = Ros1Bag::open(&p).err().unwrap();
        assert!(e.to_string().contains("byte 0"), "{e}");
        std::fs::remove_file(&p).ok();
    }
}
