//! LAMMPS-format text dumps (readable by OVITO and by LAMMPS tools), and a
//! streaming reader for dumps of either engine ([`reader`]).
//!
//! - per-grain `dump custom`: `ITEM: ATOMS` with [`GRAIN_COLUMNS`];
//! - per-contact `dump local`: `ITEM: ENTRIES` with [`CONTACT_COLUMNS`].
//!
//! Floats are written in Rust's shortest round-trip form, so a value read back
//! is bit-identical to the one written (needed for 1e-10 trajectory checks).

pub mod reader;
pub mod writer;

pub use reader::{DumpReader, Frame, FrameKind};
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
