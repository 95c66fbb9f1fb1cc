//! The gather of a force evaluation: every grain's pair forces summed from
//! the touching lists in pair order (serially, or in parallel over the
//! grain parts of the pair pass, to the same bits), each free grain then
//! finished in the same pass by gravity, its wall and the final half kick
//! ([`Finish`]), and the plates by their drives when a part holds them.
//! It owns the summation order of the forces and the walls' history
//! (docs/physics.md §1.6, §2.2; the order of the fixes: §2.3); it never
//! changes a pair's history or the touching lists.

use super::columns::GrainCols;
use super::contact::{hooke_history, ContactForce, Kinematics};
use super::contacts::{Contacts, Touching};
use super::drift::{half_kick, keep_larger};
use super::integrate::Initial;
use super::plates::{self, PlateDrive};
use super::slots::{PairSlot, NOT_TOUCHING};
#[cfg(target_arch = "x86_64")]
use super::{drift, vector_kernels, Simd};
use super::{max_nan, par_map};
use crate::math::Vector;
use crate::scene::Walls;
use std::ops::Range;
use std::time::Instant;

/// The walls of a force evaluation (`fix wall/gran hooke/history`): the
/// planes and law, dt, the step and whether the history is updated (false
/// for the setup call).
#[derive(Debug, Clone, Copy)]
pub(super) struct WallPass<'a> {
    pub walls: &'a Walls,
    pub dt: f64,
    pub step: u64,
    pub update: bool,
}

/// The per-grain end of a force evaluation for free grains `0..n_free`, in
/// the LAMMPS order of the fixes: gravity, then the wall, then the final
/// half kick if asked.
#[derive(Debug, Clone, Copy)]
pub(super) struct Finish<'a> {
    pub n_free: usize,
    pub gravity: Option<f64>,
    pub walls: Option<WallPass<'a>>,
    /// The final half kick (a step, not a setup call).
    pub kick: bool,
    /// The plates, for a parallel gather whose last part holds all their
    /// grains ([`plates::in_gather`]).
    pub plates: Option<PlateDrive<'a>>,
    /// The next step's first half, done for each free grain after its
    /// kick (and for the plates after theirs, where this gather finishes
    /// them): `System::fuse_next_drift`.
    pub next: Option<&'a Initial<'a>>,
}

/// Grains of a block of [`Finish::free_grains`]: the finish and the next
/// step's first half walk a block in turn while its columns are in the
/// core's cache (the 20k layer's columns are ≈ 2 MB, beyond its L2; the
/// timing: docs/performance.md, "A new host with AVX-512", the finish by
/// blocks).
const FINISH_BLOCK: usize = 2048;

