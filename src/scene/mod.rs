//! Typed scene description: a TOML file ([`file::SceneFile`]) validated once
//! into a [`Scene`]. The engine, the deck writers and the measurement code
//! only ever see a `Scene`.

pub mod derived;
pub mod file;
mod validate;

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};

pub use validate::validate;

/// Parse TOML text and merge it over its `extends` chain. Returns the merged
/// table and the chain of files (this one first).
fn resolve(text: &str, path: &Path, depth: usize) -> Result<(toml::Value, Vec<PathBuf>)> {
    let parse_err = |message: String| Error::SceneParse {
        file: path.to_path_buf(),
        message,
    };
    let mut value: toml::Value = toml::from_str(text).map_err(|e| {
        parse_err(format!(
            "{}\n  hint: every key is listed in docs/scenes.md",
            e.to_string().trim_end()
        ))
    })?;
    anchor_data_paths(&mut value, path);
    let parent = match value.as_table_mut().and_then(|t| t.remove("extends")) {
        None => return Ok((value, vec![path.to_path_buf()])),
        Some(toml::Value::String(p)) => p,
        Some(other) => {
            return Err(parse_err(format!(
                "`extends` must be a path string, got {}",
                other.type_str()
            )))
        }
    };
    if depth >= 8 {
        return Err(parse_err(
            "`extends` chain deeper than 8 files (a cycle?)".into(),
        ));
    }
    let parent_path = path.parent().unwrap_or(Path::new(".")).join(&parent);
    let parent_text = std::fs::read_to_string(&parent_path).map_err(|e| {
        parse_err(format!(
            "`extends = {parent:?}`: cannot read {} ({e}); the path is relative to this file",
            parent_path.display()
        ))
    })?;
    let (mut base, mut chain) = resolve(&parent_text, &parent_path, depth + 1)?;
    merge(&mut base, value);
    chain.insert(0, path.to_path_buf());
    Ok((base, chain))
}

/// Make `grains.data` and `grains.state` absolute, relative to the file that
/// names them: a scene that `extends` it (a seeded copy in a run directory)
/// or its resolved text then loads the same files from anywhere.
fn anchor_data_paths(value: &mut toml::Value, path: &Path) {
    let dir = path.parent().unwrap_or(Path::new("."));
    let Some(g) = value.get_mut("grains").and_then(|g| g.as_table_mut()) else {
        return;
    };
    for key in ["data", "state"] {
        if let Some(toml::Value::String(d)) = g.get_mut(key) {
            let abs = dir.join(&*d);
            *d = std::path::absolute(&abs)
                .unwrap_or(abs)
                .to_string_lossy()
                .into_owned();
        }
    }
}

/// Deep-merge `over` into `base`: tables key by key, anything else replaced.
fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Which contact law a [`ContactParams`] describes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum ContactModel {
    /// LAMMPS `gran/hooke/history`: global kn, kt, γn·meff, γt·meff.
    LammpsHooke,
    /// LIGGGHTS 3.8 `gran model hooke tangential history`: kn, kt, γn, γt per
    /// pair from material properties, R*, m* (see [`LiggghtsMaterial`]).
    LiggghtsHooke(LiggghtsMaterial),
}

/// Material parameters of the LIGGGHTS Hooke model (one material for all
/// grains, plates and walls). Source: LIGGGHTS-PUBLIC 3.8.0
/// `src/normal_model_hooke.h`, `src/tangential_model_history.h`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LiggghtsMaterial {
    /// Young's modulus Y.
    pub youngs_modulus: f64,
    /// Poisson ratio ν.
    pub poisson_ratio: f64,
    /// Coefficient of restitution e.
    pub restitution: f64,
    /// Characteristic velocity V_char.
    pub characteristic_velocity: f64,
    /// `ktToKnUser on`: kt = 0.285714286 kn (else kt = kn).
    pub kt_to_kn: bool,
}

/// Per-pair coefficients of the LIGGGHTS Hooke model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiggghtsPair {
    /// Normal stiffness.
    pub kn: f64,
    /// Tangential stiffness.
    pub kt: f64,
    /// Normal damping (mass/time: F = kn δ − γn vn).
    pub gamma_n: f64,
    /// Tangential damping (mass/time).
    pub gamma_t: f64,
}

impl LiggghtsMaterial {
    /// Effective modulus Y* of two grains of this material: 1/Y* = 2 (1 − ν²)/Y
    /// (LIGGGHTS `createYeff`).
    pub fn y_eff(&self) -> f64 {
        let nu = self.poisson_ratio;
        let y = self.youngs_modulus;
        1.0 / ((1.0 - nu * nu) / y + (1.0 - nu * nu) / y)
    }

