//! The candidate pairs' columns and their contact history: the pair list
//! with its per-pair constants (`reindex`), the history slots of pairs and
//! walls, and the touching lists of the last force evaluation, per chunk
//! of [`PAIR_CHUNK`] pairs. A rebuild carries the history of the touching
//! pairs to their new indices. It owns every change of the pair list and
//! the bound the unchecked kernels rely on (`indexed`); it computes no
//! force and writes no grain.

use super::balance::PartClock;
use super::columns::PairCols;
use super::contact::ContactForce;
use super::distance::{offsets_of, HitCols, HitList};
use super::slots::{PairConst, PairSlot, WallSlot};
use std::ops::Range;

/// Pairs per chunk of the pair pass (the unit of its parallel runs and of
/// the touching lists).
pub(super) const PAIR_CHUNK: usize = 1024;

/// The touching pairs of one chunk of the pair list at the last force
/// evaluation, in pair order: their pair indices and forces.
#[derive(Debug, Clone, Default)]
pub(super) struct Touching {
    pub k: Vec<u32>,
    pub out: Vec<ContactForce>,
    /// After a parallel pair pass: the positions in this list of the pairs
    /// whose second grain lies beyond the grains of the chunk's part (the
    /// only ones the gather of a later part reads).
    pub far: Vec<u32>,
}

