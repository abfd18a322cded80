//! `build-dataset --part` (map) and `build-dataset --merge` (reduce): a dataset built as
//! independent work units that equals the one `build-dataset` builds over the same drives.
//!
//! A part does the costly work for its drives: the plan pass, frame decoding and resizing,
//! PNG encoding, scan assembly and range images, and each training sample's per-channel
//! moments. What needs every drive at once is left to the merge: rebalancing (a cap per
//! class over the whole training split), the failure schedule (a ranking of all training
//! keys), shard boundaries (by size across drives) and the statistics. So a part keeps every
//! planned sample, and the merge replays them in the single-machine build's order through
//! the same code ([`super::meta::DriveMeta`], [`super::sample`], the shard sink and
//! `finish`): the same samples, bit-identical moments (merged per sample in plan order), and
//! byte-identical shards, manifest, stats and index.
//!
//! A part directory holds `part.json` and `samples.bin`. The sample file is `UGVPART1`,
//! then per drive (in name order) its samples in plan order, each
//! `u32 core length | core | u32 payload length | payload` (little endian; layout in
//! [`encode`]). `part.json` lists each drive's byte range, sample count and the range's
//! sha256, which the merge checks as it reads.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};

use serde::Deserialize;

use super::*;
use crate::hash::Sha256;

/// Schema id of `part.json`.
pub const PART_SCHEMA: &str = "ugvdata/dataset-part/1";
const MAGIC: &[u8; 8] = b"UGVPART1";
const SAMPLES_FILE: &str = "samples.bin";

/// A dataset part, recognised by its `part.json`.
pub const PART_OUTPUT: OutputKind = OutputKind {
    command: "build-dataset --part",
    manifest: "part.json",
    recognise: is_part_manifest,
};

fn is_part_manifest(v: &Value) -> bool {
    v["schema"] == PART_SCHEMA
}

/// `part.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PartManifest {
    /// [`PART_SCHEMA`].
    pub schema: String,
    /// The tool that wrote it; a merge needs the same version.
    pub tool: Tool,
    /// Hash of everything the part was made from (config, format, labels, its drives).
    pub inputs_hash: String,
    /// sha256 of the `[dataset]` section as JSON (the dataset manifest's `config_sha256`).
    pub config_sha256: String,
    /// The shard formats the part's samples are made for (`--format`).
    pub format: Value,
    /// sha256 of the environment label file, when the recipe uses one.
    pub labels_sha256: Option<String>,
    /// Its drives, in name order.
    pub drives: Vec<PartDrive>,
    /// Size of `samples.bin`.
    pub samples_bytes: u64,
}

/// One drive of a part.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PartDrive {
    /// The drive's entry for the dataset manifest (`samples` = planned samples here).
    pub entry: DriveEntry,
    /// Candidates dropped in the plan pass, by reason.
    pub dropped: BTreeMap<String, u64>,
    /// Byte offset of its first sample in `samples.bin`.
    pub offset: u64,
    /// Bytes of its samples.
    pub bytes: u64,
    /// sha256 of those bytes.
    pub sha256: String,
}

/// The `--json` summary of a part.
#[derive(Debug, Clone, Serialize)]
pub struct PartOutcome {
    /// Part directory.
    pub out: String,
    /// True when the existing part was up to date and nothing was written.
    pub up_to_date: bool,
    /// Planned samples, all drives.
    pub samples: u64,
    /// Per drive: planned samples.
    pub drives: BTreeMap<String, u64>,
    /// Dropped candidates by reason, all drives.
    pub dropped: BTreeMap<String, u64>,
    /// Size of `samples.bin`.
    pub bytes: u64,
    /// The part's `inputs_hash`.
    pub inputs_hash: String,
}

impl PartOutcome {
    fn of(out: &Path, m: &PartManifest, up_to_date: bool) -> Self {
        PartOutcome {
            out: out.display().to_string(),
            up_to_date,
            samples: m.drives.iter().map(|d| d.entry.samples).sum(),
            drives: m
                .drives
                .iter()
                .map(|d| (d.entry.name.clone(), d.entry.samples))
                .collect(),
            dropped: total_drops(m.drives.iter().map(|d| d.dropped.clone())).0,
            bytes: m.samples_bytes,
            inputs_hash: m.inputs_hash.clone(),
        }
    }
}