impl Finish<'_> {
    /// The free grains of `cols` (a part of the grains, free ones first):
    /// [`Finish::apply`] and then, with [`Finish::next`], the next step's
    /// first half of the same grains, block by block (each grain's
    /// operations and their order are those of two whole passes, and the
    /// largest displacement and the escape flag do not depend on the order
    /// of the grains); returns the deepest wall overlap / radius and the
    /// first half's `(moved, escaped)`.
    fn free_grains(&self, mut cols: GrainCols) -> (f64, Option<(f64, bool)>) {
        let Some(next) = self.next else {
            return (self.apply(&mut cols), None);
        };
        let free = cols.free_len(self.n_free);
        let (mut rest, _) = cols.split_at(free);
        let (mut deepest, mut moved) = (0.0, (0.0, false));
        while rest.len() > 0 {
            let k = FINISH_BLOCK.min(rest.len());
            let (block, tail) = rest.split_at(k);
            let (d, m) = self.then_first_half(block, next);
            deepest = max_nan(deepest, d);
            moved = keep_larger(moved, m);
            rest = tail;
        }
        (deepest, Some(moved))
    }

    /// [`Finish::apply`] and the next step's first half of the free grains
    /// `block`: without walls, on AVX2 (or AVX-512), in one loop for an even
    /// number of them (`Initial::finish_free`: the grains' values stay in registers
    /// between the two; docs/performance.md, "The finish and the first
    /// half in one loop"), the odd one after; else one pass after the other.
    fn then_first_half(&self, mut block: GrainCols, next: &Initial) -> (f64, (f64, bool)) {
        #[cfg(target_arch = "x86_64")]
        if self.walls.is_none() && self.kick && block.len() >= 2 && vector_kernels(Simd::Avx2) {
            let even = block.len() / 2 * 2;
            let (head, mut odd) = block.split_at(even);
            let moved = next.finish_free(self.gravity, head);
            let moved = moved.expect("the fused finish runs where AVX2 is present");
            if odd.len() == 0 {
                return (0.0, moved);
            }
            let deepest = self.apply(&mut odd);
            return (deepest, keep_larger(moved, next.part(odd, false)));
        }
        (self.apply(&mut block), next.part(block, false))
    }

    /// The free grains of `cols`: gravity, wall and kick on each in turn;
    /// returns the deepest wall overlap / radius.
    fn apply(&self, cols: &mut GrainCols) -> f64 {
        let lo = cols.lo;
        let hi = (lo + cols.len()).min(self.n_free).max(lo);
        let mut deepest = 0.0;
        let mut from = 0;
        #[cfg(target_arch = "x86_64")]
        if self.walls.is_none() && self.kick && vector_kernels(Simd::Avx2) {
            let (part, _) = cols.reborrow().split_at(hi - lo);
            // SAFETY: AVX2 is present; every column of `part` has one length
            from = unsafe { drift::gravity_kick_avx2(self.gravity, part) };
        }
        for l in from..hi - lo {
            if let Some(gmag) = self.gravity {
                cols.f[l].y += cols.mass[l] * -gmag;
            }
            if let Some(walls) = &self.walls {
                deepest = max_nan(deepest, walls.force(cols, l));
            }
            if self.kick {
                let (v, w) = (&mut cols.v[l], &mut cols.omega[l]);
                half_kick(v, w, &cols.f[l], cols.torque[l], cols.dtfm[l], cols.dtir[l]);
            }
        }
        deepest
    }
}

impl WallPass<'_> {
    /// The wall force on free grain `l` of `cols` (only the nearer plane
    /// acts) added to its force and torque, from its velocity and spin;
    /// returns its overlap / radius (0 when not touching).
    #[inline]
    fn force(&self, cols: &mut GrainCols, l: usize) -> f64 {
        let w = self.walls;
        let lo = w.ylo.unwrap_or(f64::NEG_INFINITY);
        let hi = w.yhi.unwrap_or(f64::INFINITY);
        let y = cols.x[l].y;
        let d1 = y - lo;
        let d2 = hi - y;
        let dy = if d1 < d2 { d1 } else { -d2 };
        let rsq = dy * dy;
        let r_i = cols.radius[l];
        let slot = &mut cols.wall[l];
        if rsq > r_i * r_i {
            slot.hist = PairSlot::default();
            return 0.0;
        }
        if slot.hist.start == NOT_TOUCHING {
            slot.hist.start = self.step;
        }
        let r = rsq.sqrt();
        let k = Kinematics {
            del: Vector::new(0.0, dy),
            rsq,
            radsum: r_i,
            v_rel: cols.v[l],
            wr: r_i * cols.omega[l] * (1.0 / r),
            meff: cols.mass[l],
            radius_i: r_i,
            radius_j: 0.0,
        };
        let c = hooke_history(&w.contact, &k, &mut slot.hist.shear, self.dt, self.update);
        slot.out = c;
        cols.f[l] += c.force;
        cols.torque[l] -= r_i * c.n_cross_fs;
        c.overlap / r_i
    }
}

