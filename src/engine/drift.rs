//! The free grains' pass before the forces (`fix nve/sphere` disc, first
//! half): the half kick, then force and torque are spent and zeroed for the
//! coming evaluation, then the drift, the wrap into the box, the rebuild
//! test's displacement from the build position and the monitor's position
//! test. The largest squared displacement is a max that ignores NaN, the
//! same in any order.
//!
//! Also the pass after the forces without walls: gravity and the final
//! half kick ([`gravity_kick_avx2`]).
//!
//! On x86-64 with AVX2 two grains share each register, with AVX-512 four
//! (a `Vector` is two contiguous f64, so the x, v and f arrays load as they
//! lie), one kernel written over `grain_lanes.rs`' lane types
//! ([`DriftPass::lanes`]); each lane performs the scalar pass's IEEE
//! operations in its order,
//! so the bits are the same (`tests::two_lanes_give_the_scalar_pass_to_the_bit`
//! runs both widths). A block that fails the fast test (a coordinate
//! outside the box or the monitor's bounds, `BoxAxes`) takes the scalar
//! wrap and the scalar escape test. Without walls the finish and the next first half can run as
//! one loop ([`DriftPass::finish_and_run`]).

use super::columns::GrainCols;
#[cfg(target_arch = "x86_64")]
use super::grain_lanes::{GrainLanes, G2, G4};
use super::neighbor::Periodic;
use crate::math::Vector;

/// The half kick of one free grain (fix nve/sphere disc): v += dt/2 f/m,
/// ω += dt/2 τ/(κ r² m).
#[inline(always)]
pub(super) fn half_kick(
    v: &mut Vector,
    w: &mut f64,
    f: &Vector,
    t: f64,
    dtfm: f64,
    dtirotate: f64,
) {
    *v += f * dtfm;
    *w += dtirotate * t;
}

/// The larger displacement (the first unless the second is larger, so a
/// NaN never wins) and either escape flag: two results of the pass joined.
pub(super) fn keep_larger(a: (f64, bool), d: (f64, bool)) -> (f64, bool) {
    (if d.0 > a.0 { d.0 } else { a.0 }, a.1 | d.1)
}

/// The constants of the pass.
#[derive(Debug, Clone, Copy)]
pub(super) struct DriftPass {
    pub geo: Periodic,
    pub dt: f64,
    /// y bounds of the monitor's position test (±∞ if unbounded).
    pub ylo: f64,
    pub yhi: f64,
}

/// One part of the free grains: `x, v, w, f, t` are updated, the per-grain
/// half-kick constants `dtfm, dtir` and the build positions `x0` read; all
/// of one length.
pub(super) struct Part<'a> {
    pub x: &'a mut [Vector],
    pub v: &'a mut [Vector],
    pub w: &'a mut [f64],
    pub f: &'a mut [Vector],
    pub t: &'a mut [f64],
    pub dtfm: &'a [f64],
    pub dtir: &'a [f64],
    pub x0: &'a [Vector],
}

impl<'a> Part<'a> {
    /// The pass's columns of the grains `cols`.
    pub fn of(cols: GrainCols<'a>) -> Self {
        Part {
            x: cols.x,
            v: cols.v,
            w: cols.omega,
            f: cols.f,
            t: cols.torque,
            dtfm: cols.dtfm,
            dtir: cols.dtir,
            x0: cols.x0,
        }
    }

    /// Grains `..k` and the rest.
    #[cfg(target_arch = "x86_64")]
    fn split_at(self, k: usize) -> (Part<'a>, Part<'a>) {
        let (x, xb) = self.x.split_at_mut(k);
        let (v, vb) = self.v.split_at_mut(k);
        let (w, wb) = self.w.split_at_mut(k);
        let (f, fb) = self.f.split_at_mut(k);
        let (t, tb) = self.t.split_at_mut(k);
        let (dtfm, db) = self.dtfm.split_at(k);
        let (dtir, ib) = self.dtir.split_at(k);
        let (x0, x0b) = self.x0.split_at(k);
        let rest = Part {
            x: xb,
            v: vb,
            w: wb,
            f: fb,
            t: tb,
            dtfm: db,
            dtir: ib,
            x0: x0b,
        };
        (
            Part {
                x,
                v,
                w,
                f,
                t,
                dtfm,
                dtir,
                x0,
            },
            rest,
        )
    }

