//! The distance pass of the pair forces: which candidate pairs touch, with
//! their branch vectors, written as columns (index, dx, dy, |del|²) so that
//! a vector pass can store eight at once and the four-lane law load four.
//!
//! On x86-64 with AVX-512 (F) eight candidates share each register: their
//! positions are loaded as the scalar pass loads them (a 16-byte vector per
//! grain), the minimum image, |del|² and the contact test run on eight lanes
//! with the scalar pass's operations ([`MinImage`]), and the touching ones
//! are packed to the front of a register and stored in one go. The same
//! bits as the scalar pass (`tests::eight_lanes_find_the_scalar_hits`).
//! With AVX2 and no AVX-512, four candidates share a register the same way,
//! and a table of lane permutations packs the touching ones
//! (`tests::four_lanes_find_the_scalar_hits`).

use super::neighbor::{MinImage, Periodic};
use crate::math::Vector;

/// The pairs as the distance pass reads them: for pair (i, j) the offsets
/// (2i, 2j) of its grains' positions among the positions' f64 (a position
/// is two), so that the kernels address a position with the index as it
/// lies instead of shifting it first (eight of 55 instructions a block of
/// four: docs/performance.md, "The distance pass's offsets").
pub(super) fn offsets_of(pairs: &[(u32, u32)]) -> Vec<(u32, u32)> {
    pairs
        .iter()
        .map(|&(i, j)| {
            let off = |g: u32| g.checked_mul(2).expect("grain index beyond 2^31");
            (off(i), off(j))
        })
        .collect()
}

/// A candidate pair found touching: its index in its chunk, branch vector
/// x_i − x_j and |del|².
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Hit {
    pub k: u32,
    pub rsq: f64,
    pub del: Vector,
}

/// Storage of the hit columns.
#[derive(Debug, Clone, Default)]
pub(super) struct HitList {
    pub k: Vec<u32>,
    pub dx: Vec<f64>,
    pub dy: Vec<f64>,
    pub rsq: Vec<f64>,
}

impl HitList {
    /// At least `n` rows.
    pub fn reserve_rows(&mut self, n: usize) {
        if self.k.len() < n {
            self.k.resize(n, 0);
            self.dx.resize(n, 0.0);
            self.dy.resize(n, 0.0);
            self.rsq.resize(n, 0.0);
        }
    }

    /// All rows, writable.
    pub fn cols(&mut self) -> HitCols<'_> {
        HitCols {
            k: &mut self.k,
            dx: &mut self.dx,
            dy: &mut self.dy,
            rsq: &mut self.rsq,
        }
    }
}

/// Writable hit columns (of one chunk), all of one length.
pub(super) struct HitCols<'a> {
    pub k: &'a mut [u32],
    pub dx: &'a mut [f64],
    pub dy: &'a mut [f64],
    pub rsq: &'a mut [f64],
}

impl<'a> HitCols<'a> {
    /// The first `n` rows and the rest.
    pub fn split_at(self, n: usize) -> (HitCols<'a>, HitCols<'a>) {
        let (k, kb) = self.k.split_at_mut(n);
        let (dx, xb) = self.dx.split_at_mut(n);
        let (dy, yb) = self.dy.split_at_mut(n);
        let (rsq, rb) = self.rsq.split_at_mut(n);
        let rest = HitCols {
            k: kb,
            dx: xb,
            dy: yb,
            rsq: rb,
        };
        (HitCols { k, dx, dy, rsq }, rest)
    }

    /// The columns' first elements, for a vector kernel's stores.
    pub fn ptrs(&mut self) -> (*mut u32, *mut f64, *mut f64, *mut f64) {
        (
            self.k.as_mut_ptr(),
            self.dx.as_mut_ptr(),
            self.dy.as_mut_ptr(),
            self.rsq.as_mut_ptr(),
        )
    }

    /// The first `n` rows, read.
    pub fn rows(&self, n: usize) -> Hits<'_> {
        Hits {
            k: &self.k[..n],
            dx: &self.dx[..n],
            dy: &self.dy[..n],
            rsq: &self.rsq[..n],
        }
    }
}

