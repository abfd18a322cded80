//! Payload references: which input bytes the blob files may point at instead of copying,
//! and where the store records that those inputs are (docs/drive-store.md, "Payloads").

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};

use ugv_formats::LogReader;

use crate::store::blob::Origin;
use crate::store::manifest::{FileLocation, Source};

/// The files of every source in manifest order, numbered across sources as blob chunks
/// number them.
pub struct DriveFiles {
    /// Per source, its files (as `source_files` lists them).
    lists: Vec<Vec<PathBuf>>,
}

impl DriveFiles {
    /// Numbers `lists` (one list per source) in order.
    pub fn new(lists: Vec<Vec<PathBuf>>) -> DriveFiles {
        DriveFiles { lists }
    }

    /// Per source, its files.
    pub fn lists(&self) -> &[Vec<PathBuf>] {
        &self.lists
    }

    /// Where the payloads of source `si`, read with `r`, can be referenced: each of the
    /// reader's files with its drive file number.
    pub fn origin(&self, si: usize, r: &dyn LogReader) -> Origin {
        let base: usize = self.lists[..si].iter().map(Vec::len).sum();
        let files = r
            .paths()
            .iter()
            .map(|p| {
                let at = self.lists[si].iter().position(|f| f == p);
                // A reader path missing from the list cannot be referenced (never happens:
                // the list is made from the reader's paths); u32::MAX never resolves.
                let n = at.map_or(u32::MAX, |i| (base + i) as u32);
                (n, p.clone())
            })
            .collect();
        Origin::new(r.locator(), files)
    }
}

/// Records in `sources` where each referenced file (by drive file number) is: relative to
/// the drive store `out` and absolute.
pub fn locate(
    sources: &mut [Source],
    files: &DriveFiles,
    referenced: &BTreeSet<u32>,
    out: &Path,
) -> std::io::Result<()> {
    let store = absolute_target(out)?;
    let mut n = 0u32;
    for (s, list) in sources.iter_mut().zip(files.lists()) {
        for (f, path) in s.files.iter_mut().zip(list) {
            if referenced.contains(&n) {
                let abs = path.canonicalize()?;
                f.location = Some(FileLocation {
                    from_store: slashed(&relative(&store, &abs)),
                    absolute: abs.display().to_string(),
                });
            }
            n += 1;
        }
    }
    Ok(())
}

/// The absolute path `out` will have (it need not exist yet; its parent does).
fn absolute_target(out: &Path) -> std::io::Result<PathBuf> {
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = out.file_name().ok_or_else(|| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{}: not a directory name", out.display()),
        )
    })?;
    Ok(parent.canonicalize()?.join(name))
}

/// The path from directory `from` to `to`, both absolute and canonical.
pub fn relative(from: &Path, to: &Path) -> PathBuf {
    let a: Vec<Component> = from.components().collect();
    let b: Vec<Component> = to.components().collect();
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..a.len() {
        out.push("..");
    }
    for c in &b[common..] {
        out.push(c.as_os_str());
    }
    out
}

/// A relative path with `/` separators on every platform (drive.json is portable).
fn slashed(p: &Path) -> String {
    p.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_climb_to_the_common_ancestor() {
        let r = |a: &str, b: &str| slashed(&relative(Path::new(a), Path::new(b)));
        assert_eq!(r("/w/drives/d1", "/w/logs/a.bag"), "../../logs/a.bag");
        assert_eq!(r("/w/d1", "/w/d1/x/a.bag"), "x/a.bag");
        assert_eq!(r("/w/d1", "/a.bag"), "../../a.bag");
        assert_eq!(r("/", "/a/b"), "a/b");
    }
}