    /// kn, kt, γn, γt for effective radius `reff` and mass `meff`, in the
    /// operation order of `NormalModel<HOOKE>::surfacesIntersect`.
    pub fn pair(&self, reff: f64, meff: f64) -> LiggghtsPair {
        let y_eff = self.y_eff();
        let sqrtval = reff.sqrt();
        let v = self.characteristic_velocity;
        let kn =
            16. / 15. * sqrtval * y_eff * (15. * meff * v * v / (16. * sqrtval * y_eff)).powf(0.2);
        let kt = if self.kt_to_kn { kn * 0.285714286 } else { kn };
        let log_e = self.restitution.ln();
        let pi = std::f64::consts::PI;
        let gamma_n = (4. * meff * kn / (1. + (pi / log_e) * (pi / log_e))).sqrt();
        LiggghtsPair {
            kn,
            kt,
            gamma_n,
            gamma_t: gamma_n,
        }
    }
}

/// Parameters of the contact law. For [`ContactModel::LammpsHooke`] these are
/// LAMMPS `gran/hooke/history`'s (docs/reference.md); for
/// [`ContactModel::LiggghtsHooke`] kn, kt, γn, γt hold the values of a pair of
/// mean grains (for reports and the dt check) and the engine computes them
/// per pair.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ContactParams {
    /// Contact law.
    pub model: ContactModel,
    /// Normal stiffness kn.
    pub kn: f64,
    /// Tangential stiffness kt.
    pub kt: f64,
    /// Normal damping γn (multiplied by meff).
    pub gamma_n: f64,
    /// Tangential damping γt (multiplied by meff).
    pub gamma_t: f64,
    /// Friction coefficient μ.
    pub mu: f64,
    /// Clamp the normal force at ≥ 0 (LAMMPS `limit_damping`, LIGGGHTS `limitForce`).
    pub limit_damping: bool,
}

impl ContactParams {
    /// The Silbert-type default (docs/scenes.md): kn = 2e5, kt = 2/7 kn, γn = 50, γt = γn/2, μ = 0.5.
    pub const SILBERT: ContactParams = ContactParams {
        model: ContactModel::LammpsHooke,
        kn: 2.0e5,
        kt: 2.0e5 * 2.0 / 7.0,
        gamma_n: 50.0,
        gamma_t: 25.0,
        mu: 0.5,
        limit_damping: false,
    };

    /// Duration and restitution of a head-on contact between bodies of
    /// effective mass `meff` (docs/physics.md §2.7).
    pub fn collision(&self, meff: f64) -> Collision {
        let omega0_sq = self.kn / meff;
        let omega_d_sq = omega0_sq - self.gamma_n * self.gamma_n / 4.0;
        if omega_d_sq <= 0.0 {
            return Collision {
                contact_time: f64::INFINITY,
                restitution: 0.0,
                overdamped: true,
            };
        }
        let t_c = std::f64::consts::PI / omega_d_sq.sqrt();
        Collision {
            contact_time: t_c,
            restitution: (-self.gamma_n * t_c / 2.0).exp(),
            overdamped: false,
        }
    }
}

/// Analytic head-on collision of the linear spring-dashpot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Collision {
    /// t_c = π / sqrt(kn/meff − γn²/4).
    pub contact_time: f64,
    /// e = exp(−γn t_c / 2).
    pub restitution: f64,
    /// γn ≥ 2 sqrt(kn/meff): no rebound.
    pub overdamped: bool,
}

/// Simulation domain: periodic in x, `[ylo, yhi]` in y.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Domain {
    /// Periodic length along x (box spans [0, lx)).
    pub lx: f64,
    /// Lower y bound.
    pub ylo: f64,
    /// Upper y bound.
    pub yhi: f64,
    /// y periodic too.
    pub periodic_y: bool,
}

impl Domain {
    /// Height of the box.
    pub fn ly(&self) -> f64 {
        self.yhi - self.ylo
    }
}

/// How grains are placed initially (`grains.placement`: "lattice" or
/// "random"; serialized by variant name, which the scene hash keeps).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, Deserialize)]
#[serde(rename_all(deserialize = "lowercase"))]
pub enum Placement {
    /// Jittered square lattice filling the region row by row.
    Lattice,
    /// Random sequential addition without overlap.
    Random,
}

/// One initial grain.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GrainInit {
    /// Centre.
    pub x: [f64; 2],
    /// Radius.
    pub radius: f64,
    /// Velocity.
    pub v: [f64; 2],
    /// Angular velocity.
    pub omega: f64,
}

/// The flowing grains of a scene.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum GrainSet {
    /// Generated from the seed.
    Generated {
        /// Number of grains.
        count: usize,
        /// Mean diameter.
        diameter: f64,
        /// Relative width Δr of the uniform diameter distribution.
        width: f64,
        /// Placement algorithm.
        placement: Placement,
        /// y range of placement.
        region_y: [f64; 2],
        /// Amplitude of random initial velocities.
        velocity: f64,
    },
    /// Listed explicitly.
    Listed(Vec<GrainInit>),
}

