//! The borrowed views of the engine's two column sets: [`GrainCols`], the
//! per-grain columns of a run of grains, and [`PairCols`], the per-pair
//! columns of a run of candidate pairs. A parallel pass cuts each view once
//! per thread part with `split_at`, so that every part holds its own rows
//! of every column. The views only borrow: they own no state and compute
//! nothing.

use super::slots::{PairConst, PairSlot, WallSlot};
use super::state::Grains;
use crate::math::Vector;

/// Per-grain constants of the velocity-Verlet half kicks.
#[derive(Debug, Clone, Default)]
pub(super) struct Integration {
    /// Free grains are `0..n_free` (plates follow).
    pub n_free: usize,
    /// dtf / m.
    pub dtfm: Vec<f64>,
    /// dtf / κ / (r r m).
    pub dtirotate: Vec<f64>,
}

/// The per-grain columns of grains `lo..lo + len()`: the state the passes
/// update, the constants they read and the wall slots (one per grain with
/// walls, none without). Every column but `wall` has one length.
pub(super) struct GrainCols<'a> {
    /// Index of the first grain.
    pub lo: usize,
    pub x: &'a mut [Vector],
    pub v: &'a mut [Vector],
    pub omega: &'a mut [f64],
    pub f: &'a mut [Vector],
    pub torque: &'a mut [f64],
    pub radius: &'a [f64],
    pub mass: &'a [f64],
    /// dt/2 / m.
    pub dtfm: &'a [f64],
    /// dt/2 / (κ r² m).
    pub dtir: &'a [f64],
    /// Positions at the last neighbour build.
    pub x0: &'a [Vector],
    pub wall: &'a mut [WallSlot],
}

impl<'a> GrainCols<'a> {
    /// All grains, with their half-kick constants, build positions and
    /// wall slots.
    pub fn new(
        g: &'a mut Grains,
        k: &'a Integration,
        x0: &'a [Vector],
        wall: &'a mut [WallSlot],
    ) -> Self {
        Self {
            lo: 0,
            x: &mut g.x,
            v: &mut g.v,
            omega: &mut g.omega,
            f: &mut g.f,
            torque: &mut g.torque,
            radius: &g.radius,
            mass: &g.mass,
            dtfm: &k.dtfm,
            dtir: &k.dtirotate,
            x0,
            wall,
        }
    }

    /// Number of grains.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// How many of these grains, from the first, are free: those below
    /// `n_free` (free grains come first, the plates' follow).
    pub fn free_len(&self, n_free: usize) -> usize {
        n_free.clamp(self.lo, self.lo + self.len()) - self.lo
    }

    /// The first `k` grains and the rest.
    pub fn split_at(self, k: usize) -> (Self, Self) {
        let (x, xb) = self.x.split_at_mut(k);
        let (v, vb) = self.v.split_at_mut(k);
        let (omega, wb) = self.omega.split_at_mut(k);
        let (f, fb) = self.f.split_at_mut(k);
        let (torque, tb) = self.torque.split_at_mut(k);
        let (radius, rb) = self.radius.split_at(k);
        let (mass, mb) = self.mass.split_at(k);
        let (dtfm, db) = self.dtfm.split_at(k);
        let (dtir, ib) = self.dtir.split_at(k);
        let (x0, x0b) = self.x0.split_at(k);
        let (wall, sb) = self.wall.split_at_mut(k.min(self.wall.len()));
        let a = Self {
            lo: self.lo,
            x,
            v,
            omega,
            f,
            torque,
            radius,
            mass,
            dtfm,
            dtir,
            x0,
            wall,
        };
        let b = Self {
            lo: self.lo + k,
            x: xb,
            v: vb,
            omega: wb,
            f: fb,
            torque: tb,
            radius: rb,
            mass: mb,
            dtfm: db,
            dtir: ib,
            x0: x0b,
            wall: sb,
        };
        (a, b)
    }

    /// The view again, for a shorter borrow.
    pub fn reborrow(&mut self) -> GrainCols<'_> {
        GrainCols {
            lo: self.lo,
            x: self.x,
            v: self.v,
            omega: self.omega,
            f: self.f,
            torque: self.torque,
            radius: self.radius,
            mass: self.mass,
            dtfm: self.dtfm,
            dtir: self.dtir,
            x0: self.x0,
            wall: self.wall,
        }
    }
}

/// The per-pair columns of pairs `base..base + len()` of the pair list:
/// the pairs, the contact test's threshold, the law's constants and the
/// history slots, all of one length.
pub(super) struct PairCols<'a> {
    /// Index of the first pair in the whole list.
    pub base: usize,
    /// Every grain index of the whole list is below it
    /// ([`super::Contacts::reindex`]; `None`: not indexed).
    pub indexed: Option<usize>,
    pub pairs: &'a [(u32, u32)],
    /// The pairs' position offsets (2i, 2j: `distance::offsets_of`).
    pub offsets: &'a [(u32, u32)],
    /// (r_i + r_j)².
    pub cut_sq: &'a [f64],
    pub consts: &'a [PairConst],
    pub slots: &'a mut [PairSlot],
}

impl PairCols<'_> {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// The first `k` pairs and the rest.
    pub fn split_at(self, k: usize) -> (Self, Self) {
        let (pairs, pb) = self.pairs.split_at(k);
        let (offsets, ob) = self.offsets.split_at(k);
        let (cut_sq, cb) = self.cut_sq.split_at(k);
        let (consts, kb) = self.consts.split_at(k);
        let (slots, sb) = self.slots.split_at_mut(k);
        let a = Self {
            base: self.base,
            indexed: self.indexed,
            pairs,
            offsets,
            cut_sq,
            consts,
            slots,
        };
        let b = Self {
            base: self.base + k,
            indexed: self.indexed,
            pairs: pb,
            offsets: ob,
            cut_sq: cb,
            consts: kb,
            slots: sb,
        };
        (a, b)
    }
}
