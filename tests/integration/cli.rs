//! Command-line surface: help, usage errors, exit codes.

use crate::util::*;

#[test]
fn help_lists_commands_with_examples() {
    let out = ugv!["--help"].ok().stdout;
    assert!(out.contains("info") && out.contains("ingest"), "{out}");
    for cmd in ["info", "ingest"] {
        let out = ugv![cmd, "--help"].ok().stdout;
        assert!(
            out.contains("Examples:"),
            "{cmd} --help has examples: {out}"
        );
        assert!(out.contains("--json"), "{cmd} has --json");
    }
}

#[test]
fn usage_errors_exit_2() {
    assert_eq!(ugv!["no-such-command"].run().code, 2);
    assert_eq!(ugv!["ingest"].run().code, 2);
    assert_eq!(ugv!["info", "--bogus", "x"].run().code, 2);
}

#[test]
fn missing_file_is_an_error_naming_it() {
    let err = ugv!["info", "/nonexistent/drive.bag"].code(1).stderr;
    assert!(err.contains("/nonexistent/drive.bag"), "{err}");
}

#[test]
fn lfs_pointer_and_unknown_files_are_named() {
    let d = Dir::new();
    let lfs = d.write(
        "drive.bag",
        "version https://git-lfs.github.com/spec/v1\noid sha256:0\nsize 1\n",
    );
    let err = ugv!["info", lfs].code(1).stderr;
    assert!(
        err.contains("Git LFS pointer") && err.contains("drive.bag"),
        "{err}"
    );
    let junk = d.write("junk.mcap", b"hello world");
    let err = ugv!["info", junk].code(1).stderr;
    assert!(
        err.contains("unknown format") && err.contains("68 65 6c 6c"),
        "{err}"
    );
}
