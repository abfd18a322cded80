//! `metadata.yaml`: the fields of versions 1 to 9 a reader needs, parsed leniently (a
//! field of the wrong shape reads as empty rather than failing the bag).

use std::collections::BTreeMap;
use std::path::Path;

use serde_yaml::Value;

use crate::error::{Error, Result};

/// A topic as listed in `metadata.yaml`.
#[derive(Debug, Clone, PartialEq)]
pub struct BagTopic {
    /// Topic name.
    pub name: String,
    /// Message type, `pkg/msg/Type`.
    pub msg_type: String,
    /// Serialization format (`cdr`).
    pub serialization_format: String,
    /// Messages the recorder counted.
    pub message_count: u64,
    /// RIHS01 type hash (metadata v8+), empty when absent.
    pub type_description_hash: String,
}

/// One storage file as listed by `files:` (metadata v5+).
#[derive(Debug, Clone, PartialEq)]
pub struct BagFile {
    /// Path relative to the bag directory.
    pub path: String,
    /// First message time (ns).
    pub starting_time_ns: u64,
    /// Duration (ns).
    pub duration_ns: u64,
    /// Messages in the file.
    pub message_count: u64,
}

/// The fields of `metadata.yaml` (versions 1 to 9) a reader needs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BagMetadata {
    /// Metadata format version.
    pub version: u64,
    /// `sqlite3` or `mcap`.
    pub storage_identifier: String,
    /// Storage files relative to the bag directory, in bag order.
    pub relative_file_paths: Vec<String>,
    /// Per-file details (v5+; empty before).
    pub files: Vec<BagFile>,
    /// Bag start (ns since epoch).
    pub starting_time_ns: u64,
    /// Bag duration (ns).
    pub duration_ns: u64,
    /// Total messages the recorder counted.
    pub message_count: u64,
    /// Topics with their recorded counts.
    pub topics: Vec<BagTopic>,
    /// `zstd` or empty.
    pub compression_format: String,
    /// `FILE`, `MESSAGE` or empty.
    pub compression_mode: String,
    /// ROS distribution that wrote the bag (v6+), empty when absent.
    pub ros_distro: String,
    /// Free-form `custom_data` (v6+).
    pub custom_data: BTreeMap<String, String>,
}

impl BagMetadata {
    /// Parses the text of a `metadata.yaml`; `path` is for error messages.
    pub fn parse(path: &Path, text: &str) -> Result<BagMetadata> {
        let bad = |detail: String| Error::Metadata {
            path: path.to_path_buf(),
            detail,
        };
        let root: Value =
            serde_yaml::from_str(text).map_err(|e| bad(format!("invalid YAML: {e}")))?;
        let info = root.get("rosbag2_bagfile_information").ok_or_else(|| {
            bad("no `rosbag2_bagfile_information` key: not a rosbag2 metadata.yaml".into())
        })?;
        let u = |v: Option<&Value>| v.and_then(yaml_u64).unwrap_or(0);
        let st = |v: Option<&Value>| v.and_then(Value::as_str).unwrap_or("").to_string();
        let mut md = BagMetadata {
            version: u(info.get("version")),
            storage_identifier: st(info.get("storage_identifier")),
            starting_time_ns: u(info
                .get("starting_time")
                .and_then(|t| t.get("nanoseconds_since_epoch"))),
            duration_ns: u(info.get("duration").and_then(|t| t.get("nanoseconds"))),
            message_count: u(info.get("message_count")),
            compression_format: st(info.get("compression_format")),
            compression_mode: st(info.get("compression_mode")),
            ros_distro: st(info.get("ros_distro")),
            ..BagMetadata::default()
        };
        if let Some(Value::Sequence(seq)) = info.get("relative_file_paths") {
            md.relative_file_paths = seq
                .iter()
                .filter_map(|v| v.as_str().map(str::to_string))
                .collect();
        }
        if let Some(Value::Sequence(seq)) = info.get("files") {
            for f in seq {
                md.files.push(BagFile {
                    path: st(f.get("path")),
                    starting_time_ns: u(f
                        .get("starting_time")
                        .and_then(|t| t.get("nanoseconds_since_epoch"))),
                    duration_ns: u(f.get("duration").and_then(|t| t.get("nanoseconds"))),
                    message_count: u(f.get("message_count")),
                });
            }
        }
        if md.relative_file_paths.is_empty() {
            md.relative_file_paths = md
                .files
                .iter()
                .filter(|f| !f.path.is_empty())
                .map(|f| f.path.clone())
                .collect();
        }
        if let Some(Value::Sequence(seq)) = info.get("topics_with_message_count") {
            for t in seq {
                // `offered_qos_profiles` is a YAML string up to v8 and a list from v9; it is
                // not needed for reading, so its shape does not matter here.
                let tm = t.get("topic_metadata");
                md.topics.push(BagTopic {
                    name: st(tm.and_then(|m| m.get("name"))),
                    msg_type: st(tm.and_then(|m| m.get("type"))),
                    serialization_format: st(tm.and_then(|m| m.get("serialization_format"))),
                    message_count: u(t.get("message_count")),
                    type_description_hash: st(tm.and_then(|m| m.get("type_description_hash"))),
                });
            }
        }
        if let Some(Value::Mapping(m)) = info.get("custom_data") {
            for (k, v) in m {
                if let Some(k) = k.as_str() {
                    let v = match v {
                        Value::String(s) => s.clone(),
                        other => serde_yaml::to_string(other)
                            .unwrap_or_default()
                            .trim_end()
                            .to_string(),
                    };
                    md.custom_data.insert(k.to_string(), v);
                }
            }
        }
        Ok(md)
    }
}

fn yaml_u64(v: &Value) -> Option<u64> {
    match v {
        Value::Number(n) => n.as_u64().or_else(|| n.as_i64().map(|i| i.max(0) as u64)),
        Value::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_versions_parse() {
        let v9 = "rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration: {nanoseconds: 10}
  starting_time: {nanoseconds_since_epoch: 5}
  message_count: 3
  topics_with_message_count:
    - topic_metadata:
        name: /x
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 10
        type_description_hash: RIHS01_ab
      message_count: 3
  compression_format: ''
  compression_mode: ''
  relative_file_paths: [x_0.mcap]
  files:
    - path: x_0.mcap
      starting_time: {nanoseconds_since_epoch: 5}
      duration: {nanoseconds: 10}
      message_count: 3
  custom_data: {who: me}
  ros_distro: jazzy
";
        let md = BagMetadata::parse(Path::new("m.yaml"), v9).unwrap();
        assert_eq!(md.version, 9);
        assert_eq!(md.relative_file_paths, ["x_0.mcap"]);
        assert_eq!(md.files[0].message_count, 3);
        assert_eq!(md.topics[0].type_description_hash, "RIHS01_ab");
        assert_eq!(md.custom_data["who"], "me");
        assert_eq!(md.ros_distro, "jazzy");
        let v4 = "rosbag2_bagfile_information:
  version: 4
  storage_identifier: sqlite3
  relative_file_paths: [t.db3]
  duration: {nanoseconds: 1}
  starting_time: {nanoseconds_since_epoch: 2}
  message_count: 0
  topics_with_message_count: []
  custom_data: ~
";
        let md = BagMetadata::parse(Path::new("m.yaml"), v4).unwrap();
        assert_eq!((md.version, md.starting_time_ns), (4, 2));
        assert!(md.custom_data.is_empty());
        assert!(BagMetadata::parse(Path::new("m.yaml"), "foo: 1").is_err());
        assert!(BagMetadata::parse(Path::new("m.yaml"), ":\n- [").is_err());
    }
}
