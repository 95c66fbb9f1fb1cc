//! The contact law of LAMMPS `pair_style gran/hooke/history` (and of
//! `fix wall/gran hooke/history`), as a pure function of geometry, material
//! and history. Source: LAMMPS `src/GRANULAR/pair_gran_hooke_history.cpp`
//! (`compute()`) and `fix_wall_gran.cpp` (`hooke_history()`), tag
//! stable_29Sep2021_update2; operation order kept so that trajectories agree
//! with LAMMPS to round-off.

use crate::math::{ang_cross, cross, AngVector, Vector};
use crate::scene::{ContactParams, LiggghtsMaterial};

/// Relative kinematics of a touching pair (i, j), or a grain and a wall.
#[derive(Debug, Clone, Copy)]
pub struct Kinematics {
    /// Branch vector x_i − x_j (minimum image); for a wall, grain − wall point.
    pub del: Vector,
    /// |del|².
    pub rsq: f64,
    /// Sum of radii (the grain radius for a wall).
    pub radsum: f64,
    /// v_i − v_j.
    pub v_rel: Vector,
    /// (r_i ω_i + r_j ω_j) / r: the rolling term of LAMMPS (`wr`).
    pub wr: AngVector,
    /// Effective mass m_i m_j / (m_i + m_j) (m_i for a wall).
    pub meff: f64,
    /// Radius of i (its lever arm).
    pub radius_i: f64,
    /// Radius of j (0 for a wall).
    pub radius_j: f64,
}

/// Result of one contact evaluation. `repr(C)` in this field order: the
/// four-lane law stores four contacts' records as rows of a transposed
/// register block (hooke_x4.rs, whose `RECORD_LAYOUT` checks the offsets).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C)]
pub struct ContactForce {
    /// Total force on i (−force on j).
    pub force: Vector,
    /// n × fs, with n = del/r: torque on i is −lever_i·this, on j −lever_j·this.
    pub n_cross_fs: AngVector,
    /// Lever arm of i (r_i in LAMMPS, r_i − δ/2 in LIGGGHTS).
    pub lever_i: f64,
    /// Lever arm of j.
    pub lever_j: f64,
    /// Signed normal force r·ccel (> 0 repulsive), as `compute pair/local force`.
    pub normal: f64,
    /// Tangential force on i after the Coulomb cap.
    pub tangential: Vector,
    /// Overlap r_i + r_j − r (R − distance for a wall), read by the run's
    /// per-step instability scan.
    pub overlap: f64,
    /// The Coulomb cap was hit (the contact is sliding).
    pub sliding: bool,
}

