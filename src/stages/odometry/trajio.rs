//! Trajectories in and out: TUM and KITTI files, odometry and ground-truth streams of a
//! drive store, and TUM output that evo re-reads.

use std::path::Path;

use rayon::prelude::*;
use ugv_algo::odometry::fusion::OdomSample;
use ugv_algo::traj::{Pose, Trajectory};
use ugv_formats::trajfile::{parse_kitti_part, parse_tum_part, write_tum, TrajFileError, TumRow};

use super::OdometryError;
use crate::store::manifest::Stream;
use crate::store::reader::{Drive, Frame};

/// Trajectory file layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TrajFormat {
    /// `timestamp tx ty tz qx qy qz qw` per line.
    Tum,
    /// Twelve numbers per line (row-major 3×4), matched by line number.
    Kitti,
}

/// Reads a trajectory file.
pub fn read_file(
    path: &Path,
    format: TrajFormat,
    allow_duplicates: bool,
) -> Result<Trajectory, OdometryError> {
    let bytes = map_or_read(path).map_err(|e| OdometryError::Io(path.to_path_buf(), e))?;
    let bad = |e: TrajFileError| OdometryError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let traj = match format {
        TrajFormat::Tum => {
            let rows = in_parallel(&bytes, parse_tum_part).map_err(bad)?;
            let quats: Vec<[f64; 4]> = rows
                .iter()
                .map(|r| [r.q_xyzw[3], r.q_xyzw[0], r.q_xyzw[1], r.q_xyzw[2]])
                .collect();
            // Per pose and in order, so the same poses on any thread count.
            let poses = rows
                .par_iter()
                .zip(&quats)
                .map(|(r, q)| Pose::from_quat_wxyz(r.xyz, *q))
                .collect();
            Trajectory {
                stamps: rows.iter().map(|r| r.t).collect(),
                poses,
                quats_wxyz: Some(quats),
            }
        }
        TrajFormat::Kitti => {
            let rows = in_parallel(&bytes, parse_kitti_part).map_err(bad)?;
            Trajectory {
                stamps: Vec::new(),
                poses: rows
                    .iter()
                    .map(|m| Pose {
                        r: [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]],
                        t: [m[3], m[7], m[11]],
                    })
                    .collect(),
                quats_wxyz: None,
            }
        }
    };
    if traj.is_timed() {
        traj.check_stamps(allow_duplicates)
            .map_err(|e| stamp_error(path, &e))?;
    }
    Ok(traj)
}

/// A file's bytes: mapped (no copy into a zeroed buffer: on 2 × 107 MB of TUM text that copy
/// was ~10 % of the run), or read when it cannot be mapped (empty files, pipes).
fn map_or_read(path: &Path) -> std::io::Result<Bytes> {
    let f = std::fs::File::open(path)?;
    if f.metadata()?.len() > 0 {
        // SAFETY: the file is opened read-only and only read through the map; a concurrent
        // writer truncating it could fault, the contract every mmap-based reader has (the
        // log readers in ugv-formats map their inputs the same way).
        if let Ok(m) = unsafe { memmap2::Mmap::map(&f) } {
            return Ok(Bytes::Mapped(m));
        }
    }
    let mut v = Vec::new();
    std::io::Read::read_to_end(&mut &f, &mut v)?;
    Ok(Bytes::Read(v))
}

/// A file's bytes, mapped or read.
enum Bytes {
    Mapped(memmap2::Mmap),
    Read(Vec<u8>),
}

impl Bytes {
    /// Drops the mapped pages of `start..end` from this process's resident set once parsed
    /// (the page cache keeps them); nothing to do for bytes read into memory.
    fn release(&self, start: usize, end: usize) {
        if let Bytes::Mapped(m) = self {
            crate::mapped::release(m, start, end);
        }
    }
}

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Bytes::Mapped(m) => m,
            Bytes::Read(v) => v,
        }
    }
}

/// A file's stamp error, naming its data line.
pub fn stamp_error(path: &Path, e: &ugv_algo::traj::TrajError) -> OdometryError {
    OdometryError::File {
        path: path.to_path_buf(),
        detail: format!("{e} (data line {})", stamp_error_index(e) + 1),
    }
}

