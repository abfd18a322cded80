//! Command-line surface: help, usage errors, exit codes.

use crate::util::*;

#[test]
fn help_lists_commands_with_examples() {
    let (code, out, _) = run_text(&["--help"]);
    assert_eq!(code, 0);
    assert!(out.contains("info") && out.contains("ingest"), "{out}");
    for cmd in ["info", "ingest"] {
        let (code, out, _) = run_text(&[cmd, "--help"]);
        assert_eq!(code, 0);
        assert!(
            out.contains("Examples:"),
            "{cmd} --help has examples: {out}"
        );
        assert!(out.contains("--json"), "{cmd} has --json");
    }
}

#[test]
fn usage_errors_exit_2() {
    assert_eq!(run_text(&["no-such-command"]).0, 2);
    assert_eq!(run_text(&["ingest"]).0, 2);
    assert_eq!(run_text(&["info", "--bogus", "x"]).0, 2);
}

#[test]
fn missing_file_is_an_error_naming_it() {
    let (code, _, err) = run_text(&["info", "/nonexistent/drive.bag"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/drive.bag"), "{err}");
}

#[test]
fn lfs_pointer_and_unknown_files_are_named() {
    let d = tempdir();
    let lfs = d.path().join("drive.bag");
    std::fs::write(
        &lfs,
        "version https://git-lfs.github.com/spec/v1\noid sha256:0\nsize 1\n",
    )
    .unwrap();
    let (code, _, err) = run_text(&["info", lfs.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(
        err.contains("Git LFS pointer") && err.contains("drive.bag"),
        "{err}"
    );
    let junk = d.path().join("junk.mcap");
    std::fs::write(&junk, b"hello world").unwrap();
    let (code, _, err) = run_text(&["info", junk.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(
        err.contains("unknown format") && err.contains("68 65 6c 6c"),
        "{err}"
    );
}
