//! Shards of one split, rolled over by size, with the same samples under the same shard number
//! in every format written (`<split>-NNNNNN.tar`, `<split>-NNNNNN.parquet`, ...).
//!
//! A format is a [`ShardFormat`] (a name, a file extension, a writer per shard) listed in
//! [`FORMATS`]; adding one is a new file here plus one line in that list.

mod parquet;
mod webdataset;

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Serialize, Serializer};
use ugv_formats::write::tar::TarWriter;

use super::BuildError;

pub use parquet::ParquetRow;

/// One shard file format.
pub trait ShardFormat: Sync {
    /// The name users give (`--format`) and the manifest records for each shard.
    fn name(&self) -> &'static str;
    /// File extension of a shard, without the dot.
    fn extension(&self) -> &'static str;
    /// One line for `--help`.
    fn help(&self) -> &'static str;
    /// Whether its writer wants the sample's [`ParquetRow`] (raw pixels, costly to fill, so
    /// left empty when no format wants it); it gets it as `push`'s `row`.
    fn needs_row(&self) -> bool;
    /// Creates the shard file at `path` for samples of `split`.
    fn create(&self, path: &Path, split: &str) -> Result<Box<dyn ShardWriter>, BuildError>;
}

/// The writer of one open shard file.
pub trait ShardWriter: Send {
    /// Appends a sample; `row` is the sample's row when this format [`needs_row`], moved in
    /// (not copied) for the last such format. `rec.row` is empty by then.
    ///
    /// [`needs_row`]: ShardFormat::needs_row
    fn push(&mut self, rec: &SampleRecord, row: Option<ParquetRow>) -> Result<(), BuildError>;
    /// Completes the file; returns its size and sha256.
    fn finish(self: Box<Self>) -> Result<(u64, String), BuildError>;
}

/// Every shard format, in the order their files are written and listed in the manifest.
pub static FORMATS: &[&dyn ShardFormat] = &[&webdataset::Webdataset, &parquet::Parquet];

/// A set of shard formats (a bit per entry of [`FORMATS`]); never empty.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct FormatSet(u32);

impl FormatSet {
    /// Every format.
    pub fn all() -> Self {
        FormatSet((1u32 << FORMATS.len()) - 1)
    }

    /// The formats, in [`FORMATS`] order.
    pub fn iter(self) -> impl Iterator<Item = &'static dyn ShardFormat> {
        FORMATS
            .iter()
            .enumerate()
            .filter(move |(i, _)| self.0 & (1 << i) != 0)
            .map(|(_, f)| *f)
    }

    /// True when some format reads the Parquet row.
    pub fn needs_row(self) -> bool {
        self.iter().any(|f| f.needs_row())
    }

    /// `--format` values: format names, comma-separated, or `both` (WebDataset and Parquet, the
    /// name from before the set existed).
    pub fn parse(s: &str) -> Result<Self, String> {
        let mut bits = 0u32;
        for part in s.split(',').map(str::trim) {
            if part == "both" {
                bits |= Self::all().0;
                continue;
            }
            let Some(i) = FORMATS.iter().position(|f| f.name() == part) else {
                return Err(format!(
                    "unknown shard format `{part}` (expected {}, both, or a comma-separated list)",
                    FORMATS
                        .iter()
                        .map(|f| f.name())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            };
            bits |= 1 << i;
        }
        if bits == 0 {
            return Err("no shard format given".into());
        }
        Ok(FormatSet(bits))
    }

    /// `--help` text listing the formats.
    pub fn help() -> String {
        let names: Vec<String> = FORMATS
            .iter()
            .map(|f| format!("{} ({})", f.name(), f.help()))
            .collect();
        format!(
            "Shard formats, comma-separated: {}; `both` = all of them",
            names.join(", ")
        )
    }
}

impl fmt::Debug for FormatSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list()
            .entries(self.iter().map(|s| s.name()))
            .finish()
    }
}

