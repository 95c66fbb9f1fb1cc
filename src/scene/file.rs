//! The scene file as written by users: TOML, parsed with serde.
//!
//! These structs mirror the file one to one (`deny_unknown_fields` everywhere,
//! so a misspelt key is an error naming the key). They are validated once into
//! a [`crate::scene::Scene`]; nothing downstream reads them. Every field is
//! documented in `docs/scenes.md`. Units are reduced: length d (mean grain
//! diameter), mass m, time sqrt(d/g).

use serde::Deserialize;

use super::{ContactValues, Placement};

/// Top level of a scene file.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Free-form name used in reports.
    pub name: Option<String>,
    /// Time step in sqrt(d/g).
    pub dt: f64,
    /// Seed of the initial-state generator.
    #[serde(default)]
    pub seed: u64,
    /// Simulation box.
    #[serde(rename = "box")]
    pub domain: BoxFile,
    /// Flowing grains.
    #[serde(default)]
    pub grains: Option<GrainsFile>,
    /// Grain–grain (and grain–plate) contact law.
    #[serde(default)]
    pub contact: ContactFile,
    /// Uniform gravity along −y acting on free grains.
    pub gravity: Option<GravityFile>,
    /// Flat frictional walls (LAMMPS `fix wall/gran ... yplane`).
    pub walls: Option<WallsFile>,
    /// Rough plates made of glued grains.
    #[serde(default)]
    pub plates: Vec<PlateFile>,
    /// The run protocol: stages in order.
    #[serde(default)]
    pub protocol: Vec<StageFile>,
    /// Output options.
    #[serde(default)]
    pub output: OutputFile,
    /// Neighbour-list options.
    #[serde(default)]
    pub neighbor: NeighborFile,
    /// Expert override: accept dt > t_c/10 (normally refused as unstable).
    #[serde(default)]
    pub allow_large_dt: bool,
    /// Path of a parent scene this one overrides (resolved before parsing;
    /// tables merge key by key, everything else is replaced).
    pub extends: Option<String>,
    /// External pressure P_ext on the layer (force per length); plate drives
    /// refer to it through `pressure` and `shear`.
    pub p_ext: Option<f64>,
}

/// `[box]`: periodic in x; y bounded unless `periodic_y`.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct BoxFile {
    /// Box length along x (periodic), in d.
    pub lx: f64,
    /// Box height along y, in d.
    pub ly: f64,
    /// Lower y bound (default 0).
    #[serde(default)]
    pub ylo: f64,
    /// Make y periodic too (for bulk tests; no plates or walls allowed then).
    #[serde(default)]
    pub periodic_y: bool,
}

/// `[grains]`: either generated (`count`, ...) or listed (`[[grains.list]]`).
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct GrainsFile {
    /// Number of generated grains.
    pub count: Option<usize>,
    /// Alternative to `count`: target area fraction of the placement region.
    pub packing: Option<f64>,
    /// Mean diameter (default 1).
    pub diameter: Option<f64>,
    /// Relative width Δr of the uniform diameter distribution (default 0.2).
    pub width: Option<f64>,
    /// Mass density per unit area (mass = density · π r²).
    pub density: Option<f64>,
    /// Alternative to `density`: mass of a grain of the mean diameter.
    pub mass: Option<f64>,
    /// "lattice" (jittered square lattice, default) or "random" (random sequential addition).
    pub placement: Option<Placement>,
    /// y range of the placement region (default: between plates/walls or the whole box).
    pub region_y: Option<[f64; 2]>,
    /// Amplitude of uniformly random initial velocity components (default 0).
    pub velocity: Option<f64>,
    /// Explicitly listed grains (used instead of generation).
    #[serde(default)]
    pub list: Vec<GrainListFile>,
    /// Listed grains read from a LAMMPS data file (`atom_style sphere`, as
    /// `granflow data` writes it): its type-1 atoms in id order, relative to
    /// the scene file. Large states (a settled packing) load with little memory.
    pub data: Option<String>,
    /// A whole state to start from: a LAMMPS data file with every atom (free
    /// grains type 1, plate p type 2 + p), as `granflow run --state-out`
    /// writes it, relative to the scene file; `{seed}` in the path is
    /// replaced by the scene's seed. The free grains are listed grains; each
    /// plate's grains start where the file puts them, with its velocities.
    pub state: Option<String>,
}

/// One explicitly placed grain.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct GrainListFile {
    /// Centre x.
    pub x: f64,
    /// Centre y.
    pub y: f64,
    /// Diameter (default: `grains.diameter`, else 1).
    pub diameter: Option<f64>,
    /// Initial velocity x.
    #[serde(default)]
    pub vx: f64,
    /// Initial velocity y.
    #[serde(default)]
    pub vy: f64,
    /// Initial angular velocity (about z).
    #[serde(default)]
    pub omega: f64,
}

/// `[contact]` (also used for wall contacts unless `[walls]` overrides).
#[derive(Debug, Deserialize, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct ContactFile {
    /// "lammps-hooke" (default: LAMMPS gran/hooke/history) or "liggghts-hooke"
    /// (LIGGGHTS hooke/history from material properties).
    pub model: Option<ModelName>,
    /// liggghts-hooke: Young's modulus.
    pub youngs_modulus: Option<f64>,
    /// liggghts-hooke: Poisson ratio.
    pub poisson_ratio: Option<f64>,
    /// liggghts-hooke: coefficient of restitution.
    pub restitution: Option<f64>,
    /// liggghts-hooke: friction coefficient (alias of `mu`).
    pub friction: Option<f64>,
    /// liggghts-hooke: characteristic velocity.
    pub characteristic_velocity: Option<f64>,
    /// liggghts-hooke: `ktToKnUser on` (kt = 2/7 kn); default false (kt = kn).
    pub kt_to_kn: Option<bool>,
    /// Normal stiffness kn (mg/d); default 2e5.
    pub kn: Option<f64>,
    /// Tangential stiffness kt; default 2/7 kn.
    pub kt: Option<f64>,
    /// Normal damping γn (1/time, multiplied by meff); default 50.
    pub gamma_n: Option<f64>,
    /// Tangential damping γt; default γn/2 (0 if `dampflag = false`).
    pub gamma_t: Option<f64>,
    /// Coulomb friction coefficient μ; default 0.5.
    pub mu: Option<f64>,
    /// LAMMPS dampflag: false sets γt = 0. Default true.
    pub dampflag: Option<bool>,
    /// LAMMPS `limit_damping`: clamp the normal force at ≥ 0. Default false.
    pub limit_damping: Option<bool>,
}

