//! `ugvdata ingest`: read one drive's raw logs into a drive store.

use std::path::PathBuf;

use anyhow::Context;

use ugvdata::config::PipelineConfig;
use ugvdata::exit;
use ugvdata::stages::ingest;
use ugvdata::store::manifest::{DriveManifest, Stream};

use super::term::{print_json, print_out, progress};

/// Arguments of `ingest`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata ingest drive.bag --out drives/d1\n  \
ugvdata ingest drive.bag velodyne.pcap --pipeline pipelines/corridor-steering.toml --out drives/d1\n  \
ugvdata ingest rosbag2_dir/ --out drives/d2 --json\n  \
ugvdata ingest drive.bag --out drives/d1-copy --copy-payloads\n\n\
Payloads stored as is in the inputs (camera frames, LiDAR packets and point clouds in \
uncompressed bag or MCAP chunks, pcap packets) are referenced, not copied: later stages read \
them from the inputs, which must stay where they are and unchanged (a moved or changed input \
is reported when it is read). --copy-payloads makes a store that needs no input. \
Without --pipeline, roles (camera, lidar, steering, wheel_odom, ...) are guessed from message \
types and topic names and reported. The store is written to a temporary directory and renamed \
into place when complete. Exit 3 when damaged input lost data (everything intact is kept).")]
pub struct IngestArgs {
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
    /// Copy every payload into the store instead of referencing the inputs' bytes (a store
    /// that stays readable when the inputs move or go).
    #[arg(long)]
    copy_payloads: bool,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Ingests `a.inputs` into `a.out`; exit 3 when damaged input lost data.
pub fn run(a: IngestArgs) -> anyhow::Result<i32> {
    let config = match &a.pipeline {
        Some(p) => PipelineConfig::load(p)?,
        None => PipelineConfig::default(),
    };
    let bar = progress(!a.json, "ingest");
    let outcome = ingest::ingest(
        &ingest::IngestRequest {
            inputs: &a.inputs,
            out: &a.out,
            config: &config.ingest,
            topics: (!a.topics.is_empty()).then_some(a.topics.as_slice()),
            force: a.force,
            copy_payloads: a.copy_payloads,
        },
        &bar,
    )
    .with_context(|| format!("ingesting into {}", a.out.display()))?;
    bar.finish_and_clear();
    let m = &outcome.manifest;
    if a.json {
        print_json(&summary_json(&outcome.dir, m))?;
    } else {
        print_out(&render(&outcome.dir, m))?;
    }
    Ok(if m.lossy { exit::DATA_LOSS } else { exit::OK })
}

/// The `--json` summary: the manifest's sources and streams, without per-stream detail.
pub(super) fn summary_json(dir: &std::path::Path, m: &DriveManifest) -> serde_json::Value {
    serde_json::json!({
        "drive": dir.display().to_string(),
        "lossy": m.lossy,
        "inputs_hash": m.inputs_hash,
        "payloads": m.payloads,
        "sources": m.sources.iter().map(|s| serde_json::json!({
            "path": s.path, "format": s.format, "messages": s.messages,
            "damage": s.damage, "skipped": s.skipped,
            "referenced": s.files.iter().any(|f| f.location.is_some()),
        })).collect::<Vec<_>>(),
        "streams": m.streams.iter().map(|(name, s)| serde_json::json!({
            "name": name, "topic": s.topic, "type": s.msg_type, "role": s.role,
            "role_source": s.role_source, "count": s.count, "rows": s.rows,
            "clock": s.clock, "decode_errors": s.decode_errors,
        })).collect::<Vec<_>>(),
        "problems": m.problems,
    })
}

/// The text summary: one aligned line per stream, then skipped topics and problems.
pub(super) fn render(dir: &std::path::Path, m: &DriveManifest) -> String {
    let mut s = format!("drive store: {}\n", dir.display());
    // Columns as wide as their widest entry (names and topics of real logs run
    // long; fixed widths misaligned them).
    let width = |f: &dyn Fn(&str, &Stream) -> usize| {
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
    let referenced: Vec<&str> = m
        .sources
        .iter()
        .filter(|src| src.files.iter().any(|f| f.location.is_some()))
        .map(|src| src.path.as_str())
        .collect();
    if !referenced.is_empty() {
        s += &format!(
            "  payloads read from the inputs, not copied: {} (keep them in place, or ingest with --copy-payloads)\n",
            referenced.join(", ")
        );
    }
    for p in &m.problems {
        s += &format!("  problem: {p}\n");
    }
    if m.lossy {
        s += "damaged input: data was lost (intact data kept); exit 3\n";
    }
    s
}
