//! rosbag2 bags: a directory with `metadata.yaml` and one or more storage files (sqlite3
//! `.db3` or MCAP `.mcap`), a bare `.db3`, or a directory of split files without metadata
//! (the "reindex" case).
//!
//! sqlite3 files are opened strictly read-only through a `file:...?mode=ro&immutable=1` URI:
//! SQLite then never creates `-wal`/`-shm` files next to the input, even for WAL-mode
//! databases. The price of `immutable`: a leftover non-empty `-wal` file (a recorder that
//! crashed before checkpointing) is not read; that is reported as damage. MCAP storage files
//! are read with [`McapFile`].
//!
//! Message order: file by file in bag order (metadata order, or natural file-name order for
//! split directories); within an sqlite3 file by row id (insertion order, which is receive
//! order for the rosbag2 recorder, and lets a read resume past a corrupt page); within an
//! MCAP file in file order (see [`crate::mcapfile`]).
//!
//! Compression: `compression_mode: FILE` (each storage file a `.zstd`) is decompressed to a
//! private temporary file; `compression_mode: MESSAGE` (every message payload a zstd frame,
//! as Foxy's recorder writes) is decompressed message by message while reading. A frame
//! that does not decompress is damage: the message is skipped, the rest is read.
//!
//! Serialization format: an empty `serialization_format` (metadata.yaml or the topics table)
//! is read as CDR, as rosbag2 does; when metadata.yaml and a storage file disagree, the
//! storage file wins (it was written with the messages). Both are reported through
//! [`LogReader::warnings`].
//!
//! One concern per file, as in rosbags' `rosbag2/reader.py` and its `storage_*.py`:
//! `metadata.rs` parses `metadata.yaml`; `storage.rs` finds the storage files (listing in
//! natural order, old-style relative paths, magic bytes, private temporary copies);
//! `compression.rs` undoes both compression modes; `connections.rs` merges every file's
//! topics into one connection table; `sqlite.rs` and `mcap_storage.rs` read the two storage
//! plugins. This file holds [`Rosbag2`]: opening a bag from its parts, and the
//! [`LogReader`] entry points that go through the parts in bag order.

mod compression;
mod connections;
mod mcap_storage;
mod metadata;
mod sqlite;
mod storage;
#[cfg(test)]
mod test_bags;

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::mcapfile::McapFile;
use crate::reader::{LogReader, Sink};
use crate::types::{
    Connection, DefinitionFormat, Filter, Format, Message, ReadReport, Summary, TopicStats,
};

pub use metadata::{BagFile, BagMetadata, BagTopic};
pub(crate) use storage::{storage_files, SQLITE_MAGIC, ZSTD_MAGIC};

use compression::{decompress_to_temp, zstd_decoder, MessageZstd};
use connections::{effective_format, encoding_of, join_places, FileTopic, Merger};
use mcap_storage::{mcap_part, read_mcap_part};
use sqlite::{open_sqlite_part, SqlitePart};
use storage::{read_head, read_up_to, resolve_file};

/// A rosbag2 bag opened for reading.
pub struct Rosbag2 {
    format: Format,
    /// The storage files as found on disk (compressed names for compressed bags).
    paths: Vec<PathBuf>,
    connections: Vec<Connection>,
    parts: Vec<Part>,
    metadata: Option<BagMetadata>,
    ros_distro: Option<String>,
    /// File-level compression seen (`zstd`) and how many files used it.
    compression: BTreeMap<String, u64>,
    /// `compression_mode: MESSAGE`: every payload is a zstd frame.
    message_zstd: bool,
    /// Choices made while opening that lost nothing (see [`LogReader::warnings`]).
    warnings: Vec<String>,
}

enum Part {
    // Both boxed: parts are large and of very different sizes.
    Sqlite(Box<SqlitePart>),
    Mcap {
        file: Box<McapFile>,
        /// McapFile connection id -> bag connection id.
        map: Vec<u32>,
    },
}

impl Rosbag2 {
    /// Opens a bag from a directory (with or without `metadata.yaml`), a `metadata.yaml`,
    /// a bare `.db3`, or a single rosbag2 `.mcap`.
    pub fn open(path: &Path) -> Result<Rosbag2> {
        if path.is_dir() {
            return Self::open_dir(path);
        }
        if path.file_name().is_some_and(|n| n == "metadata.yaml") {
            let dir = match path.parent() {
                Some(p) if !p.as_os_str().is_empty() => p,
                _ => Path::new("."),
            };
            return Self::open_dir(dir);
        }
        let name = path.to_string_lossy();
        if name.ends_with(".db3") || name.ends_with(".db3.zstd") {
            return Self::open_db3(path);
        }
        Self::open_files(path.to_path_buf(), None, vec![path.to_path_buf()])
    }

