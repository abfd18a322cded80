//! Pure, testable sensor algorithms for `ugvdata`: no I/O beyond parsing text or bytes handed
//! in, no polars, no CLI. [`lidar`] holds the Velodyne stage: packet decoding, calibration,
//! geometry, clocks, scan assembly and range images.

#![warn(missing_docs)]

pub mod lidar;
