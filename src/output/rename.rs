//! Atomic renames: `renameat2(RENAME_NOREPLACE)` to publish into an empty name and
//! `RENAME_EXCHANGE` to swap a new output with the old one, so no moment exists where the
//! output is missing or half there. File systems without them (NFS, some FUSE) answer
//! `EINVAL`; callers then fall back to plain renames under the writer lock (docs/formats.md,
//! "Outputs").

use std::path::Path;

/// What an atomic rename can report.
#[derive(Debug)]
pub enum Outcome {
    /// Done.
    Done,
    /// The destination exists (NOREPLACE) or is missing (EXCHANGE).
    Conflict,
    /// The file system (or kernel) cannot do it atomically.
    Unsupported,
}

#[cfg(target_os = "linux")]
fn renameat2(from: &Path, to: &Path, flags: libc::c_uint) -> std::io::Result<Outcome> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        CString::new(p.as_os_str().as_bytes())
            .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "NUL in path"))
    };
    let (a, b) = (c(from)?, c(to)?);
    // SAFETY: both pointers are NUL-terminated strings that outlive the call. The raw
    // syscall avoids needing glibc ≥ 2.28's wrapper.
    let rc = unsafe {
        libc::syscall(
            libc::SYS_renameat2,
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            flags,
        )
    };
    if rc == 0 {
        return Ok(Outcome::Done);
    }
    let e = std::io::Error::last_os_error();
    match e.raw_os_error() {
        Some(libc::EEXIST) | Some(libc::ENOTEMPTY) if flags == libc::RENAME_NOREPLACE => {
            Ok(Outcome::Conflict)
        }
        Some(libc::ENOENT) if flags == libc::RENAME_EXCHANGE && from.exists() => {
            Ok(Outcome::Conflict)
        }
        Some(libc::EINVAL) | Some(libc::ENOSYS) | Some(libc::EOPNOTSUPP) => {
            Ok(Outcome::Unsupported)
        }
        _ => Err(e),
    }
}

/// Renames `from` to `to` only if `to` does not exist.
pub fn no_replace(from: &Path, to: &Path) -> std::io::Result<Outcome> {
    #[cfg(target_os = "linux")]
    {
        renameat2(from, to, libc::RENAME_NOREPLACE)
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (from, to);
        Ok(Outcome::Unsupported)
    }
}

/// Swaps `a` and `b`, both of which must exist.
pub fn exchange(a: &Path, b: &Path) -> std::io::Result<Outcome> {
    #[cfg(target_os = "linux")]
    {
        renameat2(a, b, libc::RENAME_EXCHANGE)
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (a, b);
        Ok(Outcome::Unsupported)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_replace_refuses_an_existing_destination() {
        let d = tempfile::tempdir().unwrap();
        let (a, b) = (d.path().join("a"), d.path().join("b"));
        std::fs::create_dir(&a).unwrap();
        std::fs::create_dir(&b).unwrap();
        std::fs::write(b.join("keep"), "mine").unwrap();
        match no_replace(&a, &b).unwrap() {
            Outcome::Conflict => {}
            // Only where renameat2 is missing; Linux (CI) has it.
            Outcome::Unsupported if cfg!(not(target_os = "linux")) => {}
            other => panic!("expected a conflict, got {other:?}"),
        }
        assert_eq!(std::fs::read_to_string(b.join("keep")).unwrap(), "mine");
    }

    #[test]
    fn exchange_swaps_two_directories() {
        let d = tempfile::tempdir().unwrap();
        let (a, b) = (d.path().join("a"), d.path().join("b"));
        std::fs::create_dir(&a).unwrap();
        std::fs::create_dir(&b).unwrap();
        std::fs::write(a.join("x"), "new").unwrap();
        std::fs::write(b.join("x"), "old").unwrap();
        let outcome = exchange(&a, &b).unwrap();
        if cfg!(not(target_os = "linux")) && matches!(outcome, Outcome::Unsupported) {
            return;
        }
        assert!(matches!(outcome, Outcome::Done), "{outcome:?}");
        assert_eq!(std::fs::read_to_string(b.join("x")).unwrap(), "new");
        assert_eq!(std::fs::read_to_string(a.join("x")).unwrap(), "old");
    }
}
