//! `cargo xtask <task>`: project automation, one file per subcommand.
//!
//! - `validate [--quick | --full] [--scene NAME] [--out DIR] [--lmp CMD]`:
//!   the main job (both engines, one analysis, agreement checks, theory,
//!   report); `--emit-jobs DIR`, `--run-job DIR K`, `--collect DIR` run the
//!   statistical tier as independent jobs (a Slurm job array).
//! - `golden [--check | --bless | --states]`: compare a fresh quick run with
//!   the golden results, or rewrite them; `--states` rewrites the prepared
//!   states the quick thick layers start from.
//! - `reference [--full] [--lmp CMD]`: regenerate the LAMMPS reference data in golden/.
//! - `decks [--check]`: regenerate `reference-inputs/` from `scenes/`
//!   (with `--check`: fail if they are stale).
//! - `bench-reader [DUMP] [--mb N]`: dump-reader throughput in MB/s.
//! - `bench [--prepare] [--contended] [--repeat N] [--case NAME] [--out DIR]`:
//!   native engine against LAMMPS (serial and
//!   2 MPI ranks) on the bench scenes: speed, peak memory, ratios.
//! - `calibrate [--records DIR] [--out DIR]`: the calibration chain from run
//!   records (docs/calibration.md), running nothing.

mod bench;
mod bench_reader;
mod calibrate;
mod calibrate_render;
mod decks;
mod golden;
mod jobs;
mod opts;
mod plots;
mod report;
mod sections;
mod validate;

use std::process::ExitCode;

use anyhow::{bail, Result};

/// Each task and its options, as `--help` prints them.
const TASKS: [(&str, &str); 7] = [
    (
        "validate",
        "[--quick | --full] [--scene NAME] [--set FILE] [--out DIR] [--seeds N] [--jobs N] \
         [--lmp CMD] [--emit-jobs DIR | --collect DIR | --run-job DIR K | --from-golden]",
    ),
    (
        "golden",
        "[--check | --bless [--scene NAME] [--engine native|lammps] | --states | --adopt DIR]",
    ),
    ("reference", "[--full] [--lmp CMD]"),
    ("decks", "[--check]"),
    ("bench-reader", "[DUMP] [--mb N]"),
    (
        "bench",
        "[--prepare] [--contended] [--repeat N] [--case NAME] [--out DIR]",
    ),
    ("calibrate", "[--records DIR] [--out DIR]"),
];

fn usage(task: Option<&str>) -> String {
    let lines: Vec<String> = TASKS
        .iter()
        .filter(|(t, _)| task.is_none_or(|want| want == *t))
        .map(|(t, opts)| format!("  cargo xtask {t} {opts}"))
        .collect();
    format!("usage:\n{}", lines.join("\n"))
}

/// Errors are printed as their message and causes, never as a backtrace
/// (`RUST_BACKTRACE=1` is common in a developer's shell; a usage error is
/// not a crash).
fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args
        .iter()
        .any(|a| a == "--help" || a == "-h" || a == "help")
    {
        let task = args
            .first()
            .map(String::as_str)
            .filter(|t| TASKS.iter().any(|(n, _)| n == t));
        println!("{}", usage(task));
        return ExitCode::SUCCESS;
    }
    match dispatch(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn dispatch(args: &[String]) -> Result<()> {
    let root = decks::root();
    match args.first().map(String::as_str) {
        Some("validate") => validate::run(&root, &args[1..]),
        Some("golden") => golden::run(&root, &args[1..]),
        Some("reference") => golden::reference(&root, &args[1..]),
        Some("decks") => decks::run(&args[1..]),
        Some("bench") => bench::run(&root, &args[1..]),
        Some("calibrate") => calibrate::run(&root, &args[1..]),
        Some("bench-reader") => bench_reader::run(&root, &args[1..]),
        Some(other) => bail!("unknown task `{other}`\n{}", usage(None)),
        None => bail!("no task given\n{}", usage(None)),
    }
}