/// The serial gather: the touching pairs of the one chunk in pair order,
/// from the forces the integration zeroed, then the free grains' finish.
/// Returns the deepest wall overlap / radius.
pub(super) fn serial(
    mut cols: GrainCols,
    c: &Contacts,
    finish: &Finish,
) -> (f64, Option<(f64, bool)>) {
    let summed = add_all(&mut cols, 0, c, &c.touch[0], 0..c.pairs().len());
    assert!(summed, "touching pairs beyond the grains of the gather");
    // the plates' part of the next step's first half follows their finish
    // (System::compute_forces_kick)
    finish.free_grains(cols)
}

/// Add the forces of the touching pairs `touch` (of `c`'s list, each one
/// of the pairs `span`) to those of their grains, in pair order, when both
/// grains of every pair of `span` are among `cols`' (the serial gather's
/// one chunk, or a parallel part's chunk that lies within the part), whose
/// first is grain `lo` (passed, not read from `cols`, so that the serial
/// gather's 0 is a constant: 5 % fewer instructions there). That is
/// checked once, from the span of those pairs' grains
/// ([`Contacts::grain_span`]), so the loop indexes the grains unchecked
/// and checks only that each pair is one of `span` (the bounds checks were
/// 12 of its 41 instructions a contact: docs/performance.md, "The gather's
/// bounds checks"). Returns false, having added nothing, where those
/// grains are not all `cols`'; panics if a pair lies outside `span`.
#[inline(always)]
fn add_all(
    cols: &mut GrainCols,
    lo: usize,
    c: &Contacts,
    touch: &Touching,
    span: Range<usize>,
) -> bool {
    debug_assert_eq!(lo, cols.lo);
    let (f, torque) = (&mut *cols.f, &mut *cols.torque);
    if touch.k.is_empty() {
        return true;
    }
    let len = f.len().min(torque.len());
    let inside = c
        .grain_span(span.clone())
        .is_some_and(|(g_lo, g_hi)| g_lo >= lo && g_hi - lo < len);
    if !inside {
        return false;
    }
    let base = span.start;
    // the pairs as their grains' offsets 2g (`Contacts::offsets`): from
    // them a force (two f64) is at f64 offset 2g − 2 lo, a torque at byte
    // 4 · (2g − 2 lo), addresses x86 forms without shifting the index
    let offsets = &c.offsets()[span];
    let (fp, tp) = (f.as_mut_ptr() as *mut f64, torque.as_mut_ptr() as *mut u8);
    let lo2 = 2 * lo;
    for (&k, o) in touch.k.iter().zip(&touch.out) {
        let (i, j) = offsets[(k as usize).wrapping_sub(base)];
        let (i, j) = (i as usize - lo2, j as usize - lo2);
        // SAFETY: both grains of each pair of `span` lie in lo..lo + len
        // (grain_span), so 2g − 2 lo < 2 len
        unsafe {
            let force = |g: usize| &mut *(fp.add(g) as *mut Vector);
            let torque = |g: usize| &mut *(tp.add(4 * g) as *mut f64);
            *force(i) += o.force;
            *force(j) -= o.force;
            *torque(i) -= o.lever_i * o.n_cross_fs;
            *torque(j) -= o.lever_j * o.n_cross_fs;
        }
    }
    true
}

/// Add the force of a touching pair to those of its grains `i`, `j` that
/// the part `cols` sums (`None`: another part's).
///
/// # Safety
///
/// `i` and `j`, where given, lie in `cols.lo..cols.lo + n`, where `n` is
/// at most the length of `cols.f` and of `cols.torque`.
#[inline(always)]
unsafe fn add(cols: &mut GrainCols, o: &ContactForce, i: Option<usize>, j: Option<usize>) {
    let a = cols.lo;
    let (f, torque) = (&mut *cols.f, &mut *cols.torque);
    // SAFETY: the caller's
    unsafe {
        if let Some(i) = i {
            *f.get_unchecked_mut(i - a) += o.force;
            *torque.get_unchecked_mut(i - a) -= o.lever_i * o.n_cross_fs;
        }
        if let Some(j) = j {
            *f.get_unchecked_mut(j - a) -= o.force;
            *torque.get_unchecked_mut(j - a) -= o.lever_j * o.n_cross_fs;
        }
    }
}

