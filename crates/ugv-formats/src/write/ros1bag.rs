//! ROS1 bag v2.0 writer: chunked (none, lz4 or bz2), with per-chunk index records and the
//! trailing connection and chunk-info records that indexed readers seek to.

use std::collections::BTreeMap;
use std::io::{self, Seek, SeekFrom, Write};

use crate::msg::Ros1Definition;

/// Chunk compression of a written bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BagCompression {
    /// Uncompressed chunks (JPEG frames and LiDAR packets barely compress).
    #[default]
    None,
    /// roslz4 (LZ4 frame) chunks.
    Lz4,
    /// bzip2 chunks.
    Bz2,
}

impl BagCompression {
    fn name(self) -> &'static str {
        match self {
            BagCompression::None => "none",
            BagCompression::Lz4 => "lz4",
            BagCompression::Bz2 => "bz2",
        }
    }
}

struct Conn {
    topic: String,
    fields: Vec<u8>,
}

#[derive(Default)]
struct ChunkInfo {
    pos: u64,
    start: i64,
    end: i64,
    counts: BTreeMap<u32, u32>,
}

/// Streams messages into a ROS1 bag; call [`BagWriter::finish`] to write the index.
pub struct BagWriter<W: Write + Seek> {
    out: W,
    pos: u64,
    compression: BagCompression,
    chunk_threshold: usize,
    conns: Vec<Conn>,
    chunk: Vec<u8>,
    chunk_info: ChunkInfo,
    // Per connection: (time, offset in the uncompressed chunk) of the open chunk.
    chunk_index: BTreeMap<u32, Vec<(i64, u32)>>,
    written_conn: Vec<bool>,
    chunks: Vec<ChunkInfo>,
}

fn field(buf: &mut Vec<u8>, name: &str, value: &[u8]) {
    buf.extend_from_slice(&((name.len() + 1 + value.len()) as u32).to_le_bytes());
    buf.extend_from_slice(name.as_bytes());
    buf.push(b'=');
    buf.extend_from_slice(value);
}

fn time_bytes(ns: i64) -> [u8; 8] {
    let ns = ns.max(0);
    let mut b = [0u8; 8];
    b[..4].copy_from_slice(&((ns / 1_000_000_000) as u32).to_le_bytes());
    b[4..].copy_from_slice(&((ns % 1_000_000_000) as u32).to_le_bytes());
    b
}

fn record(buf: &mut Vec<u8>, header: &[u8], data: &[u8]) {
    buf.extend_from_slice(&(header.len() as u32).to_le_bytes());
    buf.extend_from_slice(header);
    buf.extend_from_slice(&(data.len() as u32).to_le_bytes());
    buf.extend_from_slice(data);
}

const BAG_HEADER_LEN: usize = 4096;

impl<W: Write + Seek> BagWriter<W> {
    /// Starts a bag: magic line and a placeholder bag header, rewritten by `finish`.
    pub fn new(mut out: W, compression: BagCompression) -> io::Result<Self> {
        out.write_all(b"#ROSBAG V2.0\n")?;
        let mut w = BagWriter {
            out,
            pos: 13,
            compression,
            chunk_threshold: 768 * 1024,
            conns: Vec::new(),
            chunk: Vec::new(),
            chunk_info: ChunkInfo::default(),
            chunk_index: BTreeMap::new(),
            written_conn: Vec::new(),
            chunks: Vec::new(),
        };
        let header = w.bag_header(0, 0, 0);
        w.out.write_all(&header)?;
        w.pos += header.len() as u64;
        Ok(w)
    }

    /// Sets the uncompressed chunk size after which a chunk is closed (default 768 KiB).
    pub fn set_chunk_threshold(&mut self, bytes: usize) {
        self.chunk_threshold = bytes.max(1);
    }

    fn bag_header(&self, index_pos: u64, conns: u32, chunks: u32) -> Vec<u8> {
        let mut h = Vec::new();
        field(&mut h, "index_pos", &index_pos.to_le_bytes());
        field(&mut h, "conn_count", &conns.to_le_bytes());
        field(&mut h, "chunk_count", &chunks.to_le_bytes());
        field(&mut h, "op", &[0x03]);
        // The record is padded with spaces to 4096 bytes so it can be rewritten in place.
        let pad = BAG_HEADER_LEN - 8 - h.len();
        let mut rec = Vec::with_capacity(BAG_HEADER_LEN);
        record(&mut rec, &h, &vec![b' '; pad]);
        rec
    }

    /// Declares a topic with its type; returns the connection id for [`BagWriter::write`].
    pub fn add_connection(&mut self, topic: &str, def: &Ros1Definition, latching: bool) -> u32 {
        let id = self.conns.len() as u32;
        let mut fields = Vec::new();
        field(&mut fields, "topic", topic.as_bytes());
        field(&mut fields, "type", def.msg_type.as_bytes());
        field(&mut fields, "md5sum", def.md5sum.as_bytes());
        field(&mut fields, "message_definition", def.text.as_bytes());
        field(&mut fields, "callerid", b"/ugvdata_simulate");
        if latching {
            field(&mut fields, "latching", b"1");
        }
        self.conns.push(Conn {
            topic: topic.to_string(),
            fields,
        });
        self.written_conn.push(false);
        id
    }