/// Evaluate the Hookean contact with shear history for a touching pair.
///
/// `shear` is the stored tangential displacement; it is incremented by
/// v_tr·dt and projected onto the tangent plane only when `update` is true
/// (LAMMPS skips both in the setup call that starts every `run`), and
/// rescaled by the Coulomb cap in either case.
#[inline(always)]
pub fn hooke_history(
    p: &ContactParams,
    k: &Kinematics,
    shear: &mut Vector,
    dt: f64,
    update: bool,
) -> ContactForce {
    let del = k.del;
    let r = k.rsq.sqrt();
    let rinv = 1.0 / r;
    let rsqinv = 1.0 / k.rsq;

    // normal and tangential relative velocity
    let vnnr = k.v_rel.dot(&del);
    let vn = del * (vnnr * rsqinv);
    let vt = k.v_rel - vn;

    // normal force: Hookean spring + velocity damping
    let damp = k.meff * p.gamma_n * vnnr * rsqinv;
    let mut ccel = p.kn * (k.radsum - r) * rinv - damp;
    if p.limit_damping && ccel < 0.0 {
        ccel = 0.0;
    }

    // Frictionless scenes pay for no tangential work: with μ = 0 LAMMPS caps
    // the tangential force to zero anyway (the history it keeps never enters
    // a force). Every contact counts as sliding (|Ft| < μ|Fn| cannot hold).
    if p.mu == 0.0 {
        return ContactForce {
            force: del * ccel,
            n_cross_fs: 0.0,
            lever_i: k.radius_i,
            lever_j: k.radius_j,
            normal: ccel * r,
            tangential: Vector::zeros(),
            sliding: true,
            overlap: k.radsum - r,
        };
    }

    // relative tangential velocity at the contact point
    let vtr = vt - ang_cross(k.wr, &del);

    // shear history: increment, then project onto the tangent plane
    if update {
        *shear += vtr * dt;
    }
    // LAMMPS' shrmag = |shear| (before the projection) only enters as
    // `shrmag != 0`, which holds exactly when |shear|² != 0: no square root
    let shear_sq = shear.norm_squared();
    if update {
        let rsht = shear.dot(&del) * rsqinv;
        *shear -= del * rsht;
    }

    // tangential force: spring + damping, then the Coulomb cap
    let damp_t = k.meff * p.gamma_t;
    let mut fs = -(*shear * p.kt + vtr * damp_t);
    let fn_max = p.mu * (ccel * r).abs();
    let mut sliding = false;
    if caps(fs.norm_squared(), fn_max) {
        sliding = true;
        let fs_mag = fs.norm();
        if shear_sq != 0.0 {
            let ratio = fn_max / fs_mag;
            let slip = vtr * damp_t / p.kt;
            *shear = (*shear + slip) * ratio - slip;
            fs *= ratio;
        } else {
            fs = Vector::zeros();
        }
    }

    ContactForce {
        force: del * ccel + fs,
        n_cross_fs: rinv * cross(&del, &fs),
        lever_i: k.radius_i,
        lever_j: k.radius_j,
        normal: ccel * r,
        tangential: fs,
        sliding,
        overlap: k.radsum - r,
    }
}

/// `sqrt(a) > b` for b ≥ 0, as LAMMPS decides the Coulomb cap (`fs > fn`
/// with fs = sqrt(a) correctly rounded), without the square root in the
/// common case. With u = 2⁻⁵³: the test value fl(fl(b·b)·(1 − 8u)) is at
/// most b²(1 − 6u), so a below it gives sqrt(a) < b(1 − 3u) exactly, which
/// is more than half an ulp of b below b: rounded, it cannot exceed b.
/// b ≥ 1e-150 keeps b·b a normal number (the relative error bound fails for
/// subnormals). Otherwise, and for NaN, the square root decides.
#[inline(always)]
pub fn caps(a: f64, b: f64) -> bool {
    const BELOW: f64 = 1.0 - 1.0 / (1u64 << 50) as f64;
    if b >= 1e-150 && a < b * b * BELOW {
        return false;
    }
    a.sqrt() > b
}

/// Geometry and velocities of a touching pair as LIGGGHTS needs them (its
/// lever arms depend on the overlap, so spins enter separately).
#[derive(Debug, Clone, Copy)]
pub struct PairState {
    /// Branch vector x_i − x_j.
    pub del: Vector,
    /// |del|².
    pub rsq: f64,
    /// Radii.
    pub radius_i: f64,
    /// Radii.
    pub radius_j: f64,
    /// v_i − v_j.
    pub v_rel: Vector,
    /// Spins.
    pub omega_i: AngVector,
    /// Spins.
    pub omega_j: AngVector,
    /// Masses.
    pub mass_i: f64,
    /// Masses.
    pub mass_j: f64,
}

