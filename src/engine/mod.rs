//! The native DEM: a [`System`] holds every piece of state; [`System::step`]
//! advances it by one velocity-Verlet step in the LAMMPS order
//! (initial_integrate → neighbour rebuild if due → forces: pair, gravity,
//! walls, plates → final_integrate, whose half kicks are fused into the
//! force evaluation). The engine does no I/O.

pub mod checkpoint;
pub mod contact;
mod distance;
mod drift;
#[cfg(target_arch = "x86_64")]
mod hooke_x4;
pub mod init;
pub mod neighbor;
pub mod single;
pub mod state;
mod team;
pub(crate) use team::lock;

use crate::math::{Vector, INERTIA_FACTOR};
use crate::scene::ContactModel;
use crate::scene::{ContactParams, Drive, Plate, Scene, Walls};
use contact::{hooke_history, liggghts_hooke, ContactForce, Kinematics, PairState};
use distance::{distance_pass, Hit, HitCols, HitList, Hits};
use neighbor::Periodic;
pub use state::{Grains, Group};

/// Pairs below this count are evaluated serially (the parallel passes'
/// synchronisation would cost more than they save); the result is
/// identical either way.
pub const PARALLEL_PAIRS: usize = 2048;

/// The instruction sets of the vector kernels.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
pub(crate) enum Simd {
    /// The four-lane law and the two-grain passes.
    Avx2,
    /// The eight-lane distance pass.
    Avx512f,
}

/// Whether this CPU runs the vector kernels of `simd`: detected at run
/// time, never with `GRANFLOW_SCALAR` set in the environment (the scalar
/// code throughout), and not the AVX-512 ones with `GRANFLOW_NO_AVX512`
/// set (the AVX2 path of an AVX-512 host); both read once. Every path
/// gives the same bits (tests/cli.rs compares them).
#[cfg(target_arch = "x86_64")]
pub(crate) fn vector_kernels(simd: Simd) -> bool {
    static OFF: std::sync::OnceLock<(bool, bool)> = std::sync::OnceLock::new();
    let (scalar, no_avx512) = *OFF.get_or_init(|| {
        let set = |k: &str| std::env::var_os(k).is_some();
        (set("GRANFLOW_SCALAR"), set("GRANFLOW_NO_AVX512"))
    });
    match simd {
        _ if scalar => false,
        Simd::Avx2 => is_x86_feature_detected!("avx2"),
        Simd::Avx512f => !no_avx512 && is_x86_feature_detected!("avx512f"),
    }
}

/// Threads of the parallel passes: those of the current rayon pool
/// (`--threads`).
pub(crate) fn threads() -> usize {
    rayon::current_num_threads()
}

/// `f` over the parts of a parallel pass, part t on thread t of this
/// thread's [`team::Team`] (of [`threads`] threads); the results in part
/// order.
pub(crate) fn par_map<T: Send, R: Send>(work: Vec<T>, f: impl Fn(T) -> R + Sync) -> Vec<R> {
    team::with(threads(), |team| team.map(work, f))
}

/// Pairs per parallel task of the force pass.
const PAIR_CHUNK: usize = 1024;

/// The grain parts of the parallel passes, one per thread: part t holds
/// grains `bounds[t]..bounds[t + 1]`. The pair passes cut the chunk list
/// into one run per thread of about equal cost (a candidate 1, a touching
/// pair [`TOUCH_COST`] more) and record where each run's grains start
/// (`Contacts::parts`); the gather and the next integration split the
/// grains there, so that (part t runs on thread t of the team) each thread keeps to its
/// grains from pass to pass and their cache lines need not move between
/// the cores. No result depends on the split; before the first parallel
/// pair pass (or after the grain count changed) the grains split evenly.
fn part_bounds(c: &Contacts, n: usize) -> Vec<usize> {
    let parts = threads().clamp(1, n.max(1));
    if c.parts.len() == parts + 1 && c.parts.last() == Some(&n) {
        return c.parts.clone();
    }
    even_bounds(n)
}

/// `n` items cut into one run of about equal length per thread (part t:
/// `bounds[t]..bounds[t + 1]`).
fn even_bounds(n: usize) -> Vec<usize> {
    let parts = threads().clamp(1, n.max(1));
    (0..=parts).map(|t| n * t / parts).collect()
}

/// The cost of a touching pair in the pair passes and the gather, in units
/// of a candidate's distance test (perf on the 5k layer: ≈ 7 for the law,
/// ≈ 2 for the gather and the came-apart merge).
const TOUCH_COST: usize = 8;

/// Cut `chunks` pair chunks into `parts` runs of about equal cost (run t:
/// chunks `cb[t]..cb[t + 1]`), by their candidates and last touching pairs.
fn chunk_bounds(c: &Contacts, chunks: usize, parts: usize) -> Vec<usize> {
    let cost = |ci: usize| {
        let len = (c.pairs.len() - ci * PAIR_CHUNK).min(PAIR_CHUNK);
        len + TOUCH_COST * c.touch.get(ci).map_or(0, |t| t.k.len())
    };
    let total: usize = (0..chunks).map(cost).sum();
    let mut cb = Vec::with_capacity(parts + 1);
    cb.push(0);
    let mut acc = 0;
    for ci in 0..chunks {
        let before = acc;
        acc += cost(ci);
        // close run t at the chunk boundary nearest its share
        while cb.len() < parts && acc * parts >= total * cb.len() {
            let target = total * cb.len() / parts;
            let cut = if target - before < acc - target {
                ci
            } else {
                ci + 1
            };
            cb.push(cut.max(*cb.last().unwrap_or(&0)));
        }
    }
    while cb.len() <= parts {
        cb.push(chunks);
    }
    cb[parts] = chunks;
    cb
}

/// Marker of "not in contact" in [`PairSlot::start`].
pub const NOT_TOUCHING: u64 = u64::MAX;

/// History of one candidate pair (its forces of the last evaluation are in
/// the touching list, [`Contacts::touching_forces`]).
#[derive(Debug, Clone, Copy)]
pub struct PairSlot {
    /// Accumulated tangential displacement (LAMMPS `shear[3]`), in i−j orientation.
    pub shear: Vector,
    /// Step at which the contact formed, or [`NOT_TOUCHING`].
    pub start: u64,
}

impl Default for PairSlot {
    fn default() -> Self {
        Self {
            shear: Vector::zeros(),
            start: NOT_TOUCHING,
        }
    }
}

impl PairSlot {
    /// Currently overlapping.
    pub fn touching(&self) -> bool {
        self.start != NOT_TOUCHING
    }
}

/// History and last output of a grain's wall contact.
#[derive(Debug, Clone, Copy, Default)]
pub struct WallSlot {
    /// History, as for a pair.
    pub hist: PairSlot,
    /// Forces of the last evaluation (meaningful while touching).
    pub out: ContactForce,
}

impl WallSlot {
    /// Currently overlapping.
    pub fn touching(&self) -> bool {
        self.hist.touching()
    }
}

/// The touching pairs of one chunk of the pair list at the last force
/// evaluation, in pair order: their pair indices and forces.
#[derive(Debug, Clone, Default)]
struct Touching {
    k: Vec<u32>,
    out: Vec<ContactForce>,
    /// After a parallel pair pass: the positions in this list of the pairs
    /// whose second grain lies beyond the grains of the chunk's part (the
    /// only ones the gather of a later part reads).
    far: Vec<u32>,
}