/// One format serialises as its name and WebDataset + Parquet as `both`, as before the set existed:
/// the value is part of a dataset's inputs hash, so existing datasets stay up to date.
impl Serialize for FormatSet {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let names: Vec<&str> = self.iter().map(|f| f.name()).collect();
        // By name, not as "every format": a format added later must not change the hash of
        // a dataset built as `both`.
        if names == ["webdataset", "parquet"] {
            s.serialize_str("both")
        } else if let [one] = names[..] {
            s.serialize_str(one)
        } else {
            names.serialize(s)
        }
    }
}

pub use crate::dataset_manifest::ShardEntry;

/// Everything a sample contributes to a shard.
pub struct SampleRecord {
    /// Sample key (no dots).
    pub key: String,
    /// Files of the sample after the key: (extension, bytes), e.g. ("rgb.png", ...); the
    /// WebDataset members, and the measure by which shards roll over.
    pub members: Vec<(&'static str, Vec<u8>)>,
    /// The row of the Parquet shard (pixel columns empty unless a format needs the row).
    pub row: ParquetRow,
}

struct Open {
    n: usize,
    samples: usize,
    payload: u64,
    first_key: String,
    last_key: String,
    writers: Vec<(&'static dyn ShardFormat, Box<dyn ShardWriter>)>,
}

/// Writes the shards of one split.
pub struct SplitShards {
    dir: PathBuf,
    split: String,
    formats: FormatSet,
    target_bytes: u64,
    max_samples: usize,
    open: Option<Open>,
    next: usize,
    /// Finished shards.
    pub done: Vec<ShardEntry>,
}

impl SplitShards {
    /// Shards of `split` in `dir`; a shard is full at `target_bytes` of WebDataset payload (tar
    /// member size, whichever formats are written, so every format cuts at the same samples) or
    /// at `max_samples` (0 = no limit).
    pub fn new(
        dir: &Path,
        split: &str,
        formats: FormatSet,
        target_bytes: u64,
        max_samples: usize,
    ) -> Self {
        SplitShards {
            dir: dir.to_path_buf(),
            split: split.to_string(),
            formats,
            target_bytes,
            max_samples,
            open: None,
            next: 0,
            done: Vec::new(),
        }
    }

    /// Adds a sample, closing the current shard first when it is full.
    pub fn push(&mut self, mut rec: SampleRecord) -> Result<(), BuildError> {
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
            let mut writers = Vec::new();
            for f in self.formats.iter() {
                let path = self.dir.join(shard_name(&self.split, n, f.extension()));
                writers.push((f, f.create(&path, &self.split)?));
            }
            self.open = Some(Open {
                n,
                samples: 0,
                payload: 0,
                first_key: rec.key.clone(),
                last_key: String::new(),
                writers,
            });
        }
        let o = self.open.as_mut().expect("opened above");
        // The row holds the pixels: moved into the last format that wants it, copied only for
        // any before it.
        let mut row = Some(std::mem::take(&mut rec.row));
        let last = o.writers.iter().rposition(|(f, _)| f.needs_row());
        for (k, (f, w)) in o.writers.iter_mut().enumerate() {
            let r = match f.needs_row() {
                false => None,
                true if Some(k) == last => row.take(),
                true => row.clone(),
            };
            w.push(&rec, r)?;
        }
        o.payload += rec
            .members
            .iter()
            .map(|(_, b)| TarWriter::<Vec<u8>>::member_size(b.len()))
            .sum::<u64>();
        o.samples += 1;
        o.last_key = rec.key;
        Ok(())
    }

