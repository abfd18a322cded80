//! Container framing and payload decoding for robot logs.
//!
//! Readers (ROS1 bag, rosbag2 sqlite3/MCAP, plain MCAP, pcap/pcapng) sit behind one trait,
//! [`LogReader`]; [`open`] picks the format from magic bytes. Payload decoding (ROS1
//! serialization, CDR, message definitions) lives in [`msg`]. No polars, no CLI: this crate
//! builds in seconds so its tests and fuzz targets stay cheap.

pub mod detect;
pub mod error;
pub mod mcapfile;
pub mod msg;
pub mod pcap;
pub mod reader;
pub mod ros1bag;
pub mod rosbag2;
pub mod trajfile;
pub mod types;
mod util;
pub mod write;

pub use detect::{detect, open, open_with, OpenOptions};
pub use error::{Error, Result};
pub use reader::{Locator, LogReader, Sink};
pub use types::*;