/// The hits of a distance pass, read.
#[derive(Debug, Clone, Copy)]
pub(super) struct Hits<'a> {
    pub k: &'a [u32],
    pub dx: &'a [f64],
    pub dy: &'a [f64],
    pub rsq: &'a [f64],
}

impl Hits<'_> {
    /// Number of hits.
    pub fn len(&self) -> usize {
        self.k.len()
    }

    /// Hit `l`.
    #[inline(always)]
    pub fn get(&self, l: usize) -> Hit {
        Hit {
            k: self.k[l],
            rsq: self.rsq[l],
            del: Vector::new(self.dx[l], self.dy[l]),
        }
    }
}

/// The distance pass over a chunk of pairs, given by their position
/// offsets ([`offsets_of`]): writes the touching ones (indices into the
/// chunk) to the front of `hits` and returns their number.
/// NaN counts as touching, so that the law propagates it to the monitor.
#[inline(never)]
pub(super) fn distance_pass(
    x: &[Vector],
    geo: &Periodic,
    offsets: &[(u32, u32)],
    indexed: Option<usize>,
    cut_sq: &[f64],
    hits: &mut HitCols,
) -> usize {
    // every candidate is written at the end of the hits, which only advance
    // for a touching one (branch-free: touching or not is data-dependent
    // and mispredicts); hence one row more than pairs
    let m = offsets.len();
    assert!(cut_sq.len() == m);
    assert!(hits.k.len() > m && hits.dx.len() > m && hits.dy.len() > m && hits.rsq.len() > m);
    assert!(
        indexed.is_some_and(|n| n <= x.len()),
        "pair list not indexed for these grains"
    );
    let mut from = 0;
    let mut n = 0;
    #[cfg(target_arch = "x86_64")]
    if super::vector_kernels(super::Simd::Avx512f) {
        // SAFETY: AVX-512 F is present; the bounds are those asserted above
        (from, n) = unsafe { eight_lanes(x, geo, offsets, cut_sq, hits) };
    } else if super::vector_kernels(super::Simd::Avx2) {
        // SAFETY: AVX2 is present; the bounds are those asserted above
        (from, n) = unsafe { four_lanes(x, geo, offsets, cut_sq, hits) };
    }
    let image = MinImage::new(geo);
    for k in from..m {
        // SAFETY: the offsets are 2i, 2j of i, j < `indexed` ≤ x.len()
        // (made by `Contacts::reindex` from the pairs it checked; asserted
        // above); n ≤ k < m < each column's length, k < m = cut_sq.len()
        // (asserted above). The bounds checks cost ≈ 15% of this pass.
        unsafe {
            let &(i2, j2) = offsets.get_unchecked(k);
            let (i, j) = (i2 as usize / 2, j2 as usize / 2);
            let (xi, xj) = (x.get_unchecked(i), x.get_unchecked(j));
            let (del, rsq) = image.delta_sq(xi, xj);
            let touching = 1 - (rsq >= *cut_sq.get_unchecked(k)) as usize;
            *hits.k.get_unchecked_mut(n) = k as u32;
            *hits.dx.get_unchecked_mut(n) = del.x;
            *hits.dy.get_unchecked_mut(n) = del.y;
            *hits.rsq.get_unchecked_mut(n) = rsq;
            n += touching;
        }
    }
    n
}

/// Candidates `0..8 q` of [`distance_pass`] (q = offsets.len() / 8),
/// eight at a time; returns `(8 q, hits written)`.
///
/// # Safety
///
/// AVX-512 F is present; every offset in `offsets` is even and below
/// `2 x.len()`; `cut_sq` has one entry per pair and each hit column more
/// rows than there are pairs.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn eight_lanes(
    x: &[Vector],
    geo: &Periodic,
    offsets: &[(u32, u32)],
    cut_sq: &[f64],
    hits: &mut HitCols,
) -> (usize, usize) {
    // SAFETY: the caller's
    unsafe {
        if geo.periodic_y {
            eight_lanes_in::<true>(x, geo, offsets, cut_sq, hits)
        } else {
            eight_lanes_in::<false>(x, geo, offsets, cut_sq, hits)
        }
    }
}

