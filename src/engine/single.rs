//! Per-contact values as LAMMPS reports them: `compute pair/local` calls
//! `PairGranHookeHistory::single()`, which re-evaluates each contact with the
//! stored history (already incremented and projected in this step, never
//! rescaled) and the end-of-step velocities. The native contact dump keeps
//! the forces actually applied (half-step velocities); this module gives the
//! LAMMPS numbers so that the two can be compared exactly.

use crate::math::Vector;
use crate::scene::ContactModel;

use super::contact::{hooke_history, Kinematics};
use super::{Grains, System};

/// One row of LAMMPS' per-contact output (`dist force p1 p2 p4`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingleContact {
    /// Grain ids, id1 < id2 (forces are on id1).
    pub ids: (u32, u32),
    /// Centre distance.
    pub dist: f64,
    /// Signed normal force r·ccel.
    pub normal: f64,
    /// Tangential force on id1.
    pub tangential: Vector,
    /// |tangential|.
    pub tangential_norm: f64,
}

impl System {
    /// Touching pairs evaluated like LAMMPS `single()` (gran/hooke/history
    /// model only; empty for the LIGGGHTS model).
    pub fn single_contacts(&self) -> Vec<SingleContact> {
        let p = self.params.contact;
        if p.model != ContactModel::LammpsHooke {
            return Vec::new();
        }
        let g: &Grains = &self.grains;
        let geo = &self.params.geo;
        let mut out = Vec::new();
        for (&(i, j), slot) in self.contacts.pairs().iter().zip(&self.contacts.slots) {
            let (i, j) = (i as usize, j as usize);
            let del = geo.delta(&g.x[i], &g.x[j]);
            let rsq = del.norm_squared();
            let radsum = g.radius[i] + g.radius[j];
            if rsq >= radsum * radsum {
                continue;
            }
            let r = rsq.sqrt();
            let (mi, mj) = (g.mass[i], g.mass[j]);
            let k = Kinematics {
                del,
                rsq,
                radsum,
                v_rel: g.v[i] - g.v[j],
                wr: (g.radius[i] * g.omega[i] + g.radius[j] * g.omega[j]) * (1.0 / r),
                meff: mi * mj / (mi + mj),
                radius_i: g.radius[i],
                radius_j: g.radius[j],
            };
            // single() never writes the history back: evaluate on a copy
            let mut shear = slot.shear;
            let c = hooke_history(&p, &k, &mut shear, self.params.dt, false);
            out.push(SingleContact {
                ids: (Grains::id(i), Grains::id(j)),
                dist: r,
                normal: c.normal,
                tangential: c.tangential,
                tangential_norm: c.tangential.norm(),
            });
        }
        out
    }
}
