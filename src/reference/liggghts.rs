//! LIGGGHTS 3.8 decks for scenes with `[contact] model = "liggghts-hooke"`:
//! `pair_style gran model hooke tangential history` from material properties
//! (`fix property/global`), the same initial state (2D data-file masses are
//! π r² ρ in LIGGGHTS), plates, gravity, protocol segments and grain-dump
//! cadence as the native engine. Not supported: flat walls (refused by the
//! scene validation for this model) and the per-contact dump (LIGGGHTS has
//! no `compute pair/local` for granular pairs; see docs/reference.md).

use std::fmt::Write as _;

use crate::engine::System;
use crate::error::{Error, Result};
use crate::scene::{ContactModel, LiggghtsMaterial, Scene};

use super::lammps::{
    data_file_with, exact_density_for, protocol, Columns, Common, DumpStyle, PlateForces,
    MEASURED_GRAIN_KEYWORDS,
};
use super::{num, DATA_FILE};

/// LIGGGHTS contact-dump column names and the native names they map to
/// (none: the decks write no per-contact dump).
pub const CONTACT_ALIASES: &[(&str, &str)] = &[];

/// The mass LIGGGHTS assigns to a grain of a 2D `atom_style sphere` data
/// file: π · r · r · density (`AtomVecSphere::data_atom`, dimension 2).
pub fn disc_mass(density: f64, radius: f64) -> f64 {
    std::f64::consts::PI * radius * radius * density
}

/// The LIGGGHTS deck and data file of a scene.
pub fn generate(scene: &Scene, source: &str, columns: Columns) -> Result<(String, String)> {
    let ContactModel::LiggghtsHooke(mat) = scene.contact.model else {
        return Err(Error::SceneInvalid {
            file: scene.source.clone(),
            field: "contact.model".into(),
            message: "the LIGGGHTS deck needs model = \"liggghts-hooke\" with youngs_modulus, \
                      poisson_ratio, restitution, friction and characteristic_velocity"
                .into(),
        });
    };
    if scene.walls.is_some() {
        return Err(Error::SceneInvalid {
            file: scene.source.clone(),
            field: "walls".into(),
            message: "LIGGGHTS decks do not support flat walls; use a rough plate".into(),
        });
    }
    let sys = System::new(scene)?;
    let data = data_file_with(scene, &sys, source, |m, r| {
        exact_density_for(m, r, disc_mass)
    });
    // δ as a variable: the in-place redefinition of `fix aveforce` is
    // confirmed for LAMMPS only (tests/suite/lammps_details.rs)
    let c = Common {
        scene,
        forces: PlateForces::Variables,
        still: Vec::new(),
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# LIGGGHTS (3.8.0) deck written by granflow from {source}; do not edit:\n\
         # regenerate with `granflow deck --engine liggghts` / `cargo xtask decks`.\n\
         # Same initial state, contact law, plates, gravity, protocol and grain-dump\n\
         # cadence as the native liggghts-hooke model (docs/reference.md)."
    );
    atoms(&mut s, &c, &sys);
    material(&mut s, scene, &mat);
    interactions(&mut s, &c, &mat);
    let _ = writeln!(s, "\n# integrators (2D: nve/sphere uses I = m r²/2)");
    let _ = writeln!(s, "fix gf_nve free nve/sphere");
    c.plate_integrators(&mut s);
    let _ = writeln!(s, "\n# post_force in native order: gravity, plates");
    c.gravity(&mut s);
    c.plate_forces(&mut s);
    let _ = writeln!(s, "fix gf_2d all enforce2d");
    let _ = writeln!(s, "thermo_style custom step time ke atoms");
    let _ = writeln!(s, "thermo_modify norm no");
    protocol(&c, &dump_style(columns), &mut s);
    Ok((s, data))
}

/// The box, the atoms (unsorted: local index = id − 1), `newton off`, the
/// masses the data file cannot give, the groups.
fn atoms(s: &mut String, c: &Common, sys: &System) {
    let d = &c.scene.domain;
    let _ = writeln!(s, "units lj\ndimension 2");
    let _ = writeln!(s, "boundary p {} p", if d.periodic_y { "p" } else { "f" });
    let _ = writeln!(s, "atom_style sphere");
    let _ = writeln!(s, "atom_modify map array sort 0 0.0");
    let _ = writeln!(s, "communicate single vel yes");
    // LIGGGHTS granular pairs with history require newton pair off
    let _ = writeln!(s, "newton off");
    let _ = writeln!(s, "read_data {DATA_FILE}");
    let fixes = super::lammps::mass_fixes(sys, disc_mass);
    if !fixes.is_empty() {
        let _ = writeln!(s, "# masses no data-file density gives exactly");
        s.push_str(&fixes);
    }
    c.groups(s);
}

/// One material for grains and plates: the per-type and per-type-pair
/// properties of LIGGGHTS' Hooke model.
fn material(s: &mut String, scene: &Scene, mat: &LiggghtsMaterial) {
    let ntypes = 1 + scene.plates.len();
    let per_type = |v: f64| vec![num(v); ntypes].join(" ");
    let per_pair = |v: f64| vec![num(v); ntypes * ntypes].join(" ");
    let _ = writeln!(s, "\n# one material for grains and plates");
    let _ = writeln!(
        s,
        "fix gf_m1 all property/global youngsModulus peratomtype {}",
        per_type(mat.youngs_modulus)
    );
    let _ = writeln!(
        s,
        "fix gf_m2 all property/global poissonsRatio peratomtype {}",
        per_type(mat.poisson_ratio)
    );
    let _ = writeln!(
        s,
        "fix gf_m3 all property/global coefficientRestitution peratomtypepair {ntypes} {}",
        per_pair(mat.restitution)
    );
    let _ = writeln!(
        s,
        "fix gf_m4 all property/global coefficientFriction peratomtypepair {ntypes} {}",
        per_pair(scene.contact.mu)
    );
    let _ = writeln!(
        s,
        "fix gf_m5 all property/global characteristicVelocity scalar {}",
        num(mat.characteristic_velocity)
    );
}

/// The contact model with its options, the neighbour list, the time step.
fn interactions(s: &mut String, c: &Common, mat: &LiggghtsMaterial) {
    let scene = c.scene;
    let mut opts = String::new();
    if scene.contact.limit_damping {
        opts.push_str(" limitForce on");
    }
    if mat.kt_to_kn {
        opts.push_str(" ktToKnUser on");
    }
    let _ = writeln!(s, "pair_style gran model hooke tangential history{opts}");
    let _ = writeln!(s, "pair_coeff * *");
    let _ = writeln!(s, "neighbor {} bin", num(scene.skin));
    let _ = writeln!(s, "neigh_modify delay 0 every 1 check yes{}", c.excludes());
    let _ = writeln!(s, "timestep {}", num(scene.dt));
}

/// The grain dump's columns and format (LIGGGHTS' old `dump_modify`
/// syntax: one format string for the whole line); no contact dump.
fn dump_style(columns: Columns) -> DumpStyle {
    let (grain_keywords, floats) = match columns {
        Columns::All => (super::lammps::GRAIN_DUMP_KEYWORDS, 10),
        Columns::Measured => (MEASURED_GRAIN_KEYWORDS, 7),
    };
    DumpStyle {
        grain_keywords,
        grain_format: format!("format \"%d %d{}\"", " %.17g".repeat(floats)),
        binary_grains: false,
        contact_columns: None,
        contact_format: String::new(),
    }
}
