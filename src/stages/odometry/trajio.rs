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
            .map_err(|e| OdometryError::File {
                path: path.to_path_buf(),
                detail: format!("{e} (data line {})", e_index(&e) + 1),
            })?;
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

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Bytes::Mapped(m) => m,
            Bytes::Read(v) => v,
        }
    }
}

fn e_index(e: &ugv_algo::traj::TrajError) -> usize {
    match e {
        ugv_algo::traj::TrajError::Unordered { index, .. }
        | ugv_algo::traj::TrajError::BadStamp { index, .. } => *index,
        _ => 0,
    }
}

/// Parses a text file in pieces split at newlines, on all cores; the rows (and the first
/// error, by line) are those of a sequential parse.
fn in_parallel<T: Send>(
    bytes: &[u8],
    part: fn(&[u8], usize) -> Result<Vec<T>, TrajFileError>,
) -> Result<Vec<T>, TrajFileError> {
    const PIECE: usize = 4 << 20;
    let mut cuts = vec![0usize];
    while *cuts.last().unwrap() < bytes.len() {
        let from = (cuts.last().unwrap() + PIECE).min(bytes.len());
        let end = bytes[from..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |k| from + k + 1);
        cuts.push(end);
    }
    let pieces: Vec<(&[u8], usize)> = {
        let mut line = 1;
        cuts.windows(2)
            .map(|w| {
                let p = &bytes[w[0]..w[1]];
                let first = line;
                line += p.iter().filter(|&&b| b == b'\n').count();
                (p, first)
            })
            .collect()
    };
    let parsed: Vec<Result<Vec<T>, TrajFileError>> =
        pieces.par_iter().map(|(p, l)| part(p, *l)).collect();
    let mut out = Vec::new();
    for r in parsed {
        out.extend(r?);
    }
    if out.is_empty() {
        return Err(TrajFileError::Empty);
    }
    Ok(out)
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
        detail: format!("{e} (row {})", e_index(&e)),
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
}
