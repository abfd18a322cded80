//! The `ugvdata` command line: arguments → a stage call → an exit code.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use ugvdata::config::PipelineConfig;
use ugvdata::exit;
use ugvdata::stages::{dataset, demo, info, ingest, lidar, odometry, release, simulate};

#[derive(Parser)]
#[command(
    name = "ugvdata",
    version,
    about = "Ground-robot drive logs → training datasets, evaluation reports and dataset releases",
    long_about = "Ground-robot drive logs → training datasets, evaluation reports and dataset releases.\n\n\
Reads ROS1 bags, ROS2 bags (sqlite3 and MCAP storage), plain MCAP and raw Velodyne pcap/pcapng \
captures; the format is detected from the file's first bytes.\n\n\
Exit codes: 0 ok, 1 error, 2 usage, 3 completed but damaged input lost data \
(everything intact before the damage was recovered).",
    after_help = "Examples:\n  ugvdata demo\n  ugvdata simulate --world corridor --seconds 60 --out sim/c1 --lidar-pcap\n  ugvdata info drive.bag\n  ugvdata ingest drive.bag velodyne.pcap --out drives/d1\n\nRun `ugvdata <command> --help` for each command's options."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Show what a log holds: format, duration, compression, per-topic counts, times and rates.
    #[command(after_help = "Examples:\n  \
ugvdata info drive.bag\n  \
ugvdata info rosbag2_dir/ --json | jq '.topics[] | {topic, count}'\n  \
ugvdata info capture.pcap --scan        # read every record: gaps, disorder, damage\n\n\
Indexed files (bags with an index, MCAP with a summary) are summarised from the index alone; \
files without one are scanned. Exit 3 when damage was found.")]
    Info {
        /// A log file, a rosbag2 directory or its metadata.yaml, or a drive store.
        path: PathBuf,
        /// Print a machine-readable JSON summary.
        #[arg(long)]
        json: bool,
        /// Read every message (finds gaps, out-of-order times and damage) even when an index exists.
        #[arg(long)]
        scan: bool,
    },
    /// Read the raw logs of one drive into a normalised, indexed drive store.
    #[command(after_help = "Examples:\n  \
