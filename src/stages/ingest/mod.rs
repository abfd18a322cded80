//! `ugvdata ingest`: raw logs of one drive → a normalised, indexed drive store.
//!
//! One pass over every input: small streams become Parquet tables, heavy payloads go to
//! blob files, and the manifest records sources (size, sha256), streams (role, clock,
//! counts, rates, gaps) and damage. Output is assembled in a temporary directory and renamed
//! into place, so a failed ingest leaves nothing that looks finished.

pub mod payloads;
pub mod roles;
pub mod rows;
pub mod stats;

use std::collections::{BTreeMap, BTreeSet};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use ugv_formats::msg::{decode_typed, TypedKind};
use ugv_formats::{Connection, Filter, Format, LogReader};

use crate::config::{Clock, IngestConfig, Role};
use crate::hash::{sha256_file_unless, Sha256Hex};
use crate::output::{OutputError, OutputKind, Staging};
use crate::store::blob::{BlobError, BlobWriter};
use crate::store::manifest::*;
use crate::store::table::{TableError, TableWriter};
use roles::RoleSource;
use rows::Kind;
use stats::TimeStats;

/// Decode errors quoted in full in the manifest per stream (all are counted).
const QUOTED_DECODE_ERRORS: u64 = 3;

/// Bytes of rows buffered across all of a drive's tables before the fullest is written out.
/// Each table alone writes a row group at 65,536 rows or ~4 MB, so an hour-long drive held
/// ~4 MB in each of its busy streams where a 10-minute one had not filled them yet: ingest's
/// peak RSS was 56 MiB for 10 minutes and 88–164 MiB for an hour.
const TABLE_BUDGET: usize = 8 << 20;
/// Messages between two checks of [`TABLE_BUDGET`].
const BUDGET_EVERY: u64 = 512;

/// Writes out the fullest tables until the buffered rows fit half the budget.
fn keep_tables_within_budget(plans: &mut [Plan]) -> Result<(), TableError> {
    let mut total: usize = plans.iter().map(|p| p.table.buffered_bytes()).sum();
    while total > TABLE_BUDGET {
        let fullest = plans
            .iter_mut()
            .max_by_key(|p| p.table.buffered_bytes())
            .expect("a budget is exceeded only with tables");
        total -= fullest.table.buffered_bytes();
        fullest.table.write_buffered()?;
        if total <= TABLE_BUDGET / 2 {
            break;
        }
    }
    Ok(())
}