impl Touching {
    /// Set `far` for a chunk whose part ends before grain `end` (`pairs`:
    /// the chunk's pairs, the first of index `base`).
    fn mark_far(&mut self, pairs: &[(u32, u32)], base: usize, end: usize) {
        self.far.clear();
        for (pos, &k) in self.k.iter().enumerate() {
            if pairs[k as usize - base].1 as usize >= end {
                self.far.push(pos as u32);
            }
        }
    }
}

/// Candidate pairs (i < j) with their contact history, keyed by grain ids:
/// history survives neighbour rebuilds.
#[derive(Debug, Clone, Default)]
pub struct Contacts {
    /// Sorted candidate pairs (private: the distance pass indexes the
    /// positions unchecked, sound because [`Contacts::reindex`] has checked
    /// every index of this list against the grain count, `indexed`).
    pairs: Vec<(u32, u32)>,
    /// `Some(n)`: every index in `pairs` is below n (set by `reindex`,
    /// cleared by any change of the list).
    indexed: Option<usize>,
    /// One slot per pair.
    pub slots: Vec<PairSlot>,
    /// Per pair: (r_i + r_j)², the contact test's threshold (apart from the
    /// other constants: it is all the distance pass reads).
    cut_sq: Vec<f64>,
    /// Per pair: the constants of the contact law.
    consts: Vec<PairConst>,
    /// Where the grain parts of the parallel passes start (see
    /// [`part_bounds`]; set by each parallel pair pass).
    parts: Vec<usize>,
    /// The runs of chunks of those parts (part t: chunks
    /// `part_chunks[t]..part_chunks[t + 1]`).
    part_chunks: Vec<usize>,
    /// Scratch of the distance pass: the touching pairs of this step (per
    /// parallel chunk: `PAIR_CHUNK + 1` each).
    hits: HitList,
    /// The touching pairs and their forces of the last evaluation, per
    /// chunk (`touch[..n_touch]`; one chunk serially).
    touch: Vec<Touching>,
    n_touch: usize,
}

/// Constants of a candidate pair, computed at each rebuild with the
/// expressions the contact law used per step (so the same bits).
#[derive(Debug, Clone, Copy)]
pub struct PairConst {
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
    /// a linear merge), and their last forces. In LAMMPS a separated pair's
    /// history is already zero; LIGGGHTS 3.8 keeps a separated pair's shear
    /// until this point and only carries touching pairs across a rebuild.
    fn rebuild(&mut self, new_pairs: Vec<(u32, u32)>) {
        // every new pair starts apart; the old pairs in contact (a few in
        // ten) carry their slot, and their forces, to their new index
        let mut slots = vec![PairSlot::default(); new_pairs.len()];
        let mut moved = Touching::default();
        let mut old = self.touching_forces().peekable();
        let mut nk = 0;
        for (k, (p, slot)) in self.pairs.iter().zip(&self.slots).enumerate() {
            if !slot.touching() {
                continue;
            }
            // both lists are sorted: the new index only moves on
            while nk < new_pairs.len() && new_pairs[nk] < *p {
                nk += 1;
            }
            while old.peek().is_some_and(|&(ok, _)| ok < k) {
                old.next();
            }
            if nk < new_pairs.len() && new_pairs[nk] == *p {
                slots[nk] = *slot;
                if let Some((_, o)) = old.next_if(|&(ok, _)| ok == k) {
                    moved.k.push(nk as u32);
                    moved.out.push(*o);
                }
            }
        }
        drop(old);
        self.set_pairs(new_pairs);
        self.slots = slots;
        self.set_touching(moved);
    }

    /// The sorted candidate pairs (i < j).
    pub fn pairs(&self) -> &[(u32, u32)] {
        &self.pairs
    }

    /// Replace the pair list; [`Contacts::reindex`] must follow before a
    /// force evaluation.
    pub(crate) fn set_pairs(&mut self, pairs: Vec<(u32, u32)>) {
        self.pairs = pairs;
        self.indexed = None;
    }

    /// Regroup the touching list into `chunks` lists, chunk c holding the
    /// pairs `c·PAIR_CHUNK..(c + 1)·PAIR_CHUNK` (pair order is kept).
    fn split_touching(&mut self, chunks: usize) {
        let mut parts: Vec<Touching> = (0..chunks).map(|_| Touching::default()).collect();
        for (k, o) in self.touching_forces() {
            let t = &mut parts[(k / PAIR_CHUNK).min(chunks - 1)];
            t.k.push(k as u32);
            t.out.push(*o);
        }
        self.touch = parts;
        self.n_touch = chunks;
    }

    /// Make `t` the touching list (one chunk).
    fn set_touching(&mut self, t: Touching) {
        if self.touch.is_empty() {
            self.touch.push(t);
        } else {
            self.touch[0] = t;
        }
        self.n_touch = 1;
    }

    /// Rebuild the per-pair constants, the grain-major offsets of the pair
    /// list for `n` grains. Called after
    /// every change of the pair list (rebuild, checkpoint restore).
    pub fn reindex(&mut self, radius: &[f64], mass: &[f64]) {
        let n = radius.len();
        self.cut_sq.clear();
        self.consts.clear();
        for &(i, j) in &self.pairs {
            let (i, j) = (i as usize, j as usize);
            // the bound that the distance pass relies on
            assert!(
                i < n && j < n,
                "pair ({i}, {j}) out of range for {n} grains"
            );
            let radsum = radius[i] + radius[j];
            let (mi, mj) = (mass[i], mass[j]);
            self.cut_sq.push(radsum * radsum);
            self.consts.push(PairConst {
                radsum,
                meff: mi * mj / (mi + mj),
                inv_rmin: 1.0 / radius[i].min(radius[j]),
            });
        }
        self.indexed = Some(n);
    }

    /// Number of touching pairs.
    pub fn touching(&self) -> usize {
        self.touch[..self.n_touch].iter().map(|t| t.k.len()).sum()
    }

    /// The touching pairs of the last force evaluation in pair order: the
    /// index into `pairs` / `slots` and the forces.
    pub fn touching_forces(&self) -> impl Iterator<Item = (usize, &ContactForce)> + '_ {
        self.touch[..self.n_touch]
            .iter()
            .flat_map(|t| t.k.iter().map(|&k| k as usize).zip(&t.out))
    }

    /// Replace the forces of the touching pairs (checkpoint restore) from
    /// one entry per slot: those of the touching slots are kept.
    pub(crate) fn restore_touching(&mut self, outs: &[ContactForce]) {
        let mut t = Touching::default();
        for (k, (s, o)) in self.slots.iter().zip(outs).enumerate() {
            if s.touching() {
                t.k.push(k as u32);
                t.out.push(*o);
            }
        }
        self.set_touching(t);
    }
}

