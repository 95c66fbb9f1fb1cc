//! The LAMMPS Hooke law with shear history ([`hooke_history`] with μ ≠ 0
//! and the history update on: every step of a frictional run) for four
//! touching pairs at once, in the four lanes of AVX2 registers.
//!
//! Each lane performs the scalar law's IEEE operations on the same values
//! in the same order (no fused multiply-add; a subtraction of −a is the
//! addition of a; the Coulomb cap as `sqrt(a) > b`, which
//! [`caps`](super::contact::caps) equals), and the two branches of the cap
//! become masks, so a contact gets the same bits from either path.
//! `tests::four_lanes_give_the_scalar_law_to_the_bit` holds the two to it.
//!
//! Why: the scalar law is a chain of two square roots and three divisions
//! per contact, ≈ 190 instructions with its gathers and stores, and its
//! latency leaves the core idle between contacts; four lanes share one
//! chain.
//!
//! [`hooke_history`]: super::contact::hooke_history

use std::arch::x86_64::*;

use super::columns::PairCols;
use super::contact::ContactForce;
use super::distance::Hits;
use super::max_nan;
use super::pairs::FourLanes;
use super::slots::NOT_TOUCHING;
use super::state::Grains;
use crate::math::Vector;

/// Lanes of x and of y from four 2-vectors.
#[target_feature(enable = "avx2")]
#[inline]
fn lanes_of(v: [&Vector; 4]) -> (__m256d, __m256d) {
    // SAFETY: each pointer is that of a live `Vector`, two contiguous f64
    let (a, b, c, d) = unsafe {
        (
            _mm_loadu_pd(v[0].as_ptr()),
            _mm_loadu_pd(v[1].as_ptr()),
            _mm_loadu_pd(v[2].as_ptr()),
            _mm_loadu_pd(v[3].as_ptr()),
        )
    };
    let ac = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(a), c);
    let bd = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(b), d);
    (_mm256_unpacklo_pd(ac, bd), _mm256_unpackhi_pd(ac, bd))
}

/// Four f64 as lanes.
#[target_feature(enable = "avx2")]
#[inline]
fn lanes4(s: &[f64]) -> __m256d {
    assert!(s.len() >= 4);
    // SAFETY: four readable f64
    unsafe { _mm256_loadu_pd(s.as_ptr()) }
}

/// The four lanes of `v`.
#[target_feature(enable = "avx2")]
#[inline]
fn lanes(v: __m256d) -> [f64; 4] {
    let mut out = [0.0; 4];
    // SAFETY: `out` holds four f64
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), v) };
    out
}

/// Four scalars as lanes (lane l = `s[l]`).
#[target_feature(enable = "avx2")]
#[inline]
fn set(s: [f64; 4]) -> __m256d {
    _mm256_set_pd(s[3], s[2], s[1], s[0])
}

/// `a` where `m` is false, `b` where it is true.
#[target_feature(enable = "avx2")]
#[inline]
fn select(m: __m256d, a: __m256d, b: __m256d) -> __m256d {
    _mm256_blendv_pd(a, b, m)
}