/// What can stop an ingest.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// An input could not be opened or read at all.
    #[error(transparent)]
    Input(#[from] ugv_formats::Error),
    /// Writing a table failed.
    #[error(transparent)]
    Table(#[from] TableError),
    /// Writing a blob file failed.
    #[error(transparent)]
    Blob(#[from] BlobError),
    /// File system trouble on the output side.
    #[error("{path}: {source}")]
    Io {
        /// Output file or directory the operation was on.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The output cannot be written (exists, busy, not replaceable).
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The same file given twice, or a file inside a bag directory also given.
    #[error("{0}")]
    DuplicateInput(String),
    /// Nothing to do.
    #[error("no inputs given")]
    NoInputs,
    /// An input's size changed between reading and hashing it.
    #[error("{}: {read} bytes when it was read, {hashed} when it was hashed: the log changed during the ingest; ingest it again once it is complete", path.display())]
    InputChanged {
        /// The input file.
        path: PathBuf,
        /// Its size when its messages were read.
        read: u64,
        /// Its size when it was hashed.
        hashed: u64,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> IngestError + '_ {
    move |source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What to ingest and how.
pub struct IngestRequest<'a> {
    /// The files (or rosbag2 directories) of one recording.
    pub inputs: &'a [PathBuf],
    /// The drive directory to create.
    pub out: &'a Path,
    /// The `[ingest]` config.
    pub config: &'a IngestConfig,
    /// Only these topics, when given.
    pub topics: Option<&'a [String]>,
    /// Replace an existing drive directory.
    pub force: bool,
    /// Copy every payload into the store instead of referencing the inputs' bytes.
    pub copy_payloads: bool,
}

/// A finished ingest.
pub struct IngestOutcome {
    /// The manifest as written.
    pub manifest: DriveManifest,
    /// Where it was written.
    pub dir: PathBuf,
}

struct Plan {
    name: String,
    role: Role,
    role_source: RoleSource,
    kind: Kind,
    typed: Option<TypedKind>,
    /// A raw stream whose type starts with a `std_msgs/Header`: its stamp is indexed.
    raw_header: bool,
    sources: Vec<usize>,
    conn: Connection,
    table: TableWriter,
    blob: Option<BlobWriter>,
    log: TimeStats,
    header: TimeStats,
    count: u64,
    rows: u64,
    decode_errors: u64,
    quoted_errors: Vec<String>,
}

fn open_input(path: &Path, cfg: &IngestConfig) -> Result<Box<dyn LogReader>, IngestError> {
    let mut r = open_reader(path, cfg)?;
    // Both cores are busy already (the input hash, chunk compression): faulting stored
    // chunks in on a third thread made the 1.17 GB bag's ingest 20 % slower.
    r.set_prefault(false);
    Ok(r)
}

fn open_reader(path: &Path, cfg: &IngestConfig) -> Result<Box<dyn LogReader>, IngestError> {
    Ok(ugv_formats::open_with(path, &cfg.open_options())?)
}

fn kind_of(conn: &Connection) -> (Kind, Option<TypedKind>) {
    match conn.msg_type.as_str() {
        "velodyne/DataPacket" => (Kind::PcapData, None),
        "velodyne/PositionPacket" => (Kind::PcapPosition, None),
        _ => match TypedKind::of(conn) {
            Some(t) => (Kind::of_typed(t), Some(t)),
            None => (Kind::Raw, None),
        },
    }
}

/// Whether `conn`'s type's first field is a `std_msgs/Header` (from the log's definition, or
/// the built-in one when the log carries none).
fn leads_with_header(conn: &Connection) -> bool {
    use ugv_formats::msg::{builtin_definition, parse_definition, FieldType};
    use ugv_formats::types::DefinitionFormat;
    let registry = match conn.definition_format {
        DefinitionFormat::None => builtin_definition(&conn.msg_type)
            .and_then(|d| parse_definition(&conn.msg_type, &d, DefinitionFormat::Ros2Msg).ok()),
        f => parse_definition(&conn.msg_type, &conn.definition, f).ok(),
    };
    registry.is_some_and(|r| {
        r.main()
            .fields
            .first()
            .is_some_and(|f| matches!(&f.ty, FieldType::Message(n) if n == "std_msgs/Header"))
    })
}

fn unique_name(base: &str, taken: &BTreeMap<String, usize>) -> String {
    if !taken.contains_key(base) {
        return base.to_string();
    }
    (2..)
        .map(|i| format!("{base}_{i}"))
        .find(|n| !taken.contains_key(n))
        .unwrap()
}

/// A drive store, recognised by its `drive.json`.
pub const OUTPUT: OutputKind = OutputKind {
    command: "ingest",
    manifest: "drive.json",
    recognise: is_drive_manifest,
};

fn is_drive_manifest(v: &serde_json::Value) -> bool {
    READABLE_DRIVE_SCHEMAS.iter().any(|s| v["schema"] == *s)
}

/// Runs an ingest; progress goes to `bar` (pass a hidden bar to stay quiet).
pub fn ingest(req: &IngestRequest<'_>, bar: &ProgressBar) -> Result<IngestOutcome, IngestError> {
    begin(req, bar)?.finish()
}

/// Reads the inputs into a staged drive store and returns while their sha256s are still
/// being computed (on another thread): the store can be read at [`Pending::staged`] (a later
/// stage can start on it, `build-dataset --ingest`), and [`Pending::finish`] waits for the
/// hashes and publishes it. Dropping a `Pending` removes the staged store.
pub fn begin(req: &IngestRequest<'_>, bar: &ProgressBar) -> Result<Pending, IngestError> {
    if req.inputs.is_empty() {
        return Err(IngestError::NoInputs);
    }
    let staging = Staging::begin(req.out, OUTPUT, req.force, req.inputs)?;
    let cfg = req.config;
    let mut readers = Vec::new();
    for p in req.inputs {
        readers.push(open_input(p, cfg)?);
    }
    refuse_duplicates(req.inputs, &readers)?;

    let tmp = staging.dir().to_path_buf();
    std::fs::create_dir_all(tmp.join("tables")).map_err(io_err(&tmp))?;
    std::fs::create_dir_all(tmp.join("blobs")).map_err(io_err(&tmp))?;
    let drive_files =
        payloads::DriveFiles::new(readers.iter().map(|r| source_files(r.as_ref())).collect());
    // Hash the inputs on another core while this one parses them.
    let lists = drive_files.lists().to_vec();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop_hash = stop.clone();
    let hasher = std::thread::Builder::new()
        .name("ingest-sha256".into())
        .spawn(move || hash_files(&lists, &stop_hash))
        .map_err(io_err(&tmp))?;
    let hashing = Hashing {
        thread: Some(hasher),
        stop,
    };
    let manifest = read_into(req, &mut readers, &drive_files, &tmp, bar)?;
    Ok(Pending {
        staging,
        manifest: Some(manifest),
        hashing,
        out: req.out.to_path_buf(),
    })
}

/// The hash thread; stopped when dropped before it is joined (an ingest that failed, or a
/// pending store dropped unpublished).
struct Hashing {
    thread: Option<std::thread::JoinHandle<Result<Vec<Vec<Hashed>>, IngestError>>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Hashing {
    fn join(mut self) -> Result<Vec<Vec<Hashed>>, IngestError> {
        self.thread
            .take()
            .expect("joined once")
            .join()
            .expect("hash thread")
    }
}

impl Drop for Hashing {
    fn drop(&mut self) {
        if let Some(t) = self.thread.take() {
            self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
            let _ = t.join();
        }
    }
}

/// A drive store whose tables and blobs are written, waiting for its inputs' sha256s.
pub struct Pending {
    staging: Staging,
    /// The manifest with every input's sha256 still empty (written so as `drive.json`);
    /// taken by `finish`.
    manifest: Option<DriveManifest>,
    hashing: Hashing,
    out: PathBuf,
}

impl Pending {
    /// Where the store can be read before it is published (`drive.json` lacks the hashes).
    pub fn staged(&self) -> &Path {
        self.staging.dir()
    }

    /// Waits for the hashes, writes the final `drive.json` and publishes the store.
    pub fn finish(mut self) -> Result<IngestOutcome, IngestError> {
        let hashed = self.hashing.join()?;
        let mut manifest = self
            .manifest
            .take()
            .expect("a pending ingest is finished once");
        for (s, files) in manifest.sources.iter_mut().zip(hashed) {
            for (f, h) in s.files.iter_mut().zip(files) {
                if h.size != f.size {
                    // The file grew or shrank while it was read: what the tables hold and
                    // what the hash covers would be two different files.
                    return Err(IngestError::InputChanged {
                        path: h.path,
                        read: f.size,
                        hashed: h.size,
                    });
                }
                f.sha256 = h.sha256;
            }
        }
        manifest.inputs_hash = drive_inputs_hash(&manifest.config, &manifest.sources);
        write_manifest(self.staging.dir(), &manifest)?;
        refuse_equal_content(&manifest)?;
        self.staging.publish()?;
        Ok(IngestOutcome {
            manifest,
            dir: self.out,
        })
    }
}

/// An input file as hashed.
#[derive(Debug)]
struct Hashed {
    path: PathBuf,
    size: u64,
    sha256: String,
}

/// Threads hashing a drive's files at most (a rosbag2 drive split into many files hashes in
/// parallel; one file is one SHA-256 stream, which no number of threads shortens).
const HASH_THREADS: usize = 4;

/// (size, sha256) of every input file, per source: the files are taken in order by up to
/// [`HASH_THREADS`] threads; the first error in file order is reported, and stops the others.
fn hash_files(
    lists: &[Vec<PathBuf>],
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Vec<Vec<Hashed>>, IngestError> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let files: Vec<&PathBuf> = lists.iter().flatten().collect();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, HASH_THREADS)
        .min(files.len().max(1));
    let next = AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<Result<Hashed, IngestError>>>> =
        files.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(f) = files.get(i) else { break };
                let r = sha256_file_unless(f, stop)
                    .map_err(io_err(f))
                    .map(|(size, sha256)| Hashed {
                        path: f.to_path_buf(),
                        size,
                        sha256,
                    });
                if r.is_err() {
                    stop.store(true, Ordering::Relaxed);
                }
                *results[i].lock().expect("hash result") = Some(r);
            });
        }
    });
    let done: Vec<Option<Result<Hashed, IngestError>>> = results
        .into_iter()
        .map(|m| m.into_inner().expect("hash result"))
        .collect();
    let stopped = |e: &IngestError| matches!(e, IngestError::Io { source, .. } if source.kind() == std::io::ErrorKind::Interrupted);
    // The failure that stopped the others is the one reported (the first in file order).
    if let Some(i) = done
        .iter()
        .position(|r| matches!(r, Some(Err(e)) if !stopped(e)))
    {
        return Err(done
            .into_iter()
            .nth(i)
            .flatten()
            .expect("an error")
            .unwrap_err());
    }
    let mut done = done.into_iter();
    let mut out = Vec::with_capacity(lists.len());
    for l in lists {
        let mut v = Vec::with_capacity(l.len());
        for f in l {
            match done.next().flatten() {
                Some(r) => v.push(r?),
                // Not reached: stopped from outside before its turn.
                None => {
                    return Err(IngestError::Io {
                        path: f.clone(),
                        source: std::io::Error::new(
                            std::io::ErrorKind::Interrupted,
                            "hashing stopped",
                        ),
                    })
                }
            }
        }
        out.push(v);
    }
    Ok(out)
}

