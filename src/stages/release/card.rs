//! The dataset card (`README.md`) generated from the manifest and stats, and the changelog
//! against a previous release.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use serde_json::Value;

use crate::config::dataset::{Input, Label};
use crate::dataset_manifest::{Balance, DatasetManifest};

fn n(v: &Value) -> String {
    match v {
        Value::Null => "–".into(),
        Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}

/// A manifest value as the card prints it: JSON's number and list syntax, strings bare, `–`
/// for null (the card's format since it was rendered from untyped JSON).
fn js<T: Serialize + ?Sized>(v: &T) -> String {
    n(&serde_json::to_value(v).expect("manifest values serialise"))
}

/// The dataset card: motivation, composition, collection, preprocessing, uses, citation, limits.
pub fn card(name: &str, version: &str, license: &str, m: &DatasetManifest) -> String {
    let cfg = &m.pipeline.config;
    let fmt = &m.sample_format;
    let steering = fmt.labels.contains(&Label::Steering);
    let mut s = format!("# {name} {version}\n\n");
    s += &format!(
        "{}\n\nBuilt by ugvdata {} from {} drive(s) with the `{}` recipe (config sha256 `{}`); licence **{license}**; \
         checksums in `SHA256SUMS` (`sha256sum -c SHA256SUMS`, or `ugvdata verify .`).\n\n",
        m.pipeline.description.as_deref().unwrap_or("A ground-robot dataset built by ugvdata."),
        m.tool.version,
        m.drives.len(),
        js(&m.pipeline.name),
        m.pipeline.config_sha256,
    );
    s += "## Motivation\n\n";
    s += if steering {
        "Learning to steer an indoor ground robot from a camera and a LiDAR together, robust to either sensor failing \
         (the NetGated camera + LiDAR fusion study): each sample pairs a LiDAR scan with the latest camera frame and the \
         tele-operator's steering command.\n\n"
    } else {
        "Training a camera classifier of the driving environment (industrial, parking lot, off-road) that selects the \
         sensor configuration of an environment-aware odometry fusion (EASF).\n\n"
    };
    s += "## Composition\n\n| split | samples | classes | steering (left / straight / right) |\n| --- | ---: | --- | --- |\n";
    for (split, v) in &m.splits {
        let empty = Balance::default();
        let b = v.balance.as_ref().unwrap_or(&empty);
        let classes: Vec<String> = b.classes.iter().map(|(k, c)| format!("{k} {c}")).collect();
        let side = |k: &str| b.steering.get(k).map_or("–".to_string(), |c| c.to_string());
        let steer = if b.steering.is_empty() {
            "–".into()
        } else {
            format!(
                "{} / {} / {}",
                side("left"),
                side("straight"),
                side("right")
            )
        };
        s += &format!(
            "| {split} | {} | {} | {steer} |\n",
            v.samples,
            if classes.is_empty() {
                "–".into()
            } else {
                classes.join(", ")
            }
        );
    }
    s += &format!("\n{} samples in {} shard files (WebDataset tar and/or Parquet); key `{}`; inputs {}; labels {}.\n\n", m.samples, m.shards.len(), fmt.key, js(&fmt.inputs), js(&fmt.labels));
    s += "## Collection\n\n| drive | route | samples | source sha256 (drive.json) | LiDAR |\n| --- | --- | ---: | --- | --- |\n";
    for d in &m.drives {
        s += &format!(
            "| {} | {} | {} | `{}` | {} |\n",
            d.name,
            js(&d.route),
            d.samples,
            d.drive_json_sha256.chars().take(16).collect::<String>(),
            js(&d.lidar_model)
        );
    }
    s += "\nSensors as logged: RGB camera (30 Hz), Velodyne VLP-16 (10 Hz, 16 rings), tele-operation steering, wheel and visual odometry, ground truth; rates and topics per drive are in each drive store's `drive.json`.\n\n";
    s += "## Preprocessing\n\n";
    let cam = &cfg.camera;
    s += &format!(
        "- Camera: {}×{} px, frame chosen `{}` the sample time on the `{}` clock within {} ms.\n",
        cam.width,
        cam.height,
        js(&cam.policy),
        js(&cam.clock),
        js(&cam.max_skew_ms)
    );
    if let Some(sk) = m.skew.as_ref().filter(|sk| sk.count > 0) {
        s += &format!(
            "- Camera–trigger skew: mean {:.2} ms, p99 {:.2} ms, |max| {:.2} ms over {} samples.\n",
            sk.mean_ms,
            sk.p99_ms,
            sk.max_ms.abs().max(sk.min_ms.abs()),
            sk.count
        );
    }
    if fmt.inputs.contains(&Input::Range) {
        let l = &cfg.lidar;
        s += &format!("- LiDAR range image: 1×16×{} (16 rings × the front ±{}° at {:.2}°/column), nearest return per cell, metres; 0 = no return.\n", l.columns, js(&l.half_fov_deg), 2.0 * l.half_fov_deg / l.columns as f64);
    }
    s += "- Normalisation: per-channel mean and standard deviation over the **training split only**, in `stats.json`:\n\n| channel | mean | std | count |\n| --- | ---: | ---: | ---: |\n";
    for (k, v) in &m.normalisation.channels {
        s += &format!(
            "| {k} | {:.4} | {:.4} | {} |\n",
            v.mean.unwrap_or(f64::NAN),
            v.std.unwrap_or(f64::NAN),
            v.count
        );
    }
    if let Some(fs) = &m.failure_schedule {
        s += &format!("\n- Failure schedule: {}% of training samples per epoch corrupted, {}% of them with the camera zeroed, the rest with the LiDAR zeroed, for {} epochs, by the seeded rule in the manifest.\n", fs.fraction * 100.0, fs.camera_share * 100.0, fs.epochs);
    }
    let dropped: Vec<String> = m.dropped.iter().map(|(k, v)| format!("{k} {v}")).collect();
    if !dropped.is_empty() {
        s += &format!("- Candidates dropped, by reason: {}.\n", dropped.join(", "));
    }
    s += "\n## Intended uses\n\nTraining and evaluating driving policies and environment classifiers for ground robots; benchmarking sensor-failure robustness (the `evaluation_variants` in the manifest). Not for safety certification: the labels are a tele-operator's commands or region maps, not ground truth of correct behaviour.\n\n";
    s += "## Citation\n\nIf you use this dataset, cite the release (name, version and the sha256 of SHA256SUMS) and the studies whose protocols it follows:\n\n- Camera + LiDAR steering fusion with gated failure robustness (NetGated).\n- Environment-aware sensor fusion for odometry with a scene classifier (EASF).\n- Burgard et al., \"On measuring the accuracy of SLAM algorithms\", Autonomous Robots 27(4), 2009 (relative displacement error).\n\n";
    s += "## Known limitations\n\n- Class and steering balance are as listed above; rebalancing by down-sampling discards samples (counted under `dropped`).\n- Camera frames and LiDAR scans are paired within the skew above, not synchronised in hardware.\n- Drives from a simulator (`ugvdata simulate`) are synthetic: textures, noise and dynamics are models.\n\n";
    s += "## Files\n\n`<split>-NNNNNN.tar` (WebDataset) and `.parquet` shards, `manifest.json` (every field: docs/formats.md), `stats.json`, `index.parquet`, `schemas/`, `release.json`, `LICENSE`, `SHA256SUMS`.\n";
    s
}

fn counts(m: Option<&DatasetManifest>) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    out.insert("samples".into(), m.map_or(0, |m| m.samples));
    for (split, v) in m.iter().flat_map(|m| &m.splits) {
        out.insert(format!("split {split}"), v.samples);
        if let Some(b) = &v.balance {
            for (c, k) in &b.classes {
                out.insert(format!("split {split} class {c}"), *k);
            }
            for (c, k) in &b.steering {
                out.insert(format!("split {split} steering {c}"), *k);
            }
        }
    }
    out
}

