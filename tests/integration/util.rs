//! Helpers shared by the integration tests.
//!
//! [`Dir`] is a fresh temporary directory; [`ugv!`] (or [`Cmd`]) runs the binary with args of
//! any `AsRef<OsStr>` type, so paths go in as they are, and checks how it exited:
//!
//! ```ignore
//! let d = Dir::new();
//! let v = ugv!["ingest", fixtures().join("ros1/test2.bag"), "--out", d.join("drive"), "--json"]
//!     .ok() // exit 0, or a panic showing the command, stderr and stdout
//!     .json();
//! let err = ugv!["info", d.join("nope")].code(1).stderr;
//! ```

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// The repository's fixtures folder.
pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// `../shared/realdata`, when it is there.
pub fn shared() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("note: ../shared/realdata is absent; this check is skipped");
        None
    }
}

/// A JSON oracle from fixtures/oracles.
pub fn oracle(name: &str) -> serde_json::Value {
    read_json(fixtures().join("oracles").join(name))
}

/// A JSON file, parsed (the panic names the file).
pub fn read_json(path: impl AsRef<Path>) -> serde_json::Value {
    let p = path.as_ref();
    let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: not JSON: {e}", p.display()))
}

/// A fresh temporary directory, removed (with everything in it) when dropped.
pub struct Dir(tempfile::TempDir);

impl Dir {
    /// Creates an empty directory under the system's temporary directory.
    pub fn new() -> Dir {
        Dir(tempfile::tempdir().unwrap())
    }

    /// The directory's path.
    pub fn path(&self) -> &Path {
        self.0.path()
    }

    /// `rel` inside the directory (nothing is created).
    pub fn join(&self, rel: impl AsRef<Path>) -> PathBuf {
        self.path().join(rel)
    }

    /// Writes `contents` to `rel` (creating parent directories); returns its path.
    pub fn write(&self, rel: impl AsRef<Path>, contents: impl AsRef<[u8]>) -> PathBuf {
        let p = self.join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).unwrap();
        }
        std::fs::write(&p, contents).unwrap();
        p
    }

    /// Creates the directory `rel` (and its parents); returns its path.
    pub fn mkdir(&self, rel: impl AsRef<Path>) -> PathBuf {
        let p = self.join(rel);
        std::fs::create_dir_all(&p).unwrap();
        p
    }

    /// Copies `fixtures/<fixture>` (a file) to `rel`; returns the copy's path.
    pub fn copy_fixture(&self, fixture: &str, rel: impl AsRef<Path>) -> PathBuf {
        let p = self.join(rel);
        std::fs::copy(fixtures().join(fixture), &p).unwrap();
        p
    }

    /// The names directly in the directory, sorted.
    pub fn names(&self) -> Vec<String> {
        names(self.path())
    }
}

/// The names directly in `dir`, sorted.
pub fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// `ugv![arg, ...]`: a [`Cmd`] running the ugvdata binary with these args (each borrowed,
/// anything `AsRef<OsStr>`: `&str`, `String`, `PathBuf`, `&Path`, ...).
macro_rules! ugv {
    ($($arg:expr),* $(,)?) => {
        $crate::util::Cmd::ugvdata()$(.arg(&$arg))*
    };
}
pub(crate) use ugv;

/// A program to run, its args, environment and working directory; ends in a run.
pub struct Cmd(Command);

impl Cmd {
    /// The ugvdata binary this test build made.
    pub fn ugvdata() -> Cmd {
        Cmd::new(env!("CARGO_BIN_EXE_ugvdata"))
    }

    /// Any program (a Python interpreter, `sha256sum`, ...).
    pub fn new(program: impl AsRef<OsStr>) -> Cmd {
        Cmd(Command::new(program))
    }

    /// Appends one arg.
    pub fn arg(mut self, arg: impl AsRef<OsStr>) -> Cmd {
        self.0.arg(arg);
        self
    }

    /// Appends several args.
    pub fn args(mut self, args: impl IntoIterator<Item = impl AsRef<OsStr>>) -> Cmd {
        self.0.args(args);
        self
    }

    /// Sets an environment variable for the run.
    pub fn env(mut self, key: &str, value: impl AsRef<OsStr>) -> Cmd {
        self.0.env(key, value);
        self
    }

    /// Runs in `dir` instead of the test's working directory.
    pub fn current_dir(mut self, dir: impl AsRef<Path>) -> Cmd {
        self.0.current_dir(dir);
        self
    }

    /// Runs to the end; any exit code is fine.
    pub fn run(mut self) -> Out {
        let line = format!("{:?}", self.0);
        let o = self
            .0
            .output()
            .unwrap_or_else(|e| panic!("{line} does not start: {e}"));
        Out::new(line, o)
    }

    /// Runs and asserts exit code 0 (the panic shows the command, stderr and stdout).
    pub fn ok(self) -> Out {
        self.code(0)
    }

    /// Runs and asserts exit code `code` (the panic shows the command, stderr and stdout).
    pub fn code(self, code: i32) -> Out {
        self.run().expect_code(code)
    }

    /// Starts the run in the background with stdout and stderr captured.
    pub fn spawn(mut self) -> Running {
        let line = format!("{:?}", self.0);
        let child = self
            .0
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{line} does not start: {e}"));
        Running { child, line }
    }
}

