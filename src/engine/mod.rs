//! The native DEM: a [`System`] holds every piece of state; [`System::step`]
//! advances it by one velocity-Verlet step in the LAMMPS order
//! (initial_integrate → neighbour rebuild if due → forces: pair, gravity,
//! walls, plates → final_integrate, whose half kicks are fused into the
//! force evaluation; docs/physics.md §2.3). This module owns that order,
//! the run's parameters and counters, and the parallel plumbing (threads,
//! grain parts, which vector kernels run); it computes no force itself.
//! The passes live in their files: `contacts.rs` (pair list, history,
//! touching lists), `pairs.rs` (the pair pass), `gather.rs` (force sums and
//! the per-grain finish), `integrate.rs` (the first half step), `plates.rs`
//! (the plates' drives), `columns.rs` (the views a parallel pass splits).
//! The engine does no I/O and never sees a scene file.

mod balance;
pub mod checkpoint;
mod columns;
pub mod contact;
mod contacts;
mod distance;
mod drift;
mod gather;
#[cfg(target_arch = "x86_64")]
mod grain_lanes;
#[cfg(target_arch = "x86_64")]
mod hooke_x4;
pub mod init;
mod integrate;
#[cfg(target_arch = "x86_64")]
mod lanes;
pub mod neighbor;
mod pairs;
mod plates;
pub mod single;
mod slots;
pub mod state;
mod team;
pub(crate) use team::lock;

use crate::math::{Vector, INERTIA_FACTOR};
use crate::scene::{ContactParams, Scene, Walls};
use columns::GrainCols;
use columns::Integration;
pub use contacts::{Contacts, WallContacts};
use gather::{Finish, WallPass};
use neighbor::Periodic;
pub use plates::PlateBody;
use plates::PlateDrive;
pub use slots::{PairConst, PairSlot, WallSlot, NOT_TOUCHING};
pub use state::{Grains, Group};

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
    /// Steps of this process on the parallel paths, whose regions open on
    /// the team of threads (the caller runs them alone only in a solo
    /// stretch after a late helper); the others took the serial paths: one
    /// thread, too few pairs, or the team's governor chose one thread
    /// (team.rs). Not carried by checkpoints.
    pub team_steps: u64,
    /// Largest overlap / smaller radius over the touching pairs and wall
    /// contacts of the last force evaluation (NaN if any was NaN); read by
    /// the run's instability monitor.
    pub max_overlap_ratio: f64,
    /// After the last position update some grain's position was not finite
    /// or, in a box bounded in y, outside [ylo, yhi] (read by the monitor).
    pub escaped: bool,
}