fn sums(dir: &Path) -> std::io::Result<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("SHA256SUMS"))?;
    super::verify::parse_sums(&text).map_err(|(l, d)| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("SHA256SUMS line {l}: {d}"),
        )
    })
}

/// What changed since `previous`: counts per split and class, files added, removed, changed.
pub fn changelog(
    previous: &Path,
    stage: &Path,
    version: &str,
    m: &DatasetManifest,
) -> std::io::Result<String> {
    // An older release whose manifest this version cannot read counts as empty.
    let old_m = DatasetManifest::parse(&std::fs::read(previous.join("manifest.json"))?).ok();
    let old_v = serde_json::from_slice::<Value>(&std::fs::read(previous.join("release.json"))?)
        .ok()
        .and_then(|v| v["version"].as_str().map(String::from))
        .unwrap_or_else(|| "previous".into());
    let mut s = format!("# Changes in {version} (since {old_v})\n\n## Counts\n\n| what | {old_v} | {version} | change |\n| --- | ---: | ---: | ---: |\n");
    let (a, b) = (counts(old_m.as_ref()), counts(Some(m)));
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for k in keys {
        let (x, y) = (
            a.get(k).copied().unwrap_or(0),
            b.get(k).copied().unwrap_or(0),
        );
        if x != y || k == "samples" {
            s += &format!("| {k} | {x} | {y} | {:+} |\n", y as i64 - x as i64);
        }
    }
    let old = sums(previous)?;
    let mut new = BTreeMap::new();
    for f in super::verify::files_under(stage)? {
        let (h, _) = super::verify::sha256_file(&stage.join(&f))?;
        new.insert(f, h);
    }
    let skip = |f: &str| matches!(f, "CHANGELOG.md" | "SHA256SUMS");
    let added: Vec<&String> = new
        .keys()
        .filter(|f| !skip(f) && !old.contains_key(*f))
        .collect();
    let removed: Vec<&String> = old
        .keys()
        .filter(|f| !skip(f) && !new.contains_key(*f))
        .collect();
    let changed: Vec<&String> = new
        .iter()
        .filter(|(f, h)| !skip(f) && old.get(*f).is_some_and(|o| o != *h))
        .map(|(f, _)| f)
        .collect();
    s += "\n## Files\n\n";
    for (what, list) in [("added", added), ("removed", removed), ("changed", changed)] {
        s += &format!(
            "- {what}: {}\n",
            if list.is_empty() {
                "none".to_string()
            } else {
                list.iter()
                    .map(|f| format!("`{f}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        );
    }
    if old_m.is_some_and(|o| o.inputs_hash == m.inputs_hash) {
        s += "\nThe dataset's inputs hash is unchanged: same drives, labels and recipe.\n";
    }
    Ok(s)
}
