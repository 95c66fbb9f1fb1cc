//! Lane types of the vector contact law: four f64 in one AVX2 register
//! ([`X4`]), two registers worked in step ([`X4x2`]), and eight in one
//! AVX-512 register ([`X8`]), each operation the scalar
//! code's IEEE operation lane by lane (no fused multiply-add, negation and
//! |x| by the sign bit), so that a kernel written once over [`Lanes`] gives
//! the scalar law's bits at either width. A mask is a value of the same
//! type whose lanes are all ones (true) or all zeros (false), as AVX2's
//! comparisons return it, or for [`X8`] a bit per lane.
//!
//! Why two registers in step: the law is a chain of two square roots and
//! three divisions per block of contacts, and one block of four is about
//! 340 instructions, so the core's reorder window holds little more than
//! one block and waits on the chain's latency (a profile of the Couette
//! bench cell puts a third of the law's samples on the two instructions
//! after the second square root and its division). Two blocks whose
//! operations alternate share that latency (docs/performance.md, "The
//! law on eight lanes").
//!
//! Soundness: the constructors, [`Lanes::splat`] and [`X4::load`], are
//! unsafe with the contract that the CPU has AVX2 (AVX-512F for [`X8`]),
//! so every value of these types exists on such a CPU, and the operations
//! on them are safe. The
//! operations are `#[inline(always)]` without `target_feature` of their
//! own: inlined into the kernel (which has AVX2), so are the intrinsics.

