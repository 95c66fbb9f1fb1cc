//! The native DEM: a [`System`] holds every piece of state; [`System::step`]
//! advances it by one velocity-Verlet step in the LAMMPS order
//! (initial_integrate → neighbour rebuild if due → forces: pair, gravity,
//! walls, plates → final_integrate). The engine does no I/O.

pub mod checkpoint;
pub mod contact;
pub mod init;
pub mod neighbor;
pub mod single;
pub mod state;

use rayon::prelude::*;

use crate::math::{Vector, INERTIA_FACTOR};
use crate::scene::ContactModel;
use crate::scene::{ContactParams, Drive, Plate, Scene, Walls};
use contact::{hooke_history, liggghts_hooke, ContactForce, Kinematics, PairState};
use neighbor::Periodic;
pub use state::{Grains, Group};

/// Pairs below this count are evaluated serially (rayon overhead); the
/// result is identical either way.
pub const PARALLEL_PAIRS: usize = 2048;

/// Pairs per parallel task of the force pass.
const PAIR_CHUNK: usize = 1024;

/// Grains per parallel task of the integration.
const GRAIN_CHUNK: usize = 1024;

/// Marker of "not in contact" in [`PairSlot::start`].
pub const NOT_TOUCHING: u64 = u64::MAX;

/// History and per-step output of one candidate pair.
#[derive(Debug, Clone, Copy)]
pub struct PairSlot {
    /// Accumulated tangential displacement (LAMMPS `shear[3]`), in i−j orientation.
    pub shear: Vector,
    /// Step at which the contact formed, or [`NOT_TOUCHING`].
    pub start: u64,
    /// Forces of the last evaluation (meaningful while touching).
    pub out: ContactForce,
}

impl Default for PairSlot {
    fn default() -> Self {
        Self {
            shear: Vector::zeros(),
            start: NOT_TOUCHING,
            out: ContactForce::default(),
        }
    }
}

impl PairSlot {
    /// Currently overlapping.
    pub fn touching(&self) -> bool {
        self.start != NOT_TOUCHING
    }
}

/// Candidate pairs (i < j) with their contact history, keyed by grain ids:
/// history survives neighbour rebuilds.
#[derive(Debug, Clone, Default)]
pub struct Contacts {
    /// Sorted candidate pairs.
    pub pairs: Vec<(u32, u32)>,
    /// One slot per pair.
    pub slots: Vec<PairSlot>,
    /// Grain-major index of the pair list for the parallel gather: the
    /// pairs with first grain i are `pairs[first[i]..first[i + 1]]`; the
    /// pairs with second grain j are `second[second_start[j]..second_start[j + 1]]`
    /// (pair indices, increasing). Rebuilt with the list ([`Contacts::reindex`]).
    first: Vec<u32>,
    second_start: Vec<u32>,
    second: Vec<u32>,
    /// Per pair: the slot holds history or contact state (touching, or a
    /// kept shear); false means it is in its reset state and an apart pair
    /// needs no work. After a force evaluation it equals `touching()`.
    active: Vec<bool>,
    /// Per pair: the constants of the contact test and law.
    consts: Vec<PairConst>,
    /// Scratch of the force pass: the touching pairs of this step, and
    /// those that came apart (per parallel chunk: `PAIR_CHUNK + 1` each).
    hits: Vec<Hit>,
    gone: Vec<u32>,
}

/// Constants of a candidate pair, computed at each rebuild with the
/// expressions the contact law used per step (so the same bits).
#[derive(Debug, Clone, Copy)]
pub struct PairConst {
    /// (r_i + r_j)², the contact test's threshold.
    pub cut_sq: f64,
    /// r_i + r_j.
    pub radsum: f64,
    /// m_i m_j / (m_i + m_j).
    pub meff: f64,
    /// 1 / min(r_i, r_j): the monitor's overlap ratio (a trigger for its
    /// exact pass, so a product rather than the division).
    pub inv_rmin: f64,
}

impl Contacts {
    /// Replace the pair list, carrying over the history of pairs present in both
    /// that were touching at the last force evaluation (both lists are sorted:
    /// a linear merge). In LAMMPS a separated pair's history is already zero;
    /// LIGGGHTS 3.8 keeps a separated pair's shear until this point and only
    /// carries touching pairs across a rebuild.
    fn rebuild(&mut self, new_pairs: Vec<(u32, u32)>) {
        let mut slots = Vec::with_capacity(new_pairs.len());
        let mut k = 0;
        for p in &new_pairs {
            while k < self.pairs.len() && self.pairs[k] < *p {
                k += 1;
            }
            if k < self.pairs.len() && self.pairs[k] == *p && self.slots[k].touching() {
                slots.push(self.slots[k]);
            } else {
                slots.push(PairSlot::default());
            }
        }
        self.pairs = new_pairs;
        self.slots = slots;
    }

