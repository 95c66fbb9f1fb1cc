//! The LAMMPS Hooke law with shear history ([`hooke_history`] with μ ≠ 0
//! and the history update on: every step of a frictional run) for eight
//! touching pairs at once: two blocks of four on AVX2 registers worked in
//! step ([`hooke_law_x4`]) or one AVX-512 register ([`hooke_law_x8`]).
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
//! chain. The law itself ([`hooke`]) is written once over [`Lanes`]; the
//! grains' and pairs' values are gathered, and the records stored, four
//! contacts at a time ([`X4`]), and an odd last block runs on four lanes.
//! Eight lanes share the chain's latency (lanes.rs): on the Couette bench
//! cell at two workers two AVX2 blocks in step took 0.98 of the time of
//! one block at a time, and the AVX-512 register 0.95 of the four-lane
//! law's (docs/performance.md, "The law on eight lanes").
//!
//! [`hooke_history`]: super::contact::hooke_history

use std::arch::x86_64::*;

use super::columns::PairCols;
use super::contact::ContactForce;
use super::distance::Hits;
use super::lanes::{Lanes, X4x2, X4, X8};
use super::max_nan;
use super::pairs::FourLanes;
use super::slots::PairSlot;
use super::state::Grains;
use crate::math::Vector;
use crate::scene::ContactParams;

/// Lanes of x and of y from four 2-vectors.
///
/// # Safety
///
/// The CPU has AVX2.
#[inline(always)]
unsafe fn lanes_of(v: [&Vector; 4]) -> (X4, X4) {
    // SAFETY: the caller's; each pointer is that of a live `Vector`, two
    // contiguous f64
    unsafe {
        let ac = _mm256_insertf128_pd::<1>(
            _mm256_castpd128_pd256(_mm_loadu_pd(v[0].as_ptr())),
            _mm_loadu_pd(v[2].as_ptr()),
        );
        let bd = _mm256_insertf128_pd::<1>(
            _mm256_castpd128_pd256(_mm_loadu_pd(v[1].as_ptr())),
            _mm_loadu_pd(v[3].as_ptr()),
        );
        (
            X4(_mm256_unpacklo_pd(ac, bd)),
            X4(_mm256_unpackhi_pd(ac, bd)),
        )
    }
}

/// The four lanes of `v`.
#[inline(always)]
fn lanes(v: X4) -> [f64; 4] {
    let mut out = [0.0; 4];
    // SAFETY: `out` holds four f64; an X4 exists only with AVX2 (lanes.rs)
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), v.0) };
    out
}

/// Four scalars as lanes (lane l = `s[l]`).
///
/// # Safety
///
/// The CPU has AVX2.
#[inline(always)]
unsafe fn set(s: [f64; 4]) -> X4 {
    // SAFETY: the caller's
    X4(unsafe { _mm256_set_pd(s[3], s[2], s[1], s[0]) })
}

/// The offsets the four-lane law's stores rely on: a [`ContactForce`] is
/// ten f64 slots (force, n × fs, the levers, normal, tangential, overlap,
/// and the sliding bool in the low byte of the last, its padding after),
/// and a [`PairSlot`] starts with its shear.
const RECORD_LAYOUT: () = {
    use std::mem::{offset_of, size_of};
    assert!(size_of::<ContactForce>() == 80);
    assert!(offset_of!(ContactForce, force) == 0);
    assert!(offset_of!(ContactForce, n_cross_fs) == 16);
    assert!(offset_of!(ContactForce, lever_i) == 24);
    assert!(offset_of!(ContactForce, lever_j) == 32);
    assert!(offset_of!(ContactForce, normal) == 40);
    assert!(offset_of!(ContactForce, tangential) == 48);
    assert!(offset_of!(ContactForce, overlap) == 64);
    assert!(offset_of!(ContactForce, sliding) == 72);
    assert!(offset_of!(PairSlot, shear) == 0);
};