ugvdata ingest drive.bag --out drives/d1\n  \
ugvdata ingest drive.bag velodyne.pcap --pipeline pipelines/corridor-steering.toml --out drives/d1\n  \
ugvdata ingest rosbag2_dir/ --out drives/d2 --json\n\n\
Without --pipeline, roles (camera, lidar, steering, wheel_odom, ...) are guessed from message \
types and topic names and reported. The store is written to a temporary directory and renamed \
into place when complete. Exit 3 when damaged input lost data (everything intact is kept).")]
    Ingest {
        /// The files (or rosbag2 directories) of one recording, e.g. a bag plus a pcap.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// The drive directory to create.
        #[arg(long, short)]
        out: PathBuf,
        /// Pipeline config whose [ingest] section maps topics to roles.
        #[arg(long)]
        pipeline: Option<PathBuf>,
        /// Only ingest this topic (repeatable); other topics are listed as skipped.
        #[arg(long = "topic", value_name = "TOPIC")]
        topics: Vec<String>,
        /// Replace an earlier drive store at --out (only a drive store, and never one holding an input).
        #[arg(long)]
        force: bool,
        /// Print a machine-readable JSON summary.
        #[arg(long)]
        json: bool,
    },
    /// Build a training dataset from drive stores: aligned, labelled, normalised WebDataset/Parquet shards.
    #[command(
        name = "build-dataset",
        after_help = "Examples:\n  \
ugvdata build-dataset --pipeline pipelines/corridor-steering.toml --drives drives/c1 drives/c2 --out datasets/steer\n  \
ugvdata build-dataset --pipeline pipelines/campus-environment.toml --drives drives/a@training drives/b@unseen \\\n      --labels sim/a/regions.geojson --out datasets/env --format parquet --json\n\n\
Each LiDAR scan (or camera frame, per the recipe) is a candidate sample: its camera frame is \
chosen by the [dataset.camera] policy within max_skew_ms, its steering and class labels at the \
sample time; every dropped candidate is counted by reason. Splits are whole drives or routes. \
Normalisation statistics come from the training split only. Written to a temporary directory \
and renamed when complete; re-running with the same inputs reports `up to date`."
    )]
    BuildDataset {
        /// Pipeline config with a [dataset] section (pipelines/*.toml).
        #[arg(long)]
        pipeline: PathBuf,
        /// Drive stores (from `ugvdata ingest`), optionally tagged with a route: DIR@ROUTE.
        #[arg(long, required = true, num_args = 1..)]
        drives: Vec<String>,
        /// Dataset directory to create.
        #[arg(long, short)]
        out: PathBuf,
        /// Shard formats.
        #[arg(long, value_enum, default_value = "both")]
        format: dataset::shards::OutFormat,
        /// GeoJSON regions or CSV intervals for environment labels (overrides the config's path).
        #[arg(long)]
        labels: Option<PathBuf>,
        /// Worker threads (default: all cores); output is identical for any count.
        #[arg(long)]
        threads: Option<usize>,
        /// Rebuild even when an existing dataset is there (only an earlier dataset is replaced).
        #[arg(long)]
        force: bool,
        /// Print a machine-readable JSON summary.
        #[arg(long)]
        json: bool,
    },
    /// Score odometry and fusion against ground truth: replay the EKF over drives, or compare two trajectory files.
    #[command(
        name = "evaluate-odometry",
        after_help = "Examples:\n  \
ugvdata evaluate-odometry --est est.tum --ref gt.tum                      # RPE over 10 s, all pairs\n  \
ugvdata evaluate-odometry --est vo.tum --ref gt.tum --delta 1 --delta-unit frames --align se3 --json\n  \
ugvdata evaluate-odometry --est 00_est.txt --ref 00_gt.txt --format kitti   # + KITTI segment drift\n  \
ugvdata evaluate-odometry --pipeline pipelines/campus-odometry.toml --drives drives/a@training drives/b@unseen \\\n      --labels sim/a/regions.geojson --out reports/easf\n\n\
Metrics follow evo's definitions (association by nearest stamp within --t-max-diff, RPE \
E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j) unaligned, APE after optional Umeyama alignment) and agree \
with evo 1.38.1 to rounding; deltas in seconds pair poses Δt apart as in Burgard et al. 2009. \
The drive form runs wheel odometry, visual odometry, a rigid EKF (λ = all ones) and \
environment-aware fusion (λ per class from --labels or --predictions) and writes report.md, \
report.json, SVG/PNG plots and every trajectory as TUM."
    )]
    EvaluateOdometry(OdoArgs),
    /// Publish a built dataset as a versioned, checksummed, documented release (staged, verified, then renamed).
    #[command(after_help = "Examples:\n  \
ugvdata release --dataset datasets/steer --version 1.0.0 --out releases --license CC-BY-4.0\n  \
ugvdata release --dataset datasets/steer2 --version 1.1.0 --out releases --license CC-BY-4.0 --previous releases/corridor-steering-1.0.0\n\n\
Writes <out>/<name>-<version>/ with the shards, manifest.json, stats.json, index.parquet, the JSON \
Schemas, LICENSE, a dataset card README.md, release.json, CHANGELOG.md (with --previous) and \
SHA256SUMS (checkable with `sha256sum -c`). Everything is staged and verified beside the target \
first; an existing version is never overwritten.")]
    Release {
        /// Dataset directory from build-dataset.
        #[arg(long)]
        dataset: PathBuf,
        /// Semantic version X.Y.Z.
        #[arg(long)]
        version: String,
        /// Directory that holds releases.
        #[arg(long, short)]
        out: PathBuf,
        /// Previous release, for the changelog.
        #[arg(long)]
        previous: Option<PathBuf>,
        /// SPDX licence id of the data (e.g. CC-BY-4.0, CC0-1.0).
        #[arg(long)]
        license: Option<String>,
        /// A licence text to ship as LICENSE.
        #[arg(long)]
        license_file: Option<PathBuf>,
        /// Release name [default: the pipeline's name].
        #[arg(long)]
        name: Option<String>,
        /// Print a machine-readable JSON summary.
        #[arg(long)]
        json: bool,
    },
    /// Check a release (or a dataset directory) byte for byte: SHA256SUMS, manifest, every shard re-read.
    #[command(after_help = "Examples:\n  \