fn file_name(f: &Path) -> String {
    f.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The drive's `inputs_hash`: the tool's version, the config and every input's sha256.
fn drive_inputs_hash(config: &serde_json::Value, sources: &[Source]) -> String {
    let mut h = Sha256Hex::new();
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    h.update(config.to_string().as_bytes());
    for s in sources {
        for f in &s.files {
            h.update(f.sha256.as_bytes());
        }
    }
    h.finish()
}

fn write_manifest(dir: &Path, manifest: &DriveManifest) -> Result<(), IngestError> {
    let json = serde_json::to_vec_pretty(manifest).expect("manifest serialises");
    let mpath = dir.join("drive.json");
    std::fs::write(&mpath, [json.as_slice(), b"\n"].concat()).map_err(io_err(&mpath))
}

/// The identity of a file: device and inode where the platform has them, else its
/// canonical path.
fn file_identity(path: &Path) -> Option<(u64, u64, PathBuf)> {
    let canon = path.canonicalize().ok()?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(&canon).ok()?;
        Some((m.dev(), m.ino(), PathBuf::new()))
    }
    #[cfg(not(unix))]
    {
        Some((0, 0, canon))
    }
}

/// Refuses a recording given twice: the same file under two names (or twice), or a file
/// that is part of another input (a rosbag2 directory and one of its own `.db3` files).
/// Ingesting it would double its messages with nothing to say so.
fn refuse_duplicates(
    inputs: &[PathBuf],
    readers: &[Box<dyn LogReader>],
) -> Result<(), IngestError> {
    let mut seen: BTreeMap<(u64, u64, PathBuf), usize> = BTreeMap::new();
    for (i, r) in readers.iter().enumerate() {
        // The storage files each reader reads (not a shared metadata.yaml: two bare files
        // of one split bag are two inputs).
        let mut files = r.paths().to_vec();
        if files.is_empty() {
            files.push(inputs[i].clone());
        }
        for f in files {
            let Some(id) = file_identity(&f) else {
                continue;
            };
            if let Some(&j) = seen.get(&id) {
                return Err(IngestError::DuplicateInput(duplicate_message(
                    &inputs[j], &inputs[i], &f,
                )));
            }
            seen.insert(id, i);
        }
    }
    Ok(())
}

