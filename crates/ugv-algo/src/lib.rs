//! Pure, testable sensor algorithms for `ugvdata`: no I/O beyond parsing text or bytes handed
//! in, no polars, no CLI. [`lidar`] holds the Velodyne stage: packet decoding, calibration,
//! geometry, clocks, scan assembly and range images; [`align`] time alignment of streams,
//! [`stats`] mergeable per-channel statistics, [`resize`] Pillow-exact bilinear resizing and
//! [`geo`] point-in-polygon for environment regions, [`traj`] trajectory metrics (evo's
//! definitions) and [`odometry`] the planar EKF and sensor-configuration replay.

#![warn(missing_docs)]

pub mod align;
pub mod geo;
pub mod lidar;
pub mod odometry;
pub mod resize;
pub mod stats;
pub mod traj;
