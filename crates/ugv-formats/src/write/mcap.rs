//! MCAP writer with the ROS1 profile (`ros1msg` schemas, `ros1` messages), on the mcap crate.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use std::io::Result;

use crate::msg::Ros1Definition;

/// Chunk compression of a written MCAP file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum McapCompression {
    /// Uncompressed chunks.
    None,
    /// LZ4 frames: a quarter of zstd's CPU, nearly its ratio on JPEG-heavy drives.
    #[default]
    Lz4,
    /// zstd level 1.
    Zstd,
}

impl McapCompression {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            McapCompression::None => "none",
            McapCompression::Lz4 => "lz4",
            McapCompression::Zstd => "zstd",
        }
    }
}

/// Streams ROS1-serialized messages into an MCAP file (chunked, full summary).
pub struct McapRos1Writer<W: Write + Seek> {
    inner: mcap::Writer<W>,
    schemas: BTreeMap<String, u16>,
    seq: BTreeMap<u16, u32>,
}

fn err(e: mcap::McapError) -> std::io::Error {
    std::io::Error::other(format!("writing MCAP: {e}"))
}

impl<W: Write + Seek> McapRos1Writer<W> {
    /// Starts an MCAP file with the `ros1` profile and the given chunk compression.
    pub fn new(out: W, compression: McapCompression) -> Result<Self> {
        let compression = match compression {
            McapCompression::None => None,
            McapCompression::Lz4 => Some(mcap::Compression::Lz4),
            McapCompression::Zstd => Some(mcap::Compression::Zstd),
        };
        let inner = mcap::WriteOptions::new()
            .profile("ros1")
            .library("ugvdata")
            .compression(compression)
            .compression_level(1)
            .chunk_size(Some(4 * 1024 * 1024))
            .create(out)
            .map_err(err)?;
        Ok(McapRos1Writer {
            inner,
            schemas: BTreeMap::new(),
            seq: BTreeMap::new(),
        })
    }

    /// Declares a topic; returns the channel id for [`McapRos1Writer::write`].
    pub fn add_channel(
        &mut self,
        topic: &str,
        def: &Ros1Definition,
        latching: bool,
    ) -> Result<u16> {
        let schema = match self.schemas.get(&def.msg_type) {
            Some(id) => *id,
            None => {
                let id = self
                    .inner
                    .add_schema(&def.msg_type, "ros1msg", def.text.as_bytes())
                    .map_err(err)?;
                self.schemas.insert(def.msg_type.clone(), id);
                id
            }
        };
        let mut meta = BTreeMap::new();
        meta.insert("md5sum".to_string(), def.md5sum.clone());
        meta.insert("callerid".to_string(), "/ugvdata_simulate".to_string());
        if latching {
            meta.insert("latching".to_string(), "1".to_string());
        }
        self.inner
            .add_channel(schema, topic, "ros1", &meta)
            .map_err(err)
    }

    /// Appends one message; `log_time_ns` is the receive time, `publish_ns` the header stamp.
    pub fn write(
        &mut self,
        channel: u16,
        log_time_ns: i64,
        publish_ns: i64,
        data: &[u8],
    ) -> Result<()> {
        let seq = self.seq.entry(channel).or_default();
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time: log_time_ns.max(0) as u64,
            publish_time: publish_ns.max(0) as u64,
        };
        self.inner
            .write_to_known_channel(&header, data)
            .map_err(err)
    }

    /// Writes the summary section and footer; returns the underlying writer.
    pub fn finish(mut self) -> Result<W> {
        self.inner.finish().map_err(err)?;
        Ok(self.inner.into_inner())
    }
}
