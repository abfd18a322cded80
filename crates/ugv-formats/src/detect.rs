//! Format detection by magic bytes (never by file extension) and the one `open` entry point.

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};
use crate::reader::LogReader;
use crate::types::Format;
use crate::util::hex_prefix;

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
use crate::rosbag2::{storage_files, SQLITE_MAGIC};

const LFS_MAGIC: &[u8] = b"version https://git-lfs";

/// What a path holds, decided from its first bytes (or, for a directory, its contents).
pub fn detect(path: &Path) -> Result<Format> {
    if path.is_dir() {
        return detect_dir(path);
    }
    if path.file_name().is_some_and(|n| n == "metadata.yaml") {
        return path
            .parent()
            .map(detect_dir)
            .unwrap_or_else(|| unknown(path, b""));
    }
    let head = read_head(path, 32)?;
    if head.starts_with(crate::ros1bag::MAGIC) {
        return Ok(Format::Ros1Bag);
    }
    if head.starts_with(MCAP_MAGIC) {
        // A bare MCAP next to a metadata.yaml is a rosbag2 part; on its own a plain MCAP.
        let sibling = path.parent().map(|p| p.join("metadata.yaml"));
        return Ok(match sibling {
            Some(m) if m.is_file() => Format::Rosbag2Mcap,
            _ => Format::Mcap,
        });
    }
    if head.starts_with(SQLITE_MAGIC) {
        return Ok(Format::Rosbag2Sqlite3);
    }
    if head.len() >= 4 {
        let m = [head[0], head[1], head[2], head[3]];
        match m {
            [0xd4, 0xc3, 0xb2, 0xa1]
            | [0xa1, 0xb2, 0xc3, 0xd4]
            | [0x4d, 0x3c, 0xb2, 0xa1]
            | [0xa1, 0xb2, 0x3c, 0x4d] => return Ok(Format::Pcap),
            [0x0a, 0x0d, 0x0d, 0x0a] => return Ok(Format::Pcapng),
            _ => {}
        }
    }
    if head.starts_with(LFS_MAGIC) {
        return Err(Error::LfsPointer {
            path: path.to_path_buf(),
        });
    }
    unknown(path, &head)
}

fn unknown(path: &Path, head: &[u8]) -> Result<Format> {
    Err(Error::UnknownFormat {
        path: path.to_path_buf(),
        magic: if head.is_empty() {
            "none: empty file".into()
        } else {
            hex_prefix(head, 8)
        },
    })
}

fn read_head(path: &Path, n: usize) -> Result<Vec<u8>> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut head = Vec::with_capacity(n);
    f.by_ref()
        .take(n as u64)
        .read_to_end(&mut head)
        .map_err(|e| Error::io(path, e))?;
    Ok(head)
}

/// A rosbag2 directory: storage from metadata.yaml, else from the files' magic bytes.
fn detect_dir(dir: &Path) -> Result<Format> {
    let meta = dir.join("metadata.yaml");
    if meta.is_file() {
        let text = std::fs::read_to_string(&meta).map_err(|e| Error::io(&meta, e))?;
        if text.starts_with("version https://git-lfs") {
            return Err(Error::LfsPointer { path: meta });
        }
        if let Some(line) = text
            .lines()
            .find(|l| l.trim_start().starts_with("storage_identifier:"))
        {
            let id = line
                .split(':')
                .nth(1)
                .unwrap_or("")
                .trim()
                .trim_matches(['\'', '"']);
            return match id {
                "sqlite3" => Ok(Format::Rosbag2Sqlite3),
                "mcap" => Ok(Format::Rosbag2Mcap),
                other => Err(Error::Metadata {
                    path: meta,
                    detail: format!(
                        "storage_identifier `{other}` is not supported (expected sqlite3 or mcap)"
                    ),
                }),
            };
        }
    }
    let files = storage_files(dir)?;
    for f in &files {
        match detect(f) {
            Ok(Format::Rosbag2Sqlite3) => return Ok(Format::Rosbag2Sqlite3),
            Ok(Format::Mcap | Format::Rosbag2Mcap) => return Ok(Format::Rosbag2Mcap),
            _ => {}
        }
        // File-mode compressed parts (`b_0.db3.zstd`): a zstd frame whose inner name says
        // the storage; the reader checks the inner magic when it opens the part.
        if read_head(f, 4).is_ok_and(|h| h.starts_with(crate::rosbag2::ZSTD_MAGIC)) {
            let name = f.to_string_lossy();
            if name.ends_with(".db3.zstd") {
                return Ok(Format::Rosbag2Sqlite3);
            }
            if name.ends_with(".mcap.zstd") {
                return Ok(Format::Rosbag2Mcap);
            }
        }
    }
    let found = if files.is_empty() {
        "it has no metadata.yaml and no .db3 or .mcap file".to_string()
    } else {
        let names: Vec<String> = files
            .iter()
            .take(3)
            .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        format!(
            "it has no metadata.yaml, and none of its {} .db3/.mcap file(s) ({}{}) starts \
             with the SQLite or MCAP magic bytes",
            files.len(),
            names.join(", "),
            if files.len() > 3 { ", ..." } else { "" }
        )
    };
    Err(Error::Metadata {
        path: dir.to_path_buf(),
        detail: format!(
            "directory is not a rosbag2 bag: {found}; expected a rosbag2 bag directory \
             (metadata.yaml with its .db3/.mcap storage files, or split .db3/.mcap files), \
             or pass a log file (ROS1 bag, MCAP, .db3, pcap/pcapng)"
        ),
    })
}

