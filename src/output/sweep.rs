//! Stale staging directories: `.<name>.tmp-<pid>` siblings left by runs that were killed
//! (SIGKILL, power loss) are removed by the next run that writes into the same directory.
//!
//! A directory is swept only when all three hold: its name has the staging pattern, it holds
//! the marker file this module's writer puts in every staging directory (so nothing a user
//! made is touched), and the writer lock of its output name can be taken (so its run is gone:
//! a live run holds that lock from before it creates the directory until after it is
//! published or removed).

use std::path::Path;

use super::lock::WriterLock;

/// The marker inside every staging directory; removed just before publishing.
pub const MARKER: &str = ".ugvdata-incomplete";

/// `.<name>.tmp-<pid>` → `name`.
pub fn staged_name(file_name: &str) -> Option<&str> {
    let rest = file_name.strip_prefix('.')?;
    let (name, pid) = rest.rsplit_once(".tmp-")?;
    (!name.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())).then_some(name)
}

/// The staging directory name for `name` in this process.
pub fn staging_name(name: &str) -> String {
    format!(".{name}.tmp-{}", std::process::id())
}

/// Removes stale staging directories in `parent`; `held` is the output name whose lock the
/// caller already holds. Returns what was removed.
pub fn sweep(parent: &Path, held: &str) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for e in entries.flatten() {
        let file_name = e.file_name();
        let Some(file_name) = file_name.to_str() else {
            continue;
        };
        let Some(name) = staged_name(file_name) else {
            continue;
        };
        let dir = e.path();
        // symlink_metadata: never follow a link out of this directory.
        let is_dir = std::fs::symlink_metadata(&dir).is_ok_and(|m| m.is_dir());
        if !is_dir || !dir.join(MARKER).is_file() {
            continue;
        }
        let _other = if name == held {
            None
        } else {
            match WriterLock::try_acquire(parent, name) {
                Some(l) => Some(l),
                None => continue, // its run is alive
            }
        };
        if std::fs::remove_dir_all(&dir).is_ok() {
            removed.push(file_name.to_string());
        }
    }
    removed.sort();
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn staged_names_parse() {
        assert_eq!(staged_name(".drive.tmp-123"), Some("drive"));
        assert_eq!(staged_name(".a.b.tmp-7"), Some("a.b"));
        assert_eq!(staged_name(".drive.tmp-"), None);
        assert_eq!(staged_name(".drive.tmp-12x"), None);
        assert_eq!(staged_name("drive.tmp-12"), None);
        assert_eq!(staged_name("..tmp-12"), None);
    }

    #[test]
    fn sweeps_only_marked_dirs_of_dead_runs() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        let mk = |n: &str, marker: bool| {
            std::fs::create_dir(p.join(n)).unwrap();
            std::fs::write(p.join(n).join("data"), "x").unwrap();
            if marker {
                std::fs::write(p.join(n).join(MARKER), "").unwrap();
            }
        };
        mk(".a.tmp-1", true); // dead run of another name: swept
        mk(".b.tmp-2", true); // live run (lock held below): kept
        mk(".c.tmp-3", false); // no marker (a user's directory): kept
        mk(".mine.tmp-4", true); // the caller's own name: swept
        mk("plain", true);
        let _live = WriterLock::acquire(p, "b", "ingest").unwrap();
        let removed = sweep(p, "mine");
        assert_eq!(removed, vec![".a.tmp-1", ".mine.tmp-4"]);
        assert!(p.join(".b.tmp-2/data").exists());
        assert!(p.join(".c.tmp-3/data").exists());
        assert!(p.join("plain/data").exists());
        assert!(
            !p.join(".a.lock").exists(),
            "the sweep's own lock is released"
        );
    }
}
