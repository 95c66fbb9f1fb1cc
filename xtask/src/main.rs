//! `cargo xtask <task>`: project automation, one file per subcommand.
//!
//! - `validate [--quick | --full] [--scene NAME] [--out DIR] [--lmp CMD]`:
//!   the main job (both engines, one analysis, agreement checks, theory,
//!   report); `--emit-jobs DIR`, `--run-job DIR K`, `--collect DIR` run the
//!   statistical tier as independent jobs (a Slurm job array).
//! - `golden [--check | --bless]`: compare a fresh quick run with the golden
//!   results, or rewrite them.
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
mod plots;
mod report;
mod sections;
mod validate;

use anyhow::{bail, Result};

const USAGE: &str = "tasks: validate [--quick|--full] [--scene NAME] [--out DIR] [--lmp CMD] [--emit-jobs DIR | --collect DIR | --run-job DIR K], golden [--check|--bless], reference [--full] [--lmp CMD], decks [--check], bench-reader [DUMP] [--mb N], bench [--prepare] [--contended] [--repeat N] [--case NAME] [--out DIR], calibrate [--records DIR] [--out DIR]";

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = decks::root();
    match args.first().map(String::as_str) {
        Some("validate") => validate::run(&root, &args[1..]),
        Some("golden") => golden::run(&root, &args[1..]),
        Some("reference") => golden::reference(&root, &args[1..]),
        Some("decks") => decks::run(&args[1..]),
        Some("bench") => bench::run(&root, &args[1..]),
        Some("calibrate") => calibrate::run(&root, &args[1..]),
        Some("bench-reader") => bench_reader::run(&root, &args[1..]),
        Some(other) => bail!("unknown task `{other}`; {USAGE}"),
        None => bail!("usage: cargo xtask <task>; {USAGE}"),
    }
}