    /// The number of grains; panics unless every column has it (the
    /// vector passes read them unchecked).
    fn len(&self) -> usize {
        let n = self.x.len();
        assert!(
            [self.v.len(), self.w.len(), self.f.len(), self.t.len()]
                .iter()
                .chain(&[self.dtfm.len(), self.dtir.len(), self.x0.len()])
                .all(|&l| l == n),
            "integration part of unequal lengths"
        );
        n
    }
}

/// What the fused finish ([`DriftPass::finish_and_run`]) adds: gravity
/// and the grains' masses.
#[derive(Debug, Clone, Copy)]
pub(super) struct Fin<'a> {
    pub gravity: Option<f64>,
    pub mass: &'a [f64],
}

impl Fin<'_> {
    /// No finish (the pass alone).
    #[cfg(target_arch = "x86_64")]
    const NONE: Fin<'static> = Fin {
        gravity: None,
        mass: &[],
    };
}

/// The box as the vector passes test it, per axis (x, y). The fast test:
/// a block whose coordinates all lie in [`lo`, `hi`) needs neither the wrap
/// (`Periodic::wrap` keeps x in [0, lx) and a periodic y in [ylo, ylo +
/// ly)) nor the monitor's escape test (a non-periodic y within the
/// monitor's bounds, every coordinate finite and small enough that no
/// x + y overflows); any other block takes the scalar wrap and the scalar
/// escape test, grain by grain. The minimum image (`MinImage`) shifts by
/// `len` beyond `half` (a non-periodic y never: half length +∞).
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
struct BoxAxes {
    lo: [f64; 2],
    hi: [f64; 2],
    half: [f64; 2],
    len: [f64; 2],
}

/// The largest of the lanes' displacements (`>`: a NaN never wins), from 0.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn largest(lanes: &[f64]) -> f64 {
    lanes
        .iter()
        .fold(0.0, |m: f64, &d| if d > m { d } else { m })
}

// the two-lane loads read a slice of vectors as contiguous f64
const _: () = assert!(std::mem::size_of::<Vector>() == 16);

impl DriftPass {
    /// The monitor's per-step test: a position that is not finite or
    /// outside a bounded box.
    #[inline(always)]
    pub fn escaped(&self, x: &Vector) -> bool {
        !(x.x + x.y).is_finite() | !(x.y >= self.ylo && x.y <= self.yhi)
    }

    /// The pass over `p`: returns the largest squared displacement from the
    /// build positions and whether a grain escaped.
    pub fn run(&self, p: Part) -> (f64, bool) {
        self.run_as::<true>(p)
    }

    /// The same pass for grains that translate only (a plate's, every axis
    /// under `fix nve`): ω is neither read nor kicked, the torque is zeroed.
    pub fn translate(&self, p: Part) -> (f64, bool) {
        self.run_as::<false>(p)
    }

    /// The box's axes as the vector passes test them.
    #[cfg(target_arch = "x86_64")]
    fn box_axes(&self) -> BoxAxes {
        let geo = self.geo;
        let (ylo, yhi, hy, ly) = if geo.periodic_y {
            (geo.ylo, geo.ylo + geo.ly, 0.5 * geo.ly, geo.ly)
        } else {
            (self.ylo, self.yhi, f64::INFINITY, 0.0)
        };
        // a coordinate within ±2^1022 (just below): no x + y of two overflows
        const SMALL: f64 = f64::MAX / 4.0;
        let (lo, hi) = ([0.0, ylo], [0.0 + geo.lx, yhi]);
        let small = lo.iter().chain(&hi).all(|c| c.abs() <= SMALL);
        BoxAxes {
            // a box too large for that: every block takes the scalar tests
            lo: if small { lo } else { [f64::INFINITY; 2] },
            hi,
            half: [0.5 * geo.lx, hy],
            len: [geo.lx, ly],
        }
    }

    /// The pass, with the rotation's half kick if `ROT`.
    fn run_as<const ROT: bool>(&self, p: Part) -> (f64, bool) {
        // the columns' lengths, checked
        p.len();
        #[cfg(target_arch = "x86_64")]
        if super::vector_kernels(super::Simd::Avx512f) {
            // SAFETY: AVX-512F is present and the lengths are equal (asserted)
            return unsafe { self.run_avx512::<ROT, false>(p, Fin::NONE) };
        }
        #[cfg(target_arch = "x86_64")]
        if super::vector_kernels(super::Simd::Avx2) {
            // SAFETY: AVX2 is present and the lengths are equal (asserted)
            return unsafe { self.run_avx2::<ROT, false>(p, Fin::NONE) };
        }
        self.scalar::<ROT>(p, 0, (0.0, false))
    }

