//! LiDAR scans of a drive store, streamed: packet rows are read a slice at a time and fed
//! to the scan assembler, so memory does not grow with the drive.

use std::collections::VecDeque;

use ugv_algo::lidar::{
    detect_model, Calibration, CutGranularity, DecoderOptions, PacketDecoder, RangeFilter,
    RangeImage, RangeImageConfig, RangeImager, Scan, ScanAssembler, ScanConfig,
};

use super::DataError;
use crate::config::dataset::{CutAt, LidarConfig, StreamClock};
use crate::store::blob::{BlobReader, BlobRef};
use crate::store::kind::Kind;
use crate::store::manifest::Stream;
use crate::store::reader::Drive;

/// Packet rows read per slice (one Parquet row group).
const SLICE_ROWS: usize = 65_536;
/// Packets looked at before the sensor model is decided.
const DETECT_PACKETS: usize = 64;

/// One scan: its time on the configured clock and whether it is a full revolution.
pub struct ScanItem {
    /// The assembled scan (points on the device clock).
    pub scan: Scan,
    /// Scan time: host (or log) time of its last packet.
    pub time_ns: i64,
}

/// Iterates the scans of a drive's LiDAR stream in order.
pub struct ScanSource<'d> {
    drive: &'d Drive,
    stream: &'d Stream,
    blobs: BlobReader,
    header_clock: bool,
    rows: usize,
    next_row: usize,
    /// Packets listed but not yet assembled: where their bytes are, and their time. The
    /// bytes are fetched when assembled (zero-copy from the blob reader's current chunk),
    /// so a slice of rows costs its index columns, not 65,536 packets of memory.
    pending: VecDeque<(BlobRef, i64)>,
    assembler: Option<Box<ScanAssembler>>,
    cfg: ScanConfig,
    range: RangeFilter,
    points: bool,
    /// Decode only the blocks that can reach this azimuth window (min, max, yaw; degrees).
    window: Option<(f64, f64, f64)>,
    ready: VecDeque<Scan>,
    finished: bool,
    /// The decided model's name.
    pub model: Option<String>,
}

impl<'d> ScanSource<'d> {
    /// Starts reading `stream` (kind `velodyne_scan` or `pcap_data`); without `points` the
    /// scans carry only their metadata (boundaries, times, completeness).
    pub fn new(
        drive: &'d Drive,
        stream: &'d Stream,
        cfg: &LidarConfig,
        points: bool,
    ) -> Result<Self, DataError> {
        if !matches!(stream.kind, Kind::VelodyneScan | Kind::PcapData) {
            return Err(DataError::Drive {
                path: drive.dir.clone(),
                detail: format!(
                    "LiDAR stream `{}` holds {} rows; expected Velodyne packets (velodyne_scan or pcap_data)",
                    stream.topic, stream.kind
                ),
            });
        }
        Ok(ScanSource {
            drive,
            stream,
            blobs: drive.blobs(stream)?,
            header_clock: cfg.clock == StreamClock::Header,
            rows: stream.rows as usize,
            next_row: 0,
            pending: VecDeque::new(),
            assembler: None,
            cfg: ScanConfig {
                cut_angle_deg: cfg.cut_angle_deg,
                granularity: match cfg.cut_at {
                    CutAt::Driver => CutGranularity::Driver,
                    CutAt::Packet => CutGranularity::Packet,
                    CutAt::Block => CutGranularity::Block,
                },
                ..ScanConfig::default()
            },
            range: RangeFilter {
                min_m: cfg.min_range_m,
                max_m: cfg.max_range_m,
            },
            points,
            window: None,
            ready: VecDeque::new(),
            finished: false,
            model: None,
        })
    }

    /// Decompresses the next chunk of packets on a helper thread while this one assembles
    /// the current: for a pass over the whole stream with the other core idle (the plan).
    pub fn read_ahead(&mut self) -> Result<(), DataError> {
        Ok(self.blobs.read_ahead()?)
    }

    /// Decodes only the points that can land in the range image's field of view (the rest
    /// are counted: scan metadata is unchanged). Call before the first scan.
    pub fn restrict_to_image(&mut self, cfg: &LidarConfig) {
        self.window = Some((-cfg.half_fov_deg, cfg.half_fov_deg, cfg.mounting_yaw_deg));
    }

