//! The end of a build: `manifest.json`, `stats.json` and `index.parquet` from the plan and
//! what the write pass measured.

use super::*;

pub(super) fn channel_stats(m: &Moments) -> ChannelStats {
    // Non-finite values (an empty channel's std) are written as null, as JSON has no NaN.
    let finite = |v: f64| v.is_finite().then_some(v);
    ChannelStats {
        count: m.count,
        mean: finite(m.mean),
        std: finite(m.std()),
        min: (m.count > 0).then_some(m.min),
        max: (m.count > 0).then_some(m.max),
    }
}

pub(super) fn skew_stats(skews: &[i64]) -> Option<Skew> {
    if skews.is_empty() {
        return None;
    }
    let mut ms: Vec<f64> = skews.iter().map(|&s| s as f64 / 1e6).collect();
    let m = Moments::of(ms.iter().copied());
    ms.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| ms[(((ms.len() - 1) as f64) * p).round() as usize];
    // Histogram of |skew| in 5 ms bins up to the largest.
    let mut hist: BTreeMap<String, u64> = BTreeMap::new();
    for v in &ms {
        let b = (v.abs() / 5.0).floor() as u64 * 5;
        *hist.entry(format!("{b:03}-{:03}", b + 5)).or_default() += 1;
    }
    Some(Skew {
        count: m.count,
        mean_ms: m.mean,
        std_ms: m.std(),
        min_ms: m.min,
        p50_ms: q(0.5),
        p90_ms: q(0.9),
        p99_ms: q(0.99),
        max_ms: m.max,
        abs_histogram_ms: hist,
    })
}

/// What a build or a merge knows when its shards are written.
pub(super) struct Finish<'a, D> {
    /// The dataset directory (for the outcome).
    pub(super) out: &'a Path,
    pub(super) cfg: &'a DatasetConfig,
    pub(super) pipeline: &'a PipelineConfig,
    pub(super) drives: &'a [D],
    pub(super) plan: &'a [Planned],
    pub(super) drops: Drops,
    pub(super) balance_before: BTreeMap<String, Balance>,
    pub(super) labels_sha256: Option<&'a str>,
    pub(super) inputs_hash: &'a str,
    /// The staging directory.
    pub(super) tmp: &'a Path,
    pub(super) schedule_applies: bool,
    /// The per-class cap of the training split's environment classes, when one applied.
    pub(super) class_cap: Option<u64>,
}

