//! `ugvdata classify`: the scene classifier over drives' camera frames, written as the
//! predictions CSV `evaluate-odometry --predictions` reads (`time_s,class,confidence,drive`).

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::models::{self, Model, ModelError, Task};
use crate::shared::scene::{classify_drive, SceneError};
use crate::shared::DriveSpec;
use crate::store::reader::{Drive, StoreError};

/// The CSV's second line starts with this: how a later run knows the file is its own.
pub const MARK: &str = "# written by ugvdata classify";

/// What can stop a classification.
#[derive(Debug, thiserror::Error)]
pub enum ClassifyError {
    /// The model cannot be used.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A drive cannot be classified.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// A drive store cannot be opened.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The arguments cannot be used.
    #[error("{0}")]
    Config(String),
    /// The CSV cannot be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// A classification run.
#[derive(Debug, Clone)]
pub struct Request {
    /// The scene model (ONNX with a scene contract).
    pub model: PathBuf,
    /// Class names the pipeline expects (checked against the model's), if a pipeline is given.
    pub classes: Option<Vec<String>>,
    /// Drive stores.
    pub drives: Vec<DriveSpec>,
    /// The CSV to write.
    pub out: PathBuf,
    /// At most one frame per this many seconds (the study classifies at 15 Hz).
    pub every_s: f64,
    /// Replace an earlier CSV of this command.
    pub force: bool,
    /// Show progress (frames of the drive being classified).
    pub progress: bool,
}

/// The `--json` summary.
#[derive(Debug, Serialize)]
pub struct Outcome {
    /// The CSV written.
    pub out: String,
    /// Frames classified per drive.
    pub frames: Vec<(String, usize)>,
    /// Frames per class, over all drives.
    pub per_class: Vec<(String, usize)>,
}

/// The drive name predictions are matched by (the store directory's name).
pub fn drive_name(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "drive".into())
}

/// Refuses an existing `out` that is not an earlier output of this command, or any without
/// `force`.
fn check_out(out: &Path, force: bool) -> Result<(), ClassifyError> {
    let Ok(text) = std::fs::read_to_string(out) else {
        if out.exists() {
            return Err(ClassifyError::Config(format!(
                "{}: exists and is not a predictions CSV this command wrote; not overwritten",
                out.display()
            )));
        }
        return Ok(());
    };
    let ours = text.lines().nth(1).is_some_and(|l| l.starts_with(MARK));
    match (ours, force) {
        (true, true) => Ok(()),
        (true, false) => Err(ClassifyError::Config(format!(
            "{}: exists (an earlier `ugvdata classify`); pass --force to replace it",
            out.display()
        ))),
        (false, _) => Err(ClassifyError::Config(format!(
            "{}: exists and is not a predictions CSV this command wrote; not overwritten",
            out.display()
        ))),
    }
}

/// Classifies every drive and writes the CSV (through a temporary renamed into place).
pub fn run(req: &Request) -> Result<Outcome, ClassifyError> {
    if !(req.every_s >= 0.0 && req.every_s.is_finite()) {
        return Err(ClassifyError::Config(format!(
            "--every {} is not a number of seconds ≥ 0",
            req.every_s
        )));
    }
    check_out(&req.out, req.force)?;
    let model = models::load(&req.model, Task::Scene)?;
    let classes = model.contract().classes.clone().unwrap_or_default();
    if let Some(want) = &req.classes {
        if *want != classes {
            return Err(ClassifyError::Config(format!(
                "{}: the model's classes are [{}], the pipeline's [{}]",
                req.model.display(),
                classes.join(", "),
                want.join(", ")
            )));
        }
    }
    let (sha, _) = crate::hash::sha256_file(&req.model)
        .map(|(b, s)| (s, b))
        .map_err(|source| ClassifyError::Io {
            path: req.model.clone(),
            source,
        })?;
    let mut text = String::from("time_s,class,confidence,drive\n");
    text += &format!(
        "{MARK} {}: model {} (sha256 {sha}), at most one frame per {} s\n",
        env!("CARGO_PKG_VERSION"),
        req.model.display(),
        req.every_s
    );
    let mut frames = Vec::new();
    let mut counts = vec![0usize; classes.len()];
    for spec in &req.drives {
        let drive = Drive::open(&spec.dir)?;
        let name = drive_name(&spec.dir);
        let bar =
            crate::shared::progress_bar(req.progress, 0, &format!("classify {name}"), "frames");
        let preds = classify_drive(&drive, &model, req.every_s, &|n, of| {
            bar.set_length(of as u64);
            bar.set_position(n as u64);
        })?;
        bar.finish_and_clear();
        for p in &preds {
            counts[p.class] += 1;
            text += &format!(
                "{}.{:09},{},{:.6},{name}\n",
                p.time_ns.div_euclid(1_000_000_000),
                p.time_ns.rem_euclid(1_000_000_000),
                classes[p.class],
                p.confidence
            );
        }
        frames.push((name, preds.len()));
    }
    write_atomically(&req.out, text.as_bytes())?;
    Ok(Outcome {
        out: req.out.display().to_string(),
        frames,
        per_class: classes.into_iter().zip(counts).collect(),
    })
}

fn write_atomically(out: &Path, bytes: &[u8]) -> Result<(), ClassifyError> {
    let io = |source| ClassifyError::Io {
        path: out.to_path_buf(),
        source,
    };
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = out.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(io)?;
    let r = f
        .write_all(bytes)
        .and_then(|_| f.sync_all())
        .and_then(|_| std::fs::rename(&tmp, out));
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r.map_err(io)
}
