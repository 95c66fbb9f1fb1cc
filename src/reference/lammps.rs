//! LAMMPS decks (`pair_style gran/hooke/history`, 29 Sep 2021) reproducing a
//! native run: same initial state (data file with bit-exact masses), same
//! contact law, plates, walls, gravity, protocol segments and dump cadence.
//! Semantics: docs/reference.md; each detail relied upon is confirmed by a
//! deck in `tests/suite/lammps_details.rs`.

use std::fmt::Write as _;

use crate::engine::System;
use crate::error::Result;
use crate::scene::{ContactModel, ContactParams, Drive, Scene, SegmentKind};

use super::{
    burst_at_setup, burst_only_formula, next_dump_formula, num, output_plan, samples_only,
    SegmentOutput, CONTACT_DUMP, DATA_FILE, GRAIN_DUMP,
};
use crate::dump::CONTACT_IDS_DUMP;

/// `dump custom` keywords, in the order of [`crate::dump::GRAIN_COLUMNS`].
pub const GRAIN_DUMP_KEYWORDS: &str = "id type x y vx vy omegaz radius mass fx fy tqz";

/// The grain columns a statistical run reads: the measurement's
/// (`measure::files`: id type x y vx vy radius mass) and the output check's
/// (`reference::check`: omegaz for the rotational energy).
pub const MEASURED_GRAIN_KEYWORDS: &str = "id type x y vx vy omegaz radius mass";

/// Which columns a deck's dumps hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Columns {
    /// Every column of the native dumps (trajectory comparisons).
    #[default]
    All,
    /// Only what the measurement and the output check read (statistical
    /// runs): no forces and torques per grain, no |ft| per contact.
    Measured,
}

/// How a deck applies the force on force-driven plates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlateForces {
    /// `fix aveforce` with the per-grain value (F + P·δ)/N as a number,
    /// redefined (in place: same fix ID, same position in the fix list)
    /// when δ changes between segments; nothing is evaluated per step.
    #[default]
    Constants,
    /// `fix aveforce v_name` with an equal-style variable of `v_delta`,
    /// evaluated by LAMMPS at every step (the LIGGGHTS decks' form).
    Variables,
}

/// Choices of a generated deck that do not change its physics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeckOptions {
    /// Dump columns.
    pub columns: Columns,
    /// Plate force form (LAMMPS decks; LIGGGHTS decks always use variables).
    pub plate_forces: PlateForces,
    /// Floats in the dumps as C99 hexadecimal (`%a`: exact, and about half
    /// the formatting cost of `%.17g` in LAMMPS, docs/reference.md) instead
    /// of 17 significant digits (LAMMPS decks).
    pub hex_floats: bool,
    /// Leave out the fixes that change no bit of the trajectory (LAMMPS
    /// decks): `fix enforce2d` (in 2D every z component of position,
    /// velocity, force and the x, y components of spin and torque stay
    /// exactly 0 without it) and the integrator and `fix setforce` of a
    /// plate held in x and y at rest (it never moves, as in the native
    /// engine). The same trajectory bit for bit: the measured columns'
    /// dumps are byte-identical (tests/suite/lammps_details.rs); only a held
    /// plate's dumped force becomes its contact force instead of 0, which
    /// [`Columns::Measured`] does not hold. 7–10 % of LAMMPS' loop on the
    /// thick layer (docs/reference.md).
    pub trim_fixes: bool,
    /// LAMMPS' default spatial sorting of atoms (every 1000 steps) instead
    /// of `sort 0 0.0`. Sorting reorders local indices, so force sums run
    /// in another order than the native engine's: trajectories part from
    /// it at round-off and then chaotically, which a statistical run does
    /// not need (its records stay bit-reproducible run to run with the same
    /// binary and rank count). Faster on large layers (docs/reference.md).
    pub atom_sort: bool,
    /// The grain dump in LAMMPS' binary format, one file per recorded
    /// segment ([`super::binary_grain_dump`]): the doubles themselves, so
    /// exact like `%a`, and no formatting at all. 62 % of the relaxation
    /// run's Output section (docs/reference.md). `dump local` has no binary
    /// form: the contact dump stays text.
    pub binary_grains: bool,
}

/// Grains from which a statistical deck sorts atoms: sorting took 6 % off
/// LAMMPS' loop on the 5,100-atom thick layer and nothing on the 550-atom
/// Couette cell, whose per-atom arrays stay in cache in any order
/// (docs/reference.md). Below it, a statistical run keeps the unsorted
/// trajectory (and so the records it had).
pub const SORT_MIN_GRAINS: usize = 2000;