fn config_sha256(cfg: &DatasetConfig) -> String {
    schedule::rank_hash(&serde_json::to_string(cfg).expect("config json"))
}

fn part_error(path: &Path, offset: u64, detail: impl Into<String>) -> BuildError {
    BuildError::Part {
        path: path.to_path_buf(),
        offset,
        detail: detail.into(),
    }
}

/// Builds a part: the plan pass and the costly half of the write pass for `req.drives`.
pub fn build_part(req: &BuildRequest) -> Result<PartOutcome, BuildError> {
    let (_, cfg) = load_config(&req.pipeline)?;
    if req.drives.is_empty() {
        return Err(BuildError::Config(
            "no drives given (--drives DIR[@ROUTE]...)".into(),
        ));
    }
    let label_source = load_labels(req, &cfg)?;
    let mut ctxs = open_drives(req, &cfg, &label_source, None)?;
    // "part" keeps a part's hash apart from a dataset's over the same inputs.
    let inputs_hash = schedule::rank_hash(&format!(
        "part:{}",
        inputs_hash(&cfg, &ctxs, label_source.sha256(), req.format)
    ));
    if !req.force && req.out.is_dir() {
        if let Some(m) = read_manifest(&req.out)
            .ok()
            .filter(|m| m.inputs_hash == inputs_hash)
        {
            let size = std::fs::metadata(req.out.join(SAMPLES_FILE)).map(|m| m.len());
            if size.ok() == Some(m.samples_bytes) {
                return Ok(PartOutcome::of(&req.out, &m, true));
            }
        }
    }
    let mut inputs: Vec<PathBuf> = req.drives.iter().map(|d| d.dir.clone()).collect();
    inputs.push(req.pipeline.clone());
    inputs.extend(req.labels.clone());
    let staging = Staging::begin(&req.out, PART_OUTPUT, req.force, &inputs)?;

    let (mut plan, drops) = plan_drives(&mut ctxs, &cfg, &label_source)?;
    plan.shrink_to_fit();
    keep_used_frames(&mut plan, &mut ctxs);
    let path = staging.dir().join(SAMPLES_FILE);
    let sink = PartSink::create(&path, ctxs.len())?;
    let (sink, _) = write_all(req.progress, req.format, &cfg, &ctxs, &plan, sink)?;
    let (ranges, samples_bytes) = sink.finish()?;
    let manifest = PartManifest {
        schema: PART_SCHEMA.into(),
        tool: Tool {
            name: "ugvdata".into(),
            version: env!("CARGO_PKG_VERSION").into(),
        },
        inputs_hash,
        config_sha256: config_sha256(&cfg),
        format: serde_json::to_value(req.format).expect("format json"),
        labels_sha256: label_source.sha256().map(String::from),
        drives: ctxs
            .iter()
            .zip(drops)
            .zip(ranges)
            .map(|((c, d), r)| PartDrive {
                entry: c.entry(r.samples),
                dropped: d.0,
                offset: r.offset,
                bytes: r.bytes,
                sha256: r.sha256,
            })
            .collect(),
        samples_bytes,
    };
    let p = staging.dir().join("part.json");
    std::fs::write(&p, dataset_manifest::to_bytes(&manifest)).map_err(io_err(&p))?;
    staging.publish()?;
    Ok(PartOutcome::of(&req.out, &manifest, false))
}

/// Reads a part's `part.json`.
pub fn read_manifest(dir: &Path) -> Result<PartManifest, BuildError> {
    let p = dir.join("part.json");
    let bytes = std::fs::read(&p).map_err(io_err(&p))?;
    let m: PartManifest = serde_json::from_slice(&bytes)
        .map_err(|e| part_error(&p, 0, format!("not a dataset part manifest: {e}")))?;
    if m.schema != PART_SCHEMA {
        return Err(part_error(
            &p,
            0,
            format!("schema `{}`, expected `{PART_SCHEMA}`", m.schema),
        ));
    }
    Ok(m)
}

/// Where a drive's samples lie in `samples.bin`.
struct Range {
    offset: u64,
    bytes: u64,
    samples: u64,
    sha256: String,
}

/// The write pass's sink for a part: every sample, encoded, in plan order.
struct PartSink {
    path: PathBuf,
    out: BufWriter<File>,
    at: u64,
    ranges: Vec<Range>,
    /// The drive being written and the digest of its range so far.
    current: Option<(usize, Sha256)>,
    buf: Vec<u8>,
}