/// Wall history per grain (only the nearer plane acts, as in LAMMPS).
#[derive(Debug, Clone, Default)]
pub struct WallContacts {
    /// Per-grain slot.
    pub slots: Vec<WallSlot>,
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
    /// The y range grains must stay in (boxes not periodic in y).
    pub bounds_y: Option<(f64, f64)>,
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
    /// After the last position update some grain's position was not finite
    /// or, in a box bounded in y, outside [ylo, yhi] (read by the monitor).
    pub escaped: bool,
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
    /// Forces and torques are zero (the initial integrate spent them).
    zeroed: bool,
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

impl Integration {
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
                    vec![WallSlot::default(); n]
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
                bounds_y: (!scene.domain.periodic_y)
                    .then_some((scene.domain.ylo, scene.domain.yhi)),
            },
            step: 0,
            delta: 0.0,
            stats: Stats::default(),
            x_at_build: Vec::new(),
            consts: Integration::default(),
            moved_sq: 0.0,
            zeroed: false,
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
        self.compute_forces_kick(true, true);
    }

    /// Whether the steps run on the engine's team of threads (the dump
    /// writer leaves the other cores to it then).
    pub fn steps_in_parallel(&self) -> bool {
        self.parallel()
    }

    /// Whether this step runs the parallel paths (more than one thread and enough pairs to pay for the fork-joins). Both paths give
    /// the same bits.
    fn parallel(&self) -> bool {
        self.contacts.pairs.len() >= PARALLEL_PAIRS && threads() > 1
    }

    /// Any grain moved more than skin/2 since the last build (the largest
    /// squared displacement comes from the position update of this step).
    fn needs_rebuild(&self) -> bool {
        let lim = 0.25 * self.params.skin * self.params.skin;
        self.moved_sq > lim
    }

    fn rebuild_neighbors(&mut self) {
        let n = self.grains.len();
        let mut pairs = Vec::with_capacity(self.contacts.pairs.len());
        if self.parallel() {
            // each thread lists the pairs of a part of the grains; the
            // parts' lists in order are the list
            let grid = neighbor::CellGrid::new(&self.grains, &self.params.geo, self.params.skin);
            // the search costs per grain: an even split (the passes' split
            // follows the contacts, 3,620 / 1,480 grains on the 5k layer)
            let bounds = even_bounds(n);
            let per = pairs.capacity() / (bounds.len() - 1) + 64;
            let parts = par_map(bounds.windows(2).collect(), |b: &[usize]| {
                let mut out = Vec::with_capacity(per);
                grid.pairs_of(b[0]..b[1], &mut out);
                out
            });
            parts.iter().for_each(|p| pairs.extend_from_slice(p));
        } else {
            neighbor::build_pairs(&self.grains, &self.params.geo, self.params.skin, &mut pairs);
        }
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
        // fix nve/sphere disc, one pass per free grain (drift.rs): half
        // kick, zeroed force and torque, drift, wrap, the rebuild test's
        // displacement and the monitor's position test
        let (dtfm, dtir) = (&c.dtfm[..nf], &c.dtirotate[..nf]);
        let (ylo, yhi) = self
            .params
            .bounds_y
            .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        let drift = drift::Drift { geo, dt, ylo, yhi };
        let integrate = |lo: usize,
                         x: &mut [Vector],
                         v: &mut [Vector],
                         w: &mut [f64],
                         f: &mut [Vector],
                         t: &mut [f64]| {
            let hi = lo + x.len();
            drift.run(drift::Part {
                x,
                v,
                w,
                f,
                t,
                dtfm: &dtfm[lo..hi],
                dtir: &dtir[lo..hi],
                x0: &x0[lo..hi],
            })
        };
        let keep_larger =
            |a: (f64, bool), d: (f64, bool)| (if d.0 > a.0 { d.0 } else { a.0 }, a.1 | d.1);
        // the plates' grains nf.. (`PlateSlices`, indexed from nf)
        let step = self.step;
        let plates = &self.plates;
        let all_dtfm = &c.dtfm;
        let plates_pass = |(x, v, f, t): PlateSlices| -> (f64, bool) {
            let (mut moved, mut bad) = (0.0, false);
            for plate in plates {
                let elapsed = (step - plate.origin_step) as f64 * dt;
                let r = plate.range.start - nf..plate.range.end - nf;
                // one axis at a time over the plate's grains (a grain's
                // operations are those of a loop per grain, in its order)
                for c in 0..2 {
                    match plate.spec.drive[c] {
                        // fix move linear: x = x_origin + V·(t − t_origin)
                        Drive::Velocity(vc) => {
                            for (k, l) in r.clone().enumerate() {
                                v[l][c] = vc;
                                let xc = plate.origin[k][c] + vc * elapsed;
                                // the prescribed position can be many
                                // periods away: wrap it fully (fmod is exact)
                                x[l][c] = if c == 0 { wrap_exact(xc, geo.lx) } else { xc };
                            }
                        }
                        // fix nve
                        _ => {
                            for l in r.clone() {
                                v[l][c] += all_dtfm[nf + l] * f[l][c];
                                x[l][c] += dt * v[l][c];
                            }
                        }
                    }
                }
                for l in r {
                    geo.wrap(&mut x[l]);
                    let d = geo.delta(&x[l], &x0[nf + l]).norm_squared();
                    moved = if d > moved { d } else { moved };
                    bad |= drift.escaped(&x[l]);
                    f[l] = Vector::zeros();
                    t[l] = 0.0;
                }
            }
            (moved, bad)
        };
        let n = g.len();
        let (x, xp) = g.x.split_at_mut(nf);
        let (v, vp) = g.v.split_at_mut(nf);
        let (f, fp) = g.f.split_at_mut(nf);
        let (t, tp) = g.torque.split_at_mut(nf);
        let w = &mut g.omega[..nf];
        let plate_slices: PlateSlices = (xp, vp, fp, tp);
        let (moved, bad) = if par {
            // the grain parts of the force evaluation's gather (one per
            // thread), so that each thread keeps to the same grains; the
            // plates go with the last part, whose range holds their grains
            // (its gather sums their pairs and finishes them)
            let bounds = part_bounds(&self.contacts, n);
            let free = |p: &[usize]| p[1].min(nf) - p[0].min(nf);
            let last = bounds.len() - 2;
            let mut work = Vec::with_capacity(bounds.len());
            let (mut xr, mut vr, mut wr, mut fr, mut tr) = (x, v, w, f, t);
            let mut pl = Some(plate_slices);
            for (t, p) in bounds.windows(2).enumerate() {
                let len = free(p);
                let (xa, xb) = xr.split_at_mut(len);
                let (va, vb) = vr.split_at_mut(len);
                let (wa, wb) = wr.split_at_mut(len);
                let (fa, fb) = fr.split_at_mut(len);
                let (ta, tb) = tr.split_at_mut(len);
                let plates = if t == last { pl.take() } else { None };
                work.push((p[0].min(nf), xa, va, wa, fa, ta, plates));
                (xr, vr, wr, fr, tr) = (xb, vb, wb, fb, tb);
            }
            par_map(work, |(lo, x, v, w, f, t, pl)| {
                let free = integrate(lo, x, v, w, f, t);
                match pl {
                    Some(pl) => keep_larger(free, plates_pass(pl)),
                    None => free,
                }
            })
            .into_iter()
            .fold((0.0, false), keep_larger)
        } else {
            keep_larger(integrate(0, x, v, w, f, t), plates_pass(plate_slices))
        };
        self.moved_sq = moved;
        self.stats.escaped = bad;
        self.zeroed = true;
    }

    /// Zero and recompute all forces and torques. `update` = false is the
    /// LAMMPS setup call (no history increment).
    fn compute_forces(&mut self, update: bool) {
        self.compute_forces_kick(update, false);
    }

    /// [`System::compute_forces`]; with `kick`, the free grains' final half
    /// kick follows each one's forces (pairs, gravity, wall) in the same
    /// per-grain pass, and the plates' (`fix nve`) their aveforce /
    /// setforce.
    fn compute_forces_kick(&mut self, update: bool, kick: bool) {
        let par = self.parallel();
        let g = &mut self.grains;
        // the pair sums start from zero, set by the initial integrate in a
        // step (here only for a setup call)
        if !self.zeroed {
            g.f.iter_mut().for_each(|f| *f = Vector::zeros());
            g.torque.iter_mut().for_each(|t| *t = 0.0);
        }
        self.zeroed = false;
        let c = &self.consts;
        let pass = ForcePass {
            par,
            finish: Finish {
                n_free: c.n_free,
                gravity: self.params.gravity,
                walls: self
                    .params
                    .walls
                    .as_ref()
                    .map(|w| (w, self.params.dt, self.step, update)),
                kick: kick.then_some((&c.dtfm[..], &c.dtirotate[..])),
                plates: (par && !self.plates.is_empty()).then_some((&self.plates[..], self.delta)),
            },
        };
        self.stats.max_overlap_ratio = pair_forces(
            g,
            &mut self.contacts,
            &mut self.walls.slots,
            &self.params,
            self.step,
            update,
            pass,
        );
        // the plates' forces and, in a step, their final half kick: done by
        // the parallel gather's last part when it holds their grains (the
        // core that sums their pairs), else here
        if !(par && plates_in_gather(&self.contacts, c.n_free)) {
            let dtfm = kick.then_some(&c.dtfm[..]);
            plate_finish(&self.plates, self.delta, dtfm, 0, &mut g.f, &mut g.v);
        }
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

/// `x.rem_euclid(l)`, to the bit, without the division when x is in
/// [0, l) already (there `x % l` is x and the result x).
#[inline]
fn wrap_exact(x: f64, l: f64) -> f64 {
    if x >= 0.0 && x < l {
        x
    } else {
        x.rem_euclid(l)
    }
}

/// Positions, velocities, forces and torques of the plates' grains.
type PlateSlices<'a> = (
    &'a mut [Vector],
    &'a mut [Vector],
    &'a mut [Vector],
    &'a mut [f64],
);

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