    /// Closes the open shard.
    pub fn close(&mut self) -> Result<(), BuildError> {
        let Some(o) = self.open.take() else {
            return Ok(());
        };
        for (f, w) in o.writers {
            let (bytes, sha256) = w.finish()?;
            self.done.push(ShardEntry {
                path: shard_name(&self.split, o.n, f.extension()),
                format: f.name().into(),
                split: self.split.clone(),
                samples: o.samples as u64,
                bytes,
                sha256,
                first_key: o.first_key.clone(),
                last_key: o.last_key.clone(),
            });
        }
        Ok(())
    }
}

fn shard_name(split: &str, n: usize, ext: &str) -> String {
    format!("{split}-{n:06}.{ext}")
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BuildError + '_ {
    move |source| BuildError::Io {
        path: path.to_path_buf(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_sets_parse_and_keep_their_old_names() {
        let both = FormatSet::parse("both").unwrap();
        assert_eq!(both, FormatSet::all());
        assert_eq!(FormatSet::parse("parquet,webdataset").unwrap(), both);
        assert_eq!(serde_json::to_value(both).unwrap(), "both");
        let wds = FormatSet::parse("webdataset").unwrap();
        assert_eq!(serde_json::to_value(wds).unwrap(), "webdataset");
        assert!(!wds.needs_row());
        assert!(FormatSet::parse("parquet").unwrap().needs_row());
        let names: Vec<_> = both.iter().map(|f| f.extension()).collect();
        assert_eq!(names, ["tar", "parquet"]);
        let e = FormatSet::parse("webdataset,tfrecord").unwrap_err();
        assert!(e.contains("unknown shard format `tfrecord`"), "{e}");
        assert!(e.contains("webdataset, parquet"), "{e}");
    }

    fn record(key: &str, bytes: usize) -> SampleRecord {
        SampleRecord {
            key: key.into(),
            members: vec![("json", vec![b'x'; bytes])],
            row: ParquetRow {
                key: key.into(),
                drive: "d".into(),
                ..ParquetRow::default()
            },
        }
    }

    #[test]
    fn every_format_cuts_at_the_same_samples() {
        let dir = tempfile::tempdir().unwrap();
        // 1536 bytes of payload per sample (header + 2 blocks): a 3000-byte target holds two.
        let mut s = SplitShards::new(dir.path(), "train", FormatSet::all(), 3000, 0);
        for i in 0..5 {
            s.push(record(&format!("d-{i:06}"), 1000)).unwrap();
        }
        s.close().unwrap();
        let got: Vec<_> = s
            .done
            .iter()
            .map(|e| {
                (
                    e.path.as_str(),
                    e.format.as_str(),
                    e.samples,
                    e.first_key.as_str(),
                )
            })
            .collect();
        assert_eq!(
            got,
            [
                ("train-000000.tar", "webdataset", 2, "d-000000"),
                ("train-000000.parquet", "parquet", 2, "d-000000"),
                ("train-000001.tar", "webdataset", 2, "d-000002"),
                ("train-000001.parquet", "parquet", 2, "d-000002"),
                ("train-000002.tar", "webdataset", 1, "d-000004"),
                ("train-000002.parquet", "parquet", 1, "d-000004"),
            ]
        );
        for e in &s.done {
            let meta = std::fs::metadata(dir.path().join(&e.path)).unwrap();
            assert_eq!(meta.len(), e.bytes, "{}", e.path);
        }
        // A tar shard of two 1000-byte members: 2 × (512 + 1024) + two end blocks.
        assert_eq!(s.done[0].bytes, 2 * 1536 + 1024);
    }

    #[test]
    fn a_parquet_only_set_writes_no_tar() {
        let dir = tempfile::tempdir().unwrap();
        let set = FormatSet::parse("parquet").unwrap();
        let mut s = SplitShards::new(dir.path(), "val", set, 1 << 30, 3);
        for i in 0..4 {
            s.push(record(&format!("d-{i:06}"), 10)).unwrap();
        }
        s.close().unwrap();
        let paths: Vec<_> = s.done.iter().map(|e| e.path.as_str()).collect();
        assert_eq!(paths, ["val-000000.parquet", "val-000001.parquet"]);
        assert!(!dir.path().join("val-000000.tar").exists());
        // The rows reached the Parquet writer (moved, not left behind in the record).
        use polars::prelude::*;
        let f = std::fs::File::open(dir.path().join("val-000000.parquet")).unwrap();
        let df = ParquetReader::new(f).finish().unwrap();
        let keys: Vec<_> = df
            .column("key")
            .unwrap()
            .str()
            .unwrap()
            .iter()
            .map(|k| k.unwrap())
            .collect();
        assert_eq!(keys, ["d-000000", "d-000001", "d-000002"]);
    }
}
