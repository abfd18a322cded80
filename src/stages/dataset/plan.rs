//! The plan pass: one small record per candidate sample (its labels, frame and scan), then
//! rebalancing and the failure schedule over the whole plan.

use super::*;

/// One planned sample. Kept small and free of heap allocations: the plan is the only part
/// of a build that grows with the drive (72 bytes a sample instead of ~220 plus two
/// allocations), which keeps peak memory flat between a 10- and a 60-minute drive.
/// (`cam` and `class` as u32: 4 billion frames or classes are beyond any drive.)
#[derive(Debug, Clone)]
pub(super) struct Planned {
    pub(super) drive: u32,
    /// LiDAR trigger: `seq` is the scan number and the time the scan's.
    pub(super) lidar: bool,
    /// Scan number (LiDAR trigger) or frame number (camera trigger): the key's number.
    pub(super) seq: u64,
    pub(super) time_ns: i64,
    /// The camera frame, an index into the drive's [`CameraIndex`].
    pub(super) cam: Option<u32>,
    pub(super) steering: Option<f64>,
    pub(super) class: Option<u32>,
    pub(super) corruption: Corruptions,
}

impl Planned {
    /// Index of the sample's drive.
    pub(super) fn di(&self) -> usize {
        self.drive as usize
    }

    /// The sample key, `{drive}-{number:06}`.
    pub(super) fn key<D: DriveMeta>(&self, drives: &[D]) -> String {
        self.key_in(&drives[self.di()])
    }

    /// The same, given the sample's drive.
    pub(super) fn key_in(&self, drive: &impl DriveMeta) -> String {
        format!("{}-{:06}", drive.name(), self.seq)
    }

    pub(super) fn cam(&self) -> Option<usize> {
        self.cam.map(|c| c as usize)
    }

    /// The LiDAR scan.
    pub(super) fn scan(&self) -> Option<u64> {
        self.lidar.then_some(self.seq)
    }

    /// Camera time − scan time (LiDAR trigger with a camera).
    pub(super) fn skew_ns(&self, drive: &impl DriveMeta) -> Option<i64> {
        match (self.lidar, self.cam()) {
            (true, Some(c)) => Some(drive.camera_time(c) - self.time_ns),
            _ => None,
        }
    }

    /// The camera frame's time.
    pub(super) fn camera_time_ns(&self, drive: &impl DriveMeta) -> Option<i64> {
        self.cam().map(|c| drive.camera_time(c))
    }

    pub(super) fn class(&self) -> Option<usize> {
        self.class.map(|c| c as usize)
    }
}

/// A sample's corruption per epoch: two bits an epoch inline up to 32 epochs, else boxed.
#[derive(Debug, Clone, Default)]
pub(super) enum Corruptions {
    #[default]
    Empty,
    Packed {
        bits: u64,
        len: u8,
    },
    // A thin pointer keeps the enum at 16 bytes; a bare Vec (24) or Box<[_]> (16 + tag) would not.
    #[allow(clippy::box_collection)]
    Boxed(Box<Vec<Corruption>>),
}

impl Corruptions {
    pub(super) const INLINE: usize = 32;

    pub(super) fn code(c: Corruption) -> u64 {
        match c {
            Corruption::None => 0,
            Corruption::Camera => 1,
            Corruption::Lidar => 2,
        }
    }

    pub(super) fn push(&mut self, c: Corruption) {
        *self = match std::mem::take(self) {
            Corruptions::Empty => Corruptions::Packed {
                bits: Self::code(c),
                len: 1,
            },
            Corruptions::Packed { bits, len } if (len as usize) < Self::INLINE => {
                Corruptions::Packed {
                    bits: bits | Self::code(c) << (2 * len as u64),
                    len: len + 1,
                }
            }
            other => {
                let mut v: Vec<Corruption> = other.iter().collect();
                v.push(c);
                Corruptions::Boxed(Box::new(v))
            }
        };
    }

    pub(super) fn len(&self) -> usize {
        match self {
            Corruptions::Empty => 0,
            Corruptions::Packed { len, .. } => *len as usize,
            Corruptions::Boxed(b) => b.len(),
        }
    }

    pub(super) fn get(&self, e: usize) -> Corruption {
        match self {
            Corruptions::Packed { bits, len } if e < *len as usize => match (bits >> (2 * e)) & 3 {
                0 => Corruption::None,
                1 => Corruption::Camera,
                _ => Corruption::Lidar,
            },
            Corruptions::Boxed(b) => b[e],
            _ => panic!("epoch {e} of {} scheduled", self.len()),
        }
    }