/// Lane l of `v[0..4]` to `rows[l][0..4]`: a 4 × 4 transpose in registers.
///
/// # Safety
///
/// Each `rows[l]` is valid for writing four f64.
#[inline(always)]
unsafe fn store_rows4(rows: [*mut f64; 4], v: [X4; 4]) {
    let () = RECORD_LAYOUT;
    // SAFETY: the caller's; an X4 exists only with AVX2 (lanes.rs)
    unsafe {
        // (a0 b0 a2 b2), (a1 b1 a3 b3), (c0 d0 c2 d2), (c1 d1 c3 d3)
        let ab02 = _mm256_unpacklo_pd(v[0].0, v[1].0);
        let ab13 = _mm256_unpackhi_pd(v[0].0, v[1].0);
        let cd02 = _mm256_unpacklo_pd(v[2].0, v[3].0);
        let cd13 = _mm256_unpackhi_pd(v[2].0, v[3].0);
        _mm256_storeu_pd(rows[0], _mm256_permute2f128_pd::<0x20>(ab02, cd02));
        _mm256_storeu_pd(rows[1], _mm256_permute2f128_pd::<0x20>(ab13, cd13));
        _mm256_storeu_pd(rows[2], _mm256_permute2f128_pd::<0x31>(ab02, cd02));
        _mm256_storeu_pd(rows[3], _mm256_permute2f128_pd::<0x31>(ab13, cd13));
    }
}

/// Lane l of `a` and `b` to `rows[l][0..2]`.
///
/// # Safety
///
/// Each `rows[l]` is valid for writing two f64.
#[inline(always)]
unsafe fn store_rows2(rows: [*mut f64; 4], a: X4, b: X4) {
    // SAFETY: the caller's; an X4 exists only with AVX2 (lanes.rs)
    unsafe {
        let ab02 = _mm256_unpacklo_pd(a.0, b.0);
        let ab13 = _mm256_unpackhi_pd(a.0, b.0);
        _mm_storeu_pd(rows[0], _mm256_castpd256_pd128(ab02));
        _mm_storeu_pd(rows[1], _mm256_castpd256_pd128(ab13));
        _mm_storeu_pd(rows[2], _mm256_extractf128_pd::<1>(ab02));
        _mm_storeu_pd(rows[3], _mm256_extractf128_pd::<1>(ab13));
    }
}

/// The law's inputs for a block of contacts, lane l for its contact l.
#[derive(Clone, Copy)]
struct PairLanes<V> {
    dx: V,
    dy: V,
    rsq: V,
    vix: V,
    viy: V,
    vjx: V,
    vjy: V,
    ri: V,
    rj: V,
    wi: V,
    wj: V,
    sx: V,
    sy: V,
    radsum: V,
    meff: V,
}

/// The law's results for a block: force, n × fs, normal force, capped
/// tangential force, overlap, new shear, and the mask of the sliding lanes.
#[derive(Clone, Copy)]
struct LawLanes<V: Lanes> {
    fx: V,
    fy: V,
    ncf: V,
    normal: V,
    fsx: V,
    fsy: V,
    overlap: V,
    sx: V,
    sy: V,
    sliding: V::Mask,
}

/// The law's parameters as lanes.
struct Params<V> {
    one: V,
    zero: V,
    kn: V,
    kt: V,
    gamma_n: V,
    gamma_t: V,
    mu: V,
    dt: V,
    limit_damping: bool,
}

impl<V: Lanes> Params<V> {
    /// # Safety
    ///
    /// The CPU has AVX2.
    #[inline(always)]
    unsafe fn of(p: &ContactParams, dt: f64) -> Params<V> {
        // SAFETY: the caller's
        unsafe {
            Params {
                one: V::splat(1.0),
                zero: V::splat(0.0),
                kn: V::splat(p.kn),
                kt: V::splat(p.kt),
                gamma_n: V::splat(p.gamma_n),
                gamma_t: V::splat(p.gamma_t),
                mu: V::splat(p.mu),
                dt: V::splat(dt),
                limit_damping: p.limit_damping,
            }
        }
    }
}