    /// Reads the next slice of packet rows into `pending`; false at the end of the table.
    fn fill(&mut self) -> Result<bool, DataError> {
        if self.next_row >= self.rows {
            return Ok(false);
        }
        let len = SLICE_ROWS.min(self.rows - self.next_row);
        let velodyne_scan = self.stream.kind == Kind::VelodyneScan;
        let mut cols = vec!["log_time_ns", "blob_chunk", "blob_offset", "blob_len"];
        if velodyne_scan {
            cols.push("packet_stamp_ns");
        }
        let f = self
            .drive
            .read_slice(self.stream, &cols, Some((self.next_row, len)))?;
        let times: Vec<i64> = if velodyne_scan && self.header_clock {
            f.i64_opt("packet_stamp_ns")?
                .into_iter()
                .zip(f.u64("log_time_ns")?)
                .map(|(p, l)| p.unwrap_or(l as i64))
                .collect()
        } else {
            f.u64("log_time_ns")?
                .into_iter()
                .map(|t| t as i64)
                .collect()
        };
        self.pending.extend(f.blob_refs()?.into_iter().zip(times));
        self.next_row += len;
        Ok(true)
    }

    fn start(&mut self) -> Result<(), DataError> {
        let mut first = Vec::with_capacity(DETECT_PACKETS);
        for &(r, _) in self.pending.iter().take(DETECT_PACKETS) {
            first.push(self.blobs.get(r)?.to_vec());
        }
        let det =
            detect_model(first.iter().map(|p| p.as_slice())).map_err(|e| self.lidar_err(e))?;
        let options = DecoderOptions {
            range: self.range,
            azimuths_only: !self.points,
            ..DecoderOptions::default()
        };
        let mut decoder = PacketDecoder::new(det.model, Calibration::builtin(det.model), options)
            .map_err(|e| self.lidar_err(e))?;
        if let (true, Some((lo, hi, yaw))) = (self.points, self.window) {
            decoder.restrict_to_azimuths(lo, hi, yaw);
        }
        self.model = Some(det.model.name().to_string());
        self.assembler = Some(Box::new(
            ScanAssembler::new(decoder, self.cfg).map_err(|e| self.lidar_err(e))?,
        ));
        Ok(())
    }

    fn lidar_err(&self, e: ugv_algo::lidar::LidarError) -> DataError {
        DataError::Drive {
            path: self.drive.table_path(self.stream),
            detail: format!("LiDAR stream `{}`: {e}", self.stream.topic),
        }
    }

    /// The ring elevations of the decided model (after the first scan).
    pub fn ring_elevations_deg(&self) -> Option<Vec<f64>> {
        self.assembler
            .as_ref()
            .map(|a| a.decoder().calibration().ring_elevations_deg())
    }

    /// The next scan, or `None` after the last.
    pub fn next_scan(&mut self) -> Result<Option<ScanItem>, DataError> {
        loop {
            if let Some(scan) = self.ready.pop_front() {
                let time_ns = scan.meta.last_packet_host_ns.unwrap_or(scan.meta.stamp_ns);
                return Ok(Some(ScanItem { scan, time_ns }));
            }
            if self.finished {
                return Ok(None);
            }
            if self.assembler.is_none() {
                while self.pending.len() < DETECT_PACKETS && self.fill()? {}
                if self.pending.is_empty() {
                    return Err(DataError::Drive {
                        path: self.drive.table_path(self.stream),
                        detail: format!("LiDAR stream `{}` has no packets", self.stream.topic),
                    });
                }
                self.start()?;
            }
            if self.pending.is_empty() && !self.fill()? {
                if let Some(a) = self.assembler.as_mut() {
                    if let Some(last) = a.finish() {
                        self.ready.push_back(last);
                    }
                    while let Some(s) = a.pop() {
                        self.ready.push_back(s);
                    }
                }
                self.finished = true;
                continue;
            }
            let a = self.assembler.as_mut().expect("started");
            while let Some((r, t)) = self.pending.pop_front() {
                // A bad packet is counted by the assembler and skipped; the stream goes on.
                let _ = a.push(self.blobs.get(r)?, Some(t));
                let mut got = false;
                while let Some(s) = a.pop() {
                    self.ready.push_back(s);
                    got = true;
                }
                if got {
                    break;
                }
            }
        }
    }

    /// Packets that failed to decode so far.
    pub fn bad_packets(&self) -> u64 {
        self.assembler.as_ref().map_or(0, |a| a.stats().bad_packets)
    }
}

/// The range imager (settings + azimuth table) of a scan source.
pub fn image_config(cfg: &LidarConfig, elevations: Vec<f64>) -> Result<RangeImager, DataError> {
    let mut c = RangeImageConfig::new(elevations);
    c.columns = cfg.columns;
    c.fov_min_deg = -cfg.half_fov_deg;
    c.fov_max_deg = cfg.half_fov_deg;
    c.mounting_yaw_deg = cfg.mounting_yaw_deg;
    RangeImager::new(c).map_err(|e| DataError::Config(format!("[dataset.lidar]: {e}")))
}

/// The range image of a scan.
pub fn range_image(scan: &Scan, imager: &RangeImager) -> Result<RangeImage, DataError> {
    Ok(imager.image(&scan.points))
}