    pub(super) fn iter(&self) -> impl Iterator<Item = Corruption> + '_ {
        (0..self.len()).map(|e| self.get(e))
    }
}

/// Drop counters by reason, in a fixed order of names.
#[derive(Default)]
pub(super) struct Drops(pub(super) BTreeMap<String, u64>);

impl Drops {
    pub(super) fn add(&mut self, reason: &str) {
        *self.0.entry(reason.to_string()).or_default() += 1;
    }
}

pub(super) fn label_sample(
    ctx: &DriveCtx,
    labels: &LabelSource,
    t: i64,
    drops: &mut Drops,
) -> Option<(Option<f64>, Option<usize>)> {
    let steering = match &ctx.steering {
        Some(s) => match s.at(t) {
            Ok(v) => Some(v),
            Err(Miss::NoSample) => {
                drops.add("no_steering");
                return None;
            }
            Err(Miss::Stale) => {
                drops.add("stale_steering");
                return None;
            }
        },
        None => None,
    };
    let class = match labels {
        LabelSource::None => None,
        LabelSource::Regions(r) => {
            let Some((x, y)) = ctx.track.as_ref().and_then(|tr| tr.at(t)) else {
                drops.add("no_pose");
                return None;
            };
            match r.class_at(x, y) {
                Some(c) => Some(c),
                None => {
                    drops.add("unlabelled");
                    return None;
                }
            }
        }
        LabelSource::Intervals(iv) => match iv.class_at(&ctx.name, t) {
            Some(c) => Some(c),
            None => {
                drops.add("unlabelled");
                return None;
            }
        },
        // The class alone: a training label is the classifier's decision, as it selects λ.
        LabelSource::Predictions(p) => match p.at(&ctx.name, t) {
            Some((c, _)) => Some(c),
            None => {
                drops.add("unlabelled");
                return None;
            }
        },
    };
    Some((steering, class))
}

pub(super) fn plan_drive(
    di: usize,
    ctx: &mut DriveCtx,
    cfg: &DatasetConfig,
    labels: &LabelSource,
    drops: &mut Drops,
    plan: &mut Vec<Planned>,
) -> Result<(), BuildError> {
    let max_skew = (cfg.camera.max_skew_ms * 1e6).round() as i64;
    match cfg.trigger {
        Trigger::Lidar => {
            let stream =
                &ctx.drive.manifest.streams[ctx.lidar.as_ref().expect("lidar stream picked")];
            let mut src = scans::ScanSource::new(&ctx.drive, stream, &cfg.lidar, false)?;
            // The plan runs alone: give the packets' decompression the other core (1.5 s of
            // one core on the 10-minute peer drive otherwise).
            src.read_ahead()?;
            let mut seen = 0;
            while let Some(item) = src.next_scan()? {
                seen += 1;
                let t = item.time_ns;
                if cfg.lidar.drop_incomplete && !item.scan.meta.complete {
                    drops.add("incomplete_scan");
                    continue;
                }
                let cam = match &ctx.camera {
                    Some((_, idx)) => match choose(&idx.times, t, cfg.camera.policy) {
                        None => {
                            drops.add("no_camera");
                            continue;
                        }
                        Some(i) => {
                            let skew = idx.times[i] - t;
                            if skew.unsigned_abs() > max_skew as u64 {
                                drops.add("camera_skew");
                                continue;
                            }
                            Some(i)
                        }
                    },
                    None => None,
                };
                let Some((steering, class)) = label_sample(ctx, labels, t, drops) else {
                    continue;
                };
                plan.push(Planned {
                    drive: di as u32,
                    lidar: true,
                    seq: item.scan.meta.index,
                    time_ns: t,
                    cam: cam.map(|c| c as u32),
                    steering,
                    class: class.map(|c| c as u32),
                    corruption: Corruptions::Empty,
                });
            }
            ctx.scans_seen = seen;
            ctx.lidar_model = src.model.clone();
        }
        Trigger::Camera => {
            let (_, idx) = ctx.camera.as_ref().expect("camera stream picked");
            let every = (cfg.camera.every_s * 1e9).round() as i64;
            let mut last: Option<i64> = None;
            for (i, &t) in idx.times.iter().enumerate() {
                if last.is_some_and(|l| t - l < every) {
                    continue;
                }
                let Some((steering, class)) = label_sample(ctx, labels, t, drops) else {
                    continue;
                };
                last = Some(t);
                plan.push(Planned {
                    drive: di as u32,
                    lidar: false,
                    seq: i as u64,
                    time_ns: t,
                    cam: Some(i as u32),
                    steering,
                    class: class.map(|c| c as u32),
                    corruption: Corruptions::Empty,
                });
            }
        }
    }
    Ok(())
}

