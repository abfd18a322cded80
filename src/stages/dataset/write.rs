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

pub(super) struct Written {
    pub(super) shards: Vec<ShardEntry>,
    pub(super) channels: Vec<(String, Moments)>,
    pub(super) skews: Vec<i64>,
    pub(super) range_shape: Option<[usize; 3]>,
}

/// One sample's members and statistics; `rows` also keeps the Parquet row's pixel columns.
pub(super) fn make(
    job: &Job,
    ctx: &DriveCtx,
    cfg: &DatasetConfig,
    train: bool,
    rows: bool,
) -> Result<Built, BuildError> {
    let p = job.p;
    let mut b = Built {
        core: SampleCore {
            lidar: p.lidar,
            seq: p.seq,
            time_ns: p.time_ns,
            camera_time_ns: None,
            camera_frame: None,
            lidar_points: job.scan.as_ref().map(|(s, _)| s.meta.points),
            steering: p.steering,
            class: p.class(),
        },
        members: Vec::new(),
        moments: Vec::new(),
        range_shape: None,
        rgb: None,
        range: None,
        corruption: p.corruption.clone(),
    };
    if let Some(c) = camera_part(job, ctx, cfg, train, rows)? {
        b.moments.extend(c.moments);
        b.members.push(("rgb.png", c.png));
        b.core.camera_frame = Some(c.frame);
        b.core.camera_time_ns = Some(c.time);
        b.rgb = c.pixels;
    }
    if let Some((scan, ic)) = &job.scan {
        let r = range_part(&scans::range_image(scan, ic)?, cfg, train, rows);
        b.moments.extend(r.moments);
        b.members.extend(r.members);
        b.range_shape = Some(r.shape);
        b.range = r.raw;
    }
    Ok(b)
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

/// Where the write pass's samples go, one drive's batch at a time in plan order: a build's
/// shards ([`ShardSink`]) or a part's sample file (`part::PartSink`).
pub(super) trait Sink: Send {
    /// Takes the next batch of drive `di`'s samples.
    fn take(&mut self, di: usize, batch: Vec<Built>) -> Result<(), BuildError>;
}

/// The shards of every split, the merged training moments and the range image shape.
pub(super) struct ShardSink<'a, D> {
    drives: &'a [D],
    cfg: &'a DatasetConfig,
    format: FormatSet,
    tmp: &'a Path,
    splits: BTreeMap<String, SplitShards>,
    channels: Vec<Moments>,
    range_shape: Option<[usize; 3]>,
}

impl<'a, D: DriveMeta> ShardSink<'a, D> {
    /// Shards written into `tmp`.
    pub(super) fn new(
        drives: &'a [D],
        cfg: &'a DatasetConfig,
        format: FormatSet,
        tmp: &'a Path,
    ) -> Self {
        ShardSink {
            drives,
            cfg,
            format,
            tmp,
            splits: BTreeMap::new(),
            channels: Vec::new(),
            range_shape: None,
        }
    }

    /// Appends one finished sample of drive `di` to its split's shards, merging its moments
    /// when it is a training sample (in plan order, so the statistics are bit-identical
    /// however the samples were made).
    pub(super) fn push(&mut self, di: usize, m: Made) -> Result<(), BuildError> {
        let d = &self.drives[di];
        let split = d.split();
        if split == self.cfg.splits.train {
            if self.channels.is_empty() {
                self.channels = vec![Moments::default(); m.moments.len()];
            }
            for (a, b) in self.channels.iter_mut().zip(&m.moments) {
                a.merge(b);
            }
        }
        if m.range_shape.is_some() {
            self.range_shape = m.range_shape;
        }
        let target = (self.cfg.shards.target_mb * 1e6) as u64;
        let shards = self.splits.entry(split.to_string()).or_insert_with(|| {
            SplitShards::new(
                self.tmp,
                split,
                self.format,
                target,
                self.cfg.shards.max_samples,
            )
        });
        shards.push(m.rec)
    }

    /// Closes the shards; `skews` are the samples' camera − LiDAR times.
    pub(super) fn close(self, skews: Vec<i64>) -> Result<Written, BuildError> {
        let cfg = self.cfg;
        let mut all = Vec::new();
        for (_, mut s) in self.splits {
            s.close()?;
            all.extend(s.done);
        }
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
        let mut channels = self.channels;
        if channels.is_empty() {
            channels = vec![Moments::default(); names.len()];
        }
        Ok(Written {
            shards: all,
            channels: names.into_iter().zip(channels).collect(),
            skews,
            range_shape: self.range_shape,
        })
    }
}

impl<D: DriveMeta + Sync> Sink for ShardSink<'_, D> {
    fn take(&mut self, di: usize, batch: Vec<Built>) -> Result<(), BuildError> {
        for b in batch {
            let m = b.made(&self.drives[di], self.cfg);
            self.push(di, m)?;
        }
        Ok(())
    }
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
    wtx: &std::sync::mpsc::SyncSender<(usize, Vec<Built>)>,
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
            let made: Result<Vec<Built>, BuildError> = jobs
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

/// The write pass over every planned sample into `sink`; returns the sink and the samples'
/// camera − LiDAR times.
pub(super) fn write_all<S: Sink>(
    progress: bool,
    format: FormatSet,
    cfg: &DatasetConfig,
    ctxs: &[DriveCtx],
    plan: &[Planned],
    mut sink: S,
) -> Result<(S, Vec<i64>), BuildError> {
    let bar = progress_bar(progress, plan.len() as u64, "build-dataset", "samples");
    let mut skews = Vec::new();
    // Three stages run at once: a producer thread per drive reads frames and assembles scans,
    // the rayon workers turn a batch into samples, and a writer thread appends the previous
    // batch to the sink (tar, Parquet, sha256) in sample order, so the output does not
    // depend on the thread count.
    let sink = std::thread::scope(|scope| {
        let (wtx, wrx) = std::sync::mpsc::sync_channel::<(usize, Vec<Built>)>(1);
        let bar_w = bar.clone();
        let writer = scope.spawn(move || -> Result<S, BuildError> {
            for (di, batch) in wrx {
                let n = batch.len() as u64;
                sink.take(di, batch)?;
                bar_w.inc(n);
            }
            Ok(sink)
        });
        let mut failed: Option<BuildError> = None;
        let mut start = 0;
        'drives: while start < plan.len() {
            let di = plan[start].di();
            let end = start + plan[start..].iter().take_while(|p| p.di() == di).count();
            let ctx = &ctxs[di];
            let items = &plan[start..end];
            let train = ctx.split == cfg.splits.train;
            let rows = format.needs_row();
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
    bar.finish_and_clear();
    Ok((sink, skews))
}
