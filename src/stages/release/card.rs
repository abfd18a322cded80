//! The dataset card (`README.md`) generated from the manifest and stats, and the changelog
//! against a previous release.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;

fn n(v: &Value) -> String {
    match v {
        Value::Null => "–".into(),
        Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}

/// The dataset card: motivation, composition, collection, preprocessing, uses, citation, limits.
pub fn card(name: &str, version: &str, license: &str, m: &Value, stats: &Value) -> String {
    let cfg = &m["pipeline"]["config"];
    let fmt = &m["sample_format"];
    let steering = fmt["labels"]
        .as_array()
        .is_some_and(|l| l.iter().any(|x| x == "steering"));
    let mut s = format!("# {name} {version}\n\n");
    s += &format!(
        "{}\n\nBuilt by ugvdata {} from {} drive(s) with the `{}` recipe (config sha256 `{}`); licence **{license}**; \
         checksums in `SHA256SUMS` (`sha256sum -c SHA256SUMS`, or `ugvdata verify .`).\n\n",
        m["pipeline"]["description"].as_str().unwrap_or("A ground-robot dataset built by ugvdata."),
        n(&m["tool"]["version"]),
        m["drives"].as_array().map_or(0, |d| d.len()),
        n(&m["pipeline"]["name"]),
        n(&m["pipeline"]["config_sha256"]),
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
    for (split, v) in m["splits"].as_object().into_iter().flatten() {
        let b = &v["balance"];
        let classes: Vec<String> = b["classes"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(k, c)| format!("{k} {c}"))
            .collect();
        let st = &b["steering"];
        let steer = if st.as_object().is_some_and(|o| !o.is_empty()) {
            format!(
                "{} / {} / {}",
                n(&st["left"]),
                n(&st["straight"]),
                n(&st["right"])
            )
        } else {
            "–".into()
        };
        s += &format!(
            "| {split} | {} | {} | {steer} |\n",
            n(&v["samples"]),
            if classes.is_empty() {
                "–".into()
            } else {
                classes.join(", ")
            }
        );
    }
    s += &format!("\n{} samples in {} shard files (WebDataset tar and/or Parquet); key `{}`; inputs {}; labels {}.\n\n", n(&m["samples"]), m["shards"].as_array().map_or(0, |v| v.len()), n(&fmt["key"]), n(&fmt["inputs"]), n(&fmt["labels"]));
    s += "## Collection\n\n| drive | route | samples | source sha256 (drive.json) | LiDAR |\n| --- | --- | ---: | --- | --- |\n";
    for d in m["drives"].as_array().into_iter().flatten() {
        s += &format!(
            "| {} | {} | {} | `{}` | {} |\n",
            n(&d["name"]),
            n(&d["route"]),
            n(&d["samples"]),
            n(&d["drive_json_sha256"])
                .chars()
                .take(16)
                .collect::<String>(),
            n(&d["lidar_model"])
        );
    }
    s += "\nSensors as logged: RGB camera (30 Hz), Velodyne VLP-16 (10 Hz, 16 rings), tele-operation steering, wheel and visual odometry, ground truth; rates and topics per drive are in each drive store's `drive.json`.\n\n";
    s += "## Preprocessing\n\n";
    let cam = &cfg["camera"];
    s += &format!(
        "- Camera: {}×{} px, frame chosen `{}` the sample time on the `{}` clock within {} ms.\n",
        n(&cam["width"]),
        n(&cam["height"]),
        n(&cam["policy"]),
        n(&cam["clock"]),
        n(&cam["max_skew_ms"])
    );
    let sk = &m["skew"];
    if sk["count"].as_u64().unwrap_or(0) > 0 {
        s += &format!(
            "- Camera–trigger skew: mean {:.2} ms, p99 {:.2} ms, |max| {:.2} ms over {} samples.\n",
            sk["mean_ms"].as_f64().unwrap_or(0.0),
            sk["p99_ms"].as_f64().unwrap_or(0.0),
            sk["max_ms"]
                .as_f64()
                .unwrap_or(0.0)
                .abs()
                .max(sk["min_ms"].as_f64().unwrap_or(0.0).abs()),
            n(&sk["count"])
        );
    }
    if fmt["inputs"]
        .as_array()
        .is_some_and(|i| i.iter().any(|x| x == "range"))
    {
        let l = &cfg["lidar"];
        s += &format!("- LiDAR range image: 1×16×{} (16 rings × the front ±{}° at {}°/column), nearest return per cell, metres; 0 = no return.\n", n(&l["columns"]), n(&l["half_fov_deg"]), l["half_fov_deg"].as_f64().zip(l["columns"].as_f64()).map_or("–".into(), |(h, c)| format!("{:.2}", 2.0 * h / c)));
    }
    s += "- Normalisation: per-channel mean and standard deviation over the **training split only**, in `stats.json`:\n\n| channel | mean | std | count |\n| --- | ---: | ---: | ---: |\n";
    let chans = stats["normalisation"]["channels"]
        .as_object()
        .or(m["normalisation"]["channels"].as_object());
    for (k, v) in chans.into_iter().flatten() {
        s += &format!(
            "| {k} | {:.4} | {:.4} | {} |\n",
            v["mean"].as_f64().unwrap_or(f64::NAN),
            v["std"].as_f64().unwrap_or(f64::NAN),
            n(&v["count"])
        );
    }
    let fs = &m["failure_schedule"];
    if fs.is_object() && !fs["fraction"].is_null() {
        s += &format!("\n- Failure schedule: {}% of training samples per epoch corrupted, {}% of them with the camera zeroed, the rest with the LiDAR zeroed, for {} epochs, by the seeded rule in the manifest.\n", fs["fraction"].as_f64().unwrap_or(0.0) * 100.0, fs["camera_share"].as_f64().unwrap_or(0.0) * 100.0, n(&fs["epochs"]));
    }
    let dropped: Vec<String> = m["dropped"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    if !dropped.is_empty() {
        s += &format!("- Candidates dropped, by reason: {}.\n", dropped.join(", "));
    }
    s += "\n## Intended uses\n\nTraining and evaluating driving policies and environment classifiers for ground robots; benchmarking sensor-failure robustness (the `evaluation_variants` in the manifest). Not for safety certification: the labels are a tele-operator's commands or region maps, not ground truth of correct behaviour.\n\n";
    s += "## Citation\n\nIf you use this dataset, cite the release (name, version and the sha256 of SHA256SUMS) and the studies whose protocols it follows:\n\n- Camera + LiDAR steering fusion with gated failure robustness (NetGated).\n- Environment-aware sensor fusion for odometry with a scene classifier (EASF).\n- Burgard et al., \"On measuring the accuracy of SLAM algorithms\", Autonomous Robots 27(4), 2009 (relative displacement error).\n\n";
    s += "## Known limitations\n\n- Class and steering balance are as listed above; rebalancing by down-sampling discards samples (counted under `dropped`).\n- Camera frames and LiDAR scans are paired within the skew above, not synchronised in hardware.\n- Drives from a simulator (`ugvdata simulate`) are synthetic: textures, noise and dynamics are models.\n\n";
    s += "## Files\n\n`<split>-NNNNNN.tar` (WebDataset) and `.parquet` shards, `manifest.json` (every field: docs/formats.md), `stats.json`, `index.parquet`, `schemas/`, `release.json`, `LICENSE`, `SHA256SUMS`.\n";
    s
}

fn counts(m: &Value) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    out.insert("samples".into(), m["samples"].as_u64().unwrap_or(0));
    for (split, v) in m["splits"].as_object().into_iter().flatten() {
        out.insert(format!("split {split}"), v["samples"].as_u64().unwrap_or(0));
        for (c, k) in v["balance"]["classes"].as_object().into_iter().flatten() {
            out.insert(format!("split {split} class {c}"), k.as_u64().unwrap_or(0));
        }
        for (c, k) in v["balance"]["steering"].as_object().into_iter().flatten() {
            out.insert(
                format!("split {split} steering {c}"),
                k.as_u64().unwrap_or(0),
            );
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
    m: &Value,
) -> std::io::Result<String> {
    let old_m: Value = serde_json::from_slice(&std::fs::read(previous.join("manifest.json"))?)
        .unwrap_or(Value::Null);
    let old_v = serde_json::from_slice::<Value>(&std::fs::read(previous.join("release.json"))?)
        .ok()
        .and_then(|v| v["version"].as_str().map(String::from))
        .unwrap_or_else(|| "previous".into());
    let mut s = format!("# Changes in {version} (since {old_v})\n\n## Counts\n\n| what | {old_v} | {version} | change |\n| --- | ---: | ---: | ---: |\n");
    let (a, b) = (counts(&old_m), counts(m));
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
    if old_m["inputs_hash"] == m["inputs_hash"] {
        s += "\nThe dataset's inputs hash is unchanged: same drives, labels and recipe.\n";
    }
    Ok(s)
}