use std::arch::x86_64::*;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Lanes of f64 with the scalar law's operations, lane by lane.
pub(super) trait Lanes:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// A mask of lanes: for the AVX2 types a value of the same type whose
    /// lanes are all ones (true) or zeros, for [`X8`] a bit per lane.
    type Mask: Copy;
    /// Every lane `x`.
    ///
    /// # Safety
    ///
    /// The CPU has AVX2.
    unsafe fn splat(x: f64) -> Self;
    /// The square root of each lane.
    fn sqrt(self) -> Self;
    /// |x| of each lane (its sign bit cleared).
    fn abs(self) -> Self;
    /// The mask of `self < o` (false for NaN).
    fn lt(self, o: Self) -> Self::Mask;
    /// The mask of `self > o` (false for NaN).
    fn gt(self, o: Self) -> Self::Mask;
    /// The mask of `self != o` (true for NaN).
    fn ne(self, o: Self) -> Self::Mask;
    /// The lanes true in `a` and in `b`.
    fn both(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// The lanes true in `a` and false in `b`.
    fn only_first(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// `self` where the mask `m` is false, +0 where it is true.
    fn zero_where(self, m: Self::Mask) -> Self;
    /// `self` where the mask `m` is false, `b` where it is true.
    fn replace_where(self, m: Self::Mask, b: Self) -> Self;
}

/// Four f64 lanes in an AVX2 register.
#[derive(Clone, Copy, Debug)]
pub(super) struct X4(pub __m256d);

impl X4 {
    /// `s[..4]` as lanes.
    ///
    /// # Safety
    ///
    /// The CPU has AVX2 and `s` holds four readable f64.
    #[inline(always)]
    pub unsafe fn load(s: *const f64) -> X4 {
        // SAFETY: the caller's
        X4(unsafe { _mm256_loadu_pd(s) })
    }
}

macro_rules! x4_binary {
    ($($op:ident $f:ident $intr:ident),*) => {$(
        impl $op for X4 {
            type Output = X4;
            #[inline(always)]
            fn $f(self, o: X4) -> X4 {
                // SAFETY: an X4 exists only on a CPU with AVX2 (module doc)
                X4(unsafe { $intr(self.0, o.0) })
            }
        }
    )*};
}
x4_binary!(Add add _mm256_add_pd, Sub sub _mm256_sub_pd, Mul mul _mm256_mul_pd, Div div _mm256_div_pd);

impl Neg for X4 {
    type Output = X4;
    #[inline(always)]
    fn neg(self) -> X4 {
        // SAFETY: an X4 exists only on a CPU with AVX2 (module doc)
        X4(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
    }
}

// SAFETY of every `unsafe` block below: an X4 exists only on a CPU with
// AVX2 (module doc), and `splat`'s caller promises it.
impl Lanes for X4 {
    type Mask = X4;
    #[inline(always)]
    unsafe fn splat(x: f64) -> X4 {
        X4(unsafe { _mm256_set1_pd(x) })
    }
    #[inline(always)]
    fn sqrt(self) -> X4 {
        X4(unsafe { _mm256_sqrt_pd(self.0) })
    }
    #[inline(always)]
    fn abs(self) -> X4 {
        X4(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
    }
    #[inline(always)]
    fn lt(self, o: X4) -> X4 {
        X4(unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn gt(self, o: X4) -> X4 {
        X4(unsafe { _mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn ne(self, o: X4) -> X4 {
        X4(unsafe { _mm256_cmp_pd::<_CMP_NEQ_UQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn both(a: X4, b: X4) -> X4 {
        X4(unsafe { _mm256_and_pd(a.0, b.0) })
    }
    #[inline(always)]
    fn only_first(a: X4, b: X4) -> X4 {
        X4(unsafe { _mm256_andnot_pd(b.0, a.0) })
    }
    #[inline(always)]
    fn zero_where(self, m: X4) -> X4 {
        X4(unsafe { _mm256_andnot_pd(m.0, self.0) })
    }
    #[inline(always)]
    fn replace_where(self, m: X4, b: X4) -> X4 {
        X4(unsafe { _mm256_blendv_pd(self.0, b.0, m.0) })
    }
}

/// Eight lanes as two [`X4`] worked in step: each operation on the first,
/// then the same on the second, so that their chains interleave.
#[derive(Clone, Copy, Debug)]
pub(super) struct X4x2(pub X4, pub X4);

macro_rules! x4x2_binary {
    ($($op:ident $f:ident),*) => {$(
        impl $op for X4x2 {
            type Output = X4x2;
            #[inline(always)]
            fn $f(self, o: X4x2) -> X4x2 {
                X4x2(self.0.$f(o.0), self.1.$f(o.1))
            }
        }
    )*};
}
x4x2_binary!(Add add, Sub sub, Mul mul, Div div);

impl Neg for X4x2 {
    type Output = X4x2;
    #[inline(always)]
    fn neg(self) -> X4x2 {
        X4x2(-self.0, -self.1)
    }
}

impl Lanes for X4x2 {
    type Mask = X4x2;
    #[inline(always)]
    unsafe fn splat(x: f64) -> X4x2 {
        // SAFETY: the caller's
        unsafe { X4x2(X4::splat(x), X4::splat(x)) }
    }
    #[inline(always)]
    fn sqrt(self) -> X4x2 {
        X4x2(self.0.sqrt(), self.1.sqrt())
    }
    #[inline(always)]
    fn abs(self) -> X4x2 {
        X4x2(self.0.abs(), self.1.abs())
    }
    #[inline(always)]
    fn lt(self, o: X4x2) -> X4x2 {
        X4x2(self.0.lt(o.0), self.1.lt(o.1))
    }
    #[inline(always)]
    fn gt(self, o: X4x2) -> X4x2 {
        X4x2(self.0.gt(o.0), self.1.gt(o.1))
    }
    #[inline(always)]
    fn ne(self, o: X4x2) -> X4x2 {
        X4x2(self.0.ne(o.0), self.1.ne(o.1))
    }
    #[inline(always)]
    fn both(a: X4x2, b: X4x2) -> X4x2 {
        X4x2(X4::both(a.0, b.0), X4::both(a.1, b.1))
    }
    #[inline(always)]
    fn only_first(a: X4x2, b: X4x2) -> X4x2 {
        X4x2(X4::only_first(a.0, b.0), X4::only_first(a.1, b.1))
    }
    #[inline(always)]
    fn zero_where(self, m: X4x2) -> X4x2 {
        X4x2(self.0.zero_where(m.0), self.1.zero_where(m.1))
    }
    #[inline(always)]
    fn replace_where(self, m: X4x2, b: X4x2) -> X4x2 {
        X4x2(
            self.0.replace_where(m.0, b.0),
            self.1.replace_where(m.1, b.1),
        )
    }
}

/// Eight f64 lanes in an AVX-512 register; its masks are a bit per lane.
#[derive(Clone, Copy, Debug)]
pub(super) struct X8(pub __m512d);

impl X8 {
    /// Lanes 0–3 from `a`, 4–7 from `b`.
    ///
    /// # Safety
    ///
    /// The CPU has AVX-512F.
    #[inline(always)]
    pub unsafe fn of(a: X4, b: X4) -> X8 {
        // SAFETY: the caller's
        X8(unsafe { _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(a.0), b.0) })
    }

    /// Lanes 0–3 (`half` 0) or 4–7 (1).
    #[inline(always)]
    pub fn half(self, half: usize) -> X4 {
        // SAFETY: an X8 exists only with AVX-512F
        X4(unsafe {
            if half == 0 {
                _mm512_castpd512_pd256(self.0)
            } else {
                _mm512_extractf64x4_pd::<1>(self.0)
            }
        })
    }

    /// The mask `m` of lanes 0–3 (`half` 0) or 4–7 (1) as an [`X4`] mask.
    ///
    /// # Safety
    ///
    /// The CPU has AVX-512F.
    #[inline(always)]
    pub unsafe fn mask_half(m: __mmask8, half: usize) -> X4 {
        // SAFETY: the caller's
        unsafe {
            X8(_mm512_castsi512_pd(_mm512_maskz_mov_epi64(
                m,
                _mm512_set1_epi64(-1),
            )))
            .half(half)
        }
    }
}

macro_rules! x8_binary {
    ($($op:ident $f:ident $intr:ident),*) => {$(
        impl $op for X8 {
            type Output = X8;
            #[inline(always)]
            fn $f(self, o: X8) -> X8 {
                // SAFETY: an X8 exists only on a CPU with AVX-512F (module doc)
                X8(unsafe { $intr(self.0, o.0) })
            }
        }
    )*};
}
x8_binary!(Add add _mm512_add_pd, Sub sub _mm512_sub_pd, Mul mul _mm512_mul_pd, Div div _mm512_div_pd);

impl Neg for X8 {
    type Output = X8;
    #[inline(always)]
    fn neg(self) -> X8 {
        // SAFETY: an X8 exists only on a CPU with AVX-512F (module doc); the
        // sign bit flipped by an integer xor (the f64 xor needs AVX-512DQ)
        X8(unsafe {
            _mm512_castsi512_pd(_mm512_xor_si512(
                _mm512_castpd_si512(self.0),
                _mm512_set1_epi64(i64::MIN),
            ))
        })
    }
}

// SAFETY of every `unsafe` block below: an X8 exists only on a CPU with
// AVX-512F (module doc), and `splat`'s caller promises it.
impl Lanes for X8 {
    type Mask = __mmask8;
    #[inline(always)]
    unsafe fn splat(x: f64) -> X8 {
        X8(unsafe { _mm512_set1_pd(x) })
    }
    #[inline(always)]
    fn sqrt(self) -> X8 {
        X8(unsafe { _mm512_sqrt_pd(self.0) })
    }
    #[inline(always)]
    fn abs(self) -> X8 {
        X8(unsafe { _mm512_abs_pd(self.0) })
    }
    #[inline(always)]
    fn lt(self, o: X8) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn gt(self, o: X8) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_GT_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn ne(self, o: X8) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn both(a: __mmask8, b: __mmask8) -> __mmask8 {
        a & b
    }
    #[inline(always)]
    fn only_first(a: __mmask8, b: __mmask8) -> __mmask8 {
        a & !b
    }
    #[inline(always)]
    fn zero_where(self, m: __mmask8) -> X8 {
        X8(unsafe { _mm512_maskz_mov_pd(!m, self.0) })
    }
    #[inline(always)]
    fn replace_where(self, m: __mmask8, b: X8) -> X8 {
        X8(unsafe { _mm512_mask_blend_pd(m, self.0, b.0) })
    }
}
