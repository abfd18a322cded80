//! Pure, testable sensor algorithms for `ugvdata`: no I/O beyond parsing text or bytes handed
//! in, no polars, no CLI. [`lidar`] holds the Velodyne stage: packet decoding, calibration,
//! geometry, clocks, scan assembly and range images; [`align`] time alignment of streams,
//! [`stats`] mergeable per-channel statistics, [`resize`] Pillow-exact bilinear resizing and
//! [`geo`] point-in-polygon for environment regions.

#![warn(missing_docs)]

pub mod align;
pub mod geo;
pub mod lidar;
pub mod resize;
pub mod stats;