    /// Opens a bag directory: the files `metadata.yaml` lists, or, without metadata, every
    /// `.db3`/`.mcap` (optionally `.zstd`) in it in natural name order.
    pub fn open_dir(dir: &Path) -> Result<Rosbag2> {
        let meta_path = dir.join("metadata.yaml");
        let metadata = if meta_path.is_file() {
            let text = std::fs::read_to_string(&meta_path).map_err(|e| Error::io(&meta_path, e))?;
            Some(BagMetadata::parse(&meta_path, &text)?)
        } else {
            None
        };
        let files: Vec<PathBuf> = match &metadata {
            Some(md) if !md.relative_file_paths.is_empty() => md
                .relative_file_paths
                .iter()
                .map(|p| resolve_file(dir, p))
                .collect(),
            _ => storage_files(dir)?,
        };
        if files.is_empty() {
            return Err(Error::Metadata {
                path: dir.to_path_buf(),
                detail: "no rosbag2 storage files (.db3 / .mcap) found".into(),
            });
        }
        Self::open_files(dir.to_path_buf(), metadata, files)
    }

    /// Opens one sqlite3 storage file on its own (no metadata.yaml is consulted).
    pub fn open_db3(path: &Path) -> Result<Rosbag2> {
        Self::open_files(path.to_path_buf(), None, vec![path.to_path_buf()])
    }