    /// Rebuild the grain-major index of the pair list for `n` grains (a
    /// counting sort) and the active flags from the slots. Called after every
    /// change of the pair list (rebuild, checkpoint restore).
    pub fn reindex(&mut self, radius: &[f64], mass: &[f64]) {
        let n = radius.len();
        self.consts.clear();
        self.consts.extend(self.pairs.iter().map(|&(i, j)| {
            let (i, j) = (i as usize, j as usize);
            let radsum = radius[i] + radius[j];
            let (mi, mj) = (mass[i], mass[j]);
            PairConst {
                cut_sq: radsum * radsum,
                radsum,
                meff: mi * mj / (mi + mj),
                inv_rmin: 1.0 / radius[i].min(radius[j]),
            }
        }));
        self.active.clear();
        self.active.extend(
            self.slots
                .iter()
                .map(|s| s.touching() || s.shear != Vector::zeros()),
        );
        self.first.clear();
        self.first.resize(n + 1, 0);
        self.second_start.clear();
        self.second_start.resize(n + 1, 0);
        for &(i, j) in &self.pairs {
            self.first[i as usize + 1] += 1;
            self.second_start[j as usize + 1] += 1;
        }
        for k in 0..n {
            self.first[k + 1] += self.first[k];
            self.second_start[k + 1] += self.second_start[k];
        }
        // fill in pair order: each grain's entries come out increasing
        self.second.clear();
        self.second.resize(self.pairs.len(), 0);
        let mut fill = self.second_start.clone();
        for (k, &(_, j)) in self.pairs.iter().enumerate() {
            let at = &mut fill[j as usize];
            self.second[*at as usize] = k as u32;
            *at += 1;
        }
    }

    /// Number of touching pairs.
    pub fn touching(&self) -> usize {
        self.slots.iter().filter(|s| s.touching()).count()
    }
}

/// Wall history per grain (only the nearer plane acts, as in LAMMPS).
#[derive(Debug, Clone, Default)]
pub struct WallContacts {
    /// Per-grain slot.
    pub slots: Vec<PairSlot>,
}

/// Run-time state of one plate.
#[derive(Debug, Clone)]
pub struct PlateBody {
    /// Scene description (driving).
    pub spec: Plate,
    /// Index range of its grains.
    pub range: std::ops::Range<usize>,
    /// Unwrapped positions at `origin_step` (for prescribed-velocity components).
    pub origin: Vec<Vector>,
    /// Step of the origin.
    pub origin_step: u64,
}

impl PlateBody {
    /// Mean position, velocity and total contact force of the plate
    /// (plate grains move rigidly, so any grain's velocity is the plate's).
    pub fn velocity(&self, grains: &Grains) -> Vector {
        grains.v[self.range.start]
    }
}

/// Static parameters of a run.
#[derive(Debug, Clone)]
pub struct Params {
    /// Time step.
    pub dt: f64,
    /// Pair contact law.
    pub contact: ContactParams,
    /// Walls, if any.
    pub walls: Option<Walls>,
    /// Gravity along −y on free grains.
    pub gravity: Option<f64>,
    /// Periodic geometry.
    pub geo: Periodic,
    /// Verlet skin.
    pub skin: f64,
}

/// Counters.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Stats {
    /// Neighbour-list builds.
    pub rebuilds: u64,
    /// Largest overlap / smaller radius over the touching pairs and wall
    /// contacts of the last force evaluation (NaN if any was NaN); read by
    /// the run's instability monitor.
    pub max_overlap_ratio: f64,
}

/// Everything the engine integrates.
#[derive(Debug, Clone)]
pub struct System {
    /// Grains.
    pub grains: Grains,
    /// Pair history.
    pub contacts: Contacts,
    /// Wall history.
    pub walls: WallContacts,
    /// Plates.
    pub plates: Vec<PlateBody>,
    /// Parameters.
    pub params: Params,
    /// Completed steps (LAMMPS `ntimestep`).
    pub step: u64,
    /// Current driving parameter δ (plate forces).
    pub delta: f64,
    /// Counters.
    pub stats: Stats,
    x_at_build: Vec<Vector>,
    /// Per-grain integration constants (dt/2 / m and dt/2 / (κ r² m)),
    /// computed once with the same expressions the integrator used per step.
    consts: Integration,
    /// Largest squared displacement since the last build, measured by the
    /// position update of the current step (the rebuild test).
    moved_sq: f64,
}

/// Per-grain constants of the velocity-Verlet half kicks.
#[derive(Debug, Clone, Default)]
struct Integration {
    /// Free grains are `0..n_free` (plates follow).
    n_free: usize,
    /// dtf / m.
    dtfm: Vec<f64>,
    /// dtf / κ / (r r m).
    dtirotate: Vec<f64>,
}

