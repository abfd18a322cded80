//! ugvdata: raw ground-robot drive logs → drive stores → datasets, reports and releases.
//!
//! Stages are pure functions of their inputs and a validated config; the CLI in `main.rs`
//! only parses arguments, calls a stage and maps the outcome to an exit code. Container
//! parsing and payload decoding live in the `ugv-formats` crate.

pub mod config;
pub mod dataset_manifest;
pub mod dataset_samples;
pub mod hash;
pub mod mapped;
pub mod models;
pub mod output;
pub mod shared;
pub mod stages;
pub mod store;

pub use ugv_formats as formats;

/// Process exit codes shared by every command.
pub mod exit {
    /// Success.
    pub const OK: i32 = 0;
    /// An error stopped the command.
    pub const ERROR: i32 = 1;
    /// Bad command-line usage.
    pub const USAGE: i32 = 2;
    /// Completed, but damaged input lost data (everything intact was recovered).
    pub const DATA_LOSS: i32 = 3;
}
