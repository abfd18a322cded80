//! The write pass: a producer thread per drive reads frames and assembles scans, rayon turns
//! each batch into samples, and one writer thread appends them to the shards in plan order.

use super::*;

/// One sample's work for the parallel part of the write pass.
pub(super) struct Job<'p> {
    pub(super) p: &'p Planned,
    pub(super) jpeg: Option<Vec<u8>>,
    pub(super) scan: Option<(
        ugv_algo::lidar::Scan,
        std::sync::Arc<ugv_algo::lidar::RangeImager>,
    )>,
}

pub(super) fn missing_scan(ctx: &DriveCtx, want: u64) -> BuildError {
    BuildError::Data(DataError::Drive {
        path: ctx.drive.dir.clone(),
        detail: format!(
            "LiDAR scan {want} seen when planning is missing when writing (the drive changed?)"
        ),
    })
}

/// Reads the camera bytes and assembles the scans of a drive's samples, in batches.
pub(super) fn produce<'p>(
    ctx: &DriveCtx,
    cfg: &DatasetConfig,
    items: &'p [Planned],
    tx: &std::sync::mpsc::SyncSender<Result<Vec<Job<'p>>, BuildError>>,
) -> Result<(), BuildError> {
    let mut cam_blobs = match &ctx.camera {
        Some((n, _)) => Some(ctx.drive.blobs(&ctx.drive.manifest.streams[n])?),
        None => None,
    };
    let mut src = match (&ctx.lidar, cfg.inputs.contains(&Input::Range)) {
        (Some(n), true) => {
            let mut s = scans::ScanSource::new(
                &ctx.drive,
                &ctx.drive.manifest.streams[n],
                &cfg.lidar,
                true,
            )?;
            // Only range images are made of the points: the rear half need not be decoded.
            s.restrict_to_image(&cfg.lidar);
            Some(s)
        }
        _ => None,
    };
    let mut image_cfg: Option<std::sync::Arc<ugv_algo::lidar::RangeImager>> = None;
    for chunk in items.chunks(BATCH) {
        let mut jobs = Vec::with_capacity(chunk.len());
        for p in chunk {
            let jpeg = match (p.cam(), &ctx.camera, cam_blobs.as_mut()) {
                (Some(ci), Some((_, idx)), Some(b)) => Some(b.get(idx.blobs[ci])?.to_vec()),
                _ => None,
            };
            let mut scan = None;
            if let (Some(src), Some(want)) = (src.as_mut(), p.scan()) {
                let item = loop {
                    let item = src.next_scan()?.ok_or_else(|| missing_scan(ctx, want))?;
                    match item.scan.meta.index.cmp(&want) {
                        std::cmp::Ordering::Less => continue,
                        std::cmp::Ordering::Equal => break item,
                        std::cmp::Ordering::Greater => return Err(missing_scan(ctx, want)),
                    }
                };
                if image_cfg.is_none() {
                    let elev = src.ring_elevations_deg().expect("a scan came out");
                    image_cfg = Some(std::sync::Arc::new(scans::image_config(&cfg.lidar, elev)?));
                }
                scan = Some((item.scan, image_cfg.clone().expect("set above")));
            }
            jobs.push(Job { p, jpeg, scan });
        }
        if tx.send(Ok(jobs)).is_err() {
            // The consumer stopped on an error of its own.
            return Ok(());
        }
    }
    Ok(())
}

pub(super) struct Made {
    pub(super) rec: SampleRecord,
    pub(super) moments: Vec<Moments>,
    pub(super) range_shape: Option<[usize; 3]>,
}

/// The `.json` member of a sample.
#[derive(Serialize)]
pub(super) struct SampleJson<'a> {
    pub(super) key: &'a str,
    pub(super) drive: &'a str,
    pub(super) route: Option<&'a str>,
    pub(super) split: &'a str,
    pub(super) time_ns: i64,
    pub(super) lidar_time_ns: Option<i64>,
    pub(super) lidar_scan: Option<u64>,
    pub(super) lidar_points: Option<usize>,
    pub(super) camera_time_ns: Option<i64>,
    pub(super) camera_frame: Option<usize>,
    pub(super) skew_ms: Option<f64>,
    pub(super) steering: Option<f64>,
    pub(super) steering_class: Option<&'a str>,
    pub(super) class: Option<&'a str>,
    pub(super) class_index: Option<usize>,
    pub(super) corruption: Vec<&'static str>,
}