impl Touching {
    /// Set `far` for a chunk whose part ends before grain `end` (`pairs`:
    /// the chunk's pairs, the first of index `base`).
    pub(super) fn mark_far(&mut self, pairs: &[(u32, u32)], base: usize, end: usize) {
        // every position is written at the list's end, which advances only
        // for a far pair (no branch: which pairs are far is data-dependent)
        self.far.resize(self.k.len() + 1, 0);
        let mut n = 0;
        for (pos, &k) in self.k.iter().enumerate() {
            self.far[n] = pos as u32;
            n += usize::from(pairs[k as usize - base].1 as usize >= end);
        }
        self.far.truncate(n);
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
    /// other constants: with `offsets`, all the distance pass reads).
    cut_sq: Vec<f64>,
    /// Per pair: its grains' position offsets (2i, 2j), made by `reindex`
    /// from the pairs it checked (`distance::offsets_of`).
    offsets: Vec<(u32, u32)>,
    /// Per pair: the constants of the contact law.
    consts: Vec<PairConst>,
    /// Per chunk of [`PAIR_CHUNK`] pairs: the largest grain of its pairs
    /// (the second, as i < j; set with the constants by `reindex`). A part
    /// of the grains that ends beyond it holds both grains of every pair of
    /// the chunk whose first grain it holds: the passes skip the far test
    /// there.
    reach: Vec<u32>,
    /// Per chunk: the smallest grain of its pairs (with `reach`, the span
    /// of the chunk's grains that [`Contacts::grain_span`] gives).
    floor: Vec<u32>,
    /// Where the grain parts of the parallel passes start (see
    /// [`super::part_bounds`]; set by each parallel pair pass).
    pub(super) parts: Vec<usize>,
    /// The runs of chunks of those parts (part t: chunks
    /// `part_chunks[t]..part_chunks[t + 1]`).
    pub(super) part_chunks: Vec<usize>,
    /// The parts' measured times and speeds, which weigh the next cut.
    pub(super) clock: PartClock,
    /// Scratch of the distance pass: the touching pairs of this step (per
    /// parallel chunk: `PAIR_CHUNK + 1` each).
    pub(super) hits: HitList,
    /// The touching pairs and their forces of the last evaluation, per
    /// chunk (`touch[..n_touch]`; one chunk serially).
    pub(super) touch: Vec<Touching>,
    pub(super) n_touch: usize,
}

impl Contacts {
    /// Replace the pair list, carrying over the history of pairs present in both
    /// that were touching at the last force evaluation (both lists are sorted:
    /// a linear merge), and their last forces. In LAMMPS a separated pair's
    /// history is already zero; LIGGGHTS 3.8 keeps a separated pair's shear
    /// until this point and only carries touching pairs across a rebuild.
    pub(super) fn rebuild(&mut self, new_pairs: Vec<(u32, u32)>) {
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

    /// The pairs as their grains' offsets (2i, 2j) (after `reindex`;
    /// `distance::offsets_of`).
    pub(super) fn offsets(&self) -> &[(u32, u32)] {
        &self.offsets
    }

    /// Replace the pair list; [`Contacts::reindex`] must follow before a
    /// force evaluation.
    pub(crate) fn set_pairs(&mut self, pairs: Vec<(u32, u32)>) {
        self.pairs = pairs;
        self.indexed = None;
        // no chunk is known to lie within a part until `reindex`
        self.reach.clear();
        self.floor.clear();
        self.offsets.clear();
    }

    /// Regroup the touching list into `chunks` lists, chunk c holding the
    /// pairs `c·PAIR_CHUNK..(c + 1)·PAIR_CHUNK` (pair order is kept).
    pub(super) fn split_touching(&mut self, chunks: usize) {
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
    pub(super) fn set_touching(&mut self, t: Touching) {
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
        self.reach.clear();
        self.floor.clear();
        for c in self.pairs.chunks(PAIR_CHUNK) {
            self.reach
                .push(c.iter().map(|p| p.0.max(p.1)).max().unwrap_or(0));
            self.floor
                .push(c.iter().map(|p| p.0.min(p.1)).min().unwrap_or(0));
        }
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
        self.offsets = offsets_of(&self.pairs);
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

/// Whether a chunk whose largest second grain is `reach` has every pair's
/// second grain below `end`.
#[inline]
pub(super) fn reaches_within(reach: u32, end: usize) -> bool {
    (reach as usize) < end
}

/// Wall history per grain (only the nearer plane acts, as in LAMMPS).
#[derive(Debug, Clone, Default)]
pub struct WallContacts {
    /// Per-grain slot.
    pub slots: Vec<WallSlot>,
}

impl Contacts {
    /// The pair columns, all hit rows and the touching lists of the last
    /// evaluation (`touch[..n_touch]`), borrowed at once for a pair pass.
    /// Also each chunk's reach (`reach`).
    pub(super) fn pass_cols(&mut self) -> (PairCols<'_>, HitCols<'_>, &mut [Touching], &[u32]) {
        let cols = PairCols {
            base: 0,
            indexed: self.indexed,
            pairs: &self.pairs,
            offsets: &self.offsets,
            cut_sq: &self.cut_sq,
            consts: &self.consts,
            slots: &mut self.slots,
        };
        (
            cols,
            self.hits.cols(),
            &mut self.touch[..self.n_touch],
            &self.reach,
        )
    }

    /// The smallest and the largest grain of the pairs `k`: the chunk's
    /// span where they lie in one chunk, else `0..indexed`; `None` before
    /// `reindex`, for no pair, or beyond the pair list. The bound of the
    /// gather's unchecked sums (`gather::add_all`).
    pub(super) fn grain_span(&self, k: Range<usize>) -> Option<(usize, usize)> {
        let n = self.indexed?;
        if k.is_empty() || k.end > self.pairs.len() {
            return None;
        }
        let c = k.start / PAIR_CHUNK;
        if c == (k.end - 1) / PAIR_CHUNK {
            let (lo, hi) = (*self.floor.get(c)?, *self.reach.get(c)?);
            return Some((lo as usize, hi as usize));
        }
        Some((0, n.checked_sub(1)?))
    }

    /// The pairs of chunk `c` (of [`PAIR_CHUNK`]; the last may be short).
    pub(super) fn chunk_pairs(&self, c: usize) -> Range<usize> {
        let m = self.pairs.len();
        (c * PAIR_CHUNK).min(m)..((c + 1) * PAIR_CHUNK).min(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vector;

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

    /// The grain span of a run of pairs: its chunk's smallest and largest
    /// grain where it lies in one chunk, all grains across chunks, nothing
    /// before `reindex`, for no pair or beyond the list.
    #[test]
    fn grain_span_bounds_the_grains_of_a_run_of_pairs() {
        let n = 3000;
        let mut pairs: Vec<(u32, u32)> = (0..2 * PAIR_CHUNK as u32).map(|i| (i, i + 3)).collect();
        pairs.push((5, 2999));
        let mut c = Contacts::default();
        c.set_pairs(pairs);
        assert_eq!(c.grain_span(0..4), None, "before reindex");
        let (radius, mass) = (vec![0.5; n], vec![1.0; n]);
        c.reindex(&radius, &mass);
        let chunk = PAIR_CHUNK;
        assert_eq!(c.grain_span(10..12), Some((0, chunk + 2)));
        assert_eq!(c.grain_span(chunk..chunk + 1), Some((chunk, 2 * chunk + 2)));
        assert_eq!(c.grain_span(chunk - 1..chunk + 1), Some((0, n - 1)));
        // the last, short chunk holds the pair to the last grain
        assert_eq!(c.grain_span(2 * chunk..2 * chunk + 1), Some((5, 2999)));
        assert_eq!(c.chunk_pairs(2), 2 * chunk..2 * chunk + 1);
        assert_eq!(c.chunk_pairs(3), 2 * chunk + 1..2 * chunk + 1);
        assert_eq!(c.grain_span(3..3), None, "no pair");
        assert_eq!(c.grain_span(0..2 * chunk + 2), None, "beyond the list");
        c.set_pairs(vec![(0, 1)]);
        assert_eq!(c.grain_span(0..1), None, "a new list before reindex");
    }

    /// A rebuild keeps the history and last forces of the touching pairs
    /// under their new indices, in pair order.
    #[test]
    fn rebuild_carries_touching_pairs_and_their_forces() {
        let mut c = Contacts {
            slots: vec![PairSlot::default(); 4],
            ..Contacts::default()
        };
        c.set_pairs(vec![(0, 1), (0, 2), (1, 3), (2, 3)]);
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
}