/// The law on every lane: the kinematics of the pair closure (r, v_i − v_j,
/// wr), then `hooke_history`'s operations in its order (module doc).
#[inline(always)]
fn hooke<V: Lanes>(c: &Params<V>, p: &PairLanes<V>) -> LawLanes<V> {
    let (dx, dy) = (p.dx, p.dy);
    let r = p.rsq.sqrt();
    let rinv = c.one / r;
    let (vx, vy) = (p.vix - p.vjx, p.viy - p.vjy);
    let wr = (p.ri * p.wi + p.rj * p.wj) * rinv;
    let rsqinv = c.one / p.rsq;
    let vnnr = vx * dx + vy * dy;
    let t = vnnr * rsqinv;
    let (vtx, vty) = (vx - dx * t, vy - dy * t);
    let damp = p.meff * c.gamma_n * vnnr * rsqinv;
    let mut ccel = c.kn * (p.radsum - r) * rinv - damp;
    if c.limit_damping {
        ccel = ccel.zero_where(ccel.lt(c.zero));
    }
    // vt − wr × del, with wr × del = (−wr·dy, wr·dx)
    let (vtrx, vtry) = (vtx - -wr * dy, vty - wr * dx);
    // the slip of a sliding contact's rescale, computed as early as its
    // inputs allow: its two divisions then share the divider with the
    // square root and divisions above, not with the chain at the end
    let damp_t = p.meff * c.gamma_t;
    let (slipx, slipy) = (vtrx * damp_t / c.kt, vtry * damp_t / c.kt);
    // history: increment, |shear|², projection
    let (sx, sy) = (p.sx + vtrx * c.dt, p.sy + vtry * c.dt);
    let shear_sq = sx * sx + sy * sy;
    let rsht = (sx * dx + sy * dy) * rsqinv;
    let (sx, sy) = (sx - dx * rsht, sy - dy * rsht);
    // tangential force and the Coulomb cap
    let fsx = -(sx * c.kt + vtrx * damp_t);
    let fsy = -(sy * c.kt + vtry * damp_t);
    let fn_max = c.mu * (ccel * r).abs();
    let fs_mag = (fsx * fsx + fsy * fsy).sqrt();
    let sliding = fs_mag.gt(fn_max);
    // sliding with history: rescale; sliding without: no tangential force
    let nonzero = shear_sq.ne(c.zero);
    let rescale = V::both(sliding, nonzero);
    let drop = V::only_first(sliding, nonzero);
    let ratio = fn_max / fs_mag;
    let sx = sx.replace_where(rescale, (sx + slipx) * ratio - slipx);
    let sy = sy.replace_where(rescale, (sy + slipy) * ratio - slipy);
    let fsx = fsx.replace_where(rescale, fsx * ratio).zero_where(drop);
    let fsy = fsy.replace_where(rescale, fsy * ratio).zero_where(drop);
    LawLanes {
        fx: dx * ccel + fsx,
        fy: dy * ccel + fsy,
        ncf: rinv * (dx * fsy - dy * fsx),
        normal: ccel * r,
        fsx,
        fsy,
        overlap: p.radsum - r,
        sx,
        sy,
        sliding,
    }
}

/// Hits `at..at + 4`: their pair indices, 1 / the smaller radius, and the
/// law's inputs.
struct Block {
    k: [usize; 4],
    inv_rmin: X4,
    lanes: PairLanes<X4>,
}

/// The columns a block reads.
struct Sources<'a> {
    g: &'a Grains,
    /// The pairs' grains as offsets 2i, 2j (`distance::offsets_of`): the
    /// loads below address with them as they lie (a position is 16 bytes,
    /// a scalar 8, and x86 scales an index by at most 8), which saves the
    /// shifts of the grain indices.
    offsets: &'a [(u32, u32)],
    consts: &'a [super::slots::PairConst],
    hits: Hits<'a>,
}