    /// The finish of the last force evaluation without walls (gravity with
    /// `fin`, the final half kick) and then the pass, of free grains `p`
    /// of an even count, in one AVX2 loop; `None` (nothing done) without
    /// AVX2. The same operations in the same order as `Finish::apply`
    /// followed by [`DriftPass::run`] (the finish's force is the one this
    /// pass kicks with and then zeroes).
    pub fn finish_and_run(&self, fin: Fin, p: Part) -> Option<(f64, bool)> {
        let n = p.len();
        assert!(
            n.is_multiple_of(2) && fin.mass.len() == n,
            "fused finish of an odd part or other masses"
        );
        #[cfg(target_arch = "x86_64")]
        if super::vector_kernels(super::Simd::Avx512f) {
            // SAFETY: AVX-512F is present and the lengths are equal (asserted)
            return Some(unsafe { self.run_avx512::<true, true>(p, fin) });
        }
        #[cfg(target_arch = "x86_64")]
        if super::vector_kernels(super::Simd::Avx2) {
            // SAFETY: AVX2 is present and the lengths are equal (asserted)
            return Some(unsafe { self.run_avx2::<true, true>(p, fin) });
        }
        None
    }

    /// Grains `from..` of `p`, continuing `(moved, bad)`.
    fn scalar<const ROT: bool>(
        &self,
        p: Part,
        from: usize,
        (mut moved, mut bad): (f64, bool),
    ) -> (f64, bool) {
        let (geo, dt) = (self.geo, self.dt);
        let Part {
            x,
            v,
            w,
            f,
            t,
            dtfm,
            dtir,
            x0,
        } = p;
        for ((((x, v), w), (f, t)), ((&dtfm, &dtir), x0)) in x[from..]
            .iter_mut()
            .zip(&mut v[from..])
            .zip(&mut w[from..])
            .zip(f[from..].iter_mut().zip(&mut t[from..]))
            .zip(dtfm[from..].iter().zip(&dtir[from..]).zip(&x0[from..]))
        {
            if ROT {
                half_kick(v, w, f, *t, dtfm, dtir);
            } else {
                *v += *f * dtfm;
            }
            *f = Vector::zeros();
            *t = 0.0;
            *x += *v * dt;
            geo.wrap(x);
            let d = geo.delta(x, x0).norm_squared();
            moved = if d > moved { d } else { moved };
            bad |= self.escaped(x);
        }
        (moved, bad)
    }

