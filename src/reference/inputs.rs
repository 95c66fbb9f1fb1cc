//! The committed reference inputs: `reference-inputs/<engine>/<scene>/` holds
//! the deck and data file of every scene under `scenes/` (LAMMPS decks for
//! `gran/hooke/history` scenes, LIGGGHTS decks for `liggghts-hooke` ones).
//! `cargo xtask decks` regenerates them; `--check` (and a test) fails when
//! they are stale. The Letter's scenes (`scenes/letter/`) are the
//! statistical tier's: their decks dump the measured columns only, as the
//! validation runs them ([`DeckOptions::measurement`]); every other deck
//! dumps every column.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::scene::{ContactModel, Scene};

use super::{generate_with, DeckOptions, Engine, DATA_FILE, DECK_FILE};

/// Directory of the committed decks, relative to the repository root.
pub const INPUTS_DIR: &str = "reference-inputs";

/// Scenes of the statistical tier (decks with the measured columns only).
pub const STATISTICAL_SCENES: &str = "scenes/letter/";

/// One expected file: path relative to the root, and its content.
#[derive(Debug, Clone)]
pub struct ExpectedFile {
    /// Path relative to the repository root.
    pub path: PathBuf,
    /// Content.
    pub text: String,
}

fn scenes_under(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in rd {
        let p = entry.map_err(|e| Error::io(dir, e))?.path();
        if p.is_dir() {
            scenes_under(&p, out)?;
        } else if p.extension().is_some_and(|e| e == "toml") {
            out.push(p);
        }
    }
    Ok(())
}

/// Every file `reference-inputs/` should contain, generated from `root/scenes`.
pub fn expected(root: &Path) -> Result<Vec<ExpectedFile>> {
    let mut scenes = Vec::new();
    scenes_under(&root.join("scenes"), &mut scenes)?;
    scenes.sort();
    let mut out = Vec::new();
    for path in scenes {
        let rel = path.strip_prefix(root).unwrap_or(&path);
        let rel_str = rel.to_string_lossy().replace('\\', "/");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        // the file's own path, so that `extends` resolves from it and not
        // from the working directory; `rel` only names it in the deck
        let scene = Scene::from_toml(&text, &path)?;
        let engine = match scene.contact.model {
            ContactModel::LammpsHooke => Engine::Lammps,
            ContactModel::LiggghtsHooke(_) => Engine::Liggghts,
        };
        let stem = rel.strip_prefix("scenes").unwrap_or(rel).with_extension("");
        let dir = Path::new(INPUTS_DIR).join(engine.name()).join(stem);
        let opts = if rel_str.starts_with(STATISTICAL_SCENES) {
            DeckOptions::measurement_for(&scene)
        } else {
            DeckOptions::default()
        };
        let (deck, data) = generate_with(&scene, engine, &rel_str, opts)?;
        out.push(ExpectedFile {
            path: dir.join(DECK_FILE),
            text: deck,
        });
        out.push(ExpectedFile {
            path: dir.join(DATA_FILE),
            text: data,
        });
    }
    Ok(out)
}

fn files_under(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in rd {
        let p = entry.map_err(|e| Error::io(dir, e))?.path();
        if p.is_dir() {
            files_under(&p, out)?;
        } else {
            out.push(p);
        }
    }
    Ok(())
}

/// Differences between `reference-inputs/` and what the scenes generate:
/// one line per stale, missing or extra file (empty: up to date).
pub fn check(root: &Path) -> Result<Vec<String>> {
    let want = expected(root)?;
    let mut problems = Vec::new();
    for f in &want {
        let p = root.join(&f.path);
        match std::fs::read_to_string(&p) {
            Ok(t) if t == f.text => {}
            Ok(_) => problems.push(format!("stale: {}", f.path.display())),
            Err(_) => problems.push(format!("missing: {}", f.path.display())),
        }
    }
    let mut have = Vec::new();
    files_under(&root.join(INPUTS_DIR), &mut have)?;
    for p in have {
        let rel = p.strip_prefix(root).unwrap_or(&p).to_path_buf();
        if !want.iter().any(|f| f.path == rel) {
            problems.push(format!("extra: {}", rel.display()));
        }
    }
    Ok(problems)
}

/// Regenerate `reference-inputs/` (removing files no scene produces);
/// returns the number of files written. The new tree is written beside the
/// old one (`reference-inputs.partial`) and swapped in by two renames, so a
/// kill leaves the old tree or the new one whole, never a mix.
pub fn write(root: &Path) -> Result<usize> {
    let want = expected(root)?;
    let dir = root.join(INPUTS_DIR);
    let (tmp, old) = (
        root.join(format!("{INPUTS_DIR}.partial")),
        root.join(format!("{INPUTS_DIR}.old")),
    );
    for leftover in [&tmp, &old] {
        if leftover.exists() {
            std::fs::remove_dir_all(leftover).map_err(|e| Error::io(leftover, e))?;
        }
    }
    for f in &want {
        let rel = f.path.strip_prefix(INPUTS_DIR).map_err(|_| {
            Error::io(
                &f.path,
                std::io::Error::other("not under reference-inputs/"),
            )
        })?;
        let p = tmp.join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        }
        std::fs::write(&p, &f.text).map_err(|e| Error::io(&p, e))?;
    }
    if dir.exists() {
        std::fs::rename(&dir, &old).map_err(|e| Error::io(&dir, e))?;
    }
    std::fs::rename(&tmp, &dir).map_err(|e| Error::io(&tmp, e))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
    }
    Ok(want.len())
}
