//! The `ugvdata` command line: arguments → a stage call → an exit code.
//!
//! Each command's arguments, request mapping and rendering live in `commands/`; this file
//! only prepares the process, parses, dispatches and turns the outcome into an exit code.

mod commands;

use std::process::ExitCode;

use clap::Parser;

use ugvdata::exit;

#[derive(Parser)]
#[command(
    name = "ugvdata",
    version,
    about = "Ground-robot drive logs → training datasets, evaluation reports and dataset releases",
    long_about = "Ground-robot drive logs → training datasets, evaluation reports and dataset releases.\n\n\
Reads ROS1 bags, ROS2 bags (sqlite3 and MCAP storage), plain MCAP and raw Velodyne pcap/pcapng \
captures; the format is detected from the file's first bytes.\n\n\
Exit codes: 0 ok, 1 error, 2 usage, 3 completed but damaged input lost data \
(everything intact before the damage was recovered).",
    after_help = "Examples:\n  ugvdata demo\n  ugvdata simulate --world corridor --seconds 60 --out sim/c1 --lidar-pcap\n  ugvdata info drive.bag\n  ugvdata ingest drive.bag velodyne.pcap --out drives/d1\n\nRun `ugvdata <command> --help` for each command's options."
)]
struct Cli {
    #[command(subcommand)]
    command: commands::Command,
}

/// Tunes glibc's malloc for long pipelined runs: one arena, and free memory above 1 MiB at
/// the top of the heap handed back.
///
/// The stages hand buffers between threads (a producer assembles scans, workers free them).
/// With glibc's defaults (eight arenas per core, a trim threshold that grows with the
/// largest freed block) the freed memory scatters over as many heaps as threads and is kept:
/// build-dataset's peak RSS grew 16–30 % from a 10- to a 60-minute drive; with these two
/// settings 8–9 %, at the same speed (docs/performance.md). `MALLOC_ARENA_MAX` or
/// `MALLOC_TRIM_THRESHOLD_` in the environment still win.
fn tune_malloc() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let unset = |v: &str| std::env::var_os(v).is_none();
        // SAFETY: mallopt only sets allocator parameters; called before any thread starts.
        unsafe {
            if unset("MALLOC_ARENA_MAX") {
                libc::mallopt(libc::M_ARENA_MAX, 1);
            }
            if unset("MALLOC_TRIM_THRESHOLD_") {
                libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 20);
            }
        }
    }
}

fn main() -> ExitCode {
    tune_malloc();
    // Partial outputs are removed on SIGINT/SIGTERM (exit 130/143).
    ugvdata::output::cleanup::install();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { exit::USAGE as u8 } else { 0 });
        }
    };
    match commands::run(cli.command) {
        Ok(code) => ExitCode::from(code as u8),
        Err(e) => {
            if is_broken_pipe(&e) {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(exit::ERROR as u8)
        }
    }
}

/// Whether the error is a write to a closed pipe (`ugvdata info x | head`): the reader
/// stopped early, which is not a failure of ours.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
