//! Lane types of the drift pass (drift.rs): the grains' vectors as they lie
//! in memory (a `Vector` is two contiguous f64, x then y), two grains in an
//! AVX2 register ([`G2`]) or four in an AVX-512 one ([`G4`]), and one
//! scalar per grain (ω, τ, dt/2 / (κ r² m)) in a register of half the
//! width. Each operation is the scalar pass's IEEE operation lane by lane
//! (no fused multiply-add), so that the pass written once over
//! [`GrainLanes`] gives the scalar pass's bits at either width.
//!
//! Soundness: as in lanes.rs, every constructor and load is unsafe with
//! the contract that the CPU has the type's instruction set (AVX2 for
//! [`G2`], AVX-512F for [`G4`]), so a value of these types exists only on
//! such a CPU; the operations are `#[inline(always)]` without a
//! `target_feature` of their own and inline into the kernel that has it.

use std::arch::x86_64::*;

/// `G` grains' vectors (lanes x0 y0 x1 y1 …) with the drift pass's
/// operations, and one scalar per grain in [`GrainLanes::Half`].
pub(super) trait GrainLanes: Copy {
    /// Grains per register.
    const G: usize;
    /// One f64 per grain.
    type Half: Copy;
    /// Every lane 0.
    ///
    /// # Safety
    ///
    /// The CPU has the type's instruction set (module doc).
    unsafe fn zero() -> Self;
    /// Every lane `x`.
    ///
    /// # Safety
    ///
    /// As [`GrainLanes::zero`].
    unsafe fn splat(x: f64) -> Self;
    /// Each grain's lanes (`a[0]`, `a[1]`): a per-axis constant.
    ///
    /// # Safety
    ///
    /// As [`GrainLanes::zero`].
    unsafe fn axes(a: [f64; 2]) -> Self;
    /// The `2 G` f64 at `p`.
    ///
    /// # Safety
    ///
    /// As [`GrainLanes::zero`], and `p` points to `2 G` readable f64.
    unsafe fn load(p: *const f64) -> Self;
    /// The `G` f64 at `p`, each in both lanes of its grain.
    ///
    /// # Safety
    ///
    /// As [`GrainLanes::zero`], and `p` points to `G` readable f64.
    unsafe fn spread(p: *const f64) -> Self;
    /// Store the `2 G` lanes at `p`.
    ///
    /// # Safety
    ///
    /// `p` points to `2 G` writable f64.
    unsafe fn store(self, p: *mut f64);
    /// The `G` f64 at `p`.
    ///
    /// # Safety
    ///
    /// As [`GrainLanes::zero`], and `p` points to `G` readable f64.
    unsafe fn load_half(p: *const f64) -> Self::Half;
    /// Store `h` at `p`.
    ///
    /// # Safety
    ///
    /// `p` points to `G` writable f64.
    unsafe fn store_half(h: Self::Half, p: *mut f64);
    /// Store `G` zeros at `p`.
    ///
    /// # Safety
    ///
    /// `p` points to `G` writable f64.
    unsafe fn store_half_zero(p: *mut f64);
    /// `w + k · t`, lane by lane (the rotation's half kick).
    fn half_kick(w: Self::Half, k: Self::Half, t: Self::Half) -> Self::Half;
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    /// `maxpd`: `self` where `self > o`, else `o` (so a NaN in `self`
    /// gives `o`).
    fn max(self, o: Self) -> Self;
    /// The x lanes of `self` and the y lanes of `o`.
    fn y_from(self, o: Self) -> Self;
    /// Every lane within `[lo, hi)` (false for NaN).
    fn within(self, lo: Self, hi: Self) -> bool;
    /// The minimum image's shift of a difference: `len` in the lanes
    /// above `half`, `−len` (`nlen`) in those below `−half` (`nhalf`), 0
    /// elsewhere.
    fn image_shift(self, half: Self, nhalf: Self, len: Self, nlen: Self) -> Self;
    /// Each grain's x + y in both of its lanes (addition commutes, so
    /// either lane order gives the same bits).
    fn grain_sum(self) -> Self;
    /// The lanes, the first `2 G` of eight.
    fn lanes(self) -> [f64; 8];
}

/// Two grains in an AVX2 register.
#[derive(Clone, Copy, Debug)]
pub(super) struct G2(pub __m256d);

