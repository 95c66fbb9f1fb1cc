//! The vector types and the disc geometry of this 2D build.
//!
//! Defined here and nowhere else: the vector types ([`Vector`],
//! [`AngVector`], [`DIM`]), the two cross products, the disc area
//! ([`grain_volume`]) and the inertia factor κ of I = κ m r²
//! ([`INERTIA_FACTOR`]). The engine's contact law and the scene's masses use
//! them (the pattern of dimforge/rapier's `math` module).
//!
//! The dimension itself is not confined to this module; a 3D build would
//! have to change these too:
//! - the engine's periodic geometry and vector kernels name x and y
//!   (`engine::neighbor::Periodic`, `MinImage`, the distance, drift and
//!   four-contact passes);
//! - types that store or exchange vectors hold them as `[f64; 2]`: the
//!   checkpoint (`engine::checkpoint`), the measurement's rows, sums and 2×2
//!   tensors (`measure::snapshot`, `measure::frame`, with their own
//!   minimum image, [`crate::measure::snapshot::BoxGeom::delta`]), a scene's
//!   listed grains (`scene::GrainInit`), and the convergence study's states
//!   (`compare::convergence`);
//! - disc areas written out where a mean or a LAMMPS/LIGGGHTS convention is
//!   computed (`scene::validate`'s mean grain area, `calibrate::layer`'s
//!   mass per area, `reference::liggghts::disc_mass`).
//!
//! Every other `[f64; 2]` in the crate is a (lo, hi) pair, not a vector
//! (placement bands, `region_y`, the dump box bounds). `tests/suite/architecture.rs`
//! checks that no other module defines a vector type or a cross product.
//!
//! In 2D a rotation is a scalar (the z component of the angular velocity);
//! `AngVector` is `f64`. The cross products below are the 2D restrictions of the
//! 3D ones with z along the disc axis.

/// Number of spatial dimensions of this build.
pub const DIM: usize = 2;

/// A position, velocity or force.
pub type Vector = nalgebra::Vector2<f64>;

/// An angular velocity or torque (scalar about z in 2D).
pub type AngVector = f64;

/// Build a vector from its components.
#[inline]
pub fn vector(x: f64, y: f64) -> Vector {
    Vector::new(x, y)
}

/// `a × b` for two vectors: an angular quantity (z component in 2D).
#[inline]
pub fn cross(a: &Vector, b: &Vector) -> AngVector {
    a.x * b.y - a.y * b.x
}

/// `w × r` for an angular vector and a vector: a vector.
#[inline]
pub fn ang_cross(w: AngVector, r: &Vector) -> Vector {
    Vector::new(-w * r.y, w * r.x)
}

/// Zero angular vector.
pub const ANG_ZERO: AngVector = 0.0;

/// Grain "volume": area π r² of a disc in 2D.
#[inline]
pub fn grain_volume(radius: f64) -> f64 {
    std::f64::consts::PI * radius * radius
}

/// Moment-of-inertia prefactor κ in I = κ m r²: 1/2 for a disc
/// (LAMMPS `fix nve/sphere disc`).
pub const INERTIA_FACTOR: f64 = 0.5;

/// Area fraction of `volumes` over a region of `area`.
#[inline]
pub fn packing_fraction(volumes: f64, area: f64) -> f64 {
    volumes / area
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cross_products_match_3d_restriction() {
        let a = vector(1.0, 2.0);
        let b = vector(-3.0, 0.5);
        // (a x b)_z = ax by - ay bx
        assert_eq!(cross(&a, &b), 1.0 * 0.5 - 2.0 * -3.0);
        // w z^ x r = w (-ry, rx)
        let v = ang_cross(2.0, &a);
        assert_eq!((v.x, v.y), (-4.0, 2.0));
        // (w x r) . r = 0
        assert_eq!(v.dot(&a), 0.0);
    }
}