/// LIGGGHTS 3.8 `pair_style gran model hooke tangential history` for a
/// touching pair, in the operation order of LIGGGHTS-PUBLIC 3.8.0
/// (`surface_model_default.h`: kinematics with lever arms r − δ/2;
/// `normal_model_hooke.h`: kn, kt, γn, γt from R*, m*, F = kn δ − γn vn;
/// `tangential_model_history.h`: history projected with n, Coulomb cap on
/// kt|shear| without damping, shear = −Ft/kt when sliding).
#[inline]
pub fn liggghts_hooke(
    mat: &LiggghtsMaterial,
    mu: f64,
    limit_force: bool,
    s: &PairState,
    shear: &mut Vector,
    dt: f64,
    update: bool,
) -> ContactForce {
    let r = s.rsq.sqrt();
    let rinv = 1.0 / r;
    let en = s.del * rinv;
    let radsum = s.radius_i + s.radius_j;
    let reff = s.radius_i * s.radius_j / (s.radius_i + s.radius_j);
    let meff = s.mass_i * s.mass_j / (s.mass_i + s.mass_j);
    let c = mat.pair(reff, meff);

    // kinematics (surface model)
    let vn = s.v_rel.dot(&en);
    let vt = s.v_rel - en * vn;
    let deltan = radsum - r;
    let cri = s.radius_i - 0.5 * deltan;
    let crj = s.radius_j - 0.5 * deltan;
    let wr = (cri * s.omega_i + crj * s.omega_j) * rinv;
    let vtr = vt - ang_cross(wr, &s.del);

    // normal force
    let fn_damping = -c.gamma_n * vn;
    let fn_contact = c.kn * (radsum - r);
    let mut fnorm = fn_damping + fn_contact;
    if limit_force && fnorm < 0.0 {
        fnorm = 0.0;
    }

    // tangential force with history
    if update {
        *shear += vtr * dt;
        let rsht = shear.dot(&en);
        *shear -= en * rsht;
    }
    let shrmag = shear.norm();
    let mut ft = -(*shear * c.kt);
    let ft_shear = c.kt * shrmag;
    let ft_friction = mu * fnorm.abs();
    let mut sliding = false;
    if ft_shear > ft_friction {
        sliding = true;
        if shrmag != 0.0 {
            let ratio = ft_friction / ft_shear;
            ft *= ratio;
            *shear = -ft / c.kt;
        } else {
            ft = Vector::zeros();
        }
    } else {
        ft -= vtr * c.gamma_t;
    }
    ContactForce {
        force: en * fnorm + ft,
        n_cross_fs: cross(&en, &ft),
        lever_i: cri,
        lever_j: crj,
        normal: fnorm,
        tangential: ft,
        sliding,
        overlap: deltan,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vector;

    fn pair(del: Vector, v_rel: Vector, wr: f64) -> Kinematics {
        Kinematics {
            del,
            rsq: del.norm_squared(),
            radsum: 1.0,
            v_rel,
            wr,
            meff: 0.5,
            radius_i: 0.5,
            radius_j: 0.5,
        }
    }

    /// `caps` is `sqrt(a) > b` exactly: at the boundary (a within a few
    /// ulps of b², where the shortcut must defer to the square root), over
    /// magnitudes from subnormal to huge, and for NaN and infinities.
    #[test]
    fn caps_is_the_square_root_comparison() {
        let mut rng = crate::rng::SplitMix64::new(11);
        let mut checked = 0;
        let ulps = |x: f64, k: i64| f64::from_bits((x.to_bits() as i64 + k).max(0) as u64);
        for _ in 0..20_000 {
            let e = rng.range(-320.0, 300.0);
            let b = rng.range(1.0, 10.0) * 10f64.powf(e);
            let bb = b * b;
            for k in -8..=8 {
                for a in [ulps(bb, k), ulps(b, k) * ulps(b, -k)] {
                    assert_eq!(caps(a, b), a.sqrt() > b, "a = {a:e}, b = {b:e}");
                    checked += 1;
                }
            }
            let a = rng.range(0.0, 2.0) * bb;
            assert_eq!(caps(a, b), a.sqrt() > b, "a = {a:e}, b = {b:e}");
        }
        for (a, b) in [
            (f64::NAN, 1.0),
            (1.0, f64::NAN),
            (f64::INFINITY, 1.0),
            (1.0, f64::INFINITY),
            (0.0, 0.0),
            (1e-320, 0.0),
            (f64::MAX, 1e200),
        ] {
            assert_eq!(caps(a, b), a.sqrt() > b, "a = {a:e}, b = {b:e}");
        }
        assert!(checked > 600_000);
    }

    #[test]
    fn static_overlap_gives_hooke_force() {
        let p = ContactParams::SILBERT;
        let mut shear = Vector::zeros();
        let k = pair(vector(0.99, 0.0), Vector::zeros(), 0.0);
        let c = hooke_history(&p, &k, &mut shear, 1e-4, true);
        // F = kn * overlap along del
        assert!((c.force.x - 2e5 * 0.01).abs() < 1e-9);
        assert!((c.normal - 2e5 * 0.01).abs() < 1e-9);
        assert_eq!(c.force.y, 0.0);
        assert!(!c.sliding);
    }

    #[test]
    fn normal_damping_opposes_approach() {
        let p = ContactParams::SILBERT;
        let mut shear = Vector::zeros();
        // i at +x of j, moving towards j (v_rel along −x): damping adds repulsion
        let k = pair(vector(0.999, 0.0), vector(-1.0, 0.0), 0.0);
        let c = hooke_history(&p, &k, &mut shear, 1e-4, true);
        let expected = 2e5 * 0.001 + 0.5 * 50.0 * 1.0;
        assert!((c.normal - expected).abs() < 1e-9, "{}", c.normal);
    }

    #[test]
    fn coulomb_cap_limits_tangential_force_and_rescales_history() {
        let p = ContactParams::SILBERT;
        let mut shear = vector(0.0, 0.1); // large stored displacement
        let k = pair(vector(0.99, 0.0), Vector::zeros(), 0.0);
        let c = hooke_history(&p, &k, &mut shear, 1e-4, false);
        assert!(c.sliding);
        let cap = 0.5 * 2e5 * 0.01;
        assert!((c.tangential.norm() - cap).abs() < 1e-9);
        // history rescaled so that kt |shear| = cap (no velocity, no damping term)
        assert!((p.kt * shear.norm() - cap).abs() < 1e-9);
    }

    #[test]
    fn frictionless_fast_path_matches_the_full_law() {
        let mut p = ContactParams::SILBERT;
        p.mu = 0.0;
        let k = pair(vector(0.99, 0.05), vector(-0.3, 0.7), 1.5);
        let mut shear = Vector::zeros();
        let fast = hooke_history(&p, &k, &mut shear, 1e-4, true);
        // the full law with a vanishing friction coefficient
        p.mu = 1e-300;
        let mut shear_full = Vector::zeros();
        let full = hooke_history(&p, &k, &mut shear_full, 1e-4, true);
        assert_eq!(fast.normal, full.normal);
        assert!((fast.force - full.force).norm() < 1e-290);
        assert!(fast.sliding && full.sliding);
    }

    #[test]
    fn history_is_projected_onto_tangent_plane() {
        let p = ContactParams::SILBERT;
        let mut shear = vector(1e-6, 1e-6);
        let k = pair(vector(0.99, 0.0), Vector::zeros(), 0.0);
        hooke_history(&p, &k, &mut shear, 1e-4, true);
        assert_eq!(shear.x, 0.0);
        assert_eq!(shear.y, 1e-6);
    }

    #[test]
    fn rolling_term_enters_contact_velocity() {
        // del along +x; i spinning +w with radius sum at lever 1: contact point of
        // i moves along −y relative... vtr = vt − wr × del = −(wr)(−dy, dx) → (0, −wr·dx)
        let p = ContactParams::SILBERT;
        let mut shear = Vector::zeros();
        let k = pair(vector(0.99, 0.0), Vector::zeros(), 2.0);
        hooke_history(&p, &k, &mut shear, 1e-4, true);
        assert!((shear.y - (-2.0 * 0.99 * 1e-4)).abs() < 1e-15);
    }
}
