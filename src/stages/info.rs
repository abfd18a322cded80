//! `ugvdata info`: what a log holds, like `rosbag info` / `mcap info`.
//!
//! Reads only the index or summary when the file has one; a full pass (to find gaps,
//! disorder and damage) runs when the file has no index or when asked for.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

use serde::Serialize;
use ugv_formats::Filter;

use super::ingest::stats::TimeStats;

/// One topic in the report.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Message type as written by the log.
    #[serde(rename = "type")]
    pub msg_type: String,
    /// Payload encoding.
    pub encoding: String,
    /// Messages.
    pub count: u64,
    /// First receive time (ns).
    pub first_ns: u64,
    /// Last receive time (ns).
    pub last_ns: u64,
    /// Mean rate over the topic's own time span.
    pub rate_hz: Option<f64>,
    /// Gaps longer than 3 periods (only after a full pass).
    pub gaps: Option<u64>,
    /// Messages earlier than their predecessor (only after a full pass).
    pub out_of_order: Option<u64>,
}

/// The whole report (`--json` prints it).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Info {
    /// The path given.
    pub path: String,
    /// Detected format.
    pub format: String,
    /// True when damage lost data.
    pub lossy: bool,
    /// True when counts came from the file's index or summary.
    pub indexed: bool,
    /// True when every record was read.
    pub scanned: bool,
    /// Files of the log.
    pub files: Vec<String>,
    /// Bytes on disk.
    pub size: u64,
    /// Earliest message time (ns), 0 when empty.
    pub start_ns: u64,
    /// Latest message time (ns), 0 when empty.
    pub end_ns: u64,
    /// end − start in seconds.
    pub duration_s: f64,
    /// Total messages.
    pub messages: u64,
    /// Chunk compressions and their counts.
    pub compression: BTreeMap<String, u64>,
    /// Per-topic figures, sorted by topic.
    pub topics: Vec<TopicInfo>,
    /// Problems found.
    pub problems: Vec<String>,
}

/// Builds the report. `full` forces a pass over every message.
pub fn info(path: &Path, full: bool) -> ugv_formats::Result<Info> {
    let mut r = ugv_formats::open(path)?;
    let summary = r.summary()?;
    let conns = r.connections().to_vec();
    let mut topics: Vec<TopicInfo> = conns
        .iter()
        .map(|c| {
            let s = summary.topics.get(&c.id).cloned().unwrap_or_default();
            TopicInfo {
                topic: c.topic.clone(),
                msg_type: c.msg_type.clone(),
                encoding: format!("{:?}", c.encoding).to_lowercase(),
                count: s.count,
                first_ns: s.first_ns,
                last_ns: s.last_ns,
                rate_hz: rate(s.count, s.first_ns, s.last_ns),
                gaps: None,
                out_of_order: None,
            }
        })
        .collect();
    let mut problems = Vec::new();
    problems.extend(r.warnings().iter().map(|w| format!("warning: {w}")));
    let mut lossy = false;
    let mut scanned = !summary.from_index;
    if full || !summary.from_index {
        let mut stats: Vec<TimeStats> = vec![TimeStats::default(); conns.len()];
        let report = r.read(&Filter::default(), &mut |m| {
            if let Some(s) = stats.get_mut(m.connection as usize) {
                s.push(m.log_time_ns as i64);
            }
            ControlFlow::Continue(())
        })?;
        scanned = true;
        lossy = report.lossy();
        problems.extend(report.damage.iter().map(|d| d.to_string()));
        problems.extend(report.repaired.iter().map(|d| format!("{d} (recovered)")));
        for (k, n) in &report.skipped {
            problems.push(format!("skipped {n} records: {k}"));
        }
        // What the index promised against what could be read (a bag whose index lists
        // messages in chunks that no longer frame).
        let promised: u64 = summary.topics.values().map(|t| t.count).sum();
        if lossy && promised > report.messages {
            problems.push(format!(
                "{promised} messages listed by the file's index, {} read: {} lost",
                report.messages,
                promised - report.messages
            ));
        }
        for (t, s) in topics.iter_mut().zip(stats) {
            let n = s.count();
            let f = s.finish();
            t.count = n;
            t.rate_hz = None;
            if let Some(range) = f.range {
                t.first_ns = range.first_ns as u64;
                t.last_ns = range.last_ns as u64;
            }
            if f.gap_count > 0 {
                problems.push(format!(
                    "{}: {} gaps longer than 3 periods",
                    t.topic, f.gap_count
                ));
            }
            if f.out_of_order > 0 {
                problems.push(format!(
                    "{}: {} messages out of time order",
                    t.topic, f.out_of_order
                ));
            }
            t.rate_hz = rate(t.count, t.first_ns, t.last_ns);
            t.gaps = Some(f.gap_count);
            t.out_of_order = Some(f.out_of_order);
        }
    }
    topics.sort_by(|a, b| a.topic.cmp(&b.topic).then(a.msg_type.cmp(&b.msg_type)));
    let with_msgs = topics.iter().filter(|t| t.count > 0);
    let start_ns = with_msgs.clone().map(|t| t.first_ns).min().unwrap_or(0);
    let end_ns = with_msgs.map(|t| t.last_ns).max().unwrap_or(0);
    let files: Vec<String> = r.paths().iter().map(|p| p.display().to_string()).collect();
    let size = r
        .paths()
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum();
    Ok(Info {
        path: path.display().to_string(),
        format: r.format().name().into(),
        lossy,
        indexed: summary.from_index,
        scanned,
        files,
        size,
        start_ns,
        end_ns,
        duration_s: (end_ns.saturating_sub(start_ns)) as f64 * 1e-9,
        messages: topics.iter().map(|t| t.count).sum(),
        compression: summary.compression,
        topics,
        problems,
    })
}

