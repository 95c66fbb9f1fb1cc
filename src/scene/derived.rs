//! Numbers derived from a scene before it runs: contact times and
//! restitution of every contact kind, steps per contact, memory estimate.

use super::{Collision, Scene};

/// The analytic collision of one kind of contact.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ContactKind {
    /// "grain–grain", "grain–plate <name>", "grain–wall".
    pub kind: String,
    /// Effective mass used (lightest case: shortest contact time).
    pub meff: f64,
    /// Contact time and restitution.
    pub collision: Collision,
    /// t_c / dt.
    pub steps_per_contact: f64,
}

/// Every contact kind the scene can produce, for its lightest (fastest) case.
pub fn contact_report(scene: &Scene) -> Vec<ContactKind> {
    let mut out = Vec::new();
    let n = scene.grain_count();
    let (rmin, _) = scene.radius_range();
    let mut push = |kind: String, meff: f64, p: &super::ContactParams| {
        let collision = p.collision(meff);
        out.push(ContactKind {
            kind,
            meff,
            collision,
            steps_per_contact: collision.contact_time / scene.dt,
        });
    };
    if n == 0 {
        return out;
    }
    let m = scene.grain_mass(rmin);
    if n >= 2 {
        push("grain–grain".into(), m * m / (m + m), &scene.contact);
    }
    for p in &scene.plates {
        let mp = p.grain_mass;
        push(
            format!("grain–plate {}", p.name),
            m * mp / (m + mp),
            &scene.contact,
        );
    }
    if let Some(w) = &scene.walls {
        push("grain–wall".into(), m, &w.contact);
    }
    out
}

/// Rough upper bound of the engine's memory in bytes: per-grain state plus
/// ~3 neighbour pairs per grain with their history (2D dense packing).
pub fn memory_estimate(scene: &Scene) -> usize {
    let n = scene.total_grains();
    let per_grain = 8 * (2 * 4 + 6) + 16; // x, v, f, x_at_build (2D), omega, torque, r, m, 1/m, 1/I, ids
    let per_pair = 8 * 8; // indices, shear (2), start step, outputs
    n * per_grain + n * 4 * per_pair
}
