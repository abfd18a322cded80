//! What the steps after the plan pass (rebalancing, the failure schedule, shards, manifest,
//! index) need to know of a drive. A build has the drive store open; a merge has only what a
//! part recorded of it. Both answer through [`DriveMeta`], so the steps are the same code.

use super::*;

/// A drive as the steps after the plan pass see it.
pub(super) trait DriveMeta {
    /// The drive's name in sample keys.
    fn name(&self) -> &str;
    /// The split its samples go to.
    fn split(&self) -> &str;
    /// Its route tag.
    fn route(&self) -> Option<&str>;
    /// sha256 of its `drive.json` (part of the dataset's inputs hash).
    fn drive_json_sha256(&self) -> &str;
    /// Time of the camera frame a planned sample refers to by `cam`.
    fn camera_time(&self, cam: usize) -> i64;
    /// Its manifest entry, with `samples` taken from it.
    fn entry(&self, samples: u64) -> DriveEntry;
}

impl DriveMeta for DriveCtx {
    fn name(&self) -> &str {
        &self.name
    }

    fn split(&self) -> &str {
        &self.split
    }

    fn route(&self) -> Option<&str> {
        self.route.as_deref()
    }

    fn drive_json_sha256(&self) -> &str {
        &self.drive_json_sha256
    }

    fn camera_time(&self, cam: usize) -> i64 {
        let (_, idx) = self
            .camera
            .as_ref()
            .expect("a sample with a frame has a camera");
        idx.times[cam]
    }

    fn entry(&self, samples: u64) -> DriveEntry {
        DriveEntry {
            name: self.name.clone(),
            route: self.route.clone(),
            split: self.split.clone(),
            inputs_hash: self.drive.manifest.inputs_hash.clone(),
            drive_json_sha256: self.drive_json_sha256.clone(),
            lossy: self.drive.manifest.lossy,
            lidar_model: self.lidar_model.clone(),
            scans_seen: self.scans_seen,
            camera_frames: self.camera.as_ref().map(|(_, i)| i.total() as u64),
            samples,
            // File names only: the manifest is published, the user's directories are not.
            sources: self
                .drive
                .manifest
                .sources
                .iter()
                .map(|s| SourceEntry {
                    path: Path::new(&s.path)
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned()),
                    format: s.format,
                    // Where the logs were is the user's business, not the dataset's.
                    files: s
                        .files
                        .iter()
                        .map(|f| crate::store::manifest::SourceFile {
                            location: None,
                            ..f.clone()
                        })
                        .collect(),
                })
                .collect(),
        }
    }
}
