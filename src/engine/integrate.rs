//! The first half of a velocity-Verlet step (`fix nve/sphere` disc on the
//! free grains, the plates' own motion through [`super::plates`]), its
//! per-grain constants ([`Integration`]) and the half kick the force
//! evaluation ends with (docs/physics.md §1.5, §2.3). It owns the split of
//! the first half step into parts; it reads no pair and no contact
//! history.

use super::balance::PartClock;
use super::columns::{GrainCols, Integration};
use super::drift::{keep_larger, DriftPass, Fin, Part};
use super::par_map;
use super::plates::{self, PlateBody};
use super::state::{Grains, Group};
use crate::math::INERTIA_FACTOR;
use std::time::Instant;

impl Integration {
    /// The constants of `g` for time step `dt`, computed with the
    /// expressions of the per-step integration (so the same bits).
    pub fn new(g: &Grains, dt: f64) -> Self {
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

/// The constants of one initial integration.
#[derive(Debug)]
pub(super) struct Initial<'a> {
    /// The free grains' pass (drift.rs).
    pub drift: DriftPass,
    /// Free grains are `0..n_free`, the plates' grains follow.
    pub n_free: usize,
    pub plates: &'a [PlateBody],
    /// The step being taken.
    pub step: u64,
}

impl Initial<'_> {
    /// Integrate every grain of `cols` (all grains): the half kick, the
    /// forces and torques spent and zeroed, the drift and the wrap, free
    /// grains by the drift pass and the plates by their drives. With
    /// `bounds` (the parts of the parallel passes, [`super::part_bounds`])
    /// part t runs on thread t, the plates with the last part, whose range
    /// holds their grains (its gather sums their pairs and finishes them),
    /// and each part's time goes to `clock` (balance.rs). Returns the
    /// largest squared displacement from the build positions and whether a
    /// grain escaped.
    pub fn run(&self, cols: GrainCols, bounds: Option<(&[usize], &PartClock)>) -> (f64, bool) {
        let nf = self.n_free;
        let (free, plate_cols) = cols.split_at(nf);
        let Some((bounds, clock)) = bounds else {
            return keep_larger(self.free(free), self.plates(plate_cols));
        };
        let last = bounds.len() - 2;
        let mut work = Vec::with_capacity(bounds.len());
        let (mut rest, mut pl) = (free, Some(plate_cols));
        for (t, p) in bounds.windows(2).enumerate() {
            let (part, tail) = rest.split_at(p[1].min(nf) - p[0].min(nf));
            work.push((t, part, if t == last { pl.take() } else { None }));
            rest = tail;
        }
        par_map(work, |(t, free, pl)| {
            let start = Instant::now();
            let moved = self.free(free);
            let moved = match pl {
                Some(pl) => keep_larger(moved, self.plates(pl)),
                None => moved,
            };
            clock.add(t, start.elapsed());
            moved
        })
        .into_iter()
        .fold((0.0, false), keep_larger)
    }

    /// The drift pass over free grains `cols`.
    fn free(&self, cols: GrainCols) -> (f64, bool) {
        self.drift.run(Part::of(cols))
    }

    /// The finish of the last evaluation without walls (`gravity`, the
    /// final half kick) fused with the drift pass, over free grains `cols`
    /// of an even count ([`DriftPass::finish_and_run`]; `None` without
    /// AVX2, nothing done).
    pub(super) fn finish_free(&self, gravity: Option<f64>, cols: GrainCols) -> Option<(f64, bool)> {
        let mass = cols.mass;
        self.drift
            .finish_and_run(Fin { gravity, mass }, Part::of(cols))
    }

    /// The free grains of `cols` (a part of the grains, free ones first)
    /// and, with `plates`, the plates' grains that follow them: a part's
    /// share of [`Initial::run`] (the gather's, when it does the next
    /// step's first half).
    pub(super) fn part(&self, cols: GrainCols, plates: bool) -> (f64, bool) {
        let free = cols.free_len(self.n_free);
        let (free, rest) = cols.split_at(free);
        let moved = self.free(free);
        if plates && rest.len() > 0 {
            keep_larger(moved, self.plates(rest))
        } else {
            moved
        }
    }

    /// The plates' grains `cols`.
    pub(super) fn plates(&self, cols: GrainCols) -> (f64, bool) {
        plates::initial(self.plates, self.step, &self.drift, cols)
    }
}
