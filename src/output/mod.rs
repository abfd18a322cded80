//! Output directories that appear only when complete, that no two runs write at once, and
//! that `--force` replaces only when they are an earlier output of the same command.
//!
//! Every command that writes a directory goes through [`Staging`]:
//! 1. [`Staging::begin`] refuses an `--out` that is a file or a symbolic link, takes the writer
//!    lock beside it (`lock.rs`: a second run fails at once, naming the first), sweeps stale
//!    staging directories beside it (`sweep.rs`), checks that an existing `--out` may be
//!    replaced (`--force`, recognised by its manifest, holding none of the inputs), and
//!    creates `.<name>.tmp-<pid>` marked incomplete and registered for removal on SIGINT/SIGTERM
//!    (`cleanup.rs`).
//! 2. The stage writes into [`Staging::dir`].
//! 3. [`Staging::publish`] renames it into place atomically (`rename.rs`): into an empty name
//!    with `RENAME_NOREPLACE` (a run that lost a race learns it lost), or swapped with the old
//!    output with `RENAME_EXCHANGE` (readers see the old or the new, never neither).
//!    Dropping an unpublished `Staging` removes its directory.

pub mod cleanup;
pub mod figure;
pub mod lock;
pub mod rename;
pub mod sweep;

use std::path::{Path, PathBuf};

use lock::WriterLock;

/// What can stop a command from writing its output.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The output exists and `--force` was not given.
    #[error("{}: already exists (use --force to replace it)", .0.display())]
    Exists(PathBuf),
    /// `--out` names something that is not a directory.
    #[error("{}: is {what}, not a directory; `ugvdata {command}` writes a directory there — nothing was changed; choose another --out", path.display())]
    NotADirectory {
        /// The `--out` path.
        path: PathBuf,
        /// What it is ("a file", "a symbolic link").
        what: &'static str,
        /// The command.
        command: &'static str,
    },
    /// `--force` on a directory that is not an earlier output of this command.
    #[error("{}: not replaced: --force replaces only an earlier `ugvdata {command}` output, and this directory is not one ({why}); nothing was changed — move it away yourself or choose another --out", path.display())]
    NotOurs {
        /// The `--out` path.
        path: PathBuf,
        /// The command.
        command: &'static str,
        /// What was missing.
        why: String,
    },
    /// `--force` on a directory that holds one of the command's inputs.
    #[error("{}: not replaced: it holds the input {}, which --force would delete; nothing was changed — choose another --out", path.display(), input.display())]
    HoldsInput {
        /// The `--out` path.
        path: PathBuf,
        /// The input inside it.
        input: PathBuf,
    },
    /// Another run holds the writer lock of this output.
    #[error("{}: another run is writing it: {holder}; wait for it to finish or choose another --out", path.display())]
    Busy {
        /// The `--out` path.
        path: PathBuf,
        /// The lock file's holder line.
        holder: String,
    },
    /// Another writer published the output while this run worked.
    #[error("{}: appeared while this run was working (written by another program or run); this run's output was discarded and the existing one left as it was", .0.display())]
    Taken(PathBuf),
    /// File system trouble.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A command's output kind: how an earlier output of it is recognised.
#[derive(Debug, Clone, Copy)]
pub struct OutputKind {
    /// The command, for messages and the lock file (`ingest`).
    pub command: &'static str,
    /// The manifest at the top of a finished output (`drive.json`).
    pub manifest: &'static str,
    /// Whether a parsed manifest is this command's.
    pub recognise: fn(&serde_json::Value) -> bool,
}

impl OutputKind {
    /// Why `dir` is not an earlier output of this kind, or `None` if it is one.
    pub fn not_ours(&self, dir: &Path) -> Option<String> {
        let p = dir.join(self.manifest);
        let text = match std::fs::read(&p) {
            Ok(t) => t,
            Err(_) => return Some(format!("it has no {}", self.manifest)),
        };
        match serde_json::from_slice::<serde_json::Value>(&text) {
            Ok(v) if (self.recognise)(&v) => None,
            Ok(_) => Some(format!(
                "its {} is not one `ugvdata {}` writes",
                self.manifest, self.command
            )),
            Err(e) => Some(format!("its {} is not valid JSON: {e}", self.manifest)),
        }
    }
}