    fn open_files(
        origin: PathBuf,
        metadata: Option<BagMetadata>,
        files: Vec<PathBuf>,
    ) -> Result<Rosbag2> {
        let mut message_zstd = false;
        if let Some(md) = &metadata {
            if md.compression_mode.eq_ignore_ascii_case("MESSAGE") {
                if md.compression_format != "zstd" {
                    return Err(Error::Metadata {
                        path: origin.join("metadata.yaml"),
                        detail: format!(
                            "compression_mode: MESSAGE with compression_format `{}` is not \
                             supported (expected zstd)",
                            md.compression_format
                        ),
                    });
                }
                message_zstd = true;
            }
            if !md.compression_format.is_empty() && md.compression_format != "zstd" {
                return Err(Error::Metadata {
                    path: origin.join("metadata.yaml"),
                    detail: format!(
                        "unsupported compression_format `{}` (supported: zstd)",
                        md.compression_format
                    ),
                });
            }
        }
        let mut merger = Merger::default();
        let mut parts = Vec::with_capacity(files.len());
        let mut compression = BTreeMap::new();
        let mut ros_distro = metadata
            .as_ref()
            .map(|m| m.ros_distro.clone())
            .filter(|d| !d.is_empty());
        let mut storage: Option<Format> = None;
        for f in &files {
            let head = read_head(f)?;
            let (part, fmt, compressed) = if head.starts_with(ZSTD_MAGIC) {
                let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
                let inner = name.unwrap_or_default();
                let inner = inner.strip_suffix(".zstd").unwrap_or(&inner).to_string();
                let mut dec = zstd_decoder(f)?;
                let mut inner_head = [0u8; 16];
                let n = read_up_to(&mut dec, &mut inner_head).map_err(|e| Error::Decompress {
                    path: f.clone(),
                    offset: 0,
                    compression: "zstd".into(),
                    detail: e.to_string(),
                })?;
                if inner_head[..n].starts_with(SQLITE_MAGIC) {
                    let tmp = decompress_to_temp(f, &inner)?;
                    let mut part = open_sqlite_part(f, &tmp.0, &mut merger)?;
                    part._temp.push(tmp);
                    (Part::Sqlite(Box::new(part)), Format::Rosbag2Sqlite3, true)
                } else {
                    let bytes = zstd::stream::decode_all(
                        std::fs::File::open(f).map_err(|e| Error::io(f, e))?,
                    )
                    .map_err(|e| Error::Decompress {
                        path: f.clone(),
                        offset: 0,
                        compression: "zstd".into(),
                        detail: e.to_string(),
                    })?;
                    let file = McapFile::from_bytes(f.clone(), bytes)?;
                    (mcap_part(file, &mut merger), Format::Rosbag2Mcap, true)
                }
            } else if head.starts_with(SQLITE_MAGIC) {
                let part = open_sqlite_part(f, f, &mut merger)?;
                (Part::Sqlite(Box::new(part)), Format::Rosbag2Sqlite3, false)
            } else if head.starts_with(mcap::MAGIC) {
                let file = McapFile::open(f)?;
                (mcap_part(file, &mut merger), Format::Rosbag2Mcap, false)
            } else {
                return Err(Error::UnknownFormat {
                    path: f.clone(),
                    magic: crate::util::hex_prefix(&head, 8),
                });
            };
            if let Some(prev) = storage {
                if prev != fmt {
                    return Err(Error::Metadata {
                        path: origin.clone(),
                        detail: format!(
                            "bag mixes storage formats ({} and {}, at {})",
                            prev.name(),
                            fmt.name(),
                            f.display()
                        ),
                    });
                }
            }
            storage = Some(fmt);
            if compressed {
                *compression.entry("zstd".to_string()).or_insert(0) += 1;
            }
            if ros_distro.is_none() {
                if let Part::Sqlite(p) = &part {
                    ros_distro =
                        p.db.query_row("SELECT ros_distro FROM schema LIMIT 1", [], |r| {
                            r.get::<_, String>(0)
                        })
                        .ok();
                }
            }
            parts.push(part);
        }
        // Topics only metadata.yaml knows (e.g. a bag whose files were lost) still show up,
        // with no messages. Where metadata.yaml and a storage file disagree on the format,
        // the storage file's stays (it was written with the messages) and a warning says so.
        let mut conflicts = Vec::new();
        if let Some(md) = &metadata {
            let meta_path = origin.join("metadata.yaml");
            for t in &md.topics {
                let id = merger.add(FileTopic {
                    topic: t.name.clone(),
                    msg_type: t.msg_type.clone(),
                    encoding: encoding_of(&t.serialization_format),
                    definition: String::new(),
                    definition_format: DefinitionFormat::None,
                    declared: None,
                });
                if t.serialization_format.is_empty() {
                    let e = merger.empty_format.entry(id).or_default();
                    e.insert(0, meta_path.display().to_string());
                }
                if let Some(d) = &merger.declared[id as usize] {
                    let (meta, file) = (
                        effective_format(&t.serialization_format),
                        effective_format(&d.format),
                    );
                    if meta != file {
                        conflicts.push(format!(
                            "topic `{}` ({}): {} says serialization_format `{}` but {} says \
                             `{}`; used `{file}` from the storage file (it was written with \
                             the messages)",
                            t.name,
                            t.msg_type,
                            meta_path.display(),
                            t.serialization_format,
                            d.place,
                            d.format,
                        ));
                    }
                }
            }
        }
        let mut warnings = Vec::new();
        if metadata.is_none() && !message_zstd {
            // Without metadata.yaml nothing says a Foxy-era bag compressed every message
            // (`compression_mode: MESSAGE`); its payloads then start with the zstd magic,
            // which no CDR payload can (its encapsulation header starts with a zero byte).
            if let Some((file, first)) = first_sqlite_payload(&parts, &files) {
                if first.starts_with(ZSTD_MAGIC) {
                    message_zstd = true;
                    warnings.push(format!(
                        "{}: no metadata.yaml, but the messages are zstd frames: read as \
                         compression_mode: MESSAGE (each payload decompressed)",
                        file.display()
                    ));
                }
            }
        }
        for (id, places) in &merger.empty_format {
            let c = &merger.conns[*id as usize];
            warnings.push(format!(
                "topic `{}` ({}): serialization_format is empty in {}; read as CDR, as \
                 rosbag2 does (empty means its default, `cdr`)",
                c.topic,
                c.msg_type,
                join_places(places)
            ));
        }
        warnings.extend(conflicts);
        Ok(Rosbag2 {
            format: storage.unwrap_or(Format::Rosbag2Sqlite3),
            paths: files,
            connections: merger.conns,
            parts,
            metadata,
            ros_distro,
            compression,
            message_zstd,
            warnings,
        })
    }

    /// The parsed `metadata.yaml`, when the bag has one.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// ROS distribution from metadata.yaml or the sqlite3 `schema` table.
    pub fn ros_distro(&self) -> Option<&str> {
        self.ros_distro.as_deref()
    }
}

