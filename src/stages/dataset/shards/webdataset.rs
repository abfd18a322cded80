//! WebDataset shards: one deterministic ustar archive per shard, members `<key>.<ext>`.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use ugv_formats::write::tar::TarWriter;

use super::{io, ParquetRow, SampleRecord, ShardFormat, ShardWriter};
use crate::hash::{HashHandle, HashingWriter};
use crate::stages::dataset::BuildError;

/// The WebDataset tar format.
pub struct Webdataset;

impl ShardFormat for Webdataset {
    fn name(&self) -> &'static str {
        "webdataset"
    }

    fn extension(&self) -> &'static str {
        "tar"
    }

    fn help(&self) -> &'static str {
        "tar shards of <key>.<ext> members"
    }

    fn needs_row(&self) -> bool {
        false
    }

    fn create(&self, path: &Path, _split: &str) -> Result<Box<dyn ShardWriter>, BuildError> {
        let f = File::create(path).map_err(io(path))?;
        let (w, hash) = HashingWriter::new(BufWriter::with_capacity(1 << 20, f));
        Ok(Box::new(TarShard {
            tar: TarWriter::new(w),
            hash,
            path: path.to_path_buf(),
        }))
    }
}

struct TarShard {
    tar: TarWriter<HashingWriter<BufWriter<File>>>,
    hash: HashHandle,
    path: PathBuf,
}

impl ShardWriter for TarShard {
    fn push(&mut self, rec: &SampleRecord, _row: Option<ParquetRow>) -> Result<(), BuildError> {
        for (ext, bytes) in &rec.members {
            self.tar
                .append(&format!("{}.{ext}", rec.key), bytes)
                .map_err(io(&self.path))?;
        }
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<(u64, String), BuildError> {
        let TarShard { tar, hash, path } = *self;
        tar.finish().map_err(io(&path))?;
        Ok(hash.finish())
    }
}