    /// Two grains per AVX2 register ([`DriftPass::lanes`]), the odd one
    /// scalar.
    ///
    /// # Safety
    ///
    /// AVX2 is present; all slices of `p` (and `fin`'s masses, with `FIN`)
    /// have one length.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2<const ROT: bool, const FIN: bool>(&self, p: Part, fin: Fin) -> (f64, bool) {
        let mut p = p;
        // SAFETY: the caller's
        let (done, moved) = unsafe { self.lanes::<G2, ROT, FIN>(&mut p, fin) };
        self.scalar::<ROT>(p, done, moved)
    }

    /// Four grains per AVX-512 register ([`DriftPass::lanes`]), the grains
    /// after the last four on the AVX2 pass.
    ///
    /// # Safety
    ///
    /// AVX-512F is present; as [`DriftPass::run_avx2`].
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f")]
    unsafe fn run_avx512<const ROT: bool, const FIN: bool>(
        &self,
        p: Part,
        fin: Fin,
    ) -> (f64, bool) {
        let mut p = p;
        // SAFETY: the caller's
        let (done, moved) = unsafe { self.lanes::<G4, ROT, FIN>(&mut p, fin) };
        let (_, tail) = p.split_at(done);
        let fin_tail = match FIN {
            true => Fin {
                mass: &fin.mass[done..],
                ..fin
            },
            false => fin,
        };
        // SAFETY: AVX2 is present (AVX-512F implies it); the tail's lengths
        // are equal, and even with `FIN`
        keep_larger(moved, unsafe { self.run_avx2::<ROT, FIN>(tail, fin_tail) })
    }

    /// The pass over the first `W::G · ⌊n / W::G⌋` grains of `p`, `W::G`
    /// grains a register; returns their number and their largest squared
    /// displacement and escape flag. With `FIN`, each block first ends the
    /// last force evaluation as the finish does (gravity on f.y with
    /// `fin`'s masses, the final half kick; gather.rs `Finish::apply`),
    /// then takes this pass, all in registers.
    ///
    /// # Safety
    ///
    /// The CPU has `W`'s instruction set; all slices of `p` (and `fin`'s
    /// masses, with `FIN`) have one length.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn lanes<W: GrainLanes, const ROT: bool, const FIN: bool>(
        &self,
        p: &mut Part,
        fin: Fin,
    ) -> (usize, (f64, bool)) {
        let n = p.x.len();
        let g = W::G;
        let massp = fin.mass.as_ptr();
        let geo = self.geo;
        let (xp, vp, fp) = (
            p.x.as_mut_ptr() as *mut f64,
            p.v.as_mut_ptr() as *mut f64,
            p.f.as_mut_ptr() as *mut f64,
        );
        let x0p = p.x0.as_ptr() as *const f64;
        let (wp, tp) = (p.w.as_mut_ptr(), p.t.as_mut_ptr());
        let (dtfmp, dtirp) = (p.dtfm.as_ptr(), p.dtir.as_ptr());
        let bx = self.box_axes();
        // SAFETY (every block below): the caller's; grains g·b..g·b + g < n
        // of every slice (equal lengths)
        unsafe {
            let neg_g = W::splat(-fin.gravity.unwrap_or(0.0));
            let dt = W::splat(self.dt);
            let (lo, hi) = (W::axes(bx.lo), W::axes(bx.hi));
            let (half, len) = (W::axes(bx.half), W::axes(bx.len));
            let (nhalf, nlen) = (W::axes(bx.half.map(|h| -h)), W::axes(bx.len.map(|l| -l)));
            let zero = W::zero();
            let mut moved = zero;
            let mut bad = false;
            // block b's half kick, zeroing and drift; its new positions and
            // whether they pass the fast test (`BoxAxes`)
            // (macros, not closures: a closure is a function of its own,
            // without the kernel's instruction set, and its lane operations
            // would not inline)
            macro_rules! kick_drift {
                ($b:expr) => {{
                    let (o, s) = (2 * g * $b, g * $b);
                    let d = W::spread(dtfmp.add(s));
                    let mut f = W::load(fp.add(o));
                    let mut v = W::load(vp.add(o));
                    let mut w = W::load_half(wp.add(s));
                    let t = W::load_half(tp.add(s));
                    let dtir = W::load_half(dtirp.add(s));
                    if FIN {
                        // the finish: y lanes only (adding +0 to an x of −0
                        // would change it); f is zeroed below, so not stored
                        if fin.gravity.is_some() {
                            f = f.y_from(f.add(W::spread(massp.add(s)).mul(neg_g)));
                        }
                        v = v.add(f.mul(d));
                        w = W::half_kick(w, dtir, t);
                    }
                    v = v.add(f.mul(d));
                    v.store(vp.add(o));
                    if ROT {
                        w = W::half_kick(w, dtir, t);
                    }
                    if ROT || FIN {
                        W::store_half(w, wp.add(s));
                    }
                    zero.store(fp.add(o));
                    W::store_half_zero(tp.add(s));
                    let x = W::load(xp.add(o)).add(v.mul(dt));
                    x.store(xp.add(o));
                    (x, x.within(lo, hi))
                }};
            }
            // block b's displacement since the build, from its (wrapped)
            // positions `x`
            macro_rules! moved_bad {
                ($b:expr, $x:expr) => {{
                    let x: W = $x;
                    let d = x.sub(W::load(x0p.add(2 * g * $b)));
                    let d = d.sub(d.image_shift(half, nhalf, len, nlen));
                    // rsq where rsq > moved, else moved (a NaN rsq keeps
                    // moved): what `maxpd` returns, one operation on the chain
                    // from block to block instead of a comparison and a blend
                    moved = d.mul(d).grain_sum().max(moved);
                }};
            }
            // the wrap of a grain outside the box is a call, which would
            // make every register of the loop around it a spill (`moved`
            // among them, a chain through memory from block to block: a
            // quarter of this pass's samples on the Couette cell,
            // docs/performance.md, "The drift's registers"): the blocks
            // run in an inner loop without it, which leaves to wrap a
            // block outside
            let (nb, mut b) = (n / g, 0);
            while b < nb {
                while b < nb {
                    let (x, inside) = kick_drift!(b);
                    if !inside {
                        break;
                    }
                    moved_bad!(b, x);
                    b += 1;
                }
                if b < nb {
                    let o = 2 * g * b;
                    for k in 0..g {
                        let x = &mut *(xp.add(o + 2 * k) as *mut Vector);
                        geo.wrap(x);
                        bad |= self.escaped(x);
                    }
                    moved_bad!(b, W::load(xp.add(o)));
                    b += 1;
                }
            }
            (g * nb, (largest(&moved.lanes()[..2 * g]), bad))
        }
    }
}