/// The pose index a stamp error names (0 for other errors).
fn stamp_error_index(e: &ugv_algo::traj::TrajError) -> usize {
    match e {
        ugv_algo::traj::TrajError::Unordered { index, .. }
        | ugv_algo::traj::TrajError::BadStamp { index, .. } => *index,
        _ => 0,
    }
}

/// Bytes of text parsed as one piece: large enough to amortise a task, small enough to
/// spread a file over every core.
const PIECE: usize = 4 << 20;

/// Pieces `(from, to, first line)` of `bytes` from `start` (at line `line`), each ending at a
/// newline after [`PIECE`] bytes, at most `limit` of them; and the line after the last.
/// Streamed and whole-file parses cut the same pieces, so they see the same lines.
fn pieces(
    bytes: &[u8],
    start: usize,
    mut line: usize,
    limit: usize,
) -> (Vec<(usize, usize, usize)>, usize) {
    let mut ends = Vec::new();
    let mut from = start;
    while from < bytes.len() && ends.len() < limit {
        let cut = (from + PIECE).min(bytes.len());
        let to = bytes[cut..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |k| cut + k + 1);
        ends.push((from, to));
        from = to;
    }
    // Counting the lines is a pass over every byte: on all cores (it was 7 % of a run).
    let lines: Vec<usize> = ends
        .par_iter()
        .map(|&(a, b)| count_newlines(&bytes[a..b]))
        .collect();
    let mut out = Vec::with_capacity(ends.len());
    for ((a, b), n) in ends.into_iter().zip(lines) {
        out.push((a, b, line));
        line += n;
    }
    (out, line)
}

/// Newlines in `b`, found with memchr's vector search: `filter().count()` widened every byte
/// to 64 bits and was 13 % of a 10 M-pose run (lines are ~100 bytes, so matches are sparse).
fn count_newlines(b: &[u8]) -> usize {
    memchr::memchr_iter(b'\n', b).count()
}

/// Parses the given pieces of `bytes` on all cores; the rows (and the first error, by line)
/// are those of a sequential parse.
fn parse_pieces<T: Send>(
    bytes: &[u8],
    cut: &[(usize, usize, usize)],
    part: fn(&[u8], usize) -> Result<Vec<T>, TrajFileError>,
) -> Result<Vec<T>, TrajFileError> {
    let parsed: Vec<Result<Vec<T>, TrajFileError>> = cut
        .par_iter()
        .map(|&(from, to, line)| part(&bytes[from..to], line))
        .collect();
    let mut out = Vec::new();
    for r in parsed {
        out.extend(r?);
    }
    Ok(out)
}

/// Parses a text file in pieces split at newlines, on all cores; the rows (and the first
/// error, by line) are those of a sequential parse.
fn in_parallel<T: Send>(
    bytes: &[u8],
    part: fn(&[u8], usize) -> Result<Vec<T>, TrajFileError>,
) -> Result<Vec<T>, TrajFileError> {
    let (cut, _) = pieces(bytes, 0, 1, usize::MAX);
    let out = parse_pieces(bytes, &cut, part)?;
    if out.is_empty() {
        return Err(TrajFileError::Empty);
    }
    Ok(out)
}

/// A TUM file read front to back in batches of rows, for evaluations that cannot hold a
/// whole trajectory: each batch is a few pieces parsed on all cores, and the pages of the
/// mapping behind it are released, so memory stays flat however long the file is.
pub struct TumStream {
    path: std::path::PathBuf,
    bytes: Bytes,
    /// Bytes parsed so far.
    done: usize,
    /// Line number at `done`.
    line: usize,
    /// Poses returned so far.
    poses: usize,
}

impl TumStream {
    /// Opens `path` (mapped, or read when it cannot be mapped).
    pub fn open(path: &Path) -> Result<TumStream, OdometryError> {
        Ok(TumStream {
            path: path.to_path_buf(),
            bytes: map_or_read(path).map_err(|e| OdometryError::Io(path.to_path_buf(), e))?,
            done: 0,
            line: 1,
            poses: 0,
        })
    }