/// Driving of one component of a plate's motion.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Drive {
    /// Moves under contact forces plus applied total force `force + per_delta·δ`.
    Force {
        /// Constant applied total force.
        force: f64,
        /// Added total force per unit δ.
        per_delta: f64,
    },
    /// At rest.
    Fixed,
    /// Prescribed velocity.
    Velocity(f64),
}

impl Drive {
    /// Applied total force at driving parameter `delta` (zero unless `Force`).
    pub fn applied_force(&self, delta: f64) -> f64 {
        match *self {
            Drive::Force { force, per_delta } => force + per_delta * delta,
            _ => 0.0,
        }
    }
}

/// A rough plate: a straight chain of `count` glued grains.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Plate {
    /// Name.
    pub name: String,
    /// Height of its centre line.
    pub y: f64,
    /// Plate-grain radius.
    pub radius: f64,
    /// Centre spacing.
    pub spacing: f64,
    /// Number of grains (lx / spacing).
    pub count: usize,
    /// Mass of one plate grain.
    pub grain_mass: f64,
    /// x and y driving.
    pub drive: [Drive; 2],
    /// Where its grains start, in order, when the scene starts from a state
    /// (`grains.state`); otherwise a row at `y` with centres at
    /// (k + 1/2)·spacing, at rest but for prescribed velocities.
    pub start: Option<Vec<GrainInit>>,
}

impl Plate {
    /// The plate's grains at the start: the state's, else the row at `y`.
    pub fn start_grains(&self) -> Vec<GrainInit> {
        match &self.start {
            Some(s) => s.clone(),
            None => (0..self.count)
                .map(|k| GrainInit {
                    x: [(k as f64 + 0.5) * self.spacing, self.y],
                    radius: self.radius,
                    v: [0.0; 2],
                    omega: 0.0,
                })
                .collect(),
        }
    }
}

/// Flat walls (LAMMPS `fix wall/gran hooke/history ... yplane lo hi`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Walls {
    /// Lower plane.
    pub ylo: Option<f64>,
    /// Upper plane.
    pub yhi: Option<f64>,
    /// Contact law for grain–wall contacts (meff = grain mass).
    pub contact: ContactParams,
}

/// What a protocol segment is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentKind {
    /// Not recorded.
    Settle,
    /// Recorded.
    Record,
}

/// One protocol segment: a fixed δ for `steps` steps, one LAMMPS `run`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Segment {
    /// Index of the stage in the scene file.
    pub stage: usize,
    /// Stop number within a ramp stage.
    pub stop: Option<usize>,
    /// Settle or record.
    pub kind: SegmentKind,
    /// Driving parameter δ.
    pub delta: f64,
    /// Number of steps.
    pub steps: u64,
    /// Dump cadence (steps), 0 for none: the sample frames.
    pub dump_every: u64,
    /// Age-reconstruction burst before each sample: (frames, spacing).
    pub burst: Option<(u64, u64)>,
    /// Thermo cadence (steps).
    pub thermo_every: u64,
}

/// Per-contact force values written to the native contact dump
/// (`output.contact_values`: "applied" or "single").
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactValues {
    /// The forces applied in the step (half-step velocities, history after
    /// this step's update).
    Applied,
    /// LAMMPS `compute pair/local` values (`single()`: end-of-step
    /// velocities, stored history); `age` and `sliding` columns as applied.
    Single,
}

/// A validated scene. Construct with [`Scene::load`] or [`Scene::from_toml`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Scene {
    /// Name (file stem unless given).
    pub name: String,
    /// The file it came from.
    pub source: PathBuf,
    /// Time step.
    pub dt: f64,
    /// Seed of the initial state.
    pub seed: u64,
    /// Box.
    pub domain: Domain,
    /// Flowing grains.
    pub grains: GrainSet,
    /// Mass per unit area: m = density · π r².
    pub density: f64,
    /// Grain–grain and grain–plate contacts.
    pub contact: ContactParams,
    /// Gravity magnitude along −y on free grains.
    pub gravity: Option<f64>,
    /// Flat walls.
    pub walls: Option<Walls>,
    /// Plates.
    pub plates: Vec<Plate>,
    /// The protocol as a flat list of segments.
    pub segments: Vec<Segment>,
    /// Write the per-contact dump.
    pub dump_contacts: bool,
    /// External pressure P_ext, if the scene declares it.
    pub p_ext: Option<f64>,
    /// Which per-contact force values the native contact dump holds.
    pub contact_values: ContactValues,
    /// Neighbour skin.
    pub skin: f64,
}

