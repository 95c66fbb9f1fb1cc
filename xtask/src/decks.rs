//! `cargo xtask decks [--check]`: regenerate the committed reference decks
//! (`reference-inputs/`) from every scene under `scenes/`; `--check` lists
//! stale, missing or extra files and fails instead of writing.

use std::path::PathBuf;

use anyhow::{bail, Result};
use granflow::reference::inputs;

/// Repository root (the parent of the xtask crate).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// Entry point of the subcommand.
pub fn run(args: &[String]) -> Result<()> {
    let check = match args {
        [] => false,
        [a] if a == "--check" => true,
        _ => bail!("usage: cargo xtask decks [--check]"),
    };
    let root = root();
    if check {
        let problems = inputs::check(&root)?;
        if !problems.is_empty() {
            for p in &problems {
                eprintln!("{p}");
            }
            bail!(
                "{} reference input(s) out of date; run `cargo xtask decks` and commit {}",
                problems.len(),
                inputs::INPUTS_DIR
            );
        }
        println!("{} is up to date", inputs::INPUTS_DIR);
    } else {
        let n = inputs::write(&root)?;
        println!("wrote {n} files under {}", inputs::INPUTS_DIR);
    }
    Ok(())
}
