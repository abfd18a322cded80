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

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use rusqlite::OpenFlags;
use serde_yaml::Value;

use crate::error::{Error, Result};
use crate::mcapfile::McapFile;
use crate::reader::{LogReader, Sink};
use crate::types::{
    Connection, Damage, DefinitionFormat, Encoding, Filter, Format, Message, ReadReport, Summary,
    TopicStats,
};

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

/// A topic as listed in `metadata.yaml`.
#[derive(Debug, Clone, PartialEq)]
pub struct BagTopic {
    /// Topic name.
    pub name: String,
    /// Message type, `pkg/msg/Type`.
    pub msg_type: String,
    /// Serialization format (`cdr`).
    pub serialization_format: String,
    /// Messages the recorder counted.
    pub message_count: u64,
    /// RIHS01 type hash (metadata v8+), empty when absent.
    pub type_description_hash: String,
}

/// One storage file as listed by `files:` (metadata v5+).
#[derive(Debug, Clone, PartialEq)]
pub struct BagFile {
    /// Path relative to the bag directory.
    pub path: String,
    /// First message time (ns).
    pub starting_time_ns: u64,
    /// Duration (ns).
    pub duration_ns: u64,
    /// Messages in the file.
    pub message_count: u64,
}

/// The fields of `metadata.yaml` (versions 1 to 9) a reader needs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BagMetadata {
    /// Metadata format version.
    pub version: u64,
    /// `sqlite3` or `mcap`.
    pub storage_identifier: String,
    /// Storage files relative to the bag directory, in bag order.
    pub relative_file_paths: Vec<String>,
    /// Per-file details (v5+; empty before).
    pub files: Vec<BagFile>,
    /// Bag start (ns since epoch).
    pub starting_time_ns: u64,
    /// Bag duration (ns).
    pub duration_ns: u64,
    /// Total messages the recorder counted.
    pub message_count: u64,
    /// Topics with their recorded counts.
    pub topics: Vec<BagTopic>,
    /// `zstd` or empty.
    pub compression_format: String,
    /// `FILE`, `MESSAGE` or empty.
    pub compression_mode: String,
    /// ROS distribution that wrote the bag (v6+), empty when absent.
    pub ros_distro: String,
    /// Free-form `custom_data` (v6+).
    pub custom_data: BTreeMap<String, String>,
}

impl BagMetadata {
    /// Parses the text of a `metadata.yaml`; `path` is for error messages.
    pub fn parse(path: &Path, text: &str) -> Result<BagMetadata> {
        let bad = |detail: String| Error::Metadata {
            path: path.to_path_buf(),
            detail,
        };
        let root: Value =
            serde_yaml::from_str(text).map_err(|e| bad(format!("invalid YAML: {e}")))?;
        let info = root.get("rosbag2_bagfile_information").ok_or_else(|| {
            bad("no `rosbag2_bagfile_information` key: not a rosbag2 metadata.yaml".into())
        })?;
        let u = |v: Option<&Value>| v.and_then(yaml_u64).unwrap_or(0);
        let st = |v: Option<&Value>| v.and_then(Value::as_str).unwrap_or("").to_string();
        let mut md = BagMetadata {
            version: u(info.get("version")),
            storage_identifier: st(info.get("storage_identifier")),
            starting_time_ns: u(info
                .get("starting_time")
                .and_then(|t| t.get("nanoseconds_since_epoch"))),
            duration_ns: u(info.get("duration").and_then(|t| t.get("nanoseconds"))),
            message_count: u(info.get("message_count")),
            compression_format: st(info.get("compression_format")),
            compression_mode: st(info.get("compression_mode")),
            ros_distro: st(info.get("ros_distro")),
            ..BagMetadata::default()
        };
        if let Some(Value::Sequence(seq)) = info.get("relative_file_paths") {
            md.relative_file_paths = seq
                .iter()
                .filter_map(|v| v.as_str().map(str::to_string))
                .collect();
        }
        if let Some(Value::Sequence(seq)) = info.get("files") {
            for f in seq {
                md.files.push(BagFile {
                    path: st(f.get("path")),
                    starting_time_ns: u(f
                        .get("starting_time")
                        .and_then(|t| t.get("nanoseconds_since_epoch"))),
                    duration_ns: u(f.get("duration").and_then(|t| t.get("nanoseconds"))),
                    message_count: u(f.get("message_count")),
                });
            }
        }
        if md.relative_file_paths.is_empty() {
            md.relative_file_paths = md
                .files
                .iter()
                .filter(|f| !f.path.is_empty())
                .map(|f| f.path.clone())
                .collect();
        }
        if let Some(Value::Sequence(seq)) = info.get("topics_with_message_count") {
            for t in seq {
                // `offered_qos_profiles` is a YAML string up to v8 and a list from v9; it is
                // not needed for reading, so its shape does not matter here.
                let tm = t.get("topic_metadata");
                md.topics.push(BagTopic {
                    name: st(tm.and_then(|m| m.get("name"))),
                    msg_type: st(tm.and_then(|m| m.get("type"))),
                    serialization_format: st(tm.and_then(|m| m.get("serialization_format"))),
                    message_count: u(t.get("message_count")),
                    type_description_hash: st(tm.and_then(|m| m.get("type_description_hash"))),
                });
            }
        }
        if let Some(Value::Mapping(m)) = info.get("custom_data") {
            for (k, v) in m {
                if let Some(k) = k.as_str() {
                    let v = match v {
                        Value::String(s) => s.clone(),
                        other => serde_yaml::to_string(other)
                            .unwrap_or_default()
                            .trim_end()
                            .to_string(),
                    };
                    md.custom_data.insert(k.to_string(), v);
                }
            }
        }
        Ok(md)
    }
}

