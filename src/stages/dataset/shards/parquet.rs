//! Shard writers: WebDataset tar and Parquet shards of one split, rolled over by size, with
//! the same samples in `<split>-NNNNNN.tar` and `<split>-NNNNNN.parquet`.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use polars::prelude::*;
use serde::Serialize;
use ugv_formats::write::tar::TarWriter;

use super::BuildError;
use crate::hash::{HashHandle, HashingWriter};

/// Which shard formats to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum OutFormat {
    /// WebDataset tar shards.
    Webdataset,
    /// Parquet shards.
    Parquet,
    /// Both, with the same samples per shard number.
    Both,
}

/// A finished shard file, as the manifest lists it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ShardEntry {
    /// File name, relative to the dataset directory.
    pub path: String,
    /// `webdataset` or `parquet`.
    pub format: &'static str,
    /// Split.
    pub split: String,
    /// Samples in the shard.
    pub samples: usize,
    /// File size.
    pub bytes: u64,
    /// sha256 of the file.
    pub sha256: String,
    /// First and last sample key.
    pub first_key: String,
    /// Last sample key.
    pub last_key: String,
}

/// Everything a sample contributes to a shard.
pub struct SampleRecord {
    /// Sample key (no dots).
    pub key: String,
    /// Tar members after the key: (extension, bytes), e.g. ("rgb.png", ...).
    pub members: Vec<(&'static str, Vec<u8>)>,
    /// The row of the Parquet shard.
    pub row: ParquetRow,
}

/// One Parquet row.
#[derive(Debug, Clone, Default)]
pub struct ParquetRow {
    /// Sample key.
    pub key: String,
    /// Drive name.
    pub drive: String,
    /// Route tag.
    pub route: Option<String>,
    /// LiDAR scan time, ns.
    pub lidar_time_ns: Option<i64>,
    /// Scan number within the drive.
    pub lidar_scan: Option<i64>,
    /// Camera frame time, ns.
    pub camera_time_ns: Option<i64>,
    /// Camera frame row in the drive's camera table.
    pub camera_frame: Option<i64>,
    /// Camera time − LiDAR time, ns.
    pub skew_ns: Option<i64>,
    /// Steering in [-100, 100].
    pub steering: Option<f64>,
    /// left / straight / right.
    pub steering_class: Option<String>,
    /// Environment class name.
    pub class: Option<String>,
    /// Its index in the configured classes.
    pub class_index: Option<i64>,
    /// Per-epoch corruption names (training samples; empty elsewhere).
    pub corruption: Vec<String>,
    /// RGB8 pixels, height × width × 3.
    pub rgb: Option<Vec<u8>>,
    /// Range image, float32 little endian, channels × rows × columns.
    pub range: Option<Vec<u8>>,
}

struct Open {
    n: usize,
    samples: usize,
    payload: u64,
    first_key: String,
    last_key: String,
    tar: Option<(TarSink, HashHandle, PathBuf)>,
    rows: Vec<ParquetRow>,
    pq: Option<(PqWriter, HashHandle, PathBuf)>,
}

type TarSink = TarWriter<HashingWriter<BufWriter<File>>>;
type PqWriter = BatchedWriter<HashingWriter<BufWriter<File>>>;

/// Rows per Parquet row group: ~7 MB of pixels and ranges at 160×120, bounded memory.
const PARQUET_GROUP_ROWS: usize = 64;

/// Writes the shards of one split.
pub struct SplitShards {
    dir: PathBuf,
    split: String,
    format: OutFormat,
    target_bytes: u64,
    max_samples: usize,
    open: Option<Open>,
    next: usize,
    /// Finished shards.
    pub done: Vec<ShardEntry>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BuildError + '_ {
    move |source| BuildError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl SplitShards {
    /// Shards of `split` in `dir`.
    pub fn new(
        dir: &Path,
        split: &str,
        format: OutFormat,
        target_bytes: u64,
        max_samples: usize,
    ) -> Self {
        SplitShards {
            dir: dir.to_path_buf(),
            split: split.to_string(),
            format,
            target_bytes,
            max_samples,
            open: None,
            next: 0,
            done: Vec::new(),
        }
    }

    fn name(&self, n: usize, ext: &str) -> String {
        shard_name(&self.split, n, ext)
    }

    /// Adds a sample, closing the current shard first when it is full.
    pub fn push(&mut self, rec: SampleRecord) -> Result<(), BuildError> {
        if let Some(o) = &self.open {
            if o.payload >= self.target_bytes
                || (self.max_samples > 0 && o.samples >= self.max_samples)
            {
                self.close()?;
            }
        }
        if self.open.is_none() {
            let n = self.next;
            self.next += 1;
            let tar = if self.format != OutFormat::Parquet {
                let path = self.dir.join(self.name(n, "tar"));
                let f = File::create(&path).map_err(io(&path))?;
                let (w, h) = HashingWriter::new(BufWriter::with_capacity(1 << 20, f));
                Some((TarWriter::new(w), h, path))
            } else {
                None
            };
            self.open = Some(Open {
                n,
                samples: 0,
                payload: 0,
                first_key: rec.key.clone(),
                last_key: String::new(),
                tar,
                rows: Vec::new(),
                pq: None,
            });
        }
        let o = self.open.as_mut().expect("opened above");
        for (ext, bytes) in &rec.members {
            o.payload += TarWriter::<Vec<u8>>::member_size(bytes.len());
            if let Some((t, _, path)) = o.tar.as_mut() {
                t.append(&format!("{}.{ext}", rec.key), bytes)
                    .map_err(io(path))?;
            }
        }
        o.samples += 1;
        o.last_key = rec.key;
        if self.format != OutFormat::Webdataset {
            o.rows.push(rec.row);
            if o.rows.len() >= PARQUET_GROUP_ROWS {
                let path = self.dir.join(shard_name(&self.split, o.n, "parquet"));
                flush_rows(o, &path, &self.split)?;
            }
        }
        Ok(())
    }

    /// Closes the open shard.
    pub fn close(&mut self) -> Result<(), BuildError> {
        let Some(mut o) = self.open.take() else {
            return Ok(());
        };
        if let Some((t, h, path)) = o.tar.take() {
            t.finish().map_err(io(&path))?;
            let (bytes, sha256) = h.finish();
            self.done.push(ShardEntry {
                path: self.name(o.n, "tar"),
                format: "webdataset",
                split: self.split.clone(),
                samples: o.samples,
                bytes,
                sha256,
                first_key: o.first_key.clone(),
                last_key: o.last_key.clone(),
            });
        }
        if self.format != OutFormat::Webdataset {
            let path = self.dir.join(self.name(o.n, "parquet"));
            flush_rows(&mut o, &path, &self.split)?;
            let (w, h, _) = o.pq.take().expect("a shard holds at least one sample");
            w.finish().map_err(|e| BuildError::Parquet {
                path: path.clone(),
                detail: e.to_string(),
            })?;
            drop(w);
            let (bytes, sha256) = h.finish();
            self.done.push(ShardEntry {
                path: self.name(o.n, "parquet"),
                format: "parquet",
                split: self.split.clone(),
                samples: o.samples,
                bytes,
                sha256,
                first_key: o.first_key,
                last_key: o.last_key,
            });
        }
        Ok(())
    }
}

fn shard_name(split: &str, n: usize, ext: &str) -> String {
    format!("{split}-{n:06}.{ext}")
}

fn flush_rows(o: &mut Open, path: &Path, split: &str) -> Result<(), BuildError> {
    if o.rows.is_empty() {
        return Ok(());
    }
    let pe = |e: PolarsError| BuildError::Parquet {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let df = frame(&o.rows, split).map_err(pe)?;
    o.rows.clear();
    if o.pq.is_none() {
        let f = File::create(path).map_err(io(path))?;
        let (w, h) = HashingWriter::new(BufWriter::with_capacity(1 << 20, f));
        // Level 1: pixels and ranges barely compress further at higher levels, and this runs
        // on the writing thread.
        let writer = ParquetWriter::new(w)
            .with_compression(ParquetCompression::Zstd(
                polars_parquet::write::ZstdLevel::try_new(1).ok(),
            ))
            .set_parallel(false)
            .batched(df.schema())
            .map_err(pe)?;
        o.pq = Some((writer, h, path.to_path_buf()));
    }
    o.pq.as_mut()
        .expect("created above")
        .0
        .write_batch(&df)
        .map_err(pe)?;
    Ok(())
}

/// The Parquet columns of a batch of rows (names and types: docs/dataset.md).
fn frame(rows: &[ParquetRow], split: &str) -> PolarsResult<DataFrame> {
    let s = |n: &str, v: Vec<Option<String>>| Column::new(n.into(), v);
    let i = |n: &str, v: Vec<Option<i64>>| Column::new(n.into(), v);
    let corruption: Vec<Series> = rows
        .iter()
        .map(|r| Series::new("".into(), r.corruption.clone()))
        .collect();
    let bin = |n: &str, v: Vec<Option<&[u8]>>| Column::new(n.into(), v);
    DataFrame::new(
        rows.len(),
        vec![
            Column::new(
                "key".into(),
                rows.iter().map(|r| r.key.clone()).collect::<Vec<_>>(),
            ),
            Column::new(
                "drive".into(),
                rows.iter().map(|r| r.drive.clone()).collect::<Vec<_>>(),
            ),
            s("route", rows.iter().map(|r| r.route.clone()).collect()),
            Column::new("split".into(), vec![split.to_string(); rows.len()]),
            i(
                "lidar_time_ns",
                rows.iter().map(|r| r.lidar_time_ns).collect(),
            ),
            i("lidar_scan", rows.iter().map(|r| r.lidar_scan).collect()),
            i(
                "camera_time_ns",
                rows.iter().map(|r| r.camera_time_ns).collect(),
            ),
            i(
                "camera_frame",
                rows.iter().map(|r| r.camera_frame).collect(),
            ),
            i("skew_ns", rows.iter().map(|r| r.skew_ns).collect()),
            Column::new(
                "steering".into(),
                rows.iter().map(|r| r.steering).collect::<Vec<_>>(),
            ),
            s(
                "steering_class",
                rows.iter().map(|r| r.steering_class.clone()).collect(),
            ),
            s("class", rows.iter().map(|r| r.class.clone()).collect()),
            i("class_index", rows.iter().map(|r| r.class_index).collect()),
            Series::new("corruption".into(), corruption).into_column(),
            bin("rgb", rows.iter().map(|r| r.rgb.as_deref()).collect()),
            bin("range", rows.iter().map(|r| r.range.as_deref()).collect()),
        ],
    )
}
