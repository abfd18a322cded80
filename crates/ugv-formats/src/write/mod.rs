//! Writers: ROS1 bags, ROS1-profile MCAP and pcap captures for synthetic drives; tar and
//! `.npy` for dataset shards.
//!
//! Their output is checked by other tools (Python rosbags, mcap, velodyne_decoder), never
//! only by this crate's readers.

pub mod mcap;
pub mod npy;
pub mod pcap;
pub mod ros1bag;
pub mod tar;
