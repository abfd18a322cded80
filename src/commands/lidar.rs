//! `ugvdata lidar`: decode Velodyne packets into scans, points and range images.

use std::path::{Path, PathBuf};

use anyhow::Context;

use ugvdata::exit;
use ugvdata::stages::lidar;

use super::term::{print_json, print_out};

/// Arguments of `lidar`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata lidar capture.pcap --out /tmp/scans --format png\n  \
ugvdata lidar drive.bag --topic /velodyne_packets --out /tmp/scans --format parquet --json\n  \
ugvdata lidar nebula_bag/ --calibration VLP16.yaml --cut-angle 0 --out /tmp/scans --format pcd\n  \
ugvdata lidar recording.bin --raw-payloads --out /tmp/scans\n\n\
Always writes scans.json (per scan: packets, points, coverage, completeness, times; clock offset \
and drift) and range_images.npy (float32, scans x 2 x rings x columns: range in metres, 0 = no \
return, then intensity). Rows are ordered by elevation, top row = highest laser; columns span \
the field of view from left (+FOV) to right (-FOV); the nearest return wins a cell.")]
pub struct LidarArgs {
    /// A log with Velodyne packets (pcap, or a bag/MCAP/rosbag2 with VelodyneScan), or raw payloads.
    input: PathBuf,
    /// The output directory.
    #[arg(long, short)]
    out: PathBuf,
    /// Topic with the packets (default: the log's only VelodyneScan topic, or a pcap's data packets).
    #[arg(long)]
    topic: Option<String>,
    /// The input is raw 1206-byte packets concatenated, without pcap framing.
    #[arg(long)]
    raw_payloads: bool,
    /// Calibration: ROS driver YAML or VeloView XML (default: the model's built-in table).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Scan cut azimuth in degrees (180 = behind the vehicle, so the front is never split; 0 = at the wrap).
    #[arg(long, default_value_t = ugv_algo::lidar::DEFAULT_CUT_ANGLE_DEG)]
    cut_angle: f64,
    /// UDP destination port of Velodyne data packets in a pcap/pcapng input.
    #[arg(long, default_value_t = ugv_formats::pcap::DEFAULT_DATA_PORT)]
    data_port: u16,
    /// UDP destination port of Velodyne position packets in a pcap/pcapng input.
    #[arg(long, default_value_t = ugv_formats::pcap::DEFAULT_POSITION_PORT)]
    position_port: u16,
    /// Which point time stamps a scan.
    #[arg(long, value_enum, default_value = "end")]
    stamp: StampArg,
    /// Nearest kept range, metres.
    #[arg(long, default_value_t = 0.3)]
    min_range: f32,
    /// Farthest kept range, metres.
    #[arg(long, default_value_t = 300.0)]
    max_range: f32,
    /// Range image columns.
    #[arg(long, default_value_t = 900)]
    columns: usize,
    /// Range image field of view in degrees (centred on forward).
    #[arg(long, default_value_t = 180.0)]
    fov: f64,
    /// Sensor yaw in the vehicle frame, degrees counter-clockwise.
    #[arg(long, default_value_t = 0.0)]
    mounting_yaw: f64,
    /// What to write besides scans.json and range_images.npy.
    #[arg(long, value_enum, default_value = "parquet")]
    format: lidar::ExportFormat,
    /// Stop after this many scans.
    #[arg(long)]
    limit: Option<usize>,
    /// Replace an earlier export at --out (only a directory with scans.json).
    #[arg(long)]
    force: bool,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Scan time stamp choice.
#[derive(Clone, Copy, clap::ValueEnum)]
enum StampArg {
    Start,
    Middle,
    End,
}

/// Exports the scans of `a.input` into `a.out`; exit 3 when damaged input lost data.
pub fn run(a: LidarArgs) -> anyhow::Result<i32> {
    let o = lidar::export(&request(&a))
        .with_context(|| format!("exporting {} into {}", a.input.display(), a.out.display()))?;
    if a.json {
        print_json(&o)?;
    } else {
        print_out(&render(&o, &a.out))?;
    }
    Ok(if o.lossy { exit::DATA_LOSS } else { exit::OK })
}

/// The stage request: degrees and metres as the stage names them, half the field of view.
fn request(a: &LidarArgs) -> lidar::LidarRequest {
    lidar::LidarRequest {
        input: a.input.clone(),
        out: a.out.clone(),
        topic: a.topic.clone(),
        raw_payloads: a.raw_payloads,
        calibration: a.calibration.clone(),
        cut_angle_deg: a.cut_angle,
        open: ugv_formats::OpenOptions {
            pcap: ugv_formats::pcap::PcapOptions {
                data_port: a.data_port,
                position_port: a.position_port,
            },
        },
        stamp_at: match a.stamp {
            StampArg::Start => ugv_algo::lidar::StampAt::Start,
            StampArg::Middle => ugv_algo::lidar::StampAt::Middle,
            StampArg::End => ugv_algo::lidar::StampAt::End,
        },
        min_range_m: a.min_range,
        max_range_m: a.max_range,
        columns: a.columns,
        half_fov_deg: a.fov / 2.0,
        mounting_yaw_deg: a.mounting_yaw,
        format: a.format,
        limit: a.limit,
        force: a.force,
    }
}

/// The text summary: model, packet and scan counts, the clock estimate and any damage.
fn render(o: &lidar::LidarOutcome, out: &Path) -> String {
    let complete = o.scans.iter().filter(|s| s.complete).count();
    let mut s = format!(
        "{}: {} ({}), {} packets ({} bad), {} scans ({complete} complete) -> {}\n",
        o.input,
        o.model,
        o.return_mode,
        o.packets,
        o.bad_packets,
        o.scans.len(),
        out.display()
    );
    if let Some(c) = &o.clock {
        s += &format!(
            "host - device clock: {:.3} ms mean offset, drift {:.1} ppm\n",
            c.mean_offset_ns * 1e-6,
            c.drift_ppm
        );
    }
    for d in &o.damage {
        s += &format!("damage: {d}\n");
    }
    s
}