impl Sources<'_> {
    /// The block of hits `at..at + 4`.
    ///
    /// # Safety
    ///
    /// The CPU has AVX2, `at + 4 ≤ hits.len()`, and the bounds of
    /// [`hooke_law_x4`]'s contract hold (`slots` is `cols.slots`).
    #[inline(always)]
    unsafe fn block(&self, slots: &mut [PairSlot], at: usize) -> Block {
        let (g, offsets, consts, hits) = (self.g, self.offsets, self.consts, &self.hits);
        let mut k = [0; 4];
        let (mut i, mut j) = ([0; 4], [0; 4]);
        let mut c = [&consts[0]; 4];
        // SAFETY (all unchecked reads): the caller's
        unsafe {
            for l in 0..4 {
                k[l] = *hits.k.get_unchecked(at + l) as usize;
                let &(a, b) = offsets.get_unchecked(k[l]);
                (i[l], j[l]) = (a as usize, b as usize);
                c[l] = consts.get_unchecked(k[l]);
            }
            // grain g's velocity at f64 offset 2g, its scalars at byte 8g
            // = 4 · 2g
            let (vp, rp, wp) = (
                g.v.as_ptr() as *const f64,
                g.radius.as_ptr() as *const u8,
                g.omega.as_ptr() as *const u8,
            );
            let v = |o: usize| &*(vp.add(o) as *const Vector);
            let (vix, viy) = lanes_of([v(i[0]), v(i[1]), v(i[2]), v(i[3])]);
            let (vjx, vjy) = lanes_of([v(j[0]), v(j[1]), v(j[2]), v(j[3])]);
            let r = |o: usize| *(rp.add(4 * o) as *const f64);
            let w = |o: usize| *(wp.add(4 * o) as *const f64);
            let s = |n: usize| &slots.get_unchecked(n).shear;
            let (sx, sy) = lanes_of([s(k[0]), s(k[1]), s(k[2]), s(k[3])]);
            Block {
                k,
                inv_rmin: set(c.map(|c| c.inv_rmin)),
                lanes: PairLanes {
                    // the hit columns load as they lie
                    dx: X4::load(hits.dx.as_ptr().add(at)),
                    dy: X4::load(hits.dy.as_ptr().add(at)),
                    rsq: X4::load(hits.rsq.as_ptr().add(at)),
                    vix,
                    viy,
                    vjx,
                    vjy,
                    ri: set([r(i[0]), r(i[1]), r(i[2]), r(i[3])]),
                    rj: set([r(j[0]), r(j[1]), r(j[2]), r(j[3])]),
                    wi: set([w(i[0]), w(i[1]), w(i[2]), w(i[3])]),
                    wj: set([w(j[0]), w(j[1]), w(j[2]), w(j[3])]),
                    sx,
                    sy,
                    radsum: set(c.map(|c| c.radsum)),
                    meff: set(c.map(|c| c.meff)),
                },
            }
        }
    }
}

/// Write block `b`'s results: records `out[..4]` as the rows of transposed
/// register blocks (`RECORD_LAYOUT`), the shear to the pairs' slots;
/// returns the lanes' overlap / smaller radius.
///
/// # Safety
///
/// The CPU has AVX2; `out` is valid for writing four records and every
/// `b.k[l]` is below `slots.len()`.
#[inline(always)]
unsafe fn store(out: *mut ContactForce, slots: &mut [PairSlot], b: &Block, r: &LawLanes<X4>) -> X4 {
    let p = &b.lanes;
    // SAFETY: the caller's; `RECORD_LAYOUT`
    unsafe {
        // a sliding lane's mask as the bool's byte 1, its padding 0
        let slide = X4(_mm256_and_pd(
            r.sliding.0,
            _mm256_castsi256_pd(_mm256_set1_epi64x(1)),
        ));
        let base = out as *mut f64;
        let row = |l: usize, at: usize| base.add(10 * l + at);
        store_rows4(
            [row(0, 0), row(1, 0), row(2, 0), row(3, 0)],
            [r.fx, r.fy, r.ncf, p.ri],
        );
        store_rows4(
            [row(0, 4), row(1, 4), row(2, 4), row(3, 4)],
            [p.rj, r.normal, r.fsx, r.fsy],
        );
        store_rows2(
            [row(0, 8), row(1, 8), row(2, 8), row(3, 8)],
            r.overlap,
            slide,
        );
        let first = slots.as_mut_ptr();
        let shear = |l: usize| first.add(b.k[l]) as *mut f64;
        store_rows2([shear(0), shear(1), shear(2), shear(3)], r.sx, r.sy);
    }
    r.overlap * b.inv_rmin
}

