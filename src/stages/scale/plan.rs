//! `ugvdata plan`: the work units of a pipeline over many drives, as `PLAN.json`.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{Plan, ScaleError, Stage, Unit, PLAN_SCHEMA};
use crate::config::PipelineConfig;
use crate::shared::{key_safe, DriveSpec};

/// What to plan.
#[derive(Debug, Clone)]
pub struct PlanRequest {
    /// The pipeline file.
    pub pipeline: PathBuf,
    /// Raw drives: a directory of one recording's logs each (ingested first).
    pub raw: Vec<DriveSpec>,
    /// Drive stores already ingested.
    pub drives: Vec<DriveSpec>,
    /// The shared work directory.
    pub work: PathBuf,
    /// Where to write the plan.
    pub out: PathBuf,
    /// Environment labels for the dataset and odometry parts.
    pub labels: Option<PathBuf>,
    /// Drives per dataset / odometry part.
    pub drives_per_part: usize,
    /// CPUs per unit (build-dataset units get as many threads).
    pub cpus: usize,
    /// `--format` for the dataset units.
    pub format: Option<String>,
}

/// The `--json` summary.
#[derive(Debug, Clone, Serialize)]
pub struct PlanOutcome {
    /// The plan file.
    pub plan: String,
    /// Units per stage.
    pub stages: Vec<(String, usize)>,
    /// Units in all.
    pub units: usize,
    /// The dataset directory the merge writes, when the pipeline has `[dataset]`.
    pub dataset: Option<String>,
    /// The report directory the odometry merge writes, when the pipeline has `[odometry]`.
    pub report: Option<String>,
}

/// Extensions of the log files a raw drive directory contributes (others, such as TUM or
/// GeoJSON files beside them, are not logs).
const LOG_EXTENSIONS: &[&str] = &["bag", "mcap", "db3", "pcap", "pcapng"];

fn abs(p: &Path) -> Result<PathBuf, ScaleError> {
    std::path::absolute(p).map_err(|e| ScaleError::Io(p.to_path_buf(), e))
}