/// The free grains' end of a force evaluation without walls, two grains
/// per AVX2 register: gravity (`f.y += m·(−g)`, x untouched), then the
/// final half kick, the scalar `Finish`'s operations (gather.rs) in
/// its order; returns the number of grains done (the odd one is left to
/// the scalar loop).
///
/// # Safety
///
/// AVX2 is present; the columns it reads and writes (mass, dtfm, dtir,
/// f, torque, v, omega) have one length.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn gravity_kick_avx2(gravity: Option<f64>, cols: GrainCols) -> usize {
    use std::arch::x86_64::*;
    let (mass, dtfm, dtir) = (cols.mass, cols.dtfm, cols.dtir);
    let (f, t, v, w) = (cols.f, cols.torque, cols.v, cols.omega);
    let n = f.len();
    let (fp, vp) = (f.as_mut_ptr() as *mut f64, v.as_mut_ptr() as *mut f64);
    let (tp, wp) = (t.as_ptr(), w.as_mut_ptr());
    let neg_g = _mm256_set1_pd(-gravity.unwrap_or(0.0));
    for b in 0..n / 2 {
        let (o, s) = (4 * b, 2 * b);
        // SAFETY: grains 2b, 2b + 1 < n of every slice (equal lengths)
        unsafe {
            let mut f4 = _mm256_loadu_pd(fp.add(o));
            if gravity.is_some() {
                let g = _mm256_add_pd(f4, _mm256_mul_pd(G2::spread(mass.as_ptr().add(s)).0, neg_g));
                // y lanes only: adding +0 to an x of −0 would change it
                f4 = _mm256_blend_pd::<0b1010>(f4, g);
                _mm256_storeu_pd(fp.add(o), f4);
            }
            let v4 = _mm256_add_pd(
                _mm256_loadu_pd(vp.add(o)),
                _mm256_mul_pd(f4, G2::spread(dtfm.as_ptr().add(s)).0),
            );
            _mm256_storeu_pd(vp.add(o), v4);
            let w2 = _mm_add_pd(
                _mm_loadu_pd(wp.add(s)),
                _mm_mul_pd(_mm_loadu_pd(dtir.as_ptr().add(s)), _mm_loadu_pd(tp.add(s))),
            );
            _mm_storeu_pd(wp.add(s), w2);
        }
    }
    n / 2 * 2
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vector;
    use crate::rng::SplitMix64;

    /// The tests' pass: a box of width `lx` and height 10 from y = 0,
    /// dt = 10⁻³, the monitor's bounds of y `(ylo, yhi)`.
    #[cfg(target_arch = "x86_64")]
    fn drift_pass(lx: f64, periodic_y: bool, (ylo, yhi): (f64, f64)) -> DriftPass {
        DriftPass {
            geo: Periodic {
                lx,
                ly: 10.0,
                ylo: 0.0,
                periodic_y,
            },
            dt: 1e-3,
            ylo,
            yhi,
        }
    }

    /// The columns of the grains a pass moves.
    #[cfg(target_arch = "x86_64")]
    #[derive(Clone)]
    struct Cols {
        x: Vec<Vector>,
        v: Vec<Vector>,
        w: Vec<f64>,
        f: Vec<Vector>,
        t: Vec<f64>,
    }

    /// The pass of `k` over `c` on `lanes` lanes (0: the scalar pass; 2:
    /// AVX2; else AVX-512), with the rotation or not: its result and the
    /// columns after it. The caller has checked that the CPU has the pass.
    #[cfg(target_arch = "x86_64")]
    fn pass(
        k: &DriftPass,
        lanes: usize,
        rot: bool,
        mut c: Cols,
        dtfm: &[f64],
        dtir: &[f64],
        x0: &[Vector],
    ) -> ((f64, bool), Cols) {
        let (x, v, w, f, t) = (&mut c.x, &mut c.v, &mut c.w, &mut c.f, &mut c.t);
        let part = Part {
            x,
            v,
            w,
            f,
            t,
            dtfm,
            dtir,
            x0,
        };
        // SAFETY (the vector passes): the caller's
        let r = match (lanes, rot) {
            (0, true) => k.scalar::<true>(part, 0, (0.0, false)),
            (0, false) => k.scalar::<false>(part, 0, (0.0, false)),
            (2, true) => unsafe { k.run_avx2::<true, false>(part, Fin::NONE) },
            (2, false) => unsafe { k.run_avx2::<false, false>(part, Fin::NONE) },
            (_, true) => unsafe { k.run_avx512::<true, false>(part, Fin::NONE) },
            (_, false) => unsafe { k.run_avx512::<false, false>(part, Fin::NONE) },
        };
        (r, c)
    }

    /// The vector passes' escape flag (the fast test of `BoxAxes`, then the
    /// scalar test for a block that fails it) is the scalar test's for one
    /// odd grain anywhere among quiet ones: below or above the bounds, NaN
    /// or infinite in x or y, huge but finite (x + y near overflow), and in
    /// a box too large for the fast test, within its bounds with an x + y
    /// that overflows.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_vector_passes_find_the_escapes_the_scalar_test_finds() {
        if !is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this CPU: the vector passes never run here");
            return;
        }
        let lx = 20.0;
        let odd = [
            None,
            Some(vector(3.0, -20.5)),
            Some(vector(3.0, 30.5)),
            Some(vector(3.0, -20.0)),
            Some(vector(f64::NAN, 1.0)),
            Some(vector(3.0, f64::NAN)),
            Some(vector(3.0, f64::INFINITY)),
            Some(vector(f64::NEG_INFINITY, 1.0)),
            Some(vector(3.0, f64::MAX)),
            Some(vector(3.0, -f64::MAX)),
            Some(vector(19.0, 1.7e308)),
            // finite, within a huge box's bounds, and x + y overflows
            Some(vector(1.6e308, 1.6e308)),
        ];
        // the last box is too large for the fast test (`BoxAxes`)
        let boxes = [
            (lx, f64::NEG_INFINITY, f64::INFINITY),
            (lx, -20.0, 30.0),
            (1.7e308, -1.7e308, 1.7e308),
        ];
        let mut found = 0;
        for n in [7, 21] {
            for at in [0, 3, n - 1] {
                for &grain in &odd {
                    for &(lx, ylo, yhi) in &boxes {
                        let k = drift_pass(lx, false, (ylo, yhi));
                        let mut x: Vec<Vector> =
                            (0..n).map(|g| vector(0.5 + g as f64 * 0.9, 1.0)).collect();
                        if let Some(o) = grain {
                            x[at] = o;
                        }
                        let cols = Cols {
                            x: x.clone(),
                            v: vec![Vector::zeros(); n],
                            w: vec![0.0; n],
                            f: vec![Vector::zeros(); n],
                            t: vec![0.0; n],
                        };
                        let (dtfm, dtir) = (vec![1e-4; n], vec![1e-3; n]);
                        let run =
                            |lanes| pass(&k, lanes, true, cols.clone(), &dtfm, &dtir, &x).0 .1;
                        let scalar = run(0);
                        found += usize::from(scalar);
                        let mut paths = vec![2];
                        if is_x86_feature_detected!("avx512f") {
                            paths.push(4);
                        }
                        for lanes in paths {
                            assert_eq!(
                                run(lanes),
                                scalar,
                                "{lanes} lanes, {n} grains, {grain:?} at {at}, y in {ylo}..{yhi}"
                            );
                        }
                    }
                }
            }
        }
        // the cases are not all of one kind
        assert!(
            found > 20 && found < 6 * odd.len() * boxes.len(),
            "{found} escapes"
        );
    }

    /// Random grains, some about to leave the box on either side or far
    /// outside it, one NaN: positions, velocities, spins, the displacement
    /// and the escape flag agree with the scalar pass to the bit, and so do
    /// those of the finish fused with the pass with the scalar finish and
    /// then the pass.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn two_lanes_give_the_scalar_pass_to_the_bit() {
        #[cfg(target_arch = "x86_64")]
        if !is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this CPU: the two-lane pass never runs here");
            return;
        }
        let mut rng = SplitMix64::new(5);
        let n = 301;
        let lx = 20.0;
        let x: Vec<Vector> = (0..n)
            .map(|k| match k % 50 {
                7 => vector(-1e-17, 3.0),
                8 => vector(lx - 1e-15, 3.0),
                9 => vector(3.0 * lx + 0.5, 3.0),
                10 => vector(f64::NAN, 1.0),
                11 => vector(2.0, -40.0),
                _ => vector(rng.range(-0.5, lx + 0.5), rng.range(-1.0, 11.0)),
            })
            .collect();
        let x0: Vec<Vector> = x
            .iter()
            .map(|x| x + vector(rng.range(-0.2, 0.2), rng.range(-0.2, 0.2)))
            .collect();
        let v: Vec<Vector> = (0..n)
            .map(|_| vector(rng.range(-9.0, 9.0), rng.range(-9.0, 9.0)))
            .collect();
        let f: Vec<Vector> = (0..n)
            .map(|_| vector(rng.range(-1e3, 1e3), rng.range(-1e3, 1e3)))
            .collect();
        let w: Vec<f64> = (0..n).map(|_| rng.range(-30.0, 30.0)).collect();
        let t: Vec<f64> = (0..n).map(|_| rng.range(-50.0, 50.0)).collect();
        let dtfm: Vec<f64> = (0..n).map(|_| rng.range(1e-5, 1e-4)).collect();
        let dtir: Vec<f64> = (0..n).map(|_| rng.range(1e-4, 1e-3)).collect();
        let mass: Vec<f64> = (0..n).map(|_| rng.range(0.5, 2.0)).collect();
        for periodic_y in [false, true] {
            for (ylo, yhi) in [(f64::NEG_INFINITY, f64::INFINITY), (-20.0, 30.0)] {
                let k = drift_pass(lx, periodic_y, (ylo, yhi));
                // the scalar pass and each vector pass this CPU has
                let mut paths = vec![0, 2];
                if is_x86_feature_detected!("avx512f") {
                    paths.push(4);
                }
                for (rot, lanes) in [true, false]
                    .into_iter()
                    .flat_map(|r| paths[1..].iter().map(move |&l| (r, l)))
                {
                    let run = |lanes: usize| {
                        let cols = Cols {
                            x: x.clone(),
                            v: v.clone(),
                            w: w.clone(),
                            f: f.clone(),
                            t: t.clone(),
                        };
                        let (r, c) = pass(&k, lanes, rot, cols, &dtfm, &dtir, &x0);
                        (r, c.x, c.v, c.w, c.f, c.t)
                    };
                    let (a, b) = (run(0), run(lanes));
                    let bits = |v: &[Vector]| -> Vec<(u64, u64)> {
                        v.iter().map(|v| (v.x.to_bits(), v.y.to_bits())).collect()
                    };
                    assert_eq!(a.0 .0.to_bits(), b.0 .0.to_bits(), "moved");
                    assert_eq!(a.0 .1, b.0 .1, "escaped");
                    // the NaN grain leaves the rest alone
                    let finite = |v: &[Vector]| {
                        bits(v)
                            .into_iter()
                            .enumerate()
                            .filter(|(k, _)| k % 50 != 10)
                            .collect::<Vec<_>>()
                    };
                    assert_eq!(finite(&a.1), finite(&b.1), "positions");
                    assert_eq!(bits(&a.2), bits(&b.2), "velocities");
                    let sb = |s: &[f64]| s.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(sb(&a.3), sb(&b.3), "spins");
                    assert_eq!(bits(&a.4), bits(&b.4));
                    assert_eq!(sb(&a.5), sb(&b.5));
                    assert!(a.0 .1, "the NaN and the far grain escape");
                    // without the rotation the spins are untouched
                    assert_eq!(rot, sb(&a.3) != sb(&w), "spins kicked iff rot");
                }
                // the finish fused with the pass (an even count of grains)
                // against the scalar finish and then the scalar pass
                let m = n - 1;
                for (gravity, lanes) in [None, Some(9.81)]
                    .into_iter()
                    .flat_map(|g| paths[1..].iter().map(move |&l| (g, l)))
                {
                    let run = |fused: bool| {
                        let (mut x, mut v, mut w, mut f, mut t) = (
                            x[..m].to_vec(),
                            v[..m].to_vec(),
                            w[..m].to_vec(),
                            f[..m].to_vec(),
                            t[..m].to_vec(),
                        );
                        if !fused {
                            for l in 0..m {
                                if let Some(g) = gravity {
                                    f[l].y += mass[l] * -g;
                                }
                                half_kick(&mut v[l], &mut w[l], &f[l], t[l], dtfm[l], dtir[l]);
                            }
                        }
                        let part = Part {
                            x: &mut x,
                            v: &mut v,
                            w: &mut w,
                            f: &mut f,
                            t: &mut t,
                            dtfm: &dtfm[..m],
                            dtir: &dtir[..m],
                            x0: &x0[..m],
                        };
                        let r = if fused {
                            let fin = Fin {
                                gravity,
                                mass: &mass[..m],
                            };
                            // SAFETY: the CPU has the pass (above)
                            unsafe {
                                match lanes {
                                    2 => k.run_avx2::<true, true>(part, fin),
                                    _ => k.run_avx512::<true, true>(part, fin),
                                }
                            }
                        } else {
                            k.scalar::<true>(part, 0, (0.0, false))
                        };
                        (r, x, v, w, f, t)
                    };
                    let (a, b) = (run(false), run(true));
                    let bits = |v: &[Vector]| -> Vec<(u64, u64)> {
                        v.iter()
                            .enumerate()
                            .filter(|(k, _)| k % 50 != 10)
                            .map(|(_, v)| (v.x.to_bits(), v.y.to_bits()))
                            .collect()
                    };
                    let sb = |s: &[f64]| s.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(a.0 .0.to_bits(), b.0 .0.to_bits(), "fused: moved");
                    assert_eq!(a.0 .1, b.0 .1, "fused: escaped");
                    assert_eq!(bits(&a.1), bits(&b.1), "fused: positions");
                    assert_eq!(bits(&a.2), bits(&b.2), "fused: velocities");
                    assert_eq!(sb(&a.3), sb(&b.3), "fused: spins");
                    assert_eq!(bits(&a.4), bits(&b.4), "fused: forces");
                    assert_eq!(sb(&a.5), sb(&b.5), "fused: torques");
                }
            }
        }
    }

    #[test]
    fn two_lane_gravity_and_kick_are_the_scalar_ones_to_the_bit() {
        #[cfg(target_arch = "x86_64")]
        {
            if !is_x86_feature_detected!("avx2") {
                return;
            }
            let mut rng = SplitMix64::new(9);
            let n = 37;
            let r = |rng: &mut SplitMix64, a: f64| rng.range(-a, a);
            let mass: Vec<f64> = (0..n).map(|_| rng.range(0.5, 2.0)).collect();
            let dtfm: Vec<f64> = (0..n).map(|_| rng.range(1e-5, 1e-4)).collect();
            let dtir: Vec<f64> = (0..n).map(|_| rng.range(1e-4, 1e-3)).collect();
            let mut f: Vec<Vector> = (0..n)
                .map(|_| vector(r(&mut rng, 1e3), r(&mut rng, 1e3)))
                .collect();
            f[3].x = -0.0;
            let t: Vec<f64> = (0..n).map(|_| r(&mut rng, 50.0)).collect();
            let v: Vec<Vector> = (0..n)
                .map(|_| vector(r(&mut rng, 9.0), r(&mut rng, 9.0)))
                .collect();
            let w: Vec<f64> = (0..n).map(|_| r(&mut rng, 30.0)).collect();
            for gravity in [None, Some(1.0), Some(9.81)] {
                let (mut fs, mut vs, mut ws) = (f.clone(), v.clone(), w.clone());
                for i in 0..n {
                    if let Some(g) = gravity {
                        fs[i].y += mass[i] * -g;
                    }
                    crate::engine::drift::half_kick(
                        &mut vs[i], &mut ws[i], &fs[i], t[i], dtfm[i], dtir[i],
                    );
                }
                let (mut fv, mut vv, mut wv, mut tv) = (f.clone(), v.clone(), w.clone(), t.clone());
                let (mut x, x0) = (vec![Vector::zeros(); n], vec![Vector::zeros(); n]);
                let cols = GrainCols {
                    lo: 0,
                    x: &mut x,
                    v: &mut vv,
                    omega: &mut wv,
                    f: &mut fv,
                    torque: &mut tv,
                    radius: &mass,
                    mass: &mass,
                    dtfm: &dtfm,
                    dtir: &dtir,
                    x0: &x0,
                    wall: &mut [],
                };
                let done = unsafe { gravity_kick_avx2(gravity, cols) };
                assert_eq!(done, n - 1);
                let bits = |v: &[Vector]| -> Vec<(u64, u64)> {
                    v[..done]
                        .iter()
                        .map(|v| (v.x.to_bits(), v.y.to_bits()))
                        .collect()
                };
                assert_eq!(bits(&fs), bits(&fv), "forces, gravity {gravity:?}");
                assert_eq!(bits(&vs), bits(&vv), "velocities");
                let sb = |s: &[f64]| s[..done].iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(sb(&ws), sb(&wv), "spins");
            }
        }
    }
}
