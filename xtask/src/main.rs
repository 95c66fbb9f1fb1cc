//! `cargo xtask <task>`: project automation, one file per subcommand.
//!
//! - `decks [--check]`: regenerate `reference-inputs/` from `scenes/`
//!   (with `--check`: fail if they are stale).
//! - `bench-reader [DUMP] [--mb N]`: dump-reader throughput in MB/s.

mod bench_reader;
mod decks;

use anyhow::{bail, Result};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("decks") => decks::run(&args[1..]),
        Some("bench-reader") => bench_reader::run(&decks::root(), &args[1..]),
        Some(other) => {
            bail!("unknown task `{other}`; tasks: decks [--check], bench-reader [DUMP] [--mb N]")
        }
        None => {
            bail!("usage: cargo xtask <task>; tasks: decks [--check], bench-reader [DUMP] [--mb N]")
        }
    }
}