/// `contact.model`: the contact law's name in the file.
#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ModelName {
    /// LAMMPS `gran/hooke/history` (the default).
    LammpsHooke,
    /// LIGGGHTS `hooke/history` from material properties.
    LiggghtsHooke,
}

/// `protocol[i].kind`.
#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum StageKind {
    /// Not recorded.
    Settle,
    /// Recorded at one δ.
    Hold,
    /// Stops over a range of δ, each a settle and a record.
    Ramp,
}

/// `[gravity]`.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct GravityFile {
    /// Magnitude (default 1 = g), pointing along −y.
    pub g: Option<f64>,
}

/// `[walls]`: flat walls at y = ylo and/or y = yhi.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct WallsFile {
    /// Lower wall position.
    pub ylo: Option<f64>,
    /// Upper wall position.
    pub yhi: Option<f64>,
    /// Wall contact law (default: `[contact]`).
    pub contact: Option<ContactFile>,
}

/// `[[plates]]`: a straight chain of glued grains along x at height `y`.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct PlateFile {
    /// Name used in outputs ("bottom", "top").
    pub name: String,
    /// Height of the chain's centre line.
    pub y: f64,
    /// Diameter of the plate grains.
    pub diameter: f64,
    /// Centre spacing of plate grains (default = diameter); Lx must be a multiple.
    pub spacing: Option<f64>,
    /// Mass per plate grain (default: grain density · π r²).
    pub grain_mass: Option<f64>,
    /// Driving of the x component.
    pub drive_x: DriveFile,
    /// Driving of the y component.
    pub drive_y: DriveFile,
}

/// Per-component plate driving.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields, tag = "mode", rename_all = "lowercase")]
pub enum DriveFile {
    /// Free: moves under the total contact force plus an applied total force
    /// `force + per_delta·δ + (pressure + shear·δ)·P_ext·Lx` (LAMMPS `fix aveforce`).
    Force {
        /// Applied total force on the plate.
        #[serde(default)]
        force: f64,
        /// Added total force per unit of the protocol's δ.
        #[serde(default)]
        per_delta: f64,
        /// Added total force in units of P_ext·Lx (e.g. −1 on a top plate).
        #[serde(default)]
        pressure: f64,
        /// Added total force per unit δ in units of P_ext·Lx (±1: the Letter's F1 = −F2 = δ P_ext Lx).
        #[serde(default)]
        shear: f64,
    },
    /// Held at rest (`fix setforce 0`). A struct variant without fields, so
    /// that a key beside `mode` is refused as unknown (a unit variant of an
    /// internally tagged enum would ignore it).
    Fixed {},
    /// Prescribed velocity (`fix move linear`).
    Velocity {
        /// The velocity component.
        value: f64,
    },
}

/// `[[protocol]]`: one stage.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct StageFile {
    /// "settle" (not recorded), "hold" (recorded) or "ramp" (stops, each settle + record).
    pub kind: StageKind,
    /// Duration of settle/hold stages (time units).
    pub duration: Option<f64>,
    /// Driving parameter δ of settle/hold stages (default 0).
    pub delta: Option<f64>,
    /// Ramp: explicit list of δ values.
    pub deltas: Option<Vec<f64>>,
    /// Ramp: first δ.
    pub from: Option<f64>,
    /// Ramp: turning δ.
    pub to: Option<f64>,
    /// Ramp: increment.
    pub step: Option<f64>,
    /// Ramp: ramp back down to this δ after reaching `to`.
    pub back_to: Option<f64>,
    /// Ramp: settle time per stop.
    pub settle: Option<f64>,
    /// Ramp: recording time per stop.
    pub record: Option<f64>,
    /// Dump cadence in steps while recording (0 = no dumps).
    pub dump_every: Option<u64>,
    /// Extra frames before each sample for contact-age reconstruction:
    /// `[frames, spacing]` dumps at steps S − (frames−1)·spacing, ..., S − spacing, S
    /// for every multiple S of `dump_every`.
    pub burst: Option<[u64; 2]>,
    /// Thermo cadence in steps (default 1000).
    pub thermo_every: Option<u64>,
}

/// `[output]`.
#[derive(Debug, Deserialize, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct OutputFile {
    /// Write the per-contact dump (default true).
    pub contacts: Option<bool>,
    /// Write a final frame at the end of the run even if not on the cadence (default true).
    pub final_frame: Option<bool>,
    /// Per-contact forces in the contact dump: "applied" (default: the forces
    /// of the step, half-step velocities) or "single" (as LAMMPS `compute
    /// pair/local` reports them: end-of-step velocities, stored history).
    pub contact_values: Option<ContactValues>,
}

/// `[neighbor]`.
#[derive(Debug, Deserialize, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct NeighborFile {
    /// Verlet skin in d (default 0.3 × mean diameter).
    pub skin: Option<f64>,
}