/// Class of a sample for balance: steering class, else environment class.
pub(super) fn balance_class(p: &Planned, cfg: &DatasetConfig) -> Option<usize> {
    if let Some(s) = p.steering {
        return Some(labels::steering_class(s, cfg.steering.straight_threshold));
    }
    p.class()
}

/// Per split: steering class counts and environment class counts.
pub(super) fn balance<D: DriveMeta>(
    plan: &[Planned],
    drives: &[D],
    cfg: &DatasetConfig,
) -> BTreeMap<String, Balance> {
    let mut out: BTreeMap<String, Balance> = BTreeMap::new();
    for p in plan {
        let e = out.entry(drives[p.di()].split().to_string()).or_default();
        if let Some(s) = p.steering {
            let class =
                STEERING_CLASSES[labels::steering_class(s, cfg.steering.straight_threshold)];
            *e.steering.entry(class.to_string()).or_default() += 1;
        }
        if let Some(c) = p.class() {
            *e.classes
                .entry(cfg.environment.classes[c].clone())
                .or_default() += 1;
        }
    }
    out
}

pub(super) fn rebalance<D: DriveMeta>(
    plan: &mut Vec<Planned>,
    drives: &[D],
    cfg: &DatasetConfig,
    drops: &mut Drops,
) {
    if cfg.steering.rebalance != Rebalance::Downsample || !cfg.labels.contains(&Label::Steering) {
        return;
    }
    let train: Vec<usize> = (0..plan.len())
        .filter(|&i| drives[plan[i].di()].split() == cfg.splits.train)
        .collect();
    let keys: Vec<String> = train.iter().map(|&i| plan[i].key(drives)).collect();
    let classes: Vec<usize> = train
        .iter()
        .map(|&i| balance_class(&plan[i], cfg).unwrap_or(1))
        .collect();
    let mut counts = BTreeMap::<usize, usize>::new();
    for &c in &classes {
        *counts.entry(c).or_default() += 1;
    }
    let Some(&smallest) = counts.values().min() else {
        return;
    };
    let cap = ((smallest as f64) * cfg.steering.max_ratio).floor() as usize;
    let keep = schedule::downsample(&keys, &classes, cfg.seed, cap);
    let mut drop_idx = vec![false; plan.len()];
    for (j, &i) in train.iter().enumerate() {
        if !keep[j] {
            drop_idx[i] = true;
            drops.add("rebalanced");
        }
    }
    let mut i = 0;
    plan.retain(|_| {
        i += 1;
        !drop_idx[i - 1]
    });
}

/// Class balance of the training split's environment classes (`[dataset.environment]`
/// `rebalance`, `max_ratio`, `max_per_class`): of each class, the first `cap` by
/// `sha256("{seed}:rebalance-class:{key}")` are kept, the rest counted as `class_balance`.
/// Returns the cap applied.
pub(super) fn balance_classes<D: DriveMeta>(
    plan: &mut Vec<Planned>,
    drives: &[D],
    cfg: &DatasetConfig,
    drops: &mut Drops,
) -> Option<u64> {
    let e = &cfg.environment;
    let active = e.rebalance == Rebalance::Downsample || e.max_per_class > 0;
    if !active || !cfg.labels.contains(&Label::Environment) {
        return None;
    }
    let train: Vec<usize> = (0..plan.len())
        .filter(|&i| drives[plan[i].di()].split() == cfg.splits.train && plan[i].class.is_some())
        .collect();
    let classes: Vec<usize> = train
        .iter()
        .map(|&i| plan[i].class().expect("filtered"))
        .collect();
    let mut counts = BTreeMap::<usize, u64>::new();
    for &c in &classes {
        *counts.entry(c).or_default() += 1;
    }
    let smallest = *counts.values().min()?;
    let mut cap = u64::MAX;
    if e.rebalance == Rebalance::Downsample {
        cap = ((smallest as f64) * e.max_ratio).floor() as u64;
    }
    if e.max_per_class > 0 {
        cap = cap.min(e.max_per_class);
    }
    let keys: Vec<String> = train.iter().map(|&i| plan[i].key(drives)).collect();
    let keep =
        schedule::downsample_with(&keys, &classes, cfg.seed, "rebalance-class", cap as usize);
    let mut drop_idx = vec![false; plan.len()];
    for (j, &i) in train.iter().enumerate() {
        if !keep[j] {
            drop_idx[i] = true;
            drops.add("class_balance");
        }
    }
    let mut i = 0;
    plan.retain(|_| {
        i += 1;
        !drop_idx[i - 1]
    });
    Some(cap)
}