// SAFETY of every `unsafe` block below: a G2 exists only on a CPU with
// AVX2 (module doc), and the unsafe functions' callers promise it and the
// pointers.
impl GrainLanes for G2 {
    const G: usize = 2;
    type Half = __m128d;
    #[inline(always)]
    unsafe fn zero() -> G2 {
        G2(unsafe { _mm256_setzero_pd() })
    }
    #[inline(always)]
    unsafe fn splat(x: f64) -> G2 {
        G2(unsafe { _mm256_set1_pd(x) })
    }
    #[inline(always)]
    unsafe fn axes([a, b]: [f64; 2]) -> G2 {
        G2(unsafe { _mm256_set_pd(b, a, b, a) })
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> G2 {
        G2(unsafe { _mm256_loadu_pd(p) })
    }
    #[inline(always)]
    unsafe fn spread(p: *const f64) -> G2 {
        G2(unsafe { _mm256_permute4x64_pd::<0x50>(_mm256_castpd128_pd256(_mm_loadu_pd(p))) })
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f64) {
        unsafe { _mm256_storeu_pd(p, self.0) }
    }
    #[inline(always)]
    unsafe fn load_half(p: *const f64) -> __m128d {
        unsafe { _mm_loadu_pd(p) }
    }
    #[inline(always)]
    unsafe fn store_half(h: __m128d, p: *mut f64) {
        unsafe { _mm_storeu_pd(p, h) }
    }
    #[inline(always)]
    unsafe fn store_half_zero(p: *mut f64) {
        unsafe { _mm_storeu_pd(p, _mm_setzero_pd()) }
    }
    #[inline(always)]
    fn half_kick(w: __m128d, k: __m128d, t: __m128d) -> __m128d {
        unsafe { _mm_add_pd(w, _mm_mul_pd(k, t)) }
    }
    #[inline(always)]
    fn add(self, o: G2) -> G2 {
        G2(unsafe { _mm256_add_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn sub(self, o: G2) -> G2 {
        G2(unsafe { _mm256_sub_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn mul(self, o: G2) -> G2 {
        G2(unsafe { _mm256_mul_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn max(self, o: G2) -> G2 {
        G2(unsafe { _mm256_max_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn y_from(self, o: G2) -> G2 {
        G2(unsafe { _mm256_blend_pd::<0b1010>(self.0, o.0) })
    }
    #[inline(always)]
    fn within(self, lo: G2, hi: G2) -> bool {
        unsafe {
            let inside = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(self.0, lo.0),
                _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, hi.0),
            );
            _mm256_movemask_pd(inside) == 0b1111
        }
    }
    #[inline(always)]
    fn image_shift(self, half: G2, nhalf: G2, len: G2, nlen: G2) -> G2 {
        G2(unsafe {
            _mm256_or_pd(
                _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(self.0, half.0), len.0),
                _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(self.0, nhalf.0), nlen.0),
            )
        })
    }
    #[inline(always)]
    fn grain_sum(self) -> G2 {
        G2(unsafe { _mm256_hadd_pd(self.0, self.0) })
    }
    #[inline(always)]
    fn lanes(self) -> [f64; 8] {
        let mut out = [0.0; 8];
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), self.0) };
        out
    }
}

/// Four grains in an AVX-512 register.
#[derive(Clone, Copy, Debug)]
pub(super) struct G4(__m512d);

/// The y lanes of a [`G4`].
const Y: __mmask8 = 0b1010_1010;

// SAFETY of every `unsafe` block below: a G4 exists only on a CPU with
// AVX-512F (module doc), and the unsafe functions' callers promise it and
// the pointers.
impl GrainLanes for G4 {
    const G: usize = 4;
    type Half = __m256d;
    #[inline(always)]
    unsafe fn zero() -> G4 {
        G4(unsafe { _mm512_setzero_pd() })
    }
    #[inline(always)]
    unsafe fn splat(x: f64) -> G4 {
        G4(unsafe { _mm512_set1_pd(x) })
    }
    #[inline(always)]
    unsafe fn axes([a, b]: [f64; 2]) -> G4 {
        G4(unsafe { _mm512_set_pd(b, a, b, a, b, a, b, a) })
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> G4 {
        G4(unsafe { _mm512_loadu_pd(p) })
    }
    #[inline(always)]
    unsafe fn spread(p: *const f64) -> G4 {
        G4(unsafe {
            let idx = _mm512_set_epi64(3, 3, 2, 2, 1, 1, 0, 0);
            _mm512_permutexvar_pd(idx, _mm512_castpd256_pd512(_mm256_loadu_pd(p)))
        })
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f64) {
        unsafe { _mm512_storeu_pd(p, self.0) }
    }
    #[inline(always)]
    unsafe fn load_half(p: *const f64) -> __m256d {
        unsafe { _mm256_loadu_pd(p) }
    }
    #[inline(always)]
    unsafe fn store_half(h: __m256d, p: *mut f64) {
        unsafe { _mm256_storeu_pd(p, h) }
    }
    #[inline(always)]
    unsafe fn store_half_zero(p: *mut f64) {
        unsafe { _mm256_storeu_pd(p, _mm256_setzero_pd()) }
    }
    #[inline(always)]
    fn half_kick(w: __m256d, k: __m256d, t: __m256d) -> __m256d {
        unsafe { _mm256_add_pd(w, _mm256_mul_pd(k, t)) }
    }
    #[inline(always)]
    fn add(self, o: G4) -> G4 {
        G4(unsafe { _mm512_add_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn sub(self, o: G4) -> G4 {
        G4(unsafe { _mm512_sub_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn mul(self, o: G4) -> G4 {
        G4(unsafe { _mm512_mul_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn max(self, o: G4) -> G4 {
        G4(unsafe { _mm512_max_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn y_from(self, o: G4) -> G4 {
        G4(unsafe { _mm512_mask_blend_pd(Y, self.0, o.0) })
    }
    #[inline(always)]
    fn within(self, lo: G4, hi: G4) -> bool {
        unsafe {
            (_mm512_cmp_pd_mask::<_CMP_GE_OQ>(self.0, lo.0)
                & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, hi.0))
                == 0xff
        }
    }
    #[inline(always)]
    fn image_shift(self, half: G4, nhalf: G4, len: G4, nlen: G4) -> G4 {
        G4(unsafe {
            let over = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(self.0, half.0);
            let under = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, nhalf.0);
            _mm512_mask_blend_pd(under, _mm512_maskz_mov_pd(over, len.0), nlen.0)
        })
    }
    #[inline(always)]
    fn grain_sum(self) -> G4 {
        G4(unsafe { _mm512_add_pd(self.0, _mm512_permute_pd::<0x55>(self.0)) })
    }
    #[inline(always)]
    fn lanes(self) -> [f64; 8] {
        let mut out = [0.0; 8];
        unsafe { _mm512_storeu_pd(out.as_mut_ptr(), self.0) };
        out
    }
}