impl DeckOptions {
    /// The options of a statistical run: measured columns only, binary grain
    /// dumps and hex floats in the contact dump, no fix that changes no bit (atoms unsorted: see [`Self::measurement_for`]).
    pub fn measurement() -> Self {
        DeckOptions {
            columns: Columns::Measured,
            hex_floats: true,
            trim_fixes: true,
            binary_grains: true,
            ..Self::default()
        }
    }

    /// [`Self::measurement`] for `scene`, with atom sorting on from
    /// [`SORT_MIN_GRAINS`] grains, where it pays.
    pub fn measurement_for(scene: &Scene) -> Self {
        DeckOptions {
            atom_sort: scene.total_grains() >= SORT_MIN_GRAINS,
            ..Self::measurement()
        }
    }
}

/// ID of the `compute pair/local` of the contact dump.
pub const PAIR_COMPUTE: &str = "gf_pair";
/// ID of the `compute property/local` of the contact dump.
pub const PROP_COMPUTE: &str = "gf_ids";
/// ID of the `compute property/local` of the ids-only burst frames: its
/// own compute, so that the contact dump's two computes are invoked at the
/// same steps, as `dump local` needs. A compute's occasional neighbour
/// list is built at its first invocation after a reneighbouring; with
/// `gf_ids` shared, its list dated from a burst frame and `gf_pair`'s from
/// the sample, and the counts could differ ("Dump local count is not
/// consistent across input fields", relax-p20-quick seeds 2 and 3).
pub const BURST_COMPUTE: &str = "gf_burst_ids";

/// LAMMPS column names of the contact dump and the native names they map to
/// (`dump local` has no `colname` in this LAMMPS version).
pub const CONTACT_ALIASES: &[(&str, &str)] = &[
    ("c_gf_ids[1]", "id1"),
    ("c_gf_ids[2]", "id2"),
    ("c_gf_pair[1]", "dist"),
    ("c_gf_pair[2]", "fn"),
    ("c_gf_pair[3]", "ftx"),
    ("c_gf_pair[4]", "fty"),
    ("c_gf_pair[5]", "ft"),
];

/// Column names of the ids-only burst frames ([`BURST_COMPUTE`]) and the
/// native names they map to.
pub const BURST_ALIASES: &[(&str, &str)] =
    &[("c_gf_burst_ids[1]", "id1"), ("c_gf_burst_ids[2]", "id2")];

/// The mass LAMMPS assigns to a grain read from an `atom_style sphere` data
/// file: density · (4π/3 · r · r · r), in that operation order
/// (`AtomVecSphere::data_atom_post`, also in 2D).
pub fn sphere_mass(density: f64, radius: f64) -> f64 {
    density * (4.0 * std::f64::consts::PI / 3.0 * radius * radius * radius)
}

/// A density for which [`sphere_mass`] gives exactly `mass` (searched over
/// neighbouring doubles; falls back to the nearest one).
pub fn exact_density(mass: f64, radius: f64) -> f64 {
    exact_density_for(mass, radius, sphere_mass)
}

/// A density for which `rule(density, radius)` gives exactly `mass`.
pub fn exact_density_for(mass: f64, radius: f64, rule: fn(f64, f64) -> f64) -> f64 {
    let rho0 = mass / rule(1.0, radius);
    let sphere_mass = rule;
    let mut best = rho0;
    let mut best_err = (sphere_mass(rho0, radius) - mass).abs();
    let mut lo = rho0;
    let mut hi = rho0;
    for _ in 0..8 {
        lo = f64::from_bits(lo.to_bits() - 1);
        hi = f64::from_bits(hi.to_bits() + 1);
        for c in [lo, hi] {
            let e = (sphere_mass(c, radius) - mass).abs();
            if e < best_err {
                best = c;
                best_err = e;
            }
        }
        if best_err == 0.0 {
            break;
        }
    }
    best
}

/// `set atom ID mass M` lines for grains whose mass no data-file density
/// reproduces exactly under `rule` (the product density · volume can skip
/// doubles); `set mass` assigns the per-atom mass directly.
pub(crate) fn mass_fixes(sys: &System, rule: fn(f64, f64) -> f64) -> String {
    let g = &sys.grains;
    let mut s = String::new();
    for i in 0..g.len() {
        let (m, r) = (g.mass[i], g.radius[i]);
        if rule(exact_density_for(m, r, rule), r) != m {
            let _ = writeln!(s, "set atom {} mass {}", i + 1, num(m));
        }
    }
    s
}