ugvdata verify releases/corridor-steering-1.0.0\n  \
ugvdata verify datasets/steer --json | jq .problems\n\n\
Every file is checked against SHA256SUMS (none missing, none extra) and every shard against the \
manifest (size, sha256, sample count, first/last key), and re-read to its last sample. Names the \
first bad file and sample. Exit 1 on any mismatch.")]
    Verify {
        /// Release or dataset directory.
        path: PathBuf,
        /// Print a machine-readable JSON report.
        #[arg(long)]
        json: bool,
    },
    /// Simulate a drive (corridor or campus world) in real log formats: bag, MCAP, pcap, TUM.
    #[command(after_help = "Examples:\n  \
ugvdata simulate --world corridor --seconds 120 --seed 7 --out sim/corridor --lidar-pcap\n  \
ugvdata simulate --world campus --route unseen --seconds 600 --format both --out sim/campus\n  \
ugvdata simulate --world corridor --seconds 3600 --format mcap --out sim/hour --json\n\n\
Writes drive.bag and/or drive.mcap (camera JPEG 640x480 at 30 Hz, CameraInfo, VLP-16 \
VelodyneScan at 10 Hz, /teleop/cmd_vel Twist at 20 Hz, wheel odometry 50 Hz, visual odometry \
15 Hz, ground truth 10 Hz, IMU 100 Hz, TF), optionally velodyne.pcap, gt.tum/wheel.tum/vo.tum, \
regions.geojson (campus) and simulate.json (options, counts, sha256 of every file). The same \
options give byte-identical files on any thread count.")]
    Simulate {
        /// Which world.
        #[arg(long, value_enum, default_value = "corridor")]
        world: WorldArg,
        /// Campus route: `training` (little off-road) or `unseen` (about half off-road).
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
    },
    /// Run the whole pipeline on built-in synthetic drives: the first thing to try.
    #[command(after_help = "Examples:\n  \
ugvdata demo\n  \
ugvdata demo --out /tmp/demo --seed 42\n  \
ugvdata demo --json | jq .steps\n\n\
Simulates a short corridor drive and a short campus drive (a new seed each run unless --seed), \
ingests them, decodes LiDAR range images, and runs each later stage as it exists; prints where \
every output lies.")]
    Demo {
        /// Output directory (an earlier demo there is replaced).
        #[arg(long, short, default_value = "ugvdata-demo")]
        out: PathBuf,
        /// Seed (default: a new one each run, printed so the run can be repeated).
        #[arg(long)]
        seed: Option<u64>,
        /// Seconds per simulated drive.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Print a machine-readable JSON summary.
        #[arg(long)]
        json: bool,
    },
    /// Decode Velodyne packets into scans, points and range images, to look at what a dataset will contain.
    #[command(after_help = "Examples:\n  \
ugvdata lidar capture.pcap --out /tmp/scans --format png\n  \
ugvdata lidar drive.bag --topic /velodyne_packets --out /tmp/scans --format parquet --json\n  \
ugvdata lidar nebula_bag/ --calibration VLP16.yaml --cut-angle 0 --out /tmp/scans --format pcd\n  \
ugvdata lidar recording.bin --raw-payloads --out /tmp/scans\n\n\
Always writes scans.json (per scan: packets, points, coverage, completeness, times; clock offset \
and drift) and range_images.npy (float32, scans x 2 x rings x columns: range in metres, 0 = no \
return, then intensity). Rows are ordered by elevation, top row = highest laser; columns span \
the field of view from left (+FOV) to right (-FOV); the nearest return wins a cell.")]
    Lidar {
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
        #[arg(long, default_value_t = 180.0)]
        cut_angle: f64,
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
    },
}

