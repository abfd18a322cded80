//! The `[dataset]` section of a pipeline file: what a sample is, its inputs and labels, the
//! split and the training protocol. Defaults are the seed studies' protocols.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use ugv_algo::align::{Interpolation, Policy};

use crate::config::SectionError;

/// What triggers a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// Every LiDAR scan (steering fusion).
    Lidar,
    /// Camera frames, at most one per `camera.every_s` (scene classifier).
    Camera,
}

/// A sample input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Input {
    /// The camera frame, resized.
    Camera,
    /// The LiDAR range image.
    Range,
}

/// A sample label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Label {
    /// Steering command in [-100, 100].
    Steering,
    /// Environment class.
    Environment,
}

/// Clock of a stream's time axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StreamClock {
    /// header.stamp (falls back to the log time for messages without a header).
    Header,
    /// The log's receive time.
    Log,
}

/// Camera frame selection and preprocessing.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Drive stream to use (default: the compressed camera stream, else the first camera).
    pub stream: Option<String>,
    /// Frame choice for LiDAR-triggered samples.
    pub policy: Policy,
    /// Pairs further apart than this are dropped (reason `camera_skew`).
    pub max_skew_ms: f64,
    /// Clock of the camera stream.
    pub clock: StreamClock,
    /// Output width, pixels.
    pub width: u32,
    /// Output height, pixels.
    pub height: u32,
    /// Camera-triggered samples: at most one frame per this many seconds (0 = every frame).
    pub every_s: f64,
    /// How JPEG frames are brought down to the output size.
    pub jpeg_scaling: JpegScaling,
}

/// How a JPEG frame is decoded before the BILINEAR resize to the output size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JpegScaling {
    /// Decode at full size (zune-jpeg, pure Rust: the same pixels on every machine), then
    /// resize: Pillow's `Image.open(f).convert("RGB").resize(size, BILINEAR)` exactly.
    None,
    /// Decode at 1/2, 1/4 or 1/8 size in the IDCT (libjpeg-turbo's code, built in), then resize what is left:
    /// Pillow's `im.draft("RGB", size)` before the same resize. 4–8× cheaper per frame.
    Dct,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            stream: None,
            policy: Policy::LatestBefore,
            max_skew_ms: 50.0,
            clock: StreamClock::Header,
            width: 160,
            height: 120,
            every_s: 0.0,
            jpeg_scaling: JpegScaling::None,
        }
    }
}

/// How a range image is stored in the WebDataset shards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeFormat {
    /// `.range.npy`, float32 metres.
    Npy,
    /// `.range.png`, 16-bit, 4 mm per count (schemas/range-image-encoding.md).
    Png16,
}

/// Where scans are cut.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CutAt {
    /// Whole packets exactly as the ROS velodyne_driver cuts VelodyneScan messages (the packet
    /// whose first block passes the cut ends the scan).
    Driver,
    /// Whole packets: the packet whose last block passes the cut ends the scan.
    Packet,
    /// Between firing blocks: exact cut azimuth.
    Block,
}

/// LiDAR scans and range images.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Drive stream (default: the only `lidar` stream).
    pub stream: Option<String>,
    /// Cut azimuth, degrees clockwise from forward (180 = behind, the ROS default).
    pub cut_angle_deg: f64,
    /// Packet- or block-level cuts.
    pub cut_at: CutAt,
    /// Scan time: `header` = host time of the scan's last packet (the VelodyneScan stamp),
    /// `log` = its log time.
    pub clock: StreamClock,
    /// Drop scans that are not a full revolution (reason `incomplete_scan`).
    pub drop_incomplete: bool,
    /// Range image columns.
    pub columns: usize,
    /// Field of view, degrees either side of forward.
    pub half_fov_deg: f64,
    /// Sensor yaw in the vehicle frame, degrees counter-clockwise.
    pub mounting_yaw_deg: f64,
    /// Range limits, metres.
    pub min_range_m: f32,
    /// Range limits, metres.
    pub max_range_m: f32,
    /// Add the intensity channel (range images become 2×rows×columns).
    pub intensity: bool,
    /// Range member format in tar shards.
    pub range_format: RangeFormat,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            stream: None,
            cut_angle_deg: ugv_algo::lidar::DEFAULT_CUT_ANGLE_DEG,
            cut_at: CutAt::Driver,
            clock: StreamClock::Header,
            drop_incomplete: true,
            columns: 900,
            half_fov_deg: 90.0,
            mounting_yaw_deg: 0.0,
            min_range_m: 0.4,
            max_range_m: 130.0,
            intensity: false,
            range_format: RangeFormat::Npy,
        }
    }
}

/// Where the steering value comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SteeringSource {
    /// A Twist / TwistStamped field × `scale`.
    Twist,
    /// A Float32/Float64 value × `scale` + `offset`.
    Scalar,
    /// A PWM pulse width (Float32/64, milliseconds): centre → 0, centre ± half range → ±100.
    Pwm,
}

