//! `ugvdata demo`: simulates a short corridor drive and a short campus drive, then runs every
//! stage that exists on them and says where each output lies. It is the README's first
//! command, so it needs nothing but the binary: the pipeline configs are built in.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::ProgressBar;
use serde::Serialize;
use ugv_formats::write::mcap::McapCompression;
use ugv_formats::write::ros1bag::BagCompression;
use ugv_sim::world::WorldKind;
use ugv_sim::SimOptions;

use crate::config::PipelineConfig;
use crate::stages::{dataset, ingest, lidar, odometry, release, simulate};

/// The corridor recipe, as shipped in `pipelines/`.
pub const CORRIDOR_PIPELINE: &str = include_str!("../../pipelines/corridor-steering.toml");
/// The campus recipe, as shipped in `pipelines/`.
pub const CAMPUS_PIPELINE: &str = include_str!("../../pipelines/campus-environment.toml");
/// The campus fusion recipe, as shipped in `pipelines/`.
pub const ODOMETRY_PIPELINE: &str = include_str!("../../pipelines/campus-odometry.toml");

/// Demo options.
#[derive(Debug, Clone)]
pub struct DemoRequest {
    /// Output directory (replaced if it holds an earlier demo).
    pub out: PathBuf,
    /// Seed; `None` picks one from the clock.
    pub seed: Option<u64>,
    /// Seconds per simulated drive.
    pub seconds: f64,
}

/// One stage's result in the demo summary.
#[derive(Debug, Clone, Serialize)]
pub struct DemoStep {
    /// Stage name.
    pub stage: String,
    /// Drive it ran on.
    pub drive: String,
    /// Where its output lies.
    pub output: String,
    /// One-line result.
    pub result: String,
    /// Wall time (s).
    pub seconds: f64,
}

/// What the demo did.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// Seed used (pass `--seed` to repeat the run).
    pub seed: u64,
    /// Output root.
    pub out: String,
    /// Steps in order.
    pub steps: Vec<DemoStep>,
    /// Stages not built yet.
    pub pending_stages: Vec<String>,
}