/// What `--out` is before a run.
fn classify(out: &Path) -> Result<bool, &'static str> {
    match std::fs::symlink_metadata(out) {
        Err(_) => Ok(false),
        Ok(m) if m.file_type().is_symlink() => Err("a symbolic link"),
        Ok(m) if m.is_dir() => Ok(true),
        Ok(_) => Err("a file"),
    }
}

/// The input inside `dir`, if any (paths compared after resolving links and `..`).
fn input_inside(dir: &Path, inputs: &[PathBuf]) -> Option<PathBuf> {
    let dir = dir.canonicalize().ok()?;
    inputs
        .iter()
        .find(|i| i.canonicalize().is_ok_and(|c| c.starts_with(&dir)))
        .cloned()
}

/// A staging directory being written; see the module docs.
#[derive(Debug)]
pub struct Staging {
    out: PathBuf,
    tmp: PathBuf,
    kind: OutputKind,
    replace: bool,
    key: u64,
    published: bool,
    lock: Option<WriterLock>,
    swept: Vec<String>,
}

impl Staging {
    /// Locks `out`, checks it may be written, and creates the staging directory.
    ///
    /// `inputs` are every file or directory the command reads: `--force` never replaces a
    /// directory that holds one.
    pub fn begin(
        out: &Path,
        kind: OutputKind,
        force: bool,
        inputs: &[PathBuf],
    ) -> Result<Self, OutputError> {
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| n != "." && n != "..")
            .ok_or_else(|| OutputError::NotOurs {
                path: out.to_path_buf(),
                command: kind.command,
                why: "it names no directory of its own; give a new directory's name".into(),
            })?;
        let parent = out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_path_buf();
        // Before anything is created: a file or link at --out is the user's.
        classify(out).map_err(|what| OutputError::NotADirectory {
            path: out.to_path_buf(),
            what,
            command: kind.command,
        })?;
        std::fs::create_dir_all(&parent).map_err(io(&parent))?;
        let lock = WriterLock::acquire(&parent, &name, kind.command)?;
        let swept = sweep::sweep(&parent, &name);
        let exists = classify(out).map_err(|what| OutputError::NotADirectory {
            path: out.to_path_buf(),
            what,
            command: kind.command,
        })?;
        if exists {
            if !force {
                return Err(OutputError::Exists(out.to_path_buf()));
            }
            if let Some(input) = input_inside(out, inputs) {
                return Err(OutputError::HoldsInput {
                    path: out.to_path_buf(),
                    input,
                });
            }
            if let Some(why) = kind.not_ours(out) {
                return Err(OutputError::NotOurs {
                    path: out.to_path_buf(),
                    command: kind.command,
                    why,
                });
            }
        }
        // The sweep above removed every marked staging directory of this name (we hold its
        // lock), a dead run's with our pid included; anything still at our staging name has
        // no marker, so it is not provably ours and `create_dir` below refuses it.
        let tmp = parent.join(sweep::staging_name(&name));
        // Created before `Staging` exists: its Drop removes `tmp`, which must only ever be a
        // directory this run made.
        std::fs::create_dir(&tmp).map_err(io(&tmp))?;
        let key = cleanup::register(tmp.clone(), lock.path().to_path_buf());
        let mut s = Self {
            out: out.to_path_buf(),
            tmp,
            kind,
            replace: exists,
            key,
            published: false,
            lock: Some(lock),
            swept,
        };
        s.write_marker(&s.tmp.clone())?;
        Ok(s)
    }

    fn write_marker(&mut self, dir: &Path) -> Result<(), OutputError> {
        let p = dir.join(sweep::MARKER);
        let text = format!(
            "partial output of `ugvdata {}` for {} (pid {}); removed by the next run beside it\n",
            self.kind.command,
            self.out.display(),
            std::process::id()
        );
        std::fs::write(&p, text).map_err(io(&p))
    }

    /// The directory to write into.
    pub fn dir(&self) -> &Path {
        &self.tmp
    }

    /// Stale staging directories this run removed (names in the parent directory).
    pub fn swept(&self) -> &[String] {
        &self.swept
    }

    /// Leaves the staging directory for inspection (it is swept by the next run beside it,
    /// as a crashed run's would be) and releases the lock.
    pub fn keep(mut self) {
        self.published = true;
        if !self.tmp.join(sweep::MARKER).exists() {
            let tmp = self.tmp.clone();
            let _ = self.write_marker(&tmp);
        }
    }

    /// Moves the finished directory into place; see the module docs.
    pub fn publish(mut self) -> Result<(), OutputError> {
        let marker = self.tmp.join(sweep::MARKER);
        std::fs::remove_file(&marker).map_err(io(&marker))?;
        let (tmp, out) = (self.tmp.clone(), self.out.clone());
        let swapped = cleanup::critical(|| -> Result<bool, OutputError> {
            if self.replace {
                match rename::exchange(&tmp, &out).map_err(io(&out))? {
                    rename::Outcome::Done => return Ok(true),
                    // Gone since we looked: publish into the empty name below.
                    rename::Outcome::Conflict => {}
                    rename::Outcome::Unsupported => {
                        // Without an atomic swap: the old output moves aside under the
                        // writer lock; a reader may find the name missing for a moment.
                        let old = out.with_file_name(format!(
                            ".{}.old-{}",
                            out.file_name().unwrap_or_default().to_string_lossy(),
                            std::process::id()
                        ));
                        std::fs::rename(&out, &old).map_err(io(&out))?;
                        std::fs::rename(&tmp, &out).map_err(io(&out))?;
                        std::fs::rename(&old, &tmp).map_err(io(&tmp))?;
                        return Ok(true);
                    }
                }
            }
            match rename::no_replace(&tmp, &out).map_err(io(&out))? {
                rename::Outcome::Done => Ok(false),
                rename::Outcome::Conflict => Err(OutputError::Taken(out.clone())),
                rename::Outcome::Unsupported => {
                    // Check-then-rename: exclusive among ugvdata runs (they hold the lock),
                    // not against other programs.
                    if std::fs::symlink_metadata(&out).is_ok() {
                        return Err(OutputError::Taken(out.clone()));
                    }
                    std::fs::rename(&tmp, &out).map_err(io(&out))?;
                    Ok(false)
                }
            }
        });
        // On error, Drop removes the staging directory.
        let swapped = swapped?;
        self.published = true;
        if swapped {
            // The old output now sits at the staging name: mark it, then remove it.
            let tmp = self.tmp.clone();
            let _ = self.write_marker(&tmp);
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        cleanup::unregister(self.key);
        self.lock.take();
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.published {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
        cleanup::unregister(self.key);
        self.lock.take();
    }
}

/// Takes the writer lock of a directory a command fills in place (the demo's output), so a
/// second run into it fails at once.
pub fn lock_dir(dir: &Path, command: &'static str) -> Result<WriterLock, OutputError> {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    WriterLock::acquire(parent, &name, command)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kind() -> OutputKind {
        OutputKind {
            command: "ingest",
            manifest: "drive.json",
            recognise: |v| v["schema"] == "ugvdata/drive/1",
        }
    }

    fn finished(dir: &Path) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join("drive.json"), r#"{"schema":"ugvdata/drive/1"}"#).unwrap();
    }

    #[test]
    fn publishes_into_an_empty_name() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("a/b/drive");
        let s = Staging::begin(&out, kind(), false, &[]).unwrap();
        assert!(s.dir().join(sweep::MARKER).exists());
        std::fs::write(s.dir().join("x"), "1").unwrap();
        s.publish().unwrap();
        assert_eq!(std::fs::read_to_string(out.join("x")).unwrap(), "1");
        assert!(!out.join(sweep::MARKER).exists());
        let names: Vec<_> = std::fs::read_dir(d.path().join("a/b"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec!["drive"], "no lock, temp or old directory left");
    }

    #[test]
    fn a_dropped_staging_leaves_nothing() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("drive");
        let s = Staging::begin(&out, kind(), false, &[]).unwrap();
        std::fs::write(s.dir().join("x"), "1").unwrap();
        drop(s);
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
    }

    #[test]
    fn force_replaces_an_earlier_output_atomically() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("drive");
        finished(&out);
        std::fs::write(out.join("old"), "").unwrap();
        assert!(matches!(
            Staging::begin(&out, kind(), false, &[]),
            Err(OutputError::Exists(_))
        ));
        let s = Staging::begin(&out, kind(), true, &[]).unwrap();
        finished(s.dir());
        s.publish().unwrap();
        assert!(out.join("drive.json").exists() && !out.join("old").exists());
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
    }

    #[test]
    fn force_refuses_what_is_not_an_earlier_output() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("mine");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("thesis.tex"), "years of work").unwrap();
        let e = Staging::begin(&out, kind(), true, &[]).unwrap_err();
        assert!(matches!(e, OutputError::NotOurs { .. }), "{e}");
        assert!(e.to_string().contains("has no drive.json"), "{e}");
        std::fs::write(out.join("drive.json"), r#"{"schema":"ugvdata/dataset/1"}"#).unwrap();
        let e = Staging::begin(&out, kind(), true, &[]).unwrap_err();
        assert!(
            e.to_string().contains("is not one `ugvdata ingest` writes"),
            "{e}"
        );
        assert_eq!(
            std::fs::read_to_string(out.join("thesis.tex")).unwrap(),
            "years of work"
        );
        assert_eq!(
            std::fs::read_dir(d.path()).unwrap().count(),
            1,
            "no temp left"
        );
    }

    #[test]
    fn force_refuses_a_directory_holding_an_input() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("drive");
        finished(&out);
        std::fs::write(out.join("some.bag"), "bag").unwrap();
        let inputs = [d.path().join("drive/../drive/some.bag")];
        let e = Staging::begin(&out, kind(), true, &inputs).unwrap_err();
        assert!(matches!(e, OutputError::HoldsInput { .. }), "{e}");
        assert!(out.join("some.bag").exists());
    }

    #[test]
    fn a_file_or_link_at_out_is_refused_before_anything_is_written() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("notes.txt");
        std::fs::write(&f, "mine").unwrap();
        for force in [false, true] {
            let e = Staging::begin(&f, kind(), force, &[]).unwrap_err();
            assert!(matches!(e, OutputError::NotADirectory { .. }), "{e}");
        }
        #[cfg(unix)]
        {
            let real = d.path().join("real");
            finished(&real);
            let link = d.path().join("link");
            std::os::unix::fs::symlink(&real, &link).unwrap();
            let e = Staging::begin(&link, kind(), true, &[]).unwrap_err();
            assert!(e.to_string().contains("symbolic link"), "{e}");
        }
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "mine");
        let mut names: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    }

    #[test]
    fn a_second_writer_fails_at_once_naming_the_first() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("drive");
        let first = Staging::begin(&out, kind(), false, &[]).unwrap();
        let e = Staging::begin(&out, kind(), false, &[]).unwrap_err();
        assert!(
            e.to_string()
                .contains(&format!("ugvdata ingest (pid {}", std::process::id())),
            "{e}"
        );
        first.publish().unwrap();
    }

    #[test]
    fn a_name_taken_meanwhile_is_not_overwritten() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("drive");
        let s = Staging::begin(&out, kind(), false, &[]).unwrap();
        // Another program (not holding the lock) creates the name.
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("theirs"), "").unwrap();
        let e = s.publish().unwrap_err();
        assert!(matches!(e, OutputError::Taken(_)), "{e}");
        assert!(out.join("theirs").exists());
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
    }

    #[test]
    fn regression_an_unmarked_directory_at_the_staging_name_is_never_deleted() {
        // `begin` once removed whatever sat at `.NAME.tmp-PID`, marker or not.
        let d = tempfile::tempdir().unwrap();
        let theirs = d.path().join(sweep::staging_name("drive"));
        std::fs::create_dir(&theirs).unwrap();
        std::fs::write(theirs.join("notes"), "mine").unwrap();
        let e = Staging::begin(&d.path().join("drive"), kind(), false, &[]).unwrap_err();
        assert!(matches!(e, OutputError::Io { .. }), "{e}");
        assert_eq!(
            std::fs::read_to_string(theirs.join("notes")).unwrap(),
            "mine"
        );
        // Marked (a dead run of ours with the same pid): swept and replaced.
        std::fs::write(theirs.join(sweep::MARKER), "").unwrap();
        let s = Staging::begin(&d.path().join("drive"), kind(), false, &[]).unwrap();
        assert!(!s.dir().join("notes").exists());
    }

    #[test]
    fn stale_staging_of_a_dead_run_is_swept() {
        let d = tempfile::tempdir().unwrap();
        let stale = d.path().join(".other.tmp-999999");
        std::fs::create_dir(&stale).unwrap();
        std::fs::write(stale.join(sweep::MARKER), "").unwrap();
        let s = Staging::begin(&d.path().join("drive"), kind(), false, &[]).unwrap();
        assert_eq!(s.swept(), [".other.tmp-999999"]);
        assert!(!stale.exists());
    }
}
