//! What more than one stage reads from a drive store: the drive on the command line, steering
//! and environment labels, LiDAR scans. Stages import these from here, never from each other.

pub mod camera;
pub mod drive_spec;
pub mod labels;
pub mod scans;
pub mod scene;

use std::path::PathBuf;

use crate::store::reader::StoreError;

pub use drive_spec::{key_safe, DriveSpec};

/// Why a drive's labels or scans cannot be read; the stages wrap it unchanged.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A setting cannot be used (the message names the key and what is allowed).
    #[error("{0}")]
    Config(String),
    /// A drive cannot serve what is asked of it.
    #[error("{path}: {detail}")]
    Drive {
        /// The drive store directory (or the stream table inside it).
        path: PathBuf,
        /// What the drive lacks or holds that cannot be used.
        detail: String,
    },
    /// A label file is unusable.
    #[error("{path}: {detail}")]
    Labels {
        /// The label file.
        path: PathBuf,
        /// What is wrong with it.
        detail: String,
    },
    /// The drive store could not be read.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// File system trouble.
    #[error("{path}: {source}")]
    Io {
        /// File or directory the operation was on.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

impl From<crate::store::blob::BlobError> for DataError {
    fn from(e: crate::store::blob::BlobError) -> Self {
        DataError::Store(StoreError::Blob(e))
    }
}

/// A progress bar over `len` `unit`s (samples, frames) headed `what`, or a hidden one when
/// `show` is false (not a terminal, or `--json`).
pub fn progress_bar(show: bool, len: u64, what: &str, unit: &str) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    indicatif::ProgressBar::new(len).with_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{spinner}} {what} [{{bar:30}}] {{pos}}/{{len}} {unit} {{per_sec}} eta {{eta}}"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    )
}
