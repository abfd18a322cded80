//! Reading a drive store back: its manifest, its tables (whole or in row slices, so long
//! streams stay out of memory) and its blobs.

use std::path::{Path, PathBuf};

use polars::prelude::*;

use crate::config::Role;
use crate::store::blob::{BlobError, BlobReader, BlobRef, OpenSource};
use crate::store::manifest::{
    DriveManifest, FileLocation, SourceFile, Stream, READABLE_DRIVE_SCHEMAS,
};

/// Why a drive store could not be read.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// A file of the store could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The store file that could not be read.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// `drive.json` is not a drive manifest this version reads.
    #[error("{path}: not a ugvdata drive manifest: {detail}")]
    Manifest {
        /// Path of the store's `drive.json`.
        path: PathBuf,
        /// Why it is not readable: invalid JSON, a wrong schema id or a missing field.
        detail: String,
    },
    /// A table is missing a column or has the wrong type.
    #[error("{path}: {detail}")]
    Table {
        /// The stream table (Parquet file).
        path: PathBuf,
        /// What is wrong: unreadable Parquet, a missing or mistyped column, no blob file.
        detail: String,
    },
    /// A blob file is damaged.
    #[error(transparent)]
    Blob(#[from] BlobError),
    /// The store was replaced (by `ingest --force` of another run) while this one read it.
    #[error("{}: the drive store was replaced while it was being read (another run published a new one); nothing read from the new store was used — run this command again", dir.display())]
    Replaced {
        /// The drive store directory, which now holds another store.
        dir: PathBuf,
    },
}

/// The identity (device, inode) of a directory, where the platform has one.
fn dir_identity(dir: &Path) -> Option<(u64, u64)> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        std::fs::metadata(dir).ok().map(|m| (m.dev(), m.ino()))
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        None
    }
}

/// An opened drive store.
///
/// A store is published by an atomic rename and replaced by an atomic swap
/// (`crate::output`), so its directory's inode names one whole store. Every file is opened
/// by path and then checked to come from the directory `drive.json` was read from: a store
/// swapped under a reader either goes on being read from the old files (already open) or
/// fails with [`StoreError::Replaced`], never mixes the two.
#[derive(Debug, Clone)]
pub struct Drive {
    /// The drive directory.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: DriveManifest,
    identity: Option<(u64, u64)>,
}

impl Drive {
    /// Fails if `dir` no longer names the store that was opened.
    fn still_same(&self) -> Result<(), StoreError> {
        if self.identity.is_some() && dir_identity(&self.dir) != self.identity {
            return Err(StoreError::Replaced {
                dir: self.dir.clone(),
            });
        }
        Ok(())
    }

    /// Opens `dir/drive.json`.
    pub fn open(dir: &Path) -> Result<Self, StoreError> {
        let identity = dir_identity(dir);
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
        if !READABLE_DRIVE_SCHEMAS.contains(&manifest.schema.as_str()) {
            return Err(StoreError::Manifest {
                path,
                detail: format!(
                    "schema `{}`, expected one of {}",
                    manifest.schema,
                    READABLE_DRIVE_SCHEMAS.join(", ")
                ),
            });
        }
        let drive = Drive {
            dir: dir.to_path_buf(),
            manifest,
            identity,
        };
        drive.still_same()?;
        Ok(drive)
    }

