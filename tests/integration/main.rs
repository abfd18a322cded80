//! Integration tests: the real `ugvdata` binary on the fixtures.

mod cli;
mod info;
mod ingest;
mod schemas;
mod util;