/// [`max_nan`] lane by lane: each lane of `acc` is the deepest of its
/// lane's contacts so far (a NaN stays; else `d` where it is larger or
/// NaN). The lanes' deepest joined by [`max_nan`] is the contacts' in any
/// order, up to which NaN a NaN is (ARCHITECTURE.md, "Vector kernels").
///
/// # Safety
///
/// The CPU has AVX2.
#[inline(always)]
unsafe fn deeper(acc: X4, d: X4) -> X4 {
    let (a, d) = (acc.0, d.0);
    let stays = _mm256_cmp_pd::<_CMP_UNORD_Q>(a, a);
    let larger = _mm256_or_pd(
        _mm256_cmp_pd::<_CMP_GT_OQ>(d, a),
        _mm256_cmp_pd::<_CMP_UNORD_Q>(d, d),
    );
    X4(_mm256_blendv_pd(a, d, _mm256_andnot_pd(stays, larger)))
}

/// A type of eight lanes the law runs on two blocks of four at once.
trait Wide: Lanes {
    /// Two blocks' inputs as the lanes of one.
    ///
    /// # Safety
    ///
    /// The CPU has the type's instruction set.
    unsafe fn zip(a: &PairLanes<X4>, b: &PairLanes<X4>) -> PairLanes<Self>;
    /// Lane `4 half..4 half + 4` of the law's results.
    ///
    /// # Safety
    ///
    /// As [`Wide::zip`].
    unsafe fn half(r: &LawLanes<Self>, half: usize) -> LawLanes<X4>;
}

/// The pairs' inputs, each field's lanes as `join` makes them of `a`'s and `b`'s.
#[inline(always)]
fn zip_with<V>(a: &PairLanes<X4>, b: &PairLanes<X4>, join: impl Fn(X4, X4) -> V) -> PairLanes<V> {
    let two = |f: fn(&PairLanes<X4>) -> X4| join(f(a), f(b));
    PairLanes {
        dx: two(|p| p.dx),
        dy: two(|p| p.dy),
        rsq: two(|p| p.rsq),
        vix: two(|p| p.vix),
        viy: two(|p| p.viy),
        vjx: two(|p| p.vjx),
        vjy: two(|p| p.vjy),
        ri: two(|p| p.ri),
        rj: two(|p| p.rj),
        wi: two(|p| p.wi),
        wj: two(|p| p.wj),
        sx: two(|p| p.sx),
        sy: two(|p| p.sy),
        radsum: two(|p| p.radsum),
        meff: two(|p| p.meff),
    }
}

/// The results, each field's lanes as `h` takes them, the mask's as `m`.
#[inline(always)]
fn half_with<V: Lanes>(
    r: &LawLanes<V>,
    h: impl Fn(V) -> X4,
    m: impl Fn(V::Mask) -> X4,
) -> LawLanes<X4> {
    LawLanes {
        fx: h(r.fx),
        fy: h(r.fy),
        ncf: h(r.ncf),
        normal: h(r.normal),
        fsx: h(r.fsx),
        fsy: h(r.fsy),
        overlap: h(r.overlap),
        sx: h(r.sx),
        sy: h(r.sy),
        sliding: m(r.sliding),
    }
}