/// The contact law (`law`: its parameters, dt, step) for hits `..4 q`
/// (q = hits.len() / 4) of the pairs `cols`, written to `out[..4 q]` with
/// the pairs' shear history updated and `start` set for new contacts;
/// returns the number done and the deepest overlap / smaller radius of
/// them, NaN first (as [`max_nan`] over them in order).
///
/// # Safety
///
/// The CPU has AVX2 ([`super::vector_kernels`]); every `hits.k[n]` is below
/// `cols.pairs.len()` = `cols.consts.len()` = `cols.slots.len()`; every
/// index in `cols.pairs` is below the length of each of `g.v`, `g.omega`,
/// `g.radius`; `out` is at least as long as `hits`.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn hooke_law_x4(
    law: &FourLanes,
    g: &Grains,
    cols: &mut PairCols,
    hits: Hits,
    out: &mut [ContactForce],
) -> (usize, f64) {
    let (p, dt, step) = (&law.params, law.dt, law.step);
    let (pairs, consts, slots) = (cols.pairs, cols.consts, &mut *cols.slots);
    let blocks = hits.len() / 4;
    let one = _mm256_set1_pd(1.0);
    let zero = _mm256_setzero_pd();
    let sign = _mm256_set1_pd(-0.0);
    let (kn, kt) = (_mm256_set1_pd(p.kn), _mm256_set1_pd(p.kt));
    let (gamma_n, gamma_t) = (_mm256_set1_pd(p.gamma_n), _mm256_set1_pd(p.gamma_t));
    let (mu, dtv) = (_mm256_set1_pd(p.mu), _mm256_set1_pd(dt));
    let mut deepest = 0.0;
    for b in 0..blocks {
        // (plain loops: closures would not inherit this function's AVX2
        // and stay out of line)
        let mut k = [0; 4];
        let (mut i, mut j) = ([0; 4], [0; 4]);
        let mut c = [&consts[0]; 4];
        for l in 0..4 {
            k[l] = hits.k[4 * b + l] as usize;
            // SAFETY (all unchecked reads): the bounds of this function's contract
            unsafe {
                let &(a, b) = pairs.get_unchecked(k[l]);
                (i[l], j[l]) = (a as usize, b as usize);
                c[l] = consts.get_unchecked(k[l]);
                let s = slots.get_unchecked_mut(k[l]);
                if s.start == NOT_TOUCHING {
                    s.start = step;
                }
            }
        }
        // the hit columns load as they lie
        let (dx, dy, rsq) = (
            lanes4(&hits.dx[4 * b..4 * b + 4]),
            lanes4(&hits.dy[4 * b..4 * b + 4]),
            lanes4(&hits.rsq[4 * b..4 * b + 4]),
        );
        let (vix, viy, vjx, vjy, ri, rj, wi, wj, sx, sy);
        unsafe {
            let v = |n: usize| g.v.get_unchecked(n);
            (vix, viy) = lanes_of([v(i[0]), v(i[1]), v(i[2]), v(i[3])]);
            (vjx, vjy) = lanes_of([v(j[0]), v(j[1]), v(j[2]), v(j[3])]);
            let r = |n: usize| *g.radius.get_unchecked(n);
            ri = set([r(i[0]), r(i[1]), r(i[2]), r(i[3])]);
            rj = set([r(j[0]), r(j[1]), r(j[2]), r(j[3])]);
            let w = |n: usize| *g.omega.get_unchecked(n);
            wi = set([w(i[0]), w(i[1]), w(i[2]), w(i[3])]);
            wj = set([w(j[0]), w(j[1]), w(j[2]), w(j[3])]);
            let s = |n: usize| &slots.get_unchecked(n).shear;
            (sx, sy) = lanes_of([s(k[0]), s(k[1]), s(k[2]), s(k[3])]);
        }
        let radsum = set([c[0].radsum, c[1].radsum, c[2].radsum, c[3].radsum]);
        let meff = set([c[0].meff, c[1].meff, c[2].meff, c[3].meff]);
        let inv_rmin = set([c[0].inv_rmin, c[1].inv_rmin, c[2].inv_rmin, c[3].inv_rmin]);

        // the kinematics of the pair closure: r, v_i − v_j, wr
        let r = _mm256_sqrt_pd(rsq);
        let rinv = _mm256_div_pd(one, r);
        let (vx, vy) = (_mm256_sub_pd(vix, vjx), _mm256_sub_pd(viy, vjy));
        let wr = _mm256_mul_pd(
            _mm256_add_pd(_mm256_mul_pd(ri, wi), _mm256_mul_pd(rj, wj)),
            rinv,
        );
        // hooke_history
        let rsqinv = _mm256_div_pd(one, rsq);
        let vnnr = _mm256_add_pd(_mm256_mul_pd(vx, dx), _mm256_mul_pd(vy, dy));
        let t = _mm256_mul_pd(vnnr, rsqinv);
        let vtx = _mm256_sub_pd(vx, _mm256_mul_pd(dx, t));
        let vty = _mm256_sub_pd(vy, _mm256_mul_pd(dy, t));
        let damp = _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(meff, gamma_n), vnnr), rsqinv);
        let mut ccel = _mm256_sub_pd(
            _mm256_mul_pd(_mm256_mul_pd(kn, _mm256_sub_pd(radsum, r)), rinv),
            damp,
        );
        if p.limit_damping {
            ccel = _mm256_andnot_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(ccel, zero), ccel);
        }
        // vt − wr × del, with wr × del = (−wr·dy, wr·dx)
        let nwr = _mm256_xor_pd(wr, sign);
        let vtrx = _mm256_sub_pd(vtx, _mm256_mul_pd(nwr, dy));
        let vtry = _mm256_sub_pd(vty, _mm256_mul_pd(wr, dx));
        // history: increment, |shear|², projection
        let sx = _mm256_add_pd(sx, _mm256_mul_pd(vtrx, dtv));
        let sy = _mm256_add_pd(sy, _mm256_mul_pd(vtry, dtv));
        let shear_sq = _mm256_add_pd(_mm256_mul_pd(sx, sx), _mm256_mul_pd(sy, sy));
        let rsht = _mm256_mul_pd(
            _mm256_add_pd(_mm256_mul_pd(sx, dx), _mm256_mul_pd(sy, dy)),
            rsqinv,
        );
        let sx = _mm256_sub_pd(sx, _mm256_mul_pd(dx, rsht));
        let sy = _mm256_sub_pd(sy, _mm256_mul_pd(dy, rsht));
        // tangential force and the Coulomb cap
        let damp_t = _mm256_mul_pd(meff, gamma_t);
        let fsx = _mm256_xor_pd(
            _mm256_add_pd(_mm256_mul_pd(sx, kt), _mm256_mul_pd(vtrx, damp_t)),
            sign,
        );
        let fsy = _mm256_xor_pd(
            _mm256_add_pd(_mm256_mul_pd(sy, kt), _mm256_mul_pd(vtry, damp_t)),
            sign,
        );
        let fn_max = _mm256_mul_pd(mu, _mm256_andnot_pd(sign, _mm256_mul_pd(ccel, r)));
        let fs_mag = _mm256_sqrt_pd(_mm256_add_pd(
            _mm256_mul_pd(fsx, fsx),
            _mm256_mul_pd(fsy, fsy),
        ));
        let sliding = _mm256_cmp_pd::<_CMP_GT_OQ>(fs_mag, fn_max);
        // sliding with history: rescale; sliding without: no tangential force
        let nonzero = _mm256_cmp_pd::<_CMP_NEQ_UQ>(shear_sq, zero);
        let rescale = _mm256_and_pd(sliding, nonzero);
        let drop = _mm256_andnot_pd(nonzero, sliding);
        let ratio = _mm256_div_pd(fn_max, fs_mag);
        let slipx = _mm256_div_pd(_mm256_mul_pd(vtrx, damp_t), kt);
        let slipy = _mm256_div_pd(_mm256_mul_pd(vtry, damp_t), kt);
        let sx = select(
            rescale,
            sx,
            _mm256_sub_pd(_mm256_mul_pd(_mm256_add_pd(sx, slipx), ratio), slipx),
        );
        let sy = select(
            rescale,
            sy,
            _mm256_sub_pd(_mm256_mul_pd(_mm256_add_pd(sy, slipy), ratio), slipy),
        );
        let fsx = _mm256_andnot_pd(drop, select(rescale, fsx, _mm256_mul_pd(fsx, ratio)));
        let fsy = _mm256_andnot_pd(drop, select(rescale, fsy, _mm256_mul_pd(fsy, ratio)));
        // outputs
        let fx = lanes(_mm256_add_pd(_mm256_mul_pd(dx, ccel), fsx));
        let fy = lanes(_mm256_add_pd(_mm256_mul_pd(dy, ccel), fsy));
        let ncf = lanes(_mm256_mul_pd(
            rinv,
            _mm256_sub_pd(_mm256_mul_pd(dx, fsy), _mm256_mul_pd(dy, fsx)),
        ));
        let normal = lanes(_mm256_mul_pd(ccel, r));
        let overlap_v = _mm256_sub_pd(radsum, r);
        let depth = lanes(_mm256_mul_pd(overlap_v, inv_rmin));
        let overlap = lanes(overlap_v);
        let (tx, ty) = (lanes(fsx), lanes(fsy));
        let (sx, sy) = (lanes(sx), lanes(sy));
        let slide = _mm256_movemask_pd(sliding);
        let (ri, rj) = (lanes(ri), lanes(rj));
        for l in 0..4 {
            // SAFETY: the bounds of this function's contract
            unsafe {
                slots.get_unchecked_mut(k[l]).shear = Vector::new(sx[l], sy[l]);
                *out.get_unchecked_mut(4 * b + l) = ContactForce {
                    force: Vector::new(fx[l], fy[l]),
                    n_cross_fs: ncf[l],
                    lever_i: ri[l],
                    lever_j: rj[l],
                    normal: normal[l],
                    tangential: Vector::new(tx[l], ty[l]),
                    sliding: slide & (1 << l) != 0,
                    overlap: overlap[l],
                };
            }
            deepest = max_nan(deepest, depth[l]);
        }
    }
    (4 * blocks, deepest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::contact::{hooke_history, PairState};
    use crate::engine::distance::{Hit, HitList};
    use crate::engine::pairs::lammps_kinematics;
    use crate::engine::slots::{PairConst, PairSlot};
    use crate::engine::state::Group;
    use crate::math::vector;
    use crate::rng::SplitMix64;
    use crate::scene::ContactParams;

    /// The bits of `x`, with one NaN: which NaN an operation returns (sign,
    /// payload) depends on its operand order, which the compiler may swap
    /// for commutative operations, so no path promises it; a NaN is what
    /// the monitor needs to see.
    fn canonical(x: f64) -> u64 {
        if x.is_nan() {
            f64::NAN.to_bits()
        } else {
            x.to_bits()
        }
    }

    /// Random touching pairs, some sliding, some with zero or NaN history,
    /// through both paths: every output bit, every history bit and the
    /// deepest overlap must agree.
    #[test]
    fn four_lanes_give_the_scalar_law_to_the_bit() {
        if !is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this CPU: the four-lane law never runs here");
            return;
        }
        let mut rng = SplitMix64::new(11);
        let n = 64;
        let mut g = Grains::default();
        for _ in 0..n {
            let v = vector(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0));
            let r = rng.range(0.4, 0.6);
            let w = rng.range(-20.0, 20.0);
            let x = vector(rng.range(0.0, 10.0), rng.range(0.0, 10.0));
            g.push(Group::Free, x, v, w, r, rng.range(0.5, 2.0));
        }
        let m = 203; // not a multiple of 4: the scalar tail runs too
        let pairs: Vec<(u32, u32)> = (0..m)
            .map(|_| {
                let i = (rng.next_u64() % (n as u64 - 1)) as u32;
                let j = i + 1 + (rng.next_u64() % (n as u64 - 1 - i as u64)) as u32;
                (i, j)
            })
            .collect();
        let consts: Vec<PairConst> = pairs
            .iter()
            .map(|&(i, j)| {
                let (i, j) = (i as usize, j as usize);
                let radsum = g.radius[i] + g.radius[j];
                let (mi, mj) = (g.mass[i], g.mass[j]);
                PairConst {
                    radsum,
                    meff: mi * mj / (mi + mj),
                    inv_rmin: 1.0 / g.radius[i].min(g.radius[j]),
                }
            })
            .collect();
        let cut_sq: Vec<f64> = consts.iter().map(|c| c.radsum * c.radsum).collect();
        let hits: Vec<Hit> = (0..m)
            .map(|k| {
                let radsum = consts[k].radsum;
                let a = rng.range(0.0, std::f64::consts::TAU);
                let r = radsum * rng.range(0.9, 1.0);
                let mut del = vector(r * a.cos(), r * a.sin());
                if k == 77 {
                    del.x = f64::NAN;
                }
                Hit {
                    k: k as u32,
                    rsq: del.norm_squared(),
                    del,
                }
            })
            .collect();
        let slots0: Vec<PairSlot> = (0..m)
            .map(|k| PairSlot {
                // zero history (a new contact), small, and large enough to slide
                shear: match k % 5 {
                    0 => Vector::zeros(),
                    1 | 2 => vector(rng.range(-1e-3, 1e-3), rng.range(-1e-3, 1e-3)),
                    _ => vector(rng.range(-0.05, 0.05), rng.range(-0.05, 0.05)),
                },
                start: if k % 3 == 0 { NOT_TOUCHING } else { 5 },
            })
            .collect();
        let cols = HitList {
            k: hits.iter().map(|h| h.k).collect(),
            dx: hits.iter().map(|h| h.del.x).collect(),
            dy: hits.iter().map(|h| h.del.y).collect(),
            rsq: hits.iter().map(|h| h.rsq).collect(),
        };
        let mut slid = 0;
        for (mu, limit) in [(0.5, false), (0.1, true), (1e-3, false)] {
            let p = ContactParams {
                mu,
                limit_damping: limit,
                ..ContactParams::SILBERT
            };
            let (dt, step) = (1e-4, 9);
            // scalar, as the law pass runs it
            let mut slots_s = slots0.clone();
            let mut deep_s = 0.0;
            let out_s: Vec<ContactForce> = hits
                .iter()
                .map(|h| {
                    let k = h.k as usize;
                    let (i, j) = (pairs[k].0 as usize, pairs[k].1 as usize);
                    let s = PairState {
                        del: h.del,
                        rsq: h.rsq,
                        radius_i: g.radius[i],
                        radius_j: g.radius[j],
                        v_rel: g.v[i] - g.v[j],
                        omega_i: g.omega[i],
                        omega_j: g.omega[j],
                        mass_i: g.mass[i],
                        mass_j: g.mass[j],
                    };
                    let slot = &mut slots_s[k];
                    if slot.start == NOT_TOUCHING {
                        slot.start = step;
                    }
                    let kin = lammps_kinematics(&consts[k], &s, h);
                    let o = hooke_history(&p, &kin, &mut slot.shear, dt, true);
                    deep_s = max_nan(deep_s, o.overlap * consts[k].inv_rmin);
                    o
                })
                .collect();
            // four lanes over the first `n` hits: (done, deepest, outputs, slots)
            let lanes_over = |n: usize| {
                let mut slots = slots0.clone();
                let mut out = vec![ContactForce::default(); n];
                let law = FourLanes {
                    params: p,
                    dt,
                    step,
                };
                let mut pcols = PairCols {
                    base: 0,
                    indexed: Some(g.len()),
                    pairs: &pairs,
                    cut_sq: &cut_sq,
                    consts: &consts,
                    slots: &mut slots,
                };
                let hits = Hits {
                    k: &cols.k[..n],
                    dx: &cols.dx[..n],
                    dy: &cols.dy[..n],
                    rsq: &cols.rsq[..n],
                };
                // SAFETY: AVX2 is present (checked above); the pairs index
                // `g`'s grains and every hit is one of them
                let (done, deep) = unsafe { hooke_law_x4(&law, &g, &mut pcols, hits, &mut out) };
                (done, deep, out, slots)
            };
            let (done, deep_v, out_v, slots_v) = lanes_over(m);
            assert_eq!(done, m / 4 * 4);
            let bits = |o: &ContactForce| {
                [
                    o.force.x,
                    o.force.y,
                    o.n_cross_fs,
                    o.lever_i,
                    o.lever_j,
                    o.normal,
                    o.tangential.x,
                    o.tangential.y,
                    o.overlap,
                ]
                .map(canonical)
            };
            for k in 0..done {
                assert_eq!(bits(&out_s[k]), bits(&out_v[k]), "contact {k}, μ = {mu}");
                assert_eq!(out_s[k].sliding, out_v[k].sliding, "contact {k}");
                assert_eq!(
                    slots_s[k].shear.map(canonical),
                    slots_v[k].shear.map(canonical),
                    "history of {k}"
                );
                assert_eq!(slots_s[k].start, slots_v[k].start);
                slid += out_s[k].sliding as usize;
            }
            // the scalar tail continues the deepest in order; here the NaN
            // of contact 77 leads both
            assert!(deep_s.is_nan() && deep_v.is_nan());
            // the blocks before it: the lanes' deepest is the scalar one
            let head = 76;
            let deep_head = out_s[..head].iter().zip(&hits).fold(0.0, |d, (o, h)| {
                max_nan(d, o.overlap * consts[h.k as usize].inv_rmin)
            });
            let (done_w, deep_w, _, _) = lanes_over(head);
            assert_eq!(done_w, head);
            assert!(deep_head > 0.0, "{deep_head}");
            assert_eq!(deep_w.to_bits(), deep_head.to_bits(), "μ = {mu}");
        }
        // the cases the masks stand for were all met
        assert!(slid > 20, "only {slid} sliding contacts");
    }
}