fn yaml_u64(v: &Value) -> Option<u64> {
    match v {
        Value::Number(n) => n.as_u64().or_else(|| n.as_i64().map(|i| i.max(0) as u64)),
        Value::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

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

struct SqlitePart {
    /// Path shown in damage reports (the file as listed, possibly compressed).
    shown: PathBuf,
    db: rusqlite::Connection,
    /// topics.id -> bag connection id.
    topics: HashMap<i64, u32>,
    /// A non-empty `-wal` next to the file: its frames are not read (see module docs).
    wal_ignored: bool,
    /// Set when the file is shorter than its header says (a truncated copy or recording).
    truncated: Option<String>,
    /// Temporary copies SQLite reads instead of the input (decompressed, or cut to whole
    /// pages), deleted with the part.
    _temp: Vec<TempFile>,
}

/// A file deleted on drop.
struct TempFile(PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// A topic declared by one storage file (or metadata.yaml), before merging.
struct FileTopic {
    topic: String,
    msg_type: String,
    encoding: Encoding,
    definition: String,
    definition_format: DefinitionFormat,
    /// The storage file's own word for the format (a sqlite3 `serialization_format`, or
    /// the name of an MCAP channel's encoding) and where it says so; `None` for topics
    /// from metadata.yaml.
    declared: Option<Declared>,
}

/// What a storage file declares a topic's serialization format to be, and where.
#[derive(Clone)]
struct Declared {
    format: String,
    /// `the topics table of <file>` / `the MCAP channel in <file>`.
    place: String,
}

/// Bag-wide connection table keyed by (topic, type), ids dense in first-seen order.
#[derive(Default)]
struct Merger {
    conns: Vec<Connection>,
    by_key: HashMap<(String, String), u32>,
    /// Per connection id: the first storage declaration of its serialization format.
    declared: Vec<Option<Declared>>,
    /// Connection id -> the places where its `serialization_format` is empty.
    empty_format: BTreeMap<u32, Vec<String>>,
}

impl Merger {
    fn add(&mut self, mut t: FileTopic) -> u32 {
        let declared = t.declared.take();
        let id = self.add_conn(t);
        if let Some(d) = declared {
            if d.format.is_empty() {
                self.empty_format
                    .entry(id)
                    .or_default()
                    .push(d.place.clone());
            }
            let slot = &mut self.declared[id as usize];
            if slot.is_none() {
                *slot = Some(d);
            }
        }
        id
    }

    fn add_conn(&mut self, t: FileTopic) -> u32 {
        let key = (t.topic.clone(), t.msg_type.clone());
        if let Some(&id) = self.by_key.get(&key) {
            let c = &mut self.conns[id as usize];
            if c.definition.is_empty() && !t.definition.is_empty() {
                c.definition = t.definition;
                c.definition_format = t.definition_format;
            }
            return id;
        }
        let id = self.conns.len() as u32;
        let empty = t.definition.is_empty();
        self.conns.push(Connection {
            id,
            topic: t.topic,
            msg_type: t.msg_type,
            encoding: t.encoding,
            definition: t.definition,
            definition_format: if empty {
                DefinitionFormat::None
            } else {
                t.definition_format
            },
            md5sum: None,
        });
        self.declared.push(None);
        self.by_key.insert(key, id);
        id
    }
}

/// The encoding a rosbag2 `serialization_format` names. Empty is CDR: rosbag2 treats an
/// empty format as its default (`rmw_get_serialization_format()`, `cdr`), and real bags
/// carry it (issue #16 reports it in nebula's test bags).
fn encoding_of(serialization_format: &str) -> Encoding {
    match serialization_format {
        "cdr" | "" => Encoding::Cdr,
        _ => Encoding::Other,
    }
}

/// A format as rosbag2 means it: empty is `cdr`.
fn effective_format(serialization_format: &str) -> &str {
    if serialization_format.is_empty() {
        "cdr"
    } else {
        serialization_format
    }
}

/// The name of an MCAP channel's encoding, to compare with a `serialization_format`.
fn encoding_name(e: Encoding) -> &'static str {
    match e {
        Encoding::Cdr => "cdr",
        Encoding::Ros1 => "ros1",
        Encoding::Raw => "raw",
        Encoding::Other => "(not cdr or ros1)",
    }
}

/// `a`, `a and b`, `a, b and c`; more than `MAX` items end in `and N more`.
fn join_places(places: &[String]) -> String {
    const MAX: usize = 3;
    let mut shown: Vec<String> = places.iter().take(MAX).cloned().collect();
    if places.len() > MAX {
        shown.push(format!("{} more", places.len() - MAX));
    }
    match shown.len() {
        0 => String::new(),
        1 => shown.remove(0),
        n => format!("{} and {}", shown[..n - 1].join(", "), shown[n - 1]),
    }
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

/// Where a `relative_file_paths` entry is. Bags before metadata v4 list paths relative to
/// the bag's parent directory (`bag/bag_0.db3`), as rosbag2's own reader allows for; a bag
/// copied flat keeps only the file name. The first candidate that exists wins.
fn resolve_file(dir: &Path, rel: &str) -> PathBuf {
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

fn read_head(f: &Path) -> Result<Vec<u8>> {
    let mut file = std::fs::File::open(f).map_err(|e| Error::io(f, e))?;
    let mut head = vec![0u8; 16];
    let n = read_up_to(&mut file, &mut head).map_err(|e| Error::io(f, e))?;
    head.truncate(n);
    Ok(head)
}

fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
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

fn zstd_decoder(
    f: &Path,
) -> Result<zstd::stream::read::Decoder<'static, std::io::BufReader<std::fs::File>>> {
    let file = std::fs::File::open(f).map_err(|e| Error::io(f, e))?;
    zstd::stream::read::Decoder::new(file).map_err(|e| Error::io(f, e))
}

/// A fresh path in the temp directory ending in `name`.
fn temp_path(name: &str) -> PathBuf {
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

/// Decompresses a `.db3.zstd` into a private temporary file: SQLite needs a real file.
fn decompress_to_temp(f: &Path, inner_name: &str) -> Result<TempFile> {
    let tmp = temp_path(inner_name);
    let guard = TempFile(tmp.clone());
    let mut out = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let mut dec = zstd_decoder(f)?;
    std::io::copy(&mut dec, &mut out).map_err(|e| Error::Decompress {
        path: f.to_path_buf(),
        offset: 0,
        compression: "zstd".into(),
        detail: e.to_string(),
    })?;
    Ok(guard)
}

fn mcap_part(file: McapFile, merger: &mut Merger) -> Part {
    let map = file
        .connections()
        .iter()
        .map(|c| {
            merger.add(FileTopic {
                topic: c.topic.clone(),
                msg_type: c.msg_type.clone(),
                encoding: c.encoding,
                definition: c.definition.clone(),
                definition_format: c.definition_format,
                declared: Some(Declared {
                    format: encoding_name(c.encoding).to_string(),
                    place: format!(
                        "the MCAP channel in {}",
                        crate::reader::first_path(file.paths()).display()
                    ),
                }),
            })
        })
        .collect();
    Part::Mcap {
        file: Box::new(file),
        map,
    }
}

/// `file:` URI for SQLite with every byte outside the unreserved set percent-encoded, so
/// `?`, `#`, `%` and spaces in a path cannot be read as URI syntax.
fn sqlite_uri(path: &Path) -> String {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    };
    #[cfg(unix)]
    let bytes: Vec<u8> = {
        use std::os::unix::ffi::OsStrExt;
        abs.as_os_str().as_bytes().to_vec()
    };
    #[cfg(not(unix))]
    let bytes: Vec<u8> = {
        let s = abs.to_string_lossy().replace('\\', "/");
        // `C:/x` must become `/C:/x` in a file: URI.
        if s.starts_with('/') {
            s.into_bytes()
        } else {
            format!("/{s}").into_bytes()
        }
    };
    let mut uri = String::from("file:");
    for &b in &bytes {
        if b.is_ascii_alphanumeric() || b"-._~/".contains(&b) || (cfg!(not(unix)) && b == b':') {
            uri.push(b as char);
        } else {
            uri.push_str(&format!("%{b:02X}"));
        }
    }
    uri.push_str("?mode=ro&immutable=1");
    uri
}

fn sql_err(path: &Path, e: rusqlite::Error) -> Error {
    Error::Sqlite {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

/// Opens `real` (the file SQLite reads; `shown` is the name in messages) read-only and
/// immutable, and registers its topics.
fn open_sqlite_part(shown: &Path, real: &Path, merger: &mut Merger) -> Result<SqlitePart> {
    let head = read_head(real)?;
    if !head.starts_with(SQLITE_MAGIC) {
        return Err(Error::Malformed {
            path: shown.to_path_buf(),
            offset: 0,
            what: format!(
                "not an SQLite 3 database (expected header `SQLite format 3`, found {})",
                crate::util::hex_prefix(&head, 16)
            ),
        });
    }
    let truncated = truncation(real)?;
    let mut temps = Vec::new();
    let mut real = real.to_path_buf();
    if let Some((_, page_size)) = &truncated {
        let len = std::fs::metadata(&real)
            .map_err(|e| Error::io(&real, e))?
            .len();
        if len % page_size != 0 {
            // SQLite rounds a partial last page up and zero-fills it, which would hand out
            // rows whose bytes are partly zeros. Read a copy cut to whole pages instead.
            let name = real.file_name().map(|n| n.to_string_lossy().into_owned());
            let tmp = temp_path(&name.unwrap_or_default());
            let guard = TempFile(tmp.clone());
            let mut src = std::fs::File::open(&real).map_err(|e| Error::io(&real, e))?;
            let mut dst = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
            std::io::copy(&mut (&mut src).take(len - len % page_size), &mut dst)
                .map_err(|e| Error::io(&tmp, e))?;
            temps.push(guard);
            real = tmp;
        }
    }
    let db = rusqlite::Connection::open_with_flags(
        sqlite_uri(&real),
        OpenFlags::SQLITE_OPEN_READ_ONLY
            | OpenFlags::SQLITE_OPEN_URI
            | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(|e| sql_err(shown, e))?;
    if truncated.is_some() {
        // SQLite refuses a file shorter than its header's page count as corrupt unless
        // writable_schema is on; then it uses the pages present. The connection stays
        // read-only/immutable, so nothing can be written.
        db.execute_batch("PRAGMA writable_schema = ON")
            .map_err(|e| sql_err(shown, e))?;
    }
    let has_table = |name: &str| -> bool {
        db.query_row(
            "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?1",
            [name],
            |_| Ok(()),
        )
        .is_ok()
    };
    let mut defs: HashMap<String, (String, DefinitionFormat)> = HashMap::new();
    if has_table("message_definitions") {
        let mut st = db
            .prepare(
                "SELECT topic_type, encoding, encoded_message_definition \
                 FROM message_definitions ORDER BY id",
            )
            .map_err(|e| sql_err(shown, e))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                ))
            })
            .map_err(|e| sql_err(shown, e))?;
        for row in rows {
            let (ty, enc, def) = row.map_err(|e| sql_err(shown, e))?;
            let fmt = match enc.as_str() {
                _ if def.is_empty() => DefinitionFormat::None,
                "ros2msg" => DefinitionFormat::Ros2Msg,
                "ros2idl" => DefinitionFormat::Ros2Idl,
                _ => DefinitionFormat::None,
            };
            let def = if fmt == DefinitionFormat::None {
                String::new()
            } else {
                def
            };
            defs.entry(ty).or_insert((def, fmt));
        }
    }
    let mut topics = HashMap::new();
    {
        let mut st = db
            .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
            .map_err(|e| sql_err(shown, e))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, String>(3)?,
                ))
            })
            .map_err(|e| sql_err(shown, e))?;
        for row in rows {
            let (id, name, ty, ser) = row.map_err(|e| sql_err(shown, e))?;
            let (definition, definition_format) = defs
                .get(&ty)
                .cloned()
                .unwrap_or((String::new(), DefinitionFormat::None));
            let encoding = encoding_of(&ser);
            let cid = merger.add(FileTopic {
                topic: name,
                msg_type: ty,
                encoding,
                definition,
                definition_format,
                declared: Some(Declared {
                    format: ser,
                    place: format!("the topics table of {}", shown.display()),
                }),
            });
            topics.insert(id, cid);
        }
    }
    let mut wal = shown.as_os_str().to_owned();
    wal.push("-wal");
    let wal_ignored = std::fs::metadata(PathBuf::from(wal)).is_ok_and(|m| m.len() > 0);
    Ok(SqlitePart {
        shown: shown.to_path_buf(),
        db,
        topics,
        wal_ignored,
        truncated: truncated.map(|t| t.0),
        _temp: temps,
    })
}

