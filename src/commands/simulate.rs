//! `ugvdata simulate`: write a simulated drive in real log formats.

use std::path::{Path, PathBuf};

use anyhow::Context;

use ugv_formats::write::mcap::McapCompression;
use ugv_formats::write::ros1bag::BagCompression;
use ugvdata::exit;
use ugvdata::stages::simulate;

use super::term::{print_json, print_out, seconds_bar};

/// Arguments of `simulate`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata simulate --world corridor --seconds 120 --seed 7 --out sim/corridor --lidar-pcap\n  \
ugvdata simulate --world campus --route unseen --seconds 600 --format both --out sim/campus\n  \
ugvdata simulate --world corridor --seconds 3600 --format mcap --out sim/hour --json\n\n\
Writes drive.bag and/or drive.mcap (camera JPEG 640x480 at 30 Hz, CameraInfo, VLP-16 \
VelodyneScan at 10 Hz, /teleop/cmd_vel Twist at 20 Hz, wheel odometry 50 Hz, visual odometry \
15 Hz, ground truth 10 Hz, IMU 100 Hz, TF), optionally velodyne.pcap, gt.tum/wheel.tum/vo.tum, \
regions.geojson (campus) and simulate.json (options, counts, sha256 of every file). The same \
options give byte-identical files on any thread count.")]
pub struct SimulateArgs {
    /// Which world.
    #[arg(long, value_enum, default_value = "corridor")]
    world: WorldArg,
    /// Campus route: `training` (mostly pavement, a short off-road spur) or `unseen` (about half off-road).
    #[arg(long, default_value = "training")]
    route: String,
    /// Drive length in seconds.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Seed of everything random.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory.
    #[arg(long, short)]
    out: PathBuf,
    /// Log container(s) to write.
    #[arg(long, value_enum, default_value = "bag")]
    format: SimFormat,
    /// Also write the LiDAR's UDP stream as velodyne.pcap.
    #[arg(long)]
    lidar_pcap: bool,
    /// Chunk compression of drive.bag.
    #[arg(long, value_enum, default_value = "none")]
    bag_compression: BagCompressionArg,
    /// Chunk compression of drive.mcap (lz4: a quarter of zstd's CPU at a similar size here).
    #[arg(long, value_enum, default_value = "lz4")]
    mcap_compression: McapCompressionArg,
    /// Also publish raw sensor_msgs/Image frames on /camera/image_raw at this rate (Hz).
    #[arg(long, default_value_t = 0.0)]
    raw_images: f64,
    /// Render the camera at 1/N resolution and upscale (1 = full detail, 2 = fast).
    #[arg(long, default_value_t = 2)]
    camera_subsample: u32,
    /// JPEG quality.
    #[arg(long, default_value_t = 80)]
    jpeg_quality: u8,
    /// Drive start, Unix seconds (default 2024-05-01T11:59:40Z: the LiDAR's hour counter wraps 20 s in).
    #[arg(long)]
    start: Option<f64>,
    /// Write ray-cast truth (truth/lidar_points.csv, truth/cmd_vel.csv) for the first N seconds.
    #[arg(long, default_value_t = 0.0)]
    truth_seconds: f64,
    /// Leave out the camera and the LiDAR (odometry, IMU, ground truth, steering only): fast drives for fusion experiments.
    #[arg(long)]
    odometry_only: bool,
    /// Replace an earlier simulation at --out (only a directory with simulate.json).
    #[arg(long)]
    force: bool,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Simulated world.
#[derive(Clone, Copy, clap::ValueEnum)]
enum WorldArg {
    Corridor,
    Campus,
}

/// Containers `simulate` writes.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SimFormat {
    Bag,
    Mcap,
    Both,
}

/// MCAP chunk compression.
#[derive(Clone, Copy, clap::ValueEnum)]
enum McapCompressionArg {
    None,
    Lz4,
    Zstd,
}

/// ROS1 bag chunk compression.
#[derive(Clone, Copy, clap::ValueEnum)]
enum BagCompressionArg {
    None,
    Lz4,
    Bz2,
}