    fn connection_record(&self, buf: &mut Vec<u8>, id: u32) {
        let c = &self.conns[id as usize];
        let mut h = Vec::new();
        field(&mut h, "op", &[0x07]);
        field(&mut h, "conn", &id.to_le_bytes());
        field(&mut h, "topic", c.topic.as_bytes());
        record(buf, &h, &c.fields);
    }

    /// Appends one serialized message received at `time_ns`.
    pub fn write(&mut self, conn: u32, time_ns: i64, data: &[u8]) -> io::Result<()> {
        if (conn as usize) >= self.conns.len() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("bag writer: unknown connection {conn}"),
            ));
        }
        if !self.written_conn[conn as usize] {
            // rosbag writes each connection record once, in the first chunk that uses it.
            let mut buf = std::mem::take(&mut self.chunk);
            self.connection_record(&mut buf, conn);
            self.chunk = buf;
            self.written_conn[conn as usize] = true;
        }
        let info = &mut self.chunk_info;
        if info.counts.is_empty() {
            info.start = time_ns;
            info.end = time_ns;
        }
        info.start = info.start.min(time_ns);
        info.end = info.end.max(time_ns);
        *info.counts.entry(conn).or_default() += 1;
        self.chunk_index
            .entry(conn)
            .or_default()
            .push((time_ns, self.chunk.len() as u32));
        let mut h = Vec::with_capacity(40);
        field(&mut h, "op", &[0x02]);
        field(&mut h, "conn", &conn.to_le_bytes());
        field(&mut h, "time", &time_bytes(time_ns));
        record(&mut self.chunk, &h, data);
        if self.chunk.len() >= self.chunk_threshold {
            self.close_chunk()?;
        }
        Ok(())
    }

    fn close_chunk(&mut self) -> io::Result<()> {
        if self.chunk_info.counts.is_empty() {
            return Ok(());
        }
        let raw = std::mem::take(&mut self.chunk);
        // Uncompressed chunks are written from the buffer itself, without a copy.
        let compressed = match self.compression {
            BagCompression::None => None,
            BagCompression::Lz4 => {
                let mut enc = lz4_flex::frame::FrameEncoder::new(Vec::new());
                enc.write_all(&raw)?;
                Some(enc.finish().map_err(io::Error::other)?)
            }
            BagCompression::Bz2 => {
                let mut enc = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::new(9));
                enc.write_all(&raw)?;
                Some(enc.finish()?)
            }
        };
        let data: &[u8] = compressed.as_deref().unwrap_or(&raw);
        let mut info = std::mem::take(&mut self.chunk_info);
        info.pos = self.pos;
        let mut h = Vec::new();
        field(&mut h, "op", &[0x05]);
        field(&mut h, "compression", self.compression.name().as_bytes());
        field(&mut h, "size", &(raw.len() as u32).to_le_bytes());
        let mut head = Vec::with_capacity(h.len() + 8);
        head.extend_from_slice(&(h.len() as u32).to_le_bytes());
        head.extend_from_slice(&h);
        head.extend_from_slice(&(data.len() as u32).to_le_bytes());
        self.out.write_all(&head)?;
        self.out.write_all(data)?;
        self.pos += (head.len() + data.len()) as u64;
        let mut buf = Vec::new();
        for (conn, entries) in std::mem::take(&mut self.chunk_index) {
            let mut h = Vec::new();
            field(&mut h, "op", &[0x04]);
            field(&mut h, "ver", &1u32.to_le_bytes());
            field(&mut h, "conn", &conn.to_le_bytes());
            field(&mut h, "count", &(entries.len() as u32).to_le_bytes());
            let mut d = Vec::with_capacity(entries.len() * 12);
            for (t, off) in entries {
                d.extend_from_slice(&time_bytes(t));
                d.extend_from_slice(&off.to_le_bytes());
            }
            record(&mut buf, &h, &d);
        }
        self.out.write_all(&buf)?;
        self.pos += buf.len() as u64;
        self.chunks.push(info);
        let mut raw = raw;
        raw.clear();
        self.chunk = raw;
        Ok(())
    }

    /// Closes the last chunk, writes connections and chunk infos, and rewrites the header.
    pub fn finish(mut self) -> io::Result<W> {
        self.close_chunk()?;
        let index_pos = self.pos;
        let mut buf = Vec::new();
        for id in 0..self.conns.len() as u32 {
            self.connection_record(&mut buf, id);
        }
        for c in &self.chunks {
            let mut h = Vec::new();
            field(&mut h, "op", &[0x06]);
            field(&mut h, "ver", &1u32.to_le_bytes());
            field(&mut h, "chunk_pos", &c.pos.to_le_bytes());
            field(&mut h, "start_time", &time_bytes(c.start));
            field(&mut h, "end_time", &time_bytes(c.end));
            field(&mut h, "count", &(c.counts.len() as u32).to_le_bytes());
            let mut d = Vec::new();
            for (conn, n) in &c.counts {
                d.extend_from_slice(&conn.to_le_bytes());
                d.extend_from_slice(&n.to_le_bytes());
            }
            record(&mut buf, &h, &d);
        }
        self.out.write_all(&buf)?;
        let header = self.bag_header(index_pos, self.conns.len() as u32, self.chunks.len() as u32);
        self.out.seek(SeekFrom::Start(13))?;
        self.out.write_all(&header)?;
        self.out.seek(SeekFrom::End(0))?;
        self.out.flush()?;
        Ok(self.out)
    }
}
