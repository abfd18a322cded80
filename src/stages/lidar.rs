//! `ugvdata lidar`: Velodyne packets from any log (pcap, VelodyneScan topics) or a raw
//! payload file → scans, points and range images on disk, so users can look at what the
//! dataset will contain.
//!
//! Writes, into a directory that appears only when complete:
//! - `scans.json` — every scan's metadata, the clock summary and the settings used;
//! - `range_images.npy` — float32 `(scans, 2, rows, columns)`: range in metres, intensity;
//! - per `--format`: `points.parquet` (all scans, one row per point), `scan-NNNNNN.pcd`
//!   (binary PCD v0.7), or `range-NNNNNN.png` (16-bit range, 4 mm per unit) and
//!   `intensity-NNNNNN.png`.

use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use serde::Serialize;
use ugv_algo::lidar::{
    detect_model, packets_from_raw_payloads, Calibration, ClockSummary, DecoderOptions,
    PacketDecoder, RangeFilter, RangeImage, RangeImageConfig, Scan, ScanAssembler, ScanConfig,
    ScanMeta, StampAt,
};
use ugv_formats::msg::{decode_typed, Typed, TypedKind};
use ugv_formats::{Filter, Format};

use crate::output::{OutputError, OutputKind, Staging};
use crate::store::table::{Col, Table, TableError, TableWriter};

/// Packets looked at before the sensor model is decided.
const DETECT_PACKETS: usize = 64;

/// Export format of the points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum ExportFormat {
    /// `points.parquet`, one row per point of every scan.
    Parquet,
    /// `scan-NNNNNN.pcd` per scan (binary PCD v0.7).
    Pcd,
    /// `range-NNNNNN.png` (16-bit) and `intensity-NNNNNN.png` per scan.
    Png,
}

/// What to export and how.
#[derive(Debug, Clone)]
pub struct LidarRequest {
    /// A log ingest reads, or with `raw_payloads` a file of concatenated 1206-byte packets.
    pub input: PathBuf,
    /// The output directory.
    pub out: PathBuf,
    /// Topic of the packets (default: the only VelodyneScan topic, or a pcap's data packets).
    pub topic: Option<String>,
    /// The input is raw concatenated payloads without framing.
    pub raw_payloads: bool,
    /// ROS driver YAML or VeloView XML calibration (default: the model's built-in table).
    pub calibration: Option<PathBuf>,
    /// Scan cut, degrees of Velodyne azimuth (180 = behind the vehicle).
    pub cut_angle_deg: f64,
    /// How the input is opened (the UDP ports of a pcap's Velodyne packets).
    pub open: ugv_formats::OpenOptions,
    /// Which point time stamps a scan.
    pub stamp_at: StampAt,
    /// Range limits, metres.
    pub min_range_m: f32,
    /// Range limits, metres.
    pub max_range_m: f32,
    /// Range image columns.
    pub columns: usize,
    /// Range image field of view, degrees either side of forward.
    pub half_fov_deg: f64,
    /// Sensor yaw in the vehicle frame, degrees counter-clockwise.
    pub mounting_yaw_deg: f64,
    /// Export format.
    pub format: ExportFormat,
    /// Stop after this many scans.
    pub limit: Option<usize>,
    /// Replace an existing output directory.
    pub force: bool,
}

/// One scan in `scans.json` and the `--json` summary.
#[derive(Debug, Clone, Serialize)]
pub struct ScanEntry {
    /// Scan number from 0.
    pub index: u64,
    /// Scan time (ns since epoch) on the device clock.
    pub stamp_ns: i64,
    /// The same instant on the host clock (offset and drift from the clock summary), the clock
    /// camera frames and other messages are stamped with; `None` without host times.
    pub host_stamp_ns: Option<i64>,
    /// Packets in the scan.
    pub packets: u32,
    /// Points kept.
    pub points: usize,
    /// Full revolution, no packets missing.
    pub complete: bool,
    /// Everything the assembler knows about the scan.
    pub meta: ScanMeta,
    /// Cells of the range image with a return.
    pub image_cells: usize,
}

