//! Reading a drive store back: its manifest, its tables (whole or in row slices, so long
//! streams stay out of memory) and its blobs.

use std::path::{Path, PathBuf};

use polars::prelude::*;

use crate::store::blob::{BlobError, BlobReader, BlobRef};
use crate::store::manifest::{DriveManifest, Stream, DRIVE_SCHEMA};

/// Why a drive store could not be read.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// A file of the store could not be read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// `drive.json` is not a drive manifest this version reads.
    #[error("{path}: not a ugvdata drive manifest: {detail}")]
    Manifest { path: PathBuf, detail: String },
    /// A table is missing a column or has the wrong type.
    #[error("{path}: {detail}")]
    Table { path: PathBuf, detail: String },
    /// A blob file is damaged.
    #[error(transparent)]
    Blob(#[from] BlobError),
}

/// An opened drive store.
#[derive(Debug, Clone)]
pub struct Drive {
    /// The drive directory.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: DriveManifest,
}

impl Drive {
    /// Opens `dir/drive.json`.
    pub fn open(dir: &Path) -> Result<Self, StoreError> {
        let path = dir.join("drive.json");
        let text = std::fs::read_to_string(&path).map_err(|source| StoreError::Io {
            path: path.clone(),
            source,
        })?;
        let manifest: DriveManifest =
            serde_json::from_str(&text).map_err(|e| StoreError::Manifest {
                path: path.clone(),
                detail: e.to_string(),
            })?;
        if manifest.schema != DRIVE_SCHEMA {
            return Err(StoreError::Manifest {
                path,
                detail: format!("schema `{}`, expected `{DRIVE_SCHEMA}`", manifest.schema),
            });
        }
        Ok(Drive {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// Streams with role `role` and at least one row, by name.
    pub fn streams_with_role(&self, role: &str) -> Vec<(&str, &Stream)> {
        self.manifest
            .streams
            .iter()
            .filter(|(_, s)| s.role == role && s.rows > 0)
            .map(|(n, s)| (n.as_str(), s))
            .collect()
    }

    /// The Parquet file of a stream.
    pub fn table_path(&self, stream: &Stream) -> PathBuf {
        self.dir.join(&stream.table)
    }

    /// Reads the named columns of a stream's whole table.
    pub fn read_columns(&self, stream: &Stream, cols: &[&str]) -> Result<Frame, StoreError> {
        self.read_slice(stream, cols, None)
    }

    /// Reads `cols` of rows `[offset, offset + len)` (only the row groups holding them).
    pub fn read_slice(
        &self,
        stream: &Stream,
        cols: &[&str],
        slice: Option<(usize, usize)>,
    ) -> Result<Frame, StoreError> {
        let path = self.table_path(stream);
        let file = std::fs::File::open(&path).map_err(|source| StoreError::Io {
            path: path.clone(),
            source,
        })?;
        let df = ParquetReader::new(file)
            .with_columns(Some(cols.iter().map(|c| c.to_string()).collect()))
            .with_slice(slice)
            .finish()
            .map_err(|e| StoreError::Table {
                path: path.clone(),
                detail: e.to_string(),
            })?;
        Ok(Frame { path, df })
    }

    /// Opens a stream's blob file.
    pub fn blobs(&self, stream: &Stream) -> Result<BlobReader, StoreError> {
        let name = stream.blob.as_ref().ok_or_else(|| StoreError::Table {
            path: self.table_path(stream),
            detail: "stream has no blob file".into(),
        })?;
        Ok(BlobReader::open(&self.dir.join(name))?)
    }
}

/// A table slice with typed column access whose errors name the file and column.
pub struct Frame {
    path: PathBuf,
    df: DataFrame,
}

impl Frame {
    /// Rows.
    pub fn height(&self) -> usize {
        self.df.height()
    }

    fn col(&self, name: &str) -> Result<&Column, StoreError> {
        self.df.column(name).map_err(|e| StoreError::Table {
            path: self.path.clone(),
            detail: format!("column `{name}`: {e}"),
        })
    }

    fn bad(&self, name: &str, e: PolarsError) -> StoreError {
        StoreError::Table {
            path: self.path.clone(),
            detail: format!("column `{name}`: {e}"),
        }
    }

    /// A u64 column (nulls read as 0).
    pub fn u64(&self, name: &str) -> Result<Vec<u64>, StoreError> {
        let ca = self.col(name)?.u64().map_err(|e| self.bad(name, e))?;
        Ok(ca.iter().map(|v| v.unwrap_or(0)).collect())
    }

    /// A nullable i64 column.
    pub fn i64_opt(&self, name: &str) -> Result<Vec<Option<i64>>, StoreError> {
        let ca = self.col(name)?.i64().map_err(|e| self.bad(name, e))?;
        Ok(ca.iter().collect())
    }

    /// A u32 column (nulls read as 0).
    pub fn u32(&self, name: &str) -> Result<Vec<u32>, StoreError> {
        let ca = self.col(name)?.u32().map_err(|e| self.bad(name, e))?;
        Ok(ca.iter().map(|v| v.unwrap_or(0)).collect())
    }

    /// An f64 column (nulls read as NaN).
    pub fn f64(&self, name: &str) -> Result<Vec<f64>, StoreError> {
        let ca = self.col(name)?.f64().map_err(|e| self.bad(name, e))?;
        Ok(ca.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
    }

    /// A list-of-f64 column (null lists read as empty).
    pub fn list_f64(&self, name: &str) -> Result<Vec<Vec<f64>>, StoreError> {
        let ca = self.col(name)?.list().map_err(|e| self.bad(name, e))?;
        let mut out = Vec::with_capacity(ca.len());
        for i in 0..ca.len() {
            out.push(match ca.get_as_series(i) {
                None => Vec::new(),
                Some(s) => s
                    .f64()
                    .map_err(|e| self.bad(name, e))?
                    .iter()
                    .map(|v| v.unwrap_or(f64::NAN))
                    .collect(),
            });
        }
        Ok(out)
    }

    /// A string column (nulls read as "").
    pub fn str(&self, name: &str) -> Result<Vec<String>, StoreError> {
        let ca = self.col(name)?.str().map_err(|e| self.bad(name, e))?;
        Ok(ca.iter().map(|v| v.unwrap_or("").to_string()).collect())
    }

    /// The blob references of the rows.
    pub fn blob_refs(&self) -> Result<Vec<BlobRef>, StoreError> {
        let (c, o, l) = (
            self.u32("blob_chunk")?,
            self.u32("blob_offset")?,
            self.u32("blob_len")?,
        );
        Ok((0..c.len())
            .map(|i| BlobRef {
                chunk: c[i],
                offset: o[i],
                len: l[i],
            })
            .collect())
    }

    /// Times of the rows on a clock: `header` falls back to the log time where a row has no
    /// header stamp.
    pub fn times(&self, header: bool) -> Result<Vec<i64>, StoreError> {
        let log = self.u64("log_time_ns")?;
        if !header {
            return Ok(log.into_iter().map(|t| t as i64).collect());
        }
        let hdr = self.i64_opt("header_stamp_ns")?;
        Ok(log
            .into_iter()
            .zip(hdr)
            .map(|(l, h)| h.unwrap_or(l as i64))
            .collect())
    }
}
