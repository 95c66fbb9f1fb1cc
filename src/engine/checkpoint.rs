//! The whole dynamic state of a [`System`] as plain serde data, for
//! checkpoints: positions, velocities, forces and torques of the last step
//! (the next half kick uses them), contact and wall history with ages and
//! last outputs, plate origins, the step, δ, counters and the positions at
//! the last neighbour build (they decide the next rebuild). Static data
//! (radii, masses, groups, parameters) are rebuilt from the scene and
//! compared, so a state cannot be restored into a different system.
//!
//! Vectors are stored as `[f64; 2]`; with serde_json's `float_roundtrip`
//! every f64 survives bit for bit, so a restored system continues
//! byte-identically.

use serde::{Deserialize, Serialize};

use super::contact::ContactForce;
use super::{PairSlot, System, WallSlot};
use crate::math::Vector;

/// One pair or wall slot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlotState {
    /// Shear history.
    pub shear: [f64; 2],
    /// Step the contact formed ([`super::NOT_TOUCHING`] if not touching).
    pub start: u64,
    /// Force on i of the last evaluation.
    pub force: [f64; 2],
    /// n × fs of the last evaluation.
    pub n_cross_fs: f64,
    /// Signed normal force of the last evaluation.
    pub normal: f64,
    /// Tangential force of the last evaluation.
    pub tangential: [f64; 2],
    /// Sliding flag of the last evaluation.
    pub sliding: bool,
    /// Overlap of the last evaluation.
    pub overlap: f64,
    /// Lever arms of the last evaluation (r_i, r_j; LIGGGHTS: r − δ/2).
    pub lever: [f64; 2],
}

/// The dynamic state of a [`System`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EngineState {
    /// Completed steps.
    pub step: u64,
    /// Current δ.
    pub delta: f64,
    /// Neighbour builds so far.
    pub rebuilds: u64,
    /// Radii (checked against the scene on restore).
    pub radius: Vec<f64>,
    /// Masses (checked against the scene on restore).
    pub mass: Vec<f64>,
    /// Positions.
    pub x: Vec<[f64; 2]>,
    /// Velocities.
    pub v: Vec<[f64; 2]>,
    /// Forces of the last step.
    pub f: Vec<[f64; 2]>,
    /// Angular velocities.
    pub omega: Vec<f64>,
    /// Torques of the last step.
    pub torque: Vec<f64>,
    /// Candidate pairs (i < j, indices).
    pub pairs: Vec<(u32, u32)>,
    /// One slot per pair.
    pub slots: Vec<SlotState>,
    /// Wall slots (one per grain, empty without walls).
    pub wall_slots: Vec<SlotState>,
    /// Plate origins (unwrapped positions at `origin_step`) per plate.
    pub plate_origins: Vec<Vec<[f64; 2]>>,
    /// Origin step per plate.
    pub plate_origin_steps: Vec<u64>,
    /// Positions at the last neighbour build.
    pub x_at_build: Vec<[f64; 2]>,
}

fn arr(v: &Vector) -> [f64; 2] {
    [v.x, v.y]
}

fn vecs(v: &[Vector]) -> Vec<[f64; 2]> {
    v.iter().map(arr).collect()
}

fn unvecs(v: &[[f64; 2]]) -> Vec<Vector> {
    v.iter().map(|a| Vector::new(a[0], a[1])).collect()
}

fn slot_state(s: &PairSlot, out: &ContactForce) -> SlotState {
    SlotState {
        shear: arr(&s.shear),
        start: s.start,
        force: arr(&out.force),
        n_cross_fs: out.n_cross_fs,
        normal: out.normal,
        tangential: arr(&out.tangential),
        sliding: out.sliding,
        overlap: out.overlap,
        lever: [out.lever_i, out.lever_j],
    }
}

fn slot(s: &SlotState) -> (PairSlot, ContactForce) {
    (
        PairSlot {
            shear: Vector::new(s.shear[0], s.shear[1]),
            start: s.start,
        },
        ContactForce {
            force: Vector::new(s.force[0], s.force[1]),
            n_cross_fs: s.n_cross_fs,
            normal: s.normal,
            tangential: Vector::new(s.tangential[0], s.tangential[1]),
            sliding: s.sliding,
            overlap: s.overlap,
            lever_i: s.lever[0],
            lever_j: s.lever[1],
        },
    )
}