/// A raw drive's logs: files with a log extension, and rosbag2 directories.
fn logs_of(dir: &Path) -> Result<Vec<PathBuf>, ScaleError> {
    let rd = std::fs::read_dir(dir).map_err(|e| ScaleError::Io(dir.to_path_buf(), e))?;
    let mut out = Vec::new();
    for e in rd {
        let p = e.map_err(|e| ScaleError::Io(dir.to_path_buf(), e))?.path();
        let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
        if (p.is_file() && LOG_EXTENSIONS.contains(&ext)) || p.join("metadata.yaml").is_file() {
            out.push(abs(&p)?);
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(ScaleError::Plan(format!(
            "{}: no logs in this raw drive directory (expected files ending in {} or rosbag2 directories)",
            dir.display(),
            LOG_EXTENSIONS.join(", ")
        )));
    }
    Ok(out)
}

fn name_of(dir: &Path) -> Result<String, ScaleError> {
    abs(dir)?
        .file_name()
        .map(|n| key_safe(&n.to_string_lossy()))
        .ok_or_else(|| {
            ScaleError::Plan(format!("{}: a drive needs a directory name", dir.display()))
        })
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// A drive store the map units read: its directory, route tag, and the unit that makes it.
struct Store {
    name: String,
    dir: PathBuf,
    route: Option<String>,
    made_by: Option<String>,
}

impl Store {
    fn arg(&self) -> String {
        match &self.route {
            Some(r) => format!("{}@{r}", self.dir.display()),
            None => s(&self.dir),
        }
    }
}

/// One command's units: a part per group of drives (map) and their merge (reduce).
struct MapReduce {
    /// `dataset` or `odometry`: the unit ids' and directories' prefix.
    name: &'static str,
    /// The ugvdata command.
    command: &'static str,
    /// `--threads N` for commands that take it, on parts and the merge.
    threads: Vec<String>,
    /// Further arguments of the parts.
    part_args: Vec<String>,
    num_cpus: usize,
}

/// Makes the plan.
pub fn plan(req: &PlanRequest) -> Result<(Plan, PlanOutcome), ScaleError> {
    let pipeline = abs(&req.pipeline)?;
    let cfg = PipelineConfig::load(&pipeline)?;
    let work = abs(&req.work)?;
    let cpus = req.cpus.max(1);
    let per_part = req.drives_per_part.max(1);
    let labels = req.labels.as_deref().map(abs).transpose()?;
    if req.raw.is_empty() && req.drives.is_empty() {
        return Err(ScaleError::Plan(
            "nothing to plan: give --raw DIR... or --drives DIR...".into(),
        ));
    }
    let has_dataset = cfg.other.contains_key("dataset");
    // Only a section that names sensors replays odometry (the corridor recipe's [odometry]
    // holds only its driving-quality settings).
    let has_odometry = cfg
        .other
        .get("odometry")
        .and_then(|o| o.get("sensors"))
        .is_some();
    let mut units = Vec::new();
    let mut stages = Vec::new();
    let mut stores = Vec::new();
    let mut ingest_ids = Vec::new();
    for spec in &req.raw {
        let name = name_of(&spec.dir)?;
        let logs = logs_of(&spec.dir)?;
        let out = work.join("drives").join(&name);
        let id = format!("ingest-{name}");
        let mut args = vec!["ingest".to_string()];
        args.extend(logs.iter().map(|p| s(p)));
        args.extend([
            "--pipeline".into(),
            s(&pipeline),
            "--out".into(),
            s(&out),
            "--force".into(),
            "--json".into(),
        ]);
        units.push(Unit {
            id: id.clone(),
            kind: "ingest".into(),
            stage: "ingest".into(),
            args,
            inputs: [logs, vec![pipeline.clone()]].concat(),
            outputs: vec![out.clone()],
            after: vec![],
            num_cpus: cpus,
        });
        ingest_ids.push(id.clone());
        stores.push(Store {
            name,
            dir: out,
            route: spec.route.clone(),
            made_by: Some(id),
        });
    }
    for spec in &req.drives {
        stores.push(Store {
            name: name_of(&spec.dir)?,
            dir: abs(&spec.dir)?,
            route: spec.route.clone(),
            made_by: None,
        });
    }
    let mut names: Vec<&str> = stores.iter().map(|s| s.name.as_str()).collect();
    names.sort_unstable();
    if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
        return Err(ScaleError::Plan(format!(
            "two drives are named `{}`: the stores and sample keys would collide; rename one directory",
            w[0]
        )));
    }
    if !ingest_ids.is_empty() {
        stages.push(Stage {
            name: "ingest".into(),
            units: ingest_ids,
        });
    }
    let mut map_ids = Vec::new();
    let mut reduce_ids = Vec::new();
    let groups: Vec<&[Store]> = stores.chunks(per_part).collect();
    let labels_args: Vec<String> = labels
        .iter()
        .flat_map(|l| ["--labels".to_string(), s(l)])
        .collect();
    let external = |g: &[Store]| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = g
            .iter()
            .filter(|s| s.made_by.is_none())
            .map(|s| s.dir.clone())
            .collect();
        v.push(pipeline.clone());
        v.extend(labels.clone());
        v
    };
    let after =
        |g: &[Store]| -> Vec<String> { g.iter().filter_map(|s| s.made_by.clone()).collect() };
    let mut reduce = |mr: MapReduce| -> String {
        let mut part_dirs = Vec::new();
        let mut part_ids = Vec::new();
        for g in &groups {
            let id = format!("{}-part-{}", mr.name, g[0].name);
            let out = work.join("parts").join(mr.name).join(&g[0].name);
            let mut args = vec![mr.command.into(), "--pipeline".into(), s(&pipeline)];
            args.extend(["--part".into(), "--drives".into()]);
            args.extend(g.iter().map(Store::arg));
            args.extend(["--out".into(), s(&out), "--force".into(), "--json".into()]);
            args.extend(mr.threads.clone());
            args.extend(labels_args.clone());
            args.extend(mr.part_args.clone());
            units.push(Unit {
                id: id.clone(),
                kind: format!("{}-part", mr.name),
                stage: "map".into(),
                args,
                inputs: external(g),
                outputs: vec![out.clone()],
                after: after(g),
                num_cpus: mr.num_cpus,
            });
            part_dirs.push(out);
            map_ids.push(id.clone());
            part_ids.push(id);
        }
        let id = format!("{}-merge", mr.name);
        let out = work.join(mr.name);
        let mut args = vec![mr.command.into(), "--pipeline".into(), s(&pipeline)];
        args.push("--merge".into());
        args.extend(part_dirs.iter().map(|p| s(p)));
        args.extend(["--out".into(), s(&out), "--force".into(), "--json".into()]);
        args.extend(mr.threads);
        units.push(Unit {
            id: id.clone(),
            kind: id.clone(),
            stage: "reduce".into(),
            args,
            inputs: vec![pipeline.clone()],
            outputs: vec![out.clone()],
            after: part_ids,
            num_cpus: mr.num_cpus,
        });
        reduce_ids.push(id);
        s(&out)
    };
    let threads = vec!["--threads".to_string(), cpus.to_string()];
    let dataset_out = has_dataset.then(|| {
        reduce(MapReduce {
            name: "dataset",
            command: "build-dataset",
            threads: threads.clone(),
            part_args: req
                .format
                .iter()
                .flat_map(|f| ["--format".to_string(), f.clone()])
                .collect(),
            num_cpus: cpus,
        })
    });
    // evaluate-odometry runs on one thread.
    let report_out = has_odometry.then(|| {
        reduce(MapReduce {
            name: "odometry",
            command: "evaluate-odometry",
            threads: Vec::new(),
            part_args: Vec::new(),
            num_cpus: 1,
        })
    });
    if map_ids.is_empty() {
        return Err(ScaleError::Plan(format!(
            "{}: neither a [dataset] section nor an [odometry] section with sensors: nothing to do after ingest",
            pipeline.display()
        )));
    }
    stages.push(Stage {
        name: "map".into(),
        units: map_ids,
    });
    stages.push(Stage {
        name: "reduce".into(),
        units: reduce_ids,
    });
    let plan = Plan {
        schema: PLAN_SCHEMA.into(),
        version: env!("CARGO_PKG_VERSION").into(),
        work,
        pipeline,
        stages,
        units,
    };
    let outcome = PlanOutcome {
        plan: s(&req.out),
        stages: plan
            .stages
            .iter()
            .map(|st| (st.name.clone(), st.units.len()))
            .collect(),
        units: plan.units.len(),
        dataset: dataset_out,
        report: report_out,
    };
    write_plan(&req.out, &plan)?;
    Ok((plan, outcome))
}