/// Compares the database size the header declares with the file's, when the header's
/// size field is valid (change counter == version-valid-for, as SQLite requires).
/// Returns the damage text and the page size.
fn truncation(path: &Path) -> Result<Option<(String, u64)>> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut h = [0u8; 100];
    let n = read_up_to(&mut f, &mut h).map_err(|e| Error::io(path, e))?;
    let len = f.metadata().map_err(|e| Error::io(path, e))?.len();
    if n < 100 {
        return Ok(Some((
            format!("file is {len} bytes, shorter than the 100-byte SQLite header"),
            512,
        )));
    }
    let be32 = |o: usize| u32::from_be_bytes([h[o], h[o + 1], h[o + 2], h[o + 3]]);
    let page_size = match u16::from_be_bytes([h[16], h[17]]) {
        1 => 65536u64,
        p => u64::from(p),
    };
    let pages = u64::from(be32(28));
    if pages == 0 || be32(24) != be32(92) {
        return Ok(None);
    }
    let declared = pages * page_size;
    Ok((declared > len).then(|| {
        (
            format!(
            "database file is {len} bytes but its header declares {pages} pages of {page_size} \
             bytes ({declared} bytes): truncated; rows on missing pages are lost"
            ),
            page_size,
        )
    }))
}

fn sqlite_damage(path: &Path, what: String) -> Damage {
    // SQLite does not say where in the file a page is bad; offset 0 + the row id in `what`.
    Damage {
        path: path.to_path_buf(),
        offset: 0,
        what,
    }
}

