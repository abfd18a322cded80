//! `ugvdata verify`: checks a release or a dataset directory byte for byte — every file
//! against `SHA256SUMS` (none missing, none extra), every shard against the manifest (size,
//! sha256, sample count, first and last key), and re-reads every shard to the last sample.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde::Serialize;

use crate::dataset_manifest::{DatasetManifest, DatasetStats, ShardEntry};

/// One thing wrong, with the file (relative) and, for shards, the sample.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Problem {
    /// File relative to the checked directory.
    pub file: String,
    /// Sample key (or member) where a shard stops being readable.
    pub sample: Option<String>,
    /// What is wrong.
    pub detail: String,
}

/// What `verify` found.
#[derive(Debug, Clone, Serialize)]
pub struct VerifyReport {
    /// Schema id.
    pub schema: &'static str,
    /// The directory.
    pub path: String,
    /// `release` (has SHA256SUMS) or `dataset`.
    pub kind: &'static str,
    /// Files hashed.
    pub files: usize,
    /// Bytes hashed.
    pub bytes: u64,
    /// Shards re-read.
    pub shards: usize,
    /// Samples re-read across all shards.
    pub samples: u64,
    /// Problems, first the first found; empty = OK.
    pub problems: Vec<Problem>,
    /// No problems.
    pub ok: bool,
}

/// Schema id of the `--json` report.
pub const SCHEMA: &str = "ugvdata/verify/1";

fn rel(dir: &Path, p: &Path) -> String {
    p.strip_prefix(dir)
        .unwrap_or(p)
        .to_string_lossy()
        .replace('\\', "/")
}