/// The data file (`atom_style sphere`) of the native initial state: ids in
/// native index order, types 1 (free) and 2 + p (plate p), exact masses,
/// velocities and spins.
pub fn data_file(scene: &Scene, sys: &System, source: &str) -> String {
    data_file_with(scene, sys, source, exact_density)
}

/// [`data_file`] with an engine's density rule.
pub(crate) fn data_file_with(
    scene: &Scene,
    sys: &System,
    source: &str,
    density: fn(f64, f64) -> f64,
) -> String {
    let g = &sys.grains;
    let d = &scene.domain;
    let mut s = String::new();
    let _ = writeln!(s, "LAMMPS data file written by granflow from {source}\n");
    let _ = writeln!(
        s,
        "{} atoms\n{} atom types\n",
        g.len(),
        1 + scene.plates.len()
    );
    let _ = writeln!(s, "{} {} xlo xhi", num(0.0), num(d.lx));
    let _ = writeln!(s, "{} {} ylo yhi", num(d.ylo), num(d.yhi));
    let _ = writeln!(s, "{} {} zlo zhi\n", num(-0.5), num(0.5));
    let _ = writeln!(s, "Atoms # sphere\n");
    for i in 0..g.len() {
        let r = g.radius[i];
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} 0.0",
            i + 1,
            g.group[i].atom_type(),
            num(2.0 * r),
            num(density(g.mass[i], r)),
            num(g.x[i].x),
            num(g.x[i].y)
        );
    }
    let _ = writeln!(s, "\nVelocities\n");
    for i in 0..g.len() {
        let _ = writeln!(
            s,
            "{} {} {} 0.0 0.0 0.0 {}",
            i + 1,
            num(g.v[i].x),
            num(g.v[i].y),
            num(g.omega[i])
        );
    }
    s
}

/// The six `gran/hooke/history` arguments (kt and γt explicit, dampflag 1)
/// and `limit_damping` if set.
pub fn hooke_args(p: &ContactParams) -> String {
    let mut s = format!(
        "{} {} {} {} {} 1",
        num(p.kn),
        num(p.kt),
        num(p.gamma_n),
        num(p.gamma_t),
        num(p.mu)
    );
    if p.limit_damping {
        s.push_str(" limit_damping");
    }
    s
}

/// Per plate of `sys`: held in x and y with every grain at rest. Such a
/// plate never moves in either engine (a held component keeps its
/// velocity), so LAMMPS needs no integrator or `fix setforce` for it.
fn still_plates(sys: &System) -> Vec<bool> {
    sys.plates
        .iter()
        .map(|b| {
            b.spec.drive.iter().all(|d| *d == Drive::Fixed)
                && sys.grains.v[b.range.clone()]
                    .iter()
                    .all(|v| v[0] == 0.0 && v[1] == 0.0)
        })
        .collect()
}

/// Group name of plate `p`.
pub fn plate_group(scene: &Scene, p: usize) -> String {
    format!("plate_{}", crate::scene::deck_id(&scene.plates[p].name))
}

/// Commands shared by the LAMMPS and LIGGGHTS decks: plate integration and
/// driving, δ variables. `integrate_free` and `interactions` are the
/// engine-specific parts, inserted in LAMMPS' fix order (integrators,
/// gravity, walls, plate forces, enforce2d).
pub(crate) struct Common<'a> {
    pub scene: &'a Scene,
    pub forces: PlateForces,
    /// Per plate: held in x and y and at rest, so it needs no fix at all
    /// (only when the deck trims fixes, [`DeckOptions::trim_fixes`]).
    pub still: Vec<bool>,
}

/// The per-grain force LAMMPS' `fix aveforce` adds for a plate component
/// driven by a total `force + per_delta·δ` over `n` grains, in the
/// operation order of the equal-style variable `(F+P*v_delta)/N` that
/// [`PlateForces::Variables`] writes (same bits; tests/suite/lammps_details.rs).
pub fn plate_force(force: f64, per_delta: f64, delta: f64, n: usize) -> f64 {
    (force + per_delta * delta) / n as f64
}