/// The deterministic gather, parallel over the parts of the pair pass
/// just done (part t: grains `parts[t]..parts[t + 1]`, the pairs of chunks
/// `part_chunks[t]..part_chunks[t + 1]`): a part first adds the pairs of
/// earlier parts that reach its grains (their `far` lists), then walks its
/// own chunks, so every grain sums its pairs in pair order, as the serial
/// gather does, to the bit. Each force starts from the zero the
/// integration left (no second zeroing pass); then the free grains'
/// [`Finish`]. Returns the deepest wall overlap / radius.
pub(super) fn parallel(
    cols: GrainCols,
    c: &Contacts,
    finish: &Finish,
) -> (f64, Option<(f64, bool)>) {
    // the split of the pair pass of this evaluation
    let bounds = &c.parts;
    let parts = bounds.len() - 1;
    assert!(
        bounds.last() == Some(&cols.len()) && c.part_chunks.len() == parts + 1,
        "gather without the parts of a parallel pair pass"
    );
    let own_plates = plates::in_gather(c, finish.n_free);
    let mut work = Vec::with_capacity(parts);
    let mut rest = cols;
    for t in 0..parts {
        let (part, tail) = rest.split_at(bounds[t + 1] - bounds[t]);
        work.push((t, part));
        rest = tail;
    }
    let done = par_map(work, |(part, mut cols)| {
        let start = Instant::now();
        sum_part(&mut cols, c, part);
        let plates_here = part == parts - 1 && own_plates;
        let (deepest, moved) = finish.free_grains(cols.reborrow());
        if let Some(drive) = finish.plates.filter(|_| plates_here) {
            drive.finish(finish.kick, &mut cols);
        }
        let moved = match (finish.next, moved) {
            (Some(next), Some(m)) if plates_here => {
                let free = cols.free_len(finish.n_free);
                let (_, plate_cols) = cols.split_at(free);
                Some(keep_larger(m, next.plates(plate_cols)))
            }
            _ => moved,
        };
        c.clock.add(part, start.elapsed());
        (deepest, moved)
    });
    let deepest = done.iter().map(|d| d.0).fold(0.0, max_nan);
    let moved = finish.next.map(|_| {
        done.iter()
            .filter_map(|d| d.1)
            .fold((0.0, false), keep_larger)
    });
    (deepest, moved)
}

