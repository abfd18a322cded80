//! The subcommands: one module each, owning its arguments, its stage request and its output.

use clap::Subcommand;

mod classify;
mod dataset;
mod demo;
mod info;
mod ingest;
mod lidar;
mod odometry;
mod release;
mod scale;
mod simulate;
mod steering;
mod term;
mod verify;

/// The subcommands, in the order `ugvdata --help` lists them.
#[derive(Subcommand)]
pub enum Command {
    /// Show what a log holds: format, duration, compression, per-topic counts, times and rates.
    Info(info::InfoArgs),
    /// Read the raw logs of one drive into a normalised, indexed drive store.
    Ingest(ingest::IngestArgs),
    /// Build a training dataset from drive stores: aligned, labelled, normalised WebDataset/Parquet shards.
    #[command(name = "build-dataset")]
    BuildDataset(dataset::DatasetArgs),
    /// Score odometry and fusion against ground truth: replay the EKF over drives, or compare two trajectory files.
    #[command(name = "evaluate-odometry")]
    EvaluateOdometry(odometry::OdoArgs),
    /// Run trained steering networks over a dataset: both sensors, camera failed, LiDAR failed.
    #[command(name = "evaluate-steering")]
    EvaluateSteering(steering::SteeringArgs),
    /// Classify drives' camera frames into environment classes with a scene model (predictions CSV).
    Classify(classify::ClassifyArgs),
    /// Publish a built dataset as a versioned, checksummed, documented release (staged, verified, then renamed).
    Release(release::ReleaseArgs),
    /// Check a release (or a dataset directory) byte for byte: SHA256SUMS, manifest, every shard re-read.
    Verify(verify::VerifyArgs),
    /// Simulate a drive (corridor or campus world) in real log formats: bag, MCAP, pcap, TUM.
    Simulate(simulate::SimulateArgs),
    /// Run the whole pipeline on built-in synthetic drives: the first thing to try.
    Demo(demo::DemoArgs),
    /// Decode Velodyne packets into scans, points and range images, to look at what a dataset will contain.
    Lidar(lidar::LidarArgs),
    /// Split a pipeline over many drives into work units for Ray, Slurm or Kubernetes (PLAN.json).
    Plan(scale::PlanArgs),
    /// Run one work unit of a plan (skipped when already done with the same inputs).
    #[command(name = "run-unit")]
    RunUnit(scale::RunUnitArgs),
}

/// Runs one command; the result is the process exit code (see `ugvdata::exit`).
pub fn run(cmd: Command) -> anyhow::Result<i32> {
    match cmd {
        Command::Info(a) => info::run(a),
        Command::Ingest(a) => ingest::run(a),
        Command::BuildDataset(a) => dataset::run(a),
        Command::EvaluateOdometry(a) => odometry::run(a),
        Command::EvaluateSteering(a) => steering::run(a),
        Command::Classify(a) => classify::run(a),
        Command::Release(a) => release::run(a),
        Command::Verify(a) => verify::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Lidar(a) => lidar::run(a),
        Command::Plan(a) => scale::run_plan(a),
        Command::RunUnit(a) => scale::run_unit(a),
    }
}
