//! The drive manifest (`drive.json`): what the drive store holds and where it came from.
//! Its JSON Schema is `schemas/drive-manifest.schema.json`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use ugv_formats::Format;

use crate::config::{Clock, Role};
use crate::store::kind::Kind;

/// Schema identifier written into every drive manifest.
pub const DRIVE_SCHEMA: &str = "ugvdata/drive/2";

/// Schemas this version reads: stores of version 1 hold every payload (they have no
/// `payloads` field and no source locations) and read as they always did.
pub const READABLE_DRIVE_SCHEMAS: [&str; 2] = ["ugvdata/drive/1", DRIVE_SCHEMA];

/// Top level of `drive.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DriveManifest {
    /// Always [`DRIVE_SCHEMA`].
    pub schema: String,
    /// The tool that wrote it.
    pub tool: Tool,
    /// sha256 over the sources' hashes, the ingest config and the tool version: equal
    /// hashes mean an up-to-date store.
    pub inputs_hash: String,
    /// The `[ingest]` config used, as JSON.
    pub config: serde_json::Value,
    /// Input files.
    pub sources: Vec<Source>,
    /// Whether payloads that lie verbatim in the inputs were referenced or copied.
    #[serde(default)]
    pub payloads: Payloads,
    /// Decoded streams by name.
    pub streams: BTreeMap<String, Stream>,
    /// Topics not ingested (role `ignore`), with why.
    pub skipped_topics: Vec<SkippedTopic>,
    /// True when any input was damaged and data was lost.
    pub lossy: bool,
    /// Human-readable problems (damage, decode errors, disorder, gaps).
    pub problems: Vec<String>,
}

/// Where a drive store keeps its payloads (docs/drive-store.md, "Payloads").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Payloads {
    /// Payloads stored verbatim in an input (uncompressed bag and MCAP chunks, pcap
    /// packets) are references into it; the rest are copied into the store.
    Referenced,
    /// Every payload is copied into the store: it needs no input to be read
    /// (`ingest --copy-payloads`, and every store of schema version 1).
    #[default]
    Copied,
}

/// Program name and version.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Tool {
    /// `ugvdata`.
    pub name: String,
    /// Crate version.
    pub version: String,
}

/// One input log (a file or a rosbag2 directory).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Source {
    /// The path as given on the command line.
    pub path: String,
    /// Detected container format.
    pub format: Format,
    /// Files of the log with size and sha256.
    pub files: Vec<SourceFile>,
    /// True when the reader had no usable index and scanned the file.
    pub scanned: bool,
    /// Messages read.
    pub messages: u64,
    /// Damage found: everything intact before it was kept.
    pub damage: Vec<DamageNote>,
    /// Records skipped on purpose, by reason.
    pub skipped: BTreeMap<String, u64>,
}

/// One file of a source.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SourceFile {
    /// File name relative to the source path.
    pub name: String,
    /// Bytes.
    pub size: u64,
    /// Hex sha256.
    pub sha256: String,
    /// Where the file was at ingest, when blob chunks reference it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub location: Option<FileLocation>,
}

/// Where a source file that the store references was at ingest: looked for first relative
/// to the drive store (a project moved as a whole keeps working), then at its absolute path.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct FileLocation {
    /// The path relative to the drive store directory.
    pub from_store: String,
    /// The absolute path.
    pub absolute: String,
}

/// Where a file was damaged.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DamageNote {
    /// File.
    pub file: String,
    /// Byte offset of the damaged record.
    pub offset: u64,
    /// What was expected.
    pub what: String,
}

/// A time range in ns.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct TimeRange {
    /// First.
    pub first_ns: i64,
    /// Last.
    pub last_ns: i64,
}

/// A gap in a stream.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct GapNote {
    /// Time before the gap.
    pub after_ns: i64,
    /// Length.
    pub gap_ns: i64,
}

/// One decoded stream.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Stream {
    /// Topic in the log.
    pub topic: String,
    /// Message type as written by the log.
    pub msg_type: String,
    /// Role in the pipeline.
    pub role: Role,
    /// Whether the pipeline config named the role or ingest guessed it.
    pub role_source: RoleSource,
    /// Storage kind (table layout).
    pub kind: Kind,
    /// Indices into `sources` (several for a topic split across files).
    pub sources: Vec<usize>,
    /// Messages.
    pub count: u64,
    /// Table rows (more than messages for packets and transforms).
    pub rows: u64,
    /// The clock downstream stages use.
    pub clock: Clock,
    /// Receive-time range.
    pub log_time: Option<TimeRange>,
    /// Header-stamp range, when the type has a header.
    pub header_stamp: Option<TimeRange>,
    /// Mean rate on the chosen clock.
    pub rate_hz: Option<f64>,
    /// Nominal period on the chosen clock.
    pub period_ns: Option<i64>,
    /// Gaps longer than 3 periods on the chosen clock (first 100).
    pub gaps: Vec<GapNote>,
    /// Number of such gaps.
    pub gap_count: u64,
    /// Messages earlier than their predecessor on the chosen clock.
    pub out_of_order: u64,
    /// Messages that failed to decode (not stored).
    pub decode_errors: u64,
    /// Parquet table, relative to the drive directory.
    pub table: String,
    /// Blob file, relative to the drive directory.
    pub blob: Option<String>,
    /// sha256 of the table file.
    pub table_sha256: String,
    /// sha256 of the blob file.
    pub blob_sha256: Option<String>,
}

/// How a stream's role was decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoleSource {
    /// Named in the pipeline config.
    Config,
    /// Guessed from the message type and topic.
    Guessed,
}

impl std::fmt::Display for RoleSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RoleSource::Config => "config",
            RoleSource::Guessed => "guessed",
        })
    }
}

/// A topic that was not ingested.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SkippedTopic {
    /// Topic.
    pub topic: String,
    /// Type.
    pub msg_type: String,
    /// Index into `sources`.
    pub source: usize,
    /// Why.
    pub reason: String,
}
