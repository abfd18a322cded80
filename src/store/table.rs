//! Column builders for the small decoded streams and their Parquet writer (polars).
//!
//! Rows are buffered per stream and written as one row group every `BATCH_ROWS`, so memory
//! stays flat however long the drive is.

use std::path::{Path, PathBuf};

use polars::prelude::*;

/// Rows per Parquet row group, at most.
pub const BATCH_ROWS: usize = 65_536;
/// Buffered bytes (estimated) that also end a row group, so wide rows (covariances) keep
/// memory flat from the first minutes of a drive on.
pub const BATCH_BYTES: usize = 4 << 20;

/// One column being filled.
pub enum Col {
    /// Unsigned 64-bit integers.
    U64(Vec<u64>),
    /// Nullable signed 64-bit integers.
    I64(Vec<Option<i64>>),
    /// Unsigned 32-bit integers.
    U32(Vec<u32>),
    /// 64-bit floats.
    F64(Vec<f64>),
    /// 32-bit floats (point coordinates).
    F32(Vec<f32>),
    /// UTF-8 strings.
    Str(Vec<String>),
    /// Lists of 64-bit floats (covariances, calibration matrices).
    ListF64(Vec<f64>, Vec<usize>),
}

impl Col {
    fn len(&self) -> usize {
        match self {
            Col::U64(v) => v.len(),
            Col::I64(v) => v.len(),
            Col::U32(v) => v.len(),
            Col::F64(v) => v.len(),
            Col::F32(v) => v.len(),
            Col::Str(v) => v.len(),
            Col::ListF64(_, ends) => ends.len(),
        }
    }

    fn approx_bytes(&self) -> usize {
        match self {
            Col::U64(v) => v.len() * 8,
            Col::I64(v) => v.len() * 16,
            Col::U32(v) => v.len() * 4,
            Col::F64(v) => v.len() * 8,
            Col::F32(v) => v.len() * 4,
            Col::Str(v) => v.len() * 32,
            Col::ListF64(vals, ends) => vals.len() * 8 + ends.len() * 8,
        }
    }

    fn dtype(&self) -> DataType {
        match self {
            Col::U64(_) => DataType::UInt64,
            Col::I64(_) => DataType::Int64,
            Col::U32(_) => DataType::UInt32,
            Col::F64(_) => DataType::Float64,
            Col::F32(_) => DataType::Float32,
            Col::Str(_) => DataType::String,
            Col::ListF64(..) => DataType::List(Box::new(DataType::Float64)),
        }
    }

    fn take_column(&mut self, name: &str) -> Column {
        let name = PlSmallStr::from(name);
        match self {
            Col::U64(v) => Column::new(name, std::mem::take(v)),
            Col::I64(v) => Column::new(name, std::mem::take(v)),
            Col::U32(v) => Column::new(name, std::mem::take(v)),
            Col::F64(v) => Column::new(name, std::mem::take(v)),
            Col::F32(v) => Column::new(name, std::mem::take(v)),
            Col::Str(v) => Column::new(name, std::mem::take(v)),
            Col::ListF64(values, ends) => {
                let mut b = ListPrimitiveChunkedBuilder::<Float64Type>::new(
                    name,
                    ends.len(),
                    values.len(),
                    DataType::Float64,
                );
                let mut start = 0;
                for &e in ends.iter() {
                    b.append_slice(&values[start..e]);
                    start = e;
                }
                values.clear();
                ends.clear();
                b.finish().into_series().into_column()
            }
        }
    }
}

/// A table's columns, filled row by row through the typed push helpers.
pub struct Table {
    names: Vec<&'static str>,
    cols: Vec<Col>,
}

impl Table {
    /// A table with the given (name, empty column) pairs.
    pub fn new(cols: Vec<(&'static str, Col)>) -> Self {
        let (names, cols) = cols.into_iter().unzip();
        Table { names, cols }
    }

    /// Rows buffered.
    pub fn len(&self) -> usize {
        self.cols.first().map_or(0, Col::len)
    }

    /// Estimated bytes buffered.
    pub fn approx_bytes(&self) -> usize {
        self.cols.iter().map(Col::approx_bytes).sum()
    }

    /// True when no rows are buffered.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Starts a row; fill every column in declaration order.
    pub fn row(&mut self) -> Row<'_> {
        Row {
            cols: &mut self.cols,
            next: 0,
        }
    }

    fn schema(&self) -> Schema {
        self.names
            .iter()
            .zip(&self.cols)
            .map(|(n, c)| Field::new(PlSmallStr::from(*n), c.dtype()))
            .collect()
    }

    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let h = self.len();
        let cols = self
            .names
            .iter()
            .zip(self.cols.iter_mut())
            .map(|(n, c)| c.take_column(n))
            .collect();
        DataFrame::new(h, cols)
    }
}

/// Fills one row, column by column in declaration order.
pub struct Row<'t> {
    cols: &'t mut [Col],
    next: usize,
}

