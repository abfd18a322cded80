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
        let octal = |f: &[u8]| -> Option<u64> {
            let s = std::str::from_utf8(f)
                .ok()?
                .trim_matches(|c: char| c == '\0' || c == ' ');
            u64::from_str_radix(s, 8).ok()
        };
        let sum: u64 = h
            .iter()
            .enumerate()
            .map(|(i, &b)| {
                if (148..156).contains(&i) {
                    32
                } else {
                    b as u64
                }
            })
            .sum();
        if octal(&h[148..156]) != Some(sum) {
            return Err((
                last,
                format!("byte {off}: tar header checksum does not match its bytes"),
            ));
        }
        if &h[257..262] != b"ustar" {
            return Err((last, format!("byte {off}: not a ustar header")));
        }
        let size = octal(&h[124..136])
            .ok_or((last.clone(), format!("byte {off}: bad size field")))?
            as usize;
        let cstr = |f: &[u8]| {
            String::from_utf8_lossy(&f[..f.iter().position(|&b| b == 0).unwrap_or(f.len())])
                .into_owned()
        };
        let (prefix, name) = (cstr(&h[345..500]), cstr(&h[0..100]));
        let name = if prefix.is_empty() {
            name
        } else {
            format!("{prefix}/{name}")
        };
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
        if h[156] == b'0' || h[156] == 0 {
            // WebDataset: the key is the name up to the first dot of the last path component.
            let base_start = name.rfind('/').map_or(0, |i| i + 1);
            let key = match name[base_start..].find('.') {
                Some(d) => name[..base_start + d].to_string(),
                None => name.clone(),
            };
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
    let mut r = VerifyReport {
        schema: SCHEMA,
        path: dir.display().to_string(),
        kind: "dataset",
        files: 0,
        bytes: 0,
        shards: 0,
        samples: 0,
        problems: Vec::new(),
        ok: false,
    };
    let problem = |r: &mut VerifyReport, file: &str, sample: Option<String>, detail: String| {
        r.problems.push(Problem {
            file: file.to_string(),
            sample,
            detail,
        });
    };
    let listed = match files_under(dir) {
        Ok(f) => f,
        Err(e) => {
            problem(&mut r, ".", None, format!("cannot list the directory: {e}"));
            return r;
        }
    };
    let mut hashes: BTreeMap<String, (String, u64)> = BTreeMap::new();
    let mut hash = |r: &mut VerifyReport, f: &str| -> Option<(String, u64)> {
        if let Some(h) = hashes.get(f) {
            return Some(h.clone());
        }
        match sha256_file(&dir.join(f)) {
            Ok(h) => {
                r.files += 1;
                r.bytes += h.1;
                hashes.insert(f.to_string(), h.clone());
                Some(h)
            }
            Err(e) => {
                r.problems.push(Problem {
                    file: f.to_string(),
                    sample: None,
                    detail: format!("cannot read: {e}"),
                });
                None
            }
        }
    };
    let sums_path = dir.join("SHA256SUMS");
    if sums_path.is_file() {
        r.kind = "release";
        match std::fs::read_to_string(&sums_path)
            .map_err(|e| (0, e.to_string()))
            .and_then(|t| parse_sums(&t))
        {
            Err((line, d)) => problem(&mut r, "SHA256SUMS", None, format!("line {line}: {d}")),
            Ok(sums) => {
                let on_disk: BTreeSet<&String> = listed.iter().collect();
                for (f, want) in &sums {
                    if !on_disk.contains(f) {
                        problem(&mut r, f, None, "listed in SHA256SUMS but missing".into());
                        continue;
                    }
                    if let Some((got, _)) = hash(&mut r, f) {
                        if &got != want {
                            problem(
                                &mut r,
                                f,
                                None,
                                format!("sha256 {got} differs from SHA256SUMS ({want})"),
                            );
                        }
                    }
                }
                for f in &listed {
                    if f != "SHA256SUMS" && !sums.contains_key(f) {
                        problem(
                            &mut r,
                            f,
                            None,
                            "not listed in SHA256SUMS (an extra file)".into(),
                        );
                    }
                }
            }
        }
    }
    let manifest = match std::fs::read(dir.join("manifest.json"))
        .map_err(|e| format!("unreadable: {e}"))
        .and_then(|b| DatasetManifest::parse(&b))
    {
        Ok(m) => m,
        Err(e) => {
            problem(&mut r, "manifest.json", None, e);
            r.ok = r.problems.is_empty();
            return r;
        }
    };
    match std::fs::read(dir.join("stats.json"))
        .map_err(|e| e.to_string())
        .and_then(|b| serde_json::from_slice::<DatasetStats>(&b).map_err(|e| e.to_string()))
    {
        Ok(s) if s.inputs_hash == manifest.inputs_hash => {}
        Ok(s) => problem(
            &mut r,
            "stats.json",
            None,
            format!(
                "inputs hash {} is not the manifest's ({})",
                s.inputs_hash, manifest.inputs_hash
            ),
        ),
        Err(e) => problem(&mut r, "stats.json", None, format!("unreadable: {e}")),
    }
    let mut total = 0u64;
    let shards = &manifest.shards;
    if shards.is_empty() {
        problem(&mut r, "manifest.json", None, "lists no shards".into());
    }
    // (path, bytes, sha256, the shard when it is one)
    let mut entries: Vec<(&str, u64, &str, Option<&ShardEntry>)> = shards
        .iter()
        .map(|s| (s.path.as_str(), s.bytes, s.sha256.as_str(), Some(s)))
        .collect();
    let ix = &manifest.sample_index;
    entries.push((ix.path.as_str(), ix.bytes, ix.sha256.as_str(), None));
    for &(path, bytes, sha256, shard) in &entries {
        if path.is_empty() || path.contains("..") || path.starts_with('/') {
            problem(
                &mut r,
                "manifest.json",
                None,
                format!("bad shard path `{path}`"),
            );
            continue;
        }
        if !dir.join(path).is_file() {
            problem(
                &mut r,
                path,
                None,
                "listed in manifest.json but missing".into(),
            );
            continue;
        }
        let Some((sha, size)) = hash(&mut r, path) else {
            continue;
        };
        if bytes != size {
            problem(
                &mut r,
                path,
                None,
                format!("{size} bytes, manifest.json says {bytes}"),
            );
        }
        if sha256 != sha {
            problem(
                &mut r,
                path,
                None,
                format!("sha256 {sha} differs from manifest.json (\"{sha256}\")"),
            );
        }
        let Some(s) = shard else {
            continue;
        };
        r.shards += 1;
        let want = s.samples;
        let keys = match s.format.as_str() {
            "webdataset" => std::fs::read(dir.join(path))
                .map_err(|e| (None, e.to_string()))
                .and_then(|b| read_tar(&b)),
            "parquet" => read_parquet_keys(&dir.join(path)).map_err(|e| (None, e)),
            other => Err((None, format!("unknown shard format {other:?}"))),
        };
        match keys {
            Err((sample, d)) => problem(&mut r, path, sample, d),
            Ok(keys) => {
                r.samples += keys.len() as u64;
                if keys.len() as u64 != want {
                    problem(
                        &mut r,
                        path,
                        keys.last().cloned(),
                        format!("{} samples, manifest.json says {want}", keys.len()),
                    );
                }
                if keys.first() != Some(&s.first_key) || keys.last() != Some(&s.last_key) {
                    problem(
                        &mut r,
                        path,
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
                if s.format == "webdataset" {
                    total += keys.len() as u64;
                }
            }
        }
    }
    let has_tar = shards.iter().any(|s| s.format == "webdataset");
    if has_tar && manifest.samples != total {
        problem(
            &mut r,
            "manifest.json",
            None,
            format!(
                "samples is {}, the tar shards hold {total}",
                manifest.samples
            ),
        );
    }
    if r.kind == "dataset" {
        // Without SHA256SUMS, every file must at least be one the manifest accounts for.
        let known: BTreeSet<&str> = entries
            .iter()
            .map(|e| e.0)
            .chain(["manifest.json", "stats.json"])
            .collect();
        for f in &listed {
            if !known.contains(f.as_str()) {
                problem(
                    &mut r,
                    f,
                    None,
                    "not part of the dataset (not in manifest.json)".into(),
                );
            }
        }
    }
    r.ok = r.problems.is_empty();
    r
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