pub(super) fn assign_schedule<D: DriveMeta>(
    plan: &mut [Planned],
    drives: &[D],
    cfg: &DatasetConfig,
) {
    let train: Vec<usize> = (0..plan.len())
        .filter(|&i| drives[plan[i].di()].split() == cfg.splits.train)
        .collect();
    let keys: Vec<String> = train.iter().map(|&i| plan[i].key(drives)).collect();
    for epoch in 0..cfg.failures.epochs {
        let s = schedule::epoch_schedule(
            &keys,
            cfg.seed,
            epoch,
            cfg.failures.fraction,
            cfg.failures.camera_share,
        );
        for (j, &i) in train.iter().enumerate() {
            plan[i].corruption.push(s[j]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A drive as the balancing sees it: a name and a split.
    struct Named(&'static str, &'static str);

    impl DriveMeta for Named {
        fn name(&self) -> &str {
            self.0
        }
        fn split(&self) -> &str {
            self.1
        }
        fn route(&self) -> Option<&str> {
            None
        }
        fn drive_json_sha256(&self) -> &str {
            ""
        }
        fn camera_time(&self, _: usize) -> i64 {
            0
        }
        fn entry(&self, _: u64) -> DriveEntry {
            unreachable!("not asked by the balancing")
        }
    }

    fn sample(drive: u32, seq: u64, class: u32) -> Planned {
        Planned {
            drive,
            lidar: false,
            seq,
            time_ns: seq as i64,
            cam: None,
            steering: None,
            class: Some(class),
            corruption: Corruptions::Empty,
        }
    }

    /// Training drive 0: 10 × class 0, 4 × class 1, 7 × class 2; validation drive 1: 5 × class 0.
    fn plan() -> Vec<Planned> {
        let mut p = Vec::new();
        let mut seq = 0;
        for (class, n) in [(0, 10), (1, 4), (2, 7)] {
            for _ in 0..n {
                p.push(sample(0, seq, class));
                seq += 1;
            }
        }
        p.extend((0..5).map(|s| sample(1, s, 0)));
        p
    }

    fn counts(plan: &[Planned], drive: u32) -> Vec<usize> {
        (0..3)
            .map(|c| {
                plan.iter()
                    .filter(|p| p.drive == drive && p.class == Some(c))
                    .count()
            })
            .collect()
    }

    fn cfg(edit: impl FnOnce(&mut DatasetConfig)) -> DatasetConfig {
        let mut c = DatasetConfig::from_value(None).expect("defaults");
        c.labels = vec![Label::Environment];
        edit(&mut c);
        c
    }

    fn balanced(c: &DatasetConfig) -> (Vec<Planned>, Option<u64>, Drops) {
        let drives = [Named("a", "train"), Named("b", "val")];
        let mut p = plan();
        let mut drops = Drops::default();
        let cap = balance_classes(&mut p, &drives, c, &mut drops);
        (p, cap, drops)
    }

    #[test]
    fn classes_of_the_training_split_are_cut_to_the_smallest_and_to_the_cap() {
        let (p, cap, drops) = balanced(&cfg(|c| c.environment.rebalance = Rebalance::Downsample));
        assert_eq!(cap, Some(4));
        assert_eq!(counts(&p, 0), [4, 4, 4]);
        assert_eq!(counts(&p, 1), [5, 0, 0], "validation is scored as driven");
        assert_eq!(drops.0.get("class_balance"), Some(&9));

        let (p, cap, _) = balanced(&cfg(|c| {
            c.environment.rebalance = Rebalance::Downsample;
            c.environment.max_ratio = 1.5;
        }));
        assert_eq!((cap, counts(&p, 0)), (Some(6), vec![6, 4, 6]));

        let (small, cap, _) = balanced(&cfg(|c| c.environment.max_per_class = 3));
        assert_eq!((cap, counts(&small, 0)), (Some(3), vec![3, 3, 3]));
        // Seeded and nested: what a cap of 3 keeps, a cap of 4 keeps too.
        let (four, _, _) = balanced(&cfg(|c| c.environment.rebalance = Rebalance::Downsample));
        let keys = |p: &[Planned]| p.iter().map(|s| (s.drive, s.seq)).collect::<Vec<_>>();
        assert!(keys(&small).iter().all(|k| keys(&four).contains(k)));
        assert_eq!(
            keys(&four),
            keys(&balanced(&cfg(|c| c.environment.rebalance = Rebalance::Downsample)).0)
        );

        let (p, cap, drops) = balanced(&cfg(|_| {}));
        assert_eq!(
            (cap, p.len(), drops.0.len()),
            (None, 26, 0),
            "off by default"
        );
    }
}
