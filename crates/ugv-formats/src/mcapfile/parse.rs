//! MCAP record framing and record bodies: the bounds-checked parser every path reads
//! through (no garbled length may panic it or make it reserve gigabytes), and the CRC-32.

use std::borrow::Cow;
use std::collections::BTreeMap;

use mcap::records::{self, op, Record};

use super::{MAGIC, RECORD_PREFIX};
use crate::util::{le_u32, le_u64};

pub(super) fn read_header(buf: &[u8]) -> Option<records::Header> {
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
pub(super) fn parse_at(buf: &[u8], offset: u64) -> Option<Record<'_>> {
    let off = usize::try_from(offset).ok()?;
    match frame_at(buf, off) {
        Frame::Rec { opcode, body, .. } => parse_record(opcode, body).ok(),
        _ => None,
    }
}

pub(super) enum Frame<'a> {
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

pub(super) fn frame_at(buf: &[u8], pos: usize) -> Frame<'_> {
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
pub(super) struct Cur<'a> {
    b: &'a [u8],
    pub(super) p: usize,
}

pub(super) type PResult<T> = Result<T, String>;

impl<'a> Cur<'a> {
    pub(super) fn new(b: &'a [u8]) -> Self {
        Cur { b, p: 0 }
    }
    pub(super) fn take(&mut self, n: u64) -> PResult<&'a [u8]> {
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
    pub(super) fn rest(&mut self) -> &'a [u8] {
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

pub(super) fn chunk_header(c: &mut Cur<'_>) -> PResult<records::ChunkHeader> {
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
pub(super) fn parse_record(opcode: u8, body: &[u8]) -> PResult<Record<'_>> {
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

// CRC-32 (IEEE), as MCAP uses.
pub(super) fn crc32(data: &[u8]) -> u32 {
    // SIMD (PCLMULQDQ) CRC: the table-driven one cost a third of a chunk's decode time.
    crc32fast::hash(data)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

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

    pub(in crate::mcapfile) fn rec(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut v = vec![opcode];
        v.extend_from_slice(&(body.len() as u64).to_le_bytes());
        v.extend_from_slice(body);
        v
    }

    pub(in crate::mcapfile) fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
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
