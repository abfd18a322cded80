//! `ugvdata demo`: simulates a short corridor drive and a short campus drive, then runs every
//! stage that exists on them and says where each output lies. It is the README's first
//! command, so it needs nothing but the binary: the pipeline configs and the shipped NetGated
//! and scene classifier (fixtures/models/) are built in.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::ProgressBar;
use serde::Serialize;
use ugv_formats::write::mcap::McapCompression;
use ugv_formats::write::ros1bag::BagCompression;
use ugv_sim::world::WorldKind;
use ugv_sim::SimOptions;

use crate::config::PipelineConfig;
use crate::stages::{dataset, ingest, lidar, odometry, release, simulate, steering};

/// The corridor recipe, as shipped in `pipelines/`.
pub const CORRIDOR_PIPELINE: &str = include_str!("../../pipelines/corridor-steering.toml");
/// The campus recipe, as shipped in `pipelines/`.
pub const CAMPUS_PIPELINE: &str = include_str!("../../pipelines/campus-environment.toml");
/// The campus fusion recipe, as shipped in `pipelines/`.
pub const ODOMETRY_PIPELINE: &str = include_str!("../../pipelines/campus-odometry.toml");

/// The shipped NetGated (fixtures/models/netgated.onnx), run over the corridor dataset.
pub const NETGATED_ONNX: &[u8] = include_bytes!("../../fixtures/models/netgated.onnx");
/// The shipped scene classifier (fixtures/models/scene.onnx): EASF's λ on the campus drive.
pub const SCENE_ONNX: &[u8] = include_bytes!("../../fixtures/models/scene.onnx");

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
    let demo = Demo {
        out,
        recipes: write_recipes(out)?,
        models: write_models(out)?,
        seconds: req.seconds,
        bar,
    };
    let mut steps = Vec::new();
    for d in DRIVES {
        let raw = out.join("raw").join(d.name);
        let drive_dir = out.join("drives").join(d.name);
        let opts = d.sim_options(req.seconds, seed);
        steps.push(demo.simulate(&d, &opts, &raw)?);
        steps.push(demo.ingest(&d, &opts, &raw, &drive_dir)?);
        if d.world == WorldKind::Corridor {
            steps.push(demo.lidar(&d, &raw)?);
        }
        steps.push(demo.dataset(&d, &raw, &drive_dir)?);
        if d.world == WorldKind::Corridor {
            steps.push(demo.steering(&d)?);
        }
        steps.push(demo.odometry(&d, &raw, &drive_dir)?);
    }
    steps.push(demo.release()?);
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

/// The built-in recipes, written out so the user sees (and can edit) what ran.
fn write_recipes(out: &Path) -> anyhow::Result<PathBuf> {
    let recipes = out.join("pipelines");
    std::fs::create_dir_all(&recipes).with_context(|| format!("creating {}", recipes.display()))?;
    for (n, text) in [
        ("corridor-steering.toml", CORRIDOR_PIPELINE),
        ("campus-environment.toml", CAMPUS_PIPELINE),
        ("campus-odometry.toml", ODOMETRY_PIPELINE),
    ] {
        std::fs::write(recipes.join(n), text)
            .with_context(|| format!("writing {}", recipes.join(n).display()))?;
    }
    Ok(recipes)
}

/// The built-in models, written out so the report names files the user can run again.
fn write_models(out: &Path) -> anyhow::Result<PathBuf> {
    let dir = out.join("models");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    for (n, bytes) in [("netgated.onnx", NETGATED_ONNX), ("scene.onnx", SCENE_ONNX)] {
        std::fs::write(dir.join(n), bytes)
            .with_context(|| format!("writing {}", dir.join(n).display()))?;
    }
    Ok(dir)
}

/// One simulated drive of the demo.
struct DemoDrive {
    name: &'static str,
    world: WorldKind,
    route: &'static str,
    /// Its dataset recipe (text and file name).
    pipeline: &'static str,
    recipe: &'static str,
}

const DRIVES: [DemoDrive; 2] = [
    DemoDrive {
        name: "corridor",
        world: WorldKind::Corridor,
        route: "loop",
        pipeline: CORRIDOR_PIPELINE,
        recipe: "corridor-steering.toml",
    },
    DemoDrive {
        name: "campus",
        world: WorldKind::Campus,
        route: "training",
        pipeline: CAMPUS_PIPELINE,
        recipe: "campus-environment.toml",
    },
];

impl DemoDrive {
    fn campus(&self) -> bool {
        self.world == WorldKind::Campus
    }

    /// The corridor as a bag and a pcap, the campus as a bag and an LZ4 MCAP.
    fn sim_options(&self, seconds: f64, seed: u64) -> SimOptions {
        SimOptions {
            world: self.world,
            route: self.route.into(),
            seconds,
            seed: seed + u64::from(self.campus()),
            bag: Some(BagCompression::None),
            mcap: self.campus().then_some(McapCompression::Lz4),
            pcap: !self.campus(),
            ..SimOptions::default()
        }
    }