/// [`eight_lanes`] with the y image or without, as [`four_lanes_in`].
///
/// # Safety
///
/// As [`eight_lanes`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn eight_lanes_in<const PY: bool>(
    x: &[Vector],
    geo: &Periodic,
    offsets: &[(u32, u32)],
    cut_sq: &[f64],
    hits: &mut HitCols,
) -> (usize, usize) {
    use std::arch::x86_64::*;
    let blocks = offsets.len() / 8;
    let xp = x.as_ptr() as *const f64;
    let [(hx, lx), (hy, ly)] = geo
        .image_axes()
        .map(|(h, l)| (_mm512_set1_pd(h), _mm512_set1_pd(l)));
    let sign = _mm512_set1_pd(-0.0);
    let (nhx, nhy) = (_mm512_xor_pd(hx, sign), _mm512_xor_pd(hy, sign));
    let (nlx, nly) = (_mm512_xor_pd(lx, sign), _mm512_xor_pd(ly, sign));
    // the candidates' indices k0..k0 + 8, advanced by 8 a block
    let mut ks = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let eight = _mm256_set1_epi32(8);
    let (kp, dxp, dyp, rp) = hits.ptrs();
    let mut n = 0;
    for b in 0..blocks {
        let k0 = 8 * b;
        // SAFETY: k0 + 7 < offsets.len(); the offsets are below 2 x.len(); the
        // packed stores write 8 rows from n ≤ k0, so below k0 + 8 ≤ the
        // number of pairs < each column's length
        unsafe {
            // eight branch vectors x_i − x_j, each as the scalar pass forms it
            let mut d = [_mm_setzero_pd(); 8];
            for (l, d) in d.iter_mut().enumerate() {
                let &(i2, j2) = offsets.get_unchecked(k0 + l);
                *d = _mm_sub_pd(
                    _mm_loadu_pd(xp.add(i2 as usize)),
                    _mm_loadu_pd(xp.add(j2 as usize)),
                );
            }
            // as columns: (x0 y0 x1 y1 x2 y2 x3 y3), (x4 ... y7) -> x, y
            let lo = _mm512_insertf64x4::<1>(
                _mm512_castpd256_pd512(_mm256_set_m128d(d[1], d[0])),
                _mm256_set_m128d(d[3], d[2]),
            );
            let hi = _mm512_insertf64x4::<1>(
                _mm512_castpd256_pd512(_mm256_set_m128d(d[5], d[4])),
                _mm256_set_m128d(d[7], d[6]),
            );
            let even = _mm512_setr_epi64(0, 2, 4, 6, 8, 10, 12, 14);
            let odd = _mm512_setr_epi64(1, 3, 5, 7, 9, 11, 13, 15);
            let dx = image_lanes(_mm512_permutex2var_pd(lo, even, hi), hx, nhx, lx, nlx);
            let dy = _mm512_permutex2var_pd(lo, odd, hi);
            let dy = if PY {
                image_lanes(dy, hy, nhy, ly, nly)
            } else {
                dy
            };
            let rsq = _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy));
            // touching: not rsq ≥ cut (NaN counts)
            let cut = _mm512_loadu_pd(cut_sq.as_ptr().add(k0));
            let t = _mm512_cmp_pd_mask::<_CMP_NGE_UQ>(rsq, cut);
            _mm256_storeu_si256(
                kp.add(n) as *mut __m256i,
                _mm512_castsi512_si256(_mm512_maskz_compress_epi32(
                    t as u16,
                    _mm512_castsi256_si512(ks),
                )),
            );
            _mm512_storeu_pd(dxp.add(n), _mm512_maskz_compress_pd(t, dx));
            _mm512_storeu_pd(dyp.add(n), _mm512_maskz_compress_pd(t, dy));
            _mm512_storeu_pd(rp.add(n), _mm512_maskz_compress_pd(t, rsq));
            ks = _mm256_add_epi32(ks, eight);
            n += TOUCHING[t as usize] as usize;
        }
    }
    (8 * blocks, n)
}

