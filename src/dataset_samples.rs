//! Reading a dataset's samples back from its WebDataset shards, one at a time (memory flat
//! in the dataset's size): the tar members of each key, the `.json` labels, the decoded
//! image and range image. The reverse of build-dataset's writer, shared by the stages that
//! consume datasets (evaluate-steering).

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::dataset_manifest::DatasetManifest;

/// A sample's labels, as its `.json` member holds them (fields a consumer needs).
#[derive(Debug, Clone, Deserialize)]
pub struct SampleLabels {
    /// Sample key.
    pub key: String,
    /// Drive name.
    pub drive: String,
    /// Split.
    pub split: String,
    /// Sample time, ns.
    pub time_ns: i64,
    /// Steering in [-100, 100] (null without the steering label).
    pub steering: Option<f64>,
    /// Environment class index (null without the environment label).
    pub class_index: Option<usize>,
}

/// One sample read back.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Labels and times.
    pub labels: SampleLabels,
    /// Height × width × 3 RGB8, with (width, height).
    pub rgb: Option<(u32, u32, Vec<u8>)>,
    /// Range image values in metres (0 = no return), channels × rows × columns.
    pub range: Option<Vec<f32>>,
}

/// A shard that cannot be read as the manifest describes it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {detail}", path.display())]
pub struct SampleError {
    /// The shard.
    pub path: PathBuf,
    /// What is wrong, with the byte offset or member.
    pub detail: String,
}

/// A sample's members as stored, labels parsed: decoding ([`RawSample::decode`]) is left to
/// the caller, so that it can run on many threads.
#[derive(Debug, Clone)]
pub struct RawSample {
    /// The shard it came from.
    pub shard: PathBuf,
    /// Labels and times.
    pub labels: SampleLabels,
    members: Members,
}

impl RawSample {
    /// Decodes the image and range image.
    pub fn decode(&self) -> Result<Sample, SampleError> {
        self.members.decode(&self.shard, self.labels.clone())
    }
}

/// Calls `f` with every sample of the dataset's WebDataset shards whose split `keep`
/// accepts, in the manifest's shard order, undecoded.
pub fn for_each_sample(
    dir: &Path,
    manifest: &DatasetManifest,
    keep: &dyn Fn(&str) -> bool,
    f: &mut dyn FnMut(RawSample) -> Result<(), SampleError>,
) -> Result<(), SampleError> {
    for s in manifest.shards.iter().filter(|s| s.format == "webdataset") {
        if !keep(&s.split) {
            continue;
        }
        let path = dir.join(&s.path);
        let file = File::open(&path).map_err(|e| SampleError {
            path: path.clone(),
            detail: e.to_string(),
        })?;
        let mut tar = TarReader::new(BufReader::with_capacity(1 << 20, file), path.clone());
        let mut current: Option<(String, Members)> = None;
        while let Some((name, data)) = tar.next_member()? {
            let (key, ext) = split_name(&name)
                .ok_or_else(|| tar.error(format!("member `{name}` is not <key>.<ext>")))?;
            if current.as_ref().is_some_and(|(k, _)| k != key) {
                let (k, m) = current.take().expect("checked");
                f(m.into_sample(&path, &k)?)?;
            }
            let entry = current.get_or_insert_with(|| (key.to_string(), Members::default()));
            entry.1.put(ext, data);
        }
        if let Some((k, m)) = current {
            f(m.into_sample(&path, &k)?)?;
        }
    }
    Ok(())
}

/// A ustar header block, parsed.
#[derive(Debug, Clone, PartialEq)]
pub struct TarHeader {
    /// Member name (the ustar prefix joined with `/`).
    pub name: String,
    /// Data bytes.
    pub size: u64,
    /// A regular file (type `0` or NUL); other members are skipped.
    pub regular: bool,
}

/// Parses one 512-byte ustar header: checksum, magic, size, name. The error says what is
/// wrong (the caller adds the file and offset).
pub fn parse_tar_header(h: &[u8; 512]) -> Result<TarHeader, &'static str> {
    let octal = |f: &[u8]| -> Option<u64> {
        let s = std::str::from_utf8(f).ok()?;
        let s = s.trim_matches(|c: char| c == '\0' || c == ' ');
        if s.is_empty() {
            return Some(0);
        }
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
        return Err("tar header checksum does not match its bytes");
    }
    if &h[257..262] != b"ustar" {
        return Err("not a ustar header");
    }
    let size = octal(&h[124..136]).ok_or("bad size field")?;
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
    Ok(TarHeader {
        name,
        size,
        regular: matches!(h[156], b'0' | 0),
    })
}

