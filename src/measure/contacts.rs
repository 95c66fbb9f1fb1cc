//! Contact classes (the Letter's definition, docs/physics.md §3.1): a contact is
//! solid-like if it is older than the collision time t_c (its age counts from
//! when it formed) and not sliding (|Ft| < μ|Fn|) at the sampled frame;
//! fluid-like otherwise.
//!
//! The native engine knows each contact's exact age and sliding flag. From
//! dumps (LAMMPS), the age is reconstructed from consecutive frames of the
//! per-contact dump: a contact first seen in frame k has age 0 there and
//! `(step − first_step)·dt` later, as long as it is present in every frame
//! (a contact missing from one frame starts again). The reconstructed age is
//! a lower bound: the true age lies in [age, age + interval). Sliding is
//! |Ft| ≥ μ|Fn|(1 − `slide_tol`).

use std::collections::HashMap;

use super::snapshot::{ContactRow, Snapshot};

/// Classification rule.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Classifier {
    /// Collision time t_c (solid-like requires age > t_c).
    pub t_c: f64,
    /// Friction coefficient (for the sliding test when no flag is dumped).
    pub mu: f64,
    /// Relative tolerance of the Coulomb-cap test.
    pub slide_tol: f64,
}

impl Classifier {
    /// Is this contact sliding? Exact flag when known, else the cap test.
    pub fn sliding(&self, c: &ContactRow) -> bool {
        match c.sliding {
            Some(s) => s,
            None => {
                let ft = (c.ft[0] * c.ft[0] + c.ft[1] * c.ft[1]).sqrt();
                ft >= self.mu * c.normal.abs() * (1.0 - self.slide_tol)
            }
        }
    }

    /// Solid-like: older than t_c and not sliding.
    pub fn solid(&self, c: &ContactRow, age: f64) -> bool {
        age > self.t_c && !self.sliding(c)
    }
}

/// Reconstructs contact ages from consecutive frames.
#[derive(Debug, Default, Clone)]
pub struct AgeTracker {
    first_seen: HashMap<(u32, u32), u64>,
    last_step: Option<u64>,
}

impl AgeTracker {
    /// Ages of the contacts of `frame` (in its contact order), updating the
    /// tracker. Exact ages present in the rows are passed through.
    pub fn ages(&mut self, frame: &Snapshot, dt: f64) -> Vec<f64> {
        let mut next = HashMap::with_capacity(frame.contacts.len());
        let mut out = Vec::with_capacity(frame.contacts.len());
        for c in &frame.contacts {
            let key = (c.id1.min(c.id2), c.id1.max(c.id2));
            let first = match (self.last_step, self.first_seen.get(&key)) {
                (Some(_), Some(&f)) => f,
                _ => frame.step,
            };
            next.insert(key, first);
            out.push(c.age.unwrap_or((frame.step - first) as f64 * dt));
        }
        self.first_seen = next;
        self.last_step = Some(frame.step);
        out
    }
}