/// The pair sums of the grains of part `part` (`cols`), in pair order.
/// The grains are indexed unchecked: each is filtered to `a..b`, the
/// part's grains (b − a its columns' length), before it is added
/// (docs/performance.md, "The gather's bounds checks").
fn sum_part(cols: &mut GrainCols, c: &Contacts, part: usize) {
    let n = cols.len();
    assert!(
        cols.f.len() == n && cols.torque.len() == n,
        "a part's columns of one length"
    );
    let (a, b) = (cols.lo, cols.lo + n);
    let mine = |g: u32| Some(g as usize).filter(|g| (a..b).contains(g));
    // the pairs of earlier parts that reach these grains, in pair order
    for touch in &c.touch[..c.part_chunks[part]] {
        for &pos in &touch.far {
            let (k, o) = (touch.k[pos as usize], &touch.out[pos as usize]);
            let (i, j) = c.pairs()[k as usize];
            // SAFETY: `mine` gives grains in a..b
            unsafe { add(cols, o, mine(i), mine(j)) };
        }
    }
    // its own chunks: a ≤ i < j, and i = b only for a grain whose pairs
    // run on into the next part's chunks
    let below = |g: u32| Some(g as usize).filter(|&g| g < b);
    for ci in c.part_chunks[part]..c.part_chunks[part + 1] {
        let (touch, span) = (&c.touch[ci], c.chunk_pairs(ci));
        // both grains of every pair are this part's (add_all checks it)
        if add_all(cols, a, c, touch, span.clone()) {
            continue;
        }
        let from_a = c.grain_span(span.clone()).is_some_and(|(lo, _)| lo >= a);
        assert!(
            from_a || touch.k.is_empty(),
            "chunk {ci} of part {part} holds grains before the part's"
        );
        let (base, pairs) = (span.start, &c.pairs()[span]);
        for (&k, o) in touch.k.iter().zip(&touch.out) {
            let (i, j) = pairs[(k as usize).wrapping_sub(base)];
            // SAFETY: every grain of the chunk's pairs is at least a
            // (from_a), and `below` gives those below b
            unsafe { add(cols, o, below(i), below(j)) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::columns::Integration;
    use crate::engine::contacts::{Touching, PAIR_CHUNK};
    use crate::engine::state::{Grains, Group};

    /// The parallel gather against the serial sums in pair order, to the
    /// bit, with 1 to 4 parts: grains whose pairs straddle two chunks and
    /// two parts, parts of no chunk, grains of no pair; pairs to any later
    /// grain, and near pairs with a few to the last grains (as a packing
    /// in rows with its plates last), so that chunks within their part
    /// (summed without the far test) and chunks reaching beyond it both run.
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
        let within = gather_of(n, pairs, &mut rng);
        assert!(within.iter().all(|&w| w == 0), "random pairs reach far");
        let n = 1600;
        let mut pairs = Vec::new();
        for i in 0..1500u32 {
            for j in i + 1..i + 7 {
                if rng.range(0.0, 1.0) < 0.7 {
                    pairs.push((i, j));
                }
            }
            if i < 150 {
                pairs.push((i, 1500 + i % 100));
            }
        }
        let within = gather_of(n, pairs, &mut rng);
        assert!(within[1] > 0 && within[3] > 0, "near pairs: {within:?}");
        // a chain: each part's last chunk ends with a pair to the next
        // part's first grain, the largest second grain a chunk within its
        // part could not have
        let chain = (0..4999u32).map(|i| (i, i + 1)).collect();
        let within = gather_of(5000, chain, &mut rng);
        assert!(within[1] > 0, "a chain: {within:?}");
    }

    /// `n` free grains and their chain of pairs (i, i + 1), indexed.
    fn chain_of(n: usize) -> (usize, Grains, Contacts) {
        let mut g = Grains::default();
        for _ in 0..n {
            g.push(Group::Free, Vector::zeros(), Vector::zeros(), 0.0, 0.5, 1.0);
        }
        let mut c = Contacts::default();
        c.set_pairs((0..n as u32 - 1).map(|i| (i, i + 1)).collect());
        c.reindex(&g.radius, &g.mass);
        (n, g, c)
    }

    /// The unchecked sums take a chunk only if its grains are all the
    /// part's: a part that does not hold them gets nothing added and
    /// `false` (the checked sums follow), and a touching pair outside the
    /// run of pairs given panics instead of writing out of bounds.
    #[test]
    fn add_all_sums_only_grains_of_its_part() {
        let (_, mut g, c) = chain_of(40);
        let out = ContactForce {
            force: crate::math::vector(1.0, -2.0),
            n_cross_fs: 0.5,
            lever_i: 0.5,
            lever_j: 0.5,
            ..ContactForce::default()
        };
        let touch = Touching {
            k: vec![2, 30],
            out: vec![out; 2],
            far: Vec::new(),
        };
        let (k, x0) = (Integration::new(&g, 1e-4), g.x.clone());
        let mut cols = GrainCols::new(&mut g, &k, &x0, &mut []);
        let (_, mut part) = cols.reborrow().split_at(20);
        let span = 0..c.pairs().len();
        assert!(
            !add_all(&mut part, 20, &c, &touch, span.clone()),
            "grains 2, 3 are not the part's"
        );
        assert!(part.f.iter().all(|f| *f == Vector::zeros()));
        assert!(add_all(&mut cols, 0, &c, &touch, span));
        assert_eq!(
            (cols.f[2], cols.f[3], cols.f[31]),
            (out.force, -out.force, -out.force)
        );
        assert_eq!(cols.torque[30], -0.25);
        let outside = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            add_all(&mut cols, 0, &c, &touch, 0..10)
        }));
        assert!(outside.is_err(), "pair 30 lies outside 0..10");
    }

    /// A part whose chunk holds grains before the part's first (a pair list
    /// cut wrongly) panics instead of indexing before its columns.
    #[test]
    fn a_part_refuses_a_chunk_of_earlier_grains() {
        let (n, mut g, mut c) = chain_of(40);
        c.touch = vec![Touching {
            k: vec![2],
            out: vec![ContactForce::default()],
            far: Vec::new(),
        }];
        c.n_touch = 1;
        (c.parts, c.part_chunks) = (vec![0, 20, n], vec![0, 0, 1]);
        let (k, x0) = (Integration::new(&g, 1e-4), g.x.clone());
        let mut cols = GrainCols::new(&mut g, &k, &x0, &mut []);
        let (_, mut part) = cols.reborrow().split_at(20);
        let refused =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| sum_part(&mut part, &c, 1)));
        assert!(refused.is_err(), "grains 2 and 3 lie before part 1");
    }

    /// [`parallel_gather_sums_every_grain_in_pair_order`] for one pair
    /// list of `n` grains; returns, per part count 1..=4, the chunks of
    /// parts but the last (which ends with the grains) whose pairs all lie
    /// within their part.
    fn gather_of(n: usize, pairs: Vec<(u32, u32)>, rng: &mut crate::rng::SplitMix64) -> Vec<usize> {
        let chunks = pairs.len().div_ceil(PAIR_CHUNK);
        assert!(chunks >= 4, "several chunks");
        let mut g = Grains::default();
        for _ in 0..n {
            g.push(Group::Free, Vector::zeros(), Vector::zeros(), 0.0, 0.5, 1.0);
        }
        let mut c = Contacts::default();
        c.set_pairs(pairs);
        c.reindex(&g.radius, &g.mass);
        let mut within = Vec::new();
        let v = |rng: &mut crate::rng::SplitMix64| {
            crate::math::vector(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0))
        };
        c.touch = (0..chunks)
            .map(|ci| {
                let mut t = Touching::default();
                for k in ci * PAIR_CHUNK..((ci + 1) * PAIR_CHUNK).min(c.pairs().len()) {
                    if rng.range(0.0, 1.0) < 0.5 {
                        t.k.push(k as u32);
                        t.out.push(ContactForce {
                            force: v(rng),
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
            let (i, j) = c.pairs()[k];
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
                .map(|&q| c.pairs().get(q * PAIR_CHUNK).map_or(n, |p| p.0 as usize))
                .collect();
            c.parts[0] = 0;
            let mut inside = 0;
            for t in 0..parts {
                for ci in cb[t]..cb[t + 1] {
                    let hi = ((ci + 1) * PAIR_CHUNK).min(c.pairs().len());
                    let pairs = c.pairs()[ci * PAIR_CHUNK..hi].to_vec();
                    let end = c.parts[t + 1];
                    c.touch[ci].mark_far(&pairs, ci * PAIR_CHUNK, end);
                    let span = c.grain_span(c.chunk_pairs(ci));
                    let within = span.is_some_and(|(_, hi)| hi < end);
                    inside += usize::from(t + 1 < parts && within);
                }
            }
            within.push(inside);
            c.part_chunks = cb;
            g.f.iter_mut().for_each(|f| *f = Vector::zeros());
            g.torque.iter_mut().for_each(|t| *t = 0.0);
            let finish = Finish {
                n_free: n,
                gravity: None,
                walls: None,
                kick: false,
                plates: None,
                next: None,
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(parts)
                .build()
                .expect("pool");
            let (k, x0) = (Integration::new(&g, 1e-4), g.x.clone());
            let cols = GrainCols::new(&mut g, &k, &x0, &mut []);
            pool.install(|| parallel(cols, &c, &finish));
            let (f, t) = (&g.f, &g.torque);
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
        within
    }
}
