//! The scene classifier over a drive's camera frames: which frames (at most one per
//! `every_s`), decoded and resized as the model was trained, classified in parallel
//! batches. Shared by `classify` and `evaluate-odometry --classifier`.

use std::path::PathBuf;

use crate::config::dataset::{JpegScaling, StreamClock};
use crate::config::Role;
use crate::models::{self, input, Model, ModelError};
use crate::shared::camera::{self, CameraIndex};
use crate::shared::DataError;
use crate::store::reader::{Drive, StoreError};

/// Frames decoded and classified at a time (memory flat in the drive's length).
const CHUNK: usize = 256;

/// One classified frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameClass {
    /// Frame time, ns (the camera's header stamp).
    pub time_ns: i64,
    /// Index of the most probable class.
    pub class: usize,
    /// Its probability.
    pub confidence: f64,
}

/// Why a drive's frames cannot be classified.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The drive lacks a camera, or its frames cannot be read.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The store cannot be read.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A frame cannot be decoded.
    #[error("{}: camera frame {frame}: {detail}", path.display())]
    Frame {
        /// The drive store.
        path: PathBuf,
        /// Frame number in time order.
        frame: usize,
        /// Why.
        detail: String,
    },
}

impl From<crate::store::blob::BlobError> for SceneError {
    fn from(e: crate::store::blob::BlobError) -> Self {
        SceneError::Store(StoreError::Blob(e))
    }
}

/// The frames to classify: the first, then each one at least `every_ns` after the last kept.
pub fn pick_frames(times: &[i64], every_ns: i64) -> Vec<usize> {
    let mut out = Vec::new();
    let mut last: Option<i64> = None;
    for (i, &t) in times.iter().enumerate() {
        if last.is_none_or(|l| t - l >= every_ns) {
            out.push(i);
            last = Some(t);
        }
    }
    out
}

/// Classifies the frames of `drive`'s camera stream, at most one per `every_s` seconds;
/// `done(classified, of)` is called after each chunk (a progress bar).
pub fn classify_drive(
    drive: &Drive,
    model: &dyn Model,
    every_s: f64,
    done: &dyn Fn(usize, usize),
) -> Result<Vec<FrameClass>, SceneError> {
    let streams = drive.streams_with_role(Role::Camera);
    let Some((_, stream)) = streams.first() else {
        return Err(DataError::Drive {
            path: drive.dir.clone(),
            detail: "has no camera stream; the scene classifier reads camera frames".into(),
        }
        .into());
    };
    let idx = CameraIndex::load(drive, stream, StreamClock::Header)?;
    let mut blobs = drive.blobs(stream)?;
    let c = model.contract();
    let dims = c.inputs[0].sample_dims().unwrap_or_default();
    let (h, w) = (dims[1] as u32, dims[2] as u32);
    let scaling = c.jpeg_scaling.unwrap_or(JpegScaling::None);
    let picked = pick_frames(&idx.times, (every_s * 1e9).round() as i64);
    let mut out = Vec::with_capacity(picked.len());
    for chunk in picked.chunks(CHUNK) {
        let mut bytes = Vec::with_capacity(chunk.len());
        for &i in chunk {
            bytes.push(blobs.get(idx.blobs[i])?.to_vec());
        }
        let probs = models::run_all(model, chunk.len(), |k, slices| {
            let i = chunk[k];
            let px = camera::prepare(&bytes[k], idx.kind(i), w, h, scaling).map_err(|detail| {
                ModelError::Run {
                    path: model.path().to_path_buf(),
                    detail: format!(
                        "{}: camera frame {}: {detail}",
                        drive.dir.display(),
                        idx.frame(i)
                    ),
                }
            })?;
            input::rgb_chw(&px, c, slices[0]);
            Ok(())
        })?;
        let n = model.output_len();
        for (k, p) in probs.chunks_exact(n).enumerate() {
            // Ties go to the lower class index, the same on every machine.
            let (class, conf) =
                p.iter().enumerate().fold(
                    (0, f32::NEG_INFINITY),
                    |b, (j, &v)| if v > b.1 { (j, v) } else { b },
                );
            out.push(FrameClass {
                time_ns: idx.times[chunk[k]],
                class,
                confidence: conf as f64,
            });
        }
        done(out.len(), picked.len());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_picked_at_most_once_per_period() {
        let t: Vec<i64> = (0..10).map(|i| i * 33).collect();
        assert_eq!(pick_frames(&t, 100), vec![0, 4, 8]);
        assert_eq!(pick_frames(&t, 0), (0..10).collect::<Vec<_>>());
        assert!(pick_frames(&[], 5).is_empty());
    }
}
