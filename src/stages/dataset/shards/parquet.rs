//! Parquet shards: the sample's labels, times and raw pixels as columns, zstd level 1, in row
//! groups of [`PARQUET_GROUP_ROWS`] so memory stays bounded.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use polars::prelude::*;

use super::{io, SampleRecord, ShardFormat, ShardWriter};
use crate::hash::{HashHandle, HashingWriter};
use crate::stages::dataset::BuildError;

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

/// Rows per Parquet row group: ~7 MB of pixels and ranges at 160×120, bounded memory.
const PARQUET_GROUP_ROWS: usize = 64;

/// The Parquet format.
pub struct Parquet;

impl ShardFormat for Parquet {
    fn name(&self) -> &'static str {
        "parquet"
    }

    fn extension(&self) -> &'static str {
        "parquet"
    }

    fn help(&self) -> &'static str {
        "one row per sample with raw rgb and range columns"
    }

    fn needs_row(&self) -> bool {
        true
    }

    fn create(&self, path: &Path, split: &str) -> Result<Box<dyn ShardWriter>, BuildError> {
        // The file is created at the first row group, as before shards were sinks.
        Ok(Box::new(ParquetShard {
            path: path.to_path_buf(),
            split: split.to_string(),
            rows: Vec::new(),
            writer: None,
        }))
    }
}

type PqWriter = BatchedWriter<HashingWriter<BufWriter<File>>>;

struct ParquetShard {
    path: PathBuf,
    split: String,
    rows: Vec<ParquetRow>,
    writer: Option<(PqWriter, HashHandle)>,
}

fn pe(path: &Path) -> impl Fn(PolarsError) -> BuildError + '_ {
    move |e| BuildError::Parquet {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

impl ParquetShard {
    fn flush_rows(&mut self) -> Result<(), BuildError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let df = frame(&self.rows, &self.split).map_err(pe(&self.path))?;
        self.rows.clear();
        let writer = match &mut self.writer {
            Some((w, _)) => w,
            None => {
                let f = File::create(&self.path).map_err(io(&self.path))?;
                let (w, h) = HashingWriter::new(BufWriter::with_capacity(1 << 20, f));
                // Level 1: pixels and ranges barely compress further at higher levels, and
                // this runs on the writing thread.
                let writer = ParquetWriter::new(w)
                    .with_compression(ParquetCompression::Zstd(
                        polars_parquet::write::ZstdLevel::try_new(1).ok(),
                    ))
                    .set_parallel(false)
                    .batched(df.schema())
                    .map_err(pe(&self.path))?;
                &mut self.writer.insert((writer, h)).0
            }
        };
        writer.write_batch(&df).map_err(pe(&self.path))
    }
}

impl ShardWriter for ParquetShard {
    fn push(&mut self, _rec: &SampleRecord, row: Option<ParquetRow>) -> Result<(), BuildError> {
        self.rows
            .push(row.expect("the roller hands the row to every format that needs it"));
        if self.rows.len() >= PARQUET_GROUP_ROWS {
            self.flush_rows()?;
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(u64, String), BuildError> {
        self.flush_rows()?;
        let (w, h) = self
            .writer
            .take()
            .expect("a shard holds at least one sample");
        w.finish().map_err(pe(&self.path))?;
        drop(w);
        Ok(h.finish())
    }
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
