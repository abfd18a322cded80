//! `ugvdata run-unit`: runs one unit of a plan, skips it when it is already done, and prints
//! one JSON line for the engine.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{Plan, ScaleError, Unit};
use crate::hash::Sha256Hex;

/// Which unit to run.
#[derive(Debug, Clone)]
pub enum Select {
    /// By id.
    Id(String),
    /// The `index`-th unit of a stage (a Slurm array task, a Kubernetes completion index).
    Stage {
        /// Stage name.
        stage: String,
        /// Position in the stage.
        index: usize,
    },
}

/// The JSON line run-unit prints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct UnitResult {
    /// Unit id.
    pub unit: String,
    /// Its kind.
    pub kind: String,
    /// `done`, `skipped` (done earlier with the same hash) or `failed`.
    pub status: String,
    /// The unit's hash: its arguments, its external inputs' contents or sizes and times,
    /// and the hashes of the units it reads.
    pub hash: String,
    /// Wall time of the command (0 when skipped).
    pub seconds: f64,
    /// Exit code of the command (`done`: 0, or 3 when ingest lost data to damage).
    pub exit_code: Option<i32>,
    /// Its outputs.
    pub outputs: Vec<PathBuf>,
    /// The command's `--json` summary, kept beside the done record.
    pub summary: Option<PathBuf>,
    /// The command's last lines of stderr (failed units).
    pub error: Option<String>,
}

/// Files under this size enter the hash by content; larger ones (logs) by size and time.
const HASH_CONTENT_BELOW: u64 = 1 << 20;

fn io(p: &Path) -> impl FnOnce(std::io::Error) -> ScaleError + '_ {
    move |e| ScaleError::Io(p.to_path_buf(), e)
}

/// Feeds a file or directory tree into `h`: relative names, sizes, and content (small files)
/// or modification times (large ones).
fn fingerprint(h: &mut Sha256Hex, base: &Path, p: &Path) -> Result<(), ScaleError> {
    let md = std::fs::metadata(p).map_err(io(p))?;
    let rel = p.strip_prefix(base).unwrap_or(p).display().to_string();
    h.update(rel.as_bytes());
    if md.is_dir() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
            .map_err(io(p))?
            .map(|e| e.map(|e| e.path()))
            .collect::<Result<_, _>>()
            .map_err(io(p))?;
        entries.sort();
        for e in entries {
            fingerprint(h, base, &e)?;
        }
    } else if md.len() < HASH_CONTENT_BELOW {
        h.update(&std::fs::read(p).map_err(io(p))?);
    } else {
        use std::os::unix::fs::MetadataExt;
        h.update(&md.len().to_le_bytes());
        h.update(&md.mtime().to_le_bytes());
        h.update(&md.mtime_nsec().to_le_bytes());
    }
    Ok(())
}

/// A finished unit's record.
fn read_done(plan: &Plan, id: &str) -> Option<UnitResult> {
    let text = std::fs::read(plan.done_path(id)).ok()?;
    serde_json::from_slice(&text).ok()
}

/// The unit's hash now.
fn unit_hash(plan: &Plan, u: &Unit) -> Result<String, ScaleError> {
    let mut h = Sha256Hex::new();
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    for a in &u.args {
        h.update(a.as_bytes());
    }
    for i in &u.inputs {
        fingerprint(&mut h, i.parent().unwrap_or(i), i)?;
    }
    for dep in &u.after {
        let d = read_done(plan, dep).filter(|d| d.status != "failed").ok_or_else(|| {
            ScaleError::Plan(format!(
                "unit `{}` reads the output of `{dep}`, which has not finished: run it first (its stage comes earlier)",
                u.id
            ))
        })?;
        h.update(d.hash.as_bytes());
    }
    Ok(h.finish())
}

fn select<'p>(plan: &'p Plan, sel: &Select) -> Result<&'p Unit, ScaleError> {
    let id = match sel {
        Select::Id(id) => id.as_str(),
        Select::Stage { stage, index } => {
            let st = plan
                .stages
                .iter()
                .find(|s| s.name == *stage)
                .ok_or_else(|| {
                    ScaleError::Plan(format!(
                        "no stage `{stage}` in the plan (stages: {})",
                        plan.stages
                            .iter()
                            .map(|s| s.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ))
                })?;
            st.units.get(*index).ok_or_else(|| {
                ScaleError::Plan(format!(
                    "stage `{stage}` has {} units (0–{}); index {index} is past them",
                    st.units.len(),
                    st.units.len().saturating_sub(1)
                ))
            })?
        }
    };
    plan.unit(id).ok_or_else(|| {
        ScaleError::Plan(format!(
            "no unit `{id}` in the plan (units: {})",
            plan.units
                .iter()
                .map(|u| u.id.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })
}

/// Runs (or skips) the selected unit of `plan_path`.
pub fn run_unit(plan_path: &Path, sel: &Select) -> Result<UnitResult, ScaleError> {
    let plan = Plan::read(plan_path)?;
    let u = select(&plan, sel)?;
    let hash = unit_hash(&plan, u)?;
    let done = plan.done_path(&u.id);
    let summary = done.with_extension("summary.json");
    if let Some(d) = read_done(&plan, &u.id) {
        if d.hash == hash && d.status != "failed" && u.outputs.iter().all(|o| o.exists()) {
            return Ok(UnitResult {
                status: "skipped".into(),
                seconds: 0.0,
                ..d
            });
        }
    }
    let units = done.parent().expect("units directory");
    std::fs::create_dir_all(units).map_err(io(units))?;
    let exe = std::env::current_exe().map_err(io(Path::new("/proc/self/exe")))?;
    let t = Instant::now();
    let mut cmd = Command::new(&exe);
    cmd.args(&u.args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // The command dies with this process: an engine that kills a unit (or loses its node)
    // must not leave a second writer running beside the retry.
    // SAFETY: the closure runs in the forked child before exec and calls only prctl, which is
    // async-signal-safe; it touches no memory of the parent.
    unsafe {
        use std::os::unix::process::CommandExt;
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().map_err(io(&exe))?;
    let seconds = t.elapsed().as_secs_f64();
    let code = out.status.code();
    // Ingest's exit 3: the store is written, and damage in the input lost data (its summary says what).
    let ok = code == Some(0) || (u.kind == "ingest" && code == Some(3));
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprint!("{stderr}");
    let mut r = UnitResult {
        unit: u.id.clone(),
        kind: u.kind.clone(),
        status: if ok { "done" } else { "failed" }.into(),
        hash,
        seconds,
        exit_code: code,
        outputs: u.outputs.clone(),
        summary: None,
        error: None,
    };
    if !ok {
        let tail: Vec<&str> = stderr.lines().rev().take(8).collect();
        r.error = Some(tail.into_iter().rev().collect::<Vec<_>>().join("\n"));
        return Ok(r);
    }
    write_atomic(&summary, &out.stdout)?;
    r.summary = Some(summary);
    let json = serde_json::to_vec_pretty(&r).expect("unit json");
    write_atomic(&done, &json)?;
    Ok(r)
}

/// Writes through a temporary file renamed into place.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ScaleError> {
    let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}