/// `fix nve` of the plate groups `groups`: the group's own fix for one,
/// one fix on their union (`plates_nve`) for several.
fn write_plates_nve(s: &mut String, groups: &[String]) {
    match groups {
        [] => {}
        [one] => {
            let _ = writeln!(s, "fix {one}_nve {one} nve");
        }
        many => {
            let _ = writeln!(s, "group plates_nve union {}", many.join(" "));
            let _ = writeln!(s, "fix plates_nve plates_nve nve");
        }
    }
}

impl Common<'_> {
    /// Groups by type.
    pub fn groups(&self, s: &mut String) {
        let _ = writeln!(s, "group free type 1");
        for p in 0..self.scene.plates.len() {
            let _ = writeln!(s, "group {} type {}", plate_group(self.scene, p), 2 + p);
        }
    }

    /// `neigh_modify exclude` of plate–plate pairs within one plate.
    pub fn excludes(&self) -> String {
        (0..self.scene.plates.len())
            .map(|p| format!(" exclude type {} {}", 2 + p, 2 + p))
            .collect()
    }

    /// Plate integrators: `fix move linear` for prescribed components (NULL
    /// ones integrated as `fix nve`), else `fix nve` (plates never spin).
    /// Two or more `fix nve` plates share one fix on their union group, at
    /// the first one's place: each fix loops over every atom, and the
    /// plates' atoms are disjoint, so one fix gives the same bits for less
    /// (docs/reference.md, "What the decks cost LAMMPS").
    pub fn plate_integrators(&self, s: &mut String) {
        let moves = |p: usize| {
            let d = &self.scene.plates[p].drive;
            d.iter().any(|c| matches!(c, Drive::Velocity(_)))
        };
        let live = || (0..self.scene.plates.len()).filter(|&p| !self.is_still(p));
        let nve: Vec<String> = live()
            .filter(|&p| !moves(p))
            .map(|p| plate_group(self.scene, p))
            .collect();
        for p in live() {
            let grp = plate_group(self.scene, p);
            if !moves(p) {
                // the nve plates' one fix, where the first of them stands
                if nve.first() == Some(&grp) {
                    write_plates_nve(s, &nve);
                }
                continue;
            }
            let f = |c: usize| match self.scene.plates[p].drive[c] {
                Drive::Velocity(v) => num(v),
                _ => "NULL".to_string(),
            };
            let _ = writeln!(
                s,
                "fix {grp}_move {grp} move linear {} {} 0.0 units box",
                f(0),
                f(1)
            );
        }
    }

    /// Per-grain plate forces (`fix aveforce` adds the value to every
    /// grain: total/N), then `fix setforce` for held components; with
    /// [`PlateForces::Variables`] first the δ variable.
    pub fn plate_forces(&self, s: &mut String) {
        let delta = self.first_delta();
        if self.forces == PlateForces::Variables {
            let _ = writeln!(s, "variable delta equal {}", num(delta));
        }
        for (p, plate) in self.scene.plates.iter().enumerate() {
            let grp = plate_group(self.scene, p);
            if self.forces == PlateForces::Variables {
                for (c, axis) in ["x", "y"].iter().enumerate() {
                    if let Drive::Force { force, per_delta } = plate.drive[c] {
                        let _ = writeln!(
                            s,
                            "variable {grp}_f{axis} equal ({}+{}*v_delta)/{}",
                            num(force),
                            num(per_delta),
                            plate.count
                        );
                    }
                }
            }
            self.aveforce(p, delta, s);
            let set: Vec<&str> = plate
                .drive
                .iter()
                .map(|d| if *d == Drive::Fixed { "0.0" } else { "NULL" })
                .collect();
            if plate.drive.contains(&Drive::Fixed) && !self.is_still(p) {
                let _ = writeln!(
                    s,
                    "fix {grp}_hold {grp} setforce {} {} NULL",
                    set[0], set[1]
                );
            }
        }
    }

    /// The `fix aveforce` of plate `p` at `delta`, if a component is
    /// force-driven (a number per component, or its variable).
    fn aveforce(&self, p: usize, delta: f64, s: &mut String) {
        let plate = &self.scene.plates[p];
        let grp = plate_group(self.scene, p);
        let mut any = false;
        let args: Vec<String> = ["x", "y"]
            .iter()
            .enumerate()
            .map(|(c, axis)| match plate.drive[c] {
                Drive::Force { force, per_delta } => {
                    any = true;
                    match self.forces {
                        PlateForces::Variables => format!("v_{grp}_f{axis}"),
                        PlateForces::Constants => {
                            num(plate_force(force, per_delta, delta, plate.count))
                        }
                    }
                }
                _ => "NULL".into(),
            })
            .collect();
        if any {
            let _ = writeln!(
                s,
                "fix {grp}_ave {grp} aveforce {} {} NULL",
                args[0], args[1]
            );
        }
    }

    /// What a segment at `delta` sets: the δ variable, or (constants) the
    /// plates' `fix aveforce` redefined in place when δ changed.
    fn segment_forces(&self, delta: f64, previous: f64, s: &mut String) {
        match self.forces {
            PlateForces::Variables => {
                let _ = writeln!(s, "variable delta equal {}", num(delta));
            }
            PlateForces::Constants if delta.to_bits() != previous.to_bits() => {
                for p in 0..self.scene.plates.len() {
                    self.aveforce(p, delta, s);
                }
            }
            PlateForces::Constants => {}
        }
    }

    /// Whether plate `p` gets no fix (see [`Common::still`]).
    fn is_still(&self, p: usize) -> bool {
        self.still.get(p).copied().unwrap_or(false)
    }

    fn first_delta(&self) -> f64 {
        self.scene.segments.first().map_or(0.0, |s| s.delta)
    }

    /// Gravity on free grains only (as the native engine).
    pub fn gravity(&self, s: &mut String) {
        if let Some(g) = self.scene.gravity {
            let _ = writeln!(s, "fix gravity free gravity {} vector 0 -1 0", num(g));
        }
    }

    /// Wall plane arguments `yplane lo hi` (NULL for a missing side).
    pub fn wall_plane(&self) -> Option<String> {
        let w = self.scene.walls?;
        let f = |v: Option<f64>| v.map_or("NULL".to_string(), num);
        Some(format!("yplane {} {}", f(w.ylo), f(w.yhi)))
    }
}