impl Row<'_> {
    fn col(&mut self) -> &mut Col {
        let i = self.next;
        self.next += 1;
        &mut self.cols[i]
    }
    /// Next column is U64.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        match self.col() {
            Col::U64(c) => c.push(v),
            _ => unreachable!("column kind mismatch"),
        }
        self
    }
    /// Next column is I64 (nullable).
    pub fn i64(&mut self, v: Option<i64>) -> &mut Self {
        match self.col() {
            Col::I64(c) => c.push(v),
            _ => unreachable!("column kind mismatch"),
        }
        self
    }
    /// Next column is U32.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        match self.col() {
            Col::U32(c) => c.push(v),
            _ => unreachable!("column kind mismatch"),
        }
        self
    }
    /// Next column is F64.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        match self.col() {
            Col::F64(c) => c.push(v),
            _ => unreachable!("column kind mismatch"),
        }
        self
    }
    /// Next column is F32.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        match self.col() {
            Col::F32(c) => c.push(v),
            _ => unreachable!("column kind mismatch"),
        }
        self
    }
    /// Next columns are F64, one per value.
    pub fn f64s(&mut self, vs: &[f64]) -> &mut Self {
        for &v in vs {
            self.f64(v);
        }
        self
    }
    /// Next column is a string.
    pub fn str(&mut self, v: &str) -> &mut Self {
        match self.col() {
            Col::Str(c) => c.push(v.to_string()),
            _ => unreachable!("column kind mismatch"),
        }
        self
    }
    /// Next column is a list of F64.
    pub fn list(&mut self, v: &[f64]) -> &mut Self {
        match self.col() {
            Col::ListF64(vals, ends) => {
                vals.extend_from_slice(v);
                ends.push(vals.len());
            }
            _ => unreachable!("column kind mismatch"),
        }
        self
    }
}

impl Drop for Row<'_> {
    fn drop(&mut self) {
        debug_assert_eq!(self.next, self.cols.len(), "row left columns unfilled");
    }
}

/// Errors writing a table.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// I/O on the named file.
    #[error("{path}: {source}")]
    Io {
        /// The Parquet file being created or opened.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// polars refused the data.
    #[error("{path}: parquet: {source}")]
    Polars {
        /// The Parquet file being written or read.
        path: PathBuf,
        /// The polars error.
        #[source]
        source: PolarsError,
    },
}

/// Streams a [`Table`] into a Parquet file in row groups.
pub struct TableWriter {
    path: PathBuf,
    table: Table,
    writer: Option<BatchedWriter<crate::hash::HashingWriter<std::fs::File>>>,
    hash: crate::hash::HashHandle,
    rows: u64,
}

impl TableWriter {
    /// Starts a Parquet file for rows shaped like `table`.
    pub fn create(path: &Path, table: Table) -> Result<Self, TableError> {
        let file = std::fs::File::create(path).map_err(|source| TableError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let (file, hash) = crate::hash::HashingWriter::new(file);
        let writer = ParquetWriter::new(file)
            .with_compression(ParquetCompression::Zstd(None))
            .set_parallel(false)
            .batched(&table.schema())
            .map_err(|source| TableError::Polars {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(TableWriter {
            path: path.to_path_buf(),
            table,
            writer: Some(writer),
            hash,
            rows: 0,
        })
    }

    /// The row buffer to push into.
    pub fn table(&mut self) -> &mut Table {
        &mut self.table
    }

    /// Bytes of rows buffered and not yet written (an estimate from the column lengths).
    pub fn buffered_bytes(&self) -> usize {
        self.table.approx_bytes()
    }

    /// Writes the buffered rows as a row group now (a caller keeping several tables within
    /// one memory budget).
    pub fn write_buffered(&mut self) -> Result<(), TableError> {
        self.flush()
    }

    /// Writes a row group when the buffer is full; call after each pushed row.
    pub fn maybe_flush(&mut self) -> Result<(), TableError> {
        let rows = self.table.len();
        // Checking the byte estimate every 256 rows keeps this call cheap.
        if rows >= BATCH_ROWS || (rows % 256 == 0 && self.table.approx_bytes() >= BATCH_BYTES) {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), TableError> {
        if self.table.is_empty() {
            return Ok(());
        }
        let pe = |source| TableError::Polars {
            path: self.path.clone(),
            source,
        };
        let df = self.table.take_frame().map_err(pe)?;
        self.rows += df.height() as u64;
        self.writer.as_mut().unwrap().write_batch(&df).map_err(pe)?;
        Ok(())
    }

    /// Writes the remaining rows and the footer; returns (rows, file sha256).
    pub fn finish(mut self) -> Result<(u64, String), TableError> {
        self.flush()?;
        let pe = |source| TableError::Polars {
            path: self.path.clone(),
            source,
        };
        let w = self.writer.take().unwrap();
        w.finish().map_err(pe)?;
        drop(w);
        Ok((self.rows, self.hash.finish().1))
    }
}

/// Reads a whole Parquet table (tests, `info` on a drive store, later stages).
pub fn read_table(path: &Path) -> Result<DataFrame, TableError> {
    let file = std::fs::File::open(path).map_err(|source| TableError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    ParquetReader::new(file)
        .finish()
        .map_err(|source| TableError::Polars {
            path: path.to_path_buf(),
            source,
        })
}

/// The blob references of a stream table's rows (`blob_chunk`, `blob_offset`, `blob_len`).
pub fn blob_refs(df: &DataFrame) -> PolarsResult<Vec<crate::store::blob::BlobRef>> {
    let col = |n: &str| -> PolarsResult<Vec<u32>> {
        let ca = df.column(n)?.u32()?;
        Ok((0..ca.len()).map(|i| ca.get(i).unwrap_or(0)).collect())
    };
    let (c, o, l) = (col("blob_chunk")?, col("blob_offset")?, col("blob_len")?);
    Ok((0..df.height())
        .map(|i| crate::store::blob::BlobRef {
            chunk: c[i],
            offset: o[i],
            len: l[i],
        })
        .collect())
}
