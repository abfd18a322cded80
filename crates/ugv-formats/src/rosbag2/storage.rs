//! Finding a bag's storage files: the suffixes and magic bytes that identify them, the one
//! lister (natural name order) `detect` and `open_dir` share, where an old-style relative
//! path points, and private temporary copies deleted on drop.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The first bytes of every SQLite 3 database (a `.db3`).
pub(crate) const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// The names a rosbag2 storage file may have: the storage plugins' extensions, and the same
/// with `.zstd` for file-mode compression.
pub(crate) const STORAGE_SUFFIXES: [&str; 4] = [".db3", ".mcap", ".db3.zstd", ".mcap.zstd"];

/// The storage files of a bag directory without (usable) metadata, in natural name order
/// (`b_2.db3` before `b_10.db3`): the one lister `detect` and `open_dir` share, so a
/// directory is recognised exactly when it can be opened.
pub(crate) fn storage_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        let n = p.file_name().map(|n| n.to_string_lossy().into_owned());
        let n = n.unwrap_or_default();
        if p.is_file() && STORAGE_SUFFIXES.iter().any(|x| n.ends_with(x)) {
            v.push(p);
        }
    }
    v.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
    Ok(v)
}
pub(crate) const ZSTD_MAGIC: &[u8] = &[0x28, 0xb5, 0x2f, 0xfd];

/// Compares file names so that `bag_2.db3` sorts before `bag_10.db3`.
fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    fn runs(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let bytes = s.as_bytes();
        for i in 1..=bytes.len() {
            if i == bytes.len() || bytes[i].is_ascii_digit() != bytes[start].is_ascii_digit() {
                out.push((bytes[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    let (ra, rb) = (runs(a), runs(b));
    for (x, y) in ra.iter().zip(&rb) {
        let o = match (x.0, y.0) {
            (true, true) => {
                let (tx, ty) = (x.1.trim_start_matches('0'), y.1.trim_start_matches('0'));
                tx.len().cmp(&ty.len()).then_with(|| tx.cmp(ty))
            }
            _ => x.1.cmp(y.1),
        };
        if o.is_ne() {
            return o;
        }
    }
    ra.len().cmp(&rb.len()).then_with(|| a.cmp(b))
}

/// Where a `relative_file_paths` entry is. Bags before metadata v4 list paths relative to
/// the bag's parent directory (`bag/bag_0.db3`), as rosbag2's own reader allows for; a bag
/// copied flat keeps only the file name. The first candidate that exists wins.
pub(super) fn resolve_file(dir: &Path, rel: &str) -> PathBuf {
    let direct = dir.join(rel);
    let mut candidates = vec![direct.clone()];
    if let Some(parent) = dir.parent() {
        candidates.push(parent.join(rel));
    }
    if let Some(name) = Path::new(rel).file_name() {
        candidates.push(dir.join(name));
    }
    candidates
        .into_iter()
        .find(|p| p.is_file())
        .unwrap_or(direct)
}

pub(super) fn read_head(f: &Path) -> Result<Vec<u8>> {
    let mut file = std::fs::File::open(f).map_err(|e| Error::io(f, e))?;
    let mut head = vec![0u8; 16];
    let n = read_up_to(&mut file, &mut head).map_err(|e| Error::io(f, e))?;
    head.truncate(n);
    Ok(head)
}

pub(super) fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// A file deleted on drop.
pub(super) struct TempFile(pub(super) PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// A fresh path in the temp directory ending in `name`.
pub(super) fn temp_path(name: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    std::env::temp_dir().join(format!(
        "ugvdata-{}-{nanos}-{}-{name}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ))
}

#[cfg(test)]
mod tests {
    use super::super::test_bags::{make_db3, read_all, tmpdir};
    use super::super::Rosbag2;
    use super::*;

    #[test]
    fn old_style_relative_paths_resolve() {
        let d = tmpdir("oldpaths");
        let bag = d.join("mybag");
        std::fs::create_dir_all(&bag).unwrap();
        make_db3(&bag.join("mybag_0.db3"), 3, 4, false);
        let meta = "rosbag2_bagfile_information:
  version: 3
  storage_identifier: sqlite3
  relative_file_paths: [mybag/mybag_0.db3]
  topics_with_message_count: []
";
        std::fs::write(bag.join("metadata.yaml"), meta).unwrap();
        let mut b = Rosbag2::open(&bag).unwrap();
        assert_eq!(read_all(&mut b).0.len(), 3);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn natural_order() {
        let mut v = vec!["b_10.db3", "b_2.db3", "b_1.db3", "a.db3"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["a.db3", "b_1.db3", "b_2.db3", "b_10.db3"]);
    }
}