/// The half kick of one free grain (fix nve/sphere disc): v += dt/2 f/m,
/// ω += dt/2 τ/(κ r² m).
#[inline(always)]
fn half_kick(v: &mut Vector, w: &mut f64, f: &Vector, t: f64, dtfm: f64, dtirotate: f64) {
    *v += f * dtfm;
    *w += dtirotate * t;
}

/// [`half_kick`] over a range of grains.
fn half_kick_range(
    v: &mut [Vector],
    w: &mut [f64],
    f: &[Vector],
    t: &[f64],
    dtfm: &[f64],
    dtir: &[f64],
) {
    for (((v, w), (f, t)), (&dtfm, &dtirotate)) in v
        .iter_mut()
        .zip(w.iter_mut())
        .zip(f.iter().zip(t))
        .zip(dtfm.iter().zip(dtir))
    {
        half_kick(v, w, f, *t, dtfm, dtirotate);
    }
}

impl Integration {
    /// The half kick of every free grain, in parallel over grain chunks or
    /// not (the same bits: each grain is independent).
    fn kick_free(&self, g: &mut Grains, par: bool) {
        let nf = self.n_free;
        if par {
            g.v[..nf]
                .par_chunks_mut(GRAIN_CHUNK)
                .zip(g.omega[..nf].par_chunks_mut(GRAIN_CHUNK))
                .zip(g.f[..nf].par_chunks(GRAIN_CHUNK))
                .zip(g.torque[..nf].par_chunks(GRAIN_CHUNK))
                .zip(self.dtfm[..nf].par_chunks(GRAIN_CHUNK))
                .zip(self.dtirotate[..nf].par_chunks(GRAIN_CHUNK))
                .for_each(|(((((v, w), f), t), dtfm), dtir)| {
                    half_kick_range(v, w, f, t, dtfm, dtir)
                });
        } else {
            half_kick_range(
                &mut g.v[..nf],
                &mut g.omega[..nf],
                &g.f[..nf],
                &g.torque[..nf],
                &self.dtfm[..nf],
                &self.dtirotate[..nf],
            );
        }
    }

    fn new(g: &Grains, dt: f64) -> Self {
        let dtf = 0.5 * dt;
        let dtfrotate = dtf / INERTIA_FACTOR;
        let n_free = g.group.iter().take_while(|gr| **gr == Group::Free).count();
        Self {
            n_free,
            dtfm: g.mass.iter().map(|m| dtf / m).collect(),
            dtirotate: g
                .radius
                .iter()
                .zip(&g.mass)
                .map(|(r, m)| dtfrotate / (r * r * m))
                .collect(),
        }
    }
}

impl System {
    /// Build the initial state of a scene (deterministic from its seed).
    pub fn new(scene: &Scene) -> crate::Result<System> {
        let grains = init::initial_grains(scene)?;
        Ok(Self::from_grains(scene, grains))
    }

    /// A system from explicit grains (plates must be the trailing grains, in
    /// the layout of [`init::initial_grains`]).
    pub fn from_grains(scene: &Scene, grains: Grains) -> System {
        let n_free = grains.group.iter().filter(|g| **g == Group::Free).count();
        let mut plates = Vec::new();
        let mut start = n_free;
        for p in &scene.plates {
            let range = start..start + p.count;
            start += p.count;
            plates.push(PlateBody {
                spec: p.clone(),
                origin: grains.x[range.clone()].to_vec(),
                range,
                origin_step: 0,
            });
        }
        let n = grains.len();
        let mut sys = System {
            walls: WallContacts {
                slots: if scene.walls.is_some() {
                    vec![PairSlot::default(); n]
                } else {
                    Vec::new()
                },
            },
            grains,
            contacts: Contacts::default(),
            plates,
            params: Params {
                dt: scene.dt,
                contact: scene.contact,
                walls: scene.walls,
                gravity: scene.gravity,
                geo: Periodic::new(&scene.domain),
                skin: scene.skin,
            },
            step: 0,
            delta: 0.0,
            stats: Stats::default(),
            x_at_build: Vec::new(),
            consts: Integration::default(),
            moved_sq: 0.0,
        };
        sys.consts = Integration::new(&sys.grains, sys.params.dt);
        debug_assert!(sys.grains.group[sys.consts.n_free..]
            .iter()
            .all(|g| *g != Group::Free));
        // prescribed velocities hold from the start
        for plate in &sys.plates {
            for c in 0..2 {
                if let Drive::Velocity(v) = plate.spec.drive[c] {
                    for i in plate.range.clone() {
                        sys.grains.v[i][c] = v;
                    }
                }
            }
        }
        sys.rebuild_neighbors();
        sys
    }

