//! The LiDAR stage: raw Velodyne packets → points → scans → range images.
//!
//! Conventions used throughout (see each module for details):
//! - **Frame**: ROS sensor frame, x forward, y left, z up. Velodyne azimuth is clockwise from
//!   forward (seen from above), so `y = -xy·sin(azimuth)`.
//! - **Ring**: rank of the laser's elevation, 0 = lowest beam (VLP-16: −15°), ties by laser id.
//! - **Time**: point times are `i64` ns since the Unix epoch on the scan assembler's
//!   [`scan::TimeBase`] (default: the device clock with its hour resolved against host time).
//! - **Azimuth**: `u16` hundredths of a degree, clockwise, in `0..36000`; interpolated
//!   per firing and rounded to 0.01° as VeloView, ROS and velodyne_decoder all do.

pub mod calib;
pub mod error;
pub mod geometry;
pub mod packet;
pub mod range_image;
pub mod scan;
pub mod time;

pub use calib::{Calibration, LaserCalibration, OffsetModel};
pub use error::{LidarError, Result};
pub use geometry::{PointBuffer, RangeFilter};
pub use packet::{
    detect_model, packets_from_raw_payloads, AzimuthInterpolation, DecoderOptions, Detection,
    Model, PacketDecoder, PacketHeader, PacketInfo, ReturnMode, ReturnType,
};
pub use range_image::{CellRule, RangeImage, RangeImageConfig, RangeImager};
pub use scan::{
    valid_cut_angle, AssemblerStats, CutGranularity, Scan, ScanAssembler, ScanConfig, ScanMeta,
    StampAt, TimeBase, CUT_ANGLE_RANGE, DEFAULT_CUT_ANGLE_DEG,
};
pub use time::{
    parse_position_packet, ClockResolver, ClockStats, ClockSummary, Gprmc, PositionPacket,
    PpsStatus,
};