/// `dir/key.ext.more` → (`dir/key`, `ext.more`), as WebDataset splits member names.
pub fn split_name(name: &str) -> Option<(&str, &str)> {
    let base = name.rfind('/').map_or(0, |i| i + 1);
    let dot = name[base..].find('.')? + base;
    Some((&name[..dot], &name[dot + 1..]))
}

#[derive(Debug, Clone, Default)]
struct Members {
    json: Option<Vec<u8>>,
    rgb_png: Option<Vec<u8>>,
    range_npy: Option<Vec<u8>>,
    range_png: Option<Vec<u8>>,
}

impl Members {
    fn put(&mut self, ext: &str, data: Vec<u8>) {
        match ext {
            "json" => self.json = Some(data),
            "rgb.png" => self.rgb_png = Some(data),
            "range.npy" => self.range_npy = Some(data),
            "range.png" => self.range_png = Some(data),
            _ => {}
        }
    }

    fn into_sample(self, path: &Path, key: &str) -> Result<RawSample, SampleError> {
        let json = self.json.as_ref().ok_or_else(|| SampleError {
            path: path.to_path_buf(),
            detail: format!("sample `{key}`: no .json member"),
        })?;
        let labels: SampleLabels = serde_json::from_slice(json).map_err(|e| SampleError {
            path: path.to_path_buf(),
            detail: format!("sample `{key}`: json: {e}"),
        })?;
        Ok(RawSample {
            shard: path.to_path_buf(),
            labels,
            members: self,
        })
    }

    fn decode(&self, path: &Path, labels: SampleLabels) -> Result<Sample, SampleError> {
        let key = labels.key.clone();
        let err = |what: &str, d: String| SampleError {
            path: path.to_path_buf(),
            detail: format!("sample `{key}`: {what}: {d}"),
        };
        let rgb = match &self.rgb_png {
            None => None,
            Some(b) => {
                let img = image::load_from_memory_with_format(b, image::ImageFormat::Png)
                    .map_err(|e| err("rgb.png", e.to_string()))?
                    .to_rgb8();
                let (w, h) = img.dimensions();
                Some((w, h, img.into_raw()))
            }
        };
        let range = match (&self.range_npy, &self.range_png) {
            (Some(b), _) => Some(parse_npy_f32(b).map_err(|d| err("range.npy", d))?),
            (None, Some(b)) => {
                let img = image::load_from_memory_with_format(b, image::ImageFormat::Png)
                    .map_err(|e| err("range.png", e.to_string()))?
                    .to_luma16();
                // schemas/range-image-encoding.md: 4 mm per count, 0 = no return.
                Some(
                    img.into_raw()
                        .into_iter()
                        .map(|c| c as f32 * 0.004)
                        .collect(),
                )
            }
            (None, None) => None,
        };
        Ok(Sample { labels, rgb, range })
    }
}

