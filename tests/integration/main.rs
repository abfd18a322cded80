//! Integration tests: the real `ugvdata` binary on the fixtures.

mod cli;
mod damage;
mod dataset;
mod from_logs;
mod info;
mod ingest;
mod lidar;
mod models;
mod odometry;
mod odometry_stream;
mod payloads;
mod peer_written;
mod python_readers;
mod races;
mod readme;
mod release;
mod safety;
mod scale;
mod schemas;
mod simulate;
mod steering_sign;
mod util;
