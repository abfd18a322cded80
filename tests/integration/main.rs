//! Integration tests: the real `ugvdata` binary on the fixtures.

mod cli;
mod dataset;
mod info;
mod ingest;
mod lidar;
mod odometry;
mod peer_written;
mod python_readers;
mod release;
mod schemas;
mod simulate;
mod util;