/// Writes `index.parquet`, `stats.json` and `manifest.json` into the staging directory.
pub(super) fn finish<D: DriveMeta>(f: Finish<D>, w: Written) -> Result<BuildOutcome, BuildError> {
    let Finish {
        out,
        cfg,
        pipeline,
        drives: ctxs,
        plan,
        drops,
        balance_before,
        labels_sha256,
        inputs_hash,
        tmp,
        schedule_applies,
        class_cap,
    } = f;
    let mut split_counts: BTreeMap<String, u64> = BTreeMap::new();
    for p in plan {
        *split_counts
            .entry(ctxs[p.di()].split().to_string())
            .or_default() += 1;
    }
    let balance_after = balance(plan, ctxs, cfg);
    let channels = w
        .channels
        .iter()
        .map(|(n, m)| (n.clone(), channel_stats(m)))
        .collect();
    let normalisation = Normalisation {
        split: cfg.splits.train.clone(),
        rule: "per channel over every training sample after resizing: rgb_* over all pixels in 0–255 units of the uint8 image; range (and intensity) over cells with a return (range > 0); population std (numpy ddof=0); computed per sample and merged with the parallel-variance formula".into(),
        channels,
    };
    // Index of samples (the manifest's per-sample record), as Parquet beside the shards.
    let index_path = tmp.join("index.parquet");
    let (index_bytes, index_sha) = write_index(&index_path, plan, ctxs, &w.shards)?;
    let mut per_epoch = Vec::new();
    if schedule_applies {
        for e in 0..cfg.failures.epochs as usize {
            let mut c = BTreeMap::<String, u64>::new();
            for p in plan
                .iter()
                .filter(|p| ctxs[p.di()].split() == cfg.splits.train)
            {
                *c.entry(p.corruption.get(e).name().to_string()).or_default() += 1;
            }
            per_epoch.push(c);
        }
    }
    let manifest = DatasetManifest {
        schema: DATASET_SCHEMA.into(),
        tool: Tool {
            name: "ugvdata".into(),
            version: env!("CARGO_PKG_VERSION").into(),
        },
        inputs_hash: inputs_hash.into(),
        pipeline: PipelineEntry {
            name: pipeline.name.clone(),
            description: pipeline.description.clone(),
            config: cfg.clone(),
            config_sha256: schedule::rank_hash(&serde_json::to_string(cfg).expect("config json")),
        },
        labels_sha256: labels_sha256.map(String::from),
        drives: ctxs
            .iter()
            .map(|c| {
                c.entry(
                    plan.iter()
                        .filter(|p| ctxs[p.di()].name() == c.name())
                        .count() as u64,
                )
            })
            .collect(),
        samples: plan.len() as u64,
        splits: split_counts
            .iter()
            .map(|(k, v)| {
                let balance = balance_after.get(k).cloned();
                (k.clone(), SplitEntry { samples: *v, balance })
            })
            .collect(),
        sample_format: sample_format(cfg, w.range_shape),
        shards: w.shards.clone(),
        sample_index: SampleIndex {
            path: "index.parquet".into(),
            bytes: index_bytes,
            sha256: index_sha,
            columns: "key, split, shard, drive, time_ns, lidar_time_ns, camera_time_ns, skew_ns, steering, class".into(),
        },
        normalisation,
        balance: BalanceReport {
            threshold: cfg.steering.straight_threshold,
            before_rebalancing: balance_before,
            after: balance_after,
            rebalance: cfg.steering.rebalance,
            class_balance: class_cap.map(|cap| ClassBalance {
                split: cfg.splits.train.clone(),
                rebalance: cfg.environment.rebalance,
                max_ratio: cfg.environment.max_ratio,
                max_per_class: cfg.environment.max_per_class,
                cap,
                rule: "of each environment class in the training split, the first `cap` samples by sha256(f\"{seed}:rebalance-class:{key}\").hexdigest() (ties by key) are kept; cap = floor(smallest class × max_ratio) with rebalance = downsample, at most max_per_class when that is set; the others are dropped as class_balance".into(),
            }),
        },
        skew: skew_stats(&w.skews),
        dropped: drops.0.clone(),
        failure_schedule: schedule_applies.then(|| FailureSchedule {
            split: cfg.splits.train.clone(),
            fraction: cfg.failures.fraction,
            camera_share: cfg.failures.camera_share,
            epochs: cfg.failures.epochs,
            seed: cfg.seed,
            rule: "per epoch e: rank the training keys by sha256(f\"{seed}:{e}:{key}\").hexdigest() (ties by key); of n samples the first c = floor(n*fraction + 0.5) are corrupted, the first floor(c*camera_share + 0.5) of those with the camera zeroed ('camera'), the rest with the LiDAR zeroed ('lidar'); samples[\"corruption\"][e] stores it; epochs beyond `epochs` reuse the rule".into(),
            per_epoch,
        }),
        evaluation_variants: schedule_applies.then(|| {
            let v = |name: &str, zero: &[&str], meaning: Option<&str>| EvaluationVariant {
                name: name.into(),
                zero: zero.iter().map(|z| z.to_string()).collect(),
                meaning: meaning.map(String::from),
            };
            vec![
                v("both", &[], None),
                v("camera_only", &["range"], Some("LiDAR failed: range image set to 0")),
                v("lidar_only", &["rgb"], Some("camera failed: normalised image set to 0")),
            ]
        }),
    };
    for (name, bytes) in [
        ("stats.json", dataset_manifest::to_bytes(&manifest.stats())),
        ("manifest.json", dataset_manifest::to_bytes(&manifest)),
    ] {
        let p = tmp.join(name);
        std::fs::write(&p, bytes).map_err(io_err(&p))?;
    }
    Ok(outcome(out, &manifest, false))
}

pub(super) fn sample_format(cfg: &DatasetConfig, range_shape: Option<[usize; 3]>) -> SampleFormat {
    let mut members = BTreeMap::new();
    if cfg.inputs.contains(&Input::Camera) {
        members.insert("rgb.png".into(), format!("RGB8 PNG, {} wide × {} high, stored height × width × 3 (the network's 3×{}×{} is its transpose); decoded with {}", cfg.camera.width, cfg.camera.height, cfg.camera.height, cfg.camera.width, jpeg_decoder(cfg)));
    }
    if let Some(shape) = range_shape {
        match cfg.lidar.range_format {
            RangeFormat::Npy => {
                members.insert("range.npy".into(), format!("float32 {:?} (channels: range m{}; 0 = no return); rows = rings, row 0 = highest; column 0 = +{}° (left); schemas/range-image-encoding.md", shape, if cfg.lidar.intensity { ", intensity" } else { "" }, cfg.lidar.half_fov_deg));
            }
            RangeFormat::Png16 => {
                if cfg.lidar.intensity {
                    members.insert(
                        "intensity.png".into(),
                        "16-bit grayscale PNG, the reflectivity byte 0–255 of the kept return"
                            .into(),
                    );
                }
                members.insert("range.png".into(), "16-bit grayscale PNG, 4 mm per count, 0 = no return (schemas/range-image-encoding.md)".into());
            }
        }
    }
    members.insert("json".into(), "labels and times: key, drive, route, split, time_ns, lidar_time_ns, lidar_scan, lidar_points, camera_time_ns, camera_frame, skew_ms, steering, steering_class, class, class_index, corruption[epoch]".into());
    SampleFormat {
        key: "<drive>-<scan or frame number, 6 digits>".into(),
        inputs: cfg.inputs.clone(),
        labels: cfg.labels.clone(),
        rgb_shape_hwc: cfg
            .inputs
            .contains(&Input::Camera)
            .then_some([cfg.camera.height, cfg.camera.width, 3]),
        range_shape,
        tar_members: members,
        parquet_columns: "key, drive, route, split, lidar_time_ns, lidar_scan, camera_time_ns, camera_frame, skew_ns, steering, steering_class, class, class_index, corruption (list per epoch), rgb (binary uint8 H×W×3), range (binary float32 LE, range_shape)".into(),
        steering: "[-100, 100], negative = left".into(),
        classes: cfg
            .labels
            .contains(&Label::Environment)
            .then(|| cfg.environment.classes.clone()),
    }
}