/// Arguments of `evaluate-odometry` (drive form or standalone form).
#[derive(clap::Args)]
struct OdoArgs {
    /// Estimated trajectory file (standalone form).
    #[arg(long, requires = "reference", conflicts_with_all = ["pipeline", "drives"])]
    est: Option<PathBuf>,
    /// Reference (ground-truth) trajectory file (standalone form).
    #[arg(long = "ref", requires = "est")]
    reference: Option<PathBuf>,
    /// Layout of --est and --ref.
    #[arg(long, value_enum, default_value = "tum")]
    format: odometry::trajio::TrajFormat,
    /// RPE delta [default: 10 s for TUM, 1 frame for KITTI].
    #[arg(long)]
    delta: Option<f64>,
    /// Unit of --delta: s, m or frames.
    #[arg(long, value_parser = ["s", "m", "frames"])]
    delta_unit: Option<String>,
    /// RPE pairs: every start pose, or consecutive non-overlapping pairs [default: all for s, consecutive otherwise, as evo].
    #[arg(long, value_parser = ["all", "consecutive"])]
    pairs: Option<String>,
    /// Tolerance of metre and second deltas, relative to the delta.
    #[arg(long, default_value_t = 0.1)]
    rel_tol: f64,
    /// Choose RPE pairs on the reference instead of the estimate.
    #[arg(long)]
    pairs_from_reference: bool,
    /// Alignment before APE.
    #[arg(long, value_parser = ["none", "se3", "sim3"], default_value = "none")]
    align: String,
    /// Association tolerance in seconds.
    #[arg(long, default_value_t = 0.01)]
    t_max_diff: f64,
    /// Seconds added to the estimate's stamps before association.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    t_offset: f64,
    /// Association: nearest stamp, or interpolation of the denser trajectory.
    #[arg(long, value_parser = ["nearest", "interpolate"], default_value = "nearest")]
    sync: String,
    /// Also report KITTI segment drift (always for --format kitti).
    #[arg(long)]
    kitti_drift: bool,
    /// Accept repeated stamps (the earlier pose is matched, as evo does) instead of refusing them.
    #[arg(long)]
    allow_duplicate_stamps: bool,
    /// Pipeline config with an [odometry] section (drive form).
    #[arg(long, requires = "drives")]
    pipeline: Option<PathBuf>,
    /// Drive stores, optionally tagged with a route: DIR@ROUTE (drive form).
    #[arg(long, num_args = 1.., requires = "pipeline")]
    drives: Vec<String>,
    /// Report directory to create (drive form).
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// Replace an earlier report in --out (drive form).
    #[arg(long)]
    force: bool,
    /// GeoJSON regions or CSV intervals giving each time's environment class.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Classifier predictions CSV (time_s,class[,confidence[,drive]]) instead of --labels.
    #[arg(long, conflicts_with = "labels")]
    predictions: Option<PathBuf>,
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

/// Scan time stamp choice.
#[derive(Clone, Copy, clap::ValueEnum)]
enum StampArg {
    Start,
    Middle,
    End,
}

/// Tunes glibc's malloc for long pipelined runs: one arena, and free memory above 1 MiB at
/// the top of the heap handed back.
///
/// The stages hand buffers between threads (a producer assembles scans, workers free them).
/// With glibc's defaults (eight arenas per core, a trim threshold that grows with the
/// largest freed block) the freed memory scatters over as many heaps as threads and is kept:
/// build-dataset's peak RSS grew 16–30 % from a 10- to a 60-minute drive; with these two
/// settings 8–9 %, at the same speed (docs/performance.md). `MALLOC_ARENA_MAX` or
/// `MALLOC_TRIM_THRESHOLD_` in the environment still win.
fn tune_malloc() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let unset = |v: &str| std::env::var_os(v).is_none();
        // SAFETY: mallopt only sets allocator parameters; called before any thread starts.
        unsafe {
            if unset("MALLOC_ARENA_MAX") {
                libc::mallopt(libc::M_ARENA_MAX, 1);
            }
            if unset("MALLOC_TRIM_THRESHOLD_") {
                libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 20);
            }
        }
    }
}

