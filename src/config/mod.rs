//! Pipeline configuration (`pipelines/*.toml`): the parts each stage reads, validated with
//! errors that name the offending key.

pub mod dataset;
pub mod odometry;

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// What a stream is for in the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Camera frames (Image / CompressedImage).
    Camera,
    /// Camera intrinsics.
    CameraInfo,
    /// Raw LiDAR packets (VelodyneScan, pcap data packets).
    Lidar,
    /// LiDAR position (GPS/PPS) packets.
    LidarPosition,
    /// Decoded point clouds.
    Pointcloud,
    /// Tele-operation steering command.
    Steering,
    /// Wheel odometry.
    WheelOdom,
    /// Visual odometry.
    VisualOdom,
    /// Odometry of unknown origin.
    Odom,
    /// Ground-truth poses.
    GroundTruth,
    /// Other poses.
    Pose,
    /// Inertial measurements.
    Imu,
    /// Transforms.
    Tf,
    /// Static transforms.
    TfStatic,
    /// GNSS fixes.
    Gnss,
    /// A scalar signal.
    Scalar,
    /// Kept raw, undecoded.
    Raw,
    /// Not ingested.
    Ignore,
}

impl Role {
    /// The snake_case name used for stream names and manifests.
    pub fn name(self) -> &'static str {
        match self {
            Role::Camera => "camera",
            Role::CameraInfo => "camera_info",
            Role::Lidar => "lidar",
            Role::LidarPosition => "lidar_position",
            Role::Pointcloud => "pointcloud",
            Role::Steering => "steering",
            Role::WheelOdom => "wheel_odom",
            Role::VisualOdom => "visual_odom",
            Role::Odom => "odom",
            Role::GroundTruth => "ground_truth",
            Role::Pose => "pose",
            Role::Imu => "imu",
            Role::Tf => "tf",
            Role::TfStatic => "tf_static",
            Role::Gnss => "gnss",
            Role::Scalar => "scalar",
            Role::Raw => "raw",
            Role::Ignore => "ignore",
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which clock a stream's time axis uses downstream; both are always stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// The log's receive time (bag time, MCAP log_time, pcap capture time).
    Log,
    /// The message's header.stamp (sensor or driver time).
    Header,
}

impl Clock {
    /// The snake_case name used in manifests.
    pub fn name(self) -> &'static str {
        match self {
            Clock::Log => "log",
            Clock::Header => "header",
        }
    }
}

impl std::fmt::Display for Clock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The `[ingest]` section.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IngestConfig {
    /// Topic → role; topics not listed get a role guessed from their type and name.
    pub roles: BTreeMap<String, Role>,
    /// Role → clock override (default: header stamp when the stream has one).
    pub clock: BTreeMap<Role, Clock>,
    /// Target size of an uncompressed blob chunk in bytes.
    pub blob_chunk_bytes: usize,
    /// zstd level of blob chunks; 0 stores every chunk raw (fastest, largest).
    pub zstd_level: i32,
    /// UDP port of Velodyne data packets in pcap inputs.
    pub lidar_data_port: u16,
    /// UDP port of Velodyne position packets in pcap inputs.
    pub lidar_position_port: u16,
    /// Keep messages of unknown types raw in the blob store.
    pub keep_unknown: bool,
}

impl IngestConfig {
    /// How readers open the inputs (the pcap ports).
    pub fn open_options(&self) -> ugv_formats::OpenOptions {
        ugv_formats::OpenOptions {
            pcap: ugv_formats::pcap::PcapOptions {
                data_port: self.lidar_data_port,
                position_port: self.lidar_position_port,
            },
        }
    }
}

impl Default for IngestConfig {
    fn default() -> Self {
        IngestConfig {
            roles: BTreeMap::new(),
            clock: BTreeMap::new(),
            blob_chunk_bytes: 4 << 20,
            zstd_level: 1,
            lidar_data_port: ugv_formats::pcap::DEFAULT_DATA_PORT,
            lidar_position_port: ugv_formats::pcap::DEFAULT_POSITION_PORT,
            keep_unknown: true,
        }
    }
}

/// A pipeline file. Sections of stages this version does not run are kept as they are.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct PipelineConfig {
    /// Pipeline name.
    pub name: Option<String>,
    /// Free text.
    pub description: Option<String>,
    /// The ingest stage.
    pub ingest: IngestConfig,
    /// Other stages' sections, validated by those stages.
    #[serde(flatten)]
    pub other: BTreeMap<String, toml::Value>,
}