/// How dumps are written by one engine.
pub(crate) struct DumpStyle {
    /// `dump_modify` precision arguments for the grain dump.
    pub grain_format: String,
    /// `dump custom` keywords of the grain dump.
    pub grain_keywords: &'static str,
    /// The grain dump binary, a file per recorded segment (then without
    /// `grain_format`, which binary dumps do not take).
    pub binary_grains: bool,
    /// Contact dump definition after `dump ID all local N file` (columns), if any.
    pub contact_columns: Option<String>,
    /// `dump_modify` precision arguments for the contact dump.
    pub contact_format: String,
}

/// The protocol: one `run` per native segment, dumps defined per segment
/// with a variable cadence (`dump_modify every v_...`) so that frames fall
/// on exactly the native steps (see [`super::output_plan`]).
pub(crate) fn protocol(c: &Common, style: &DumpStyle, s: &mut String) {
    let scene = c.scene;
    let plan = output_plan(scene);
    let (mut created, mut ids_created) = (false, false);
    let mut delta = c.first_delta();
    for (k, (seg, out)) in scene.segments.iter().zip(&plan).enumerate() {
        let kind = match seg.kind {
            SegmentKind::Settle => "settle",
            SegmentKind::Record => "record",
        };
        let _ = writeln!(
            s,
            "\n# segment {k}: stage {}{}, {kind}, delta = {}, steps {}..{}",
            seg.stage,
            seg.stop.map_or(String::new(), |p| format!(" stop {p}")),
            num(seg.delta),
            out.start,
            out.end
        );
        c.segment_forces(seg.delta, delta, s);
        delta = seg.delta;
        let _ = writeln!(s, "thermo {}", seg.thermo_every);
        if out.dumps() {
            let append = if created { " append yes" } else { "" };
            let _ = writeln!(
                s,
                "variable gf_next{k} equal \"{}\"",
                next_dump_formula(out)
            );
            let first = if out.at_setup { "yes" } else { "no" };
            let (file, format) = if style.binary_grains {
                (super::binary_grain_dump(k), String::new())
            } else {
                (
                    GRAIN_DUMP.to_string(),
                    format!(" {}{append}", style.grain_format),
                )
            };
            let _ = writeln!(
                s,
                "dump gf_grains all custom 1 {file} {}",
                style.grain_keywords
            );
            let _ = writeln!(
                s,
                "dump_modify gf_grains every v_gf_next{k} first {first}{format}"
            );
            if let Some(cols) = &style.contact_columns {
                contact_dumps(k, out, (cols, style), append, &mut ids_created, s);
            }
            created = true;
        }
        let _ = writeln!(s, "run {}", seg.steps);
        if out.dumps() {
            let _ = writeln!(s, "undump gf_grains");
            if style.contact_columns.is_some() {
                let _ = writeln!(s, "undump gf_contacts");
            }
            if style.contact_columns.is_some() && out.burst.is_some() {
                let _ = writeln!(s, "undump gf_contact_ids");
            }
        }
    }
}