/// How [`pair_forces`] runs: in parallel or not, and what follows each free
/// grain's pair sum in the same per-grain pass.
#[derive(Debug, Clone, Copy)]
struct ForcePass<'a> {
    par: bool,
    finish: Finish<'a>,
}

/// The per-grain end of a force evaluation for free grains `0..n_free`, in
/// the LAMMPS order of the fixes: gravity, then the wall (`fix wall/gran`,
/// with dt, step and the history update flag), then the final half kick
/// with dt/2/m and dt/2/(κ r² m) if asked.
#[derive(Debug, Clone, Copy)]
struct Finish<'a> {
    n_free: usize,
    gravity: Option<f64>,
    walls: Option<(&'a Walls, f64, u64, bool)>,
    kick: Option<(&'a [f64], &'a [f64])>,
    /// The plates and the driving parameter, for a parallel gather whose
    /// last part holds all their grains ([`plates_in_gather`]).
    plates: Option<(&'a [PlateBody], f64)>,
}

impl Finish<'_> {
    /// Grains `lo..lo + f.len()` (clipped to the free grains): their forces,
    /// torques, velocities, spins and wall slots; returns the deepest wall
    /// overlap / radius.
    #[allow(clippy::too_many_arguments)]
    fn apply(
        &self,
        lo: usize,
        gr: &GrainsStatic,
        f: &mut [Vector],
        t: &mut [f64],
        v: &mut [Vector],
        w: &mut [f64],
        wall_slots: &mut [WallSlot],
    ) -> f64 {
        let hi = (lo + f.len()).min(self.n_free).max(lo);
        let mut deepest = 0.0;
        let mut from = 0;
        #[cfg(target_arch = "x86_64")]
        if let (None, Some((dtfm, dtir))) = (self.walls, self.kick) {
            if vector_kernels(Simd::Avx2) {
                let n = hi - lo;
                let (f, t, v, w) = (&mut f[..n], &mut t[..n], &mut v[..n], &mut w[..n]);
                let (m, dtfm, dtir) = (&gr.mass[lo..hi], &dtfm[lo..hi], &dtir[lo..hi]);
                // SAFETY: AVX2 is present; every slice has length n
                from = unsafe { drift::gravity_kick_avx2(self.gravity, m, dtfm, dtir, f, t, v, w) };
            }
        }
        for l in from..hi - lo {
            let i = lo + l;
            let (fi, ti, vi, wi) = (&mut f[l], &mut t[l], &mut v[l], &mut w[l]);
            if let Some(gmag) = self.gravity {
                fi.y += gr.mass[i] * -gmag;
            }
            if let Some((walls, dt, step, update)) = self.walls {
                let d = wall_force(
                    walls,
                    dt,
                    step,
                    update,
                    gr,
                    i,
                    *vi,
                    *wi,
                    &mut wall_slots[l],
                    fi,
                    ti,
                );
                deepest = max_nan(deepest, d);
            }
            if let Some((dtfm, dtirotate)) = self.kick {
                half_kick(vi, wi, fi, *ti, dtfm[i], dtirotate[i]);
            }
        }
        deepest
    }
}

/// The per-grain data the finish reads: positions, radii, masses.
struct GrainsStatic<'a> {
    x: &'a [Vector],
    radius: &'a [f64],
    mass: &'a [f64],
}

/// The kinematics of a touching pair for the LAMMPS law (the rolling term
/// `wr` as LAMMPS forms it).
#[inline(always)]
fn lammps_kinematics(k: &PairConst, s: &PairState, h: &Hit) -> Kinematics {
    let r = h.rsq.sqrt();
    Kinematics {
        del: h.del,
        rsq: h.rsq,
        radsum: k.radsum,
        v_rel: s.v_rel,
        wr: (s.radius_i * s.omega_i + s.radius_j * s.omega_j) * (1.0 / r),
        meff: k.meff,
        radius_i: s.radius_i,
        radius_j: s.radius_j,
    }
}

/// The LAMMPS law's parameters, dt and step when the law pass may run it
/// four contacts at a time (`hooke_x4`: μ ≠ 0 and the history update on;
/// the same bits as the scalar law).
type FourLanes = Option<(ContactParams, f64, u64)>;

