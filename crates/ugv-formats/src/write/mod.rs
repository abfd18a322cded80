//! Writers for synthetic drives: ROS1 bags, ROS1-profile MCAP and pcap captures.
//!
//! Their output is checked by other tools (Python rosbags, mcap, velodyne_decoder), never
//! only by this crate's readers.

pub mod mcap;
pub mod pcap;
pub mod ros1bag;