/// The contact dump of segment `k` (whose grain dump is defined, after
/// the first segment appended, with cadence `v_gf_next{k}`). With age
/// bursts the full columns go to [`CONTACT_DUMP`] at the samples only and
/// the burst frames' ids to [`CONTACT_IDS_DUMP`] (the age reconstruction
/// reads nothing else of them): `pair/local` evaluates the contact law
/// again for every pair it writes, and the hex floats are most of the
/// dump's text (docs/reference.md, "What the decks cost LAMMPS").
fn contact_dumps(
    k: usize,
    out: &SegmentOutput,
    (cols, style): (&str, &DumpStyle),
    append: &str,
    ids_created: &mut bool,
    s: &mut String,
) {
    let yes = |b: bool| if b { "yes" } else { "no" };
    let _ = writeln!(s, "dump gf_contacts all local 1 {CONTACT_DUMP} {cols}");
    if out.burst.is_none() {
        let _ = writeln!(
            s,
            "dump_modify gf_contacts every v_gf_next{k} first {} {}{append}",
            yes(out.at_setup),
            style.contact_format
        );
        return;
    }
    let samples = samples_only(out);
    let _ = writeln!(
        s,
        "variable gf_sample{k} equal \"{}\"\nvariable gf_burst{k} equal \"{}\"",
        next_dump_formula(&samples),
        burst_only_formula(out)
    );
    let _ = writeln!(
        s,
        "dump_modify gf_contacts every v_gf_sample{k} first {} {}{append}",
        yes(samples.at_setup),
        style.contact_format
    );
    let ids = BURST_ALIASES
        .iter()
        .map(|(l, _)| *l)
        .collect::<Vec<_>>()
        .join(" ");
    let _ = writeln!(
        s,
        "dump gf_contact_ids all local 1 {CONTACT_IDS_DUMP} {ids}"
    );
    let ids_append = if *ids_created { " append yes" } else { "" };
    let _ = writeln!(
        s,
        "dump_modify gf_contact_ids every v_gf_burst{k} first {}{ids_append}",
        yes(burst_at_setup(out))
    );
    *ids_created = true;
}

/// The LAMMPS deck and data file of a scene.
pub fn generate(scene: &Scene, source: &str, opts: DeckOptions) -> Result<(String, String)> {
    let sys = System::new(scene)?;
    let data = data_file(scene, &sys, source);
    let c = Common {
        scene,
        forces: opts.plate_forces,
        still: if opts.trim_fixes {
            still_plates(&sys)
        } else {
            Vec::new()
        },
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# LAMMPS (29 Sep 2021) deck written by granflow from {source}; do not edit:\n\
         # regenerate with `granflow deck` / `cargo xtask decks`.\n\
         # Same initial state, contact law, plates, walls, gravity, protocol and dump\n\
         # cadence as the native engine (docs/reference.md)."
    );
    if scene.contact.model != ContactModel::LammpsHooke {
        return Err(crate::Error::SceneInvalid {
            file: scene.source.clone(),
            field: "contact.model".into(),
            message: "the LAMMPS deck needs the gran/hooke/history parameter set; \
                      use `--engine liggghts` for model = \"liggghts-hooke\""
                .into(),
        });
    }
    atoms(&mut s, &c, &sys, opts);
    interactions(&mut s, &c);
    fixes(&mut s, &c, opts);
    computes(&mut s, scene);
    protocol(&c, &dump_style(scene, opts), &mut s);
    Ok((s, data))
}