impl System {
    /// Copy out the dynamic state.
    pub fn state(&self) -> EngineState {
        let g = &self.grains;
        EngineState {
            step: self.step,
            delta: self.delta,
            rebuilds: self.stats.rebuilds,
            radius: g.radius.clone(),
            mass: g.mass.clone(),
            x: vecs(&g.x),
            v: vecs(&g.v),
            f: vecs(&g.f),
            omega: g.omega.clone(),
            torque: g.torque.clone(),
            pairs: self.contacts.pairs().to_vec(),
            slots: {
                // apart pairs store zero forces
                let mut outs = vec![ContactForce::default(); self.contacts.slots.len()];
                for (k, o) in self.contacts.touching_forces() {
                    outs[k] = *o;
                }
                self.contacts
                    .slots
                    .iter()
                    .zip(&outs)
                    .map(|(s, o)| slot_state(s, o))
                    .collect()
            },
            wall_slots: self
                .walls
                .slots
                .iter()
                .map(|w| slot_state(&w.hist, &w.out))
                .collect(),
            plate_origins: self.plates.iter().map(|p| vecs(&p.origin)).collect(),
            plate_origin_steps: self.plates.iter().map(|p| p.origin_step).collect(),
            x_at_build: vecs(&self.x_at_build),
        }
    }

    /// Overwrite the dynamic state with `s` (from [`System::state`] of a
    /// system built from the same scene). Refuses a state whose grain count,
    /// radii, masses, pair or plate layout do not match this system.
    pub fn restore(&mut self, s: &EngineState) -> Result<(), String> {
        let n = self.grains.len();
        let same_len = [
            s.x.len(),
            s.v.len(),
            s.f.len(),
            s.omega.len(),
            s.torque.len(),
            s.x_at_build.len(),
        ]
        .iter()
        .all(|&l| l == n);
        if s.radius != self.grains.radius || s.mass != self.grains.mass || !same_len {
            return Err(format!(
                "the checkpoint holds {} grains with other radii or masses than the scene's {n}",
                s.x.len()
            ));
        }
        if s.wall_slots.len() != self.walls.slots.len()
            || s.slots.len() != s.pairs.len()
            || s.plate_origins.len() != self.plates.len()
            || s.plate_origin_steps.len() != self.plates.len()
            || s.pairs.iter().any(|&(i, j)| i >= j || j as usize >= n)
            || s.plate_origins
                .iter()
                .zip(&self.plates)
                .any(|(o, p)| o.len() != p.range.len())
        {
            return Err(
                "the checkpoint's contact, wall or plate layout does not match the scene".into(),
            );
        }
        let g = &mut self.grains;
        g.x = unvecs(&s.x);
        g.v = unvecs(&s.v);
        g.f = unvecs(&s.f);
        g.omega = s.omega.clone();
        g.torque = s.torque.clone();
        self.contacts.set_pairs(s.pairs.clone());
        let (slots, outs): (Vec<PairSlot>, Vec<ContactForce>) = s.slots.iter().map(slot).unzip();
        self.contacts.slots = slots;
        self.contacts.restore_touching(&outs);
        self.contacts
            .reindex(&self.grains.radius, &self.grains.mass);
        self.walls.slots = s
            .wall_slots
            .iter()
            .map(|w| {
                let (hist, out) = slot(w);
                WallSlot { hist, out }
            })
            .collect();
        for ((p, o), &st) in self
            .plates
            .iter_mut()
            .zip(&s.plate_origins)
            .zip(&s.plate_origin_steps)
        {
            p.origin = unvecs(o);
            p.origin_step = st;
        }
        self.x_at_build = unvecs(&s.x_at_build);
        self.step = s.step;
        self.delta = s.delta;
        self.stats.rebuilds = s.rebuilds;
        Ok(())
    }
}