/// The values of a little-endian float32 `.npy` (version 1–3, C order).
pub fn parse_npy_f32(b: &[u8]) -> Result<Vec<f32>, String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("not a .npy file (no \\x93NUMPY magic)".into());
    }
    let (hlen, start) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        v => return Err(format!("npy version {v} is not 1, 2 or 3")),
    };
    let header = b
        .get(start..start + hlen)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or("npy header is cut or not text")?;
    if !header.contains("'descr': '<f4'") || header.contains("'fortran_order': True") {
        return Err(format!(
            "npy header `{}`: expected '<f4' in C order",
            header.trim()
        ));
    }
    let shape = header
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .ok_or("npy header has no shape")?;
    let n: usize = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("npy shape `({shape})`"))
        })
        .product::<Result<usize, String>>()?;
    let data = &b[start + hlen..];
    if data.len() != n * 4 {
        return Err(format!(
            "npy data is {} bytes, the shape ({shape}) needs {}",
            data.len(),
            n * 4
        ));
    }
    Ok(data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// A minimal streaming ustar reader: regular files only, checksums checked.
struct TarReader<R> {
    r: R,
    path: PathBuf,
    offset: u64,
}

impl<R: Read> TarReader<R> {
    fn new(r: R, path: PathBuf) -> Self {
        TarReader { r, path, offset: 0 }
    }

    fn error(&self, detail: String) -> SampleError {
        SampleError {
            path: self.path.clone(),
            detail: format!("byte {}: {detail}", self.offset),
        }
    }

    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), SampleError> {
        self.r.read_exact(buf).map_err(|e| {
            self.error(if e.kind() == std::io::ErrorKind::UnexpectedEof {
                "the tar is cut short".into()
            } else {
                e.to_string()
            })
        })?;
        self.offset += buf.len() as u64;
        Ok(())
    }

    /// The next regular file member, or None at the end-of-archive blocks.
    fn next_member(&mut self) -> Result<Option<(String, Vec<u8>)>, SampleError> {
        loop {
            let mut h = [0u8; 512];
            let at = self.offset;
            self.read_exact(&mut h)?;
            if h.iter().all(|&b| b == 0) {
                return Ok(None);
            }
            let header = parse_tar_header(&h).map_err(|d| {
                self.offset = at;
                self.error(d.into())
            })?;
            let (name, size) = (header.name, header.size);
            let mut data = vec![0u8; size as usize];
            self.read_exact(&mut data)?;
            let pad = (512 - size % 512) % 512;
            let mut skip = vec![0u8; pad as usize];
            self.read_exact(&mut skip)?;
            if header.regular {
                return Ok(Some((name, data)));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip_and_errors() {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 2, 2), }";
        let mut h = header.to_string();
        while (10 + h.len() + 1) % 64 != 0 {
            h.push(' ');
        }
        h.push('\n');
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        for v in [1.0f32, 0.0, 2.5, -3.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(parse_npy_f32(&b).unwrap(), vec![1.0, 0.0, 2.5, -3.0]);
        assert!(parse_npy_f32(&b[..b.len() - 1])
            .unwrap_err()
            .contains("needs 16"));
        assert!(parse_npy_f32(b"nothing here")
            .unwrap_err()
            .contains("magic"));
    }

    fn members_of(bytes: &[u8]) -> Result<Vec<(String, Vec<u8>)>, SampleError> {
        let mut r = TarReader::new(bytes, PathBuf::from("t.tar"));
        let mut out = Vec::new();
        while let Some(m) = r.next_member()? {
            out.push(m);
        }
        Ok(out)
    }

    proptest::proptest! {
        /// What ugv-formats' tar writer writes (the shards' writer), this reads back exactly.
        #[test]
        fn tar_round_trip(members in proptest::collection::vec(("[a-z]{1,20}\\.[a-z]{1,8}", proptest::collection::vec(proptest::num::u8::ANY, 0..2000)), 0..6)) {
            let mut w = ugv_formats::write::tar::TarWriter::new(Vec::new());
            for (n, d) in &members {
                w.append(n, d).unwrap();
            }
            let bytes = w.finish().unwrap();
            let back = members_of(&bytes).unwrap();
            proptest::prop_assert_eq!(back, members.clone());
            // Cut anywhere inside the members: an error naming a byte offset, never a panic.
            if !members.is_empty() {
                let cut = bytes.len() - 1024 - 1;
                let e = members_of(&bytes[..cut]).unwrap_err();
                proptest::prop_assert!(e.detail.starts_with("byte "), "{}", e.detail);
            }
        }

        /// Arbitrary bytes: an error or members, never a panic.
        #[test]
        fn tar_reader_never_panics(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..3000)) {
            let _ = members_of(&bytes);
        }

        /// The npy reader reads what ugv-formats' npy writer writes, and never panics.
        #[test]
        fn npy_round_trip(values in proptest::collection::vec(-1e6f32..1e6, 0..500), junk in proptest::collection::vec(proptest::num::u8::ANY, 0..200)) {
            let b = ugv_formats::write::npy::npy_f32(&[1, values.len()], &values);
            proptest::prop_assert_eq!(parse_npy_f32(&b).unwrap(), values);
            let _ = parse_npy_f32(&junk);
        }
    }

    /// A tar written by another tool (GNU tar, ustar format, with a long name in the ustar
    /// prefix field): the same members, in order.
    #[test]
    fn reads_what_gnu_tar_writes() {
        let dir = tempfile::tempdir().unwrap();
        let deep = "d".repeat(90) + "/" + &"e".repeat(40);
        std::fs::create_dir_all(dir.path().join(&deep)).unwrap();
        let files = [
            ("k1.json".to_string(), b"{}".to_vec()),
            ("k1.rgb.png".to_string(), vec![7u8; 1500]),
            (format!("{deep}/k2.json"), b"[1]".to_vec()),
        ];
        for (n, b) in &files {
            std::fs::write(dir.path().join(n), b).unwrap();
        }
        let tar = dir.path().join("x.tar");
        let ok = std::process::Command::new("tar")
            .args(["--format=ustar", "-cf"])
            .arg(&tar)
            .arg("-C")
            .arg(dir.path())
            .args(files.iter().map(|f| &f.0))
            .status();
        let Ok(status) = ok else {
            eprintln!("skipped: no tar program");
            return;
        };
        assert!(status.success());
        let back = members_of(&std::fs::read(&tar).unwrap()).unwrap();
        assert_eq!(back, files.to_vec());
    }

    #[test]
    fn member_names_split_at_the_first_dot_of_the_base() {
        assert_eq!(
            split_name("c1-000001.rgb.png"),
            Some(("c1-000001", "rgb.png"))
        );
        assert_eq!(split_name("a.b/c1.json"), Some(("a.b/c1", "json")));
        assert_eq!(split_name("noext"), None);
    }
}