/// The export summary (`--json` prints it; `scans.json` holds it).
#[derive(Debug, Clone, Serialize)]
pub struct LidarOutcome {
    /// Input path.
    pub input: String,
    /// Detected model.
    pub model: String,
    /// Why that model (product byte, packet spacing, azimuth step).
    pub detection: String,
    /// Return mode.
    pub return_mode: String,
    /// Packets read.
    pub packets: u64,
    /// Packets that failed to decode (skipped).
    pub bad_packets: u64,
    /// Host − device clock figures.
    pub clock: Option<ClockSummary>,
    /// Range image shape (rows, columns) and field of view.
    pub image: ImageInfo,
    /// Files written, relative to the output directory.
    pub files: Vec<String>,
    /// Every scan.
    pub scans: Vec<ScanEntry>,
    /// Position (GPS/PPS) packets of a pcap input.
    pub position: Option<PositionInfo>,
    /// Damage in the input (everything intact was used).
    pub damage: Vec<String>,
    /// True when damage lost data.
    pub lossy: bool,
}

/// What the position packets said.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PositionInfo {
    /// Position packets read.
    pub packets: u64,
    /// Packets that did not parse.
    pub bad_packets: u64,
    /// PPS status counts (`absent`, `synchronizing`, `locked`, `error`, `unknown`).
    pub pps: std::collections::BTreeMap<String, u64>,
    /// Packets with a valid (status A, checksum ok) GPRMC fix.
    pub valid_fixes: u64,
    /// The first and last position packet as decoded.
    pub first: Option<ugv_algo::lidar::PositionPacket>,
    /// The last one.
    pub last: Option<ugv_algo::lidar::PositionPacket>,
}

impl PositionInfo {
    fn push(&mut self, bytes: &[u8]) {
        self.packets += 1;
        match ugv_algo::lidar::time::parse_position_packet(bytes) {
            Ok(p) => {
                let key = match p.pps {
                    ugv_algo::lidar::PpsStatus::Absent => "absent",
                    ugv_algo::lidar::PpsStatus::Synchronizing => "synchronizing",
                    ugv_algo::lidar::PpsStatus::Locked => "locked",
                    ugv_algo::lidar::PpsStatus::Error => "error",
                    ugv_algo::lidar::PpsStatus::Unknown(_) => "unknown",
                };
                *self.pps.entry(key.into()).or_default() += 1;
                if p.gprmc.as_ref().is_some_and(|g| g.valid && g.checksum_ok) {
                    self.valid_fixes += 1;
                }
                if self.first.is_none() {
                    self.first = Some(p.clone());
                }
                self.last = Some(p);
            }
            Err(_) => self.bad_packets += 1,
        }
    }
}

/// Range image geometry.
#[derive(Debug, Clone, Serialize)]
pub struct ImageInfo {
    /// Rows (rings, top = highest).
    pub rows: usize,
    /// Columns.
    pub columns: usize,
    /// Field of view, degrees counter-clockwise from forward.
    pub fov_deg: [f64; 2],
    /// Mounting yaw, degrees.
    pub mounting_yaw_deg: f64,
    /// Rule for several returns in one cell.
    pub cell_rule: String,
}