/// The first message payload of the first sqlite3 part that has one, with its file.
fn first_sqlite_payload<'f>(parts: &[Part], files: &'f [PathBuf]) -> Option<(&'f Path, Vec<u8>)> {
    parts.iter().zip(files).find_map(|(part, f)| match part {
        Part::Sqlite(p) => {
            p.db.query_row("SELECT data FROM messages LIMIT 1", [], |r| {
                r.get::<_, Vec<u8>>(0)
            })
            .ok()
            .map(|d| (f.as_path(), d))
        }
        _ => None,
    })
}

impl LogReader for Rosbag2 {
    fn format(&self) -> Format {
        self.format
    }

    fn set_prefault(&mut self, on: bool) {
        for p in &mut self.parts {
            if let Part::Mcap { file, .. } = p {
                file.set_prefault(on);
            }
        }
    }

    fn locator(&self) -> crate::reader::Locator {
        let mut l = crate::reader::Locator::default();
        // Parts are opened one per storage file, in `paths` order.
        if self.parts.len() == self.paths.len() {
            for (i, p) in self.parts.iter().enumerate() {
                if let Part::Mcap { file, .. } = p {
                    l.extend_as(i, file.locator());
                }
            }
        }
        l
    }

    fn paths(&self) -> &[PathBuf] {
        &self.paths
    }

    fn connections(&self) -> &[Connection] {
        &self.connections
    }

    fn warnings(&self) -> &[String] {
        &self.warnings
    }