    fn spec(&self, drive_dir: &Path) -> dataset::DriveSpec {
        dataset::DriveSpec {
            dir: drive_dir.to_path_buf(),
            route: self.campus().then(|| self.route.to_string()),
        }
    }
}

/// Where the demo writes and how it shows progress.
struct Demo<'a> {
    out: &'a Path,
    recipes: PathBuf,
    models: PathBuf,
    seconds: f64,
    bar: &'a ProgressBar,
}

impl Demo<'_> {
    /// Runs one step with the bar showing `what`, and times it.
    fn step(
        &self,
        what: String,
        stage: &str,
        d: &DemoDrive,
        output: &Path,
        f: impl FnOnce() -> anyhow::Result<String>,
    ) -> anyhow::Result<DemoStep> {
        self.bar.set_message(what.clone());
        let t = std::time::Instant::now();
        let result = f().context(what)?;
        Ok(DemoStep {
            stage: stage.into(),
            drive: d.name.into(),
            output: output.display().to_string(),
            result,
            seconds: t.elapsed().as_secs_f64(),
        })
    }

    fn simulate(&self, d: &DemoDrive, opts: &SimOptions, raw: &Path) -> anyhow::Result<DemoStep> {
        self.bar.set_length((self.seconds * 10.0) as u64);
        self.bar.set_position(0);
        let what = format!("simulating the {} drive", d.name);
        self.step(what, "simulate", d, raw, || {
            let rep = simulate::simulate(opts, raw, true, &|s| {
                self.bar.set_position((s * 10.0) as u64)
            })?;
            let msgs: u64 = rep.summary.messages.values().sum();
            Ok(format!(
                "{:.0} s, {:.0} m driven, {msgs} messages, {} LiDAR packets, {} files",
                self.seconds,
                rep.summary.distance_m,
                rep.summary.lidar_packets,
                rep.outputs.len()
            ))
        })
    }

    fn ingest(
        &self,
        d: &DemoDrive,
        opts: &SimOptions,
        raw: &Path,
        drive_dir: &Path,
    ) -> anyhow::Result<DemoStep> {
        let what = format!("ingesting the {} drive", d.name);
        self.step(what, "ingest", d, drive_dir, || {
            let config = PipelineConfig::parse(d.pipeline).map_err(anyhow::Error::msg)?;
            let mut inputs = vec![raw.join("drive.bag")];
            if opts.pcap {
                inputs.push(raw.join("velodyne.pcap"));
            }
            let o = ingest::ingest(
                &ingest::IngestRequest {
                    inputs: &inputs,
                    out: drive_dir,
                    config: &config.ingest,
                    topics: None,
                    force: true,
                    copy_payloads: false,
                },
                &ProgressBar::hidden(),
            )?;
            let rows: u64 = o.manifest.streams.values().map(|s| s.count).sum();
            Ok(format!(
                "{} streams, {rows} messages, lossy: {}",
                o.manifest.streams.len(),
                o.manifest.lossy
            ))
        })
    }

    fn lidar(&self, d: &DemoDrive, raw: &Path) -> anyhow::Result<DemoStep> {
        let lidar_dir = self.out.join("lidar").join(d.name);
        let what = format!("decoding the {} LiDAR", d.name);
        self.step(what, "lidar", d, &lidar_dir, || {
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
            })?;
            let complete = lo.scans.iter().filter(|s| s.complete).count();
            Ok(format!(
                "{} scans ({complete} complete) as 16×900 range images (PNG)",
                lo.scans.len()
            ))
        })
    }

    fn dataset(&self, d: &DemoDrive, raw: &Path, drive_dir: &Path) -> anyhow::Result<DemoStep> {
        let ds_dir = self.out.join("datasets").join(d.name);
        let what = format!("building the {} dataset", d.name);
        self.step(what, "build-dataset", d, &ds_dir, || {
            let o = dataset::build(&dataset::BuildRequest {
                pipeline: self.recipes.join(d.recipe),
                drives: vec![d.spec(drive_dir)],
                out: ds_dir.clone(),
                format: dataset::shards::FormatSet::all(),
                labels: d.campus().then(|| raw.join("regions.geojson")),
                force: true,
                progress: false,
                keep_all: false,
            })?;
            let splits: Vec<String> = o.splits.iter().map(|(k, v)| format!("{k} {v}")).collect();
            let dropped: u64 = o.dropped.values().sum();
            Ok(format!(
                "{} samples ({}), {dropped} dropped, {} shards (WebDataset + Parquet)",
                o.samples,
                splits.join(", "),
                o.shards.len()
            ))
        })
    }

    fn odometry(&self, d: &DemoDrive, raw: &Path, drive_dir: &Path) -> anyhow::Result<DemoStep> {
        let rep_dir = self.out.join("reports").join(d.name);
        let what = format!("evaluating the {} odometry", d.name);
        self.step(what, "evaluate-odometry", d, &rep_dir, || {
            let recipe = if d.campus() {
                "campus-odometry.toml"
            } else {
                d.recipe
            };
            let o = odometry::drive::evaluate(&odometry::drive::Request {
                pipeline: self.recipes.join(recipe),
                drives: vec![d.spec(drive_dir)],
                out: rep_dir.clone(),
                labels: d.campus().then(|| raw.join("regions.geojson")),
                predictions: None,
                // EASF's λ from the camera, as in the study, beside the region labels.
                classifier: d.campus().then(|| self.models.join("scene.onnx")),
                classify_every_s: 1.0 / 15.0,
                // The study's 10 s pairs, shortened for demo drives too short to hold them.
                rule: (self.seconds < 30.0).then(|| ugv_algo::traj::metrics::PairRule {
                    delta: self.seconds / 3.0,
                    unit: ugv_algo::traj::metrics::DeltaUnit::Seconds,
                    all_pairs: true,
                    rel_tol: 0.1,
                }),
                t_max_diff: 0.01,
                force: true,
            })?;
            Ok(odometry_line(&o.summary))
        })
    }

    /// The shipped NetGated over the corridor dataset, in the study's three conditions.
    fn steering(&self, d: &DemoDrive) -> anyhow::Result<DemoStep> {
        let rep_dir = self
            .out
            .join("reports")
            .join(format!("{}-steering", d.name));
        let what = format!("evaluating NetGated on the {} dataset", d.name);
        self.step(what, "evaluate-steering", d, &rep_dir, || {
            let o = steering::run(&steering::Request {
                models: vec![self.models.join("netgated.onnx")],
                dataset: self.out.join("datasets").join(d.name),
                origin: None,
                splits: Vec::new(),
                out: rep_dir.clone(),
                force: true,
                progress: false,
                whole_graph: false,
            })?;
            let scores = o.models.get("netgated");
            let rmse = |c: &str| {
                scores
                    .and_then(|m| m.get(c))
                    .map_or(f64::NAN, |s| s.rmse)
            };
            Ok(format!(
                "{} samples, RMSE both {:.1} / camera failed {:.1} / LiDAR failed {:.1} (always the training mean: {:.1})",
                o.samples,
                rmse("both"),
                rmse("camera_failed"),
                rmse("lidar_failed"),
                o.mean_predictor_rmse.get("netgated").copied().unwrap_or(f64::NAN)
            ))
        })
    }

    /// Releases the corridor dataset (an earlier demo's release is replaced) and verifies it.
    fn release(&self) -> anyhow::Result<DemoStep> {
        let rels = self.out.join("releases");
        let what = "releasing the corridor dataset".to_string();
        let mut path = None;
        let mut step = self.step(what, "release", &DRIVES[0], &rels, || {
            if rels.exists() {
                std::fs::remove_dir_all(&rels)
                    .with_context(|| format!("clearing {}", rels.display()))?;
            }
            let o = release::release(&release::ReleaseRequest {
                dataset: self.out.join("datasets").join("corridor"),
                version: "0.1.0".into(),
                out: rels.clone(),
                previous: None,
                license: Some("CC0-1.0".into()),
                license_file: None,
                name: None,
            })?;
            let v = release::verify::verify(Path::new(&o.path));
            path = Some(o.path.clone());
            Ok(format!(
                "{} {}: {} files, SHA256SUMS sha256 {}…; verify: {}",
                o.name,
                o.version,
                o.files,
                &o.sums_sha256[..12],
                if v.ok { "OK" } else { "FAILED" }
            ))
        })?;
        // The release's own directory, not the directory of releases.
        step.output = path.expect("set by a release that succeeded");
        Ok(step)
    }
}

/// RPE per method and the wall-distance variances, from an odometry report.
fn odometry_line(summary: &serde_json::Value) -> String {
    let d = &summary["drives"][0];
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
    let delta = summary["metric"]["delta"].as_f64().unwrap_or(10.0);
    if let Some(first) = parts.first_mut() {
        *first = format!("RPE {delta:.3} s (m): {first}");
    }
    if let Some(q) = d["driving_quality"]["all"].as_object() {
        parts.push(format!(
            "wall-distance variance L {:.4} / R {:.4} m²",
            q["left"]["variance_m2"].as_f64().unwrap_or(f64::NAN),
            q["right"]["variance_m2"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    parts.join(", ")
}

/// Human-readable demo summary.
pub fn render(r: &DemoReport) -> String {
    let mut s = format!(
        "ugvdata demo (seed {}; repeat with --seed {})\n",
        r.seed, r.seed
    );
    let w = r.steps.iter().map(|st| st.stage.len()).max().unwrap_or(0);
    let indent = " ".repeat(w + 3);
    for st in &r.steps {
        s += &format!(
            "  {:<w$} {:<9} {:6.1} s  {}\n{indent}-> {}\n",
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