pub(super) fn write_index<D: DriveMeta>(
    path: &Path,
    plan: &[Planned],
    ctxs: &[D],
    shards: &[ShardEntry],
) -> Result<(u64, String), BuildError> {
    use polars::prelude::*;
    let pe = |e: PolarsError| BuildError::Parquet {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    // Which shard holds each sample: the plan is in write order, so walk each split's
    // shards (of the first format written; both formats cut at the same samples).
    let first_fmt = shards.first().map(|s| s.format.as_str());
    let mut by_split: BTreeMap<&str, Vec<(&str, usize)>> = BTreeMap::new();
    for s in shards
        .iter()
        .filter(|s| Some(s.format.as_str()) == first_fmt)
    {
        let stem = s.path.trim_end_matches(".tar").trim_end_matches(".parquet");
        by_split
            .entry(s.split.as_str())
            .or_default()
            .push((stem, s.samples as usize));
    }
    // Per split: (shard, samples of it taken so far).
    let mut cursor: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    let mut shard_of = Vec::with_capacity(plan.len());
    for p in plan {
        let split = ctxs[p.di()].split();
        let list = by_split.get(split).map_or(&[][..], |l| &l[..]);
        let (si, n) = cursor.entry(split).or_default();
        while list.get(*si).is_some_and(|&(_, len)| *n >= len) {
            *si += 1;
            *n = 0;
        }
        let Some(&(stem, _)) = list.get(*si) else {
            return Err(BuildError::Config(format!(
                "internal: sample {} is in no {split} shard",
                p.key(ctxs)
            )));
        };
        shard_of.push(stem);
        *n += 1;
    }
    let mut df = DataFrame::new(
        plan.len(),
        vec![
            Column::new(
                "key".into(),
                plan.iter().map(|p| p.key(ctxs)).collect::<Vec<_>>(),
            ),
            Column::new(
                "split".into(),
                plan.iter()
                    .map(|p| ctxs[p.di()].split())
                    .collect::<Vec<_>>(),
            ),
            Column::new("shard".into(), shard_of),
            Column::new(
                "drive".into(),
                plan.iter().map(|p| ctxs[p.di()].name()).collect::<Vec<_>>(),
            ),
            Column::new(
                "time_ns".into(),
                plan.iter().map(|p| p.time_ns).collect::<Vec<_>>(),
            ),
            Column::new(
                "lidar_time_ns".into(),
                plan.iter()
                    .map(|p| p.scan().map(|_| p.time_ns))
                    .collect::<Vec<_>>(),
            ),
            Column::new(
                "camera_time_ns".into(),
                plan.iter()
                    .map(|p| p.camera_time_ns(&ctxs[p.di()]))
                    .collect::<Vec<_>>(),
            ),
            Column::new(
                "skew_ns".into(),
                plan.iter()
                    .map(|p| p.skew_ns(&ctxs[p.di()]))
                    .collect::<Vec<_>>(),
            ),
            Column::new(
                "steering".into(),
                plan.iter().map(|p| p.steering).collect::<Vec<_>>(),
            ),
            Column::new(
                "class_index".into(),
                plan.iter()
                    .map(|p| p.class().map(|c| c as i64))
                    .collect::<Vec<_>>(),
            ),
        ],
    )
    .map_err(pe)?;
    let f = std::fs::File::create(path).map_err(io_err(path))?;
    let (wr, h) = crate::hash::HashingWriter::new(std::io::BufWriter::new(f));
    ParquetWriter::new(wr)
        .with_compression(ParquetCompression::Zstd(None))
        .set_parallel(false)
        .finish(&mut df)
        .map_err(pe)?;
    Ok(h.finish())
}
