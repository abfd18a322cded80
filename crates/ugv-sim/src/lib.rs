//! Synthetic ground-robot drives written in the formats real robots record.
//!
//! A [`world::World`] (corridor loop or campus) is driven by a tele-operator model
//! ([`route::Driver`]); sensors ([`sensors`]) ray-cast the same [`scene::Scene`] and measure
//! the motion; [`drive::simulate`] streams everything second by second into a ROS1 bag, an
//! MCAP file and a pcap capture, with TUM trajectories and GeoJSON regions beside them.
//! Everything is seeded: the same options give byte-identical files on any thread count.

pub mod drive;
pub mod output;
pub mod rng;
pub mod route;
pub mod scene;
pub mod sensors;
pub mod world;

pub use drive::{simulate, SimError, SimOptions, SimSummary};
