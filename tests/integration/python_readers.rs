//! Other tools read what ugvdata writes: pyarrow reads the tables, a from-the-spec Python
//! reader decodes the blob files. Runs with the interpreter in `UGVDATA_PYTHON` (CI installs
//! tests/python/requirements.txt into a venv and sets it), else skips with a note.

use crate::util::*;

fn python() -> Option<String> {
    peer_python("pyarrow, zstandard")
}

#[test]
fn pyarrow_and_a_spec_reader_read_the_drive_store() {
    let Some(py) = python() else {
        eprintln!(
            "note: UGVDATA_PYTHON is not set; the pyarrow check of the drive store is skipped"
        );
        return;
    };
    let d = Dir::new();
    for c in ["ros1-bz2.bag", "ros2_sqlite3", "ros2.mcap"] {
        let out = d.join(format!("drive-{c}"));
        let input = fixtures().join("peer-written").join(c);
        ugv!["ingest", input, "--out", out].ok();
        let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/python/read_drive_store.py");
        Cmd::new(&py)
            .arg(script)
            .arg(&out)
            .arg(fixtures().join("peer-written/expected.json"))
            .ok();
    }
}
