//! Per-grain state in structure-of-arrays form. Index = id − 1; free grains
//! first, then the grains of each plate in plate order.

use crate::math::{AngVector, Vector};

/// Which body a grain belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    /// A free (flowing) grain, integrated as a rotating disc.
    Free,
    /// A grain glued into plate `p` (index into the scene's plates).
    Plate(u16),
}

impl Group {
    /// LAMMPS atom type: 1 for free grains, 2 + p for plate p.
    pub fn atom_type(self) -> u32 {
        match self {
            Group::Free => 1,
            Group::Plate(p) => 2 + p as u32,
        }
    }
}

/// All grains.
#[derive(Debug, Clone, Default)]
pub struct Grains {
    /// Body membership.
    pub group: Vec<Group>,
    /// Centre positions (x wrapped into [0, lx)).
    pub x: Vec<Vector>,
    /// Velocities.
    pub v: Vec<Vector>,
    /// Forces of the current step.
    pub f: Vec<Vector>,
    /// Angular velocities.
    pub omega: Vec<AngVector>,
    /// Torques of the current step.
    pub torque: Vec<AngVector>,
    /// Radii.
    pub radius: Vec<f64>,
    /// Masses.
    pub mass: Vec<f64>,
}

impl Grains {
    /// Number of grains.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// No grains at all.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// LAMMPS-style atom id of index `i`.
    pub fn id(i: usize) -> u32 {
        i as u32 + 1
    }

    /// Append a grain.
    pub fn push(
        &mut self,
        group: Group,
        x: Vector,
        v: Vector,
        omega: AngVector,
        radius: f64,
        mass: f64,
    ) {
        self.group.push(group);
        self.x.push(x);
        self.v.push(v);
        self.f.push(Vector::zeros());
        self.omega.push(omega);
        self.torque.push(0.0);
        self.radius.push(radius);
        self.mass.push(mass);
    }

    /// Largest radius (0 if empty).
    pub fn max_radius(&self) -> f64 {
        self.radius.iter().copied().fold(0.0, f64::max)
    }
}
