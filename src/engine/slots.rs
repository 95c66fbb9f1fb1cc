//! The element types of the per-pair and per-wall columns: a contact's
//! history slot (tangential displacement and start step), a wall contact's
//! slot with its last forces, and a candidate pair's constants. Plain data
//! that the contact lists, the passes and the column views share; owns no
//! list and computes nothing but the touching test.

use super::contact::ContactForce;
use crate::math::Vector;

/// Marker of "not in contact" in [`PairSlot::start`].
pub const NOT_TOUCHING: u64 = u64::MAX;

/// History of one candidate pair (its forces of the last evaluation are in
/// the touching list, `Contacts::touching_forces`).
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
