//! The plain types every reader produces: connections, messages, summaries, damage reports.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Container formats, detected by magic bytes.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// ROS1 bag v2.0.
    Ros1Bag,
    /// rosbag2 with sqlite3 storage (directory or bare .db3).
    Rosbag2Sqlite3,
    /// rosbag2 with MCAP storage (directory with metadata.yaml).
    Rosbag2Mcap,
    /// A plain MCAP file.
    Mcap,
    /// libpcap capture.
    Pcap,
    /// pcapng capture.
    Pcapng,
}

impl Format {
    /// Short stable name used in manifests and `info`.
    pub fn name(self) -> &'static str {
        match self {
            Format::Ros1Bag => "ros1-bag",
            Format::Rosbag2Sqlite3 => "rosbag2-sqlite3",
            Format::Rosbag2Mcap => "rosbag2-mcap",
            Format::Mcap => "mcap",
            Format::Pcap => "pcap",
            Format::Pcapng => "pcapng",
        }
    }
}

/// How a connection's payload bytes are serialized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Encoding {
    /// ROS1 serialization (little endian, packed).
    Ros1,
    /// ROS2 CDR with its 4-byte encapsulation header.
    Cdr,
    /// Raw bytes with no serialization (e.g. a UDP payload from a pcap).
    Raw,
    /// Anything else (json, protobuf, ...): passed through, not decoded.
    Other,
}

/// The language a message definition is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DefinitionFormat {
    /// ROS1 `.msg` text with `MSG:` dependency sections.
    Ros1Msg,
    /// ROS2 `.msg` text with `MSG:` dependency sections.
    Ros2Msg,
    /// ROS2 IDL.
    Ros2Idl,
    /// No definition carried by the log.
    None,
}

/// A topic as declared by the log: one stream of messages of one type.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Connection {
    /// Reader-local id, dense from 0; the key messages refer to.
    pub id: u32,
    /// Topic name, e.g. `/velodyne_packets`.
    pub topic: String,
    /// Message type as written by the log (`pkg/Type` or `pkg/msg/Type`).
    pub msg_type: String,
    /// Payload serialization.
    pub encoding: Encoding,
    /// Definition text (empty when none).
    pub definition: String,
    /// Language of `definition`.
    pub definition_format: DefinitionFormat,
    /// ROS1 md5sum, when the log carries one.
    pub md5sum: Option<String>,
}

/// One message, borrowing its bytes from the reader's buffer when it can.
#[derive(Debug, Clone)]
pub struct Message<'a> {
    /// Index into the reader's connections.
    pub connection: u32,
    /// Receive time of the log (bag time, MCAP log_time, pcap capture time), ns since epoch.
    pub log_time_ns: u64,
    /// Serialized payload.
    pub data: Cow<'a, [u8]>,
}

/// Which messages to read.
#[derive(Debug, Clone, Default)]
pub struct Filter {
    /// Only these topics (all when `None`).
    pub topics: Option<Vec<String>>,
    /// Only log times at or after this (ns).
    pub start_ns: Option<u64>,
    /// Only log times strictly before this (ns).
    pub end_ns: Option<u64>,
}

impl Filter {
    /// True when a message of `topic` at `log_time_ns` passes.
    pub fn accepts(&self, topic: &str, log_time_ns: u64) -> bool {
        self.accepts_topic(topic) && self.accepts_time(log_time_ns)
    }
    /// True when the topic passes.
    pub fn accepts_topic(&self, topic: &str) -> bool {
        self.topics
            .as_ref()
            .is_none_or(|t| t.iter().any(|x| x == topic))
    }
    /// True when the time passes.
    pub fn accepts_time(&self, log_time_ns: u64) -> bool {
        self.start_ns.is_none_or(|s| log_time_ns >= s)
            && self.end_ns.is_none_or(|e| log_time_ns < e)
    }
}

/// Damage found while reading: everything before `offset` that was intact was delivered.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Damage {
    /// File the damage is in.
    pub path: PathBuf,
    /// Byte offset of the first damaged record.
    pub offset: u64,
    /// What was expected there.
    pub what: String,
}

impl std::fmt::Display for Damage {
    /// `FILE: at byte N: WHAT`, the form every command reports damage in.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: at byte {}: {}",
            self.path.display(),
            self.offset,
            self.what
        )
    }
}

/// Per-topic statistics, from an index when one exists or from a full scan.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TopicStats {
    /// Number of messages.
    pub count: u64,
    /// First log time (ns); 0 when count is 0.
    pub first_ns: u64,
    /// Last log time (ns); 0 when count is 0.
    pub last_ns: u64,
}

/// What a reader can tell about its file without reading every message.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Per connection id, its statistics.
    pub topics: BTreeMap<u32, TopicStats>,
    /// Chunk compressions seen (`none`, `bz2`, `lz4`, `zstd`) and their chunk counts.
    pub compression: BTreeMap<String, u64>,
    /// True when these figures come from an index rather than a scan.
    pub from_index: bool,
}

/// What happened during a full read.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ReadReport {
    /// Messages delivered to the callback.
    pub messages: u64,
    /// True when the file had no usable index and was scanned.
    pub scanned: bool,
    /// Damage that stopped or limited the read; intact data before it was delivered.
    pub damage: Vec<Damage>,
    /// Records skipped on purpose, by reason (e.g. `arp`, `udp-port-53`), with counts.
    pub skipped: BTreeMap<String, u64>,
    /// Damage read around without losing data (e.g. an MCAP chunk record whose length
    /// field is garbled, read through the summary's chunk index instead): reported, but
    /// not [`lossy`](ReadReport::lossy).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub repaired: Vec<Damage>,
}

impl ReadReport {
    /// True when data was lost (the CLI exits 3).
    pub fn lossy(&self) -> bool {
        !self.damage.is_empty()
    }
}