/// Simulates the drive `a` describes into `a.out`.
pub fn run(a: SimulateArgs) -> anyhow::Result<i32> {
    let opts = options(&a)?;
    let bar = seconds_bar(!a.json, "simulate", a.seconds);
    let rep = simulate::simulate(&opts, &a.out, a.force, &|s| {
        bar.set_position((s * 10.0) as u64)
    })
    .with_context(|| format!("simulating into {}", a.out.display()))?;
    bar.finish_and_clear();
    if a.json {
        print_json(&rep)?;
    } else {
        print_out(&render(&rep, &a.out))?;
    }
    Ok(exit::OK)
}

/// The simulator's options from the arguments, refusing values it cannot honour.
fn options(a: &SimulateArgs) -> anyhow::Result<ugv_sim::SimOptions> {
    let mut opts = ugv_sim::SimOptions {
        world: match a.world {
            WorldArg::Corridor => ugv_sim::world::WorldKind::Corridor,
            WorldArg::Campus => ugv_sim::world::WorldKind::Campus,
        },
        route: a.route.clone(),
        seconds: a.seconds,
        seed: a.seed,
        bag: (a.format != SimFormat::Mcap).then_some(match a.bag_compression {
            BagCompressionArg::None => BagCompression::None,
            BagCompressionArg::Lz4 => BagCompression::Lz4,
            BagCompressionArg::Bz2 => BagCompression::Bz2,
        }),
        mcap: (a.format != SimFormat::Bag).then_some(match a.mcap_compression {
            McapCompressionArg::None => McapCompression::None,
            McapCompressionArg::Lz4 => McapCompression::Lz4,
            McapCompressionArg::Zstd => McapCompression::Zstd,
        }),
        pcap: a.lidar_pcap,
        raw_image_hz: a.raw_images,
        truth_seconds: a.truth_seconds,
        odometry_only: a.odometry_only,
        ..Default::default()
    };
    if !(1..=4).contains(&a.camera_subsample) {
        anyhow::bail!(
            "--camera-subsample {}: expected 1, 2 or 4",
            a.camera_subsample
        );
    }
    if !(1..=100).contains(&a.jpeg_quality) {
        anyhow::bail!("--jpeg-quality {}: expected 1..=100", a.jpeg_quality);
    }
    opts.camera.subsample = a.camera_subsample;
    opts.camera.quality = a.jpeg_quality;
    if let Some(s) = a.start {
        if !(0.0..4.0e9).contains(&s) {
            anyhow::bail!(
                "--start {s}: expected Unix seconds between 1970 and 2096 (ROS1 time is 32-bit)"
            );
        }
        opts.start_ns = (s * 1e9).round() as i64;
    }
    Ok(opts)
}

/// The text summary: the drive, message counts per topic, LiDAR clock, steering balance,
/// regions and the files written under `out`.
fn render(rep: &simulate::SimulateReport, out: &Path) -> String {
    let s = &rep.summary;
    let mut t = format!(
        "{} drive ({} route), {:.0} s, seed {}: {:.0} m driven, {} laps\n",
        s.world, s.route, s.seconds, s.seed, s.distance_m, s.laps
    );
    for (topic, n) in &s.messages {
        t += &format!("  {topic:32} {n:8} msgs\n");
    }
    t += &format!(
        "  LiDAR: {} data packets, {} position packets; device clock {:+.3} s from host, {:+.1} ppm\n",
        s.lidar_packets, s.position_packets, s.lidar_device_offset_s, s.lidar_drift_ppm
    );
    let bal: Vec<String> = s
        .steering_balance
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    t += &format!("  steering commands: {}\n", bal.join(", "));
    if !s.region_share.is_empty() {
        let r: Vec<String> = s
            .region_share
            .iter()
            .map(|(k, v)| format!("{k} {:.0}%", v * 100.0))
            .collect();
        t += &format!("  regions along the route: {}\n", r.join(", "));
    }
    for f in &rep.outputs {
        t += &format!("  {} ({} bytes)\n", out.join(&f.path).display(), f.bytes);
    }
    t
}
