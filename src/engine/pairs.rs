//! The pair pass of a force evaluation: per chunk of candidate pairs, the
//! distance pass lists the touching ones, the pairs that came apart are
//! reset, and the contact law runs over the touching ones only, its forces
//! written to the chunk's touching list (the laws: docs/physics.md §2.1,
//! §2.6). Serially one chunk holds every pair; in parallel each thread
//! takes a run of whole chunks of about equal cost. It owns the pairs'
//! history updates and the grain parts of the pass; it never writes a
//! grain (the gather sums the forces).

use super::columns::PairCols;
use super::contact::{hooke_history, liggghts_hooke, ContactForce, Kinematics, PairState};
use super::contacts::{reaches_within, Contacts, Touching, PAIR_CHUNK};
use super::distance::{distance_pass, Hit, HitCols, Hits};
use super::neighbor::Periodic;
use super::slots::{PairConst, PairSlot, NOT_TOUCHING};
use super::state::Grains;
#[cfg(target_arch = "x86_64")]
use super::{hooke_x4, vector_kernels, Simd};
use super::{max_nan, par_map, threads, Params};
use crate::math::Vector;
use crate::scene::{ContactModel, ContactParams};
use std::time::Instant;

/// The cost of a touching pair in the pair passes and the gather, in units
/// of a candidate's distance test, as the two threads of a parallel pass see
/// it: one thread alone measures ≈ 7 for the law and ≈ 2 for the gather
/// (perf, 5k layer), but side by side the memory-bound distance test slows
/// more than the law. With 8 the caller's part took 30 perf points of the
/// pair pass against the helper's 20; 4 was 3.8 % faster at 2 threads on the
/// 5k layer (median of 21 interleaved runs, 0.282 against 0.293 s), equal on
/// the 20k layer, and 2 no better (docs/performance.md). Only the cut
/// changes, not a bit of the results.
const TOUCH_COST: usize = 4;

