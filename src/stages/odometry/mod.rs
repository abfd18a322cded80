//! `ugvdata evaluate-odometry`: replays the odometry and fusion stack of logged drives
//! offline and scores every method against ground truth (relative displacement error after
//! Burgard et al. 2009, evo's RPE/APE, KITTI drift), or compares two trajectory files.

/// The `[odometry]` section.
pub use crate::config::odometry as config;
pub mod drive;
pub mod methods;
pub mod part;
pub mod plot;
pub mod quality;
pub mod report;
pub mod standalone;
pub mod streamed;
pub mod trajio;

use std::path::PathBuf;

use ugv_algo::traj::TrajError;

use crate::config::ConfigError;
use crate::store::reader::StoreError;

/// What can stop an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum OdometryError {
    /// A file could not be read or written.
    #[error("{0}: {1}")]
    Io(PathBuf, #[source] std::io::Error),
    /// A trajectory or label file is malformed.
    #[error("{path}: {detail}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line or row.
        detail: String,
    },
    /// A metric cannot be computed.
    #[error("{what}: {source}")]
    Metric {
        /// Which comparison.
        what: String,
        /// Why.
        #[source]
        source: TrajError,
    },
    /// The drive store is unreadable.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The pipeline file is unusable.
    #[error(transparent)]
    Pipeline(#[from] ConfigError),
    /// An `[odometry]` value is invalid.
    #[error("{0}")]
    Config(String),
    /// A label file cannot be used with this drive.
    #[error("{}: {source}", path.display())]
    Labels {
        /// The label file.
        path: PathBuf,
        /// Why, with its own source chain.
        #[source]
        source: crate::shared::DataError,
    },
    /// The drive's LiDAR scans cannot be read.
    #[error(transparent)]
    Data(#[from] crate::shared::DataError),
    /// The report directory cannot be written (exists, busy, not replaceable).
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
}
