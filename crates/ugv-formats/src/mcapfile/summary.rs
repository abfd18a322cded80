//! The summary section, read through the footer: schemas, channels, statistics and chunk
//! indexes, and what they answer without reading the data section (per-topic figures, and
//! whether an indexed read covers every message).

use std::collections::BTreeMap;

use mcap::records::{self, op, Record};

use super::parse::{crc32, frame_at, parse_at, parse_record, Frame};
use super::{add_schema, add_stat, compression_name, McapFile, SchemaDef, MAGIC, RECORD_PREFIX};
use crate::types::{Summary, TopicStats};
use crate::util::le_u64;

/// Footer record: prefix + summary_start (8) + summary_offset_start (8) + summary_crc (4).
const FOOTER_RECORD_LEN: usize = RECORD_PREFIX + 20;

/// What the summary section holds.
#[derive(Debug, Default)]
pub(super) struct Index {
    pub(super) stats: Option<records::Statistics>,
    pub(super) schemas: BTreeMap<u16, SchemaDef>,
    pub(super) channels: BTreeMap<u16, records::Channel>,
    pub(super) chunk_indexes: Vec<records::ChunkIndex>,
    pub(super) attachment_indexes: usize,
    pub(super) metadata_indexes: usize,
}

impl McapFile {
    /// Chunk indexes sorted by offset, when an indexed read covers every message: the
    /// summary lists chunk indexes and (when it has statistics) all of the file's chunks.
    pub(super) fn indexed_chunks(&self) -> Option<Vec<&records::ChunkIndex>> {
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

    /// Whether the chunk record at `c`'s offset is the one `c` describes (opcode and length).
    pub(super) fn frames_as_indexed(&self, c: &records::ChunkIndex) -> bool {
        let (Ok(at), Some(declared)) = (
            usize::try_from(c.chunk_start_offset),
            c.chunk_length.checked_sub(RECORD_PREFIX as u64),
        ) else {
            return false;
        };
        self.buf.get(at) == Some(&op::CHUNK) && le_u64(&self.buf, at + 1) == Some(declared)
    }

    /// Chunks per compression, from the chunk indexes.
    pub(super) fn chunk_compressions(&self) -> BTreeMap<String, u64> {
        let mut compression = BTreeMap::new();
        for c in self.index.iter().flat_map(|ix| &ix.chunk_indexes) {
            *compression
                .entry(compression_name(&c.compression).to_string())
                .or_insert(0u64) += 1;
        }
        compression
    }

    /// Whether some indexed chunk does not frame as its index entry says.
    pub(super) fn a_chunk_contradicts_the_index(&self) -> bool {
        self.indexed_chunks()
            .is_some_and(|v| v.iter().any(|c| !self.frames_as_indexed(c)))
    }

    /// Exact per-channel figures from statistics + message indexes, or `None` when the index
    /// cannot give them (no statistics, missing message indexes, counts that disagree).
    pub(super) fn summary_from_index(&self) -> Option<Summary> {
        let ix = self.index.as_ref()?;
        let st = ix.stats.as_ref()?;
        let compression = self.chunk_compressions();
        let mut per: BTreeMap<u16, TopicStats> = BTreeMap::new();
        if st.message_count > 0 {
            let chunks = self.indexed_chunks()?;
            for c in chunks {
                if c.message_index_offsets.is_empty() {
                    return None;
                }
                // A chunk record that does not frame as its index entry says (a garbled
                // length) is recovered through the index and reported only by a pass over
                // the messages: the index is not the answer then (`info` scans and lists it).
                if !self.frames_as_indexed(c) {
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

/// Reads the summary section through the footer. `Ok(None)`: the file has no summary.
/// `Err`: it claims one but it is missing, truncated or fails its CRC.
pub(super) fn read_summary(buf: &[u8]) -> Result<Option<Index>, String> {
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
