//! Work units for engines beyond one machine (issue #20, docs/scale.md): `ugvdata plan`
//! writes `PLAN.json`, the list of units (ingest per raw drive, a dataset part and an
//! odometry part per drive, the two merges), and `ugvdata run-unit` runs one of them on
//! whichever node an engine (Ray, a Slurm array, a Kubernetes Indexed Job) puts it.
//!
//! A unit is an ordinary `ugvdata` command line; run-unit starts it, records a done file
//! with the unit's hash under the plan's work directory, and prints one JSON line. A unit
//! whose done file has the same hash and whose outputs exist is skipped, so resuming after a
//! crash redoes only what did not finish; a unit killed half-way left only a staging
//! directory (the commands write to a temporary directory and rename it), which the next
//! attempt sweeps.

pub mod plan;
pub mod unit;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Schema id of `PLAN.json`.
pub const PLAN_SCHEMA: &str = "ugvdata/plan/1";

/// `PLAN.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// [`PLAN_SCHEMA`].
    pub schema: String,
    /// The ugvdata version that wrote it; run-unit refuses another.
    pub version: String,
    /// The shared directory every unit reads and writes (absolute).
    pub work: PathBuf,
    /// The pipeline file (absolute).
    pub pipeline: PathBuf,
    /// Stages in order: every unit of a stage depends only on units of earlier stages, so an
    /// engine without per-unit dependencies runs stage after stage (a Slurm array each).
    pub stages: Vec<Stage>,
    /// Every unit.
    pub units: Vec<Unit>,
}

/// A set of units that can all run at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// `ingest`, `map` or `reduce`.
    pub name: String,
    /// Unit ids; `run-unit --stage NAME --index I` runs the I-th.
    pub units: Vec<String>,
}

/// One work unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    /// Unique id (`ingest-<drive>`, `dataset-part-<drive>`, `dataset-merge`, ...).
    pub id: String,
    /// What it does: `ingest`, `dataset-part`, `dataset-merge`, `odometry-part`,
    /// `odometry-merge`.
    pub kind: String,
    /// Its stage's name.
    pub stage: String,
    /// The ugvdata arguments (after the program name).
    pub args: Vec<String>,
    /// Files and directories it reads that no unit writes (logs, pipeline, labels).
    pub inputs: Vec<PathBuf>,
    /// Directories it writes (each a whole command output).
    pub outputs: Vec<PathBuf>,
    /// Units whose outputs it reads.
    pub after: Vec<String>,
    /// CPUs to reserve for it.
    pub num_cpus: usize,
}

/// What can stop plan or run-unit.
#[derive(Debug, thiserror::Error)]
pub enum ScaleError {
    /// A file could not be read or written.
    #[error("{0}: {1}")]
    Io(PathBuf, #[source] std::io::Error),
    /// The plan or a request is unusable (the message says what and how to fix it).
    #[error("{0}")]
    Plan(String),
    /// The pipeline file is unusable.
    #[error(transparent)]
    Pipeline(#[from] crate::config::ConfigError),
}

impl Plan {
    /// Reads and checks `PLAN.json`.
    pub fn read(path: &std::path::Path) -> Result<Plan, ScaleError> {
        let text = std::fs::read(path).map_err(|e| ScaleError::Io(path.to_path_buf(), e))?;
        let p: Plan = serde_json::from_slice(&text)
            .map_err(|e| ScaleError::Plan(format!("{}: not a plan: {e}", path.display())))?;
        if p.schema != PLAN_SCHEMA {
            return Err(ScaleError::Plan(format!(
                "{}: schema `{}`, expected `{PLAN_SCHEMA}`",
                path.display(),
                p.schema
            )));
        }
        if p.version != env!("CARGO_PKG_VERSION") {
            return Err(ScaleError::Plan(format!(
                "{}: written by ugvdata {}, this is {}: plan again with this version",
                path.display(),
                p.version,
                env!("CARGO_PKG_VERSION")
            )));
        }
        Ok(p)
    }

    /// The unit named `id`.
    pub fn unit(&self, id: &str) -> Option<&Unit> {
        self.units.iter().find(|u| u.id == id)
    }

    /// Where run-unit records a finished unit.
    pub fn done_path(&self, id: &str) -> PathBuf {
        self.work.join("units").join(format!("{id}.json"))
    }
}