/// Refuses two inputs holding a storage file of the same content (a copy of the same bag
/// under another name): found from the hashes the manifest records anyway, before anything
/// is published.
fn refuse_equal_content(m: &DriveManifest) -> Result<(), IngestError> {
    let mut seen: BTreeMap<(u64, &str), (usize, &str)> = BTreeMap::new();
    for (i, src) in m.sources.iter().enumerate() {
        for f in &src.files {
            // metadata.yaml can coincide between distinct bags; empty files always do.
            if f.size == 0 || f.name.ends_with("metadata.yaml") {
                continue;
            }
            match seen.get(&(f.size, f.sha256.as_str())) {
                Some(&(j, name)) if j != i => {
                    return Err(IngestError::DuplicateInput(format!(
                        "duplicate input: {} ({name}) and {} ({}) have the same content (sha256 {}); its messages would be ingested twice — give each recording once",
                        m.sources[j].path, src.path, f.name, f.sha256
                    )));
                }
                Some(_) => {}
                None => {
                    seen.insert((f.size, f.sha256.as_str()), (i, f.name.as_str()));
                }
            }
        }
    }
    Ok(())
}

fn duplicate_message(a: &Path, b: &Path, file: &Path) -> String {
    let canon = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_path_buf());
    let (ca, cb) = (canon(a), canon(b));
    let what = if a == b {
        format!("{} is given twice", a.display())
    } else if ca == cb {
        format!("{} and {} are the same file", a.display(), b.display())
    } else if cb.starts_with(&ca) {
        format!(
            "{} is part of the bag {}, given too",
            b.display(),
            a.display()
        )
    } else if ca.starts_with(&cb) {
        format!(
            "{} is part of the bag {}, given too",
            a.display(),
            b.display()
        )
    } else {
        format!(
            "{} and {} both read {}",
            a.display(),
            b.display(),
            file.display()
        )
    };
    format!(
        "duplicate input: {what}; its messages would be ingested twice — give each recording once"
    )
}

