//! The `ugvdata` command line: arguments → a stage call → an exit code.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use ugvdata::config::PipelineConfig;
use ugvdata::exit;
use ugvdata::stages::{info, ingest, lidar};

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
    after_help = "Examples:\n  ugvdata info drive.bag\n  ugvdata ingest drive.bag velodyne.pcap --out drives/d1\n\nRun `ugvdata <command> --help` for each command's options."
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
        /// Replace an existing drive directory.
        #[arg(long)]
        force: bool,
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
        /// Replace an existing output directory.
        #[arg(long)]
        force: bool,
        /// Print a machine-readable JSON summary.
        #[arg(long)]
        json: bool,
    },
}

/// Scan time stamp choice.
#[derive(Clone, Copy, clap::ValueEnum)]
enum StampArg {
    Start,
    Middle,
    End,
}

fn main() -> ExitCode {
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
                for (name, st) in &m.streams {
                    s += &format!(
                        "  {name:24} {:8} msgs  {:<40} role {} ({})\n",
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