/// Runs the demo; `bar` shows the current step.
pub fn run(req: &DemoRequest, bar: &ProgressBar) -> anyhow::Result<DemoReport> {
    let seed = req.seed.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64 % 1_000_000)
            .unwrap_or(1)
    });
    let out = &req.out;
    if out.exists() && !out.join("demo.json").exists() {
        anyhow::bail!(
            "{}: exists and is not an earlier demo output; choose another --out",
            out.display()
        );
    }
    // One demo per directory at a time: a second one fails here, naming the first.
    let _lock = crate::output::lock_dir(out, "demo")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // The built-in recipes, written out so the user sees (and can edit) what ran.
    let recipes = out.join("pipelines");
    std::fs::create_dir_all(&recipes).with_context(|| format!("creating {}", recipes.display()))?;
    let (corridor, campus) = (CORRIDOR_PIPELINE.to_string(), CAMPUS_PIPELINE.to_string());
    for (n, text) in [
        ("corridor-steering.toml", corridor.as_str()),
        ("campus-environment.toml", campus.as_str()),
        ("campus-odometry.toml", ODOMETRY_PIPELINE),
    ] {
        std::fs::write(recipes.join(n), text)
            .with_context(|| format!("writing {}", recipes.join(n).display()))?;
    }
    let mut steps = Vec::new();
    let drives: [(&str, WorldKind, &str, &str, &str); 2] = [
        (
            "corridor",
            WorldKind::Corridor,
            "loop",
            corridor.as_str(),
            "corridor-steering.toml",
        ),
        (
            "campus",
            WorldKind::Campus,
            "training",
            campus.as_str(),
            "campus-environment.toml",
        ),
    ];
    for (name, world, route, pipeline, recipe) in drives {
        let raw = out.join("raw").join(name);
        let opts = SimOptions {
            world,
            route: route.into(),
            seconds: req.seconds,
            seed: seed + if world == WorldKind::Campus { 1 } else { 0 },
            bag: Some(BagCompression::None),
            mcap: (world == WorldKind::Campus).then_some(McapCompression::Lz4),
            pcap: world == WorldKind::Corridor,
            ..SimOptions::default()
        };
        bar.set_length((req.seconds * 10.0) as u64);
        bar.set_position(0);
        bar.set_message(format!("simulating the {name} drive"));
        let t = std::time::Instant::now();
        let rep = simulate::simulate(&opts, &raw, true, &|s| bar.set_position((s * 10.0) as u64))
            .with_context(|| format!("simulating the {name} drive"))?;
        let msgs: u64 = rep.summary.messages.values().sum();
        steps.push(DemoStep {
            stage: "simulate".into(),
            drive: name.into(),
            output: raw.display().to_string(),
            result: format!(
                "{:.0} s, {:.0} m driven, {msgs} messages, {} LiDAR packets, {} files",
                req.seconds,
                rep.summary.distance_m,
                rep.summary.lidar_packets,
                rep.outputs.len()
            ),
            seconds: t.elapsed().as_secs_f64(),
        });

        bar.set_message(format!("ingesting the {name} drive"));
        let t = std::time::Instant::now();
        let config = PipelineConfig::parse(pipeline).map_err(anyhow::Error::msg)?;
        let mut inputs = vec![raw.join("drive.bag")];
        if opts.pcap {
            inputs.push(raw.join("velodyne.pcap"));
        }
        let drive_dir = out.join("drives").join(name);
        let o = ingest::ingest(
            &ingest::IngestRequest {
                inputs: &inputs,
                out: &drive_dir,
                config: &config.ingest,
                topics: None,
                force: true,
            },
            &ProgressBar::hidden(),
        )
        .with_context(|| format!("ingesting the {name} drive"))?;
        let rows: u64 = o.manifest.streams.values().map(|s| s.count).sum();
        steps.push(DemoStep {
            stage: "ingest".into(),
            drive: name.into(),
            output: drive_dir.display().to_string(),
            result: format!(
                "{} streams, {rows} messages, lossy: {}",
                o.manifest.streams.len(),
                o.manifest.lossy
            ),
            seconds: t.elapsed().as_secs_f64(),
        });

        if world == WorldKind::Corridor {
            bar.set_message("decoding LiDAR scans and range images");
            let t = std::time::Instant::now();
            let lidar_dir = out.join("lidar").join(name);
            let lo = lidar::export(&lidar::LidarRequest {
                input: raw.join("velodyne.pcap"),
                out: lidar_dir.clone(),
                topic: None,
                raw_payloads: false,
                calibration: None,
                cut_angle_deg: ugv_algo::lidar::DEFAULT_CUT_ANGLE_DEG,
                open: ugv_formats::OpenOptions::default(),
                stamp_at: ugv_algo::lidar::StampAt::End,
                min_range_m: 0.3,
                max_range_m: 300.0,
                columns: 900,
                half_fov_deg: 90.0,
                mounting_yaw_deg: 0.0,
                format: lidar::ExportFormat::Png,
                limit: Some(20),
                force: true,
            })
            .context("decoding the corridor LiDAR")?;
            let complete = lo.scans.iter().filter(|s| s.complete).count();
            steps.push(DemoStep {
                stage: "lidar".into(),
                drive: name.into(),
                output: lidar_dir.display().to_string(),
                result: format!(
                    "{} scans ({complete} complete) as 16×900 range images (PNG)",
                    lo.scans.len()
                ),
                seconds: t.elapsed().as_secs_f64(),
            });
        }

        bar.set_message(format!("building the {name} dataset"));
        let t = std::time::Instant::now();
        let ds_dir = out.join("datasets").join(name);
        let o = dataset::build(&dataset::BuildRequest {
            pipeline: recipes.join(recipe),
            drives: vec![dataset::DriveSpec {
                dir: drive_dir.clone(),
                route: (world == WorldKind::Campus).then(|| route.to_string()),
            }],
            out: ds_dir.clone(),
            format: dataset::shards::FormatSet::all(),
            labels: (world == WorldKind::Campus).then(|| raw.join("regions.geojson")),
            force: true,
            progress: false,
        })
        .with_context(|| format!("building the {name} dataset"))?;
        let splits: Vec<String> = o.splits.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let dropped: u64 = o.dropped.values().sum();
        steps.push(DemoStep {
            stage: "build-dataset".into(),
            drive: name.into(),
            output: ds_dir.display().to_string(),
            result: format!(
                "{} samples ({}), {dropped} dropped, {} shards (WebDataset + Parquet)",
                o.samples,
                splits.join(", "),
                o.shards.len()
            ),
            seconds: t.elapsed().as_secs_f64(),
        });

        bar.set_message(format!("evaluating the {name} odometry"));
        let t = std::time::Instant::now();
        let rep_dir = out.join("reports").join(name);
        let campus = world == WorldKind::Campus;
        let o = odometry::drive::evaluate(&odometry::drive::Request {
            pipeline: recipes.join(if campus {
                "campus-odometry.toml"
            } else {
                recipe
            }),
            drives: vec![dataset::DriveSpec {
                dir: drive_dir.clone(),
                route: campus.then(|| route.to_string()),
            }],
            out: rep_dir.clone(),
            labels: campus.then(|| raw.join("regions.geojson")),
            predictions: None,
            // The study's 10 s pairs, shortened for demo drives too short to hold them.
            rule: (req.seconds < 30.0).then(|| ugv_algo::traj::metrics::PairRule {
                delta: req.seconds / 3.0,
                unit: ugv_algo::traj::metrics::DeltaUnit::Seconds,
                all_pairs: true,
                rel_tol: 0.1,
            }),
            t_max_diff: 0.01,
            force: true,
        })
        .with_context(|| format!("evaluating the {name} odometry"))?;
        let d = &o.summary["drives"][0];
        let mut parts: Vec<String> = d["methods"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|m| {
                format!(
                    "{} {:.2}",
                    m["method"].as_str().unwrap_or(""),
                    m["rpe"]["trans_m"]["mean"].as_f64().unwrap_or(f64::NAN)
                )
            })
            .collect();
        let delta = o.summary["metric"]["delta"].as_f64().unwrap_or(10.0);
        parts[0] = format!("RPE {delta:.3} s (m): {}", parts[0]);
        if let Some(q) = d["driving_quality"]["all"].as_object() {
            parts.push(format!(
                "wall-distance variance L {:.4} / R {:.4} m²",
                q["left"]["variance_m2"].as_f64().unwrap_or(f64::NAN),
                q["right"]["variance_m2"].as_f64().unwrap_or(f64::NAN)
            ));
        }
        steps.push(DemoStep {
            stage: "evaluate-odometry".into(),
            drive: name.into(),
            output: rep_dir.display().to_string(),
            result: parts.join(", "),
            seconds: t.elapsed().as_secs_f64(),
        });
    }
    bar.set_message("releasing the corridor dataset");
    let t = std::time::Instant::now();
    let rels = out.join("releases");
    if rels.exists() {
        std::fs::remove_dir_all(&rels).with_context(|| format!("clearing {}", rels.display()))?;
    }
    let o = release::release(&release::ReleaseRequest {
        dataset: out.join("datasets").join("corridor"),
        version: "0.1.0".into(),
        out: rels.clone(),
        previous: None,
        license: Some("CC0-1.0".into()),
        license_file: None,
        name: None,
    })
    .context("releasing the corridor dataset")?;
    let v = release::verify::verify(Path::new(&o.path));
    steps.push(DemoStep {
        stage: "release".into(),
        drive: "corridor".into(),
        output: o.path.clone(),
        result: format!(
            "{} {}: {} files, SHA256SUMS sha256 {}…; verify: {}",
            o.name,
            o.version,
            o.files,
            &o.sums_sha256[..12],
            if v.ok { "OK" } else { "FAILED" }
        ),
        seconds: t.elapsed().as_secs_f64(),
    });
    let report = DemoReport {
        seed,
        out: out.display().to_string(),
        steps,
        pending_stages: Vec::new(),
    };
    let p = out.join("demo.json");
    std::fs::write(&p, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(report)
}

/// Human-readable demo summary.
pub fn render(r: &DemoReport) -> String {
    let mut s = format!(
        "ugvdata demo (seed {}; repeat with --seed {})\n",
        r.seed, r.seed
    );
    for st in &r.steps {
        s += &format!(
            "  {:<13} {:<9} {:6.1} s  {}\n                -> {}\n",
            st.stage, st.drive, st.seconds, st.result, st.output
        );
    }
    if !r.pending_stages.is_empty() {
        s += &format!(
            "not built yet: {} (they join the demo as they land)\n",
            r.pending_stages.join(", ")
        );
    }
    s += &format!(
        "everything is under {}; the run is described in {}\n",
        r.out,
        Path::new(&r.out).join("demo.json").display()
    );
    s
}
