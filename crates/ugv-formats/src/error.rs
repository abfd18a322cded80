//! One flat error enum for every parser in this crate.

use std::path::PathBuf;

/// Everything that can go wrong while reading a log. Messages name the file, the byte
/// offset or record, and what was expected, so a user can open the file at the spot.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The OS refused to open or read a file.
    #[error("{path}: {source}")]
    Io {
        /// File the operation was on.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is a Git LFS pointer, not the data it points to.
    #[error("{path}: this is a Git LFS pointer file, not a log; run `git lfs pull` to fetch the real file")]
    LfsPointer {
        /// The pointer file that was opened in place of the log.
        path: PathBuf,
    },
    /// No known format matched the file's first bytes.
    #[error("{path}: unknown format (first bytes {magic}); expected a ROS1 bag, MCAP, rosbag2 (metadata.yaml / .db3) or pcap/pcapng")]
    UnknownFormat {
        /// The unrecognised file.
        path: PathBuf,
        /// Its first bytes in hex (`none: empty file` for an empty file).
        magic: String,
    },
    /// A record or field is malformed.
    #[error("{path}: at byte {offset}: {what}")]
    Malformed {
        /// File holding the bad record.
        path: PathBuf,
        /// Byte offset in the file where the bad record or field starts.
        offset: u64,
        /// What was expected there and what was found.
        what: String,
    },
    /// A length field claims more bytes than remain.
    #[error(
        "{path}: at byte {offset}: {what} declares {declared} bytes but only {available} remain"
    )]
    BadLength {
        /// File holding the length field.
        path: PathBuf,
        /// Byte offset in the file of the record whose length is wrong.
        offset: u64,
        /// Name of the record or field that carries the length.
        what: &'static str,
        /// Length in bytes the field claims.
        declared: u64,
        /// Bytes actually left in the file or enclosing record from `offset`.
        available: u64,
    },
    /// A compressed chunk failed to decompress.
    #[error("{path}: chunk at byte {offset}: {compression} decompression failed: {detail}")]
    Decompress {
        /// File holding the compressed data.
        path: PathBuf,
        /// Byte offset in the file of the chunk (0 when the whole file is compressed).
        offset: u64,
        /// Compression name as the log spells it (`bz2`, `lz4`, `zstd`).
        compression: String,
        /// The decompressor's error message.
        detail: String,
    },
    /// A compression scheme this reader does not implement.
    #[error("{path}: chunk at byte {offset}: unsupported compression `{compression}` (supported: none, bz2, lz4, zstd)")]
    UnsupportedCompression {
        /// File holding the chunk.
        path: PathBuf,
        /// Byte offset in the file of the chunk.
        offset: u64,
        /// Compression name found in the chunk header.
        compression: String,
    },
    /// The sqlite3 storage of a rosbag2 could not be queried.
    #[error("{path}: sqlite: {detail}")]
    Sqlite {
        /// The .db3 file being queried.
        path: PathBuf,
        /// SQLite's error message.
        detail: String,
    },
    /// metadata.yaml or another text side file is invalid.
    #[error("{path}: {detail}")]
    Metadata {
        /// The side file (or bag directory) that is invalid.
        path: PathBuf,
        /// What is wrong with it.
        detail: String,
    },
    /// A message definition could not be parsed or is missing a dependency.
    #[error("message definition of `{msg_type}`: {detail}")]
    Definition {
        /// Message type whose definition failed, e.g. `sensor_msgs/PointCloud2`.
        msg_type: String,
        /// What is wrong: a bad line (with its number) or a missing dependency.
        detail: String,
    },
    /// A serialized message does not match its definition.
    #[error("decoding `{msg_type}`: at byte {offset} of the message: {detail}")]
    Decode {
        /// Message type being decoded.
        msg_type: String,
        /// Byte offset within the serialized message payload where decoding failed.
        offset: usize,
        /// What the decoder expected there.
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
