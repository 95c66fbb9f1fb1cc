//! The LAMMPS data file (`atom_style sphere`) in both directions: the
//! initial state of a scene written for `granflow data`, a run's final state
//! (`granflow run --state-out`), the type-1 atoms of such a file read back as
//! listed grains (`grains.data`), and all its atoms as a whole state that
//! plates start from too (`grains.state`, docs/scenes.md). Format:
//! `Atoms` lines `id type diameter density x y z`, `Velocities` lines
//! `id vx vy vz wx wy wz`; the z components are 0 in 2D.

use std::path::Path;

use crate::dump::writer::write_atomic;
use crate::engine::System;
use crate::error::Result;
use crate::scene::file::GrainListFile;
use crate::scene::Scene;

/// Write the initial state of a scene as a LAMMPS data file: the decks'
/// own ([`crate::reference::lammps::data_file`]: `atom_style sphere`, id
/// type diameter density x y z, each density the one whose LAMMPS mass,
/// density · 4π/3 r³, is the grain's mass where a double gives it exactly).
pub fn write_data_file(scene: &Scene, path: &Path) -> Result<()> {
    crate::scene::derived::check_memory(scene)?;
    let sys = System::new(scene)?;
    let source = scene.source.display().to_string();
    let text = crate::reference::lammps::data_file(scene, &sys, &source);
    write_atomic(path, text.as_bytes())
}

/// Write a system's present state (every atom: positions, velocities and
/// spins exact, masses as the decks write them) as a LAMMPS data file, for a
/// scene to start from (`grains.state`).
pub fn write_state(scene: &Scene, sys: &System, path: &Path) -> Result<()> {
    // no path in the text: a state written on any machine is the same file
    let source = format!(
        "scene {} seed {} at step {}",
        scene.name, scene.seed, sys.step
    );
    let text = crate::reference::lammps::data_file(scene, sys, &source);
    write_atomic(path, text.as_bytes())
}

/// One atom of a data file: its id, type and 2D state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DataAtom {
    /// Atom id.
    pub id: u64,
    /// Atom type (1 free grains, 2 + p plate p, as [`write_data_file`] and
    /// the decks number them).
    pub kind: u64,
    /// Diameter.
    pub diameter: f64,
    /// Centre.
    pub x: [f64; 2],
    /// Velocity (0 unless a `Velocities` line gives it).
    pub v: [f64; 2],
    /// Angular velocity about z.
    pub omega: f64,
}

/// A data file as read: its box along x and y (when the header gives them)
/// and its atoms in id order.
#[derive(Debug, Clone, PartialEq)]
pub struct DataFile {
    /// `xlo xhi`.
    pub x: Option<[f64; 2]>,
    /// `ylo yhi`.
    pub y: Option<[f64; 2]>,
    /// Every atom, in id order.
    pub atoms: Vec<DataAtom>,
}

/// The `lo hi` pair of a header line ending in `xlo xhi` / `ylo yhi`.
fn bounds_line(t: &str, axis: &str) -> Option<[f64; 2]> {
    let rest = t.strip_suffix(axis)?;
    let v: Vec<f64> = rest
        .split_whitespace()
        .map(str::parse::<f64>)
        .collect::<std::result::Result<_, _>>()
        .ok()?;
    (v.len() == 2).then(|| [v[0], v[1]])
}

/// Every atom of a LAMMPS data file (`atom_style sphere`: `Atoms` lines
/// `id type diameter density x y z`, `Velocities` lines
/// `id vx vy vz wx wy wz`) in id order, and its box. Errors name the line.
pub fn read_atoms(file: &Path) -> std::result::Result<DataFile, String> {
    let text = std::fs::read_to_string(file).map_err(|e| e.to_string())?;
    if !text.is_empty() && !text.ends_with('\n') {
        return Err(format!(
            "line {}: the last line has no newline (the file was cut)",
            text.lines().count()
        ));
    }
    let (mut bx, mut by) = (None, None);
    let mut atoms: Vec<DataAtom> = Vec::new();
    let mut vel: std::collections::HashMap<u64, [f64; 3]> = std::collections::HashMap::new();
    let mut section = "";
    for (n, line) in text.lines().enumerate().skip(1) {
        let t = line.split('#').next().unwrap_or("").trim();
        if t.is_empty() {
            continue;
        }
        if section.is_empty() {
            bx = bx.or_else(|| bounds_line(t, "xlo xhi"));
            by = by.or_else(|| bounds_line(t, "ylo yhi"));
        }
        if t.chars().next().is_some_and(|c| c.is_ascii_alphabetic()) {
            section = if t.starts_with("Atoms") {
                "atoms"
            } else if t.starts_with("Velocities") {
                "velocities"
            } else {
                "other"
            };
            continue;
        }
        let v: Vec<&str> = t.split_whitespace().collect();
        let num = |k: usize| -> std::result::Result<f64, String> {
            v.get(k)
                .and_then(|s| s.parse::<f64>().ok())
                .ok_or_else(|| format!("line {}: column {} is not a number", n + 1, k + 1))
        };
        let id = |k: usize| -> std::result::Result<u64, String> {
            v.get(k)
                .and_then(|s| s.parse::<u64>().ok())
                .ok_or_else(|| format!("line {}: column {} is not an id", n + 1, k + 1))
        };
        match section {
            "atoms" => atoms.push(DataAtom {
                id: id(0)?,
                kind: id(1)?,
                diameter: num(2)?,
                x: [num(4)?, num(5)?],
                v: [0.0; 2],
                omega: 0.0,
            }),
            "velocities" => {
                vel.insert(id(0)?, [num(1)?, num(2)?, num(6)?]);
            }
            _ => {}
        }
    }
    atoms.sort_by_key(|a| a.id);
    let atoms_len = atoms.len();
    if let Some(w) = atoms.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(format!("atom id {} is listed twice", w[0].id));
    }
    for a in &mut atoms {
        match vel.get(&a.id) {
            Some(&[vx, vy, w]) => (a.v, a.omega) = ([vx, vy], w),
            // a Velocities section covers every atom or none
            None if !vel.is_empty() => {
                return Err(format!(
                    "atom {} has no `Velocities` line ({} of {} atoms have one: a cut file?)",
                    a.id,
                    vel.len(),
                    atoms_len
                ))
            }
            None => {}
        }
    }
    Ok(DataFile {
        x: bx,
        y: by,
        atoms,
    })
}

/// The type-1 atoms of a LAMMPS data file ([`read_atoms`]) in id order, as
/// listed grains (mass from the scene's density, as for [[grains.list]]).
pub fn read_grains(file: &Path) -> std::result::Result<Vec<GrainListFile>, String> {
    let grains: Vec<GrainListFile> = read_atoms(file)?
        .atoms
        .iter()
        .filter(|a| a.kind == 1)
        .map(grain_entry)
        .collect();
    if grains.is_empty() {
        return Err("no type-1 atoms in an `Atoms` section".into());
    }
    Ok(grains)
}

/// A data-file atom as a listed grain.
pub fn grain_entry(a: &DataAtom) -> GrainListFile {
    GrainListFile {
        x: a.x[0],
        y: a.x[1],
        diameter: Some(a.diameter),
        vx: a.v[0],
        vy: a.v[1],
        omega: a.omega,
    }
}
