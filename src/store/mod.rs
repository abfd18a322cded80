//! The drive store: a manifest, Parquet tables of small streams, blob files of payloads.

pub mod blob;
pub mod kind;
pub mod manifest;
pub mod reader;
pub mod table;