fn main() -> ExitCode {
    tune_malloc();
    // Partial outputs are removed on SIGINT/SIGTERM (exit 130/143).
    ugvdata::output::cleanup::install();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { exit::USAGE as u8 } else { 0 });
        }
    };
    match run(cli) {
        Ok(code) => ExitCode::from(code as u8),
        Err(e) => {
            if is_broken_pipe(&e) {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(exit::ERROR as u8)
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

fn evaluate_odometry(a: OdoArgs) -> anyhow::Result<i32> {
    use ugv_algo::traj::align::Alignment;
    use ugv_algo::traj::associate::SyncMethod;
    use ugv_algo::traj::metrics::{DeltaUnit, PairRule};
    use ugvdata::stages::odometry::standalone;
    let kitti = a.format == odometry::trajio::TrajFormat::Kitti;
    let unit = match a.delta_unit.as_deref() {
        Some(u) => standalone::unit_of(u).context("bad --delta-unit")?,
        None if kitti => DeltaUnit::Frames,
        None => DeltaUnit::Seconds,
    };
    let delta = a.delta.unwrap_or(match unit {
        DeltaUnit::Seconds => 10.0,
        DeltaUnit::Meters => 10.0,
        DeltaUnit::Frames => 1.0,
    });
    if !(delta > 0.0 && delta.is_finite()) || (unit == DeltaUnit::Frames && delta.fract() != 0.0) {
        anyhow::bail!("--delta {delta}: expected a positive number (a whole number of frames)");
    }
    let all_pairs = match a.pairs.as_deref() {
        Some(p) => p == "all",
        None => unit == DeltaUnit::Seconds,
    };
    let rule = PairRule {
        delta,
        unit,
        all_pairs,
        rel_tol: a.rel_tol,
    };
    let align = match a.align.as_str() {
        "se3" => Alignment::Se3,
        "sim3" => Alignment::Sim3,
        _ => Alignment::None,
    };
    let sync = if a.sync == "interpolate" {
        SyncMethod::Interpolate
    } else {
        SyncMethod::Nearest
    };
    if let (Some(est), Some(reference)) = (a.est.clone(), a.reference.clone()) {
        let req = standalone::Request {
            est,
            reference,
            format: a.format,
            pairs: rule,
            pairs_from_reference: a.pairs_from_reference,
            align,
            t_max_diff: a.t_max_diff,
            t_offset: a.t_offset,
            sync,
            kitti_drift: a.kitti_drift,
            allow_duplicates: a.allow_duplicate_stamps,
        };
        let r = standalone::evaluate(&req)?;
        if a.json {
            print_out(&(serde_json::to_string_pretty(&r)? + "\n"))?;
        } else {
            print_out(&standalone::text(&r))?;
        }
        return Ok(exit::OK);
    }
    let (Some(pipeline), Some(out)) = (a.pipeline.clone(), a.out.clone()) else {
        anyhow::bail!(
            "give either --est FILE --ref FILE, or --pipeline FILE --drives DIR... --out DIR"
        );
    };
    let req = odometry::drive::Request {
        pipeline,
        drives: a
            .drives
            .iter()
            .map(|d| dataset::DriveSpec::parse(d))
            .collect(),
        out: out.clone(),
        labels: a.labels.clone(),
        predictions: a.predictions.clone(),
        rule: a.delta.map(|_| rule),
        t_max_diff: a.t_max_diff,
        force: a.force,
    };
    let r = odometry::drive::evaluate(&req)
        .with_context(|| format!("evaluating odometry into {}", out.display()))?;
    if a.json {
        print_out(&(serde_json::to_string_pretty(&r.summary)? + "\n"))?;
    } else {
        print_out(&r.text)?;
    }
    Ok(exit::OK)
}

fn print_out(s: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(s.as_bytes())?;
    out.flush()?;
    Ok(())
}

/// A progress bar on a terminal; hidden when stderr is piped or with --json.
fn progress(enabled: bool, what: &str) -> ProgressBar {
    if !enabled || !std::io::stderr().is_terminal() {
        return ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden());
    }
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} msgs ({per_sec}, eta {eta})",
        )
        .expect("valid template"),
    );
    bar.set_prefix(what.to_string());
    bar
}

/// A progress bar over simulated seconds (tenths), hidden when piped.
fn seconds_bar(enabled: bool, what: &str, seconds: f64) -> ProgressBar {
    if !enabled || !std::io::stderr().is_terminal() {
        return ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden());
    }
    let bar = ProgressBar::new((seconds * 10.0) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {percent}% of the drive (eta {eta})",
        )
        .expect("valid template"),
    );
    bar.set_prefix(what.to_string());
    bar
}