/// The number of touching lanes of each touching mask: a load where the
/// count of set bits would be a POPCNT, which AVX2 and AVX-512F do not
/// imply (without it the count of an 8-bit mask compiles to six
/// instructions, of a 4-bit one to five).
#[cfg(target_arch = "x86_64")]
const TOUCHING: [u8; 256] = {
    let mut t = [0; 256];
    let mut m = 0;
    while m < 256 {
        t[m] = (m as u8).count_ones() as u8;
        m += 1;
    }
    t
};

/// For each 4-bit touching mask, the 32-bit lanes that move the touching
/// doubles of a 4-double register to its front, in lane order
/// (`doubles`), and the touching 32-bit indices of a 4-index register
/// likewise (`indices`); the lanes after them are don't-cares.
#[cfg(target_arch = "x86_64")]
struct PackTables {
    doubles: [[i32; 8]; 16],
    indices: [[i32; 8]; 16],
}

#[cfg(target_arch = "x86_64")]
const PACK: PackTables = {
    let mut t = PackTables {
        doubles: [[0; 8]; 16],
        indices: [[0; 8]; 16],
    };
    let mut mask = 0;
    while mask < 16 {
        let (mut lane, mut slot): (i32, usize) = (0, 0);
        while lane < 4 {
            if mask & (1 << lane) != 0 {
                t.doubles[mask][2 * slot] = 2 * lane;
                t.doubles[mask][2 * slot + 1] = 2 * lane + 1;
                t.indices[mask][slot] = lane;
                slot += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    t
};

/// Candidates `0..4 q` of [`distance_pass`] (q = offsets.len() / 4),
/// four at a time with AVX2; returns `(4 q, hits written)`.
///
/// # Safety
///
/// AVX2 is present; every offset in `offsets` is even and below
/// `2 x.len()`; `cut_sq` has one entry per pair and each hit column more
/// rows than there are pairs.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn four_lanes(
    x: &[Vector],
    geo: &Periodic,
    offsets: &[(u32, u32)],
    cut_sq: &[f64],
    hits: &mut HitCols,
) -> (usize, usize) {
    // SAFETY: the caller's
    unsafe {
        if geo.periodic_y {
            four_lanes_in::<true>(x, geo, offsets, cut_sq, hits)
        } else {
            four_lanes_in::<false>(x, geo, offsets, cut_sq, hits)
        }
    }
}

/// [`four_lanes`] with the y image (`PY`, a periodic y) or without: a
/// non-periodic y's image subtracts +0, which leaves every dy as it is
/// (−0 included), so skipping it gives the same bits (≈ 1–2 % of a step of
/// the bench scenes, whose y is bounded by plates; docs/performance.md).
///
/// # Safety
///
/// As [`four_lanes`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn four_lanes_in<const PY: bool>(
    x: &[Vector],
    geo: &Periodic,
    offsets: &[(u32, u32)],
    cut_sq: &[f64],
    hits: &mut HitCols,
) -> (usize, usize) {
    use std::arch::x86_64::*;
    let blocks = offsets.len() / 4;
    let xp = x.as_ptr() as *const f64;
    let [(hx, lx), (hy, ly)] = geo
        .image_axes()
        .map(|(h, l)| (_mm256_set1_pd(h), _mm256_set1_pd(l)));
    let (kp, dxp, dyp, rp) = hits.ptrs();
    // the candidates' indices k0..k0 + 4 (lanes 0..4), advanced by 4 a block
    let mut ks = _mm256_setr_epi32(0, 1, 2, 3, 0, 0, 0, 0);
    let four = _mm256_setr_epi32(4, 4, 4, 4, 0, 0, 0, 0);
    let mut n = 0;
    for b in 0..blocks {
        let k0 = 4 * b;
        // SAFETY: k0 + 3 < offsets.len(); the offsets are below 2 x.len(); the
        // packed stores write 4 rows from n ≤ k0, so below k0 + 4 ≤ the
        // number of pairs < each column's length; the tables have 16 rows
        unsafe {
            // four branch vectors x_i − x_j, each as the scalar pass forms it
            let d = |l: usize| {
                let &(i2, j2) = offsets.get_unchecked(k0 + l);
                _mm_sub_pd(
                    _mm_loadu_pd(xp.add(i2 as usize)),
                    _mm_loadu_pd(xp.add(j2 as usize)),
                )
            };
            // (x0 y0 | x2 y2), (x1 y1 | x3 y3) -> (x0 x1 | x2 x3), (y0 y1 | y2 y3)
            let lo = _mm256_set_m128d(d(2), d(0));
            let hi = _mm256_set_m128d(d(3), d(1));
            let dx = image_four(_mm256_unpacklo_pd(lo, hi), hx, lx);
            let dy = _mm256_unpackhi_pd(lo, hi);
            let dy = if PY { image_four(dy, hy, ly) } else { dy };
            let rsq = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
            // touching: not rsq ≥ cut (NaN counts)
            let cut = _mm256_loadu_pd(cut_sq.as_ptr().add(k0));
            let t = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NGE_UQ>(rsq, cut)) as usize;
            let pd = _mm256_loadu_si256(PACK.doubles.get_unchecked(t).as_ptr() as *const __m256i);
            let pack =
                |v: __m256d| _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), pd));
            _mm256_storeu_pd(dxp.add(n), pack(dx));
            _mm256_storeu_pd(dyp.add(n), pack(dy));
            _mm256_storeu_pd(rp.add(n), pack(rsq));
            let pk = _mm256_loadu_si256(PACK.indices.get_unchecked(t).as_ptr() as *const __m256i);
            _mm_storeu_si128(
                kp.add(n) as *mut __m128i,
                _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(ks, pk)),
            );
            ks = _mm256_add_epi32(ks, four);
            n += TOUCHING[t] as usize;
        }
    }
    (4 * blocks, n)
}

