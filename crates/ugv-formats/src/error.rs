//! One flat error enum for every parser in this crate.

use std::path::PathBuf;

/// Everything that can go wrong while reading a log. Messages name the file, the byte
/// offset or record, and what was expected, so a user can open the file at the spot.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The OS refused to open or read a file.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is a Git LFS pointer, not the data it points to.
    #[error("{path}: this is a Git LFS pointer file, not a log; run `git lfs pull` to fetch the real file")]
    LfsPointer { path: PathBuf },
    /// No known format matched the file's first bytes.
    #[error("{path}: unknown format (first bytes {magic}); expected a ROS1 bag, MCAP, rosbag2 (metadata.yaml / .db3) or pcap/pcapng")]
    UnknownFormat { path: PathBuf, magic: String },
    /// A record or field is malformed.
    #[error("{path}: at byte {offset}: {what}")]
    Malformed {
        path: PathBuf,
        offset: u64,
        what: String,
    },
    /// A length field claims more bytes than remain.
    #[error(
        "{path}: at byte {offset}: {what} declares {declared} bytes but only {available} remain"
    )]
    BadLength {
        path: PathBuf,
        offset: u64,
        what: &'static str,
        declared: u64,
        available: u64,
    },
    /// A compressed chunk failed to decompress.
    #[error("{path}: chunk at byte {offset}: {compression} decompression failed: {detail}")]
    Decompress {
        path: PathBuf,
        offset: u64,
        compression: String,
        detail: String,
    },
    /// A compression scheme this reader does not implement.
    #[error("{path}: chunk at byte {offset}: unsupported compression `{compression}` (supported: none, bz2, lz4, zstd)")]
    UnsupportedCompression {
        path: PathBuf,
        offset: u64,
        compression: String,
    },
    /// The sqlite3 storage of a rosbag2 could not be queried.
    #[error("{path}: sqlite: {detail}")]
    Sqlite { path: PathBuf, detail: String },
    /// metadata.yaml or another text side file is invalid.
    #[error("{path}: {detail}")]
    Metadata { path: PathBuf, detail: String },
    /// A message definition could not be parsed or is missing a dependency.
    #[error("message definition of `{msg_type}`: {detail}")]
    Definition { msg_type: String, detail: String },
    /// A serialized message does not match its definition.
    #[error("decoding `{msg_type}`: at byte {offset} of the message: {detail}")]
    Decode {
        msg_type: String,
        offset: usize,
        detail: String,
    },
}

/// Result alias used across the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
