//! The engine-neutral frame the measurements read: grains by id, touching
//! contacts, box. Built from the native engine in memory
//! ([`Snapshot::from_system`]) or from dump frames of either engine.

use crate::engine::{Grains, System};

/// Box geometry of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxGeom {
    /// Periodic length along x.
    pub lx: f64,
    /// Lower y bound.
    pub ylo: f64,
    /// Upper y bound.
    pub yhi: f64,
    /// y periodic.
    pub periodic_y: bool,
}

impl BoxGeom {
    /// Minimum-image separation a − b, for points any number of periods
    /// apart (a dump's positions may lie outside the box between LAMMPS'
    /// re-neighbourings). This is not the engine's
    /// [`crate::engine::neighbor::Periodic::delta`], which shifts by at most one
    /// period and keeps +L/2 where this one (round half away from zero) gives
    /// −L/2. Sharing one function would change measured bits, so both stay.
    /// Measurements from memory and from dumps both use this one, so they
    /// agree with each other (`tests/suite/measure_native.rs`).
    pub fn delta(&self, a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
        let mut dx = a[0] - b[0];
        dx -= self.lx * (dx / self.lx).round();
        let mut dy = a[1] - b[1];
        if self.periodic_y {
            let ly = self.yhi - self.ylo;
            dy -= ly * (dy / ly).round();
        }
        [dx, dy]
    }
}

/// One grain of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrainRow {
    /// Atom id (1-based).
    pub id: u32,
    /// Atom type: 1 free, 2 + p plate p.
    pub kind: u32,
    /// Position.
    pub x: [f64; 2],
    /// Velocity.
    pub v: [f64; 2],
    /// Radius.
    pub radius: f64,
    /// Mass.
    pub mass: f64,
}

/// One touching contact of a frame. `ft` and the normal force act on `id1`;
/// the branch vector is x(id1) − x(id2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactRow {
    /// First grain.
    pub id1: u32,
    /// Second grain.
    pub id2: u32,
    /// Signed normal force (> 0 repulsive).
    pub normal: f64,
    /// Tangential force on id1.
    pub ft: [f64; 2],
    /// Exact age (native engine), if known.
    pub age: Option<f64>,
    /// Exact sliding flag (native engine), if known.
    pub sliding: Option<bool>,
}

/// One frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Time step number.
    pub step: u64,
    /// Box.
    pub geom: BoxGeom,
    /// Grains sorted by id (index = id − 1).
    pub grains: Vec<GrainRow>,
    /// Touching contacts.
    pub contacts: Vec<ContactRow>,
}

impl Snapshot {
    /// The native engine's current state, with exact ages and sliding flags.
    pub fn from_system(sys: &System) -> Snapshot {
        let g = &sys.grains;
        let geo = &sys.params.geo;
        let grains = (0..g.len())
            .map(|i| GrainRow {
                id: Grains::id(i),
                kind: g.group[i].atom_type(),
                x: [g.x[i].x, g.x[i].y],
                v: [g.v[i].x, g.v[i].y],
                radius: g.radius[i],
                mass: g.mass[i],
            })
            .collect();
        let dt = sys.params.dt;
        let c = &sys.contacts;
        let contacts = c
            .touching_forces()
            .map(|(k, o)| {
                let (i, j) = c.pairs()[k];
                ContactRow {
                    id1: Grains::id(i as usize),
                    id2: Grains::id(j as usize),
                    normal: o.normal,
                    ft: [o.tangential.x, o.tangential.y],
                    age: Some((sys.step - c.slots[k].start) as f64 * dt),
                    sliding: Some(o.sliding),
                }
            })
            .collect();
        Snapshot {
            step: sys.step,
            geom: BoxGeom {
                lx: geo.lx,
                ylo: geo.ylo,
                yhi: geo.ylo + geo.ly,
                periodic_y: geo.periodic_y,
            },
            grains,
            contacts,
        }
    }

    /// The grain with this id.
    pub fn grain(&self, id: u32) -> &GrainRow {
        &self.grains[id as usize - 1]
    }
}