/// How to read formats that need settings the file does not carry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OpenOptions {
    /// UDP ports of Velodyne packets in pcap/pcapng captures.
    pub pcap: crate::pcap::PcapOptions,
}

/// Opens any supported log: a file, a rosbag2 directory, or its metadata.yaml.
pub fn open(path: &Path) -> Result<Box<dyn LogReader>> {
    open_with(path, &OpenOptions::default())
}

/// [`open`] with options.
pub fn open_with(path: &Path, opts: &OpenOptions) -> Result<Box<dyn LogReader>> {
    Ok(match detect(path)? {
        Format::Ros1Bag => Box::new(crate::ros1bag::Ros1Bag::open(path)?),
        Format::Pcap | Format::Pcapng => {
            Box::new(crate::pcap::PcapFile::open_with(path, opts.pcap)?)
        }
        Format::Mcap => Box::new(crate::mcapfile::McapFile::open(path)?),
        Format::Rosbag2Sqlite3 | Format::Rosbag2Mcap => {
            Box::new(crate::rosbag2::Rosbag2::open(path)?)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lfs_pointer_is_named() {
        let p = std::env::temp_dir().join(format!("ugv-lfs-{}.bag", std::process::id()));
        std::fs::write(
            &p,
            "version https://git-lfs.github.com/spec/v1\noid sha256:abc\nsize 12\n",
        )
        .unwrap();
        let e = detect(&p).unwrap_err().to_string();
        std::fs::remove_file(&p).ok();
        assert!(e.contains("Git LFS pointer"), "{e}");
    }

    #[test]
    fn regression_directory_error_says_not_a_rosbag2_bag() {
        let d = std::env::temp_dir().join(format!("ugv-notabag-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("notes.txt"), "hello").unwrap();
        let e = detect(&d).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: directory is not a rosbag2 bag: it has no metadata.yaml and no .db3 or \
                 .mcap file; expected a rosbag2 bag directory (metadata.yaml with its \
                 .db3/.mcap storage files, or split .db3/.mcap files), or pass a log file \
                 (ROS1 bag, MCAP, .db3, pcap/pcapng)",
                d.display()
            )
        );
        assert!(!e.contains("first bytes"), "{e}");
        std::fs::write(d.join("x_0.db3"), b"not sqlite at all").unwrap();
        let e = detect(&d).unwrap_err().to_string();
        assert!(
            e.contains(
                "directory is not a rosbag2 bag: it has no metadata.yaml, and none of its 1 \
                 .db3/.mcap file(s) (x_0.db3) starts with the SQLite or MCAP magic bytes"
            ),
            "{e}"
        );
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn unknown_names_the_bytes() {
        let p = std::env::temp_dir().join(format!("ugv-unknown-{}.bag", std::process::id()));
        std::fs::write(&p, [0xffu8, 0xee, 1, 2]).unwrap();
        let e = detect(&p).unwrap_err().to_string();
        std::fs::remove_file(&p).ok();
        assert!(e.contains("ff ee 01 02"), "{e}");
    }
}