    /// Simulated time.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.params.dt
    }

    /// Start a protocol segment at driving parameter `delta`: the equivalent
    /// of LAMMPS' setup at the start of every `run` (neighbour build, forces
    /// with full-step velocities and no history increment).
    pub fn setup(&mut self, delta: f64) {
        self.delta = delta;
        self.rebuild_neighbors();
        self.compute_forces(false);
    }

    /// Advance one step.
    pub fn step(&mut self) {
        self.step += 1;
        self.initial_integrate();
        if self.needs_rebuild() {
            self.rebuild_neighbors();
        }
        let kicked = self.compute_forces_kick(true, true);
        self.final_integrate(!kicked);
    }

    /// Whether this step runs the parallel paths (more than one rayon
    /// thread and enough pairs to pay for the fork-joins). Both paths give
    /// the same bits.
    fn parallel(&self) -> bool {
        self.contacts.pairs.len() >= PARALLEL_PAIRS && rayon::current_num_threads() > 1
    }

    /// Any grain moved more than skin/2 since the last build (the largest
    /// squared displacement comes from the position update of this step).
    fn needs_rebuild(&self) -> bool {
        let lim = 0.25 * self.params.skin * self.params.skin;
        self.moved_sq > lim
    }

    fn rebuild_neighbors(&mut self) {
        let mut pairs = Vec::with_capacity(self.contacts.pairs.len());
        neighbor::build_pairs(&self.grains, &self.params.geo, self.params.skin, &mut pairs);
        self.contacts.rebuild(pairs);
        self.contacts
            .reindex(&self.grains.radius, &self.grains.mass);
        self.x_at_build.clear();
        self.x_at_build.extend_from_slice(&self.grains.x);
        self.moved_sq = 0.0;
        self.stats.rebuilds += 1;
    }

    fn initial_integrate(&mut self) {
        let dt = self.params.dt;
        let par = self.parallel();
        let g = &mut self.grains;
        let geo = self.params.geo;
        let c = &self.consts;
        let x0 = &self.x_at_build;
        let nf = c.n_free;
        // fix nve/sphere disc: the half kick, then the drift fused with the
        // rebuild test's displacement (min image from the build position);
        // the largest squared displacement is a max that ignores NaN, the
        // same in any order
        c.kick_free(g, par);
        let drift = |x: &mut [Vector], v: &[Vector], x0: &[Vector]| {
            let mut moved: f64 = 0.0;
            for ((x, v), b) in x.iter_mut().zip(v).zip(x0) {
                *x += *v * dt;
                geo.wrap(x);
                let d = geo.delta(x, b).norm_squared();
                moved = if d > moved { d } else { moved };
            }
            moved
        };
        let keep_larger = |a: f64, d: f64| if d > a { d } else { a };
        let mut moved = if par {
            g.x[..nf]
                .par_chunks_mut(GRAIN_CHUNK)
                .zip(g.v[..nf].par_chunks(GRAIN_CHUNK))
                .zip(x0[..nf].par_chunks(GRAIN_CHUNK))
                .map(|((x, v), x0)| drift(x, v, x0))
                .reduce(|| 0.0, keep_larger)
        } else {
            drift(&mut g.x[..nf], &g.v[..nf], &x0[..nf])
        };
        for plate in &self.plates {
            let elapsed = (self.step - plate.origin_step) as f64 * dt;
            for (k, i) in plate.range.clone().enumerate() {
                let dtfm = c.dtfm[i];
                for c in 0..2 {
                    match plate.spec.drive[c] {
                        // fix move linear: x = x_origin + V·(t − t_origin)
                        Drive::Velocity(v) => {
                            g.v[i][c] = v;
                            g.x[i][c] = plate.origin[k][c] + v * elapsed;
                            // the prescribed position can be many periods
                            // away: wrap it fully (fmod is exact)
                            if c == 0 {
                                g.x[i][c] = g.x[i][c].rem_euclid(geo.lx);
                            }
                        }
                        // fix nve
                        _ => {
                            g.v[i][c] += dtfm * g.f[i][c];
                            g.x[i][c] += dt * g.v[i][c];
                        }
                    }
                }
                geo.wrap(&mut g.x[i]);
                let d = geo.delta(&g.x[i], &x0[i]).norm_squared();
                moved = if d > moved { d } else { moved };
            }
        }
        self.moved_sq = moved;
    }

    /// The final half kick; of the free grains only if `free_grains` (else
    /// it was fused into the force gather).
    fn final_integrate(&mut self, free_grains: bool) {
        let par = self.parallel();
        let g = &mut self.grains;
        let c = &self.consts;
        if free_grains {
            c.kick_free(g, par);
        }
        for plate in &self.plates {
            for i in plate.range.clone() {
                let dtfm = c.dtfm[i];
                for c in 0..2 {
                    if !matches!(plate.spec.drive[c], Drive::Velocity(_)) {
                        g.v[i][c] += dtfm * g.f[i][c];
                    }
                }
            }
        }
    }

    /// Zero and recompute all forces and torques. `update` = false is the
    /// LAMMPS setup call (no history increment).
    fn compute_forces(&mut self, update: bool) {
        self.compute_forces_kick(update, false);
    }

    /// [`System::compute_forces`]; with `kick`, on the parallel path and
    /// without walls (whose forces come after the gather), the free grains'
    /// final half kick is fused into the gather. Returns whether it was.
    fn compute_forces_kick(&mut self, update: bool, kick: bool) -> bool {
        let par = self.parallel();
        let fused = kick && par && self.params.walls.is_none();
        let g = &mut self.grains;
        let nf = self.consts.n_free;
        // zeroing and gravity: fused into the parallel gather, else here
        if !par {
            g.f.iter_mut().for_each(|f| *f = Vector::zeros());
            g.torque.iter_mut().for_each(|t| *t = 0.0);
        }
        let c = &self.consts;
        let pass = ForcePass {
            par,
            n_free: nf,
            kick: fused.then_some((&c.dtfm[..], &c.dtirotate[..])),
        };
        self.stats.max_overlap_ratio =
            pair_forces(g, &mut self.contacts, &self.params, self.step, update, pass);
        if let (Some(gmag), false) = (self.params.gravity, par) {
            for (f, m) in g.f[..nf].iter_mut().zip(&g.mass[..nf]) {
                f.y += m * -gmag;
            }
        }
        if let Some(w) = &self.params.walls {
            let deepest = wall_forces(g, &mut self.walls, w, self.params.dt, self.step, update);
            self.stats.max_overlap_ratio = max_nan(self.stats.max_overlap_ratio, deepest);
        }
        plate_forces(g, &self.plates, self.delta);
        fused
    }

    /// Translational + rotational kinetic energy of all grains (plates translate only).
    pub fn kinetic_energy(&self) -> f64 {
        let g = &self.grains;
        (0..g.len())
            .map(|i| {
                let t = 0.5 * g.mass[i] * g.v[i].norm_squared();
                let r = 0.5
                    * INERTIA_FACTOR
                    * g.mass[i]
                    * g.radius[i]
                    * g.radius[i]
                    * g.omega[i]
                    * g.omega[i];
                t + r
            })
            .sum()
    }

    /// Elastic energy stored in touching pair contacts (½ kn δ² + ½ kt |shear|²).
    pub fn contact_energy(&self) -> f64 {
        let p = &self.params.contact;
        let g = &self.grains;
        let geo = &self.params.geo;
        self.contacts
            .pairs
            .iter()
            .zip(&self.contacts.slots)
            .map(|(&(i, j), s)| {
                let (i, j) = (i as usize, j as usize);
                let r = geo.delta(&g.x[i], &g.x[j]).norm();
                let overlap = g.radius[i] + g.radius[j] - r;
                if overlap > 0.0 {
                    0.5 * p.kn * overlap * overlap + 0.5 * p.kt * s.shear.norm_squared()
                } else {
                    0.0
                }
            })
            .sum()
    }

    /// Total linear momentum.
    pub fn momentum(&self) -> Vector {
        let g = &self.grains;
        (0..g.len()).fold(Vector::zeros(), |acc, i| acc + g.v[i] * g.mass[i])
    }
}