impl SqlitePart {
    /// Per topic id: count, min and max timestamp.
    fn stats(&self) -> rusqlite::Result<Vec<(i64, u64, i64, i64)>> {
        let mut st = self.db.prepare(
            "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages \
             GROUP BY topic_id",
        )?;
        let rows = st.query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, i64>(1)?.max(0) as u64,
                r.get::<_, i64>(2)?,
                r.get::<_, i64>(3)?,
            ))
        })?;
        rows.collect()
    }

    /// Streams messages in row-id order. On an SQLite error the read resumes past the last
    /// good row, skipping ever larger id ranges until a read succeeds or ids run out: a bad
    /// page loses the rows on it, not the rest of the file. With `unzstd` (compression_mode
    /// MESSAGE) every payload is decompressed; one that does not decompress is skipped and
    /// reported as damage.
    fn read(
        &self,
        conns: &[Connection],
        filter: &Filter,
        sink: &mut Sink<'_>,
        report: &mut ReadReport,
        unzstd: Option<&mut MessageZstd>,
    ) -> ControlFlow<()> {
        let mut bad = BadFrames::default();
        let flow = self.read_rows(conns, filter, sink, report, unzstd, &mut bad);
        bad.report(&self.shown, report);
        flow
    }

    fn read_rows(
        &self,
        conns: &[Connection],
        filter: &Filter,
        sink: &mut Sink<'_>,
        report: &mut ReadReport,
        mut unzstd: Option<&mut MessageZstd>,
        bad: &mut BadFrames,
    ) -> ControlFlow<()> {
        if let Some(t) = &self.truncated {
            report.damage.push(sqlite_damage(&self.shown, t.clone()));
        }
        if self.wal_ignored {
            report.damage.push(sqlite_damage(
                &self.shown,
                "a non-empty -wal file lies next to this database (recording not closed \
                 cleanly?); its uncheckpointed messages were not read, since the file is \
                 opened read-only/immutable"
                    .into(),
            ));
        }
        let ids: Vec<(i64, u32)> = self
            .topics
            .iter()
            .filter(|(_, &cid)| filter.accepts_topic(&conns[cid as usize].topic))
            .map(|(&t, &c)| (t, c))
            .collect();
        if ids.is_empty() {
            return ControlFlow::Continue(());
        }
        let topic_of: HashMap<i64, u32> = ids.iter().copied().collect();
        let all_topics = ids.len() == self.topics.len();
        let mut sql =
            String::from("SELECT id, topic_id, timestamp, data FROM messages WHERE id > ?1");
        if !all_topics {
            let list: Vec<String> = ids.iter().map(|(t, _)| t.to_string()).collect();
            sql.push_str(&format!(" AND topic_id IN ({})", list.join(",")));
        }
        let start = filter
            .start_ns
            .map(|s| i64::try_from(s).unwrap_or(i64::MAX));
        let end = filter.end_ns.and_then(|e| i64::try_from(e).ok());
        if let Some(s) = start {
            sql.push_str(&format!(" AND timestamp >= {s}"));
        }
        if let Some(e) = end {
            sql.push_str(&format!(" AND timestamp < {e}"));
        }
        sql.push_str(" ORDER BY id");

        let max_id: Option<i64> = self
            .db
            .query_row("SELECT MAX(id) FROM messages", [], |r| r.get(0))
            .ok()
            .flatten();
        let mut after = i64::MIN;
        let mut last_good: Option<i64> = None;
        let mut skip: i64 = 1;
        let mut failure: Option<(Option<i64>, String)> = None;
        loop {
            let mut progressed = false;
            let res = (|| -> rusqlite::Result<ControlFlow<()>> {
                let mut st = self.db.prepare_cached(&sql)?;
                let mut rows = st.query([after])?;
                while let Some(row) = rows.next()? {
                    let id: i64 = row.get(0)?;
                    let topic: i64 = row.get(1)?;
                    let ts: i64 = row.get(2)?;
                    last_good = Some(id);
                    progressed = true;
                    let Some(&cid) = topic_of.get(&topic) else {
                        continue;
                    };
                    let data = match row.get_ref(3)? {
                        rusqlite::types::ValueRef::Blob(b) => b,
                        rusqlite::types::ValueRef::Text(t) => t,
                        _ => &[],
                    };
                    let data = match unzstd.as_deref_mut() {
                        None => data,
                        Some(z) => match z.decompress(data) {
                            Ok(d) => d,
                            Err(e) => {
                                bad.note(
                                    || {
                                        format!(
                                            "message id {id} (topic `{}`, log time {ts} ns)",
                                            conns[cid as usize].topic
                                        )
                                    },
                                    e,
                                );
                                continue;
                            }
                        },
                    };
                    report.messages += 1;
                    let flow = sink(Message {
                        connection: cid,
                        log_time_ns: ts.max(0) as u64,
                        data: Cow::Borrowed(data),
                    });
                    if flow.is_break() {
                        return Ok(ControlFlow::Break(()));
                    }
                }
                Ok(ControlFlow::Continue(()))
            })();
            match res {
                Ok(flow) => {
                    if let Some((from, e)) = failure.take() {
                        report.damage.push(sqlite_damage(
                            &self.shown,
                            format!(
                                "rows after message id {} unreadable ({e}); reading resumed \
                                 after id {after}",
                                from.map_or("(start)".to_string(), |i| i.to_string())
                            ),
                        ));
                    }
                    return flow;
                }
                Err(e) => {
                    if progressed {
                        skip = 1;
                    }
                    if failure.is_none() {
                        failure = Some((last_good, e.to_string()));
                    }
                    let base = last_good.unwrap_or(0).max(after);
                    after = base.saturating_add(skip);
                    skip = skip.saturating_mul(2);
                    if max_id.is_none_or(|m| after >= m) || skip > (1 << 40) {
                        let (from, e) = failure.take().expect("set above");
                        report.damage.push(sqlite_damage(
                            &self.shown,
                            format!(
                                "rows after message id {} unreadable ({e}); reading stopped",
                                from.map_or("(start)".to_string(), |i| i.to_string())
                            ),
                        ));
                        return ControlFlow::Continue(());
                    }
                }
            }
        }
    }
}

