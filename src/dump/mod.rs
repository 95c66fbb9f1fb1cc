//! LAMMPS-format text dumps (readable by OVITO and by LAMMPS tools), a
//! streaming reader for dumps of either engine ([`reader`], with LAMMPS'
//! binary format in [`binary`]), and the names of a run directory's dump
//! files ([`grain_dump_files`]).
//!
//! - per-grain `dump custom`: `ITEM: ATOMS` with [`GRAIN_COLUMNS`];
//! - per-contact `dump local`: `ITEM: ENTRIES` with [`CONTACT_COLUMNS`].
//!
//! Floats are written in Rust's shortest round-trip form, so a value read back
//! is bit-identical to the one written (needed for 1e-10 trajectory checks).

pub mod binary;
pub mod reader;
pub mod writer;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

pub use reader::{ContactFrames, DumpReader, DumpSeries, Frame, FrameKind};
pub use writer::{AtomicFile, DumpWriter};

/// Columns of the per-grain dump (LAMMPS `dump custom` keyword names).
pub const GRAIN_COLUMNS: &[&str] = &[
    "id", "type", "x", "y", "vx", "vy", "omegaz", "radius", "mass", "fx", "fy", "tqz",
];

/// Columns of the per-contact dump. `id1 id2` are the grain ids (id1 < id2),
/// `dist` the centre distance, `fn` the signed normal force (> 0 repulsive,
/// LAMMPS `compute pair/local force`), `ftx fty` the tangential force on id1
/// and `ft` its magnitude (pair/local p1, p2, p4), `age` the time since the
/// contact formed and `sliding` 1 if the Coulomb cap was hit in this step
/// (native only: LAMMPS cannot write these two).
pub const CONTACT_COLUMNS: &[&str] = &[
    "id1", "id2", "dist", "fn", "ftx", "fty", "ft", "age", "sliding",
];

/// The per-grain dump of a run directory (either engine; a statistical
/// LAMMPS deck writes [`binary_grain_dump`]s instead).
pub const GRAIN_DUMP: &str = "grains.dump";
/// The per-contact dump of a run directory (either engine).
pub const CONTACT_DUMP: &str = "contacts.dump";
/// The ids-only contact frames of a statistical LAMMPS deck's age bursts
/// (`id1 id2`: the age reconstruction reads nothing else of a frame that is
/// not a sample); `reader::ContactFrames` merges them into
/// [`CONTACT_DUMP`]'s frames by step.
pub const CONTACT_IDS_DUMP: &str = "contact_ids.dump";

/// The binary per-grain dump of segment `k` of a statistical deck: LAMMPS
/// writes binary dumps only to a name ending in `.bin` and cannot append to
/// one (`dump_modify append` opens the file anew in binary mode), so each
/// recorded segment writes its own file; zero-padded so that names sort in
/// segment order.
pub fn binary_grain_dump(k: usize) -> String {
    format!("grains.{k:04}.bin")
}

/// The per-grain dump files of a run directory in frame order: the text
/// dump (`grains.dump`, either engine), else the binary dumps of a
/// statistical deck ([`binary_grain_dump`]); empty when there are none.
pub fn grain_dump_files(dir: &Path) -> Vec<PathBuf> {
    let text = dir.join(GRAIN_DUMP);
    if text.exists() {
        return vec![text];
    }
    binary_grain_dumps(dir)
}

/// The [`binary_grain_dump`]s in `dir`, in segment order.
fn binary_grain_dumps(dir: &Path) -> Vec<PathBuf> {
    let mut bin: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| is_binary_grain_dump(p))
        .collect();
    bin.sort();
    bin
}

/// Is `p` named as [`binary_grain_dump`] names a file?
fn is_binary_grain_dump(p: &Path) -> bool {
    p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
        n.strip_prefix("grains.")
            .and_then(|r| r.strip_suffix(".bin"))
            .is_some_and(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()))
    })
}

/// The dumps a run directory holds (text and binary, either engine).
pub fn dump_files(dir: &Path) -> Vec<PathBuf> {
    let text = [GRAIN_DUMP, CONTACT_DUMP, CONTACT_IDS_DUMP].map(|f| dir.join(f));
    let mut have = binary_grain_dumps(dir);
    have.extend(text.into_iter().filter(|p| p.exists()));
    have
}

/// Remove a run directory's dumps (text and binary; absent ones are fine).
pub fn remove_dumps(dir: &Path) -> Result<()> {
    for p in dump_files(dir) {
        std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
    }
    Ok(())
}
