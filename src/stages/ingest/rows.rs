//! The table layout of each stream kind, and decoded messages turned into rows.
//!
//! Every table starts with `log_time_ns`, `header_stamp_ns` (null without a header) and
//! `frame_id`; streams with heavy payloads end with `blob_chunk`, `blob_offset`, `blob_len`
//! pointing into the stream's blob file. `docs/drive-store.md` lists every column.

use ugv_formats::msg::{self, Typed};

use crate::store::blob::{BlobError, BlobWriter};
pub use crate::store::kind::Kind;
use crate::store::table::{Row, Table};

/// The header stamp and frame of the rows just written, for stream statistics.
pub struct Written {
    /// Rows added.
    pub rows: u64,
    /// Header stamp of the message, when it has a header.
    pub header_stamp_ns: Option<i64>,
}

/// Failure turning a message into rows.
#[derive(Debug, thiserror::Error)]
pub enum RowError {
    /// The payload did not decode.
    #[error(transparent)]
    Decode(#[from] ugv_formats::Error),
    /// The blob store failed.
    #[error(transparent)]
    Blob(#[from] BlobError),
}

fn head<'a, 't>(
    row: &'a mut Row<'t>,
    log_time_ns: u64,
    h: Option<&msg::Header>,
) -> &'a mut Row<'t> {
    row.u64(log_time_ns);
    match h {
        Some(h) => row.i64(Some(h.stamp_ns)).str(&h.frame_id),
        None => row.i64(None).str(""),
    }
}

fn pose_vals(p: &msg::Pose) -> [f64; 7] {
    [
        p.position.x,
        p.position.y,
        p.position.z,
        p.orientation.x,
        p.orientation.y,
        p.orientation.z,
        p.orientation.w,
    ]
}

fn twist_vals(t: &msg::Twist) -> [f64; 6] {
    [
        t.linear.x,
        t.linear.y,
        t.linear.z,
        t.angular.x,
        t.angular.y,
        t.angular.z,
    ]
}

/// Microseconds past the hour in a Velodyne data packet (bytes 1200..1204).
fn device_time_us(packet: &[u8]) -> u32 {
    packet
        .get(1200..1204)
        .map_or(0, |b| u32::from_le_bytes(b.try_into().unwrap()))
}

/// The NMEA sentence of a Velodyne position packet (from byte 206, up to CR/LF or NUL).
fn nmea(packet: &[u8]) -> String {
    let s = packet.get(206..).unwrap_or_default();
    let end = s
        .iter()
        .position(|&b| b == 0 || b == b'\r' || b == b'\n')
        .unwrap_or(s.len());
    String::from_utf8_lossy(&s[..end]).into_owned()
}

/// One message as `write` takes it.
#[derive(Clone, Copy)]
pub struct Incoming<'r, 'd> {
    /// The typed decoding, for kinds with a fast path.
    pub typed: Option<&'r Typed<'d>>,
    /// The serialized payload.
    pub raw: &'d [u8],
    /// The log's receive time.
    pub log_time_ns: u64,
    /// For a raw stream whose type starts with a header: the payload's encoding, to read it.
    pub raw_header: Option<ugv_formats::types::Encoding>,
}

/// Writes one message of a decoded stream as rows (and blobs).
pub fn write(
    kind: Kind,
    msg: Incoming<'_, '_>,
    scan_index: u64,
    table: &mut Table,
    blob: Option<&mut BlobWriter>,
) -> Result<Written, RowError> {
    let Incoming {
        typed,
        raw,
        log_time_ns,
        raw_header,
    } = msg;
    let mut blob = blob;
    let mut put = |bytes: &[u8]| -> Result<[u32; 3], RowError> {
        let r = blob
            .as_mut()
            .expect("blob kinds have a blob writer")
            .put(bytes)?;
        Ok([r.chunk, r.offset, r.len])
    };
    let blob_cols = |row: &mut Row<'_>, b: [u32; 3]| {
        row.u32(b[0]).u32(b[1]).u32(b[2]);
    };
    let one = |h: Option<&msg::Header>| Written {
        rows: 1,
        header_stamp_ns: h.map(|h| h.stamp_ns),
    };
    Ok(match (kind, typed) {
        (Kind::Image, Some(Typed::Image(m))) => {
            let b = put(m.data)?;
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header))
                .u32(m.width)
                .u32(m.height)
                .str(&m.encoding)
                .u32(m.step);
            blob_cols(&mut row, b);
            one(Some(&m.header))
        }
        (Kind::CompressedImage, Some(Typed::CompressedImage(m))) => {
            let b = put(m.data)?;
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header)).str(&m.format);
            blob_cols(&mut row, b);
            one(Some(&m.header))
        }
        (Kind::VelodyneScan, Some(Typed::VelodyneScan(m))) => {
            for (i, p) in m.packets.iter().enumerate() {
                let b = put(p.data)?;
                let mut row = table.row();
                head(&mut row, log_time_ns, Some(&m.header))
                    .u64(scan_index)
                    .u32(i as u32)
                    .i64(Some(p.stamp_ns))
                    .u32(device_time_us(p.data));
                blob_cols(&mut row, b);
            }
            Written {
                rows: m.packets.len() as u64,
                header_stamp_ns: Some(m.header.stamp_ns),
            }
        }
        (Kind::PcapData, _) => {
            let b = put(raw)?;
            let mut row = table.row();
            head(&mut row, log_time_ns, None).u32(device_time_us(raw));
            blob_cols(&mut row, b);
            one(None)
        }
        (Kind::PcapPosition, _) => {
            let b = put(raw)?;
            let mut row = table.row();
            head(&mut row, log_time_ns, None).str(&nmea(raw));
            blob_cols(&mut row, b);
            one(None)
        }
        (Kind::PointCloud2, Some(Typed::PointCloud2(m))) => {
            let b = put(m.data)?;
            let fields: Vec<String> = m
                .fields
                .iter()
                .map(|f| format!("{}:{}:{}:{}", f.name, f.datatype, f.offset, f.count))
                .collect();
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header))
                .u32(m.width)
                .u32(m.height)
                .u32(m.point_step)
                .u32(m.row_step)
                .str(&fields.join(","))
                .u32(m.is_dense as u32)
                .u32(m.is_bigendian as u32);
            blob_cols(&mut row, b);
            one(Some(&m.header))
        }
        (Kind::Odometry, Some(Typed::Odometry(m))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header))
                .str(&m.child_frame_id)
                .f64s(&pose_vals(&m.pose))
                .f64s(&twist_vals(&m.twist))
                .list(&m.pose_covariance)
                .list(&m.twist_covariance);
            one(Some(&m.header))
        }
        (Kind::PoseStamped, Some(Typed::PoseStamped(m))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header)).f64s(&pose_vals(&m.pose));
            one(Some(&m.header))
        }
        (Kind::PoseWithCovarianceStamped, Some(Typed::PoseWithCovarianceStamped(m))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header))
                .f64s(&pose_vals(&m.pose))
                .list(&m.covariance);
            one(Some(&m.header))
        }
        (Kind::Twist, Some(Typed::Twist(m))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, None).f64s(&twist_vals(m));
            one(None)
        }
        (Kind::TwistStamped, Some(Typed::TwistStamped(m))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header)).f64s(&twist_vals(&m.twist));
            one(Some(&m.header))
        }
        (Kind::Scalar, Some(Typed::Float32(v))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, None).f64(*v as f64);
            one(None)
        }
        (Kind::Scalar, Some(Typed::Float64(v))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, None).f64(*v);
            one(None)
        }
        (Kind::Imu, Some(Typed::Imu(m))) => {
            let q = &m.orientation;
            let w = &m.angular_velocity;
            let a = &m.linear_acceleration;
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header))
                .f64s(&[q.x, q.y, q.z, q.w, w.x, w.y, w.z, a.x, a.y, a.z])
                .list(&m.orientation_covariance)
                .list(&m.angular_velocity_covariance)
                .list(&m.linear_acceleration_covariance);
            one(Some(&m.header))
        }
        (Kind::Tf, Some(Typed::Tf(m))) => {
            for t in &m.transforms {
                let mut row = table.row();
                head(&mut row, log_time_ns, Some(&t.header))
                    .u64(scan_index)
                    .str(&t.child_frame_id)
                    .f64s(&[
                        t.translation.x,
                        t.translation.y,
                        t.translation.z,
                        t.rotation.x,
                        t.rotation.y,
                        t.rotation.z,
                        t.rotation.w,
                    ]);
            }
            Written {
                rows: m.transforms.len() as u64,
                header_stamp_ns: m.transforms.first().map(|t| t.header.stamp_ns),
            }
        }
        (Kind::NavSatFix, Some(Typed::NavSatFix(m))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header))
                .i64(Some(m.status as i64))
                .u32(m.service as u32)
                .f64s(&[m.latitude, m.longitude, m.altitude])
                .list(&m.position_covariance)
                .u32(m.position_covariance_type as u32);
            one(Some(&m.header))
        }
        (Kind::CameraInfo, Some(Typed::CameraInfo(m))) => {
            let mut row = table.row();
            head(&mut row, log_time_ns, Some(&m.header))
                .u32(m.width)
                .u32(m.height)
                .str(&m.distortion_model)
                .list(&m.d)
                .list(&m.k)
                .list(&m.r)
                .list(&m.p);
            one(Some(&m.header))
        }
        (Kind::Raw, _) => {
            let b = put(raw)?;
            // A type that starts with a header (OccupancyGrid, ...) keeps its stamp; one that
            // fails to decode keeps null, as a type without a header does.
            let h = raw_header.and_then(|e| msg::decode_leading_header(e, raw).ok());
            let mut row = table.row();
            head(&mut row, log_time_ns, h.as_ref());
            blob_cols(&mut row, b);
            one(h.as_ref())
        }
        (k, _) => unreachable!("stream kind {k:?} got a message of another type"),
    })
}
