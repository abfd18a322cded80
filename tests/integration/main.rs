//! Integration tests: the real `ugvdata` binary on the fixtures.

mod cli;
mod info;
mod peer_written;
mod ingest;
mod schemas;
mod util;