/// A run started by [`Cmd::spawn`].
pub struct Running {
    /// The process (for its id, signals and `try_wait`).
    pub child: Child,
    line: String,
}

impl Running {
    /// Waits for the end and collects the output.
    pub fn wait(self) -> Out {
        let o = self.child.wait_with_output().unwrap();
        Out::new(self.line, o)
    }

    /// Waits for the end (stdout and stderr discarded) and returns the exit code and the
    /// largest `VmHWM` of the process's own address space, sampled from `/proc` every few
    /// milliseconds. Unlike `ru_maxrss`, which a child spawned from this (large, busy) test
    /// process inherits as a floor, `VmHWM` starts afresh at `exec`; a peak in the last
    /// milliseconds before exit can be missed, which suits memory held to the end.
    #[cfg(target_os = "linux")]
    pub fn wait_sampled_hwm_kib(mut self) -> (i32, u64) {
        drop(self.child.stdout.take());
        drop(self.child.stderr.take());
        let status = format!("/proc/{}/status", self.child.id());
        let mut peak = 0u64;
        loop {
            if let Ok(s) = std::fs::read_to_string(&status) {
                let hwm = s
                    .lines()
                    .find_map(|l| l.strip_prefix("VmHWM:"))
                    .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok());
                peak = peak.max(hwm.unwrap_or(0));
            }
            if let Some(st) = self.child.try_wait().unwrap() {
                return (st.code().unwrap_or(-1), peak);
            }
            std::thread::sleep(std::time::Duration::from_millis(3));
        }
    }
}

/// How a run ended: exit code (-1 when killed by a signal), stdout, stderr.
pub struct Out {
    /// The exit code, or -1 when the process was ended by a signal.
    pub code: i32,
    /// Stdout, lossily decoded.
    pub stdout: String,
    /// Stderr, lossily decoded.
    pub stderr: String,
    line: String,
}

impl Out {
    fn new(line: String, o: Output) -> Out {
        Out {
            code: o.status.code().unwrap_or(-1),
            stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
            line,
        }
    }

    /// Asserts the exit code (the panic shows the command, stderr and stdout).
    pub fn expect_code(self, code: i32) -> Out {
        assert!(
            self.code == code,
            "{}\nexited {}, expected {code}\n--- stderr\n{}\n--- stdout\n{}",
            self.line,
            self.code,
            self.stderr,
            self.stdout
        );
        self
    }

    /// Stdout parsed as JSON (the panic shows both streams).
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.stdout).unwrap_or_else(|e| {
            panic!(
                "{}\nstdout is not JSON ({e}):\n{}\n--- stderr\n{}",
                self.line, self.stdout, self.stderr
            )
        })
    }
}

/// Every file under `dir`, relative, sorted, with its bytes.
pub fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    fn walk(base: &Path, d: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.push((
                    p.strip_prefix(base).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// Simulates a 4 s corridor drive with its LiDAR also in a pcap (camera at 1/4 resolution)
/// into `dir`; returns the bag and the pcap.
pub fn corridor_logs(dir: &Path, seed: &str) -> (PathBuf, PathBuf) {
    ugv![
        "simulate",
        "--world",
        "corridor",
        "--seconds",
        "4",
        "--seed",
        seed,
        "--camera-subsample",
        "4",
        "--lidar-pcap",
        "--out",
        dir,
    ]
    .ok();
    (dir.join("drive.bag"), dir.join("velodyne.pcap"))
}

/// The shipped corridor recipe.
pub fn corridor_recipe() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/corridor-steering.toml")
}

/// A simulated corridor drive (camera at 1/4 resolution) ingested with the corridor recipe
/// into `root/<tag>`; returns the drive store.
pub fn corridor_store(root: &Path, tag: &str, seconds: &str, seed: &str) -> PathBuf {
    corridor_store_at(root, tag, seconds, seed, "4")
}

/// [`corridor_store`] with the camera rendered at 1/`subsample` resolution (2: the
/// simulator's default, which the shipped models were trained on).
pub fn corridor_store_at(
    root: &Path,
    tag: &str,
    seconds: &str,
    seed: &str,
    subsample: &str,
) -> PathBuf {
    let sim = root.join(format!("sim-{tag}"));
    ugv![
        "simulate",
        "--world",
        "corridor",
        "--seconds",
        seconds,
        "--seed",
        seed,
        "--camera-subsample",
        subsample,
        "--out",
        sim,
    ]
    .ok();
    let store = root.join(tag);
    ugv![
        "ingest",
        sim.join("drive.bag"),
        "--pipeline",
        corridor_recipe(),
        "--out",
        store,
    ]
    .ok();
    store
}

/// The peer venv's Python (`UGVDATA_PYTHON`) when set, checked to import `modules` (CI installs
/// tests/python/requirements.txt, so a missing module fails the test rather than skipping it);
/// `None` when unset.
pub fn peer_python(modules: &str) -> Option<String> {
    let py = std::env::var("UGVDATA_PYTHON").ok()?;
    let ok = Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "UGVDATA_PYTHON={py} lacks one of {modules} (pip install -r tests/python/requirements.txt)"
    );
    Some(py)
}