    /// Streams with role `role` and at least one row, by name.
    pub fn streams_with_role(&self, role: Role) -> Vec<(&str, &Stream)> {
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
        });
        // Checked after the open: an open file stays the old store's whatever happens next.
        self.still_same()?;
        let df = ParquetReader::new(file?)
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
        let reader =
            BlobReader::open_with(&self.dir.join(name), &mut |n| self.open_source(n, name));
        self.still_same()?;
        Ok(reader?)
    }

    /// Finds and opens drive file `n` (numbered across every source's files), which blob
    /// file `blob` references: relative to the store first, then at its absolute path, and
    /// only if its size is still the size ingested.
    fn open_source(&self, n: u32, blob: &str) -> Result<OpenSource, BlobError> {
        let manifest = self.dir.join("drive.json");
        let file = self
            .manifest
            .sources
            .iter()
            .flat_map(|s| s.files.iter().map(move |f| (s, f)))
            .nth(n as usize);
        let Some((source, Some(loc), f)) = file.map(|(s, f)| (s, f.location.as_ref(), f)) else {
            return Err(BlobError::SourceMissing {
                what: format!(
                    "{}: {blob} references source file {n}, which the manifest does not locate (damaged store?); ingest the drive again",
                    manifest.display()
                ),
            });
        };
        let tried = match find_input(&self.dir, f, loc) {
            Found::At(path) => {
                let opened = std::fs::File::open(&path).map_err(|source| BlobError::Io {
                    path: path.clone(),
                    source,
                })?;
                return Ok(OpenSource { path, file: opened });
            }
            Found::Changed { path, size } => {
                return Err(BlobError::SourceChanged {
                    path,
                    start: 0,
                    end: size,
                    what: format!("{size} bytes, {} at ingest", f.size),
                })
            }
            Found::Missing { tried } => tried,
        };
        Err(BlobError::SourceMissing {
            what: format!(
                "{}: the drive store keeps {blob}'s payloads in its input {} (`{}`, {} bytes, sha256 {}), which is neither at {} nor at {}: put the log back, or ingest the drive again (`ingest --copy-payloads` makes a store that needs no input)",
                self.dir.display(),
                f.name,
                source.path,
                f.size,
                f.sha256,
                tried[0].display(),
                tried[1].display()
            ),
        })
    }
}

/// Where an input the store references is now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Found {
    /// Here, with the size ingest recorded.
    At(PathBuf),
    /// Here, but with another size: the log changed.
    Changed {
        /// Where it was found.
        path: PathBuf,
        /// Its size now.
        size: u64,
    },
    /// At neither place it is looked for (relative to the store, then absolute).
    Missing {
        /// The two paths tried, in order.
        tried: [PathBuf; 2],
    },
}

/// Looks for the input `f` of the drive store `dir` where `loc` says: relative to the store
/// first (a project moved as a whole), then at its absolute path.
pub fn find_input(dir: &Path, f: &SourceFile, loc: &FileLocation) -> Found {
    let tried = [dir.join(&loc.from_store), PathBuf::from(&loc.absolute)];
    for path in &tried {
        if let Ok(meta) = std::fs::metadata(path) {
            return if meta.len() == f.size {
                Found::At(path.clone())
            } else {
                Found::Changed {
                    path: path.clone(),
                    size: meta.len(),
                }
            };
        }
    }
    Found::Missing { tried }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::IngestConfig;
    use crate::stages::ingest::{ingest, IngestRequest};

    fn store(out: &Path, bag: &str, force: bool) {
        let bag = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fixtures/ros1")
            .join(bag);
        ingest(
            &IngestRequest {
                inputs: &[bag],
                out,
                config: &IngestConfig::default(),
                topics: None,
                force,
                copy_payloads: false,
            },
            &indicatif::ProgressBar::hidden(),
        )
        .unwrap();
    }

    #[test]
    fn a_store_replaced_under_a_reader_fails_clearly_instead_of_mixing() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("drive");
        store(&out, "test1.bag", false);
        let drive = Drive::open(&out).unwrap();
        let (name, stream) = drive.manifest.streams.iter().next().unwrap();
        let before = drive
            .read_columns(stream, &["log_time_ns"])
            .unwrap()
            .height();
        assert!(before > 0, "{name}");
        // Another run replaces it (an atomic swap: the path now names a new directory).
        store(&out, "test1.bag", true);
        match drive.read_columns(stream, &["log_time_ns"]) {
            Err(StoreError::Replaced { dir }) => assert_eq!(dir, out),
            other => panic!("expected Replaced, got {:?}", other.map(|f| f.height())),
        }
        let e = drive.read_columns(stream, &["log_time_ns"]).err().unwrap();
        assert!(
            e.to_string()
                .contains("was replaced while it was being read"),
            "{e}"
        );
        // Reopened, it reads the new store.
        let again = Drive::open(&out).unwrap();
        assert_eq!(
            again
                .read_columns(stream, &["log_time_ns"])
                .unwrap()
                .height(),
            before
        );
    }
}