/// What to do with an unbalanced steering distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rebalance {
    /// Keep every sample; report the balance.
    None,
    /// Seeded down-sampling of each training class to at most `max_ratio` × the smallest.
    Downsample,
}

/// Steering labels.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SteeringConfig {
    /// Drive stream (default: the only `steering` stream).
    pub stream: Option<String>,
    /// Kind of signal.
    pub source: SteeringSource,
    /// Twist field (`angular.z`, `linear.x`, ...).
    pub field: String,
    /// Multiplier to [-100, 100] (Twist angular.z in rad/s × 100 by default).
    pub scale: f64,
    /// Added after scaling (scalar source).
    pub offset: f64,
    /// Flip the sign: labels are negative = left, and a ROS Twist turns left for a positive
    /// `angular.z` (REP-103), so Twist sources set this.
    pub invert: bool,
    /// PWM neutral pulse width, ms.
    pub pwm_center_ms: f64,
    /// PWM pulse width change for full lock, ms.
    pub pwm_half_range_ms: f64,
    /// Value between commands.
    pub interpolation: Interpolation,
    /// Samples whose command is older than this are dropped (reason `stale_steering`; none
    /// at all: `no_steering`).
    pub window_ms: f64,
    /// Clock of the steering stream.
    pub clock: StreamClock,
    /// |steering| ≤ this is `straight`; below `-threshold` `left`, above `right`.
    pub straight_threshold: f64,
    /// Rebalancing of the training split.
    pub rebalance: Rebalance,
    /// Down-sampling keeps at most this many × the smallest class.
    pub max_ratio: f64,
}

impl Default for SteeringConfig {
    fn default() -> Self {
        SteeringConfig {
            stream: None,
            source: SteeringSource::Twist,
            field: "angular.z".into(),
            scale: 100.0,
            offset: 0.0,
            invert: false,
            pwm_center_ms: 1.5,
            pwm_half_range_ms: 0.5,
            interpolation: Interpolation::Hold,
            window_ms: 250.0,
            clock: StreamClock::Log,
            straight_threshold: 10.0,
            rebalance: Rebalance::None,
            max_ratio: 1.0,
        }
    }
}

/// Where environment classes come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnvironmentSource {
    /// Point-in-polygon of the ground-truth position in GeoJSON regions.
    Geojson,
    /// A CSV of time intervals: `start_s,end_s,class[,drive]`.
    Csv,
    /// Per-frame classifier predictions, `time_s,class[,confidence[,drive]]` (what
    /// `ugvdata classify` writes): the latest prediction at or before a sample's time.
    Predictions,
}

/// Environment labels.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EnvironmentConfig {
    /// Label source.
    pub source: EnvironmentSource,
    /// GeoJSON or CSV file, relative to the pipeline file (`--labels` overrides).
    pub path: Option<String>,
    /// Class names, in label-index order.
    pub classes: Vec<String>,
    /// GeoJSON feature property holding the class name.
    pub property: String,
    /// Ground-truth stream (default: the only `ground_truth` stream).
    pub stream: Option<String>,
    /// A sample further than this from the nearest ground-truth pose is unlabelled.
    pub max_pose_gap_ms: f64,
    /// Class balance of the training split: `downsample` keeps at most `max_ratio` × the
    /// smallest class's count of each class (the study trains on equal classes).
    // Left out of the JSON at their defaults, so datasets built before they existed keep
    // their inputs hash.
    #[serde(skip_serializing_if = "Rebalance::is_none")]
    pub rebalance: Rebalance,
    /// With `downsample`: the cap as a multiple of the smallest class.
    #[serde(skip_serializing_if = "is_one")]
    pub max_ratio: f64,
    /// At most this many training samples of each class (0: no cap), with or without
    /// `downsample` (the study: 10,000 images a class).
    #[serde(skip_serializing_if = "is_zero")]
    pub max_per_class: u64,
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

impl Rebalance {
    /// True for [`Rebalance::None`].
    pub fn is_none(&self) -> bool {
        *self == Rebalance::None
    }
}

impl Default for EnvironmentConfig {
    fn default() -> Self {
        EnvironmentConfig {
            source: EnvironmentSource::Geojson,
            path: None,
            classes: vec!["industrial".into(), "parking_lot".into(), "off_road".into()],
            property: "class".into(),
            stream: None,
            max_pose_gap_ms: 200.0,
            rebalance: Rebalance::None,
            max_ratio: 1.0,
            max_per_class: 0,
        }
    }
}

/// What splits are made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitBy {
    /// Drive directory names.
    Drive,
    /// Route tags (`--drives DIR@ROUTE`).
    Route,
}

