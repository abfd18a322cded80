//! `ugvdata info`: summarise a log, a rosbag2 directory or a drive store.

use std::path::{Path, PathBuf};

use anyhow::Context;

use ugvdata::exit;
use ugvdata::stages::info;
use ugvdata::store::manifest::DriveManifest;
use ugvdata::store::reader::{find_input, Found};

use super::term::{print_json, print_out};

/// Arguments of `info`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata info drive.bag\n  \
ugvdata info rosbag2_dir/ --json | jq '.topics[] | {topic, count}'\n  \
ugvdata info capture.pcap --scan        # read every record: gaps, disorder, damage\n\n\
Indexed files (bags with an index, MCAP with a summary) are summarised from the index alone; \
files without one are scanned. Exit 3 when damage was found.")]
pub struct InfoArgs {
    /// A log file, a rosbag2 directory or its metadata.yaml, or a drive store.
    path: PathBuf,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
    /// Read every message (finds gaps, out-of-order times and damage) even when an index exists.
    #[arg(long)]
    scan: bool,
}

/// Summarises the log at `a.path`; exit 3 when the scan found damage.
pub fn run(a: InfoArgs) -> anyhow::Result<i32> {
    if info::is_drive_store(&a.path) {
        return drive_info(&a.path, a.json);
    }
    let report =
        info::info(&a.path, a.scan).with_context(|| format!("reading {}", a.path.display()))?;
    if a.json {
        print_json(&report)?;
    } else {
        print_out(&info::render(&report))?;
    }
    Ok(if report.lossy {
        exit::DATA_LOSS
    } else {
        exit::OK
    })
}

/// `info` on a drive store: the manifest's streams.
fn drive_info(dir: &Path, json: bool) -> anyhow::Result<i32> {
    let p = dir.join("drive.json");
    let text = fs_err::read_to_string(&p)?;
    let m: DriveManifest = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a drive manifest", p.display()))?;
    if json {
        print_json(&m)?;
    } else {
        print_out(&render_drive(dir, &m))?;
    }
    Ok(if m.lossy { exit::DATA_LOSS } else { exit::OK })
}

/// Where a referenced input is now, as the store finds it (relative to the store first),
/// or why it is not found.
fn where_now(
    dir: &Path,
    f: &ugvdata::store::manifest::SourceFile,
    loc: &ugvdata::store::manifest::FileLocation,
) -> String {
    match find_input(dir, f, loc) {
        Found::At(p) => p.display().to_string(),
        Found::Changed { path, size } => format!(
            "{} — CHANGED: {size} bytes, {} at ingest",
            path.display(),
            f.size
        ),
        Found::Missing { tried } => format!(
            "{} — MISSING (not at {} nor {}): put it back or ingest again",
            f.name,
            tried[0].display(),
            tried[1].display()
        ),
    }
}

/// The text form of a drive store's manifest.
fn render_drive(dir: &Path, m: &DriveManifest) -> String {
    let mut s = format!(
        "drive store: {}\ninputs hash: {}\n",
        dir.display(),
        m.inputs_hash
    );
    for src in &m.sources {
        s += &format!(
            "source:      {} ({}, {} messages)\n",
            src.path,
            src.format.name(),
            src.messages
        );
        for f in &src.files {
            if let Some(loc) = &f.location {
                s += &format!(
                    "             payloads read from {}\n",
                    where_now(dir, f, loc)
                );
            }
        }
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
    s
}