/// What can stop an export.
#[derive(Debug, thiserror::Error)]
pub enum LidarStageError {
    /// The input could not be read.
    #[error(transparent)]
    Input(#[from] ugv_formats::Error),
    /// Decoding or calibration failed.
    #[error(transparent)]
    Lidar(#[from] ugv_algo::lidar::LidarError),
    /// Writing the points table failed.
    #[error(transparent)]
    Table(#[from] TableError),
    /// File system trouble.
    #[error("{path}: {source}")]
    Io {
        /// File the operation was on (input, calibration or output).
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// No packets to work on.
    #[error("{path}: {what}")]
    NoPackets {
        /// The input log (or the calibration file when that is what failed).
        path: PathBuf,
        /// Why no packets could be used: missing or ambiguous topic, bad calibration.
        what: String,
    },
    /// The output cannot be written (exists, busy, not replaceable).
    #[error(transparent)]
    Output(#[from] OutputError),
    /// PNG encoding failed.
    #[error("{path}: {detail}")]
    Image {
        /// The PNG file being written.
        path: PathBuf,
        /// The encoder's error message.
        detail: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LidarStageError + '_ {
    move |source| LidarStageError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes scans as they complete.
struct Exporter {
    dir: PathBuf,
    format: ExportFormat,
    image_cfg: RangeImageConfig,
    image: Option<RangeImage>,
    npy: Option<NpyWriter>,
    points: Option<TableWriter>,
    files: Vec<String>,
    scans: Vec<ScanEntry>,
}

impl Exporter {
    fn scan(&mut self, scan: Scan) -> Result<(), LidarStageError> {
        let image = match &mut self.image {
            Some(img) => {
                img.clear();
                img
            }
            None => self.image.insert(RangeImage::new(&self.image_cfg)?),
        };
        image.add_points(&scan.points, &self.image_cfg);
        let cells = image.range_m.iter().filter(|&&r| r > 0.0).count();
        let npy = self.npy.as_mut().expect("created with the decoder");
        npy.append(&image.range_m)?;
        npy.append(&image.intensity)?;
        let idx = scan.meta.index;
        match self.format {
            ExportFormat::Parquet => {
                let w = self.points.as_mut().expect("parquet writer");
                let p = &scan.points;
                for i in 0..p.len() {
                    let t = w.table();
                    let mut row = t.row();
                    row.u64(idx)
                        .f32(p.x[i])
                        .f32(p.y[i])
                        .f32(p.z[i])
                        .u32(p.intensity[i] as u32)
                        .u32(p.ring[i] as u32)
                        .i64(Some(p.time_ns[i]))
                        .u32(p.return_type[i] as u32)
                        .f32(p.azimuth[i] as f32 / 100.0)
                        .f32(p.range_m[i]);
                    drop(row);
                    w.maybe_flush()?;
                }
            }
            ExportFormat::Pcd => {
                let name = format!("scan-{idx:06}.pcd");
                write_pcd(&self.dir.join(&name), &scan)?;
                self.files.push(name);
            }
            ExportFormat::Png => {
                let (rows, cols) = (image.rows as u32, image.columns as u32);
                let range = image.to_u16();
                let name = format!("range-{idx:06}.png");
                let img =
                    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(cols, rows, range)
                        .expect("buffer matches the image size");
                save_png(&self.dir.join(&name), &img.into())?;
                self.files.push(name);
                let inten: Vec<u8> = image
                    .intensity
                    .iter()
                    .map(|&v| v.clamp(0.0, 255.0) as u8)
                    .collect();
                let name = format!("intensity-{idx:06}.png");
                let img = image::GrayImage::from_raw(cols, rows, inten)
                    .expect("buffer matches the image size");
                save_png(&self.dir.join(&name), &img.into())?;
                self.files.push(name);
            }
        }
        self.scans.push(ScanEntry {
            index: idx,
            stamp_ns: scan.meta.stamp_ns,
            host_stamp_ns: None,
            packets: scan.meta.packets,
            points: scan.meta.points,
            complete: scan.meta.complete,
            meta: scan.meta,
            image_cells: cells,
        });
        Ok(())
    }
}

fn save_png(path: &Path, img: &image::DynamicImage) -> Result<(), LidarStageError> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| LidarStageError::Image {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })
}

fn points_table() -> Table {
    Table::new(vec![
        ("scan", Col::U64(Vec::new())),
        ("x", Col::F32(Vec::new())),
        ("y", Col::F32(Vec::new())),
        ("z", Col::F32(Vec::new())),
        ("intensity", Col::U32(Vec::new())),
        ("ring", Col::U32(Vec::new())),
        ("time_ns", Col::I64(Vec::new())),
        ("return_type", Col::U32(Vec::new())),
        ("azimuth_deg", Col::F32(Vec::new())),
        ("range_m", Col::F32(Vec::new())),
    ])
}

/// Binary PCD v0.7: x y z intensity (f32), ring (u16), time (f32 s relative to the scan stamp).
fn write_pcd(path: &Path, scan: &Scan) -> Result<(), LidarStageError> {
    let p = &scan.points;
    let f = std::fs::File::create(path).map_err(io_err(path))?;
    let mut w = BufWriter::new(f);
    let header = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity ring time\n\
         SIZE 4 4 4 4 2 4\nTYPE F F F F U F\nCOUNT 1 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\n\
         VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n",
        n = p.len()
    );
    let mut buf = Vec::with_capacity(header.len() + p.len() * 22);
    buf.extend_from_slice(header.as_bytes());
    for i in 0..p.len() {
        buf.extend_from_slice(&p.x[i].to_le_bytes());
        buf.extend_from_slice(&p.y[i].to_le_bytes());
        buf.extend_from_slice(&p.z[i].to_le_bytes());
        buf.extend_from_slice(&(p.intensity[i] as f32).to_le_bytes());
        buf.extend_from_slice(&p.ring[i].to_le_bytes());
        let t = (p.time_ns[i] - scan.meta.stamp_ns) as f64 * 1e-9;
        buf.extend_from_slice(&(t as f32).to_le_bytes());
    }
    w.write_all(&buf).map_err(io_err(path))?;
    w.flush().map_err(io_err(path))?;
    Ok(())
}

/// A `.npy` file of float32 whose first dimension grows as scans are appended; the header
/// is rewritten with the final shape at the end (it is padded to a fixed size for that).
struct NpyWriter {
    path: PathBuf,
    out: BufWriter<std::fs::File>,
    inner_shape: [usize; 3],
    values: usize,
}

const NPY_HEADER: usize = 128;

impl NpyWriter {
    fn create(path: &Path, inner_shape: [usize; 3]) -> Result<Self, LidarStageError> {
        let f = std::fs::File::create(path).map_err(io_err(path))?;
        let mut w = NpyWriter {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(1 << 20, f),
            inner_shape,
            values: 0,
        };
        let h = w.header(0);
        w.out.write_all(&h).map_err(io_err(path))?;
        Ok(w)
    }

    /// The header for `n` scans, always [`NPY_HEADER`] bytes so `finish` can rewrite it.
    fn header(&self, n: usize) -> Vec<u8> {
        let [a, b, c] = self.inner_shape;
        ugv_formats::write::npy::npy_header("<f4", &[n, a, b, c], NPY_HEADER)
    }

    fn append(&mut self, v: &[f32]) -> Result<(), LidarStageError> {
        let mut bytes = Vec::with_capacity(v.len() * 4);
        for x in v {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
        self.out.write_all(&bytes).map_err(io_err(&self.path))?;
        self.values += v.len();
        Ok(())
    }

    fn finish(mut self) -> Result<(), LidarStageError> {
        let per = self.inner_shape.iter().product::<usize>().max(1);
        let h = self.header(self.values / per);
        let path = self.path.clone();
        if h.len() != NPY_HEADER {
            // Only a shape with more digits than 128 bytes hold could get here; writing a
            // longer header over the data would corrupt the file.
            return Err(io_err(&path)(std::io::Error::other(format!(
                "range image header for {} scans does not fit in {NPY_HEADER} bytes",
                self.values / per
            ))));
        }
        self.out.flush().map_err(io_err(&path))?;
        let f = self.out.get_mut();
        f.seek(SeekFrom::Start(0)).map_err(io_err(&path))?;
        f.write_all(&h).map_err(io_err(&path))?;
        Ok(())
    }
}

/// Packets in arrival order with their host time.
enum Assembling {
    /// Collecting the first packets to decide the model.
    Detecting(Vec<(Vec<u8>, Option<i64>)>),
    /// Decoding.
    Running(Box<ScanAssembler>),
}

struct Run<'r> {
    req: &'r LidarRequest,
    calibration: Option<Calibration>,
    state: Assembling,
    exporter: Exporter,
    detection: Option<ugv_algo::lidar::Detection>,
    error: Option<LidarStageError>,
    done: bool,
}

impl Run<'_> {
    fn push(&mut self, packet: &[u8], host_ns: Option<i64>) -> ControlFlow<()> {
        if self.done {
            return ControlFlow::Break(());
        }
        if let Err(e) = self.push_inner(packet, host_ns) {
            self.error = Some(e);
            return ControlFlow::Break(());
        }
        if self.done {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }

    fn push_inner(&mut self, packet: &[u8], host_ns: Option<i64>) -> Result<(), LidarStageError> {
        match &mut self.state {
            Assembling::Detecting(buf) => {
                buf.push((packet.to_vec(), host_ns));
                if buf.len() >= DETECT_PACKETS {
                    self.start()?;
                }
            }
            Assembling::Running(a) => {
                // A bad packet is counted by the assembler and skipped; the stream goes on.
                let _ = a.push(packet, host_ns);
                self.drain()?;
            }
        }
        Ok(())
    }

    /// Decides the model from the buffered packets and replays them.
    fn start(&mut self) -> Result<(), LidarStageError> {
        let Assembling::Detecting(buf) =
            std::mem::replace(&mut self.state, Assembling::Detecting(Vec::new()))
        else {
            return Ok(());
        };
        if buf.is_empty() {
            return Ok(());
        }
        let det = detect_model(buf.iter().map(|(p, _)| p.as_slice()))?;
        let cal = match self.calibration.take() {
            Some(c) => c,
            None => Calibration::builtin(det.model),
        };
        let options = DecoderOptions {
            range: RangeFilter {
                min_m: self.req.min_range_m,
                max_m: self.req.max_range_m,
            },
            ..DecoderOptions::default()
        };
        let decoder = PacketDecoder::new(det.model, cal, options)?;
        let cfg = ScanConfig {
            cut_angle_deg: self.req.cut_angle_deg,
            stamp_at: self.req.stamp_at,
            ..ScanConfig::default()
        };
        let mut image_cfg = RangeImageConfig::new(decoder.calibration().ring_elevations_deg());
        image_cfg.columns = self.req.columns;
        image_cfg.fov_min_deg = -self.req.half_fov_deg;
        image_cfg.fov_max_deg = self.req.half_fov_deg;
        image_cfg.mounting_yaw_deg = self.req.mounting_yaw_deg;
        image_cfg.validate()?;
        let rows = image_cfg.rows();
        self.exporter.npy = Some(NpyWriter::create(
            &self.exporter.dir.join("range_images.npy"),
            [2, rows, image_cfg.columns],
        )?);
        self.exporter.image_cfg = image_cfg;
        self.detection = Some(det);
        self.state = Assembling::Running(Box::new(ScanAssembler::new(decoder, cfg)?));
        for (p, h) in buf {
            if let Assembling::Running(a) = &mut self.state {
                let _ = a.push(&p, h);
            }
            self.drain()?;
            if self.done {
                break;
            }
        }
        Ok(())
    }

    fn drain(&mut self) -> Result<(), LidarStageError> {
        let Assembling::Running(a) = &mut self.state else {
            return Ok(());
        };
        while let Some(scan) = a.pop() {
            self.exporter.scan(scan)?;
            if self
                .req
                .limit
                .is_some_and(|l| self.exporter.scans.len() >= l)
            {
                self.done = true;
                break;
            }
        }
        Ok(())
    }
}

/// A LiDAR export, recognised by its `scans.json`.
pub const OUTPUT: OutputKind = OutputKind {
    command: "lidar",
    manifest: "scans.json",
    recognise: is_scans_json,
};

fn is_scans_json(v: &serde_json::Value) -> bool {
    v["scans"].is_array() && v["files"].is_array() && v["image"].is_object()
}

/// Runs an export.
pub fn export(req: &LidarRequest) -> Result<LidarOutcome, LidarStageError> {
    let mut inputs = vec![req.input.clone()];
    inputs.extend(req.calibration.clone());
    let staging = Staging::begin(&req.out, OUTPUT, req.force, &inputs)?;
    let calibration = match &req.calibration {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(io_err(p))?;
            let c = if text.trim_start().starts_with('<') {
                Calibration::from_veloview_xml(&text)
            } else {
                Calibration::from_ros_yaml(&text)
            };
            Some(c.map_err(|e| LidarStageError::NoPackets {
                path: p.clone(),
                what: format!("calibration: {e}"),
            })?)
        }
        None => None,
    };
    let outcome = export_into(req, calibration, staging.dir())?;
    staging.publish()?;
    Ok(outcome)
}

fn export_into(
    req: &LidarRequest,
    calibration: Option<Calibration>,
    tmp: &Path,
) -> Result<LidarOutcome, LidarStageError> {
    let points = match req.format {
        ExportFormat::Parquet => Some(TableWriter::create(
            &tmp.join("points.parquet"),
            points_table(),
        )?),
        _ => None,
    };
    let mut run = Run {
        req,
        calibration,
        state: Assembling::Detecting(Vec::new()),
        exporter: Exporter {
            dir: tmp.to_path_buf(),
            format: req.format,
            image_cfg: RangeImageConfig::new(Calibration::vlp16().ring_elevations_deg()),
            image: None,
            npy: None,
            points,
            files: Vec::new(),
            scans: Vec::new(),
        },
        detection: None,
        error: None,
        done: false,
    };
    let mut damage = Vec::new();
    let mut position: Option<PositionInfo> = None;
    let mut pcap_port = None;
    if req.raw_payloads {
        let bytes = std::fs::read(&req.input).map_err(io_err(&req.input))?;
        let packets =
            packets_from_raw_payloads(&bytes).map_err(|e| LidarStageError::NoPackets {
                path: req.input.clone(),
                what: e.to_string(),
            })?;
        for p in packets {
            if run.push(p, None).is_break() {
                break;
            }
        }
    } else {
        let mut reader = ugv_formats::open_with(&req.input, &req.open)?;
        let conns = reader.connections().to_vec();
        let is_pcap = matches!(reader.format(), Format::Pcap | Format::Pcapng);
        if is_pcap {
            pcap_port = Some(req.open.pcap.data_port);
        }
        let candidates: Vec<&ugv_formats::Connection> = conns
            .iter()
            .filter(|c| match &req.topic {
                Some(t) => &c.topic == t,
                None if is_pcap => c.topic == ugv_formats::pcap::DATA_TOPIC,
                None => TypedKind::of(c) == Some(TypedKind::VelodyneScan),
            })
            .collect();
        let conn = match candidates.as_slice() {
            [one] => (*one).clone(),
            [] => {
                return Err(LidarStageError::NoPackets {
                    path: req.input.clone(),
                    what: match &req.topic {
                        Some(t) => format!("no topic `{t}`"),
                        None => "no Velodyne packets (no VelodyneScan topic, not a pcap); name one with --topic".into(),
                    },
                })
            }
            many => {
                let names: Vec<&str> = many.iter().map(|c| c.topic.as_str()).collect();
                return Err(LidarStageError::NoPackets {
                    path: req.input.clone(),
                    what: format!("several LiDAR topics ({}): pick one with --topic", names.join(", ")),
                });
            }
        };
        let kind = if is_pcap { None } else { TypedKind::of(&conn) };
        let mut topics = vec![conn.topic.clone()];
        let position_conn = if is_pcap {
            topics.push(ugv_formats::pcap::POSITION_TOPIC.into());
            Some(ugv_formats::pcap::POSITION_CONNECTION)
        } else {
            None
        };
        let filter = Filter {
            topics: Some(topics),
            ..Filter::default()
        };
        let mut decode_errors = 0u64;
        let pos = position.get_or_insert_with(PositionInfo::default);
        let report = reader.read(&filter, &mut |m| match kind {
            None if Some(m.connection) == position_conn => {
                pos.push(&m.data);
                ControlFlow::Continue(())
            }
            None => run.push(&m.data, Some(m.log_time_ns as i64)),
            Some(k) => match decode_typed(k, conn.encoding, &m.data) {
                Ok(Typed::VelodyneScan(scan)) => {
                    for p in &scan.packets {
                        if run.push(p.data, Some(p.stamp_ns)).is_break() {
                            return ControlFlow::Break(());
                        }
                    }
                    ControlFlow::Continue(())
                }
                _ => {
                    decode_errors += 1;
                    ControlFlow::Continue(())
                }
            },
        })?;
        damage.extend(report.damage.iter().map(|d| d.to_string()));
        if decode_errors > 0 {
            damage.push(format!(
                "{decode_errors} VelodyneScan messages failed to decode"
            ));
        }
    }
    if let Some(e) = run.error.take() {
        return Err(e);
    }
    if matches!(run.state, Assembling::Detecting(_)) {
        run.start()?;
    }
    if let Some(e) = run.error.take() {
        return Err(e);
    }
    let (stats, clock) = match &mut run.state {
        Assembling::Running(a) => {
            if !run.done {
                if let Some(last) = a.finish() {
                    run.exporter.scan(last)?;
                }
            }
            (a.stats(), a.clock_summary())
        }
        Assembling::Detecting(_) => {
            // Damage that ended the read before any packet is the reason there are none:
            // name it (file, offset, what was expected) rather than hide it.
            let what = if let (true, Some(port)) = (damage.is_empty(), pcap_port) {
                format!("no Velodyne data packets found on UDP port {port} (--data-port sets it)")
            } else if damage.is_empty() {
                "no Velodyne data packets found".into()
            } else {
                format!(
                    "no Velodyne data packets found; the input is damaged: {}",
                    damage.join("; ")
                )
            };
            return Err(LidarStageError::NoPackets {
                path: req.input.clone(),
                what,
            });
        }
    };
    let det = run.detection.clone().expect("detected when running");
    let mut ex = run.exporter;
    if let Some(c) = clock.as_ref().filter(|c| c.samples > 0) {
        // A packet's device stamp is its first firing, and it can only be sent after its last
        // one: one packet duration of the envelope offset is transmission, not clock offset.
        let packet_ns = det.model.packet_spacing_ns(det.return_mode);
        for s in &mut ex.scans {
            s.host_stamp_ns = Some(c.device_to_host_ns(s.stamp_ns) - packet_ns);
        }
    }
    let mut files = vec!["scans.json".to_string(), "range_images.npy".to_string()];
    if let Some(npy) = ex.npy.take() {
        npy.finish()?;
    }
    if let Some(w) = ex.points.take() {
        w.finish()?;
        files.push("points.parquet".into());
    }
    files.extend(ex.files);
    let cfg = &ex.image_cfg;
    let outcome = LidarOutcome {
        input: req.input.display().to_string(),
        model: det.model.name().into(),
        detection: det.reason.clone(),
        return_mode: format!("{:?}", det.return_mode).to_lowercase(),
        packets: stats.packets,
        bad_packets: stats.bad_packets,
        clock,
        image: ImageInfo {
            rows: cfg.rows(),
            columns: cfg.columns,
            fov_deg: [cfg.fov_min_deg, cfg.fov_max_deg],
            mounting_yaw_deg: cfg.mounting_yaw_deg,
            cell_rule: format!("{:?}", cfg.rule).to_lowercase(),
        },
        files,
        scans: ex.scans,
        position: position.filter(|p| p.packets > 0),
        lossy: !damage.is_empty(),
        damage,
    };
    let json = serde_json::to_vec_pretty(&outcome).expect("summary serialises");
    let p = tmp.join("scans.json");
    std::fs::write(&p, [json.as_slice(), b"\n"].concat()).map_err(io_err(&p))?;
    Ok(outcome)
}
