//! The LAMMPS data file (`atom_style sphere`) in both directions: the
//! initial state of a scene written for `granflow data`, and the type-1 atoms
//! of such a file read back as listed grains (`grains.data`). Format:
//! `Atoms` lines `id type diameter density x y z`, `Velocities` lines
//! `id vx vy vz wx wy wz`; the z components are 0 in 2D.

use std::fmt::Write as _;
use std::path::Path;

use crate::dump::writer::write_atomic;
use crate::engine::System;
use crate::error::Result;
use crate::scene::file::GrainListFile;
use crate::scene::Scene;

/// Write the initial state of a scene as a LAMMPS data file (`atom_style
/// sphere`: id type diameter density x y z; masses reproduced with
/// `density` = m / (4π/3 r³), LAMMPS' sphere convention).
pub fn write_data_file(scene: &Scene, path: &Path) -> Result<()> {
    crate::scene::derived::check_memory(scene)?;
    let sys = System::new(scene)?;
    let g = &sys.grains;
    let d = &scene.domain;
    let mut s = String::new();
    let ntypes = 1 + scene.plates.len();
    let _ = writeln!(
        s,
        "LAMMPS data file written by granflow from {}\n",
        scene.source.display()
    );
    let _ = writeln!(s, "{} atoms\n{} atom types\n", g.len(), ntypes);
    let _ = writeln!(s, "{:?} {:?} xlo xhi", 0.0f64, d.lx);
    let _ = writeln!(s, "{:?} {:?} ylo yhi", d.ylo, d.yhi);
    let _ = writeln!(s, "{:?} {:?} zlo zhi\n", -0.5f64, 0.5f64);
    let _ = writeln!(s, "Atoms # sphere\n");
    for i in 0..g.len() {
        let r = g.radius[i];
        let density = g.mass[i] / (4.0 / 3.0 * std::f64::consts::PI * r * r * r);
        let _ = writeln!(
            s,
            "{} {} {:?} {:?} {:?} {:?} 0.0",
            i + 1,
            g.group[i].atom_type(),
            2.0 * r,
            density,
            g.x[i].x,
            g.x[i].y
        );
    }
    let _ = writeln!(s, "\nVelocities\n");
    for i in 0..g.len() {
        let _ = writeln!(
            s,
            "{} {:?} {:?} 0.0 0.0 0.0 {:?}",
            i + 1,
            g.v[i].x,
            g.v[i].y,
            g.omega[i]
        );
    }
    write_atomic(path, s.as_bytes())
}

/// The type-1 atoms of a LAMMPS data file (`atom_style sphere`: `Atoms`
/// lines `id type diameter density x y z`, `Velocities` lines
/// `id vx vy vz wx wy wz`) in id order, as listed grains (mass from the
/// scene's density, as for [[grains.list]]).
pub fn read_grains(file: &Path) -> std::result::Result<Vec<GrainListFile>, String> {
    let text = std::fs::read_to_string(file).map_err(|e| e.to_string())?;
    let mut atoms: Vec<(u64, GrainListFile)> = Vec::new();
    let mut vel: std::collections::HashMap<u64, [f64; 3]> = std::collections::HashMap::new();
    let mut section = "";
    for (n, line) in text.lines().enumerate().skip(1) {
        let t = line.split('#').next().unwrap_or("").trim();
        if t.is_empty() {
            continue;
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
        match section {
            "atoms" => {
                let id = num(0)? as u64;
                if num(1)? != 1.0 {
                    continue;
                }
                atoms.push((
                    id,
                    GrainListFile {
                        x: num(4)?,
                        y: num(5)?,
                        diameter: Some(num(2)?),
                        vx: 0.0,
                        vy: 0.0,
                        omega: 0.0,
                    },
                ));
            }
            "velocities" => {
                vel.insert(num(0)? as u64, [num(1)?, num(2)?, num(6)?]);
            }
            _ => {}
        }
    }
    if atoms.is_empty() {
        return Err("no type-1 atoms in an `Atoms` section".into());
    }
    atoms.sort_by_key(|a| a.0);
    Ok(atoms
        .into_iter()
        .map(|(id, mut g)| {
            if let Some(&[vx, vy, w]) = vel.get(&id) {
                (g.vx, g.vy, g.omega) = (vx, vy, w);
            }
            g
        })
        .collect())
}