/// Maximum that propagates NaN (an instability must not hide behind `f64::max`).
#[inline]
fn max_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b > a || b.is_nan() {
        if a.is_nan() {
            a
        } else {
            b
        }
    } else {
        a
    }
}

/// How [`pair_forces`] runs: in parallel or not, the free-grain count, and
/// the integration constants (dt/2/m, dt/2/(κ r² m)) if the free grains'
/// final half kick is fused into the parallel gather.
#[derive(Debug, Clone, Copy)]
struct ForcePass<'a> {
    par: bool,
    n_free: usize,
    kick: Option<(&'a [f64], &'a [f64])>,
}

/// A candidate pair found touching by the distance pass of
/// [`pair_forces`]: its index and branch vector.
#[derive(Debug, Clone, Copy, Default)]
struct Hit {
    k: u32,
    rsq: f64,
    del: Vector,
}

/// Pair forces; returns the largest overlap / smaller radius of the touching pairs.
///
/// Two passes over the candidates: a tight distance pass that resets the
/// pairs that came apart and lists the touching ones, then the contact law
/// over that list only (most candidates are apart, and the law's square roots
/// and divisions pipeline better in a loop of their own). Each slot sees the
/// same operations as in a single pass, so the result is the same to the bit.
fn pair_forces(
    g: &mut Grains,
    contacts: &mut Contacts,
    params: &Params,
    step: u64,
    update: bool,
    pass: ForcePass,
) -> f64 {
    match params.contact.model {
        ContactModel::LammpsHooke => {
            let p = params.contact;
            let dt = params.dt;
            pair_forces_with(g, contacts, params, pass, false, |gr, k, i, j, h, slot| {
                let r = h.rsq.sqrt();
                let kin = Kinematics {
                    del: h.del,
                    rsq: h.rsq,
                    radsum: k.radsum,
                    v_rel: gr.v[i] - gr.v[j],
                    wr: (gr.radius[i] * gr.omega[i] + gr.radius[j] * gr.omega[j]) * (1.0 / r),
                    meff: k.meff,
                    radius_i: gr.radius[i],
                    radius_j: gr.radius[j],
                };
                slot.out = hooke_history(&p, &kin, &mut slot.shear, dt, update);
                if slot.start == NOT_TOUCHING {
                    slot.start = step;
                }
            })
        }
        ContactModel::LiggghtsHooke(mat) => {
            let (mu, limit, dt) = (params.contact.mu, params.contact.limit_damping, params.dt);
            pair_forces_with(g, contacts, params, pass, true, |gr, _, i, j, h, slot| {
                let s = PairState {
                    del: h.del,
                    rsq: h.rsq,
                    radius_i: gr.radius[i],
                    radius_j: gr.radius[j],
                    v_rel: gr.v[i] - gr.v[j],
                    omega_i: gr.omega[i],
                    omega_j: gr.omega[j],
                    mass_i: gr.mass[i],
                    mass_j: gr.mass[j],
                };
                slot.out = liggghts_hooke(&mat, mu, limit, &s, &mut slot.shear, dt, update);
                if slot.start == NOT_TOUCHING {
                    slot.start = step;
                }
            })
        }
    }
}