impl Wide for X4x2 {
    #[inline(always)]
    unsafe fn zip(a: &PairLanes<X4>, b: &PairLanes<X4>) -> PairLanes<X4x2> {
        zip_with(a, b, X4x2)
    }
    #[inline(always)]
    unsafe fn half(r: &LawLanes<X4x2>, half: usize) -> LawLanes<X4> {
        let h = |v: X4x2| if half == 0 { v.0 } else { v.1 };
        half_with(r, h, h)
    }
}

impl Wide for X8 {
    #[inline(always)]
    unsafe fn zip(a: &PairLanes<X4>, b: &PairLanes<X4>) -> PairLanes<X8> {
        // SAFETY: the caller's
        zip_with(a, b, |a, b| unsafe { X8::of(a, b) })
    }
    #[inline(always)]
    unsafe fn half(r: &LawLanes<X8>, half: usize) -> LawLanes<X4> {
        // SAFETY: the caller's
        half_with(r, |v| v.half(half), |m| unsafe { X8::mask_half(m, half) })
    }
}

/// The contact law (`law`: its parameters and dt) for hits `..4 q`
/// (q = hits.len() / 4) of the pairs `cols`, written to `out[..4 q]` with
/// the pairs' shear history updated; returns the number done and the
/// deepest overlap / smaller radius of them (as [`max_nan`] over them, up
/// to which NaN a NaN is). Two blocks of four
/// at a time as eight AVX2 lanes in step ([`X4x2`]), a last one alone.
///
/// # Safety
///
/// The CPU has AVX2 ([`super::vector_kernels`]); every `hits.k[n]` is below
/// `cols.pairs.len()` = `cols.offsets.len()` = `cols.consts.len()` =
/// `cols.slots.len()`; every index in `cols.pairs` is below the length of
/// each of `g.v`, `g.omega`, `g.radius`, and `cols.offsets` holds the
/// pairs' doubled indices (2i, 2j); `out` is at least as long as `hits`.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn hooke_law_x4(
    law: &FourLanes,
    g: &Grains,
    cols: &mut PairCols,
    hits: Hits,
    out: &mut [ContactForce],
) -> (usize, f64) {
    // SAFETY: the caller's
    unsafe { law_blocks::<X4x2>(law, g, cols, hits, out) }
}

/// [`hooke_law_x4`] with two blocks of four at a time in one AVX-512
/// register ([`X8`]).
///
/// # Safety
///
/// As [`hooke_law_x4`], and the CPU has AVX-512F.
#[target_feature(enable = "avx2,avx512f")]
pub(super) unsafe fn hooke_law_x8(
    law: &FourLanes,
    g: &Grains,
    cols: &mut PairCols,
    hits: Hits,
    out: &mut [ContactForce],
) -> (usize, f64) {
    // SAFETY: the caller's
    unsafe { law_blocks::<X8>(law, g, cols, hits, out) }
}