/// Largest accepted overlap as a fraction of the smaller radius of a pair
/// (of the grain radius at a wall). A linear contact pressed to half a
/// radius stores ½ kn (r/2)², i.e. it was hit at v ≈ (r/2) sqrt(kn/meff)
/// (≈ 316 d/τ for unit grains at kn = 2e5); a discrete-element model whose
/// grains sink that far into each other no longer describes rigid grains,
/// and the branch vector of the pair has turned by a large angle within one
/// contact. Physical overlaps of the Letter's scenes are ≤ 1e-2 r. The
/// monitor (monitor.rs) stops a run beyond it.
pub const OVERLAP_LIMIT: f64 = 0.5;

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
    /// The next step may do the first half of the step after it
    /// ([`System::fuse_next_drift`]); cleared by every force evaluation.
    fuse_next: bool,
    /// The first half of step `step + 1` is done (by the last step's
    /// gather): its largest squared displacement and escape flag.
    drifted: Option<(f64, bool)>,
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
        let wall_slots = if scene.walls.is_some() { n } else { 0 };
        let mut sys = System {
            walls: WallContacts {
                slots: vec![WallSlot::default(); wall_slots],
            },
            consts: Integration::new(&grains, scene.dt),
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
            moved_sq: 0.0,
            zeroed: false,
            fuse_next: false,
            drifted: None,
        };
        debug_assert!(sys.grains.group[sys.consts.n_free..]
            .iter()
            .all(|g| *g != Group::Free));
        plates::prescribe_velocities(&sys.plates, &mut sys.grains);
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
        assert!(
            self.drifted.is_none(),
            "setup after a step that began the next one (fuse_next_drift)"
        );
        self.delta = delta;
        self.rebuild_neighbors();
        self.compute_forces(false);
    }

    /// Advance one step.
    pub fn step(&mut self) {
        // the team's governor compares step times on the team and alone
        let timed = self.parallel_worth_it().then(std::time::Instant::now);
        self.step += 1;
        match self.drifted.take() {
            // the last step's gather did this step's first half
            Some((moved, escaped)) => (self.moved_sq, self.stats.escaped) = (moved, escaped),
            None => self.initial_integrate(),
        }
        if self.needs_rebuild() {
            self.rebuild_neighbors();
        }
        self.compute_forces_kick(true, true);
        if let Some(t0) = timed {
            team::step_done(threads(), t0.elapsed());
        }
    }

    /// Let the next [`System::step`] also do the first half of the step
    /// after it (half kick, drift, wrap and the rebuild and escape tests of
    /// each grain), right after that grain's final half kick, in the same
    /// pass over the grains: one pass and one parallel region fewer per
    /// step, to the same bits. After such a step the positions, velocities
    /// and forces are those of the following step's first half, so call
    /// this only when nothing reads or changes the system before the next
    /// `step()` (no frame, thermo line, checkpoint or segment end). The
    /// step does it only without walls and when its pair pass found no
    /// escaped grain and no overlap beyond [`OVERLAP_LIMIT`] (the monitor
    /// then diagnoses this step's state).
    pub fn fuse_next_drift(&mut self) {
        self.fuse_next = true;
    }

    /// Whether the steps run on the engine's team of threads (the dump
    /// writer leaves the other cores to it then).
    pub fn steps_in_parallel(&self) -> bool {
        self.parallel()
    }

    /// Whether this step runs the parallel paths: they pay
    /// ([`System::parallel_worth_it`]) and the team's governor has not
    /// found the serial step faster on this host (team.rs; it changes its
    /// mind only between steps). Both paths give the same bits, so a run
    /// may switch between them at any step.
    fn parallel(&self) -> bool {
        self.parallel_worth_it() && !team::runs_inline(threads())
    }

    /// More than one thread and enough pairs to pay for the fork-joins.
    fn parallel_worth_it(&self) -> bool {
        self.contacts.pairs().len() >= PARALLEL_PAIRS && threads() > 1
    }

    /// Any grain moved more than skin/2 since the last build (the largest
    /// squared displacement comes from the position update of this step).
    fn needs_rebuild(&self) -> bool {
        let lim = 0.25 * self.params.skin * self.params.skin;
        self.moved_sq > lim
    }

    fn rebuild_neighbors(&mut self) {
        let n = self.grains.len();
        let mut pairs = Vec::with_capacity(self.contacts.pairs().len());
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

    /// `fix nve/sphere` disc and the plates' drives, first half
    /// (integrate.rs): half kick, zeroed force and torque, drift, wrap, the
    /// rebuild test's displacement and the monitor's position test; in
    /// parallel on the grain parts of the last force evaluation.
    fn initial_integrate(&mut self) {
        let pass = first_half(&self.params, self.consts.n_free, &self.plates, self.step);
        let bounds = self
            .parallel()
            .then(|| part_bounds(&self.contacts, self.grains.len()));
        let cols = GrainCols::new(&mut self.grains, &self.consts, &self.x_at_build, &mut []);
        let parts = bounds.as_deref().map(|b| (b, &self.contacts.clock));
        (self.moved_sq, self.stats.escaped) = pass.run(cols, parts);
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
    /// setforce. The order: the pair pass (pairs.rs), the gather with each
    /// free grain's finish (gather.rs), the plates (plates.rs).
    fn compute_forces_kick(&mut self, update: bool, kick: bool) {
        let par = self.parallel();
        if par && kick {
            self.stats.team_steps += 1;
        }
        // the pair sums start from zero, set by the initial integrate in a
        // step (here only for a setup call)
        if !self.zeroed {
            self.grains.f.iter_mut().for_each(|f| *f = Vector::zeros());
            self.grains.torque.iter_mut().for_each(|t| *t = 0.0);
        }
        self.zeroed = false;
        let (g, c) = (&self.grains, &mut self.contacts);
        let pairs = pairs::pair_forces(g, c, &self.params, self.step, update, par);
        // the next step's first half in this pass (System::fuse_next_drift):
        // not where the monitor will diagnose this step's state
        let fuse = std::mem::take(&mut self.fuse_next)
            && kick
            && self.params.walls.is_none()
            && !self.stats.escaped
            && !(pairs.is_nan() || pairs > OVERLAP_LIMIT);
        let n_free = self.consts.n_free;
        let next = fuse.then(|| first_half(&self.params, n_free, &self.plates, self.step + 1));
        let drive = PlateDrive {
            plates: &self.plates,
            delta: self.delta,
        };
        let finish = Finish {
            n_free: self.consts.n_free,
            gravity: self.params.gravity,
            walls: self.params.walls.as_ref().map(|walls| WallPass {
                walls,
                dt: self.params.dt,
                step: self.step,
                update,
            }),
            kick,
            plates: (par && !self.plates.is_empty()).then_some(drive),
            next: next.as_ref(),
        };
        let wall = &mut self.walls.slots;
        let mut cols = GrainCols::new(&mut self.grains, &self.consts, &self.x_at_build, wall);
        let (walls, mut moved) = if par {
            gather::parallel(cols.reborrow(), &self.contacts, &finish)
        } else {
            gather::serial(cols.reborrow(), &self.contacts, &finish)
        };
        self.stats.max_overlap_ratio = max_nan(pairs, walls);
        // the plates' forces and, in a step, their final half kick: done by
        // the parallel gather's last part when it holds their grains (the
        // core that sums their pairs), else here, and then their part of
        // the next step's first half
        if !(par && plates::in_gather(&self.contacts, finish.n_free)) {
            drive.finish(kick, &mut cols);
            if let (Some(next), Some(m)) = (&next, moved) {
                let (_, plate_cols) = cols.split_at(n_free);
                moved = Some(drift::keep_larger(m, next.plates(plate_cols)));
            }
        }
        if let Some(m) = moved {
            self.drifted = Some(m);
            self.zeroed = true;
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
            .pairs()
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

/// Pairs below this count are evaluated serially (the parallel passes'
/// synchronisation would cost more than they save); the result is
/// identical either way.
pub const PARALLEL_PAIRS: usize = 2048;

/// The instruction sets of the vector kernels.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
pub(crate) enum Simd {
    /// The four-lane law and distance pass, and the two-grain passes.
    Avx2,
    /// The eight-lane distance pass and law, the four-grain drift pass.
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

/// A run begins on this thread: the thread team's governor starts afresh,
/// on this thread alone when `host_busy` (other processes take the cores
/// the team would use; the caller finds it, `host::busy_for`), trying the
/// team after a while. Steps give the same bits either way.
pub fn start_run(host_busy: bool) {
    team::start(threads(), host_busy);
}

/// Threads of the parallel passes: those of the current rayon pool
/// (`--threads`).
pub(crate) fn threads() -> usize {
    rayon::current_num_threads()
}

/// The first half of step `step` (integrate.rs) of a system of these
/// parameters, free grains and plates.
fn first_half<'a>(
    params: &Params,
    n_free: usize,
    plates: &'a [PlateBody],
    step: u64,
) -> integrate::Initial<'a> {
    let (ylo, yhi) = params
        .bounds_y
        .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    integrate::Initial {
        drift: drift::DriftPass {
            geo: params.geo,
            dt: params.dt,
            ylo,
            yhi,
        },
        n_free,
        plates,
        step,
    }
}

/// `f` over the parts of a parallel pass, part t on thread t of this
/// thread's [`team::Team`] (of [`threads`] threads); the results in part
/// order.
pub(crate) fn par_map<T: Send, R: Send>(work: Vec<T>, f: impl Fn(T) -> R + Sync) -> Vec<R> {
    team::with(threads(), |team| team.map(work, f))
}

/// The grain parts of the parallel passes, one per thread: part t holds
/// grains `bounds[t]..bounds[t + 1]`. The pair passes cut the chunk list
/// into one run per thread of about equal cost (pairs.rs) and record where
/// each run's grains start (`Contacts::parts`); the gather and the next
/// integration split the grains there, so that (part t runs on thread t of
/// the team) each thread keeps to its grains from pass to pass and their
/// cache lines need not move between the cores. No result depends on the
/// split; before the first parallel pair pass (or after the grain count
/// changed) the grains split evenly.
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The positions and velocities of `scene` after `steps` steps on a
    /// pool of `threads`, the team's governor switching between the team
    /// and the serial paths after every step if `flip`, and with `fuse`
    /// every step but the last beginning the next (`fuse_next_drift`).
    fn bits_after(threads: usize, steps: usize, flip: bool, fuse: bool) -> Vec<u64> {
        let path = std::path::Path::new(env!("GRANFLOW_REPO_ROOT")).join("scenes/thick-layer.toml");
        let scene = crate::scene::Scene::load(&path).expect("scene");
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            team::FLIP_EVERY_STEP.set(flip);
            let mut sys = System::new(&scene).expect("system");
            sys.setup(0.0);
            assert!(threads == 1 || sys.parallel_worth_it());
            for k in 0..steps {
                if fuse && k + 1 < steps {
                    sys.fuse_next_drift();
                }
                sys.step();
                assert_eq!(sys.drifted.is_some(), fuse && k + 1 < steps, "step {k}");
            }
            team::FLIP_EVERY_STEP.set(false);
            let g = &sys.grains;
            g.x.iter()
                .chain(&g.v)
                .flat_map(|p| p.iter().map(|c| c.to_bits()).collect::<Vec<_>>())
                .chain(g.omega.iter().map(|w| w.to_bits()))
                .collect()
        })
    }

    #[test]
    fn switching_between_the_team_and_the_serial_paths_keeps_every_bit() {
        let serial = bits_after(1, 300, false, false);
        assert!(
            serial == bits_after(2, 300, true, false),
            "flipping changed bits"
        );
        assert!(
            serial == bits_after(2, 300, false, false),
            "2 threads changed bits"
        );
    }

    /// The next step's first half done in the gather (serially, on the
    /// team, and switching between them: the plates then take both of
    /// their paths) gives the bits of the separate pass.
    #[test]
    fn beginning_the_next_step_in_the_gather_keeps_every_bit() {
        let plain = bits_after(1, 300, false, false);
        assert!(plain == bits_after(1, 300, false, true), "serial");
        assert!(plain == bits_after(2, 300, false, true), "2 threads");
        assert!(plain == bits_after(2, 300, true, true), "flipping");
    }
}
