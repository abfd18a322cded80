//! Output directories that appear only when complete: build beside, then rename.

use std::path::{Path, PathBuf};

/// `<parent>/.<name>.<tag>-<pid>`: a sibling, so the final rename stays on one file system.
pub fn temp_sibling(out: &Path, tag: &str) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "drive".into());
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    parent.join(format!(".{name}.{tag}-{}", std::process::id()))
}

/// Moves a finished temp directory into place, replacing an old one only after the new one
/// is complete.
pub fn publish(tmp: &Path, out: &Path) -> Result<(), (PathBuf, std::io::Error)> {
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| (parent.to_path_buf(), e))?;
    }
    if out.exists() {
        let old = temp_sibling(out, "old");
        std::fs::rename(out, &old).map_err(|e| (out.to_path_buf(), e))?;
        std::fs::rename(tmp, out).map_err(|e| (out.to_path_buf(), e))?;
        std::fs::remove_dir_all(&old).map_err(|e| (old.clone(), e))?;
    } else {
        std::fs::rename(tmp, out).map_err(|e| (out.to_path_buf(), e))?;
    }
    Ok(())
}