/// Writes the plan through a temporary file renamed into place (a reader never sees half).
fn write_plan(out: &Path, plan: &Plan) -> Result<(), ScaleError> {
    if out.is_dir() {
        return Err(ScaleError::Plan(format!(
            "{}: is a directory; --out names the plan file",
            out.display()
        )));
    }
    if out.exists() {
        // Only an earlier plan is replaced (one from another version too).
        let replaceable = match Plan::read(out) {
            Ok(_) => true,
            Err(ScaleError::Plan(m)) => m.contains("written by ugvdata"),
            Err(_) => false,
        };
        if !replaceable {
            return Err(ScaleError::Plan(format!(
                "{}: exists and is not a plan; not replaced",
                out.display()
            )));
        }
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| ScaleError::Io(dir.to_path_buf(), e))?;
    }
    // A name of this run's own, created new: never a file someone else has there.
    let mut tmp = out.as_os_str().to_owned();
    tmp.push(format!(".tmp.{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let text = serde_json::to_string_pretty(plan).expect("plan json") + "\n";
    let write = || -> std::io::Result<()> {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()
    };
    if let Err(e) = write() {
        if e.kind() != std::io::ErrorKind::AlreadyExists {
            let _ = std::fs::remove_file(&tmp);
        }
        return Err(ScaleError::Io(tmp, e));
    }
    std::fs::rename(&tmp, out).map_err(|e| ScaleError::Io(out.to_path_buf(), e))
}