/// Pair forces; returns the largest overlap / smaller radius of the touching pairs.
///
/// Two passes over the candidates: a tight distance pass that lists the
/// touching ones (the pairs that came apart are then found per contact by
/// [`reset_gone`]), then the contact law over that list only (most candidates are apart, and the law's square roots
/// and divisions pipeline better in a loop of their own). Each slot sees the
/// same operations as in a single pass, so the result is the same to the bit.
fn pair_forces(
    g: &mut Grains,
    contacts: &mut Contacts,
    wall_slots: &mut [WallSlot],
    params: &Params,
    step: u64,
    update: bool,
    pass: ForcePass,
) -> f64 {
    match params.contact.model {
        ContactModel::LammpsHooke => {
            let p = params.contact;
            let dt = params.dt;
            pair_forces_with(
                g,
                contacts,
                wall_slots,
                params,
                pass,
                false,
                |k, s, h, slot| {
                    if slot.start == NOT_TOUCHING {
                        slot.start = step;
                    }
                    hooke_history(&p, &lammps_kinematics(k, s, h), &mut slot.shear, dt, update)
                },
                (update && p.mu != 0.0).then_some((p, dt, step)),
            )
        }
        ContactModel::LiggghtsHooke(mat) => {
            let (mu, limit, dt) = (params.contact.mu, params.contact.limit_damping, params.dt);
            pair_forces_with(
                g,
                contacts,
                wall_slots,
                params,
                pass,
                true,
                |_, &s, h, slot| {
                    let s = PairState {
                        del: h.del,
                        rsq: h.rsq,
                        ..s
                    };
                    if slot.start == NOT_TOUCHING {
                        slot.start = step;
                    }
                    liggghts_hooke(&mat, mu, limit, &s, &mut slot.shear, dt, update)
                },
                None,
            )
        }
    }
}

/// Reset the slots of the pairs that came apart: those of the last
/// evaluation's touching list `prev` (indices from `base`, the chunk's first
/// pair) that are not among this pass's `hits`. This is the only reset of
/// the history in LAMMPS; LIGGGHTS 3.8 (`keep_shear`) keeps a separated
/// pair's shear until the next rebuild, see [`Contacts::rebuild`]. Both
/// lists ascend, so a merge finds them (per contact, not per candidate).
fn reset_gone(prev: &[u32], base: usize, hits: &[u32], slots: &mut [PairSlot], keep_shear: bool) {
    let mut h = 0;
    for &p in prev {
        let k = p as usize - base;
        while h < hits.len() && (hits[h] as usize) < k {
            h += 1;
        }
        if h == hits.len() || hits[h] as usize != k {
            let slot = &mut slots[k];
            if !keep_shear {
                slot.shear = Vector::zeros();
            }
            slot.start = NOT_TOUCHING;
        }
    }
}