    /// The next rows in file order; `None` after the last. A file without any pose is
    /// [`TrajFileError::Empty`], as for [`read_file`].
    pub fn next_batch(&mut self) -> Result<Option<Vec<TumRow>>, OdometryError> {
        let bad = |e: TrajFileError| OdometryError::File {
            path: self.path.clone(),
            detail: e.to_string(),
        };
        loop {
            if self.done >= self.bytes.len() {
                return if self.poses == 0 {
                    Err(bad(TrajFileError::Empty))
                } else {
                    Ok(None)
                };
            }
            let limit = 2 * rayon::current_num_threads().max(1);
            let (cut, line) = pieces(&self.bytes, self.done, self.line, limit);
            let rows = parse_pieces(&self.bytes, &cut, parse_tum_part).map_err(bad)?;
            let end = cut.last().map_or(self.done, |c| c.1);
            self.bytes.release(self.done, end);
            (self.done, self.line) = (end, line);
            self.poses += rows.len();
            if !rows.is_empty() {
                return Ok(Some(rows));
            }
        }
    }

    /// Rows still to come, estimated from the bytes per row so far (0 before any).
    pub fn rows_left_hint(&self) -> usize {
        if self.done == 0 || self.poses == 0 {
            return 0;
        }
        let per_row = self.done as f64 / self.poses as f64;
        ((self.bytes.len() - self.done) as f64 / per_row * 1.01) as usize + 1
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// TUM text of `stamps` and planar poses `[x, y, yaw]`.
pub fn tum_of_planar(stamps: &[f64], poses: &[[f64; 3]]) -> String {
    let rows: Vec<TumRow> = stamps
        .iter()
        .zip(poses)
        .map(|(&t, p)| {
            let (s, c) = (p[2] / 2.0).sin_cos();
            TumRow {
                t,
                xyz: [p[0], p[1], 0.0],
                q_xyzw: [0.0, 0.0, s, c],
            }
        })
        .collect();
    write_tum(&rows)
}

/// TUM text of a trajectory.
pub fn tum_of(traj: &Trajectory) -> String {
    let rows: Vec<TumRow> = traj
        .stamps
        .iter()
        .zip(&traj.poses)
        .map(|(&t, p)| TumRow {
            t,
            xyz: p.t,
            q_xyzw: p.quat_xyzw(),
        })
        .collect();
    write_tum(&rows)
}

/// Seconds since the Unix epoch of nanosecond stamps (f64 keeps ~0.2 µs at today's epoch).
pub fn seconds(ns: &[i64]) -> Vec<f64> {
    ns.iter().map(|&t| t as f64 * 1e-9).collect()
}

/// A stream of poses (PoseStamped, PoseWithCovarianceStamped, Odometry) as a trajectory on
/// the header clock.
pub fn read_pose_stream(drive: &Drive, stream: &Stream) -> Result<Trajectory, OdometryError> {
    let f = drive.read_columns(
        stream,
        &[
            "log_time_ns",
            "header_stamp_ns",
            "x",
            "y",
            "z",
            "qx",
            "qy",
            "qz",
            "qw",
        ],
    )?;
    let t = seconds(&f.times(true)?);
    let (x, y, z) = (f.f64("x")?, f.f64("y")?, f.f64("z")?);
    let (qx, qy, qz, qw) = (f.f64("qx")?, f.f64("qy")?, f.f64("qz")?, f.f64("qw")?);
    let quats: Vec<[f64; 4]> = (0..t.len()).map(|i| [qw[i], qx[i], qy[i], qz[i]]).collect();
    let traj = Trajectory {
        poses: (0..t.len())
            .map(|i| Pose::from_quat_wxyz([x[i], y[i], z[i]], quats[i]))
            .collect(),
        stamps: t,
        quats_wxyz: Some(quats),
    };
    let table = drive.table_path(stream);
    for (i, p) in traj.poses.iter().enumerate() {
        if !p.t.iter().all(|v| v.is_finite()) || !quats_ok(&traj, i) {
            return Err(OdometryError::File {
                path: table,
                detail: format!("row {i}: pose is not finite"),
            });
        }
    }
    traj.check_stamps(false).map_err(|e| OdometryError::File {
        path: table.clone(),
        detail: format!("{e} (row {})", stamp_error_index(&e)),
    })?;
    Ok(traj)
}

fn quats_ok(t: &Trajectory, i: usize) -> bool {
    t.quats_wxyz
        .as_ref()
        .is_none_or(|q| q[i].iter().all(|v| v.is_finite()))
}

/// An Odometry stream as planar samples (pose, twist and their covariances).
pub fn read_odometry(
    drive: &Drive,
    stream: &Stream,
) -> Result<(Trajectory, Vec<OdomSample>), OdometryError> {
    let traj = read_pose_stream(drive, stream)?;
    let f: Frame =
        drive.read_columns(stream, &["vx", "wz", "pose_covariance", "twist_covariance"])?;
    let (vx, wz) = (f.f64("vx")?, f.f64("wz")?);
    let pc = f.list_f64("pose_covariance")?;
    let tc = f.list_f64("twist_covariance")?;
    let table = drive.table_path(stream);
    let mut out = Vec::with_capacity(traj.len());
    for i in 0..traj.len() {
        let (p, c) = (&pc[i], &tc[i]);
        if p.len() != 36 || c.len() != 36 {
            return Err(OdometryError::File {
                path: table,
                detail: format!(
                    "row {i}: covariances have {} and {} entries, expected 36 each",
                    p.len(),
                    c.len()
                ),
            });
        }
        // Planar parts of the 6×6 (x y z roll pitch yaw) covariances: indices 0, 1, 5.
        let at = |m: &Vec<f64>, a: usize, b: usize| m[a * 6 + b];
        let k = [0, 1, 5];
        let mut pose_cov = [[0.0; 3]; 3];
        for (a, &ia) in k.iter().enumerate() {
            for (b, &ib) in k.iter().enumerate() {
                pose_cov[a][b] = at(p, ia, ib);
            }
        }
        let kt = [0, 5];
        let mut twist_cov = [[0.0; 2]; 2];
        for (a, &ia) in kt.iter().enumerate() {
            for (b, &ib) in kt.iter().enumerate() {
                twist_cov[a][b] = at(c, ia, ib);
            }
        }
        let pose = &traj.poses[i];
        out.push(OdomSample {
            t: traj.stamps[i],
            pose: [pose.t[0], pose.t[1], pose.yaw()],
            pose_cov,
            twist: [vx[i], wz[i]],
            twist_cov,
        });
    }
    Ok((traj, out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_mapped_and_an_empty_one_read_with_the_same_result() {
        let d = tempfile::tempdir().unwrap();
        let full = d.path().join("t.tum");
        std::fs::write(&full, "1.0 1 2 3 0 0 0 1\n2.0 2 2 3 0 0 0 1\n").unwrap();
        assert!(matches!(map_or_read(&full).unwrap(), Bytes::Mapped(_)));
        let t = read_file(&full, TrajFormat::Tum, false).unwrap();
        assert_eq!(t.stamps, vec![1.0, 2.0]);
        assert_eq!(t.poses[1].t, [2.0, 2.0, 3.0]);
        let empty = d.path().join("e.tum");
        std::fs::write(&empty, "").unwrap();
        assert!(matches!(map_or_read(&empty).unwrap(), Bytes::Read(ref v) if v.is_empty()));
        let e = read_file(&empty, TrajFormat::Tum, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no poses"), "{e}");
    }

    #[test]
    fn newlines_are_counted_in_every_block_and_tail() {
        for len in [0, 1, 31, 32, 33, 8159, 8160, 8161, 20_000] {
            let b: Vec<u8> = (0..len)
                .map(|i| if i % 7 == 0 { b'\n' } else { b'x' })
                .collect();
            let want = b.iter().filter(|&&c| c == b'\n').count();
            assert_eq!(count_newlines(&b), want, "{len}");
        }
        // Every byte a newline: each lane reaches its 255 limit.
        assert_eq!(count_newlines(&[b'\n'; 9000]), 9000);
    }
}