/// Train / validation / test assignment: whole drives or routes, never parts of a drive.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SplitConfig {
    /// Key of the assignment.
    pub by: SplitBy,
    /// Drive name or route → split name.
    pub assign: BTreeMap<String, String>,
    /// Split of drives not in `assign` ("" = every drive must be assigned).
    pub default: String,
    /// The split normalisation statistics and the failure schedule are computed on.
    pub train: String,
}

impl Default for SplitConfig {
    fn default() -> Self {
        SplitConfig {
            by: SplitBy::Drive,
            assign: BTreeMap::new(),
            default: "train".into(),
            train: "train".into(),
        }
    }
}

/// The sensor-failure schedule of training (NetGated: 40 %, half camera, half LiDAR).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FailureConfig {
    /// Share of training samples corrupted per epoch.
    pub fraction: f64,
    /// Share of the corrupted samples whose camera is zeroed (the rest: LiDAR zeroed).
    pub camera_share: f64,
    /// Epochs stored per sample.
    pub epochs: u32,
}

impl Default for FailureConfig {
    fn default() -> Self {
        FailureConfig {
            fraction: 0.4,
            camera_share: 0.5,
            epochs: 10,
        }
    }
}

/// Output shards.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ShardConfig {
    /// A shard is closed once its payload reaches this many MB.
    pub target_mb: f64,
    /// And at this many samples (0 = no limit).
    pub max_samples: usize,
}

impl Default for ShardConfig {
    fn default() -> Self {
        ShardConfig {
            target_mb: 256.0,
            max_samples: 0,
        }
    }
}

/// The `[dataset]` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetConfig {
    /// What a sample is.
    pub trigger: Trigger,
    /// Sample inputs.
    pub inputs: Vec<Input>,
    /// Sample labels.
    pub labels: Vec<Label>,
    /// Seed of rebalancing and the failure schedule.
    pub seed: u64,
    /// Camera.
    pub camera: CameraConfig,
    /// LiDAR.
    pub lidar: LidarConfig,
    /// Steering labels.
    pub steering: SteeringConfig,
    /// Environment labels.
    pub environment: EnvironmentConfig,
    /// Splits.
    pub splits: SplitConfig,
    /// Failure schedule.
    pub failures: FailureConfig,
    /// Shards.
    pub shards: ShardConfig,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            trigger: Trigger::Lidar,
            inputs: vec![Input::Camera, Input::Range],
            labels: vec![Label::Steering],
            seed: 0,
            camera: CameraConfig::default(),
            lidar: LidarConfig::default(),
            steering: SteeringConfig::default(),
            environment: EnvironmentConfig::default(),
            splits: SplitConfig::default(),
            failures: FailureConfig::default(),
            shards: ShardConfig::default(),
        }
    }
}

impl DatasetConfig {
    /// Parses and checks the `[dataset]` table; errors name the key and what is allowed.
    pub fn from_value(v: Option<&toml::Value>) -> Result<Self, SectionError> {
        let cfg: DatasetConfig = match v {
            None => DatasetConfig::default(),
            Some(v) => DatasetConfig::deserialize(v.clone())
                .map_err(|e| SectionError::syntax("dataset", e))?,
        };
        cfg.check()?;
        Ok(cfg)
    }

