//! Partial outputs removed when the run is interrupted: every staging directory in progress
//! is registered here, and SIGINT/SIGTERM remove them (and their writer locks) before the
//! process exits with 130/143. SIGKILL cannot be caught: what it leaves is hidden, marked
//! incomplete, and swept by the next run that writes beside it (`sweep.rs`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};

/// A partial output to remove on interruption.
struct Active {
    id: u64,
    tmp: PathBuf,
    lock: PathBuf,
}

static ACTIVE: Mutex<Vec<Active>> = Mutex::new(Vec::new());
static NEXT: AtomicU64 = AtomicU64::new(1);

fn active() -> MutexGuard<'static, Vec<Active>> {
    ACTIVE.lock().unwrap_or_else(|p| p.into_inner())
}

/// Registers a staging directory and its lock file; returns the key to unregister it.
pub fn register(tmp: PathBuf, lock: PathBuf) -> u64 {
    let id = NEXT.fetch_add(1, Ordering::Relaxed);
    active().push(Active { id, tmp, lock });
    id
}

/// Runs `f` with interruption held off: a signal arriving meanwhile is handled after `f`
/// returns, so a publish either happens whole or its staging directory is removed.
pub fn critical<T>(f: impl FnOnce() -> T) -> T {
    let _guard = active();
    f()
}

/// Forgets a registration (after the caller removed or published the directory).
pub fn unregister(id: u64) {
    active().retain(|a| a.id != id);
}

/// Removes every registered partial output; called from the signal thread.
fn remove_all() -> Vec<PathBuf> {
    let mut guard = active();
    let mut removed = Vec::new();
    for a in guard.drain(..) {
        // Worker threads may still be creating files in it: retry until it is gone.
        for _ in 0..50 {
            match std::fs::remove_dir_all(&a.tmp) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    std::thread::sleep(std::time::Duration::from_millis(10))
                }
                _ => break,
            }
        }
        let _ = std::fs::remove_file(&a.lock);
        removed.push(a.tmp);
    }
    // Keep the registry locked: no publish may start between here and exit.
    std::mem::forget(guard);
    removed
}

/// Installs the SIGINT/SIGTERM handler (once, at start-up).
pub fn install() {
    #[cfg(unix)]
    {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
            return;
        };
        std::thread::Builder::new()
            .name("ugvdata-signals".into())
            .spawn(move || {
                if let Some(sig) = signals.forever().next() {
                    let removed = remove_all();
                    let name = if sig == SIGINT {
                        "interrupted"
                    } else {
                        "terminated"
                    };
                    for p in &removed {
                        eprintln!("{name}: removed the partial output {}", p.display());
                    }
                    if removed.is_empty() {
                        eprintln!("{name}");
                    }
                    std::process::exit(128 + sig);
                }
            })
            .ok();
    }
}