/// Cut `chunks` pair chunks into one run per share (`shares` sum to 1; run
/// t: chunks `cb[t]..cb[t + 1]`) holding about that share of their cost, by
/// their candidates and last touching pairs; also each run's cost.
fn chunk_bounds(c: &Contacts, chunks: usize, shares: &[f64]) -> (Vec<usize>, Vec<f64>) {
    let parts = shares.len();
    let cost = |ci: usize| {
        let len = (c.pairs().len() - ci * PAIR_CHUNK).min(PAIR_CHUNK);
        len + TOUCH_COST * c.touch.get(ci).map_or(0, |t| t.k.len())
    };
    let total: usize = (0..chunks).map(cost).sum();
    // the cost at which run t ends
    let ends: Vec<f64> = shares
        .iter()
        .scan(0.0, |cum, s| {
            *cum += s;
            Some(total as f64 * *cum)
        })
        .collect();
    let mut cb = Vec::with_capacity(parts + 1);
    cb.push(0);
    let mut acc = 0;
    for ci in 0..chunks {
        let before = acc as f64;
        acc += cost(ci);
        // close run t at the chunk boundary nearest its end
        while cb.len() < parts && acc as f64 >= ends[cb.len() - 1] {
            let target = ends[cb.len() - 1];
            let cut = if target - before < acc as f64 - target {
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
    let run_cost = cb
        .windows(2)
        .map(|w| (w[0]..w[1]).map(cost).sum::<usize>() as f64)
        .collect();
    (cb, run_cost)
}

/// The LAMMPS law's parameters, dt and step when the law pass may run it
/// four contacts at a time (`hooke_x4`: μ ≠ 0 and the history update on;
/// the same bits as the scalar law).
#[derive(Debug, Clone, Copy)]
pub(super) struct FourLanes {
    pub params: ContactParams,
    pub dt: f64,
}

/// A contact law for the pair pass: `eval(pair constants, the two grains'
/// state, hit, slot) -> forces` of a touching pair, whether a separated
/// pair keeps its shear (LIGGGHTS), and the four-lane form if it has one.
struct Law<L> {
    eval: L,
    keep_shear: bool,
    x4: Option<FourLanes>,
    /// The step of this evaluation: a pair that starts touching gets it
    /// as its `start` ([`mark_changes`]).
    step: u64,
}

/// The kinematics of a touching pair for the LAMMPS law (the rolling term
/// `wr` as LAMMPS forms it).
#[inline(always)]
pub(super) fn lammps_kinematics(k: &PairConst, s: &PairState, h: &Hit) -> Kinematics {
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

/// The pair pass of step `step` (`update`: the history increments, false
/// for the setup call); returns the largest overlap / smaller radius of
/// the touching pairs.
///
/// Two passes over the candidates: a tight distance pass that lists the
/// touching ones (the pairs that came apart are then found per contact by
/// [`mark_changes`]), then the contact law over that list only (most
/// candidates are apart, and the law's square roots and divisions pipeline
/// better in a loop of their own). Each slot sees the same operations as in
/// a single pass, so the result is the same to the bit.
pub(super) fn pair_forces(
    g: &Grains,
    contacts: &mut Contacts,
    params: &Params,
    step: u64,
    update: bool,
    par: bool,
) -> f64 {
    let (dt, geo) = (params.dt, params.geo);
    match params.contact.model {
        ContactModel::LammpsHooke => {
            let p = params.contact;
            let eval = |k: &PairConst, s: &PairState, h: &Hit, slot: &mut PairSlot| {
                hooke_history(&p, &lammps_kinematics(k, s, h), &mut slot.shear, dt, update)
            };
            let x4 = (update && p.mu != 0.0).then_some(FourLanes { params: p, dt });
            let law = Law {
                eval,
                keep_shear: false,
                x4,
                step,
            };
            Pass { g, geo, law: &law }.run(contacts, par)
        }
        ContactModel::LiggghtsHooke(mat) => {
            let (mu, limit) = (params.contact.mu, params.contact.limit_damping);
            let eval = |_: &PairConst, &s: &PairState, h: &Hit, slot: &mut PairSlot| {
                let s = PairState {
                    del: h.del,
                    rsq: h.rsq,
                    ..s
                };
                liggghts_hooke(&mat, mu, limit, &s, &mut slot.shear, dt, update)
            };
            let law = Law {
                eval,
                keep_shear: true,
                x4: None,
                step,
            };
            Pass { g, geo, law: &law }.run(contacts, par)
        }
    }
}

/// What every chunk of a pair pass reads: the grains, the box, the law.
struct Pass<'a, L> {
    g: &'a Grains,
    geo: Periodic,
    law: &'a Law<L>,
}

/// A run of whole chunks: their pair columns, hit rows (`PAIR_CHUNK + 1`
/// per chunk in parallel, all of them serially) and touching lists, and
/// with `end` (a parallel pass) the end of the grains of its part.
struct Chunks<'a> {
    pairs: PairCols<'a>,
    hits: HitCols<'a>,
    touch: &'a mut [Touching],
    /// Each chunk's largest second grain (`Contacts::pass_cols`).
    reach: &'a [u32],
    end: Option<usize>,
}

impl Chunks<'_> {
    /// The first `q` chunks (`per` hit rows each) and the rest.
    fn split_at(self, q: usize, per: usize) -> (Self, Self) {
        let np = (q * PAIR_CHUNK).min(self.pairs.len());
        let (pa, pb) = self.pairs.split_at(np);
        let (ha, hb) = self.hits.split_at(q * per);
        let (ta, tb) = self.touch.split_at_mut(q);
        let (ra, rb) = self.reach.split_at(q.min(self.reach.len()));
        let a = Chunks {
            pairs: pa,
            hits: ha,
            touch: ta,
            reach: ra,
            end: self.end,
        };
        let b = Chunks {
            pairs: pb,
            hits: hb,
            touch: tb,
            reach: rb,
            end: self.end,
        };
        (a, b)
    }
}

impl<L> Pass<'_, L>
where
    L: Fn(&PairConst, &PairState, &Hit, &mut PairSlot) -> ContactForce + Sync,
{
    /// The pass over every pair of `c`, serially or in parallel; returns
    /// the largest overlap / smaller radius.
    fn run(&self, c: &mut Contacts, par: bool) -> f64 {
        if par {
            return self.parallel(c);
        }
        // no candidate pair (a lone grain, nothing within the skin): no hit
        // and nothing touching, now or before (a touching pair is always a
        // candidate), so the passes would only walk empty lists
        if c.pairs().is_empty() {
            return 0.0;
        }
        // serial: one chunk of every pair
        c.hits.reserve_rows(c.pairs().len() + 1);
        if c.n_touch != 1 {
            c.split_touching(1);
        }
        let (pairs, hits, touch, _) = c.pass_cols();
        self.chunk(Chunks {
            pairs,
            hits,
            touch,
            reach: &[],
            end: None,
        })
    }

    /// Both passes in parallel over chunks of pairs (each chunk's hits and
    /// touching list are its own), one run of whole chunks per part; sets
    /// the parts the gather then splits the grains by.
    fn parallel(&self, c: &mut Contacts) -> f64 {
        let per = PAIR_CHUNK + 1;
        let chunks = c.pairs().len().div_ceil(PAIR_CHUNK);
        c.hits.reserve_rows(chunks * per);
        // each chunk finds the pairs that came apart in its own part of the
        // last touching list: split a single list (after a rebuild, a
        // restore or a serial step) by chunk
        if c.n_touch != chunks {
            c.split_touching(chunks);
        }
        let parts = threads().clamp(1, chunks.max(1));
        // the parts' shares from their measured speeds (balance.rs); the
        // clock leaves the contacts while their columns are lent out
        let mut clock = std::mem::take(&mut c.clock);
        let (cb, cost) = chunk_bounds(c, chunks, &clock.shares(parts));
        clock.cut(cost);
        let n = self.g.len();
        c.parts = cb
            .iter()
            .map(|&q| c.pairs().get(q * PAIR_CHUNK).map_or(n, |p| p.0 as usize))
            .collect();
        c.parts[0] = 0;
        c.part_chunks.clone_from(&cb);
        let ends = c.parts[1..].to_vec();
        let (pairs, hits, touch, reach) = c.pass_cols();
        let mut rest = Chunks {
            pairs,
            hits,
            touch,
            reach,
            end: None,
        };
        let mut work = Vec::with_capacity(parts);
        for t in 0..parts {
            let (mut part, tail) = rest.split_at(cb[t + 1] - cb[t], per);
            part.end = Some(ends[t]);
            work.push((t, part));
            rest = tail;
        }
        let deepest = par_map(work, |(t, part)| {
            let start = Instant::now();
            let deepest = self.chunks(part, per);
            clock.add(t, start.elapsed());
            deepest
        })
        .into_iter()
        .fold(0.0, max_nan);
        c.clock = clock;
        deepest
    }

    /// The chunks of one part in turn (`per` hit rows each).
    fn chunks(&self, part: Chunks, per: usize) -> f64 {
        let mut deepest = 0.0;
        let mut rest = part;
        while !rest.touch.is_empty() {
            let (one, tail) = rest.split_at(1, per);
            deepest = max_nan(deepest, self.chunk(one));
            rest = tail;
        }
        deepest
    }

    /// One chunk: the distance pass, the reset of the pairs that came
    /// apart, the law, and in a parallel pass the far list for the gather.
    fn chunk(&self, ch: Chunks) -> f64 {
        let Chunks {
            mut pairs,
            mut hits,
            touch,
            reach,
            end,
        } = ch;
        let touch = &mut touch[0];
        let p = &pairs;
        let nh = distance_pass(
            &self.g.x, &self.geo, p.offsets, p.indexed, p.cut_sq, &mut hits,
        );
        let rows = hits.rows(nh);
        let keep_shear = self.law.keep_shear;
        let step = self.law.step;
        mark_changes(&touch.k, pairs.base, rows.k, pairs.slots, keep_shear, step);
        let deepest = law_pass(self.g, &mut pairs, rows, touch, self.law);
        match end {
            // no pair of the chunk reaches past its part's grains
            Some(end) if reach.first().is_some_and(|&r| reaches_within(r, end)) => {
                touch.far.clear()
            }
            Some(end) => touch.mark_far(pairs.pairs, pairs.base, end),
            None => {}
        }
        deepest
    }
}

/// The slots of the pairs whose contact ended or began: those of the last
/// evaluation's touching list `prev` (indices from `base`, the chunk's
/// first pair) that are not among this pass's `hits` are reset, and the
/// hits not in `prev` that are not yet touching get `start = step` (every
/// pair of `prev` already has its start, so the law need not test it).
/// The reset is the only one of the history in LAMMPS; LIGGGHTS 3.8
/// (`keep_shear`) keeps a separated pair's shear until the next rebuild,
/// see [`Contacts::rebuild`]. Both lists ascend, so a merge finds them (per
/// contact, not per candidate).
fn mark_changes(
    prev: &[u32],
    base: usize,
    hits: &[u32],
    slots: &mut [PairSlot],
    keep_shear: bool,
    step: u64,
) {
    let (mut h, mut t) = (0, 0);
    // most contacts go on touching with no new one between them: a run of
    // eight of the last list that is the next eight hits is passed at once
    // (a comparison the compiler makes one vector operation)
    const RUN: usize = 8;
    let b = base as u32;
    let begin = |slot: &mut PairSlot| {
        if slot.start == NOT_TOUCHING {
            slot.start = step;
        }
    };
    while t < prev.len() {
        if let (Some(p8), Some(h8)) = (prev.get(t..t + RUN), hits.get(h..h + RUN)) {
            let mut same = true;
            for q in 0..RUN {
                same &= p8[q].wrapping_sub(b) == h8[q];
            }
            if same {
                (t, h) = (t + RUN, h + RUN);
                continue;
            }
        }
        let k = prev[t] as usize - base;
        t += 1;
        // past the new contacts before this pair
        while h < hits.len() && (hits[h] as usize) < k {
            begin(&mut slots[hits[h] as usize]);
            h += 1;
        }
        if h < hits.len() && hits[h] as usize == k {
            // still touching: past it, the lists align again
            h += 1;
        } else {
            let slot = &mut slots[k];
            if !keep_shear {
                slot.shear = Vector::zeros();
            }
            slot.start = NOT_TOUCHING;
        }
    }
    // the new contacts after the last list's
    for &k in &hits[h..] {
        begin(&mut slots[k as usize]);
    }
}

/// The bounds the law pass's unchecked reads rely on: every grain index of
/// the pairs (below `indexed`) is one of `gr`'s grains, the columns of
/// `cols` have one length, and every hit is one of its pairs.
#[inline]
fn assert_bounds(gr: &Grains, cols: &PairCols, hits: &Hits) {
    let n = cols
        .indexed
        .expect("pair list not indexed for these grains");
    assert!(
        n <= gr.v.len() && n <= gr.omega.len() && n <= gr.radius.len() && n <= gr.mass.len(),
        "pair list indexed for more grains than these"
    );
    let m = cols.pairs.len();
    assert!(cols.consts.len() == m && cols.slots.len() == m && cols.offsets.len() == m);
    assert!((largest(hits.k) as usize) < m || hits.len() == 0);
}

/// The largest of `k` (0 if empty): on AVX2 eight at a time (`vpmaxud`;
/// the baseline's SSE2 has no unsigned 32-bit maximum, and its emulation
/// cost four instructions an index: docs/performance.md, "The
/// distance pass's offsets").
fn largest(k: &[u32]) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if vector_kernels(Simd::Avx2) {
        // SAFETY: AVX2 is present
        return unsafe { largest_avx2(k) };
    }
    k.iter().copied().fold(0, u32::max)
}

