//! The decode floor of a built dataset (issue #8): each piece of unavoidable work measured
//! alone, so `build-dataset`'s wall time can be compared with their sum.
//!
//! 1. read every byte of the drive store's files;
//! 2. decode only the camera frames the dataset uses (bytes preloaded, all cores, with the
//!    dataset's own `jpeg_scaling`, without the resize);
//! 3. decode every LiDAR packet into scans (one thread, as build-dataset's reader does).
//!
//! Usage: decode_floor STORE DATASET [--json]
//! (`cargo build --release --example decode_floor`)

use std::io::Read;
use std::path::PathBuf;
use std::time::Instant;

use polars::prelude::*;
use rayon::prelude::*;
use ugvdata::config::dataset::{DatasetConfig, JpegScaling};
use ugvdata::shared::camera::{self, CameraIndex, FrameKind};
use ugvdata::shared::scans::ScanSource;
use ugvdata::store::reader::Drive;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let json = args.iter().any(|a| a == "--json");
    let pos: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    anyhow::ensure!(pos.len() == 2, "usage: decode_floor STORE DATASET [--json]");
    let (store, dataset) = (PathBuf::from(pos[0]), PathBuf::from(pos[1]));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dataset.join("manifest.json"))?)?;
    let cfg: DatasetConfig = serde_json::from_value(manifest["pipeline"]["config"].clone())
        .map_err(|e| {
            anyhow::anyhow!(
                "{}: pipeline.config: {e}",
                dataset.join("manifest.json").display()
            )
        })?;

    // 1. every byte of the store.
    let t = Instant::now();
    let mut bytes = 0u64;
    let mut buf = vec![0u8; 1 << 20];
    let mut todo = vec![store.clone()];
    while let Some(dir) = todo.pop() {
        for e in std::fs::read_dir(&dir)? {
            let p = e?.path();
            if p.is_dir() {
                todo.push(p);
                continue;
            }
            let mut f = std::fs::File::open(&p)?;
            loop {
                let n = f.read(&mut buf)?;
                if n == 0 {
                    break;
                }
                bytes += n as u64;
            }
        }
    }
    let read_s = t.elapsed().as_secs_f64();

    // 2. the used camera frames.
    let drive = Drive::open(&store)?;
    let idx = dataset.join("index.parquet");
    let df = ParquetReader::new(std::fs::File::open(&idx)?)
        .with_columns(Some(vec!["camera_time_ns".into()]))
        .finish()?;
    let times: Vec<i64> = df
        .column("camera_time_ns")?
        .i64()?
        .iter()
        .flatten()
        .collect();
    let (_, cam) = drive
        .streams_with_role(ugvdata::config::Role::Camera)
        .into_iter()
        .next()
        .ok_or_else(|| anyhow::anyhow!("{}: no camera stream", store.display()))?;
    let cindex = CameraIndex::load(&drive, cam, cfg.camera.clock)?;
    let mut blobs = drive.blobs(cam)?;
    let mut jpegs = Vec::with_capacity(times.len());
    for &t in &times {
        let i = cindex.times.partition_point(|&x| x < t);
        anyhow::ensure!(cindex.times.get(i) == Some(&t), "no camera frame at {t} ns");
        jpegs.push(blobs.get(cindex.blobs[i])?.to_vec());
    }
    let (w, h) = (cfg.camera.width, cfg.camera.height);
    let t = Instant::now();
    let decoded: usize = jpegs
        .par_iter()
        .map(|j| match cfg.camera.jpeg_scaling {
            JpegScaling::Dct => ugv_jpeg::decode_draft(j, w, h).map(|d| d.pixels.len()),
            JpegScaling::None => {
                camera::decode_rgb(j, &FrameKind::Compressed).map(|(_, _, p)| p.len())
            }
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow::anyhow!(e))?
        .iter()
        .sum();
    let jpeg_s = t.elapsed().as_secs_f64();

    // 3. every packet into scans.
    let (_, lidar) = drive
        .streams_with_role(ugvdata::config::Role::Lidar)
        .into_iter()
        .next()
        .ok_or_else(|| anyhow::anyhow!("{}: no lidar stream", store.display()))?;
    let t = Instant::now();
    let mut src = ScanSource::new(&drive, lidar, &cfg.lidar, true)?;
    let (mut scans, mut points) = (0usize, 0usize);
    while let Some(item) = src.next_scan()? {
        scans += 1;
        points += item.scan.points.len();
    }
    let lidar_s = t.elapsed().as_secs_f64();

    let floor = read_s + jpeg_s + lidar_s;
    if json {
        println!(
            "{}",
            serde_json::json!({
                "store_bytes": bytes, "read_s": read_s,
                "frames": jpegs.len(), "decoded_bytes": decoded, "jpeg_s": jpeg_s,
                "jpeg_scaling": cfg.camera.jpeg_scaling, "threads": rayon::current_num_threads(),
                "scans": scans, "points": points, "lidar_s": lidar_s,
                "floor_s": floor,
            })
        );
    } else {
        println!("read {bytes} B in {read_s:.3} s; {} frames decoded in {jpeg_s:.3} s ({} threads); {scans} scans, {points} points in {lidar_s:.3} s; floor {floor:.3} s", jpegs.len(), rayon::current_num_threads());
    }
    Ok(())
}