/// A config file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Unreadable file.
    #[error("{path}: {source}")]
    Io {
        /// Path of the pipeline file, displayed as it was passed in.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Invalid TOML or an invalid key/value; the message names the key and allowed values.
    #[error("{path}: {detail}")]
    Invalid {
        /// Path of the pipeline file, displayed as it was passed in.
        path: String,
        /// The TOML parser's message, naming the key and its allowed values.
        detail: String,
    },
}

/// A stage's section of a pipeline file (`[dataset]`, `[odometry]`, …) that does not parse
/// or whose values are not allowed. Shared by the stages' configs so every section reports
/// the same way: `[section] key: what is allowed`.
#[derive(Debug, thiserror::Error)]
pub enum SectionError {
    /// The TOML does not deserialise into the section (unknown key, wrong type).
    #[error("[{section}]: {detail}")]
    Syntax {
        /// The table, e.g. `dataset`.
        section: &'static str,
        /// The TOML deserialiser's message.
        detail: String,
    },
    /// A key whose value is not allowed.
    #[error("[{section}] {key}: {expected}")]
    Value {
        /// The table, e.g. `dataset` or `odometry.configurations`.
        section: &'static str,
        /// The key as the user wrote it (dotted for nested tables, with a name in backticks
        /// for entries of a list or map).
        key: String,
        /// What is allowed, or what is wrong with the value given.
        expected: String,
    },
    /// Values each allowed on their own that the stage cannot run with together.
    #[error("[{section}] {source}")]
    Rejected {
        /// The table.
        section: &'static str,
        /// What the stage's algorithm said.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl SectionError {
    /// The section's TOML did not deserialise.
    pub fn syntax(section: &'static str, e: impl std::fmt::Display) -> Self {
        SectionError::Syntax {
            section,
            detail: e.to_string().trim_end().to_string(),
        }
    }

    /// `key` in `section` needs `expected`.
    pub fn value(
        section: &'static str,
        key: impl Into<String>,
        expected: impl Into<String>,
    ) -> Self {
        SectionError::Value {
            section,
            key: key.into(),
            expected: expected.into(),
        }
    }
}

impl PipelineConfig {
    /// Loads and validates a pipeline file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text).map_err(|detail| ConfigError::Invalid {
            path: path.display().to_string(),
            detail,
        })
    }

    /// Parses pipeline TOML text.
    pub fn parse(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string().trim_end().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_role_names_key_and_choices() {
        let e = PipelineConfig::parse("[ingest.roles]\n\"/cam\" = \"kamera\"\n").unwrap_err();
        assert!(e.contains("kamera") && e.contains("camera"), "{e}");
    }

    #[test]
    fn section_errors_read_as_before_they_were_types() {
        // The messages users (and scripts grepping them) saw when these were strings.
        assert_eq!(
            SectionError::value("dataset", "camera.width", "1 to 4096 pixels").to_string(),
            "[dataset] camera.width: 1 to 4096 pixels"
        );
        assert_eq!(
            SectionError::syntax("odometry", "unknown field `deltaa`\n").to_string(),
            "[odometry]: unknown field `deltaa`"
        );
        let e = SectionError::Rejected {
            section: "odometry",
            source: "process noise must be finite".into(),
        };
        assert_eq!(e.to_string(), "[odometry] process noise must be finite");
        assert!(std::error::Error::source(&e).is_some());
    }

    #[test]
    fn unknown_ingest_key_is_named() {
        let e = PipelineConfig::parse("[ingest]\nzstd_levle = 3\n").unwrap_err();
        assert!(e.contains("zstd_levle"), "{e}");
    }

    #[test]
    fn shipped_pipelines_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
        let mut n = 0;
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let c = PipelineConfig::load(&p).unwrap_or_else(|e| panic!("{e}"));
                assert!(!c.ingest.roles.is_empty(), "{}", p.display());
                n += 1;
            }
        }
        assert!(n >= 2);
    }

    #[test]
    fn roles_parse() {
        let c = PipelineConfig::parse(
            "[ingest.roles]\n\"/a\" = \"wheel_odom\"\n[ingest.clock]\nwheel_odom = \"log\"\n",
        )
        .unwrap();
        assert_eq!(c.ingest.roles["/a"], Role::WheelOdom);
        assert_eq!(c.ingest.clock[&Role::WheelOdom], Clock::Log);
    }
}
