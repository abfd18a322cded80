//! `ugvdata demo`: the whole pipeline on built-in synthetic drives.

use std::path::PathBuf;

use indicatif::ProgressStyle;

use ugvdata::exit;
use ugvdata::stages::demo;

use super::term::{print_json, print_out, seconds_bar};

/// Arguments of `demo`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata demo\n  \
ugvdata demo --out /tmp/demo --seed 42\n  \
ugvdata demo --json | jq .steps\n\n\
Simulates a short corridor drive and a short campus drive (a new seed each run unless --seed), \
ingests them, decodes LiDAR range images, and runs each later stage as it exists; prints where \
every output lies.")]
pub struct DemoArgs {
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
}

/// Runs the demo into `a.out` and prints where every output lies.
pub fn run(a: DemoArgs) -> anyhow::Result<i32> {
    let bar = seconds_bar(!a.json, "demo", a.seconds);
    // The demo names its current step in the bar's message, so the style shows it.
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg} {wide_bar} {percent}%")
            .expect("valid template"),
    );
    let rep = demo::run(
        &demo::DemoRequest {
            out: a.out,
            seed: a.seed,
            seconds: a.seconds,
        },
        &bar,
    )?;
    bar.finish_and_clear();
    if a.json {
        print_json(&rep)?;
    } else {
        print_out(&demo::render(&rep))?;
    }
    Ok(exit::OK)
}
