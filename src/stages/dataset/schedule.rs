//! Seeded choices any loader can reproduce from the sample keys: the sensor-failure schedule
//! and down-sampling for balance.
//!
//! Rule (documented in docs/dataset.md, reproduced in tests/python/check_dataset.py): rank
//! keys by `sha256("{seed}:{epoch}:{key}")` (hex digest, ties by key); of `n` training
//! samples the first `c = floor(n · fraction + 0.5)` are corrupted, the first
//! `floor(c · camera_share + 0.5)` of those with the camera zeroed, the rest with the LiDAR
//! zeroed.

/// What is zeroed in a training sample for one epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Corruption {
    /// Nothing.
    None,
    /// The camera image.
    Camera,
    /// The LiDAR range image.
    Lidar,
}

impl Corruption {
    /// The name stored in samples.
    pub fn name(self) -> &'static str {
        match self {
            Corruption::None => "none",
            Corruption::Camera => "camera",
            Corruption::Lidar => "lidar",
        }
    }
}

/// Hex sha256 of `text`.
pub fn rank_hash(text: &str) -> String {
    crate::hash::sha256_hex(text.as_bytes())
}

/// Indices of `keys` ordered by `sha256("{prefix}{key}")`, ties by key.
pub fn ranked(keys: &[String], prefix: &str) -> Vec<usize> {
    let mut h: Vec<(String, usize)> = keys
        .iter()
        .enumerate()
        .map(|(i, k)| (rank_hash(&format!("{prefix}{k}")), i))
        .collect();
    h.sort_by(|a, b| a.0.cmp(&b.0).then_with(|| keys[a.1].cmp(&keys[b.1])));
    h.into_iter().map(|(_, i)| i).collect()
}

/// The schedule of one epoch for the training keys, in key order.
pub fn epoch_schedule(
    keys: &[String],
    seed: u64,
    epoch: u32,
    fraction: f64,
    camera_share: f64,
) -> Vec<Corruption> {
    let n = keys.len();
    let corrupted = ((n as f64) * fraction + 0.5).floor() as usize;
    let camera = ((corrupted as f64) * camera_share + 0.5).floor() as usize;
    let mut out = vec![Corruption::None; n];
    for (rank, i) in ranked(keys, &format!("{seed}:{epoch}:"))
        .into_iter()
        .enumerate()
    {
        out[i] = if rank < camera {
            Corruption::Camera
        } else if rank < corrupted {
            Corruption::Lidar
        } else {
            Corruption::None
        };
    }
    out
}

/// Down-sampling for balance: of the keys with each class, keeps the `cap` first by
/// `sha256("{seed}:rebalance:{key}")`; returns the kept flags in key order.
pub fn downsample(keys: &[String], classes: &[usize], seed: u64, cap: usize) -> Vec<bool> {
    downsample_with(keys, classes, seed, "rebalance", cap)
}

/// [`downsample`] with its own rank prefix, `sha256("{seed}:{what}:{key}")`, so two
/// balancings of one split (steering, then environment classes) draw independently.
pub fn downsample_with(
    keys: &[String],
    classes: &[usize],
    seed: u64,
    what: &str,
    cap: usize,
) -> Vec<bool> {
    let mut keep = vec![false; keys.len()];
    let mut taken = std::collections::BTreeMap::<usize, usize>::new();
    for i in ranked(keys, &format!("{seed}:{what}:")) {
        let t = taken.entry(classes[i]).or_default();
        if *t < cap {
            *t += 1;
            keep[i] = true;
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proportions_are_exact() {
        let keys: Vec<String> = (0..1000).map(|i| format!("d-{i:06}")).collect();
        for epoch in 0..3 {
            let s = epoch_schedule(&keys, 7, epoch, 0.4, 0.5);
            let cam = s.iter().filter(|c| **c == Corruption::Camera).count();
            let lid = s.iter().filter(|c| **c == Corruption::Lidar).count();
            assert_eq!((cam, lid), (200, 200));
        }
        let a = epoch_schedule(&keys, 7, 0, 0.4, 0.5);
        let b = epoch_schedule(&keys, 7, 1, 0.4, 0.5);
        assert_ne!(a, b, "epochs differ");
        assert_eq!(a, epoch_schedule(&keys, 7, 0, 0.4, 0.5), "reproducible");
    }

    #[test]
    fn known_rank_hash() {
        // The FIPS 180-2 test vector: hex digests are what Python's hashlib.sha256 prints.
        assert_eq!(
            rank_hash("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn downsample_caps_each_class() {
        let keys: Vec<String> = (0..100).map(|i| format!("k{i}")).collect();
        let classes: Vec<usize> = (0..100)
            .map(|i| if i < 70 { 1 } else { i % 2 * 2 })
            .collect();
        let keep = downsample(&keys, &classes, 1, 15);
        for c in [0, 1, 2] {
            let n = (0..100).filter(|&i| keep[i] && classes[i] == c).count();
            assert_eq!(n, 15, "class {c}");
        }
    }
}