/// Decompresses the per-message zstd frames of `compression_mode: MESSAGE` into one reused
/// buffer (no allocation per message once it has grown).
struct MessageZstd {
    dec: zstd::bulk::Decompressor<'static>,
    buf: Vec<u8>,
}

/// Largest content a single message frame may declare (CDR lengths are 32-bit).
const MAX_MESSAGE_BYTES: u64 = u32::MAX as u64;

impl MessageZstd {
    fn new() -> std::io::Result<MessageZstd> {
        Ok(MessageZstd {
            dec: zstd::bulk::Decompressor::new()?,
            buf: Vec::new(),
        })
    }

    /// The decompressed payload, or what was wrong with the frame.
    fn decompress(&mut self, frame: &[u8]) -> std::result::Result<&[u8], String> {
        if !frame.starts_with(ZSTD_MAGIC) {
            return Err(format!(
                "expected a zstd frame (magic 28 b5 2f fd), found {}",
                if frame.is_empty() {
                    "an empty payload".to_string()
                } else {
                    crate::util::hex_prefix(frame, 8)
                }
            ));
        }
        self.buf.clear();
        match zstd::zstd_safe::get_frame_content_size(frame) {
            Ok(Some(n)) if n > MAX_MESSAGE_BYTES => {
                return Err(format!(
                    "zstd frame declares {n} bytes of content, more than a message can hold \
                     ({MAX_MESSAGE_BYTES})"
                ))
            }
            Ok(Some(n)) => {
                self.buf
                    .try_reserve(n as usize)
                    .map_err(|e| format!("cannot allocate {n} bytes for the message: {e}"))?;
                if self.dec.decompress_to_buffer(frame, &mut self.buf).is_ok() {
                    return Ok(&self.buf);
                }
                // Concatenated frames or a wrong size field: the streaming decoder says
                // which, or reads it anyway.
                self.buf.clear();
            }
            Ok(None) | Err(_) => {}
        }
        zstd::stream::copy_decode(frame, &mut self.buf)
            .map_err(|e| format!("zstd decompression failed: {e}"))?;
        Ok(&self.buf)
    }
}

