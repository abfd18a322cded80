//! `ugvdata plan` and `ugvdata run-unit`: the pipeline as work units for Ray, Slurm or
//! Kubernetes (docs/scale.md).

use std::path::PathBuf;

use anyhow::Context;

use ugvdata::exit;
use ugvdata::shared::DriveSpec;
use ugvdata::stages::scale::{plan, unit};

use super::term::{print_json, print_out};

/// Arguments of `plan`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata plan --pipeline pipelines/corridor-steering.toml --raw logs/d1 logs/d2 --work /shared/run1 --out /shared/run1/PLAN.json\n  \
ugvdata plan --pipeline pipelines/campus-odometry.toml --drives drives/a@training drives/b@unseen \\\n      --work /shared/run2 --out PLAN.json --drives-per-part 4 --json\n\n\
Units: ingest per raw drive (a directory of one recording's logs: .bag .mcap .db3 .pcap \
.pcapng, rosbag2 directories), then a dataset part and an odometry part per group of drives, \
then the two merges, each an ordinary ugvdata command writing under --work. Run them with \
scale/ray/run_plan.py, scale/slurm/submit.sh, or `ugvdata run-unit` by hand; the merged \
outputs equal a single-machine run over the same drives.")]
pub struct PlanArgs {
    /// Pipeline config (its [dataset] and [odometry] sections decide which units there are).
    #[arg(long)]
    pipeline: PathBuf,
    /// Raw drive directories, each one recording's logs (ingested first): DIR[@ROUTE].
    #[arg(long, num_args = 1.., required_unless_present = "drives")]
    raw: Vec<String>,
    /// Drive stores already ingested: DIR[@ROUTE].
    #[arg(long, num_args = 1..)]
    drives: Vec<String>,
    /// Shared directory every unit reads and writes (a path all nodes see).
    #[arg(long)]
    work: PathBuf,
    /// The plan file to write.
    #[arg(long, short)]
    out: PathBuf,
    /// Environment labels for the parts (GeoJSON regions or CSV intervals).
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Drives per dataset and odometry part.
    #[arg(long, default_value_t = 1)]
    drives_per_part: usize,
    /// CPUs each unit reserves (build-dataset units get as many threads).
    #[arg(long, default_value_t = 1)]
    cpus: usize,
    /// Shard formats of the dataset units (build-dataset --format).
    #[arg(long)]
    format: Option<String>,
    /// Print a machine-readable JSON summary.
    #[arg(long)]
    json: bool,
}

/// Writes the plan.
pub fn run_plan(a: PlanArgs) -> anyhow::Result<i32> {
    let req = plan::PlanRequest {
        pipeline: a.pipeline,
        raw: a.raw.iter().map(|d| DriveSpec::parse(d)).collect(),
        drives: a.drives.iter().map(|d| DriveSpec::parse(d)).collect(),
        work: a.work,
        out: a.out.clone(),
        labels: a.labels,
        drives_per_part: a.drives_per_part,
        cpus: a.cpus,
        format: a.format,
    };
    let (_, o) = plan::plan(&req).with_context(|| format!("planning {}", a.out.display()))?;
    if a.json {
        print_json(&o)?;
    } else {
        let mut s = format!("{}: {} units\n", o.plan, o.units);
        for (name, n) in &o.stages {
            s += &format!("  stage {name:8} {n:5} units\n");
        }
        if let Some(d) = &o.dataset {
            s += &format!("  dataset → {d}\n");
        }
        if let Some(r) = &o.report {
            s += &format!("  odometry report → {r}\n");
        }
        print_out(&s)?;
    }
    Ok(exit::OK)
}

/// Arguments of `run-unit`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata run-unit PLAN.json --unit dataset-merge\n  \
ugvdata run-unit PLAN.json --stage map --index $SLURM_ARRAY_TASK_ID\n  \
ugvdata run-unit PLAN.json --stage map          # index from SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX\n\n\
Prints one JSON line: unit, status (done, skipped, failed), hash, seconds, outputs. A unit \
done earlier with the same hash (its arguments, its inputs, the units it reads) and whose \
outputs exist is skipped; a failed unit exits 1 and may be retried.")]
pub struct RunUnitArgs {
    /// The plan (from `ugvdata plan`).
    plan: PathBuf,
    /// The unit's id.
    #[arg(long, conflicts_with_all = ["stage", "index", "list"])]
    unit: Option<String>,
    /// Stage of the unit (`ingest`, `map`, `reduce`), with --index.
    #[arg(long, required_unless_present_any = ["unit", "list"])]
    stage: Option<String>,
    /// Print the plan's work directory, then one line per stage: name, units, CPUs per unit
    /// (tab-separated, for scripts such as scale/slurm/submit.sh); runs nothing.
    #[arg(long, conflicts_with_all = ["stage", "index"])]
    list: bool,
    /// Position of the unit in its stage [default: $SLURM_ARRAY_TASK_ID, else $JOB_COMPLETION_INDEX].
    #[arg(long, requires = "stage")]
    index: Option<usize>,
}

/// Runs one unit and prints its JSON line.
pub fn run_unit(a: RunUnitArgs) -> anyhow::Result<i32> {
    if a.list {
        let p = ugvdata::stages::scale::Plan::read(&a.plan)?;
        let mut s = format!("work\t{}\n", p.work.display());
        for st in &p.stages {
            let cpus = st
                .units
                .iter()
                .filter_map(|id| p.unit(id))
                .map(|u| u.num_cpus)
                .max()
                .unwrap_or(1);
            s += &format!("{}\t{}\t{cpus}\n", st.name, st.units.len());
        }
        print_out(&s)?;
        return Ok(exit::OK);
    }
    let sel = match (a.unit, a.stage) {
        (Some(id), _) => unit::Select::Id(id),
        (None, Some(stage)) => {
            let index = match a.index {
                Some(i) => i,
                None => index_from_env()?,
            };
            unit::Select::Stage { stage, index }
        }
        (None, None) => anyhow::bail!("give --unit ID or --stage NAME [--index I]"),
    };
    let r = unit::run_unit(&a.plan, &sel)
        .with_context(|| format!("running a unit of {}", a.plan.display()))?;
    let line = serde_json::to_string(&r)?;
    print_out(&format!("{line}\n"))?;
    Ok(if r.status == "failed" {
        exit::ERROR
    } else {
        exit::OK
    })
}

/// The array index an engine gives a task.
fn index_from_env() -> anyhow::Result<usize> {
    for var in ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"] {
        if let Ok(v) = std::env::var(var) {
            return v
                .parse()
                .with_context(|| format!("${var} = `{v}` is not an index"));
        }
    }
    anyhow::bail!("--stage without --index needs $SLURM_ARRAY_TASK_ID or $JOB_COMPLETION_INDEX")
}