fn rate(count: u64, first: u64, last: u64) -> Option<f64> {
    (count > 1 && last > first).then(|| (count - 1) as f64 / ((last - first) as f64 * 1e-9))
}

/// Human-readable rendering, aligned like `rosbag info`.
pub fn render(i: &Info) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "path:        {}", i.path);
    let _ = writeln!(
        s,
        "format:      {}{}",
        i.format,
        if i.indexed {
            " (indexed)"
        } else {
            // Not "no index": a ROS1 bag whose index the chunks contradict is scanned too.
            " (scanned, not read from an index)"
        }
    );
    if i.files.len() > 1 {
        let _ = writeln!(s, "files:       {}", i.files.len());
    }
    let _ = writeln!(s, "size:        {}", human_bytes(i.size));
    let _ = writeln!(s, "duration:    {:.3} s", i.duration_s);
    let _ = writeln!(s, "start:       {}", fmt_time(i.start_ns));
    let _ = writeln!(s, "end:         {}", fmt_time(i.end_ns));
    let _ = writeln!(s, "messages:    {}", i.messages);
    if !i.compression.is_empty() {
        let c: Vec<String> = i
            .compression
            .iter()
            .map(|(k, n)| format!("{k} [{n} chunks]"))
            .collect();
        let _ = writeln!(s, "compression: {}", c.join(", "));
    }
    let tw = i
        .topics
        .iter()
        .map(|t| t.topic.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let yw = i
        .topics
        .iter()
        .map(|t| t.msg_type.len())
        .max()
        .unwrap_or(4)
        .max(4);
    let _ = writeln!(s, "topics:");
    for t in &i.topics {
        let rate = t
            .rate_hz
            .map(|r| format!("{r:9.2} Hz"))
            .unwrap_or_else(|| "        -   ".into());
        let _ = writeln!(
            s,
            "  {:tw$}  {:yw$}  {:>9} msgs  {rate}",
            t.topic, t.msg_type, t.count
        );
    }
    if i.problems.is_empty() {
        let _ = writeln!(
            s,
            "problems:    none found{}",
            if i.scanned {
                ""
            } else {
                " (index only; --scan reads every message)"
            }
        );
    } else {
        let _ = writeln!(s, "problems:");
        for p in &i.problems {
            let _ = writeln!(s, "  - {p}");
        }
    }
    s
}

fn human_bytes(n: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u < units.len() - 1 {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{n} B")
    } else {
        format!("{v:.1} {} ({n} B)", units[u])
    }
}

/// ns since epoch → `1673400471.837873222`.
fn fmt_time(ns: u64) -> String {
    format!("{}.{:09} s", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// The figures of a drive store's manifest, for `info <drive-dir>`.
pub fn is_drive_store(path: &Path) -> bool {
    path.join("drive.json").is_file()
}
