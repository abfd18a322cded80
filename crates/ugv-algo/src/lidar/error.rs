//! The one error type of the LiDAR stage: every message names the packet (index in the
//! stream as the caller counts it), the byte offset and what was expected there.

/// Result with [`LidarError`].
pub type Result<T> = std::result::Result<T, LidarError>;

/// Everything that can go wrong decoding, calibrating or assembling LiDAR data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LidarError {
    /// A data packet of the wrong size.
    #[error("packet {index}: {len} bytes, expected {expected} (a Velodyne data packet)")]
    PacketLength {
        /// Packet index in the stream.
        index: u64,
        /// Bytes received.
        len: usize,
        /// Bytes expected.
        expected: usize,
    },
    /// A firing block whose flag is not the upper-bank flag.
    #[error(
        "packet {index}: block {block} at byte {offset} has flag 0x{found:04X}, expected 0xEEFF (bytes FF EE)"
    )]
    BlockFlag {
        /// Packet index in the stream.
        index: u64,
        /// Block number 0..12.
        block: usize,
        /// Byte offset of the flag in the packet.
        offset: usize,
        /// Flag read (little endian).
        found: u16,
    },
    /// A block azimuth outside 0..36000.
    #[error(
        "packet {index}: block {block} azimuth {found} at byte {offset} is out of range, expected 0..36000 (0.01°)"
    )]
    BlockAzimuth {
        /// Packet index in the stream.
        index: u64,
        /// Block number 0..12.
        block: usize,
        /// Byte offset of the azimuth in the packet.
        offset: usize,
        /// Value read.
        found: u16,
    },
    /// Dual-return blocks must come in pairs with the same azimuth.
    #[error(
        "packet {index}: dual-return block {block} at byte {offset} has azimuth {found}, expected {expected} (same as block {pair})"
    )]
    DualPair {
        /// Packet index in the stream.
        index: u64,
        /// Second block of the pair.
        block: usize,
        /// First block of the pair.
        pair: usize,
        /// Byte offset of the azimuth.
        offset: usize,
        /// Azimuth of the second block.
        found: u16,
        /// Azimuth of the first block.
        expected: u16,
    },
    /// An unknown return-mode byte.
    #[error(
        "packet {index}: return mode 0x{found:02X} at byte 1204, expected 0x37 (strongest), 0x38 (last) or 0x39 (dual)"
    )]
    ReturnMode {
        /// Packet index in the stream.
        index: u64,
        /// Byte read.
        found: u8,
    },
    /// A sensor this crate does not decode.
    #[error("packet {index}: product id 0x{product:02X} at byte 1205 is {name}, which is not supported (VLP-16, VLP-32C and HDL-32E are)")]
    UnsupportedModel {
        /// Packet index in the stream.
        index: u64,
        /// Product byte.
        product: u8,
        /// What the byte means.
        name: String,
    },
    /// A packet from another model than the decoder was built for.
    #[error("packet {index}: product id 0x{product:02X} at byte 1205 is not a {model} packet, expected {expected}")]
    ModelMismatch {
        /// Packet index in the stream.
        index: u64,
        /// Product byte.
        product: u8,
        /// Model of the decoder.
        model: &'static str,
        /// Product bytes accepted for that model.
        expected: &'static str,
    },
    /// Model detection could not decide.
    #[error("model detection: {0}")]
    Detection(String),
    /// A device timestamp that is not microseconds within an hour.
    #[error("packet {index}: device time {found} µs at byte 1200 is not within an hour, expected < 3600000000")]
    DeviceTime {
        /// Packet index in the stream.
        index: u64,
        /// Value read.
        found: u32,
    },
    /// A calibration file that cannot be used.
    #[error("calibration ({format}): {what}")]
    Calibration {
        /// `ros-yaml`, `veloview-xml` or `built-in`.
        format: &'static str,
        /// What is wrong and where.
        what: String,
    },
    /// Calibration and model disagree on the number of lasers.
    #[error("calibration has {found} lasers but a {model} has {expected}")]
    CalibrationSize {
        /// Model name.
        model: &'static str,
        /// Lasers of the model.
        expected: usize,
        /// Lasers in the calibration.
        found: usize,
    },
    /// Raw concatenated payloads whose length is not a whole number of packets.
    #[error(
        "raw payloads: {len} bytes is not a multiple of {packet} bytes; {rest} trailing bytes at offset {offset}"
    )]
    RawPayloadLength {
        /// Total length.
        len: usize,
        /// Packet length.
        packet: usize,
        /// Bytes left over.
        rest: usize,
        /// Offset of the leftover bytes.
        offset: usize,
    },
    /// A position (telemetry) packet that cannot be read.
    #[error("position packet: {what}")]
    PositionPacket {
        /// What is wrong and where.
        what: String,
    },
    /// An NMEA sentence that cannot be read.
    #[error("NMEA: {what}")]
    Nmea {
        /// What is wrong and where.
        what: String,
    },
    /// An invalid configuration value.
    #[error("config: {key} = {value}: {what}")]
    Config {
        /// Key name.
        key: &'static str,
        /// Value given.
        value: String,
        /// What is allowed.
        what: &'static str,
    },
}