/// Reads every input into the staged store at `tmp` and writes a `drive.json` whose inputs'
/// sha256s are still empty (sizes are the files' sizes now; [`Pending::finish`] checks them
/// against what was hashed).
fn read_into(
    req: &IngestRequest<'_>,
    readers: &mut [Box<dyn LogReader>],
    drive_files: &payloads::DriveFiles,
    tmp: &Path,
    bar: &ProgressBar,
) -> Result<DriveManifest, IngestError> {
    let cfg = req.config;
    let (plans, skipped_topics, mut sources, mut problems) =
        read_all(req, readers, drive_files, tmp, bar)?;
    for (s, list) in sources.iter_mut().zip(drive_files.lists()) {
        s.files = list
            .iter()
            .map(|f| {
                let size = std::fs::metadata(f).map_err(io_err(f))?.len();
                Ok(SourceFile {
                    name: file_name(f),
                    size,
                    sha256: String::new(),
                    location: None,
                })
            })
            .collect::<Result<_, IngestError>>()?;
    }

    let mut streams = BTreeMap::new();
    let mut lossy = sources.iter().any(|s| !s.damage.is_empty());
    let mut referenced = BTreeSet::new();
    for p in plans {
        let (name, stream, refs) = finish_stream(p, cfg, &mut problems)?;
        if stream.decode_errors > 0 {
            lossy = true;
        }
        streams.insert(name, stream);
        referenced.extend(refs);
    }
    payloads::locate(&mut sources, drive_files, &referenced, req.out).map_err(io_err(req.out))?;
    for s in &sources {
        for d in &s.damage {
            problems.push(format!("{}: at byte {}: {}", d.file, d.offset, d.what));
        }
    }
    let config = serde_json::to_value(cfg).expect("config serialises");
    let manifest = DriveManifest {
        schema: DRIVE_SCHEMA.into(),
        tool: Tool {
            name: "ugvdata".into(),
            version: env!("CARGO_PKG_VERSION").into(),
        },
        inputs_hash: String::new(),
        config,
        sources,
        payloads: if req.copy_payloads {
            Payloads::Copied
        } else {
            Payloads::Referenced
        },
        streams,
        skipped_topics,
        lossy,
        problems,
    };
    write_manifest(tmp, &manifest)?;
    Ok(manifest)
}

type ReadAll = (Vec<Plan>, Vec<SkippedTopic>, Vec<Source>, Vec<String>);

/// Reads every source into the stream plans: first which connection feeds which stream,
/// then every source's messages in turn.
fn read_all(
    req: &IngestRequest<'_>,
    readers: &mut [Box<dyn LogReader>],
    files: &payloads::DriveFiles,
    tmp: &Path,
    bar: &ProgressBar,
) -> Result<ReadAll, IngestError> {
    let StreamPlan {
        mut plans,
        skipped,
        route,
        total,
    } = plan_streams(req, readers, tmp)?;
    bar.set_length(total);
    let mut sources = Vec::new();
    let mut problems = Vec::new();
    let mut seen = 0u64;
    for (si, r) in readers.iter_mut().enumerate() {
        let ctx = SourceCtx {
            req,
            si,
            routes: &route[si],
            files,
            bar,
        };
        let (source, found) = read_source(&ctx, r.as_mut(), &mut plans, &mut seen)?;
        sources.push(source);
        problems.extend(found);
    }
    Ok((plans, skipped, sources, problems))
}

/// A drive's streams before any message is read.
struct StreamPlan {
    /// One per stream.
    plans: Vec<Plan>,
    /// Topics not ingested, with why.
    skipped: Vec<SkippedTopic>,
    /// Per source, per connection id: the plan it feeds.
    route: Vec<Vec<Option<usize>>>,
    /// Messages of the routed connections (the progress bar's length).
    total: u64,
}

/// Why a connection is not ingested, when it is not.
fn skip_reason(
    req: &IngestRequest<'_>,
    conn: &Connection,
    role: Role,
    kind: Kind,
) -> Option<String> {
    if !req.topics.is_none_or(|t| t.contains(&conn.topic)) {
        Some("not selected with --topic".to_string())
    } else if role == Role::Ignore {
        Some("role `ignore` in the pipeline config".to_string())
    } else if kind == Kind::Raw && !req.config.keep_unknown {
        Some("no decoder for this type and keep_unknown = false".into())
    } else {
        None
    }
}