impl PartSink {
    fn create(path: &Path, drives: usize) -> Result<Self, BuildError> {
        let f = File::create(path).map_err(io_err(path))?;
        let mut out = BufWriter::with_capacity(1 << 20, f);
        out.write_all(MAGIC).map_err(io_err(path))?;
        let at = MAGIC.len() as u64;
        Ok(PartSink {
            path: path.to_path_buf(),
            out,
            at,
            // A drive with no samples still gets its (empty) range.
            ranges: (0..drives)
                .map(|_| Range {
                    offset: at,
                    bytes: 0,
                    samples: 0,
                    sha256: crate::hash::sha256_hex(b""),
                })
                .collect(),
            current: None,
            buf: Vec::new(),
        })
    }

    /// Closes the current drive's range.
    fn end_drive(&mut self) {
        if let Some((di, h)) = self.current.take() {
            self.ranges[di].sha256 = crate::hash::hex(&h.finalize());
        }
    }

    fn finish(mut self) -> Result<(Vec<Range>, u64), BuildError> {
        self.end_drive();
        self.out.flush().map_err(io_err(&self.path))?;
        let bytes = self.at;
        // Empty drives sit where the next drive starts.
        let mut next = bytes;
        for r in self.ranges.iter_mut().rev() {
            if r.samples == 0 {
                r.offset = next;
            } else {
                next = r.offset;
            }
        }
        Ok((self.ranges, bytes))
    }
}

impl Sink for PartSink {
    fn take(&mut self, di: usize, batch: Vec<Built>) -> Result<(), BuildError> {
        if self.current.as_ref().map(|(d, _)| *d) != Some(di) {
            self.end_drive();
            self.ranges[di].offset = self.at;
            self.current = Some((di, Sha256::new()));
        }
        for b in batch {
            self.buf.clear();
            encode(&b, &mut self.buf);
            self.out.write_all(&self.buf).map_err(io_err(&self.path))?;
            let (_, h) = self.current.as_mut().expect("set above");
            h.update(&self.buf);
            let r = &mut self.ranges[di];
            r.bytes += self.buf.len() as u64;
            r.samples += 1;
            self.at += self.buf.len() as u64;
        }
        Ok(())
    }
}

/// Names of the members a sample can have before `.json` (they are `&'static str` in
/// [`Built`]); a part stores the index.
const MEMBERS: [&str; 4] = ["rgb.png", "range.npy", "range.png", "intensity.png"];

/// Appends one sample record:
/// core = `u8 flags` (bit 0 LiDAR trigger; bits 1–5 camera time, camera row, points,
/// steering, class present), `u64 seq`, `i64 time_ns`, then the present fields
/// (`i64`, `u64`, `u64`, `f64`, `u64`);
/// payload = `u8 n` moments of 5 × 8 bytes (count, mean, m2, min, max), `u8` range shape
/// present + 3 × `u64`, `u8 n` members of (`u8` name index, `u32` length, bytes), `u8` raw
/// pixels / raw range present (bits 0, 1), each `u32` length + bytes.
pub(super) fn encode(b: &Built, out: &mut Vec<u8>) {
    let c = &b.core;
    let mut core = Vec::with_capacity(64);
    let flags = c.lidar as u8
        | (c.camera_time_ns.is_some() as u8) << 1
        | (c.camera_frame.is_some() as u8) << 2
        | (c.lidar_points.is_some() as u8) << 3
        | (c.steering.is_some() as u8) << 4
        | (c.class.is_some() as u8) << 5;
    core.push(flags);
    core.extend(c.seq.to_le_bytes());
    core.extend(c.time_ns.to_le_bytes());
    if let Some(t) = c.camera_time_ns {
        core.extend(t.to_le_bytes());
    }
    for v in [c.camera_frame, c.lidar_points].into_iter().flatten() {
        core.extend((v as u64).to_le_bytes());
    }
    if let Some(s) = c.steering {
        core.extend(s.to_le_bytes());
    }
    if let Some(k) = c.class {
        core.extend((k as u64).to_le_bytes());
    }
    out.extend((core.len() as u32).to_le_bytes());
    out.extend(&core);
    let len_at = out.len();
    out.extend([0u8; 4]);
    out.push(b.moments.len() as u8);
    for m in &b.moments {
        out.extend(m.count.to_le_bytes());
        for v in [m.mean, m.m2, m.min, m.max] {
            out.extend(v.to_le_bytes());
        }
    }
    match b.range_shape {
        Some(s) => {
            out.push(1);
            for v in s {
                out.extend((v as u64).to_le_bytes());
            }
        }
        None => out.push(0),
    }
    out.push(b.members.len() as u8);
    for (name, bytes) in &b.members {
        let id = MEMBERS
            .iter()
            .position(|m| m == name)
            .expect("a sample member is listed in MEMBERS");
        out.push(id as u8);
        out.extend((bytes.len() as u32).to_le_bytes());
        out.extend(bytes);
    }
    out.push(b.rgb.is_some() as u8 | (b.range.is_some() as u8) << 1);
    for raw in [&b.rgb, &b.range].into_iter().flatten() {
        out.extend((raw.len() as u32).to_le_bytes());
        out.extend(raw);
    }
    let payload = (out.len() - len_at - 4) as u32;
    out[len_at..len_at + 4].copy_from_slice(&payload.to_le_bytes());
}