/// The minimum image of one axis on four lanes: d − (L where d > L/2,
/// −L where d < −L/2, +0 elsewhere), with [`MinImage`]'s operations.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn image_four(
    d: std::arch::x86_64::__m256d,
    l_half: std::arch::x86_64::__m256d,
    l: std::arch::x86_64::__m256d,
) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    let neg = _mm256_set1_pd(-0.0);
    let over = _mm256_cmp_pd::<_CMP_GT_OQ>(d, l_half);
    let under = _mm256_cmp_pd::<_CMP_LT_OQ>(d, _mm256_xor_pd(l_half, neg));
    let shift = _mm256_or_pd(
        _mm256_and_pd(over, l),
        _mm256_and_pd(under, _mm256_xor_pd(l, neg)),
    );
    _mm256_sub_pd(d, shift)
}

/// The minimum image of one axis on eight lanes: d − (L where d > L/2,
/// −L where d < −L/2, +0 elsewhere), as [`MinImage`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn image_lanes(
    d: std::arch::x86_64::__m512d,
    h: std::arch::x86_64::__m512d,
    nh: std::arch::x86_64::__m512d,
    l: std::arch::x86_64::__m512d,
    nl: std::arch::x86_64::__m512d,
) -> std::arch::x86_64::__m512d {
    use std::arch::x86_64::*;
    let over = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(d, h);
    let under = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d, nh);
    let shift = _mm512_mask_blend_pd(under, _mm512_maskz_mov_pd(over, l), nl);
    _mm512_sub_pd(d, shift)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vector;
    use crate::rng::SplitMix64;

    /// The hits of [`distance_pass`] over `pairs` with `lanes` candidates
    /// per register (1: the scalar loop alone), the rest in the scalar loop.
    fn hits_with(
        lanes: usize,
        x: &[Vector],
        geo: &Periodic,
        pairs: &[(u32, u32)],
        cut_sq: &[f64],
    ) -> (Vec<u32>, Vec<u64>, Vec<u64>, Vec<u64>) {
        let mut h = HitList::default();
        h.reserve_rows(pairs.len() + 1);
        let mut cols = h.cols();
        let (from, mut m) = match lanes {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the caller checked the instruction set; indices < x.len()
            4 => unsafe { four_lanes(x, geo, &offsets_of(pairs), cut_sq, &mut cols) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above
            8 => unsafe { eight_lanes(x, geo, &offsets_of(pairs), cut_sq, &mut cols) },
            _ => (0, 0),
        };
        let image = MinImage::new(geo);
        for (k, &(i, j)) in pairs.iter().enumerate().skip(from) {
            let (del, rsq) = image.delta_sq(&x[i as usize], &x[j as usize]);
            if rsq < cut_sq[k] || rsq.is_nan() {
                cols.k[m] = k as u32;
                cols.dx[m] = del.x;
                cols.dy[m] = del.y;
                cols.rsq[m] = rsq;
                m += 1;
            }
        }
        let r = cols.rows(m);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        (r.k.to_vec(), bits(r.dx), bits(r.dy), bits(r.rsq))
    }

    /// Random candidates across the periodic seams, some touching, one NaN,
    /// with and without a periodic y.
    fn random_case() -> (Vec<Vector>, Vec<(u32, u32)>, Vec<f64>) {
        let mut rng = SplitMix64::new(3);
        let n = 400;
        let mut x: Vec<Vector> = (0..n)
            .map(|_| vector(rng.range(0.0, 12.0), rng.range(0.0, 9.0)))
            .collect();
        x[17] = vector(f64::NAN, 1.0);
        let pairs: Vec<(u32, u32)> = (0..1203)
            .map(|_| {
                let i = (rng.next_u64() % (n as u64 - 1)) as u32;
                (
                    i,
                    i + 1 + (rng.next_u64() % (n as u64 - 1 - i as u64)) as u32,
                )
            })
            .collect();
        let cut_sq: Vec<f64> = pairs.iter().map(|_| rng.range(1.0, 30.0)).collect();
        (x, pairs, cut_sq)
    }

    /// The `lanes`-wide pass finds the scalar loop's hits, with the same
    /// bits, and the case has hits, misses and the NaN grain's pairs.
    fn lanes_find_the_scalar_hits(lanes: usize) {
        let (x, pairs, cut_sq) = random_case();
        for periodic_y in [false, true] {
            let geo = Periodic {
                lx: 12.0,
                ly: 9.0,
                ylo: 0.0,
                periodic_y,
            };
            let a = hits_with(1, &x, &geo, &pairs, &cut_sq);
            let b = hits_with(lanes, &x, &geo, &pairs, &cut_sq);
            assert!(
                a.0.len() > 100 && a.0.len() < pairs.len() / 2,
                "{} hits",
                a.0.len()
            );
            assert!(a
                .0
                .iter()
                .any(|&k| pairs[k as usize].0 == 17 || pairs[k as usize].1 == 17));
            assert_eq!(a, b, "{lanes} lanes, periodic y {periodic_y}");
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn eight_lanes_find_the_scalar_hits() {
        if !std::is_x86_feature_detected!("avx512f") {
            eprintln!("skipped: no AVX-512 F on this CPU");
            return;
        }
        lanes_find_the_scalar_hits(8);
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn four_lanes_find_the_scalar_hits() {
        if !std::is_x86_feature_detected!("avx2") {
            eprintln!("skipped: no AVX2 on this CPU");
            return;
        }
        lanes_find_the_scalar_hits(4);
    }

    /// The pass as the engine calls it (whichever kernel this CPU runs)
    /// finds the scalar loop's hits.
    #[test]
    fn distance_pass_finds_the_scalar_hits() {
        let (x, pairs, cut_sq) = random_case();
        let geo = Periodic {
            lx: 12.0,
            ly: 9.0,
            ylo: 0.0,
            periodic_y: true,
        };
        let mut h = HitList::default();
        h.reserve_rows(pairs.len() + 1);
        let offsets = offsets_of(&pairs);
        let got = distance_pass(&x, &geo, &offsets, Some(x.len()), &cut_sq, &mut h.cols());
        let cols = h.cols();
        let r = cols.rows(got);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let b = (r.k.to_vec(), bits(r.dx), bits(r.dy), bits(r.rsq));
        assert_eq!(hits_with(1, &x, &geo, &pairs, &cut_sq), b);
    }
}