/// Decides the streams: a role and kind per connection, one stream per topic (a topic split
/// across several files is one stream when its type and encoding agree), and opens each
/// stream's table and blob writers in `tmp`.
fn plan_streams(
    req: &IngestRequest<'_>,
    readers: &mut [Box<dyn LogReader>],
    tmp: &Path,
) -> Result<StreamPlan, IngestError> {
    let cfg = req.config;
    let mut plans: Vec<Plan> = Vec::new();
    let mut names: BTreeMap<String, usize> = BTreeMap::new();
    let mut skipped = Vec::new();
    let mut route: Vec<Vec<Option<usize>>> = Vec::new();
    let mut total = 0u64;
    let mut by_topic: BTreeMap<(String, String, String), usize> = BTreeMap::new();
    for (si, r) in readers.iter_mut().enumerate() {
        let summary = r.summary()?;
        let mut routes = vec![None; r.connections().len()];
        for conn in r.connections() {
            let ctype = roles::canonical_type(&conn.msg_type);
            let (role, role_source) = match cfg.roles.get(&conn.topic) {
                Some(&role) => (role, RoleSource::Config),
                None => (roles::guess(&ctype, &conn.topic), RoleSource::Guessed),
            };
            let (kind, typed) = kind_of(conn);
            if let Some(reason) = skip_reason(req, conn, role, kind) {
                skipped.push(SkippedTopic {
                    topic: conn.topic.clone(),
                    msg_type: conn.msg_type.clone(),
                    source: si,
                    reason,
                });
                continue;
            }
            total += summary.topics.get(&conn.id).map_or(0, |t| t.count);
            let key = (
                conn.topic.clone(),
                ctype.clone(),
                format!("{:?}", conn.encoding),
            );
            if let Some(&pi) = by_topic.get(&key) {
                routes[conn.id as usize] = Some(pi);
                if !plans[pi].sources.contains(&si) {
                    plans[pi].sources.push(si);
                }
                continue;
            }
            by_topic.insert(key, plans.len());
            let base = if role == Role::Raw || kind == Kind::Raw {
                format!("raw_{}", roles::topic_slug(&conn.topic))
            } else {
                role.name().to_string()
            };
            let name = unique_name(&base, &names);
            names.insert(name.clone(), plans.len());
            let table = TableWriter::create(
                &tmp.join("tables").join(format!("{name}.parquet")),
                kind.table(),
            )?;
            let blob = if kind.has_blob() {
                Some(BlobWriter::create(
                    &tmp.join("blobs").join(format!("{name}.ublob")),
                    cfg.blob_chunk_bytes,
                    cfg.zstd_level,
                )?)
            } else {
                None
            };
            routes[conn.id as usize] = Some(plans.len());
            plans.push(Plan {
                name,
                role,
                role_source,
                kind,
                typed,
                raw_header: kind == Kind::Raw && leads_with_header(conn),
                sources: vec![si],
                conn: conn.clone(),
                table,
                blob,
                log: TimeStats::default(),
                header: TimeStats::default(),
                count: 0,
                rows: 0,
                decode_errors: 0,
                quoted_errors: Vec::new(),
            });
        }
        route.push(routes);
    }
    Ok(StreamPlan {
        plans,
        skipped,
        route,
        total,
    })
}

/// What reading one source needs besides its reader and the plans.
struct SourceCtx<'a> {
    req: &'a IngestRequest<'a>,
    /// The source's index.
    si: usize,
    /// Its connections' plans.
    routes: &'a [Option<usize>],
    files: &'a payloads::DriveFiles,
    bar: &'a ProgressBar,
}