/// The box, the atoms (read from the data file, unsorted unless
/// `atom_sort`), the masses the data file cannot give, the groups.
fn atoms(s: &mut String, c: &Common, sys: &System, opts: DeckOptions) {
    let d = &c.scene.domain;
    let _ = writeln!(s, "units lj\ndimension 2");
    let _ = writeln!(s, "boundary p {} p", if d.periodic_y { "p" } else { "f" });
    let _ = writeln!(s, "atom_style sphere");
    if opts.atom_sort {
        let _ = writeln!(s, "atom_modify map array");
    } else {
        // no spatial sorting: local index = id − 1 = native index (summation order)
        let _ = writeln!(s, "atom_modify map array sort 0 0.0");
    }
    let _ = writeln!(s, "comm_modify vel yes");
    let _ = writeln!(s, "read_data {DATA_FILE}");
    let fixes = mass_fixes(sys, sphere_mass);
    if !fixes.is_empty() {
        let _ = writeln!(s, "# masses no data-file density gives exactly");
        s.push_str(&fixes);
    }
    c.groups(s);
}

/// The contact law, the neighbour list and the time step.
fn interactions(s: &mut String, c: &Common) {
    let scene = c.scene;
    let _ = writeln!(
        s,
        "\npair_style gran/hooke/history {}",
        hooke_args(&scene.contact)
    );
    let _ = writeln!(s, "pair_coeff * *");
    let _ = writeln!(s, "neighbor {} bin", num(scene.skin));
    let _ = writeln!(s, "neigh_modify delay 0 every 1 check yes{}", c.excludes());
    let _ = writeln!(s, "timestep {}", num(scene.dt));
}

/// The integrators, then the post-force fixes in the native engine's order
/// (gravity, walls, plates), then `enforce2d` unless trimmed.
fn fixes(s: &mut String, c: &Common, opts: DeckOptions) {
    let _ = writeln!(s, "\n# integrators");
    let _ = writeln!(s, "fix gf_nve free nve/sphere disc");
    c.plate_integrators(s);
    let _ = writeln!(s, "\n# post_force in native order: gravity, walls, plates");
    c.gravity(s);
    if let (Some(w), Some(plane)) = (c.scene.walls, c.wall_plane()) {
        let _ = writeln!(
            s,
            "fix gf_walls free wall/gran hooke/history {} {plane}",
            hooke_args(&w.contact)
        );
    }
    c.plate_forces(s);
    if !opts.trim_fixes {
        let _ = writeln!(s, "fix gf_2d all enforce2d");
    }
}

/// The per-contact computes the contact dumps read, and the thermo line.
fn computes(s: &mut String, scene: &Scene) {
    let _ = writeln!(
        s,
        "\n# per-contact output (single(): see docs/reference.md)"
    );
    let _ = writeln!(
        s,
        "compute {PAIR_COMPUTE} all pair/local dist force p1 p2 p4 cutoff radius"
    );
    let _ = writeln!(
        s,
        "compute {PROP_COMPUTE} all property/local patom1 patom2 cutoff radius"
    );
    if scene.dump_contacts && output_plan(scene).iter().any(|o| o.burst.is_some()) {
        let _ = writeln!(
            s,
            "compute {BURST_COMPUTE} all property/local patom1 patom2 cutoff radius"
        );
    }
    let _ = writeln!(s, "thermo_style custom step time ke atoms");
    let _ = writeln!(s, "thermo_modify norm no");
}

/// The dumps' columns and formats for `opts`.
fn dump_style(scene: &Scene, opts: DeckOptions) -> DumpStyle {
    let measured = opts.columns == Columns::Measured;
    let float_format = if opts.hex_floats {
        "format float %a"
    } else {
        "format float %.17g"
    };
    DumpStyle {
        grain_keywords: if measured {
            MEASURED_GRAIN_KEYWORDS
        } else {
            GRAIN_DUMP_KEYWORDS
        },
        grain_format: float_format.into(),
        binary_grains: opts.binary_grains,
        contact_columns: scene.dump_contacts.then(|| {
            CONTACT_ALIASES
                .iter()
                .map(|(l, _)| *l)
                // |ft| (p4) is read by neither the measurement nor the check
                .filter(|l| !(measured && *l == "c_gf_pair[5]"))
                .collect::<Vec<_>>()
                .join(" ")
        }),
        contact_format: float_format.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_density_reproduces_masses_or_needs_set() {
        for (m, r) in [(1.0, 0.5), (1.2100000000000002, 0.55)] {
            let rho = exact_density(m, r);
            assert_eq!(sphere_mass(rho, r), m, "m = {m}, r = {r}");
        }
        // no density gives 0.81 for r = 0.45: such grains get `set atom ID mass`
        let rho = exact_density(0.81, 0.45);
        assert_ne!(sphere_mass(rho, 0.45), 0.81);
    }
}