/// Bounds-checked little-endian reads from one record's bytes.
struct Fields<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len());
        let Some(end) = end else {
            return Err(format!(
                "record ends after {} bytes, {} more expected",
                self.b.len(),
                n - (self.b.len() - self.at.min(self.b.len()))
            ));
        };
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4")))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8")))
    }
    fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn done(&self) -> Result<(), String> {
        if self.at != self.b.len() {
            return Err(format!("{} bytes left over", self.b.len() - self.at));
        }
        Ok(())
    }
}

fn decode_core(b: &[u8]) -> Result<SampleCore, String> {
    let mut f = Fields { b, at: 0 };
    let flags = f.u8()?;
    if flags >> 6 != 0 {
        return Err(format!("unknown flags {flags:#04x}"));
    }
    let seq = f.u64()?;
    let time_ns = f.u64()? as i64;
    let camera_time_ns = (flags & 2 != 0)
        .then(|| f.u64().map(|v| v as i64))
        .transpose()?;
    let camera_frame = (flags & 4 != 0)
        .then(|| f.u64().map(|v| v as usize))
        .transpose()?;
    let lidar_points = (flags & 8 != 0)
        .then(|| f.u64().map(|v| v as usize))
        .transpose()?;
    let steering = (flags & 16 != 0).then(|| f.f64()).transpose()?;
    let class = (flags & 32 != 0)
        .then(|| f.u64().map(|v| v as usize))
        .transpose()?;
    f.done()?;
    Ok(SampleCore {
        lidar: flags & 1 != 0,
        seq,
        time_ns,
        camera_time_ns,
        camera_frame,
        lidar_points,
        steering,
        class,
    })
}

