//! A sample before the whole training split is known, and the one place its `.json` member
//! and Parquet row are made from it: a build does that at once, a merge after reading the
//! sample back from a part, so both give the same bytes.

use super::*;

/// A sample's labels and times, as the write pass measured them.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SampleCore {
    /// LiDAR trigger (`seq` is the scan number, `time_ns` the scan's time).
    pub(super) lidar: bool,
    /// Scan or frame number: the key's number.
    pub(super) seq: u64,
    pub(super) time_ns: i64,
    /// The camera frame's time.
    pub(super) camera_time_ns: Option<i64>,
    /// Row of the camera frame in the drive's camera table.
    pub(super) camera_frame: Option<usize>,
    /// Points of the LiDAR scan.
    pub(super) lidar_points: Option<usize>,
    pub(super) steering: Option<f64>,
    pub(super) class: Option<usize>,
}

impl SampleCore {
    fn scan(&self) -> Option<u64> {
        self.lidar.then_some(self.seq)
    }

    fn skew_ns(&self) -> Option<i64> {
        match (self.lidar, self.camera_time_ns) {
            (true, Some(c)) => Some(c - self.time_ns),
            _ => None,
        }
    }

    /// The sample key, `{drive}-{number:06}`.
    pub(super) fn key(&self, drive: &impl DriveMeta) -> String {
        format!("{}-{:06}", drive.name(), self.seq)
    }

    fn steering_class(&self, cfg: &DatasetConfig) -> Option<&'static str> {
        self.steering
            .map(|s| STEERING_CLASSES[labels::steering_class(s, cfg.steering.straight_threshold)])
    }

    /// The `.json` member, newline-terminated.
    pub(super) fn json(
        &self,
        key: &str,
        drive: &impl DriveMeta,
        cfg: &DatasetConfig,
        corruption: &Corruptions,
    ) -> Vec<u8> {
        let sj = SampleJson {
            key,
            drive: drive.name(),
            route: drive.route(),
            split: drive.split(),
            time_ns: self.time_ns,
            lidar_time_ns: self.scan().map(|_| self.time_ns),
            lidar_scan: self.scan(),
            lidar_points: self.lidar_points,
            camera_time_ns: self.camera_time_ns,
            camera_frame: self.camera_frame,
            skew_ms: self.skew_ns().map(|s| s as f64 / 1e6),
            steering: self.steering,
            steering_class: self.steering_class(cfg),
            class: self.class.map(|c| cfg.environment.classes[c].as_str()),
            class_index: self.class,
            corruption: corruption.iter().map(|c| c.name()).collect(),
        };
        let mut js = serde_json::to_vec(&sj).expect("sample json");
        js.push(b'\n');
        js
    }

    /// The Parquet row without its pixel columns.
    pub(super) fn row(
        &self,
        key: &str,
        drive: &impl DriveMeta,
        cfg: &DatasetConfig,
        corruption: &Corruptions,
    ) -> ParquetRow {
        ParquetRow {
            key: key.to_string(),
            drive: drive.name().to_string(),
            route: drive.route().map(String::from),
            lidar_time_ns: self.scan().map(|_| self.time_ns),
            lidar_scan: self.scan().map(|s| s as i64),
            camera_time_ns: self.camera_time_ns,
            camera_frame: self.camera_frame.map(|f| f as i64),
            skew_ns: self.skew_ns(),
            steering: self.steering,
            steering_class: self.steering_class(cfg).map(String::from),
            class: self.class.map(|c| cfg.environment.classes[c].clone()),
            class_index: self.class.map(|c| c as i64),
            corruption: corruption.iter().map(|c| c.name().to_string()).collect(),
            rgb: None,
            range: None,
        }
    }
}

/// The `.json` member of a sample.
#[derive(Serialize)]
struct SampleJson<'a> {
    key: &'a str,
    drive: &'a str,
    route: Option<&'a str>,
    split: &'a str,
    time_ns: i64,
    lidar_time_ns: Option<i64>,
    lidar_scan: Option<u64>,
    lidar_points: Option<usize>,
    camera_time_ns: Option<i64>,
    camera_frame: Option<usize>,
    skew_ms: Option<f64>,
    steering: Option<f64>,
    steering_class: Option<&'a str>,
    class: Option<&'a str>,
    class_index: Option<usize>,
    corruption: Vec<&'static str>,
}

/// A sample as the parallel part of the write pass leaves it: everything but the failure
/// schedule, which needs the whole training split.
pub(super) struct Built {
    pub(super) core: SampleCore,
    /// The members before `.json`: `rgb.png`, `range.npy` or `range.png` (+ `intensity.png`).
    pub(super) members: Vec<(&'static str, Vec<u8>)>,
    /// Per-channel moments (training samples only).
    pub(super) moments: Vec<Moments>,
    pub(super) range_shape: Option<[usize; 3]>,
    /// Raw pixels for the Parquet row, when a format wants them.
    pub(super) rgb: Option<Vec<u8>>,
    /// Raw float32 range cells for the Parquet row, when a format wants them.
    pub(super) range: Option<Vec<u8>>,
    /// The planned schedule (empty in a part).
    pub(super) corruption: Corruptions,
}

/// What a finished sample gives the shards and the statistics.
pub(super) struct Made {
    pub(super) rec: SampleRecord,
    pub(super) moments: Vec<Moments>,
    pub(super) range_shape: Option<[usize; 3]>,
}

impl Built {
    /// The sample's shard record with its `.json` member and Parquet row.
    pub(super) fn made(self, drive: &impl DriveMeta, cfg: &DatasetConfig) -> Made {
        let key = self.core.key(drive);
        let mut members = self.members;
        members.push(("json", self.core.json(&key, drive, cfg, &self.corruption)));
        let mut row = self.core.row(&key, drive, cfg, &self.corruption);
        row.rgb = self.rgb;
        row.range = self.range;
        Made {
            rec: SampleRecord { key, members, row },
            moments: self.moments,
            range_shape: self.range_shape,
        }
    }
}