/// The distance pass over `pairs[range]`: resets the slots of pairs that came
/// apart (the only reset of the history in LAMMPS; LIGGGHTS 3.8, `keep_shear`,
/// keeps the shear of a separated pair until the next rebuild, see
/// [`Contacts::rebuild`]) and writes the touching ones (indices into
/// `pairs`) to the start of `hits`; returns their number.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn distance_pass(
    x: &[Vector],
    geo: &Periodic,
    pairs: &[(u32, u32)],
    consts: &[PairConst],
    slots: &mut [PairSlot],
    active: &mut [bool],
    keep_shear: bool,
    hits: &mut [Hit],
    gone: &mut [u32],
) -> usize {
    // branch-free on the contact test (touching or not is data-dependent
    // and mispredicts): every candidate is written at the end of `hits`,
    // which only advances for a touching one, and the same for the pairs
    // that came apart (`hits` and `gone` hold one more than `pairs`)
    assert!(hits.len() > pairs.len() && gone.len() > pairs.len());
    let (mut n, mut m) = (0, 0);
    for (k, ((&(i, j), c), a)) in pairs.iter().zip(consts).zip(active.iter_mut()).enumerate() {
        let del = geo.delta(&x[i as usize], &x[j as usize]);
        let rsq = del.norm_squared();
        // NaN counts as touching, so that the law propagates it to the monitor
        let touching = 1 - (rsq >= c.cut_sq) as usize;
        let was = *a as usize;
        *a = touching != 0;
        hits[n] = Hit {
            k: k as u32,
            rsq,
            del,
        };
        n += touching;
        gone[m] = k as u32;
        m += was & (1 - touching);
    }
    for &k in &gone[..m] {
        let slot = &mut slots[k as usize];
        if !keep_shear {
            slot.shear = Vector::zeros();
        }
        slot.start = NOT_TOUCHING;
    }
    n
}