/// The kernels' loop, pairs of blocks on `W`, the last odd block on [`X4`].
///
/// # Safety
///
/// As [`hooke_law_x4`], and the CPU has `W`'s instruction set.
#[inline(always)]
unsafe fn law_blocks<W: Wide>(
    law: &FourLanes,
    g: &Grains,
    cols: &mut PairCols,
    hits: Hits,
    out: &mut [ContactForce],
) -> (usize, f64) {
    let blocks = hits.len() / 4;
    let src = Sources {
        g,
        offsets: cols.offsets,
        consts: cols.consts,
        hits,
    };
    let slots = &mut *cols.slots;
    assert!(out.len() >= 4 * blocks);
    let out = out.as_mut_ptr();
    // SAFETY (every block, gather and store): this function's contract;
    // blocks `..blocks` lie within the hits and `out`
    unsafe {
        let mut deepest = X4(_mm256_setzero_pd());
        let mut fold = |d: X4| deepest = deeper(deepest, d);
        let wide = Params::<W>::of(&law.params, law.dt);
        for b in (0..blocks / 2).map(|q| 2 * q) {
            let (x, y) = (src.block(slots, 4 * b), src.block(slots, 4 * b + 4));
            let r = hooke(&wide, &W::zip(&x.lanes, &y.lanes));
            fold(store(out.add(4 * b), slots, &x, &W::half(&r, 0)));
            fold(store(out.add(4 * b + 4), slots, &y, &W::half(&r, 1)));
        }
        if blocks % 2 == 1 {
            let b = blocks - 1;
            let x = src.block(slots, 4 * b);
            let one = Params::<X4>::of(&law.params, law.dt);
            fold(store(out.add(4 * b), slots, &x, &hooke(&one, &x.lanes)));
        }
        (4 * blocks, lanes(deepest).into_iter().fold(0.0, max_nan))
    }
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

    /// A kernel of this module, as the law pass calls it.
    type Kernel =
        unsafe fn(&FourLanes, &Grains, &mut PairCols, Hits, &mut [ContactForce]) -> (usize, f64);

    /// Random touching pairs, some sliding, some with zero or NaN history,
    /// through the scalar law and each kernel this CPU runs (on AVX2 lanes
    /// in step, and on AVX-512 ones), over an even and an odd number of
    /// blocks: every output bit, every history bit and the deepest overlap
    /// must agree.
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
                start: if k % 3 == 0 {
                    super::super::slots::NOT_TOUCHING
                } else {
                    5
                },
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
            let dt = 1e-4;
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
                    let kin = lammps_kinematics(&consts[k], &s, h);
                    let o = hooke_history(&p, &kin, &mut slot.shear, dt, true);
                    deep_s = max_nan(deep_s, o.overlap * consts[k].inv_rmin);
                    o
                })
                .collect();
            // a kernel over the first `n` hits: (done, deepest, outputs, slots)
            let lanes_over = |kernel: Kernel, n: usize| {
                let mut slots = slots0.clone();
                let mut out = vec![ContactForce::default(); n];
                let law = FourLanes { params: p, dt };
                let mut pcols = PairCols {
                    base: 0,
                    indexed: Some(g.len()),
                    pairs: &pairs,
                    offsets: &super::super::distance::offsets_of(&pairs),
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
                // SAFETY: the kernel's instruction set is present (checked
                // below); the pairs index `g`'s grains and every hit is one
                let (done, deep) = unsafe { kernel(&law, &g, &mut pcols, hits, &mut out) };
                (done, deep, out, slots)
            };
            let mut kernels: Vec<Kernel> = vec![hooke_law_x4];
            if is_x86_feature_detected!("avx512f") {
                kernels.push(hooke_law_x8);
            }
            for (kernel, n) in kernels.iter().flat_map(|&k| [(k, m), (k, m - 4)]) {
                let (done, deep_v, out_v, slots_v) = lanes_over(kernel, n);
                assert_eq!(done, n / 4 * 4);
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
                    // the start of a contact is the merge's (pairs::mark_changes)
                    assert_eq!(slots0[k].start, slots_v[k].start);
                    slid += out_s[k].sliding as usize;
                }
                // the scalar tail continues the deepest in order; here the NaN
                // of contact 77 leads both
                assert!(deep_s.is_nan() && deep_v.is_nan());
                // the blocks before it (an odd number): the lanes' deepest is
                // the scalar one
                let head = 76;
                let deep_head = out_s[..head].iter().zip(&hits).fold(0.0, |d, (o, h)| {
                    max_nan(d, o.overlap * consts[h.k as usize].inv_rmin)
                });
                let (done_w, deep_w, _, _) = lanes_over(kernel, head);
                assert_eq!(done_w, head);
                assert!(deep_head > 0.0, "{deep_head}");
                assert_eq!(deep_w.to_bits(), deep_head.to_bits(), "μ = {mu}");
            }
        }
        // the cases the masks stand for were all met
        assert!(slid > 20, "only {slid} sliding contacts");
    }
}