/// [`largest`] compiled for AVX2.
///
/// # Safety
///
/// AVX2 is present.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn largest_avx2(k: &[u32]) -> u32 {
    k.iter().copied().fold(0, u32::max)
}

/// The contact law over the hits of one chunk of pairs `cols`, written to
/// `touch` in pair order; returns the largest overlap / smaller radius.
fn law_pass<L>(
    gr: &Grains,
    cols: &mut PairCols,
    hits: Hits,
    touch: &mut Touching,
    law: &Law<L>,
) -> f64
where
    L: Fn(&PairConst, &PairState, &Hit, &mut PairSlot) -> ContactForce,
{
    let (base, pairs, consts) = (cols.base, cols.pairs, cols.consts);
    // sized up front and written in place: a `push` per contact keeps the
    // law's values on the stack around its (cold) reallocation call
    touch.k.clear();
    touch.k.extend(hits.k.iter().map(|&k| base as u32 + k));
    touch.out.resize(hits.len(), ContactForce::default());
    // the bounds of the unchecked reads below, once per call
    assert_bounds(gr, cols, &hits);
    let mut deepest = 0.0;
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if let Some(lanes) = &law.x4 {
        // SAFETY: the instruction sets are present; the bounds are those of
        // `assert_bounds`, and `touch.out` has one entry per hit
        if vector_kernels(Simd::Avx512f) {
            (done, deepest) =
                unsafe { hooke_x4::hooke_law_x8(lanes, gr, cols, hits, &mut touch.out) };
        } else if vector_kernels(Simd::Avx2) {
            (done, deepest) =
                unsafe { hooke_x4::hooke_law_x4(lanes, gr, cols, hits, &mut touch.out) };
        }
    }
    let slots = &mut *cols.slots;
    for (l, o) in (done..hits.len()).zip(touch.out[done..].iter_mut()) {
        let h = &hits.get(l);
        let k = h.k as usize;
        // SAFETY: k < pairs.len() = consts.len() = slots.len(), and every
        // index of the list is below `indexed` ≤ each grain array's length
        // (`assert_bounds`; `Contacts::reindex` checked the indices). The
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
        let out = (law.eval)(c, &s, h, slot);
        deepest = max_nan(deepest, out.overlap * c.inv_rmin);
        *o = out;
    }
    deepest
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_runs_cover_all_chunks_with_about_equal_cost() {
        // 10 chunks; the first 3 dense (many touching pairs), the rest sparse
        let n = 10 * PAIR_CHUNK;
        let mut c = Contacts::default();
        c.set_pairs((0..n as u32).map(|k| (k / 4, k / 4 + 1)).collect());
        c.touch = (0..10)
            .map(|ci| Touching {
                k: (0..if ci < 3 { 500 } else { 20 }).collect(),
                ..Touching::default()
            })
            .collect();
        c.n_touch = 10;
        let even = |parts: usize| vec![1.0 / parts as f64; parts];
        for parts in 1..=4 {
            let (cb, cost) = chunk_bounds(&c, 10, &even(parts));
            assert_eq!(cost.len(), parts);
            assert_eq!(cb.len(), parts + 1);
            assert_eq!((cb[0], cb[parts]), (0, 10));
            assert!(cb.windows(2).all(|w| w[0] <= w[1]), "{cb:?}");
        }
        // two parts: the cut is the chunk boundary that balances the runs'
        // costs best (the dense chunks weigh several sparse ones)
        let cost_of = |ci: usize| (PAIR_CHUNK + TOUCH_COST * if ci < 3 { 500 } else { 20 }) as i64;
        let imbalance =
            |q: usize| ((0..q).map(cost_of).sum::<i64>() - (q..10).map(cost_of).sum::<i64>()).abs();
        let (cb, cost) = chunk_bounds(&c, 10, &even(2));
        assert!((0..=10).all(|q| imbalance(cb[1]) <= imbalance(q)), "{cb:?}");
        assert_eq!(cost[0] as i64, (0..cb[1]).map(cost_of).sum::<i64>());
        // uneven shares (balance.rs): the first run ends nearest its share
        let total: i64 = (0..10).map(cost_of).sum();
        for share in [0.2, 0.35, 0.6, 0.8] {
            let (cb, _) = chunk_bounds(&c, 10, &[share, 1.0 - share]);
            let off =
                |q: usize| ((0..q).map(cost_of).sum::<i64>() as f64 - share * total as f64).abs();
            assert!((0..=10).all(|q| off(cb[1]) <= off(q)), "{share}: {cb:?}");
        }
        assert!(
            (1..=3).contains(&cb[1]),
            "the first run ends within the dense chunks: {cb:?}"
        );
    }

    /// Long lists that mostly agree (the runs of eight passed at once),
    /// with pairs coming apart and new ones between them at random: the
    /// pairs reset are exactly those of the last list not hit now.
    #[test]
    fn long_touching_lists_reset_exactly_the_pairs_that_came_apart() {
        let mut rng = crate::rng::SplitMix64::new(3);
        let touched = PairSlot {
            shear: Vector::new(1e-3, -2e-3),
            start: 4,
        };
        for case in 0..200 {
            let (base, m) = (1000 * case, 600);
            let (mut prev, mut hits) = (Vec::new(), Vec::new());
            // a gone or new pair about once in `1 / p` contacts, in bursts
            let p = [0.0, 0.01, 0.05, 0.3][case % 4];
            for k in 0..m {
                let r = rng.range(0.0, 1.0);
                if r < 0.5 {
                    continue;
                }
                let gone = rng.range(0.0, 1.0) < p;
                let new = rng.range(0.0, 1.0) < p;
                if !new {
                    prev.push((base + k) as u32);
                }
                if !gone {
                    hits.push(k as u32);
                }
            }
            // a pair of the last list is touching, any other is not
            let was = |k: usize| prev.contains(&((base + k) as u32));
            let mut slots: Vec<PairSlot> = (0..m)
                .map(|k| if was(k) { touched } else { PairSlot::default() })
                .collect();
            mark_changes(&prev, base, &hits, &mut slots, false, 11);
            for (k, s) in slots.iter().enumerate() {
                let is = hits.contains(&(k as u32));
                let start = match (was(k), is) {
                    (true, true) => touched.start,
                    (false, true) => 11,
                    _ => NOT_TOUCHING,
                };
                assert_eq!(s.start, start, "case {case}, pair {k}");
            }
        }
    }

    /// The largest hit index, on whichever kernel this CPU runs, is the
    /// scalar one: empty, short and long lists, the largest anywhere.
    #[test]
    fn largest_hit_is_the_scalar_maximum() {
        let mut rng = crate::rng::SplitMix64::new(9);
        assert_eq!(largest(&[]), 0);
        for n in [1, 7, 8, 9, 31, 1000] {
            for at in [0, n / 2, n - 1] {
                let mut k: Vec<u32> = (0..n).map(|_| rng.range(0.0, 1e6) as u32).collect();
                k[at] = u32::MAX - 1;
                assert_eq!(largest(&k), u32::MAX - 1, "n {n}, at {at}");
                k[at] = 0;
                assert_eq!(largest(&k), k.iter().copied().fold(0, u32::max));
            }
        }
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
            mark_changes(&prev, 100, &hits, &mut slots, keep_shear, 11);
            for (k, s) in slots.iter().enumerate() {
                let reset = k == 1 || k == 4;
                assert_eq!(s.start == NOT_TOUCHING, reset, "slot {k}");
                let kept = !reset || keep_shear;
                assert_eq!(s.shear == touched.shear, kept, "shear of {k}");
            }
        }
    }
}