    fn check(&self) -> Result<(), SectionError> {
        let bad = |key: &str, what: &str| Err(SectionError::value("dataset", key, what));
        if self.inputs.is_empty() {
            return bad("inputs", "at least one of \"camera\", \"range\"");
        }
        if self.trigger == Trigger::Camera && !self.inputs.contains(&Input::Camera) {
            return bad(
                "inputs",
                "a camera-triggered dataset needs the \"camera\" input",
            );
        }
        if self.trigger == Trigger::Camera && self.inputs.contains(&Input::Range) {
            return bad("inputs", "\"range\" needs trigger = \"lidar\"");
        }
        let c = &self.camera;
        if !(1..=4096).contains(&c.width) || !(1..=4096).contains(&c.height) {
            return bad("camera.width/height", "1 to 4096 pixels");
        }
        if !(c.max_skew_ms >= 0.0 && c.max_skew_ms.is_finite()) {
            return bad("camera.max_skew_ms", "a number ≥ 0");
        }
        if !(c.every_s >= 0.0 && c.every_s.is_finite()) {
            return bad("camera.every_s", "a number ≥ 0");
        }
        let l = &self.lidar;
        if !(1..=36000).contains(&l.columns) {
            return bad("lidar.columns", "1 to 36000");
        }
        if !(l.half_fov_deg > 0.0 && l.half_fov_deg <= 180.0) {
            return bad("lidar.half_fov_deg", "more than 0 and at most 180");
        }
        if !ugv_algo::lidar::valid_cut_angle(l.cut_angle_deg) {
            return bad("lidar.cut_angle_deg", ugv_algo::lidar::CUT_ANGLE_RANGE);
        }
        if !l.mounting_yaw_deg.is_finite() {
            return bad("lidar.mounting_yaw_deg", "a finite number");
        }
        if !(l.min_range_m >= 0.0 && l.max_range_m > l.min_range_m && l.max_range_m.is_finite()) {
            return bad("lidar.min_range_m/max_range_m", "0 ≤ min < max");
        }
        let s = &self.steering;
        if s.source == SteeringSource::Twist {
            const FIELDS: [&str; 6] = [
                "linear.x",
                "linear.y",
                "linear.z",
                "angular.x",
                "angular.y",
                "angular.z",
            ];
            if !FIELDS.contains(&s.field.as_str()) {
                return bad(
                    "steering.field",
                    &format!("`{}` is not one of {}", s.field, FIELDS.join(", ")),
                );
            }
        }
        if !(s.scale.is_finite() && s.scale != 0.0) {
            return bad("steering.scale", "a non-zero number");
        }
        if !(s.offset.is_finite() && s.pwm_center_ms.is_finite()) {
            return bad("steering.offset/pwm_center_ms", "finite numbers");
        }
        if !(s.pwm_half_range_ms > 0.0 && s.pwm_half_range_ms.is_finite()) {
            return bad("steering.pwm_half_range_ms", "a number > 0");
        }
        if !(s.window_ms >= 0.0 && s.window_ms.is_finite()) {
            return bad("steering.window_ms", "a number ≥ 0");
        }
        if !(s.straight_threshold >= 0.0 && s.straight_threshold < 100.0) {
            return bad("steering.straight_threshold", "0 to 100");
        }
        if !(s.max_ratio >= 1.0 && s.max_ratio.is_finite()) {
            return bad("steering.max_ratio", "a number ≥ 1");
        }
        let e = &self.environment;
        if self.labels.contains(&Label::Environment) && e.classes.is_empty() {
            return bad("environment.classes", "at least one class name");
        }
        if !(e.max_pose_gap_ms >= 0.0 && e.max_pose_gap_ms.is_finite()) {
            return bad("environment.max_pose_gap_ms", "a number ≥ 0");
        }
        if !(e.max_ratio >= 1.0 && e.max_ratio.is_finite()) {
            return bad("environment.max_ratio", "a number ≥ 1");
        }
        let f = &self.failures;
        if !(0.0..=1.0).contains(&f.fraction) {
            return bad("failures.fraction", "0 to 1");
        }
        if !(0.0..=1.0).contains(&f.camera_share) {
            return bad("failures.camera_share", "0 to 1");
        }
        // Split names become shard file names.
        let name_ok =
            |v: &str| !v.is_empty() && v.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !name_ok(&self.splits.train) {
            return bad(
                "splits.train",
                "the name of the training split (letters, digits and _)",
            );
        }
        if !self.splits.default.is_empty() && !name_ok(&self.splits.default) {
            return bad(
                "splits.default",
                "a split name of letters, digits and _, or \"\" (every drive assigned)",
            );
        }
        for (k, v) in &self.splits.assign {
            if !name_ok(v) {
                return bad(
                    &format!("splits.assign.{k}"),
                    "a split name of letters, digits and _",
                );
            }
        }
        if !(self.shards.target_mb > 0.0 && self.shards.target_mb.is_finite()) {
            return bad("shards.target_mb", "a number > 0");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<DatasetConfig, String> {
        let v: toml::Value = toml::from_str(text).unwrap();
        DatasetConfig::from_value(v.get("dataset")).map_err(|e| e.to_string())
    }

    #[test]
    fn defaults_are_the_steering_protocol() {
        let c = parse("").unwrap();
        assert_eq!(c.trigger, Trigger::Lidar);
        assert_eq!((c.camera.width, c.camera.height), (160, 120));
        assert_eq!(c.lidar.columns, 900);
        assert_eq!(c.failures.fraction, 0.4);
        assert_eq!(c.camera.max_skew_ms, 50.0);
    }

    #[test]
    fn bad_values_name_key_and_choices() {
        let e = parse("[dataset.camera]\npolicy = \"closest\"\n").unwrap_err();
        assert!(
            e.contains("closest") && e.contains("latest-before") && e.contains("nearest"),
            "{e}"
        );
        let e = parse("[dataset.steering]\nfield = \"angular.q\"\n").unwrap_err();
        assert!(
            e.contains("steering.field") && e.contains("angular.z"),
            "{e}"
        );
        let e = parse("[dataset]\ntrigerr = \"lidar\"\n").unwrap_err();
        assert!(e.contains("trigerr") && e.contains("trigger"), "{e}");
        let e = parse("[dataset.failures]\nfraction = 1.5\n").unwrap_err();
        assert!(e.contains("failures.fraction"), "{e}");
    }
}