/// `info` on a drive store: the manifest's streams.
fn drive_info(dir: &std::path::Path, json: bool) -> anyhow::Result<i32> {
    let p = dir.join("drive.json");
    let text = fs_err::read_to_string(&p)?;
    let m: ugvdata::store::manifest::DriveManifest = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a drive manifest", p.display()))?;
    if json {
        print_out(&(serde_json::to_string_pretty(&m)? + "\n"))?;
    } else {
        let mut s = format!(
            "drive store: {}\ninputs hash: {}\n",
            dir.display(),
            m.inputs_hash
        );
        for src in &m.sources {
            s += &format!(
                "source:      {} ({}, {} messages)\n",
                src.path, src.format, src.messages
            );
        }
        s += "streams:\n";
        for (name, st) in &m.streams {
            let rate = st
                .rate_hz
                .map(|r| format!("{r:8.2} Hz"))
                .unwrap_or_default();
            s += &format!(
                "  {name:20} {:>8} msgs {rate}  {} [{}] clock {}\n",
                st.count, st.topic, st.kind, st.clock
            );
        }
        for p in &m.problems {
            s += &format!("problem: {p}\n");
        }
        print_out(&s)?;
    }
    Ok(if m.lossy { exit::DATA_LOSS } else { exit::OK })
}