/// A sample's payload: moments, range shape, members, raw pixel columns.
type Payload = (
    Vec<Moments>,
    Option<[usize; 3]>,
    Vec<(&'static str, Vec<u8>)>,
    Option<Vec<u8>>,
    Option<Vec<u8>>,
);

fn decode_payload(b: &[u8]) -> Result<Payload, String> {
    let mut f = Fields { b, at: 0 };
    let n = f.u8()?;
    let mut moments = Vec::with_capacity(n as usize);
    for _ in 0..n {
        moments.push(Moments {
            count: f.u64()?,
            mean: f.f64()?,
            m2: f.f64()?,
            min: f.f64()?,
            max: f.f64()?,
        });
    }
    let shape = match f.u8()? {
        0 => None,
        1 => Some([f.u64()? as usize, f.u64()? as usize, f.u64()? as usize]),
        v => return Err(format!("range shape flag {v}, expected 0 or 1")),
    };
    let n = f.u8()?;
    let mut members = Vec::with_capacity(n as usize);
    for _ in 0..n {
        let id = f.u8()? as usize;
        let name = *MEMBERS
            .get(id)
            .ok_or_else(|| format!("member name index {id}, expected < {}", MEMBERS.len()))?;
        let len = f.u32()? as usize;
        members.push((name, f.take(len)?.to_vec()));
    }
    let raw = f.u8()?;
    if raw >> 2 != 0 {
        return Err(format!("raw column flags {raw:#04x}"));
    }
    let mut col = |bit: u8| -> Result<Option<Vec<u8>>, String> {
        if raw & bit == 0 {
            return Ok(None);
        }
        let len = f.u32()? as usize;
        Ok(Some(f.take(len)?.to_vec()))
    };
    let rgb = col(1)?;
    let range = col(2)?;
    f.done()?;
    Ok((moments, shape, members, rgb, range))
}

/// Reads one drive's records from a part's sample file.
struct RecordReader {
    path: PathBuf,
    r: BufReader<File>,
    at: u64,
    end: u64,
    hash: Sha256,
}

impl RecordReader {
    fn open(path: &Path, offset: u64, bytes: u64) -> Result<Self, BuildError> {
        let f = File::open(path).map_err(io_err(path))?;
        let mut r = BufReader::with_capacity(1 << 20, f);
        r.seek(SeekFrom::Start(offset)).map_err(io_err(path))?;
        Ok(RecordReader {
            path: path.to_path_buf(),
            r,
            at: offset,
            end: offset + bytes,
            hash: Sha256::new(),
        })
    }

    fn read_len(&mut self, what: &str) -> Result<usize, BuildError> {
        let mut b = [0u8; 4];
        self.exact(&mut b, what)?;
        Ok(u32::from_le_bytes(b) as usize)
    }

    fn exact(&mut self, buf: &mut [u8], what: &str) -> Result<(), BuildError> {
        if self.at + buf.len() as u64 > self.end {
            return Err(part_error(
                &self.path,
                self.at,
                format!(
                    "{what} of {} bytes runs past the drive's range, which ends at {}",
                    buf.len(),
                    self.end
                ),
            ));
        }
        self.r.read_exact(buf).map_err(|e| {
            part_error(
                &self.path,
                self.at,
                format!("{what}: {e} (the file is shorter than part.json says)"),
            )
        })?;
        self.hash.update(&*buf);
        self.at += buf.len() as u64;
        Ok(())
    }

    /// The next record's core, and the length of its payload.
    fn core(&mut self) -> Result<(SampleCore, usize), BuildError> {
        let at = self.at;
        let n = self.read_len("core length")?;
        let mut b = vec![0u8; n];
        self.exact(&mut b, "sample core")?;
        let core = decode_core(&b).map_err(|d| part_error(&self.path, at, d))?;
        let payload = self.read_len("payload length")?;
        Ok((core, payload))
    }

    fn payload(&mut self, n: usize) -> Result<Payload, BuildError> {
        let at = self.at;
        let mut b = vec![0u8; n];
        self.exact(&mut b, "sample payload")?;
        decode_payload(&b).map_err(|d| part_error(&self.path, at, d))
    }

    /// Skips a payload without hashing it (the plan pass of a merge).
    fn skip(&mut self, n: usize) -> Result<(), BuildError> {
        if self.at + n as u64 > self.end {
            return Err(part_error(
                &self.path,
                self.at,
                format!("payload of {n} bytes runs past the drive's range"),
            ));
        }
        self.r.seek_relative(n as i64).map_err(io_err(&self.path))?;
        self.at += n as u64;
        Ok(())
    }
}

/// A merge.
#[derive(Debug, Clone)]
pub struct MergeRequest {
    /// The pipeline file (its `[dataset]` section must be the one the parts were made with).
    pub pipeline: PathBuf,
    /// Part directories.
    pub parts: Vec<PathBuf>,
    /// Dataset directory.
    pub out: PathBuf,
    /// Shard formats, when given: they must be the parts'.
    pub format: Option<FormatSet>,
    /// Replace an existing dataset.
    pub force: bool,
    /// Show a progress bar.
    pub progress: bool,
}

/// A drive as a merge knows it: what its part recorded.
struct MergeDrive {
    part: PathBuf,
    d: PartDrive,
    /// Camera time of each of its planned samples that has a frame (a plan's `cam` indexes it).
    cam_times: Vec<i64>,
}

impl DriveMeta for MergeDrive {
    fn name(&self) -> &str {
        &self.d.entry.name
    }

    fn split(&self) -> &str {
        &self.d.entry.split
    }

    fn route(&self) -> Option<&str> {
        self.d.entry.route.as_deref()
    }

    fn drive_json_sha256(&self) -> &str {
        &self.d.entry.drive_json_sha256
    }

    fn camera_time(&self, cam: usize) -> i64 {
        self.cam_times[cam]
    }

    fn entry(&self, samples: u64) -> DriveEntry {
        DriveEntry {
            samples,
            ..self.d.entry.clone()
        }
    }
}

/// Reads the parts' manifests and checks they belong together: same tool, config, formats and
/// labels, no drive twice. Returns the drives in name order and the format set.
fn open_parts(
    req: &MergeRequest,
    cfg: &DatasetConfig,
) -> Result<(Vec<MergeDrive>, FormatSet, Option<String>), BuildError> {
    if req.parts.is_empty() {
        return Err(BuildError::Config(
            "no parts given (--merge PART...)".into(),
        ));
    }
    let want_cfg = config_sha256(cfg);
    let mut drives = Vec::new();
    let mut first: Option<(PathBuf, PartManifest)> = None;
    for dir in &req.parts {
        let m = read_manifest(dir)?;
        let pj = dir.join("part.json");
        if m.tool.version != env!("CARGO_PKG_VERSION") {
            return Err(part_error(
                &pj,
                0,
                format!(
                    "made by ugvdata {}, this is {}: re-run the part with this version",
                    m.tool.version,
                    env!("CARGO_PKG_VERSION")
                ),
            ));
        }
        if m.config_sha256 != want_cfg {
            return Err(part_error(
                &pj,
                0,
                format!(
                    "made with another [dataset] section than {} (config_sha256 {} ≠ {want_cfg})",
                    req.pipeline.display(),
                    m.config_sha256
                ),
            ));
        }
        let size = std::fs::metadata(dir.join(SAMPLES_FILE))
            .map_err(io_err(&dir.join(SAMPLES_FILE)))?
            .len();
        if size != m.samples_bytes {
            return Err(part_error(
                &dir.join(SAMPLES_FILE),
                size,
                format!("{size} bytes, part.json says {}", m.samples_bytes),
            ));
        }
        if let Some((p0, m0)) = &first {
            if m.format != m0.format || m.labels_sha256 != m0.labels_sha256 {
                return Err(part_error(&pj, 0, format!(
                    "formats {} and labels {:?} differ from {}'s ({} and {:?}): every part must be made with the same --format and labels",
                    m.format, m.labels_sha256, p0.display(), m0.format, m0.labels_sha256
                )));
            }
        }
        for d in &m.drives {
            drives.push(MergeDrive {
                part: dir.join(SAMPLES_FILE),
                d: d.clone(),
                cam_times: Vec::new(),
            });
        }
        if first.is_none() {
            first = Some((dir.clone(), m));
        }
    }
    let (_, m0) = first.expect("at least one part");
    let format = m0
        .format
        .as_str()
        .map(FormatSet::parse)
        .or_else(|| {
            m0.format.as_array().map(|a| {
                let names: Vec<&str> = a.iter().filter_map(|v| v.as_str()).collect();
                FormatSet::parse(&names.join(","))
            })
        })
        .and_then(Result::ok)
        .ok_or_else(|| {
            BuildError::Config(format!("parts name an unknown shard format {}", m0.format))
        })?;
    if let Some(f) = req.format {
        if f != format {
            return Err(BuildError::Config(format!(
                "--format {:?}: the parts were made for {:?} (a part's rows depend on the formats)",
                f, format
            )));
        }
    }
    drives.sort_by(|a, b| a.name().cmp(b.name()));
    for w in drives.windows(2) {
        if w[0].name() == w[1].name() {
            return Err(BuildError::Config(format!(
                "drive `{}` is in two parts ({} and {}); give each drive to one part",
                w[0].name(),
                w[0].part.display(),
                w[1].part.display()
            )));
        }
    }
    Ok((drives, format, m0.labels_sha256))
}

/// The plan pass of a merge: every part's planned samples in the build's order (drives by
/// name, each drive's samples as its part wrote them).
fn replay_plan(drives: &mut [MergeDrive]) -> Result<Vec<Planned>, BuildError> {
    let mut plan = Vec::new();
    for (di, d) in drives.iter_mut().enumerate() {
        let mut r = RecordReader::open(&d.part, d.d.offset, d.d.bytes)?;
        for _ in 0..d.d.entry.samples {
            let (core, payload) = r.core()?;
            r.skip(payload)?;
            let cam = core.camera_time_ns.map(|t| {
                d.cam_times.push(t);
                (d.cam_times.len() - 1) as u32
            });
            plan.push(Planned {
                drive: di as u32,
                lidar: core.lidar,
                seq: core.seq,
                time_ns: core.time_ns,
                cam,
                steering: core.steering,
                class: core.class.map(|c| c as u32),
                corruption: Corruptions::Empty,
            });
        }
        if r.at != r.end {
            return Err(part_error(
                &d.part,
                r.at,
                format!(
                    "drive `{}`: {} samples end here, its range ends at {}",
                    d.name(),
                    d.d.entry.samples,
                    r.end
                ),
            ));
        }
    }
    Ok(plan)
}

/// Streams the kept samples from the parts into the shards, checking each drive's bytes.
fn replay_samples(
    drives: &[MergeDrive],
    plan: &[Planned],
    cfg: &DatasetConfig,
    sink: &mut ShardSink<MergeDrive>,
    bar: &indicatif::ProgressBar,
) -> Result<(), BuildError> {
    let mut next = 0;
    for (di, d) in drives.iter().enumerate() {
        let mut r = RecordReader::open(&d.part, d.d.offset, d.d.bytes)?;
        for _ in 0..d.d.entry.samples {
            let at = r.at;
            let (core, payload) = r.core()?;
            let kept = plan.get(next).filter(|p| p.di() == di && p.seq == core.seq);
            let Some(p) = kept else {
                // Dropped by rebalancing; read (and hashed) all the same.
                r.payload(payload)?;
                continue;
            };
            let (moments, range_shape, members, rgb, range) = r.payload(payload)?;
            if core.time_ns != p.time_ns {
                return Err(part_error(
                    &d.part,
                    at,
                    "the sample changed between the merge's two reads",
                ));
            }
            let b = Built {
                core,
                members,
                moments,
                range_shape,
                rgb,
                range,
                corruption: p.corruption.clone(),
            };
            sink.push(di, b.made(d, cfg))?;
            bar.inc(1);
            next += 1;
        }
        let got = crate::hash::hex(&std::mem::take(&mut r.hash).finalize());
        if got != d.d.sha256 {
            return Err(part_error(
                &d.part,
                d.d.offset,
                format!(
                    "drive `{}`: its {} bytes have sha256 {got}, part.json says {}",
                    d.name(),
                    d.d.bytes,
                    d.d.sha256
                ),
            ));
        }
    }
    if next != plan.len() {
        return Err(BuildError::Config(format!(
            "internal: {} of {} planned samples found in the parts",
            next,
            plan.len()
        )));
    }
    Ok(())
}

/// Merges parts into the dataset `build-dataset` would build over the same drives.
pub fn merge(req: &MergeRequest) -> Result<BuildOutcome, BuildError> {
    let (pipeline, cfg) = load_config(&req.pipeline)?;
    let (mut drives, format, labels_sha256) = open_parts(req, &cfg)?;
    let inputs_hash = inputs_hash(&cfg, &drives, labels_sha256.as_deref(), format);
    if !req.force && req.out.is_dir() {
        if let Some(o) = up_to_date(&req.out, &inputs_hash) {
            return Ok(o);
        }
    }
    let mut inputs = req.parts.clone();
    inputs.push(req.pipeline.clone());
    let staging = Staging::begin(&req.out, OUTPUT, req.force, &inputs)?;

    let mut plan = replay_plan(&mut drives)?;
    let mut drops = total_drops(drives.iter().map(|d| d.d.dropped.clone()));
    let balance_before = balance(&plan, &drives, &cfg);
    rebalance(&mut plan, &drives, &cfg, &mut drops);
    let class_cap = balance_classes(&mut plan, &drives, &cfg, &mut drops);
    plan.shrink_to_fit();
    if plan.is_empty() {
        return Err(no_samples(&drops));
    }
    let schedule_applies = schedule_applies(&cfg);
    if schedule_applies {
        assign_schedule(&mut plan, &drives, &cfg);
    }
    let tmp = staging.dir().to_path_buf();
    let bar = progress_bar(req.progress, plan.len() as u64, "merge", "samples");
    let mut sink = ShardSink::new(&drives, &cfg, format, &tmp);
    replay_samples(&drives, &plan, &cfg, &mut sink, &bar)?;
    bar.finish_and_clear();
    let skews = plan
        .iter()
        .filter_map(|p| p.skew_ns(&drives[p.di()]))
        .collect();
    let w = sink.close(skews)?;
    let f = Finish {
        out: &req.out,
        cfg: &cfg,
        pipeline: &pipeline,
        drives: &drives,
        plan: &plan,
        drops,
        balance_before,
        labels_sha256: labels_sha256.as_deref(),
        inputs_hash: &inputs_hash,
        tmp: &tmp,
        schedule_applies,
        class_cap,
    };
    let outcome = finish(f, w)?;
    staging.publish()?;
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn built(seed: u64) -> Built {
        let opt = |bit: u64, v: u64| (seed >> bit & 1 == 1).then_some(v);
        Built {
            core: SampleCore {
                lidar: seed & 1 == 1,
                seq: seed.wrapping_mul(7),
                time_ns: (seed as i64).wrapping_mul(-3),
                camera_time_ns: opt(1, seed ^ 5).map(|v| v as i64),
                camera_frame: opt(2, seed / 3).map(|v| v as usize),
                lidar_points: opt(3, seed % 1000).map(|v| v as usize),
                steering: opt(4, seed).map(|v| v as f64 / 7.0 - 50.0),
                class: opt(5, seed % 3).map(|v| v as usize),
            },
            members: (0..(seed % 4) as usize)
                .map(|i| {
                    (
                        MEMBERS[i],
                        vec![i as u8; (seed as usize).wrapping_mul(13).wrapping_add(i) % 300],
                    )
                })
                .collect(),
            moments: vec![
                Moments::default(),
                Moments::of([seed as f64, 1.5, -2.0].into_iter()),
            ],
            range_shape: opt(6, 16).map(|r| [1, r as usize, 900]),
            rgb: opt(7, 9).map(|n| vec![3; n as usize]),
            range: opt(8, 11).map(|n| vec![4; n as usize]),
            corruption: Corruptions::Empty,
        }
    }

    fn round_trip(b: &Built) -> Result<(SampleCore, Payload), String> {
        let mut out = Vec::new();
        encode(b, &mut out);
        let n = u32::from_le_bytes(out[..4].try_into().unwrap()) as usize;
        let core = decode_core(&out[4..4 + n])?;
        let p = u32::from_le_bytes(out[4 + n..8 + n].try_into().unwrap()) as usize;
        assert_eq!(out.len(), 8 + n + p);
        Ok((core, decode_payload(&out[8 + n..])?))
    }

    proptest! {
        #[test]
        fn records_round_trip(seed in any::<u64>()) {
            let b = built(seed);
            let (core, (moments, shape, members, rgb, range)) = round_trip(&b).unwrap();
            prop_assert_eq!(core, b.core.clone());
            // Bit for bit, infinities of an empty channel included.
            let bits = |m: &[Moments]| m.iter().map(|m| (m.count, m.mean.to_bits(), m.m2.to_bits(), m.min.to_bits(), m.max.to_bits())).collect::<Vec<_>>();
            prop_assert_eq!(bits(&moments), bits(&b.moments));
            prop_assert_eq!(shape, b.range_shape);
            prop_assert_eq!(members, b.members.clone());
            prop_assert_eq!(rgb, b.rgb.clone());
            prop_assert_eq!(range, b.range.clone());
        }

        #[test]
        fn damaged_records_are_errors_not_panics(seed in any::<u64>(), cut in any::<usize>(), flip in any::<(usize, u8)>()) {
            let mut out = Vec::new();
            encode(&built(seed), &mut out);
            let n = u32::from_le_bytes(out[..4].try_into().unwrap()) as usize;
            let (core, payload) = out[4..].split_at(n);
            let payload = &payload[4..];
            // Cut short: always an error.
            let c = cut % core.len();
            prop_assert!(decode_core(&core[..c]).is_err());
            if !payload.is_empty() {
                let c = cut % payload.len();
                prop_assert!(decode_payload(&payload[..c]).is_err());
                // A flipped byte: an error or a value, never a panic.
                let mut p = payload.to_vec();
                let i = flip.0 % p.len();
                p[i] ^= flip.1 | 1;
                let _ = decode_payload(&p);
            }
        }
    }
}