/// [`pair_forces`] for one contact law `law(grains, pair constants, i, j,
/// hit, slot)`, which evaluates a touching pair into its slot (`keep_shear`:
/// a separated pair keeps its shear, LIGGGHTS). In parallel the gather
/// writes each grain's force from zero and adds gravity to free grains (the
/// serial path's order: pair sums, then gravity), then the final half kick
/// if `pass.kick`; serially the caller zeroes before and adds gravity after.
fn pair_forces_with<L>(
    g: &mut Grains,
    contacts: &mut Contacts,
    params: &Params,
    pass: ForcePass,
    keep_shear: bool,
    law: L,
) -> f64
where
    L: Fn(&Grains, &PairConst, usize, usize, &Hit, &mut PairSlot) + Sync,
{
    let geo = params.geo;
    // forces and torques are gathered into these (moved out of `g` so that the
    // evaluation can borrow the rest of the grains)
    let mut f = std::mem::take(&mut g.f);
    let mut torque = std::mem::take(&mut g.torque);
    let gr: &Grains = g;
    let mut deepest = 0.0;
    let c = contacts;
    let ForcePass { par, n_free, kick } = pass;
    if par {
        // both passes in parallel over chunks of pairs (each chunk's hits
        // are its own, indexed within the chunk), then a deterministic gather parallel over grains
        let per = PAIR_CHUNK + 1;
        let need = c.pairs.len().div_ceil(PAIR_CHUNK) * per;
        if c.hits.len() < need {
            c.hits.resize(need, Hit::default());
            c.gone.resize(need, 0);
        }
        deepest = c
            .pairs
            .par_chunks(PAIR_CHUNK)
            .zip(c.consts.par_chunks(PAIR_CHUNK))
            .zip(c.slots.par_chunks_mut(PAIR_CHUNK))
            .zip(c.active.par_chunks_mut(PAIR_CHUNK))
            .zip(c.hits.par_chunks_mut(per))
            .zip(c.gone.par_chunks_mut(per))
            .map(|(((((pairs, consts), slots), active), hits), gone)| {
                let nh = distance_pass(
                    &gr.x, &geo, pairs, consts, slots, active, keep_shear, hits, gone,
                );
                let mut deepest = 0.0;
                for h in &hits[..nh] {
                    let k = h.k as usize;
                    let (i, j) = (pairs[k].0 as usize, pairs[k].1 as usize);
                    let slot = &mut slots[k];
                    law(gr, &consts[k], i, j, h, slot);
                    deepest = max_nan(deepest, slot.out.overlap * consts[k].inv_rmin);
                }
                deepest
            })
            .reduce(|| 0.0, max_nan);
        // Deterministic gather, parallel over grains: grain i adds its pairs
        // in pair order (first those (k, i), k < i, then those (i, j)), the
        // order of the serial gather, so every sum is the same to the bit.
        let c: &Contacts = c;
        let gravity = params.gravity;
        // after the law pass, velocities and spins are free to change: the
        // final half kick of free grains fuses into the gather when asked
        let (v, omega, mass) = (&mut g.v, &mut g.omega, &g.mass);
        f.par_iter_mut()
            .zip(torque.par_iter_mut())
            .zip(v.par_iter_mut().zip(omega.par_iter_mut()))
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, ((fo, to), (vi, wi)))| {
                let mut fi = Vector::zeros();
                let mut ti = 0.0;
                for &k in &c.second[c.second_start[i] as usize..c.second_start[i + 1] as usize] {
                    if c.active[k as usize] {
                        let s = &c.slots[k as usize];
                        fi -= s.out.force;
                        ti -= s.out.lever_j * s.out.n_cross_fs;
                    }
                }
                let range = c.first[i] as usize..c.first[i + 1] as usize;
                for (s, &a) in c.slots[range.clone()].iter().zip(&c.active[range]) {
                    if a {
                        fi += s.out.force;
                        ti -= s.out.lever_i * s.out.n_cross_fs;
                    }
                }
                if i < n_free {
                    if let Some(gmag) = gravity {
                        fi.y += mass[i] * -gmag;
                    }
                    if let Some((dtfm, dtirotate)) = kick {
                        half_kick(vi, wi, &fi, ti, dtfm[i], dtirotate[i]);
                    }
                }
                *fo = fi;
                *to = ti;
            });
    } else {
        // serial: the contact law and the gather in one pass over the hits,
        // in pair order (the same sums in the same order as the parallel
        // gather)
        if c.hits.len() <= c.pairs.len() {
            c.hits.resize(c.pairs.len() + 1, Hit::default());
            c.gone.resize(c.pairs.len() + 1, 0);
        }
        let nh = distance_pass(
            &gr.x,
            &geo,
            &c.pairs,
            &c.consts,
            &mut c.slots,
            &mut c.active,
            keep_shear,
            &mut c.hits,
            &mut c.gone,
        );
        for h in &c.hits[..nh] {
            let k = h.k as usize;
            let (i, j) = (c.pairs[k].0 as usize, c.pairs[k].1 as usize);
            let s = &mut c.slots[k];
            law(gr, &c.consts[k], i, j, h, s);
            f[i] += s.out.force;
            f[j] -= s.out.force;
            torque[i] -= s.out.lever_i * s.out.n_cross_fs;
            torque[j] -= s.out.lever_j * s.out.n_cross_fs;
            deepest = max_nan(deepest, s.out.overlap * c.consts[k].inv_rmin);
        }
    }
    g.f = f;
    g.torque = torque;
    deepest
}