/// Messages of one storage file whose zstd frame did not decompress: the first is named,
/// the rest counted, in one damage entry.
#[derive(Default)]
struct BadFrames {
    first: Option<(String, String)>,
    count: u64,
}

impl BadFrames {
    fn note(&mut self, record: impl FnOnce() -> String, err: String) {
        self.count += 1;
        if self.first.is_none() {
            self.first = Some((record(), err));
        }
    }

    fn report(&self, path: &Path, report: &mut ReadReport) {
        if let Some((record, err)) = &self.first {
            let more = if self.count > 1 {
                format!(
                    "; {} messages of this file were skipped for this reason",
                    self.count
                )
            } else {
                String::new()
            };
            report.damage.push(Damage {
                path: path.to_path_buf(),
                offset: 0,
                what: format!(
                    "{record}: payload does not decompress (the bag declares \
                     compression_mode: MESSAGE, zstd): {err}; message skipped{more}"
                ),
            });
        }
    }
}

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
                    let mut broke = false;
                    let mut bad = BadFrames::default();
                    let z = &mut unzstd;
                    let r = file.read(filter, &mut |m: Message<'_>| {
                        let connection = map[m.connection as usize];
                        let flow = match z.as_mut() {
                            None => sink(Message { connection, ..m }),
                            Some(z) => match z.decompress(&m.data) {
                                Ok(d) => sink(Message {
                                    connection,
                                    log_time_ns: m.log_time_ns,
                                    data: Cow::Borrowed(d),
                                }),
                                Err(e) => {
                                    bad.note(
                                        || {
                                            format!(
                                                "message at log time {} ns (topic `{}`)",
                                                m.log_time_ns, conns[connection as usize].topic
                                            )
                                        },
                                        e,
                                    );
                                    return ControlFlow::Continue(());
                                }
                            },
                        };
                        broke |= flow.is_break();
                        flow
                    })?;
                    bad.report(crate::reader::first_path(file.paths()), &mut report);
                    // Skipped frames were counted by the MCAP reader as delivered.
                    report.messages += r.messages.saturating_sub(bad.count);
                    report.scanned |= r.scanned;
                    report.damage.extend(r.damage);
                    report.repaired.extend(r.repaired);
                    for (k, v) in r.skipped {
                        *report.skipped.entry(k).or_insert(0) += v;
                    }
                    if broke {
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
    use super::*;

    fn tmpdir(tag: &str) -> PathBuf {
        use std::sync::atomic::{AtomicU64, Ordering};
        static N: AtomicU64 = AtomicU64::new(0);
        let d = std::env::temp_dir().join(format!(
            "ugv-rosbag2-test-{}-{tag}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Writes a small rosbag2-style db3 with `n` messages of `size` bytes on two topics.
    fn make_db3(path: &Path, n: i64, size: usize, wal: bool) {
        let db = rusqlite::Connection::open(path).unwrap();
        if wal {
            db.query_row("PRAGMA journal_mode=WAL", [], |_| Ok(()))
                .unwrap();
        }
        db.execute_batch(
            "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
             INSERT INTO schema VALUES (3, 'humble');
             CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
               serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
             INSERT INTO topics VALUES (1, '/a', 'std_msgs/msg/String', 'cdr', '');
             INSERT INTO topics VALUES (2, '/b', 'std_msgs/msg/Int32', 'cdr', '');
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
               timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
        )
        .unwrap();
        // One transaction: per-row commits would fsync hundreds of times.
        db.execute_batch("BEGIN").unwrap();
        for i in 1..=n {
            let data: Vec<u8> = (0..size).map(|k| (k as i64 * 31 + i) as u8).collect();
            db.execute(
                "INSERT INTO messages VALUES (?1, ?2, ?3, ?4)",
                rusqlite::params![i, 1 + (i % 2), 1000 + i * 10, data],
            )
            .unwrap();
        }
        db.execute_batch("COMMIT").unwrap();
    }

    fn read_all(bag: &mut Rosbag2) -> (Vec<(u32, u64, Vec<u8>)>, ReadReport) {
        crate::reader::read_all(bag).unwrap()
    }

    #[test]
    fn uri_escapes_special_characters() {
        let u = sqlite_uri(Path::new("/tmp/a b/c?d#e%f.db3"));
        assert_eq!(u, "file:/tmp/a%20b/c%3Fd%23e%25f.db3?mode=ro&immutable=1");
    }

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

    #[test]
    fn metadata_versions_parse() {
        let v9 = "rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration: {nanoseconds: 10}
  starting_time: {nanoseconds_since_epoch: 5}
  message_count: 3
  topics_with_message_count:
    - topic_metadata:
        name: /x
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 10
        type_description_hash: RIHS01_ab
      message_count: 3
  compression_format: ''
  compression_mode: ''
  relative_file_paths: [x_0.mcap]
  files:
    - path: x_0.mcap
      starting_time: {nanoseconds_since_epoch: 5}
      duration: {nanoseconds: 10}
      message_count: 3
  custom_data: {who: me}
  ros_distro: jazzy
";
        let md = BagMetadata::parse(Path::new("m.yaml"), v9).unwrap();
        assert_eq!(md.version, 9);
        assert_eq!(md.relative_file_paths, ["x_0.mcap"]);
        assert_eq!(md.files[0].message_count, 3);
        assert_eq!(md.topics[0].type_description_hash, "RIHS01_ab");
        assert_eq!(md.custom_data["who"], "me");
        assert_eq!(md.ros_distro, "jazzy");
        let v4 = "rosbag2_bagfile_information:
  version: 4
  storage_identifier: sqlite3
  relative_file_paths: [t.db3]
  duration: {nanoseconds: 1}
  starting_time: {nanoseconds_since_epoch: 2}
  message_count: 0
  topics_with_message_count: []
  custom_data: ~
";
        let md = BagMetadata::parse(Path::new("m.yaml"), v4).unwrap();
        assert_eq!((md.version, md.starting_time_ns), (4, 2));
        assert!(md.custom_data.is_empty());
        assert!(BagMetadata::parse(Path::new("m.yaml"), "foo: 1").is_err());
        assert!(BagMetadata::parse(Path::new("m.yaml"), ":\n- [").is_err());
    }

    #[test]
    fn reads_synthetic_db3_and_leaves_no_side_files() {
        let d = tmpdir("wal");
        let p = d.join("bag_0.db3");
        make_db3(&p, 50, 100, true);
        let before: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(
            before,
            std::slice::from_ref(&p),
            "WAL writer left side files"
        );
        let mut bag = Rosbag2::open(&p).unwrap();
        assert_eq!(bag.format(), Format::Rosbag2Sqlite3);
        assert_eq!(bag.connections().len(), 2);
        assert_eq!(bag.ros_distro(), Some("humble"));
        let (got, rep) = read_all(&mut bag);
        assert_eq!(got.len(), 50);
        assert!(rep.damage.is_empty());
        let s = bag.summary().unwrap();
        assert_eq!(s.topics[&0].count + s.topics[&1].count, 50);
        assert!(s.from_index);
        let mut n = 0;
        bag.read(
            &Filter {
                topics: Some(vec!["/a".into()]),
                start_ns: Some(1100),
                end_ns: Some(1300),
            },
            &mut |m: Message<'_>| {
                // Connection ids follow the topics table: /a (id 1) is 0.
                assert_eq!(m.connection, 0);
                n += 1;
                ControlFlow::Continue(())
            },
        )
        .unwrap();
        assert_eq!(n, 10);
        drop(bag);
        let after: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(after, [p]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn truncated_db3_delivers_what_it_can() {
        let d = tmpdir("trunc");
        let p = d.join("big.db3");
        make_db3(&p, 400, 3000, false);
        let full = std::fs::read(&p).unwrap();
        let mut orig = {
            let mut b = Rosbag2::open_db3(&p).unwrap();
            read_all(&mut b).0
        };
        orig.sort();
        for frac in [0.3, 0.5, 0.7, 0.9, 0.99] {
            let cut = (full.len() as f64 * frac) as usize;
            let q = d.join(format!("cut_{cut}.db3"));
            std::fs::write(&q, &full[..cut]).unwrap();
            match Rosbag2::open_db3(&q) {
                Ok(mut b) => {
                    let (got, rep) = read_all(&mut b);
                    eprintln!(
                        "cut at {frac}: {} of {} messages, damage {:?}",
                        got.len(),
                        orig.len(),
                        rep.damage.iter().map(|d| &d.what).collect::<Vec<_>>()
                    );
                    for m in &got {
                        assert!(
                            orig.binary_search(m).is_ok(),
                            "delivered a message not in the original: {:?} {:?}",
                            (m.0, m.1, m.2.len(), &m.2[..8]),
                            orig.iter().find(|o| o.1 == m.1).map(|o| (
                                o.0,
                                o.1,
                                o.2.len(),
                                o.2[..8].to_vec()
                            ))
                        );
                    }
                    assert!(
                        got.len() < orig.len(),
                        "a cut file cannot hold every message"
                    );
                    if got.len() < orig.len() {
                        assert!(
                            !rep.damage.is_empty(),
                            "lost messages without damage at {frac}"
                        );
                    }
                    let _ = b.summary().unwrap();
                }
                Err(e) => {
                    eprintln!("cut at {frac}: open failed: {e}");
                    assert!(matches!(e, Error::Sqlite { .. }), "{e}")
                }
            }
        }
        // A page of garbage in the middle: rows on it are lost, the rest are read.
        let mut bad = full.clone();
        let page = 4096 * (full.len() / 4096 / 2);
        bad[page..page + 4096].fill(0xA5);
        let q = d.join("garbled.db3");
        std::fs::write(&q, &bad).unwrap();
        let mut b = Rosbag2::open_db3(&q).unwrap();
        let (got, rep) = read_all(&mut b);
        eprintln!(
            "garbled page: {} of {} messages, damage {:?}",
            got.len(),
            orig.len(),
            rep.damage.iter().map(|d| &d.what).collect::<Vec<_>>()
        );
        assert!(got.len() < orig.len() && got.len() > orig.len() / 2 + 10);
        assert!(got.iter().all(|m| orig.binary_search(m).is_ok()));
        assert!(!rep.damage.is_empty());

        std::fs::write(d.join("junk.db3"), b"definitely not sqlite").unwrap();
        assert!(Rosbag2::open_db3(&d.join("junk.db3")).is_err());
        let _ = std::fs::remove_dir_all(&d);
    }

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