/// Every regular file under `dir`, relative, sorted.
pub fn files_under(dir: &Path) -> std::io::Result<Vec<String>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d)? {
            let e = e?;
            let p = e.path();
            if e.file_type()?.is_dir() {
                stack.push(p);
            } else if d != dir || e.file_name() != crate::output::sweep::MARKER {
                // The staging marker is not part of a release: it is removed as the staged
                // release is published.
                out.push(rel(dir, &p));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// sha256 (hex) and size of a file, streamed.
pub fn sha256_file(p: &Path) -> std::io::Result<(String, u64)> {
    crate::hash::sha256_file(p).map(|(n, h)| (h, n))
}

/// Parses `SHA256SUMS` (`<hex>  <path>` per line, as `sha256sum` writes it).
pub fn parse_sums(text: &str) -> Result<BTreeMap<String, String>, (usize, String)> {
    let mut out = BTreeMap::new();
    for (i, l) in text.lines().enumerate() {
        if l.trim().is_empty() {
            continue;
        }
        let (h, p) = l
            .split_once(' ')
            .ok_or((i + 1, "expected `<sha256>  <path>`".to_string()))?;
        let p = p.trim_start_matches(' ').trim_start_matches('*');
        if h.len() != 64 || !h.bytes().all(|b| b.is_ascii_hexdigit()) || p.is_empty() {
            return Err((
                i + 1,
                format!(
                    "expected `<sha256>  <path>`, found `{}`",
                    l.chars().take(80).collect::<String>()
                ),
            ));
        }
        if out.insert(p.to_string(), h.to_ascii_lowercase()).is_some() {
            return Err((i + 1, format!("`{p}` is listed twice")));
        }
    }
    Ok(out)
}

/// Reads a WebDataset tar to the end: ustar headers with valid checksums, sizes within the
/// file, two zero blocks at the end. Returns the sample keys in order.
pub fn read_tar(bytes: &[u8]) -> Result<Vec<String>, (Option<String>, String)> {
    let mut keys: Vec<String> = Vec::new();
    let mut off = 0usize;
    loop {
        let last = keys.last().cloned();
        let Some(h) = bytes.get(off..off + 512) else {
            return Err((last, format!("ends at byte {} inside a header (truncated; expected the end-of-archive blocks)", bytes.len())));
        };
        if h.iter().all(|&b| b == 0) {
            let tail = bytes.get(off + 512..off + 1024);
            return match tail {
                Some(t) if t.iter().all(|&b| b == 0) => Ok(keys),
                _ => Err((
                    last,
                    format!("byte {off}: the end-of-archive needs two zero blocks"),
                )),
            };
        }
        let header = crate::dataset_samples::parse_tar_header(h.try_into().expect("512 bytes"))
            .map_err(|d| (last.clone(), format!("byte {off}: {d}")))?;
        let (name, size) = (header.name, header.size as usize);
        let end = off + 512 + size.div_ceil(512) * 512;
        if end > bytes.len() {
            return Err((
                Some(name),
                format!(
                    "member at byte {off} needs {size} bytes but the file ends at {}",
                    bytes.len()
                ),
            ));
        }
        if header.regular {
            // WebDataset: the key is the name up to the first dot of the last path component.
            let key = crate::dataset_samples::split_name(&name)
                .map_or_else(|| name.clone(), |(k, _)| k.to_string());
            if keys.last() != Some(&key) {
                if keys.contains(&key) {
                    return Err((
                        Some(key),
                        format!("byte {off}: sample's files are not together"),
                    ));
                }
                keys.push(key);
            }
        }
        off = end;
    }
}

/// Checks `dir` (a release with SHA256SUMS, or a dataset directory).
pub fn verify(dir: &Path) -> VerifyReport {
    let mut c = Checker::new(dir);
    let listed = match files_under(dir) {
        Ok(f) => f,
        Err(e) => {
            c.problem(".", None, format!("cannot list the directory: {e}"));
            return c.r;
        }
    };
    if dir.join("SHA256SUMS").is_file() {
        c.r.kind = "release";
        c.check_sums(&listed);
    }
    let Some(manifest) = c.read_manifest() else {
        return c.finish();
    };
    c.check_stats(&manifest);
    let known = c.check_manifest_files(&manifest);
    if c.r.kind == "dataset" {
        // Without SHA256SUMS, every file must at least be one the manifest accounts for.
        for f in &listed {
            if !known.contains(f.as_str()) {
                c.problem(
                    f,
                    None,
                    "not part of the dataset (not in manifest.json)".into(),
                );
            }
        }
    }
    c.finish()
}

/// The report being filled, and each file's sha256 once read (a file is hashed once even when
/// SHA256SUMS and the manifest both list it).
struct Checker<'a> {
    dir: &'a Path,
    r: VerifyReport,
    hashes: BTreeMap<String, (String, u64)>,
}

impl<'a> Checker<'a> {
    fn new(dir: &'a Path) -> Self {
        Checker {
            dir,
            r: VerifyReport {
                schema: SCHEMA,
                path: dir.display().to_string(),
                kind: "dataset",
                files: 0,
                bytes: 0,
                shards: 0,
                samples: 0,
                problems: Vec::new(),
                ok: false,
            },
            hashes: BTreeMap::new(),
        }
    }

    fn problem(&mut self, file: &str, sample: Option<String>, detail: String) {
        self.r.problems.push(Problem {
            file: file.to_string(),
            sample,
            detail,
        });
    }

    fn finish(mut self) -> VerifyReport {
        self.r.ok = self.r.problems.is_empty();
        self.r
    }

    /// sha256 and size of `f`, or a problem when it cannot be read.
    fn hash(&mut self, f: &str) -> Option<(String, u64)> {
        if let Some(h) = self.hashes.get(f) {
            return Some(h.clone());
        }
        match sha256_file(&self.dir.join(f)) {
            Ok(h) => {
                self.r.files += 1;
                self.r.bytes += h.1;
                self.hashes.insert(f.to_string(), h.clone());
                Some(h)
            }
            Err(e) => {
                self.problem(f, None, format!("cannot read: {e}"));
                None
            }
        }
    }

    /// Every file against SHA256SUMS: none missing, none extra, none changed.
    fn check_sums(&mut self, listed: &[String]) {
        let sums = match std::fs::read_to_string(self.dir.join("SHA256SUMS"))
            .map_err(|e| (0, e.to_string()))
            .and_then(|t| parse_sums(&t))
        {
            Ok(sums) => sums,
            Err((line, d)) => {
                return self.problem("SHA256SUMS", None, format!("line {line}: {d}"));
            }
        };
        let on_disk: BTreeSet<&String> = listed.iter().collect();
        for (f, want) in &sums {
            if !on_disk.contains(f) {
                self.problem(f, None, "listed in SHA256SUMS but missing".into());
                continue;
            }
            if let Some((got, _)) = self.hash(f) {
                if &got != want {
                    self.problem(
                        f,
                        None,
                        format!("sha256 {got} differs from SHA256SUMS ({want})"),
                    );
                }
            }
        }
        for f in listed {
            if f != "SHA256SUMS" && !sums.contains_key(f) {
                self.problem(f, None, "not listed in SHA256SUMS (an extra file)".into());
            }
        }
    }

    fn read_manifest(&mut self) -> Option<DatasetManifest> {
        match std::fs::read(self.dir.join("manifest.json"))
            .map_err(|e| format!("unreadable: {e}"))
            .and_then(|b| DatasetManifest::parse(&b))
        {
            Ok(m) => Some(m),
            Err(e) => {
                self.problem("manifest.json", None, e);
                None
            }
        }
    }

    /// stats.json parses and belongs to this manifest.
    fn check_stats(&mut self, manifest: &DatasetManifest) {
        match std::fs::read(self.dir.join("stats.json"))
            .map_err(|e| e.to_string())
            .and_then(|b| serde_json::from_slice::<DatasetStats>(&b).map_err(|e| e.to_string()))
        {
            Ok(s) if s.inputs_hash == manifest.inputs_hash => {}
            Ok(s) => self.problem(
                "stats.json",
                None,
                format!(
                    "inputs hash {} is not the manifest's ({})",
                    s.inputs_hash, manifest.inputs_hash
                ),
            ),
            Err(e) => self.problem("stats.json", None, format!("unreadable: {e}")),
        }
    }

    /// Every shard and the sample index against the manifest (size, sha256, keys); returns
    /// the files the manifest accounts for.
    fn check_manifest_files<'m>(&mut self, manifest: &'m DatasetManifest) -> BTreeSet<&'m str> {
        let shards = &manifest.shards;
        if shards.is_empty() {
            self.problem("manifest.json", None, "lists no shards".into());
        }
        // (path, bytes, sha256, the shard when it is one)
        let mut entries: Vec<(&str, u64, &str, Option<&ShardEntry>)> = shards
            .iter()
            .map(|s| (s.path.as_str(), s.bytes, s.sha256.as_str(), Some(s)))
            .collect();
        let ix = &manifest.sample_index;
        entries.push((ix.path.as_str(), ix.bytes, ix.sha256.as_str(), None));
        let mut tar_samples = 0u64;
        for &(path, bytes, sha256, shard) in &entries {
            if !self.check_file(path, bytes, sha256) {
                continue;
            }
            if let Some(s) = shard {
                let n = self.check_shard(s);
                if s.format == "webdataset" {
                    tar_samples += n;
                }
            }
        }
        let has_tar = shards.iter().any(|s| s.format == "webdataset");
        if has_tar && manifest.samples != tar_samples {
            self.problem(
                "manifest.json",
                None,
                format!(
                    "samples is {}, the tar shards hold {tar_samples}",
                    manifest.samples
                ),
            );
        }
        entries
            .iter()
            .map(|e| e.0)
            .chain(["manifest.json", "stats.json"])
            .collect()
    }

    /// A listed file is there with its size and sha256; false when it cannot be read at all.
    fn check_file(&mut self, path: &str, bytes: u64, sha256: &str) -> bool {
        if path.is_empty() || path.contains("..") || path.starts_with('/') {
            self.problem("manifest.json", None, format!("bad shard path `{path}`"));
            return false;
        }
        if !self.dir.join(path).is_file() {
            self.problem(path, None, "listed in manifest.json but missing".into());
            return false;
        }
        let Some((sha, size)) = self.hash(path) else {
            return false;
        };
        if bytes != size {
            self.problem(
                path,
                None,
                format!("{size} bytes, manifest.json says {bytes}"),
            );
        }
        if sha256 != sha {
            self.problem(
                path,
                None,
                format!("sha256 {sha} differs from manifest.json (\"{sha256}\")"),
            );
        }
        true
    }

    /// Re-reads a shard's keys with its format's reader; returns how many it holds.
    fn check_shard(&mut self, s: &ShardEntry) -> u64 {
        self.r.shards += 1;
        let path = self.dir.join(&s.path);
        let keys = match s.format.as_str() {
            "webdataset" => std::fs::read(&path)
                .map_err(|e| (None, e.to_string()))
                .and_then(|b| read_tar(&b)),
            "parquet" => read_parquet_keys(&path).map_err(|e| (None, e)),
            other => Err((None, format!("unknown shard format {other:?}"))),
        };
        let keys = match keys {
            Ok(keys) => keys,
            Err((sample, d)) => {
                self.problem(&s.path, sample, d);
                return 0;
            }
        };
        self.r.samples += keys.len() as u64;
        if keys.len() as u64 != s.samples {
            self.problem(
                &s.path,
                keys.last().cloned(),
                format!("{} samples, manifest.json says {}", keys.len(), s.samples),
            );
        }
        if keys.first() != Some(&s.first_key) || keys.last() != Some(&s.last_key) {
            self.problem(
                &s.path,
                keys.first().cloned(),
                format!(
                    "keys run {:?} … {:?}, manifest.json says {:?} … {:?}",
                    keys.first(),
                    keys.last(),
                    s.first_key,
                    s.last_key
                ),
            );
        }
        keys.len() as u64
    }
}

fn read_parquet_keys(p: &Path) -> Result<Vec<String>, String> {
    use polars::prelude::*;
    let f = std::fs::File::open(p).map_err(|e| e.to_string())?;
    let df = ParquetReader::new(f)
        .finish()
        .map_err(|e| format!("not a readable Parquet file: {e}"))?;
    let c = df.column("key").map_err(|e| e.to_string())?;
    let s = c.str().map_err(|e| e.to_string())?;
    Ok(s.iter().map(|v| v.unwrap_or("").to_string()).collect())
}
