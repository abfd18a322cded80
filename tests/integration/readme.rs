//! README.md's shell blocks, run as written (issue #17): a README that drifts from the CLI
//! fails here.
//!
//! Every ```` ```sh ```` block runs in order, line by line, in one fresh temporary directory
//! that sees the repository's `fixtures/`, `pipelines/` and `docs/` (symlinks), with this
//! build's `ugvdata` first on PATH. Two rewrites, both of what the test cannot do literally:
//! `cargo run --release -- ARGS` runs this build's binary with ARGS (the same program,
//! without rebuilding it inside a test), and `cargo test --workspace` is skipped (it is what
//! runs this test). A trailing comment that says `exit N` is the line's expected exit code;
//! every other line must exit 0. `python` lines need the peer venv (`UGVDATA_PYTHON`), and
//! are skipped, saying so, without it.

use std::path::{Path, PathBuf};

use crate::util::{Cmd, Dir};

/// One command of a README block: the text as written and what the test runs.
#[derive(Debug)]
struct Line {
    block: usize,
    text: String,
    expect: i32,
}

/// The ```sh blocks of `readme`, each split into commands (backslash continuations joined).
fn commands(readme: &str) -> Vec<Line> {
    let mut out = Vec::new();
    let mut in_block = false;
    let mut block = 0;
    let mut pending = String::new();
    for raw in readme.lines() {
        let t = raw.trim_end();
        if !in_block {
            if t.trim_start() == "```sh" {
                in_block = true;
                block += 1;
            }
            continue;
        }
        if t.trim_start() == "```" {
            in_block = false;
            assert!(
                pending.is_empty(),
                "block {block} ends inside a continuation"
            );
            continue;
        }
        if let Some(head) = t.strip_suffix('\\') {
            pending.push_str(head);
            pending.push(' ');
            continue;
        }
        pending.push_str(t);
        let text = std::mem::take(&mut pending).trim().to_string();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let expect = expected_exit(&text);
        out.push(Line {
            block,
            text,
            expect,
        });
    }
    out
}

/// The exit code a line's trailing comment promises (`# … exit 3 …`), else 0.
fn expected_exit(line: &str) -> i32 {
    let Some((_, comment)) = line.split_once(" # ") else {
        return 0;
    };
    let words: Vec<&str> = comment
        .split(|c: char| !c.is_ascii_alphanumeric())
        .collect();
    words
        .windows(2)
        .find(|w| w[0] == "exit")
        .and_then(|w| w[1].parse().ok())
        .unwrap_or(0)
}

/// PATH for the README's commands: this build's `ugvdata`, then the peer venv's `bin/`
/// (its `python`: a symlink to it elsewhere would not find the venv's packages), then PATH.
fn search_path(root: &Path) -> String {
    let bin = root.join(".bin");
    std::fs::create_dir_all(&bin).unwrap();
    std::os::unix::fs::symlink(env!("CARGO_BIN_EXE_ugvdata"), bin.join("ugvdata")).unwrap();
    let mut dirs = vec![bin];
    if let Some(py) = std::env::var_os("UGVDATA_PYTHON") {
        let venv_bin = PathBuf::from(py).parent().unwrap().to_path_buf();
        assert!(
            venv_bin.join("python").exists(),
            "UGVDATA_PYTHON's directory has no `python`: {}",
            venv_bin.display()
        );
        dirs.push(venv_bin);
    }
    let mut path = std::env::join_paths(dirs).unwrap().into_string().unwrap();
    if let Ok(rest) = std::env::var("PATH") {
        path = format!("{path}:{rest}");
    }
    path
}

#[test]
fn readme_blocks_parse_as_the_test_expects() {
    let ls = commands(
        "text\n```sh\ncargo run --release -- info x   # a damaged file: exit 3\nugvdata a \\\n    --b c\n# a comment\n```\n```text\nnot run\n```\n",
    );
    let got: Vec<(usize, &str, i32)> = ls
        .iter()
        .map(|l| (l.block, l.text.as_str(), l.expect))
        .collect();
    assert_eq!(
        got,
        [
            (
                1,
                "cargo run --release -- info x   # a damaged file: exit 3",
                3
            ),
            (1, "ugvdata a      --b c", 0),
        ]
    );
    assert_eq!(expected_exit("ugvdata verify x   # or: exit early"), 0);
}

#[test]
fn every_readme_command_works_as_written() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(repo.join("README.md")).unwrap();
    let lines = commands(&readme);
    assert!(
        lines.len() >= 15,
        "README shows {} commands: did the blocks stop being ```sh?",
        lines.len()
    );
    let dir = Dir::new();
    for name in ["fixtures", "pipelines", "docs"] {
        std::os::unix::fs::symlink(repo.join(name), dir.join(name)).unwrap();
    }
    let path = search_path(dir.path());
    let has_python = std::env::var_os("UGVDATA_PYTHON").is_some();
    let mut ran = 0;
    for l in &lines {
        let cmd = if l.text.starts_with("cargo test") {
            continue;
        } else if let Some(rest) = l.text.strip_prefix("cargo run --release -- ") {
            format!("ugvdata {rest}")
        } else {
            l.text.clone()
        };
        if cmd.starts_with("python") && !has_python {
            eprintln!(
                "note: UGVDATA_PYTHON is unset; README line skipped: {}",
                l.text
            );
            continue;
        }
        let o = Cmd::new("bash")
            .args(["-o", "pipefail", "-c", &cmd])
            .current_dir(dir.path())
            .env("PATH", &path)
            .run();
        let code = o.code;
        assert_eq!(
            code, l.expect,
            "README block {} line `{}` exited {code}, the README says {}\nstdout:\n{}\nstderr:\n{}",
            l.block, l.text, l.expect, o.stdout, o.stderr
        );
        ran += 1;
    }
    assert!(ran >= 12, "only {ran} README commands ran");
}