fn wall_forces(
    g: &mut Grains,
    walls: &mut WallContacts,
    w: &Walls,
    dt: f64,
    step: u64,
    update: bool,
) -> f64 {
    let mut deepest = 0.0;
    let lo = w.ylo.unwrap_or(f64::NEG_INFINITY);
    let hi = w.yhi.unwrap_or(f64::INFINITY);
    for i in 0..g.len() {
        if g.group[i] != Group::Free {
            continue;
        }
        let y = g.x[i].y;
        let d1 = y - lo;
        let d2 = hi - y;
        let dy = if d1 < d2 { d1 } else { -d2 };
        let rsq = dy * dy;
        let r_i = g.radius[i];
        let slot = &mut walls.slots[i];
        if rsq > r_i * r_i {
            slot.shear = Vector::zeros();
            slot.start = NOT_TOUCHING;
            continue;
        }
        if slot.start == NOT_TOUCHING {
            slot.start = step;
        }
        let del = Vector::new(0.0, dy);
        let r = rsq.sqrt();
        let k = Kinematics {
            del,
            rsq,
            radsum: r_i,
            v_rel: g.v[i],
            wr: r_i * g.omega[i] * (1.0 / r),
            meff: g.mass[i],
            radius_i: r_i,
            radius_j: 0.0,
        };
        let c = hooke_history(&w.contact, &k, &mut slot.shear, dt, update);
        slot.out = c;
        g.f[i] += c.force;
        g.torque[i] -= r_i * c.n_cross_fs;
        deepest = max_nan(deepest, c.overlap / r_i);
    }
    deepest
}

/// LAMMPS `fix aveforce` / `fix setforce` on each plate: every grain gets the
/// group-average force plus applied/N (free components) or zero (fixed).
fn plate_forces(g: &mut Grains, plates: &[PlateBody], delta: f64) {
    for plate in plates {
        let n = plate.range.len() as f64;
        for c in 0..2 {
            match plate.spec.drive[c] {
                Drive::Force { .. } => {
                    let sum: f64 = plate.range.clone().map(|i| g.f[i][c]).sum();
                    let fave = sum / n + plate.spec.drive[c].applied_force(delta) / n;
                    for i in plate.range.clone() {
                        g.f[i][c] = fave;
                    }
                }
                Drive::Fixed => {
                    for i in plate.range.clone() {
                        g.f[i][c] = 0.0;
                    }
                }
                Drive::Velocity(_) => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grain_major_index_lists_every_pair_of_a_grain_in_pair_order() {
        let mut rng = crate::rng::SplitMix64::new(7);
        let n = 40;
        let mut pairs = Vec::new();
        for i in 0..n as u32 {
            for j in i + 1..n as u32 {
                if rng.range(0.0, 1.0) < 0.2 {
                    pairs.push((i, j));
                }
            }
        }
        let mut c = Contacts {
            slots: vec![PairSlot::default(); pairs.len()],
            pairs,
            ..Contacts::default()
        };
        c.slots[3].start = 5;
        c.reindex(&vec![0.5; n], &vec![1.0; n]);
        assert!(c.active[3] && c.active.iter().filter(|a| **a).count() == 1);
        for g in 0..n {
            let as_second: Vec<u32> =
                c.second[c.second_start[g] as usize..c.second_start[g + 1] as usize].to_vec();
            let expect: Vec<u32> = (0..c.pairs.len() as u32)
                .filter(|&k| c.pairs[k as usize].1 as usize == g)
                .collect();
            assert_eq!(as_second, expect);
            let as_first: Vec<usize> = (c.first[g] as usize..c.first[g + 1] as usize).collect();
            let expect: Vec<usize> = (0..c.pairs.len())
                .filter(|&k| c.pairs[k].0 as usize == g)
                .collect();
            assert_eq!(as_first, expect);
        }
    }

    /// Regression: a plate pulled at prescribed velocity travelled more than
    /// one box length and stayed outside [0, lx) (wrap subtracted one period).
    #[test]
    fn prescribed_plate_stays_in_box_after_many_periods() {
        let text = "dt = 1e-3\nallow_large_dt = true\n[box]\nlx = 4.0\nly = 10.0\n\
            [[plates]]\nname = \"top\"\ny = 5.0\ndiameter = 1.0\n\
            drive_x = { mode = \"velocity\", value = 5.0 }\ndrive_y = { mode = \"fixed\" }\n\
            [[protocol]]\nkind = \"hold\"\nduration = 1.0\n";
        let scene = Scene::from_toml(text, std::path::Path::new("t.toml")).expect("scene");
        let mut sys = System::new(&scene).expect("system");
        sys.setup(0.0);
        for _ in 0..1000 {
            sys.step();
        }
        for x in &sys.grains.x {
            assert!((0.0..4.0).contains(&x.x), "x = {}", x.x);
        }
    }
}