    fn summary(&mut self) -> Result<Summary> {
        let mut topics: BTreeMap<u32, TopicStats> = self
            .connections
            .iter()
            .map(|c| (c.id, TopicStats::default()))
            .collect();
        let mut compression = self.compression.clone();
        let mut from_index = true;
        let merge = |topics: &mut BTreeMap<u32, TopicStats>, cid: u32, s: &TopicStats| {
            if s.count == 0 {
                return;
            }
            let t = topics.entry(cid).or_default();
            if t.count == 0 {
                *t = s.clone();
            } else {
                t.count += s.count;
                t.first_ns = t.first_ns.min(s.first_ns);
                t.last_ns = t.last_ns.max(s.last_ns);
            }
        };
        let conns = self.connections.clone();
        for part in &mut self.parts {
            match part {
                Part::Mcap { file, map } => {
                    let s = file.summary()?;
                    from_index &= s.from_index;
                    for (cid, st) in &s.topics {
                        merge(&mut topics, map[*cid as usize], st);
                    }
                    for (k, v) in s.compression {
                        *compression.entry(k).or_insert(0) += v;
                    }
                }
                Part::Sqlite(p) => match p.stats() {
                    Ok(rows) => {
                        for (tid, count, min, max) in rows {
                            if let Some(&cid) = p.topics.get(&tid) {
                                let st = TopicStats {
                                    count,
                                    first_ns: min.max(0) as u64,
                                    last_ns: max.max(0) as u64,
                                };
                                merge(&mut topics, cid, &st);
                            }
                        }
                    }
                    Err(_) => {
                        // The aggregate failed (corrupt pages): count what a read can reach.
                        from_index = false;
                        let mut per: BTreeMap<u32, TopicStats> = BTreeMap::new();
                        let mut rep = ReadReport::default();
                        let _ = p.read(
                            &conns,
                            &Filter::default(),
                            &mut |m: Message<'_>| {
                                let t = per.entry(m.connection).or_default();
                                if t.count == 0 {
                                    t.first_ns = m.log_time_ns;
                                    t.last_ns = m.log_time_ns;
                                }
                                t.first_ns = t.first_ns.min(m.log_time_ns);
                                t.last_ns = t.last_ns.max(m.log_time_ns);
                                t.count += 1;
                                ControlFlow::Continue(())
                            },
                            &mut rep,
                            None,
                        );
                        for (cid, st) in &per {
                            merge(&mut topics, *cid, st);
                        }
                    }
                },
            }
        }
        if self.message_zstd {
            // Each message is one zstd frame: count frames as other readers count chunks.
            let n: u64 = topics.values().map(|t| t.count).sum();
            *compression.entry("zstd".to_string()).or_insert(0) += n;
        }
        Ok(Summary {
            topics,
            compression,
            from_index,
        })
    }

    fn read(&mut self, filter: &Filter, sink: &mut Sink<'_>) -> Result<ReadReport> {
        let mut report = ReadReport::default();
        let conns = &self.connections;
        let mut unzstd = if self.message_zstd {
            Some(MessageZstd::new().map_err(|e| Error::Decompress {
                path: crate::reader::first_path(&self.paths).to_path_buf(),
                offset: 0,
                compression: "zstd".into(),
                detail: format!("cannot create a zstd decompressor: {e}"),
            })?)
        } else {
            None
        };
        for part in &mut self.parts {
            match part {
                Part::Sqlite(p) => {
                    if p.read(conns, filter, sink, &mut report, unzstd.as_mut())
                        .is_break()
                    {
                        break;
                    }
                }
                Part::Mcap { file, map } => {
                    if read_mcap_part(file, map, conns, filter, sink, &mut report, &mut unzstd)?
                        .is_break()
                    {
                        break;
                    }
                }
            }
        }
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::test_bags::{make_db3, read_all, tmpdir};
    use super::*;

    #[test]
    fn file_compressed_and_split_bags() {
        let d = tmpdir("zstd");
        make_db3(&d.join("b_0.db3"), 10, 10, false);
        make_db3(&d.join("b_1.db3"), 20, 10, false);
        make_db3(&d.join("b_10.db3"), 5, 10, false);
        // Split directory, no metadata: natural order 0, 1, 10.
        let mut bag = Rosbag2::open(&d).unwrap();
        assert_eq!(bag.paths().len(), 3);
        assert!(bag.paths()[2].ends_with("b_10.db3"));
        assert_eq!(bag.connections().len(), 2);
        assert_eq!(read_all(&mut bag).0.len(), 35);
        drop(bag);

        // File-level zstd compression.
        let z = tmpdir("zstd2");
        let raw = std::fs::read(d.join("b_1.db3")).unwrap();
        std::fs::write(
            z.join("b_1.db3.zstd"),
            zstd::encode_all(&raw[..], 3).unwrap(),
        )
        .unwrap();
        let meta = "rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  relative_file_paths: [b_1.db3.zstd]
  compression_format: zstd
  compression_mode: FILE
  topics_with_message_count: []
";
        std::fs::write(z.join("metadata.yaml"), meta).unwrap();
        let mut bag = Rosbag2::open(&z.join("metadata.yaml")).unwrap();
        assert_eq!(read_all(&mut bag).0.len(), 20);
        assert_eq!(bag.summary().unwrap().compression.get("zstd"), Some(&1));
        drop(bag);
        // Regression: without metadata.yaml, `detect` (the lister `ugvdata` opens through)
        // refused a directory of `.db3.zstd` parts that `open_dir` reads; one lister now.
        let bare = tmpdir("zstd-bare");
        std::fs::copy(z.join("b_1.db3.zstd"), bare.join("b_1.db3.zstd")).unwrap();
        assert_eq!(
            crate::detect::detect(&bare).unwrap(),
            Format::Rosbag2Sqlite3
        );
        let mut bag = crate::detect::open(&bare).unwrap();
        assert_eq!(crate::reader::read_all(bag.as_mut()).unwrap().0.len(), 20);
        drop(bag);
        let _ = std::fs::remove_dir_all(&bare);
        // The same rows under `compression_mode: MESSAGE`: no payload is a zstd frame, so
        // every message is skipped as damage, named once per file, and nothing is delivered.
        std::fs::write(z.join("metadata.yaml"), meta.replace("FILE", "MESSAGE")).unwrap();
        let mut bag = Rosbag2::open(&z).unwrap();
        let (got, rep) = read_all(&mut bag);
        assert!(got.is_empty());
        assert_eq!(rep.messages, 0);
        assert_eq!(rep.damage.len(), 1, "{:?}", rep.damage);
        let what = &rep.damage[0].what;
        assert!(
            what.starts_with(
                "message id 1 (topic `/b`, log time 1010 ns): payload does not decompress"
            ) && what.contains("expected a zstd frame (magic 28 b5 2f fd)")
                && what.ends_with("20 messages of this file were skipped for this reason"),
            "{what}"
        );
        assert!(rep.damage[0].path.ends_with("b_1.db3.zstd"));
        drop(bag);
        std::fs::write(
            z.join("metadata.yaml"),
            meta.replace("FILE", "MESSAGE")
                .replace("format: zstd", "format: lz4"),
        )
        .unwrap();
        let e = Rosbag2::open(&z).err().expect("lz4 is refused");
        assert!(
            e.to_string().contains("metadata.yaml: compression_mode: MESSAGE with compression_format `lz4` is not supported (expected zstd)"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&d);
        let _ = std::fs::remove_dir_all(&z);
    }
}