/// Streams one source's messages into their plans; returns its manifest entry and what the
/// user should be told about it (warnings, damage read around).
fn read_source(
    ctx: &SourceCtx<'_>,
    r: &mut dyn LogReader,
    plans: &mut [Plan],
    seen: &mut u64,
) -> Result<(Source, Vec<String>), IngestError> {
    let routes = ctx.routes;
    // Reading only routed topics lets indexed readers skip chunks of the others.
    let filter = Filter {
        topics: Some(
            r.connections()
                .iter()
                .filter(|c| routes[c.id as usize].is_some())
                .map(|c| c.topic.clone())
                .collect(),
        ),
        ..Filter::default()
    };
    // What the reader resolved on its own (a default it assumed, a conflict it settled)
    // is not damage, but the user should see it.
    let mut problems: Vec<String> = r
        .warnings()
        .iter()
        .map(|w| format!("warning: {w}"))
        .collect();
    // Bulky payloads stored as is in this input are referenced, not copied.
    let origin = (!ctx.req.copy_payloads).then(|| ctx.files.origin(ctx.si, &*r));
    for b in plans.iter_mut().filter_map(|p| p.blob.as_mut()) {
        b.set_origin(origin.clone())?;
    }
    let mut failure: Option<IngestError> = None;
    let report = r.read(&filter, &mut |m| {
        ctx.bar.inc(1);
        let Some(pi) = routes.get(m.connection as usize).copied().flatten() else {
            return ControlFlow::Continue(());
        };
        let step = take_message(&mut plans[pi], &m).and_then(|()| {
            *seen += 1;
            if *seen % BUDGET_EVERY == 0 {
                keep_tables_within_budget(plans)?;
            }
            Ok(())
        });
        match step {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                failure = Some(e);
                ControlFlow::Break(())
            }
        }
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    for b in plans.iter_mut().filter_map(|p| p.blob.as_mut()) {
        b.set_origin(None)?;
    }
    // Damage read around without loss: the drive is whole, but say where the file is bad.
    problems.extend(
        report
            .repaired
            .iter()
            .map(|d| format!("{d} (recovered: no data lost)")),
    );
    let source = Source {
        path: ctx.req.inputs[ctx.si].display().to_string(),
        format: r.format(),
        files: Vec::new(),
        scanned: report.scanned,
        messages: report.messages,
        damage: report
            .damage
            .iter()
            .map(|d| DamageNote {
                file: d.path.display().to_string(),
                offset: d.offset,
                what: d.what.clone(),
            })
            .collect(),
        skipped: report.skipped.clone(),
    };
    Ok((source, problems))
}

/// Turns one message into rows (and payloads) of its stream. A message that does not decode
/// is counted and quoted, not an error; a table or blob write that fails is.
fn take_message(p: &mut Plan, m: &ugv_formats::Message<'_>) -> Result<(), IngestError> {
    p.count += 1;
    let typed = match p.typed {
        Some(k) => match decode_typed(k, p.conn.encoding, &m.data) {
            Ok(t) => Some(t),
            Err(e) => {
                p.decode_errors += 1;
                if p.decode_errors <= QUOTED_DECODE_ERRORS {
                    p.quoted_errors
                        .push(format!("message at log time {} ns: {e}", m.log_time_ns));
                }
                return Ok(());
            }
        },
        None => None,
    };
    let incoming = rows::Incoming {
        typed: typed.as_ref(),
        raw: &m.data,
        log_time_ns: m.log_time_ns,
        raw_header: p.raw_header.then_some(p.conn.encoding),
    };
    match rows::write(
        p.kind,
        incoming,
        p.count - 1,
        p.table.table(),
        p.blob.as_mut(),
    ) {
        Ok(w) => {
            p.rows += w.rows;
            p.log.push(m.log_time_ns as i64);
            if let Some(h) = w.header_stamp_ns {
                p.header.push(h);
            }
        }
        Err(rows::RowError::Decode(e)) => {
            p.decode_errors += 1;
            p.quoted_errors.push(e.to_string());
        }
        Err(rows::RowError::Blob(e)) => return Err(e.into()),
    }
    p.table.maybe_flush()?;
    Ok(())
}

/// A finished stream: its name, manifest entry and the drive files its blobs reference.
type Finished = (String, Stream, BTreeSet<u32>);

fn finish_stream(
    p: Plan,
    cfg: &IngestConfig,
    problems: &mut Vec<String>,
) -> Result<Finished, IngestError> {
    let table_rel = format!("tables/{}.parquet", p.name);
    let (_, table_sha256) = p.table.finish()?;
    let (blob_rel, blob_sha256, referenced) = match p.blob {
        Some(b) => {
            let done = b.finish()?;
            let rel = format!("blobs/{}.ublob", p.name);
            (Some(rel), Some(done.sha256), done.sources)
        }
        None => (None, None, BTreeSet::new()),
    };
    let has_header = p.kind.has_header() && p.header.any_nonzero();
    let clock = match cfg.clock.get(&p.role) {
        Some(&c) => c,
        None if has_header => Clock::Header,
        None => Clock::Log,
    };
    let header_sum = p.header.finish();
    let log_sum = p.log.finish();
    let chosen = if clock == Clock::Header && has_header {
        &header_sum
    } else {
        &log_sum
    };
    for e in &p.quoted_errors {
        problems.push(format!("{} ({}): {e}", p.name, p.conn.topic));
    }
    if p.decode_errors > p.quoted_errors.len() as u64 {
        problems.push(format!(
            "{} ({}): {} messages failed to decode in all",
            p.name, p.conn.topic, p.decode_errors
        ));
    }
    if chosen.out_of_order > 0 {
        problems.push(format!(
            "{} ({}): {} messages out of order on the {} clock",
            p.name,
            p.conn.topic,
            chosen.out_of_order,
            if clock == Clock::Header {
                "header"
            } else {
                "log"
            }
        ));
    }
    let to_range = |r: Option<stats::Range>| {
        r.map(|r| TimeRange {
            first_ns: r.first_ns,
            last_ns: r.last_ns,
        })
    };
    let stream = Stream {
        topic: p.conn.topic.clone(),
        msg_type: p.conn.msg_type.clone(),
        role: p.role,
        role_source: p.role_source,
        kind: p.kind,
        sources: p.sources.clone(),
        count: p.count - p.decode_errors,
        rows: p.rows,
        clock: if clock == Clock::Header && has_header {
            Clock::Header
        } else {
            Clock::Log
        },
        log_time: to_range(log_sum.range),
        header_stamp: if p.kind.has_header() {
            to_range(header_sum.range)
        } else {
            None
        },
        rate_hz: chosen.rate_hz.map(|r| (r * 1e6).round() / 1e6),
        period_ns: chosen.period_ns,
        gaps: chosen
            .gaps
            .iter()
            .map(|g| GapNote {
                after_ns: g.after_ns,
                gap_ns: g.gap_ns,
            })
            .collect(),
        gap_count: chosen.gap_count,
        out_of_order: chosen.out_of_order,
        decode_errors: p.decode_errors,
        table: table_rel,
        blob: blob_rel,
        table_sha256,
        blob_sha256,
    };
    Ok((p.name, stream, referenced))
}

/// Every file a reader consists of; for rosbag2 also metadata.yaml.
fn source_files(r: &dyn LogReader) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = r.paths().to_vec();
    if matches!(r.format(), Format::Rosbag2Sqlite3 | Format::Rosbag2Mcap) {
        if let Some(dir) = files.first().and_then(|p| p.parent()) {
            let m = dir.join("metadata.yaml");
            if m.is_file() && !files.contains(&m) {
                files.insert(0, m);
            }
        }
    }
    files
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files(d: &Path, sizes: &[usize]) -> Vec<PathBuf> {
        sizes
            .iter()
            .enumerate()
            .map(|(i, &n)| {
                let p = d.join(format!("f{i}.bag"));
                let bytes: Vec<u8> = (0..n).map(|k| (k * 13 + i) as u8).collect();
                std::fs::write(&p, bytes).unwrap();
                p
            })
            .collect()
    }

    #[test]
    fn files_hashed_in_parallel_come_back_in_order_with_their_own_hashes() {
        let d = tempfile::tempdir().unwrap();
        let f = files(d.path(), &[300_000, 5, 0, 1 << 20, 70_000, 9]);
        let lists = vec![f[..2].to_vec(), vec![], f[2..].to_vec()];
        let stop = std::sync::atomic::AtomicBool::new(false);
        let got = hash_files(&lists, &stop).unwrap();
        assert_eq!(got.len(), 3);
        for (list, hashed) in lists.iter().zip(&got) {
            assert_eq!(list.len(), hashed.len());
            for (p, h) in list.iter().zip(hashed) {
                let (size, sha) = crate::hash::sha256_file(p).unwrap();
                assert_eq!((&h.path, h.size, &h.sha256), (p, size, &sha));
            }
        }
    }

    #[test]
    fn a_missing_file_is_the_error_reported_not_the_files_it_stopped() {
        let d = tempfile::tempdir().unwrap();
        let mut f = files(d.path(), &[1 << 20, 1 << 20, 1 << 20]);
        f.insert(1, d.path().join("gone.bag"));
        let stop = std::sync::atomic::AtomicBool::new(false);
        let e = hash_files(&[f], &stop).unwrap_err().to_string();
        assert!(e.contains("gone.bag"), "{e}");
        // Stopped from outside: an error, never a partial list.
        let stop = std::sync::atomic::AtomicBool::new(true);
        let f = files(d.path(), &[10, 20]);
        assert!(hash_files(&[f], &stop).is_err());
    }
}
