//! The writer lock beside an output: `<parent>/.<name>.lock`, held with `flock` for a run's
//! whole life, so a second run that would write the same output fails in milliseconds (before
//! any work) and names the first.
//!
//! The file holds one line naming its holder (pid, host, command, start time). It is unlinked
//! before it is unlocked; an acquirer checks, after locking, that the path still names the file
//! it locked (another run may have unlinked it in between) and retries if not.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use super::OutputError;

/// An exclusive lock on one output name in one directory; released on drop.
#[derive(Debug)]
pub struct WriterLock {
    file: Option<File>,
    path: PathBuf,
}

/// Who holds a lock, as its file says.
pub fn holder_text(path: &Path) -> String {
    match std::fs::read_to_string(path) {
        Ok(s) if !s.trim().is_empty() => s.trim().to_string(),
        _ => "a run that is just starting".into(),
    }
}

/// The lock file that guards `name` in `parent`.
pub fn lock_path(parent: &Path, name: &str) -> PathBuf {
    parent.join(format!(".{name}.lock"))
}

/// This process as a lock's holder line.
fn holder_line(command: &str) -> String {
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    format!(
        "ugvdata {command} (pid {} on host {}, started at unix time {started})\n",
        std::process::id(),
        hostname()
    )
}

/// The machine's host name, or `unknown`.
pub fn hostname() -> String {
    #[cfg(unix)]
    {
        let mut buf = [0u8; 256];
        // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it
        // (the last byte is never written below, so the string always ends).
        let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len() - 1) };
        if rc == 0 {
            let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
            return String::from_utf8_lossy(&buf[..end]).into_owned();
        }
    }
    "unknown".into()
}

enum Try {
    Locked(File),
    Busy,
}

#[cfg(unix)]
fn try_flock(file: &File) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a descriptor this function borrows; no memory is passed.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

#[cfg(not(unix))]
fn try_flock(_file: &File) -> std::io::Result<bool> {
    Ok(true)
}

#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_file: &File, path: &Path) -> bool {
    path.exists()
}

fn try_once(path: &Path) -> std::io::Result<Try> {
    loop {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)?;
        if !try_flock(&file)? {
            return Ok(Try::Busy);
        }
        if same_file(&file, path) {
            return Ok(Try::Locked(file));
        }
        // The holder unlinked it between our open and our lock: that file is dead, retry.
    }
}

/// Whether a lock file is empty (just created, or its writer died before writing) or holds a
/// holder line of ours: a file of the same name the user made is never truncated or unlinked.
fn is_ours(mut file: &File) -> bool {
    let mut head = [0u8; 8];
    let n = file.read(&mut head).unwrap_or(0);
    let _ = file.rewind();
    n == 0 || head[..n] == b"ugvdata "[..n]
}

impl WriterLock {
    /// Takes the lock for `name` in `parent`, or says who holds it.
    pub fn acquire(parent: &Path, name: &str, command: &str) -> Result<Self, OutputError> {
        let path = lock_path(parent, name);
        let io = |source| OutputError::Io {
            path: path.clone(),
            source,
        };
        match try_once(&path).map_err(io)? {
            Try::Busy => Err(OutputError::Busy {
                path: parent.join(name),
                holder: holder_text(&path),
            }),
            Try::Locked(mut file) => {
                if !is_ours(&file) {
                    return Err(io(std::io::Error::other(
                        "ugvdata keeps this output's writer lock at this name, and the file \
                         there holds something ugvdata did not write; nothing was changed — \
                         move it away or choose another --out",
                    )));
                }
                file.set_len(0).map_err(io)?;
                file.rewind().map_err(io)?;
                file.write_all(holder_line(command).as_bytes())
                    .map_err(io)?;
                Ok(Self {
                    file: Some(file),
                    path,
                })
            }
        }
    }

    /// Takes the lock only if nobody holds it (for sweeping another name's temps).
    pub fn try_acquire(parent: &Path, name: &str) -> Option<Self> {
        let path = lock_path(parent, name);
        match try_once(&path) {
            Ok(Try::Locked(file)) if is_ours(&file) => Some(Self {
                file: Some(file),
                path,
            }),
            _ => None,
        }
    }

    /// The lock file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What the lock file says (for tests and messages).
    pub fn text(&mut self) -> String {
        let mut s = String::new();
        if let Some(f) = self.file.as_mut() {
            let _ = f.rewind();
            let _ = f.read_to_string(&mut s);
        }
        s
    }
}

impl Drop for WriterLock {
    fn drop(&mut self) {
        // Unlink first, then unlock (closing the file): an acquirer that opened the old path
        // sees, once it holds the lock, that the path no longer names its file.
        let _ = std::fs::remove_file(&self.path);
        self.file.take();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regression_a_users_file_at_the_lock_name_is_never_truncated_or_removed() {
        let d = tempfile::tempdir().unwrap();
        let mine = lock_path(d.path(), "drive");
        std::fs::write(&mine, "my notes").unwrap();
        let e = WriterLock::acquire(d.path(), "drive", "ingest").unwrap_err();
        assert!(e.to_string().contains("did not write"), "{e}");
        assert!(WriterLock::try_acquire(d.path(), "drive").is_none());
        assert_eq!(std::fs::read_to_string(&mine).unwrap(), "my notes");
        // A dead run's lock (its holder line) is taken over as before.
        std::fs::write(
            &mine,
            "ugvdata ingest (pid 1 on host x, started at unix time 0)\n",
        )
        .unwrap();
        drop(WriterLock::acquire(d.path(), "drive", "ingest").unwrap());
        assert!(!mine.exists());
    }

    #[test]
    fn a_second_acquire_is_busy_and_names_the_holder() {
        let d = tempfile::tempdir().unwrap();
        let mut a = WriterLock::acquire(d.path(), "out", "ingest").unwrap();
        assert!(a.text().contains(&format!("pid {}", std::process::id())));
        // flock locks belong to the open file description: a second open in this process
        // conflicts just as another process would.
        match WriterLock::acquire(d.path(), "out", "build-dataset") {
            Err(OutputError::Busy { holder, .. }) => {
                assert!(holder.contains("ugvdata ingest"), "{holder}");
            }
            other => panic!("expected Busy, got {other:?}"),
        }
        assert!(WriterLock::try_acquire(d.path(), "out").is_none());
        drop(a);
        assert!(
            !lock_path(d.path(), "out").exists(),
            "released locks are unlinked"
        );
        let b = WriterLock::acquire(d.path(), "out", "ingest").unwrap();
        assert!(b.path().exists());
    }

    #[test]
    fn other_names_do_not_conflict() {
        let d = tempfile::tempdir().unwrap();
        let _a = WriterLock::acquire(d.path(), "a", "ingest").unwrap();
        let _b = WriterLock::acquire(d.path(), "b", "ingest").unwrap();
    }
}