/// A plate name as the reference decks' group and fix ids take it: every
/// character but ASCII letters and digits becomes `_`. Validation refuses
/// two plates whose names give the same id (a second `group` of one name
/// would add to the first, and a fix of the same id replace the other's).
pub fn deck_id(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

/// Is a frame due at global step `step` on a schedule of samples every
/// `every` steps, each preceded by an optional burst of (frames − 1) frames
/// spaced `spacing` steps? (`every` = 0: never.)
pub fn on_schedule(every: u64, burst: Option<(u64, u64)>, step: u64) -> bool {
    if every == 0 {
        return false;
    }
    let r = step % every;
    match burst {
        None => r == 0,
        Some((frames, spacing)) => {
            let back = (every - r) % every;
            back.is_multiple_of(spacing) && back / spacing < frames
        }
    }
}

impl Segment {
    /// Is a frame dumped at global step `step`? Samples at multiples of
    /// `dump_every`; with a burst also the `frames − 1` steps spaced
    /// `spacing` before each sample.
    pub fn dumps_at(&self, step: u64) -> bool {
        self.kind == SegmentKind::Record && on_schedule(self.dump_every, self.burst, step)
    }

    /// Is `step` a sample frame (not only a burst frame)?
    pub fn samples_at(&self, step: u64) -> bool {
        self.kind == SegmentKind::Record
            && self.dump_every > 0
            && step.is_multiple_of(self.dump_every)
    }
}

impl Scene {
    /// The prescribed x-velocity of the first velocity-driven plate (0 when
    /// no plate is velocity-driven in x).
    pub fn plate_velocity(&self) -> f64 {
        self.plates
            .iter()
            .find_map(|p| match p.drive[0] {
                Drive::Velocity(v) => Some(v),
                _ => None,
            })
            .unwrap_or(0.0)
    }

    /// The scene file with its `extends` chain merged in and `name` filled
    /// in: a self-contained TOML that loads to the same [`Scene`] (written
    /// into run directories as `scene.toml`).
    pub fn resolved_text(path: &Path) -> Result<String> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let scene = Scene::from_toml(&text, path)?;
        let (mut value, _) = resolve(&text, path, 0)?;
        if let Some(t) = value.as_table_mut() {
            // data paths are absolute already (`anchor_data_paths`)
            t.insert("name".into(), toml::Value::String(scene.name.clone()));
        }
        toml::to_string(&value).map_err(|e| Error::SceneParse {
            file: path.to_path_buf(),
            message: format!("cannot write the resolved scene: {e}"),
        })
    }

    /// Read and validate a scene file (resolving `extends`).
    pub fn load(path: &Path) -> Result<Scene> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Scene::from_toml(&text, path)
    }

    /// Parse and validate scene text; `path` names it in errors and anchors a
    /// relative `extends`.
    pub fn from_toml(text: &str, path: &Path) -> Result<Scene> {
        let (value, chain) = resolve(text, path, 0)?;
        let origin = if chain.len() > 1 {
            format!(
                " (extends {})",
                chain[1..]
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(" → ")
            )
        } else {
            String::new()
        };
        // A file without `extends` is parsed from its text, so that errors
        // carry line and column.
        let parsed = if chain.len() == 1 {
            toml::from_str::<file::SceneFile>(text)
        } else {
            file::SceneFile::deserialize(value)
        };
        let raw = parsed.map_err(|e| Error::SceneParse {
            file: path.to_path_buf(),
            message: format!(
                "{}{origin}\n  hint: every key is listed in docs/scenes.md",
                e.to_string().trim_end()
            ),
        })?;
        validate(raw, path)
    }

    /// Total protocol steps.
    pub fn total_steps(&self) -> u64 {
        self.segments.iter().map(|s| s.steps).sum()
    }

    /// Number of flowing grains.
    pub fn grain_count(&self) -> usize {
        match &self.grains {
            GrainSet::Generated { count, .. } => *count,
            GrainSet::Listed(list) => list.len(),
        }
    }

    /// Total number of grains including plate grains.
    pub fn total_grains(&self) -> usize {
        self.grain_count() + self.plates.iter().map(|p| p.count).sum::<usize>()
    }

    /// Smallest and largest flowing-grain radius. For listed grains (a
    /// state) a pass over all of them: call it once, not per grain.
    pub fn radius_range(&self) -> (f64, f64) {
        match &self.grains {
            GrainSet::Generated {
                diameter, width, ..
            } => (
                0.5 * diameter * (1.0 - width / 2.0),
                0.5 * diameter * (1.0 + width / 2.0),
            ),
            GrainSet::Listed(list) => list.iter().fold((f64::INFINITY, 0.0), |(lo, hi), g| {
                (lo.min(g.radius), hi.max(g.radius))
            }),
        }
    }

    /// Mass of a flowing grain of radius `r`.
    pub fn grain_mass(&self, r: f64) -> f64 {
        self.density * crate::math::grain_volume(r)
    }
}
