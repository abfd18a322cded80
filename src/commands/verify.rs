//! `ugvdata verify`: check a release or dataset directory byte for byte.

use std::path::PathBuf;

use ugvdata::exit;
use ugvdata::stages::release::verify;

use super::term::{print_json, print_out};

/// Arguments of `verify`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
ugvdata verify releases/corridor-steering-1.0.0\n  \
ugvdata verify datasets/steer --json | jq .problems\n\n\
Every file is checked against SHA256SUMS (none missing, none extra) and every shard against the \
manifest (size, sha256, sample count, first/last key), and re-read to its last sample. Names the \
first bad file and sample. Exit 1 on any mismatch.")]
pub struct VerifyArgs {
    /// Release or dataset directory.
    path: PathBuf,
    /// Print a machine-readable JSON report.
    #[arg(long)]
    json: bool,
}

/// Verifies `a.path`; exit 1 on any mismatch.
pub fn run(a: VerifyArgs) -> anyhow::Result<i32> {
    let r = verify::verify(&a.path);
    if a.json {
        print_json(&r)?;
    } else if r.ok {
        print_out(&format!(
            "{}: OK ({}: {} files, {} bytes hashed; {} shards, {} samples re-read)\n",
            r.path, r.kind, r.files, r.bytes, r.shards, r.samples
        ))?;
    } else {
        // Problems go to stderr, so a failed check leaves stdout empty.
        eprint!("{}", render_problems(&r));
    }
    Ok(if r.ok { exit::OK } else { exit::ERROR })
}

/// The text list of problems, naming the file and, where known, the sample.
fn render_problems(r: &verify::VerifyReport) -> String {
    let mut s = format!("{}: {} problem(s)\n", r.path, r.problems.len());
    for p in &r.problems {
        s += &format!(
            "  {}{}: {}\n",
            p.file,
            p.sample
                .as_ref()
                .map(|k| format!(" (sample {k})"))
                .unwrap_or_default(),
            p.detail
        );
    }
    s
}