/// The contact law over the hits of one chunk of pairs (`base`: the index
/// of its first pair), written to `touch` in pair order; returns the
/// largest overlap / smaller radius.
#[allow(clippy::too_many_arguments)]
fn law_pass<L>(
    gr: &Grains,
    base: usize,
    pairs: &[(u32, u32)],
    indexed: Option<usize>,
    consts: &[PairConst],
    slots: &mut [PairSlot],
    hits: Hits,
    touch: &mut Touching,
    law: &L,
    x4: FourLanes,
) -> f64
where
    L: Fn(&PairConst, &PairState, &Hit, &mut PairSlot) -> ContactForce,
{
    // sized up front and written in place: a `push` per contact keeps the
    // law's values on the stack around its (cold) reallocation call
    touch.k.clear();
    touch.k.extend(hits.k.iter().map(|&k| base as u32 + k));
    touch.out.resize(hits.len(), ContactForce::default());
    // the bounds of the unchecked reads below, once per call
    let n = indexed.expect("pair list not indexed for these grains");
    assert!(
        n <= gr.v.len() && n <= gr.omega.len() && n <= gr.radius.len() && n <= gr.mass.len(),
        "pair list indexed for more grains than these"
    );
    assert!(consts.len() == pairs.len() && slots.len() == pairs.len());
    assert!(hits.k.iter().fold(0, |m, &k| m.max(k as usize)) < pairs.len() || hits.len() == 0);
    let mut deepest = 0.0;
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if let Some((p, dt, step)) = x4 {
        if vector_kernels(Simd::Avx2) {
            // SAFETY: AVX2 is present; the bounds are those asserted above,
            // and `touch.out` has one entry per hit
            (done, deepest) = unsafe {
                hooke_x4::hooke_law_x4(&p, dt, step, gr, pairs, consts, slots, hits, &mut touch.out)
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x4;
    for (l, o) in (done..hits.len()).zip(touch.out[done..].iter_mut()) {
        let h = &hits.get(l);
        let k = h.k as usize;
        // SAFETY: k < pairs.len() = consts.len() = slots.len(), and every
        // index of the list is below `indexed` ≤ each grain array's length
        // (asserted above; `Contacts::reindex` checked the indices). The
        // bounds checks of these reads cost ≈ 10% of this pass.
        let (c, slot, s) = unsafe {
            let &(i, j) = pairs.get_unchecked(k);
            let (i, j) = (i as usize, j as usize);
            let s = PairState {
                del: h.del,
                rsq: h.rsq,
                radius_i: *gr.radius.get_unchecked(i),
                radius_j: *gr.radius.get_unchecked(j),
                v_rel: gr.v.get_unchecked(i) - gr.v.get_unchecked(j),
                omega_i: *gr.omega.get_unchecked(i),
                omega_j: *gr.omega.get_unchecked(j),
                mass_i: *gr.mass.get_unchecked(i),
                mass_j: *gr.mass.get_unchecked(j),
            };
            (consts.get_unchecked(k), slots.get_unchecked_mut(k), s)
        };
        let out = law(c, &s, h, slot);
        deepest = max_nan(deepest, out.overlap * c.inv_rmin);
        *o = out;
    }
    deepest
}

/// [`pair_forces`] for one contact law `law(pair constants, the two
/// grains' state, hit, slot) -> forces` of a touching pair (`keep_shear`: a separated pair
/// keeps its shear, LIGGGHTS). The pair sums start from the caller's
/// zeroed forces, on either path; each free grain's pair sum is followed
/// by `pass.finish` (gravity, wall, final half kick).
#[allow(clippy::too_many_arguments)]
fn pair_forces_with<L>(
    g: &mut Grains,
    contacts: &mut Contacts,
    wall_slots: &mut [WallSlot],
    params: &Params,
    pass: ForcePass,
    keep_shear: bool,
    law: L,
    x4: FourLanes,
) -> f64
where
    L: Fn(&PairConst, &PairState, &Hit, &mut PairSlot) -> ContactForce + Sync,
{
    let geo = params.geo;
    // forces and torques are gathered into these (moved out of `g` so that the
    // evaluation can borrow the rest of the grains)
    let mut f = std::mem::take(&mut g.f);
    let mut torque = std::mem::take(&mut g.torque);
    let gr: &Grains = g;
    let c = contacts;
    let indexed = c.indexed;
    let ForcePass { par, finish } = pass;
    let mut deepest;
    if par {
        // both passes in parallel over chunks of pairs (each chunk's hits
        // and touching list are its own), then a deterministic gather
        // parallel over grains
        let per = PAIR_CHUNK + 1;
        let chunks = c.pairs.len().div_ceil(PAIR_CHUNK);
        c.hits.reserve_rows(chunks * per);
        // each chunk finds the pairs that came apart in its own part of the
        // last touching list: split a single list (after a rebuild, a
        // restore or a serial step) by chunk
        if c.n_touch != chunks {
            c.split_touching(chunks);
        }
        let parts = threads().clamp(1, chunks.max(1));
        let cb = chunk_bounds(c, chunks, parts);
        let n = gr.len();
        c.parts = cb
            .iter()
            .map(|&q| c.pairs.get(q * PAIR_CHUNK).map_or(n, |p| p.0 as usize))
            .collect();
        c.parts[0] = 0;
        c.part_chunks.clone_from(&cb);
        let ends = &c.parts[1..];
        // one run of whole chunks per part
        let mut work = Vec::with_capacity(parts);
        let (mut pr, mut cr, mut kr) = (&c.pairs[..], &c.cut_sq[..], &c.consts[..]);
        let mut sr = &mut c.slots[..];
        let (mut hk, mut hx) = (&mut c.hits.k[..], &mut c.hits.dx[..]);
        let (mut hy, mut hr) = (&mut c.hits.dy[..], &mut c.hits.rsq[..]);
        let mut tr = &mut c.touch[..chunks];
        for t in 0..parts {
            let np =
                (cb[t + 1] * PAIR_CHUNK).min(pr.len() + cb[t] * PAIR_CHUNK) - cb[t] * PAIR_CHUNK;
            let nh = (cb[t + 1] - cb[t]) * per;
            let (pa, pb) = pr.split_at(np);
            let (ca, cbb) = cr.split_at(np);
            let (ka, kb) = kr.split_at(np);
            let (sa, sb) = sr.split_at_mut(np);
            let (hka, hkb) = hk.split_at_mut(nh);
            let (hxa, hxb) = hx.split_at_mut(nh);
            let (hya, hyb) = hy.split_at_mut(nh);
            let (hra, hrb) = hr.split_at_mut(nh);
            let (ta, tb) = tr.split_at_mut(cb[t + 1] - cb[t]);
            work.push((cb[t], ends[t], pa, ca, ka, sa, (hka, hxa, hya, hra), ta));
            (pr, cr, kr, sr, hk, hx, hy, hr, tr) = (pb, cbb, kb, sb, hkb, hxb, hyb, hrb, tb);
        }
        deepest = par_map(
            work,
            |(c0, end, pairs, cut_sq, consts, slots, (hk, hx, hy, hr), touch)| {
                let mut deepest = 0.0;
                for (q, ((((pairs, cut_sq), consts), slots), touch)) in pairs
                    .chunks(PAIR_CHUNK)
                    .zip(cut_sq.chunks(PAIR_CHUNK))
                    .zip(consts.chunks(PAIR_CHUNK))
                    .zip(slots.chunks_mut(PAIR_CHUNK))
                    .zip(touch.iter_mut())
                    .enumerate()
                {
                    let r = q * per..(q + 1) * per;
                    let (k, dx) = (&mut hk[r.clone()], &mut hx[r.clone()]);
                    let (dy, rsq) = (&mut hy[r.clone()], &mut hr[r]);
                    let mut cols = HitCols { k, dx, dy, rsq };
                    let nh = distance_pass(&gr.x, &geo, pairs, indexed, cut_sq, &mut cols);
                    let hits = cols.rows(nh);
                    let base = (c0 + q) * PAIR_CHUNK;
                    reset_gone(&touch.k, base, hits.k, slots, keep_shear);
                    let d = law_pass(
                        gr, base, pairs, indexed, consts, slots, hits, touch, &law, x4,
                    );
                    deepest = max_nan(deepest, d);
                    touch.mark_far(pairs, base, end);
                }
                deepest
            },
        )
        .into_iter()
        .fold(0.0, max_nan);
        let walls = gather_parallel(g, c, wall_slots, &mut f, &mut torque, finish);
        deepest = max_nan(deepest, walls);
    } else {
        // serial: one chunk; the gather follows the law pass, in pair order
        // (the same sums in the same order as the parallel gather)
        c.hits.reserve_rows(c.pairs.len() + 1);
        if c.n_touch != 1 {
            c.split_touching(1);
        }
        let mut cols = c.hits.cols();
        let nh = distance_pass(&gr.x, &geo, &c.pairs, c.indexed, &c.cut_sq, &mut cols);
        let touch = &mut c.touch[0];
        let hits = cols.rows(nh);
        reset_gone(&touch.k, 0, hits.k, &mut c.slots, keep_shear);
        deepest = law_pass(
            gr,
            0,
            &c.pairs,
            c.indexed,
            &c.consts,
            &mut c.slots,
            hits,
            touch,
            &law,
            x4,
        );
        for (&k, o) in touch.k.iter().zip(&touch.out) {
            let (i, j) = c.pairs[k as usize];
            let (i, j) = (i as usize, j as usize);
            f[i] += o.force;
            f[j] -= o.force;
            torque[i] -= o.lever_i * o.n_cross_fs;
            torque[j] -= o.lever_j * o.n_cross_fs;
        }
        let st = GrainsStatic {
            x: &g.x,
            radius: &g.radius,
            mass: &g.mass,
        };
        let walls = finish.apply(
            0,
            &st,
            &mut f,
            &mut torque,
            &mut g.v,
            &mut g.omega,
            wall_slots,
        );
        deepest = max_nan(deepest, walls);
    }
    g.f = f;
    g.torque = torque;
    deepest
}

/// The deterministic gather, parallel over the parts of the pair pass
/// just done (part t: grains `parts[t]..parts[t + 1]`, the pairs of chunks
/// `part_chunks[t]..part_chunks[t + 1]`): a part first adds the pairs of
/// earlier parts that reach its grains (their `far` lists), then walks its
/// own chunks, so every grain sums its pairs in pair order, as the serial
/// gather does, to the bit. Each force starts from the zero the
/// integration left (no second zeroing pass); then the free grains'
/// [`Finish`]. Returns the deepest wall overlap / radius.
fn gather_parallel(
    g: &mut Grains,
    c: &Contacts,
    wall_slots: &mut [WallSlot],
    f: &mut [Vector],
    torque: &mut [f64],
    finish: Finish,
) -> f64 {
    let n = f.len();
    // the split of the pair pass of this evaluation
    let bounds = &c.parts;
    let parts = bounds.len() - 1;
    assert!(
        bounds.last() == Some(&n) && c.part_chunks.len() == parts + 1,
        "gather without the parts of a parallel pair pass"
    );
    let own_plates = plates_in_gather(c, finish.n_free);
    let st = GrainsStatic {
        x: &g.x,
        radius: &g.radius,
        mass: &g.mass,
    };
    let (v, omega) = (&mut g.v, &mut g.omega);
    let mut work = Vec::with_capacity(parts);
    let (mut fr, mut tr, mut vr, mut wr) = (f, torque, &mut v[..], &mut omega[..]);
    let mut sr = wall_slots;
    for t in 0..parts {
        let len = bounds[t + 1] - bounds[t];
        let (fa, fb) = fr.split_at_mut(len);
        let (ta, tb) = tr.split_at_mut(len);
        let (va, vb) = vr.split_at_mut(len);
        let (wa, wb) = wr.split_at_mut(len);
        // wall slots exist only with walls (one per grain)
        let (sa, sb) = sr.split_at_mut(len.min(sr.len()));
        work.push((t, bounds[t], fa, ta, va, wa, sa));
        (fr, tr, vr, wr, sr) = (fb, tb, vb, wb, sb);
    }
    par_map(work, |(part, a, f, t, v, w, slots)| {
        let b = a + f.len();
        let add = |f: &mut [Vector],
                   t: &mut [f64],
                   o: &ContactForce,
                   i: Option<usize>,
                   j: Option<usize>| {
            if let Some(i) = i {
                f[i - a] += o.force;
                t[i - a] -= o.lever_i * o.n_cross_fs;
            }
            if let Some(j) = j {
                f[j - a] -= o.force;
                t[j - a] -= o.lever_j * o.n_cross_fs;
            }
        };
        let mine = |g: u32| Some(g as usize).filter(|g| (a..b).contains(g));
        // the pairs of earlier parts that reach these grains, in pair order
        for touch in &c.touch[..c.part_chunks[part]] {
            for &pos in &touch.far {
                let (k, o) = (touch.k[pos as usize], &touch.out[pos as usize]);
                let (i, j) = c.pairs[k as usize];
                add(f, t, o, mine(i), mine(j));
            }
        }
        // its own chunks: a ≤ i < j, and i = b only for a grain whose pairs
        // run on into the next part's chunks
        let below = |g: u32| Some(g as usize).filter(|&g| g < b);
        for touch in &c.touch[c.part_chunks[part]..c.part_chunks[part + 1]] {
            for (&k, o) in touch.k.iter().zip(&touch.out) {
                let (i, j) = c.pairs[k as usize];
                add(f, t, o, below(i), below(j));
            }
        }
        let deepest = finish.apply(a, &st, f, t, v, w, slots);
        if let Some((plates, delta)) = finish.plates.filter(|_| part == parts - 1 && own_plates) {
            let dtfm = finish.kick.map(|(dtfm, _)| dtfm);
            plate_finish(plates, delta, dtfm, a, f, v);
        }
        deepest
    })
    .into_iter()
    .fold(0.0, max_nan)
}

/// The wall force on free grain i (`fix wall/gran hooke/history`, only the
/// nearer plane acts) added to its force and torque, from its velocity and
/// spin `v`, `w`; returns its overlap / radius (0 when not touching).
#[allow(clippy::too_many_arguments)]
#[inline]
fn wall_force(
    w: &Walls,
    dt: f64,
    step: u64,
    update: bool,
    gr: &GrainsStatic,
    i: usize,
    v: Vector,
    omega: f64,
    slot: &mut WallSlot,
    f: &mut Vector,
    torque: &mut f64,
) -> f64 {
    let lo = w.ylo.unwrap_or(f64::NEG_INFINITY);
    let hi = w.yhi.unwrap_or(f64::INFINITY);
    let y = gr.x[i].y;
    let d1 = y - lo;
    let d2 = hi - y;
    let dy = if d1 < d2 { d1 } else { -d2 };
    let rsq = dy * dy;
    let r_i = gr.radius[i];
    if rsq > r_i * r_i {
        slot.hist = PairSlot::default();
        return 0.0;
    }
    if slot.hist.start == NOT_TOUCHING {
        slot.hist.start = step;
    }
    let del = Vector::new(0.0, dy);
    let r = rsq.sqrt();
    let k = Kinematics {
        del,
        rsq,
        radsum: r_i,
        v_rel: v,
        wr: r_i * omega * (1.0 / r),
        meff: gr.mass[i],
        radius_i: r_i,
        radius_j: 0.0,
    };
    let c = hooke_history(&w.contact, &k, &mut slot.hist.shear, dt, update);
    slot.out = c;
    *f += c.force;
    *torque -= r_i * c.n_cross_fs;
    c.overlap / r_i
}

/// LAMMPS `fix aveforce` / `fix setforce` on each plate: every grain gets the
/// group-average force plus applied/N (free components) or zero (fixed).
/// Whether a parallel gather's last part holds every plate grain (the
/// plates' grains follow the free ones), and so finishes the plates.
fn plates_in_gather(c: &Contacts, n_free: usize) -> bool {
    c.parts.len() >= 2 && c.parts[c.parts.len() - 2] <= n_free
}

/// The plates' end of a force evaluation on grains indexed from `base`:
/// `fix aveforce` / `setforce` per driven axis, then, with `dtfm` (a step,
/// not a setup call), the final half kick of the axes not driven by a
/// velocity (`fix nve`), for every plate in turn.
fn plate_finish(
    plates: &[PlateBody],
    delta: f64,
    dtfm: Option<&[f64]>,
    base: usize,
    f: &mut [Vector],
    v: &mut [Vector],
) {
    for plate in plates {
        let r = plate.range.start - base..plate.range.end - base;
        let n = r.len() as f64;
        for c in 0..2 {
            match plate.spec.drive[c] {
                Drive::Force { .. } => {
                    let sum: f64 = f[r.clone()].iter().map(|f| f[c]).sum();
                    let fave = sum / n + plate.spec.drive[c].applied_force(delta) / n;
                    for fi in &mut f[r.clone()] {
                        fi[c] = fave;
                    }
                }
                Drive::Fixed => {
                    for fi in &mut f[r.clone()] {
                        fi[c] = 0.0;
                    }
                }
                Drive::Velocity(_) => {}
            }
        }
    }
    let Some(dtfm) = dtfm else {
        return;
    };
    for plate in plates {
        for i in plate.range.clone() {
            let dtfm = dtfm[i];
            for c in 0..2 {
                if !matches!(plate.spec.drive[c], Drive::Velocity(_)) {
                    v[i - base][c] += dtfm * f[i - base][c];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_wrap_is_rem_euclid_to_the_bit() {
        let mut rng = crate::rng::SplitMix64::new(5);
        let l = 23.7;
        let mut xs = vec![
            0.0,
            -0.0,
            l,
            -l,
            2.0 * l,
            f64::NAN,
            f64::INFINITY,
            -1e300,
            1e300,
        ];
        xs.extend([
            l.next_down(),
            l.next_up(),
            (-l).next_up(),
            f64::MIN_POSITIVE,
        ]);
        for _ in 0..10_000 {
            xs.push(rng.range(-5.0 * l, 5.0 * l));
        }
        for x in xs {
            let (a, b) = (wrap_exact(x, l), x.rem_euclid(l));
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "{x:e}"
            );
        }
    }

    /// The parallel gather against the serial sums in pair order, to the
    /// bit, with 1 to 4 parts: grains whose pairs straddle two chunks and
    /// two parts, parts of no chunk, grains of no pair.
    #[test]
    fn parallel_gather_sums_every_grain_in_pair_order() {
        let mut rng = crate::rng::SplitMix64::new(7);
        let n = 240;
        let mut pairs = Vec::new();
        for i in 0..200u32 {
            for j in i + 1..n as u32 {
                if rng.range(0.0, 1.0) < 0.2 {
                    pairs.push((i, j));
                }
            }
        }
        let chunks = pairs.len().div_ceil(PAIR_CHUNK);
        assert!(chunks >= 4, "several chunks");
        let mut g = Grains::default();
        for _ in 0..n {
            g.push(Group::Free, Vector::zeros(), Vector::zeros(), 0.0, 0.5, 1.0);
        }
        let mut c = Contacts {
            pairs,
            ..Contacts::default()
        };
        let v = |rng: &mut crate::rng::SplitMix64| {
            crate::math::vector(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0))
        };
        c.touch = (0..chunks)
            .map(|ci| {
                let mut t = Touching::default();
                for k in ci * PAIR_CHUNK..((ci + 1) * PAIR_CHUNK).min(c.pairs.len()) {
                    if rng.range(0.0, 1.0) < 0.5 {
                        t.k.push(k as u32);
                        t.out.push(ContactForce {
                            force: v(&mut rng),
                            n_cross_fs: rng.range(-1.0, 1.0),
                            lever_i: rng.range(0.3, 0.7),
                            lever_j: rng.range(0.3, 0.7),
                            ..ContactForce::default()
                        });
                    }
                }
                t
            })
            .collect();
        c.n_touch = chunks;
        let (mut f0, mut t0) = (vec![Vector::zeros(); n], vec![0.0; n]);
        for (k, o) in c.touching_forces() {
            let (i, j) = c.pairs[k];
            let (i, j) = (i as usize, j as usize);
            f0[i] += o.force;
            f0[j] -= o.force;
            t0[i] -= o.lever_i * o.n_cross_fs;
            t0[j] -= o.lever_j * o.n_cross_fs;
        }
        for parts in 1..=4 {
            // the pair pass's split and far lists
            let mut cb: Vec<usize> = (0..=parts).map(|t| chunks * t / parts).collect();
            if parts == 4 {
                cb[2] = cb[1]; // a part of no chunk
            }
            c.parts = cb
                .iter()
                .map(|&q| c.pairs.get(q * PAIR_CHUNK).map_or(n, |p| p.0 as usize))
                .collect();
            c.parts[0] = 0;
            for t in 0..parts {
                for ci in cb[t]..cb[t + 1] {
                    let hi = ((ci + 1) * PAIR_CHUNK).min(c.pairs.len());
                    let (pairs, end) = (&c.pairs[ci * PAIR_CHUNK..hi], c.parts[t + 1]);
                    c.touch[ci].mark_far(pairs, ci * PAIR_CHUNK, end);
                }
            }
            c.part_chunks = cb;
            let (mut f, mut t) = (vec![Vector::zeros(); n], vec![0.0; n]);
            let finish = Finish {
                n_free: n,
                gravity: None,
                walls: None,
                kick: None,
                plates: None,
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(parts)
                .build()
                .expect("pool");
            pool.install(|| gather_parallel(&mut g, &c, &mut [], &mut f, &mut t, finish));
            for i in 0..n {
                assert_eq!(
                    f[i].x.to_bits(),
                    f0[i].x.to_bits(),
                    "{parts} parts: grain {i}"
                );
                assert_eq!(
                    f[i].y.to_bits(),
                    f0[i].y.to_bits(),
                    "{parts} parts: grain {i}"
                );
                assert_eq!(t[i].to_bits(), t0[i].to_bits(), "{parts} parts: grain {i}");
            }
        }
    }

    #[test]
    fn chunk_runs_cover_all_chunks_with_about_equal_cost() {
        // 10 chunks; the first 3 dense (many touching pairs), the rest sparse
        let n = 10 * PAIR_CHUNK;
        let mut c = Contacts {
            pairs: (0..n as u32).map(|k| (k / 4, k / 4 + 1)).collect(),
            ..Contacts::default()
        };
        c.touch = (0..10)
            .map(|ci| Touching {
                k: (0..if ci < 3 { 500 } else { 20 }).collect(),
                ..Touching::default()
            })
            .collect();
        c.n_touch = 10;
        for parts in 1..=4 {
            let cb = chunk_bounds(&c, 10, parts);
            assert_eq!(cb.len(), parts + 1);
            assert_eq!((cb[0], cb[parts]), (0, 10));
            assert!(cb.windows(2).all(|w| w[0] <= w[1]), "{cb:?}");
        }
        // two parts: the dense chunks weigh ≈ 5,000 each against ≈ 1,200,
        // so the first run ends after the second chunk
        assert_eq!(chunk_bounds(&c, 10, 2), [0, 2, 10]);
    }

    #[test]
    fn pairs_that_came_apart_are_those_of_the_last_list_not_hit_now() {
        let touched = PairSlot {
            shear: Vector::new(1e-3, -2e-3),
            start: 4,
        };
        // chunk from pair 100: last touching 101, 103, 104, 107; now 103, 105, 107
        let prev = [101, 103, 104, 107];
        let hits = [3, 5, 7];
        for keep_shear in [false, true] {
            let mut slots = vec![touched; 8];
            reset_gone(&prev, 100, &hits, &mut slots, keep_shear);
            for (k, s) in slots.iter().enumerate() {
                let reset = k == 1 || k == 4;
                assert_eq!(s.start == NOT_TOUCHING, reset, "slot {k}");
                let kept = !reset || keep_shear;
                assert_eq!(s.shear == touched.shear, kept, "shear of {k}");
            }
        }
    }

    #[test]
    fn touching_list_splits_by_chunk_in_pair_order() {
        let mut c = Contacts::default();
        let ks = [
            3,
            PAIR_CHUNK as u32 - 1,
            PAIR_CHUNK as u32,
            3 * PAIR_CHUNK as u32 + 2,
        ];
        c.set_touching(Touching {
            k: ks.to_vec(),
            out: ks
                .iter()
                .map(|&k| ContactForce {
                    normal: k as f64,
                    ..ContactForce::default()
                })
                .collect(),
            far: Vec::new(),
        });
        c.split_touching(4);
        assert_eq!(
            c.touch.iter().map(|t| t.k.len()).collect::<Vec<_>>(),
            [2, 1, 0, 1]
        );
        let back: Vec<(usize, f64)> = c.touching_forces().map(|(k, o)| (k, o.normal)).collect();
        assert_eq!(back, ks.map(|k| (k as usize, k as f64)));
    }

    /// A rebuild keeps the history and last forces of the touching pairs
    /// under their new indices, in pair order.
    #[test]
    fn rebuild_carries_touching_pairs_and_their_forces() {
        let mut c = Contacts {
            pairs: vec![(0, 1), (0, 2), (1, 3), (2, 3)],
            slots: vec![PairSlot::default(); 4],
            ..Contacts::default()
        };
        for k in [1usize, 3] {
            c.slots[k].start = 7;
            c.slots[k].shear = Vector::new(k as f64, 0.0);
        }
        let force = |k: usize| ContactForce {
            normal: 10.0 + k as f64,
            ..ContactForce::default()
        };
        c.restore_touching(&(0..4).map(force).collect::<Vec<_>>());
        c.rebuild(vec![(0, 2), (1, 2), (2, 3), (3, 4)]);
        let t: Vec<(usize, f64)> = c.touching_forces().map(|(k, o)| (k, o.normal)).collect();
        assert_eq!(t, vec![(0, 11.0), (2, 13.0)]);
        assert_eq!(c.slots[0].shear, Vector::new(1.0, 0.0));
        assert_eq!(c.slots[2].shear, Vector::new(3.0, 0.0));
        assert!(!c.slots[1].touching() && !c.slots[3].touching());
        assert_eq!(c.touching(), 2);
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