fn run(cli: Cli) -> anyhow::Result<i32> {
    match cli.command {
        Command::BuildDataset {
            pipeline,
            drives,
            out,
            format,
            labels,
            threads,
            force,
            json,
        } => {
            let req = dataset::BuildRequest {
                pipeline,
                drives: drives
                    .iter()
                    .map(|d| dataset::DriveSpec::parse(d))
                    .collect(),
                out: out.clone(),
                format,
                labels,
                force,
                progress: !json && std::io::stderr().is_terminal(),
            };
            let run = || dataset::build(&req);
            let o = match threads {
                Some(n) => rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build()
                    .context("starting worker threads")?
                    .install(run),
                None => run(),
            }
            .with_context(|| format!("building dataset {}", out.display()))?;
            if json {
                print_out(&(serde_json::to_string_pretty(&o)? + "\n"))?;
            } else {
                let mut s = if o.up_to_date {
                    format!("{}: up to date ({} samples)\n", o.out, o.samples)
                } else {
                    format!("{}: {} samples\n", o.out, o.samples)
                };
                for (k, v) in &o.splits {
                    s += &format!("  split {k:10} {v:8} samples\n");
                }
                for (k, v) in &o.dropped {
                    s += &format!("  dropped {k:16} {v:8}\n");
                }
                for sh in &o.shards {
                    s += &format!("  {} ({} samples)\n", sh.path, sh.samples);
                }
                print_out(&s)?;
            }
            Ok(exit::OK)
        }
        Command::EvaluateOdometry(a) => evaluate_odometry(a),
        Command::Release {
            dataset,
            version,
            out,
            previous,
            license,
            license_file,
            name,
            json,
        } => {
            let o = release::release(&release::ReleaseRequest {
                dataset,
                version,
                out,
                previous,
                license,
                license_file,
                name,
            })?;
            if json {
                print_out(&(serde_json::to_string_pretty(&o)? + "\n"))?;
            } else {
                print_out(&format!(
                    "{}: {} {} released: {} files, {} bytes, {} samples; sha256 of SHA256SUMS {}\n",
                    o.path, o.name, o.version, o.files, o.bytes, o.samples, o.sums_sha256
                ))?;
            }
            Ok(exit::OK)
        }
        Command::Verify { path, json } => {
            let r = release::verify::verify(&path);
            if json {
                print_out(&(serde_json::to_string_pretty(&r)? + "\n"))?;
            } else if r.ok {
                print_out(&format!(
                    "{}: OK ({}: {} files, {} bytes hashed; {} shards, {} samples re-read)\n",
                    r.path, r.kind, r.files, r.bytes, r.shards, r.samples
                ))?;
            } else {
                let mut s = format!("{}: {} problem(s)\n", r.path, r.problems.len());
                for p in &r.problems {
                    s += &format!(
                        "  {}{}: {}\n",
                        p.file,
                        p.sample
                            .as_ref()
                            .map(|k| format!(" (sample {k})"))
                            .unwrap_or_default(),
                        p.detail
                    );
                }
                eprint!("{s}");
            }
            Ok(if r.ok { exit::OK } else { exit::ERROR })
        }
        Command::Lidar {
            input,
            out,
            topic,
            raw_payloads,
            calibration,
            cut_angle,
            stamp,
            min_range,
            max_range,
            columns,
            fov,
            mounting_yaw,
            format,
            limit,
            force,
            json,
        } => {
            let req = lidar::LidarRequest {
                input: input.clone(),
                out: out.clone(),
                topic,
                raw_payloads,
                calibration,
                cut_angle_deg: cut_angle,
                stamp_at: match stamp {
                    StampArg::Start => ugv_algo::lidar::StampAt::Start,
                    StampArg::Middle => ugv_algo::lidar::StampAt::Middle,
                    StampArg::End => ugv_algo::lidar::StampAt::End,
                },
                min_range_m: min_range,
                max_range_m: max_range,
                columns,
                half_fov_deg: fov / 2.0,
                mounting_yaw_deg: mounting_yaw,
                format,
                limit,
                force,
            };
            let o = lidar::export(&req)
                .with_context(|| format!("exporting {} into {}", input.display(), out.display()))?;
            if json {
                print_out(&(serde_json::to_string_pretty(&o)? + "\n"))?;
            } else {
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
                print_out(&s)?;
            }
            Ok(if o.lossy { exit::DATA_LOSS } else { exit::OK })
        }
        Command::Simulate {
            world,
            route,
            seconds,
            seed,
            out,
            format,
            lidar_pcap,
            bag_compression,
            mcap_compression,
            raw_images,
            camera_subsample,
            jpeg_quality,
            start,
            truth_seconds,
            odometry_only,
            force,
            json,
        } => {
            use ugv_formats::write::mcap::McapCompression;
            use ugv_formats::write::ros1bag::BagCompression;
            let mut opts = ugv_sim::SimOptions {
                world: match world {
                    WorldArg::Corridor => ugv_sim::world::WorldKind::Corridor,
                    WorldArg::Campus => ugv_sim::world::WorldKind::Campus,
                },
                route,
                seconds,
                seed,
                bag: (format != SimFormat::Mcap).then_some(match bag_compression {
                    BagCompressionArg::None => BagCompression::None,
                    BagCompressionArg::Lz4 => BagCompression::Lz4,
                    BagCompressionArg::Bz2 => BagCompression::Bz2,
                }),
                mcap: (format != SimFormat::Bag).then_some(match mcap_compression {
                    McapCompressionArg::None => McapCompression::None,
                    McapCompressionArg::Lz4 => McapCompression::Lz4,
                    McapCompressionArg::Zstd => McapCompression::Zstd,
                }),
                pcap: lidar_pcap,
                raw_image_hz: raw_images,
                truth_seconds,
                odometry_only,
                ..Default::default()
            };
            if !(1..=4).contains(&camera_subsample) {
                anyhow::bail!("--camera-subsample {camera_subsample}: expected 1, 2 or 4");
            }
            if !(1..=100).contains(&jpeg_quality) {
                anyhow::bail!("--jpeg-quality {jpeg_quality}: expected 1..=100");
            }
            opts.camera.subsample = camera_subsample;
            opts.camera.quality = jpeg_quality;
            if let Some(s) = start {
                if !(0.0..4.0e9).contains(&s) {
                    anyhow::bail!("--start {s}: expected Unix seconds between 1970 and 2096 (ROS1 time is 32-bit)");
                }
                opts.start_ns = (s * 1e9).round() as i64;
            }
            let bar = seconds_bar(!json, "simulate", seconds);
            let rep =
                simulate::simulate(&opts, &out, force, &|s| bar.set_position((s * 10.0) as u64))
                    .with_context(|| format!("simulating into {}", out.display()))?;
            bar.finish_and_clear();
            if json {
                print_out(&(serde_json::to_string_pretty(&rep)? + "\n"))?;
            } else {
                let s = &rep.summary;
                let mut t = format!(
                    "{} drive ({} route), {:.0} s, seed {}: {:.0} m driven, {} laps\n",
                    s.world, s.route, s.seconds, s.seed, s.distance_m, s.laps
                );
                for (topic, n) in &s.messages {
                    t += &format!("  {topic:32} {n:8} msgs\n");
                }
                t += &format!("  LiDAR: {} data packets, {} position packets; device clock {:+.3} s from host, {:+.1} ppm\n",
                    s.lidar_packets, s.position_packets, s.lidar_device_offset_s, s.lidar_drift_ppm);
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
                print_out(&t)?;
            }
            Ok(exit::OK)
        }
        Command::Demo {
            out,
            seed,
            seconds,
            json,
        } => {
            let bar = seconds_bar(!json, "demo", seconds);
            bar.set_style(
                ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {msg} {wide_bar} {percent}%",
                )
                .expect("valid template"),
            );
            let rep = demo::run(&demo::DemoRequest { out, seed, seconds }, &bar)?;
            bar.finish_and_clear();
            if json {
                print_out(&(serde_json::to_string_pretty(&rep)? + "\n"))?;
            } else {
                print_out(&demo::render(&rep))?;
            }
            Ok(exit::OK)
        }
        Command::Info { path, json, scan } => {
            if info::is_drive_store(&path) {
                return drive_info(&path, json);
            }
            let report =
                info::info(&path, scan).with_context(|| format!("reading {}", path.display()))?;
            if json {
                print_out(&(serde_json::to_string_pretty(&report)? + "\n"))?;
            } else {
                print_out(&info::render(&report))?;
            }
            Ok(if report.lossy {
                exit::DATA_LOSS
            } else {
                exit::OK
            })
        }
        Command::Ingest {
            inputs,
            out,
            pipeline,
            topics,
            force,
            json,
        } => {
            let config = match &pipeline {
                Some(p) => PipelineConfig::load(p)?,
                None => PipelineConfig::default(),
            };
            let bar = progress(!json, "ingest");
            let outcome = ingest::ingest(
                &ingest::IngestRequest {
                    inputs: &inputs,
                    out: &out,
                    config: &config.ingest,
                    topics: (!topics.is_empty()).then_some(topics.as_slice()),
                    force,
                },
                &bar,
            )
            .with_context(|| format!("ingesting into {}", out.display()))?;
            bar.finish_and_clear();
            let m = &outcome.manifest;
            if json {
                let summary = serde_json::json!({
                    "drive": outcome.dir.display().to_string(),
                    "lossy": m.lossy,
                    "inputs_hash": m.inputs_hash,
                    "sources": m.sources.iter().map(|s| serde_json::json!({
                        "path": s.path, "format": s.format, "messages": s.messages,
                        "damage": s.damage, "skipped": s.skipped,
                    })).collect::<Vec<_>>(),
                    "streams": m.streams.iter().map(|(name, s)| serde_json::json!({
                        "name": name, "topic": s.topic, "type": s.msg_type, "role": s.role,
                        "role_source": s.role_source, "count": s.count, "rows": s.rows,
                        "clock": s.clock, "decode_errors": s.decode_errors,
                    })).collect::<Vec<_>>(),
                    "problems": m.problems,
                });
                print_out(&(serde_json::to_string_pretty(&summary)? + "\n"))?;
            } else {
                let mut s = format!("drive store: {}\n", outcome.dir.display());
                // Columns as wide as their widest entry (names and topics of real logs run
                // long; fixed widths misaligned them).
                let width = |f: &dyn Fn(&str, &ugvdata::store::manifest::Stream) -> usize| {
                    m.streams.iter().map(|(n, st)| f(n, st)).max().unwrap_or(0)
                };
                let wn = width(&|n, _| n.chars().count());
                let wc = width(&|_, st| st.count.to_string().len());
                let wt = width(&|_, st| st.topic.chars().count());
                for (name, st) in &m.streams {
                    s += &format!(
                        "  {name:wn$}  {:>wc$} msgs  {:wt$}  role {} ({})\n",
                        st.count, st.topic, st.role, st.role_source
                    );
                }
                for t in &m.skipped_topics {
                    s += &format!("  skipped {} ({}): {}\n", t.topic, t.msg_type, t.reason);
                }
                for p in &m.problems {
                    s += &format!("  problem: {p}\n");
                }
                if m.lossy {
                    s += "damaged input: data was lost (intact data kept); exit 3\n";
                }
                print_out(&s)?;
            }
            Ok(if m.lossy { exit::DATA_LOSS } else { exit::OK })
        }
    }
}
