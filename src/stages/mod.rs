//! Pipeline stages: orchestration of readers, algorithms and the store.

pub mod classify;
pub mod dataset;
pub mod demo;
pub mod from_logs;
pub mod info;
pub mod ingest;
pub mod lidar;
pub mod odometry;
pub mod release;
pub mod scale;
pub mod simulate;
pub mod steering;
