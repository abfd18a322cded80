//! rosbag2 compression: `compression_mode: FILE` (a storage file decompressed to a private
//! temporary file, since SQLite needs a real file) and `compression_mode: MESSAGE` (every
//! payload a zstd frame, decompressed into one reused buffer; frames that fail are damage).

use std::path::Path;

use super::storage::{temp_path, TempFile, ZSTD_MAGIC};
use crate::error::{Error, Result};
use crate::types::{Damage, ReadReport};

pub(super) fn zstd_decoder(
    f: &Path,
) -> Result<zstd::stream::read::Decoder<'static, std::io::BufReader<std::fs::File>>> {
    let file = std::fs::File::open(f).map_err(|e| Error::io(f, e))?;
    zstd::stream::read::Decoder::new(file).map_err(|e| Error::io(f, e))
}

/// Decompresses a `.db3.zstd` into a private temporary file: SQLite needs a real file.
pub(super) fn decompress_to_temp(f: &Path, inner_name: &str) -> Result<TempFile> {
    let tmp = temp_path(inner_name);
    let guard = TempFile(tmp.clone());
    let mut out = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let mut dec = zstd_decoder(f)?;
    std::io::copy(&mut dec, &mut out).map_err(|e| Error::Decompress {
        path: f.to_path_buf(),
        offset: 0,
        compression: "zstd".into(),
        detail: e.to_string(),
    })?;
    Ok(guard)
}

/// Decompresses the per-message zstd frames of `compression_mode: MESSAGE` into one reused
/// buffer (no allocation per message once it has grown).
pub(super) struct MessageZstd {
    dec: zstd::bulk::Decompressor<'static>,
    buf: Vec<u8>,
}

/// Largest content a single message frame may declare (CDR lengths are 32-bit).
const MAX_MESSAGE_BYTES: u64 = u32::MAX as u64;

impl MessageZstd {
    pub(super) fn new() -> std::io::Result<MessageZstd> {
        Ok(MessageZstd {
            dec: zstd::bulk::Decompressor::new()?,
            buf: Vec::new(),
        })
    }

    /// The decompressed payload, or what was wrong with the frame.
    pub(super) fn decompress(&mut self, frame: &[u8]) -> std::result::Result<&[u8], String> {
        if !frame.starts_with(ZSTD_MAGIC) {
            return Err(format!(
                "expected a zstd frame (magic 28 b5 2f fd), found {}",
                if frame.is_empty() {
                    "an empty payload".to_string()
                } else {
                    crate::util::hex_prefix(frame, 8)
                }
            ));
        }
        self.buf.clear();
        match zstd::zstd_safe::get_frame_content_size(frame) {
            Ok(Some(n)) if n > MAX_MESSAGE_BYTES => {
                return Err(format!(
                    "zstd frame declares {n} bytes of content, more than a message can hold \
                     ({MAX_MESSAGE_BYTES})"
                ))
            }
            Ok(Some(n)) => {
                self.buf
                    .try_reserve(n as usize)
                    .map_err(|e| format!("cannot allocate {n} bytes for the message: {e}"))?;
                if self.dec.decompress_to_buffer(frame, &mut self.buf).is_ok() {
                    return Ok(&self.buf);
                }
                // Concatenated frames or a wrong size field: the streaming decoder says
                // which, or reads it anyway.
                self.buf.clear();
            }
            Ok(None) | Err(_) => {}
        }
        zstd::stream::copy_decode(frame, &mut self.buf)
            .map_err(|e| format!("zstd decompression failed: {e}"))?;
        Ok(&self.buf)
    }
}

/// Messages of one storage file whose zstd frame did not decompress: the first is named,
/// the rest counted, in one damage entry.
#[derive(Default)]
pub(super) struct BadFrames {
    first: Option<(String, String)>,
    pub(super) count: u64,
}

impl BadFrames {
    pub(super) fn note(&mut self, record: impl FnOnce() -> String, err: String) {
        self.count += 1;
        if self.first.is_none() {
            self.first = Some((record(), err));
        }
    }

    pub(super) fn report(&self, path: &Path, report: &mut ReadReport) {
        if let Some((record, err)) = &self.first {
            let more = if self.count > 1 {
                format!(
                    "; {} messages of this file were skipped for this reason",
                    self.count
                )
            } else {
                String::new()
            };
            report.damage.push(Damage {
                path: path.to_path_buf(),
                offset: 0,
                what: format!(
                    "{record}: payload does not decompress (the bag declares \
                     compression_mode: MESSAGE, zstd): {err}; message skipped{more}"
                ),
            });
        }
    }
}
