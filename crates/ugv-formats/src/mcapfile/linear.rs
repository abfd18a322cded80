//! The linear walk: every top-level record from the start magic, in file order, chunks
//! opened on the way. It reads files without a usable summary, lists a file's records, and
//! recovers from damage: a truncated file yields every complete record before the cut.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

use mcap::records::{self, op, Record};

use super::chunks::{decode_chunk, ChunkPos};
use super::parse::{chunk_header, frame_at, parse_record, Cur, Frame};
use super::{
    add_schema, add_stat, check_magic, compression_name, McapFile, SchemaDef, MAGIC, RECORD_PREFIX,
};
use crate::error::Result;
use crate::types::{Damage, Summary, TopicStats};
use crate::util::map_file;

/// Result of a full linear pass.
#[derive(Debug, Default)]
pub(super) struct Scan {
    pub(super) header: Option<records::Header>,
    pub(super) schemas: BTreeMap<u16, SchemaDef>,
    pub(super) channels: BTreeMap<u16, records::Channel>,
    pub(super) stats: BTreeMap<u16, TopicStats>,
    pub(super) compression: BTreeMap<String, u64>,
    pub(super) attachments: u64,
    pub(super) metadata: u64,
    pub(super) damage: Vec<Damage>,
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

impl McapFile {
    pub(super) fn run_scan(&self) -> Scan {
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

    pub(super) fn summary_from_scan(&self, scan: &Scan) -> Summary {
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
}

/// A record handed to a walk visitor.
pub(super) struct Item<'r> {
    pub(super) offset: u64,
    pub(super) end: u64,
    pub(super) in_chunk: bool,
    pub(super) record: Record<'r>,
}

pub(super) type Visit<'v> = dyn for<'r> FnMut(Item<'r>) -> ControlFlow<()> + 'v;

pub(super) struct WalkOpts<'o> {
    pub(super) decode_chunks: bool,
    pub(super) verify_crc: bool,
    /// Chunks for which this returns false are not decompressed.
    pub(super) want_chunk: Option<&'o dyn Fn(&records::ChunkHeader) -> bool>,
    /// Called with consumed byte ranges so their mapped pages can leave the resident set.
    pub(super) release: Option<&'o dyn Fn(usize, usize)>,
}

/// Consumed bytes are handed back to the kernel in steps of this size (not per record:
/// unchunked files have records of a few bytes).
const RELEASE_STEP: usize = 32 << 20;

#[derive(Default)]
pub(super) struct WalkOutcome {
    pub(super) damage: Vec<Damage>,
    pub(super) compression: BTreeMap<String, u64>,
    pub(super) broke: bool,
}

pub(super) fn damage(path: &Path, offset: u64, what: impl Into<String>) -> Damage {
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
pub(super) fn walk(
    buf: &[u8],
    path: &Path,
    opts: &WalkOpts<'_>,
    visit: &mut Visit<'_>,
) -> WalkOutcome {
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

#[cfg(test)]
mod tests {
    use super::super::parse::tests::{rec, string};
    use super::*;
    use crate::reader::LogReader;
    use crate::types::{DefinitionFormat, Encoding, Filter, Message, ReadReport};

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
}