pub(super) struct Written {
    pub(super) shards: Vec<ShardEntry>,
    pub(super) channels: Vec<(String, Moments)>,
    pub(super) skews: Vec<i64>,
    pub(super) range_shape: Option<[usize; 3]>,
}

/// One sample's members and statistics; `rows` also fills the Parquet row's pixel columns.
pub(super) fn make(
    job: &Job,
    ctx: &DriveCtx,
    cfg: &DatasetConfig,
    train: bool,
    rows: bool,
) -> Result<Made, BuildError> {
    let p = job.p;
    let key = p.key_in(ctx);
    let mut members: Vec<(&'static str, Vec<u8>)> = Vec::new();
    let mut moments = Vec::new();
    let mut row = ParquetRow {
        key: key.clone(),
        drive: ctx.name.clone(),
        route: ctx.route.clone(),
        lidar_time_ns: p.scan().map(|_| p.time_ns),
        lidar_scan: p.scan().map(|s| s as i64),
        camera_time_ns: None,
        camera_frame: None,
        skew_ns: p.skew_ns(ctx),
        steering: p.steering,
        steering_class: p.steering.map(|s| {
            STEERING_CLASSES[labels::steering_class(s, cfg.steering.straight_threshold)].to_string()
        }),
        class: p.class().map(|c| cfg.environment.classes[c].clone()),
        class_index: p.class().map(|c| c as i64),
        corruption: p.corruption.iter().map(|c| c.name().to_string()).collect(),
        rgb: None,
        range: None,
    };
    let mut camera_frame = None;
    let mut range_shape = None;
    let mut camera_time = None;
    if let Some(c) = camera_part(job, ctx, cfg, train, rows)? {
        moments.extend(c.moments);
        members.push(("rgb.png", c.png));
        camera_frame = Some(c.frame);
        camera_time = Some(c.time);
        row.rgb = c.pixels;
    }
    row.camera_time_ns = camera_time;
    row.camera_frame = camera_frame.map(|f| f as i64);
    if let Some((scan, ic)) = &job.scan {
        let r = range_part(&scans::range_image(scan, ic)?, cfg, train, rows);
        moments.extend(r.moments);
        members.extend(r.members);
        range_shape = Some(r.shape);
        row.range = r.raw;
    }
    let sj = SampleJson {
        key: &key,
        drive: &ctx.name,
        route: ctx.route.as_deref(),
        split: &ctx.split,
        time_ns: p.time_ns,
        lidar_time_ns: p.scan().map(|_| p.time_ns),
        lidar_scan: p.scan(),
        lidar_points: job.scan.as_ref().map(|(s, _)| s.meta.points),
        camera_time_ns: camera_time,
        camera_frame,
        skew_ms: p.skew_ns(ctx).map(|s| s as f64 / 1e6),
        steering: p.steering,
        steering_class: p
            .steering
            .map(|s| STEERING_CLASSES[labels::steering_class(s, cfg.steering.straight_threshold)]),
        class: p.class().map(|c| cfg.environment.classes[c].as_str()),
        class_index: p.class(),
        corruption: p.corruption.iter().map(|c| c.name()).collect(),
    };
    let mut js = serde_json::to_vec(&sj).expect("sample json");
    js.push(b'\n');
    members.push(("json", js));
    Ok(Made {
        rec: SampleRecord { key, members, row },
        moments,
        range_shape,
    })
}

/// What a sample's camera frame adds.
struct CameraPart {
    png: Vec<u8>,
    /// Per-channel moments (training samples only).
    moments: Vec<Moments>,
    /// Row of the frame in the camera table.
    frame: usize,
    time: i64,
    /// RGB8 pixels for the Parquet row, when a format wants them.
    pixels: Option<Vec<u8>>,
}

/// Decodes and resizes the sample's camera frame, if it has one.
fn camera_part(
    job: &Job,
    ctx: &DriveCtx,
    cfg: &DatasetConfig,
    train: bool,
    rows: bool,
) -> Result<Option<CameraPart>, BuildError> {
    let (Some(ci), Some(bytes), Some((_, idx))) = (job.p.cam(), &job.jpeg, &ctx.camera) else {
        return Ok(None);
    };
    let (w, h) = (cfg.camera.width, cfg.camera.height);
    let px =
        camera::prepare(bytes, idx.kind(ci), w, h, cfg.camera.jpeg_scaling).map_err(|detail| {
            BuildError::Frame {
                path: ctx.drive.dir.clone(),
                frame: idx.frame(ci),
                row: idx.rows[ci] as usize,
                detail,
            }
        })?;
    Ok(Some(CameraPart {
        moments: if train {
            Moments::of_u8_channels(&px, 3)
        } else {
            Vec::new()
        },
        png: camera::png_rgb(&px, w, h),
        frame: idx.rows[ci] as usize,
        time: idx.times[ci],
        pixels: rows.then_some(px),
    }))
}

/// What a sample's range image adds.
struct RangePart {
    /// `range.npy`, or `range.png` (and `intensity.png`).
    members: Vec<(&'static str, Vec<u8>)>,
    /// Range (and intensity) moments over cells with a return (training samples only).
    moments: Vec<Moments>,
    shape: [usize; 3],
    /// float32 LE cells for the Parquet row, when a format wants them.
    raw: Option<Vec<u8>>,
}

fn range_part(
    img: &ugv_algo::lidar::RangeImage,
    cfg: &DatasetConfig,
    train: bool,
    rows: bool,
) -> RangePart {
    let mut moments = Vec::new();
    if train {
        moments.push(Moments::of(
            img.range_m.iter().filter(|&&r| r > 0.0).map(|&r| r as f64),
        ));
        if cfg.lidar.intensity {
            moments.push(Moments::of(
                img.range_m
                    .iter()
                    .zip(&img.intensity)
                    .filter(|(r, _)| **r > 0.0)
                    .map(|(_, &i)| i as f64),
            ));
        }
    }
    let mut vals = img.range_m.clone();
    let channels = if cfg.lidar.intensity {
        vals.extend_from_slice(&img.intensity);
        2
    } else {
        1
    };
    let shape = [channels, img.rows, img.columns];
    let npy = npy_f32(&shape, &vals);
    let hdr = npy.len() - vals.len() * 4;
    let raw = rows.then(|| npy[hdr..].to_vec());
    let mut members = Vec::new();
    match cfg.lidar.range_format {
        RangeFormat::Npy => members.push(("range.npy", npy)),
        RangeFormat::Png16 => {
            members.push((
                "range.png",
                camera::png_gray16(&img.to_u16(), img.columns as u32, img.rows as u32),
            ));
            if cfg.lidar.intensity {
                let iv: Vec<u16> = img
                    .intensity
                    .iter()
                    .map(|&i| i.round().clamp(0.0, 65535.0) as u16)
                    .collect();
                members.push((
                    "intensity.png",
                    camera::png_gray16(&iv, img.columns as u32, img.rows as u32),
                ));
            }
        }
    }
    RangePart {
        members,
        moments,
        shape,
        raw,
    }
}

/// What the writer thread returns: each split's shards, the merged training moments, the
/// range image shape.
type WriterOut = (
    BTreeMap<String, SplitShards>,
    Vec<Moments>,
    Option<[usize; 3]>,
);

/// The writer thread: appends each batch to its split's shards in the order batches arrive
/// (plan order), merging the training samples' moments.
fn write_batches(
    wrx: std::sync::mpsc::Receiver<(usize, Vec<Made>)>,
    ctxs: &[DriveCtx],
    cfg: &DatasetConfig,
    req: &BuildRequest,
    tmp: &Path,
    target: u64,
    bar: &indicatif::ProgressBar,
) -> Result<WriterOut, BuildError> {
    let mut splits: BTreeMap<String, SplitShards> = BTreeMap::new();
    let mut channels: Vec<Moments> = Vec::new();
    let mut range_shape = None;
    for (di, made) in wrx {
        let ctx = &ctxs[di];
        let train = ctx.split == cfg.splits.train;
        let shards = splits.entry(ctx.split.clone()).or_insert_with(|| {
            SplitShards::new(tmp, &ctx.split, req.format, target, cfg.shards.max_samples)
        });
        for m in made {
            if train {
                if channels.is_empty() {
                    channels = vec![Moments::default(); m.moments.len()];
                }
                for (a, b) in channels.iter_mut().zip(&m.moments) {
                    a.merge(b);
                }
            }
            if m.range_shape.is_some() {
                range_shape = m.range_shape;
            }
            shards.push(m.rec)?;
            bar.inc(1);
        }
    }
    Ok((splits, channels, range_shape))
}

/// One drive's samples: a producer thread reads and assembles batches, rayon makes them, and
/// each made batch goes to the writer. False when the writer has stopped (on an error its
/// join reports).
fn make_drive(
    di: usize,
    ctx: &DriveCtx,
    cfg: &DatasetConfig,
    items: &[Planned],
    train: bool,
    rows: bool,
    wtx: &std::sync::mpsc::SyncSender<(usize, Vec<Made>)>,
) -> Result<bool, BuildError> {
    std::thread::scope(|inner| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Vec<Job>, BuildError>>(1);
        inner.spawn(move || {
            if let Err(e) = produce(ctx, cfg, items, &tx) {
                let _ = tx.send(Err(e));
            }
        });
        for batch in rx {
            let jobs = batch?;
            let made: Result<Vec<Made>, BuildError> = jobs
                .par_iter()
                .map(|j| make(j, ctx, cfg, train, rows))
                .collect();
            drop(jobs);
            if wtx.send((di, made?)).is_err() {
                return Ok(false);
            }
        }
        Ok(true)
    })
}

pub(super) fn write_all(
    req: &BuildRequest,
    cfg: &DatasetConfig,
    ctxs: &[DriveCtx],
    plan: &[Planned],
    tmp: &Path,
) -> Result<Written, BuildError> {
    let bar = if req.progress {
        indicatif::ProgressBar::new(plan.len() as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} build-dataset [{bar:30}] {pos}/{len} samples {per_sec} eta {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        )
    } else {
        indicatif::ProgressBar::hidden()
    };
    let target = (cfg.shards.target_mb * 1e6) as u64;
    let mut skews = Vec::new();
    // Three stages run at once: a producer thread per drive reads frames and assembles scans,
    // the rayon workers turn a batch into samples, and a writer thread appends the previous
    // batch to the shards (tar, Parquet, sha256) in sample order, so the output does not
    // depend on the thread count.
    let (splits, channels, range_shape) = std::thread::scope(|scope| {
        let (wtx, wrx) = std::sync::mpsc::sync_channel::<(usize, Vec<Made>)>(1);
        let bar_w = bar.clone();
        let writer = scope.spawn(move || write_batches(wrx, ctxs, cfg, req, tmp, target, &bar_w));
        let mut failed: Option<BuildError> = None;
        let mut start = 0;
        'drives: while start < plan.len() {
            let di = plan[start].di();
            let end = start + plan[start..].iter().take_while(|p| p.di() == di).count();
            let ctx = &ctxs[di];
            let items = &plan[start..end];
            let train = ctx.split == cfg.splits.train;
            let rows = req.format.needs_row();
            let r = make_drive(di, ctx, cfg, items, train, rows, &wtx);
            match r {
                Ok(true) => {}
                Ok(false) => break 'drives,
                Err(e) => {
                    failed = Some(e);
                    break 'drives;
                }
            }
            skews.extend(items.iter().filter_map(|p| p.skew_ns(ctx)));
            start = end;
        }
        drop(wtx);
        let written = writer.join().expect("the shard writer does not panic");
        match (failed, written) {
            (Some(e), _) => Err(e),
            (None, w) => w,
        }
    })?;
    let mut channels = channels;
    let mut all = Vec::new();
    for (_, mut s) in splits {
        s.close()?;
        all.extend(s.done);
    }
    bar.finish_and_clear();
    let mut names = Vec::new();
    if cfg.inputs.contains(&Input::Camera) {
        names.extend(["rgb_r", "rgb_g", "rgb_b"].map(String::from));
    }
    if cfg.inputs.contains(&Input::Range) {
        names.push("range".into());
        if cfg.lidar.intensity {
            names.push("intensity".into());
        }
    }
    if channels.is_empty() {
        channels = vec![Moments::default(); names.len()];
    }
    Ok(Written {
        shards: all,
        channels: names.into_iter().zip(channels).collect(),
        skews,
        range_shape,
    })
}
