//! Small numerical kernels: tridiagonal solve, Brent root and minimum, Sturm
//! bisection for the largest eigenvalue of a symmetric tridiagonal matrix, a
//! seeded Gaussian RNG, linear interpolation.

use super::error::{TheoryError, TheoryResult};

/// Solve a tridiagonal system (Thomas algorithm, no pivoting) in place.
///
/// `sub[i]` multiplies `x[i-1]` in row `i` (`sub[0]` unused), `diag[i]` multiplies
/// `x[i]`, `sup[i]` multiplies `x[i+1]` (`sup[n-1]` unused). `rhs` is overwritten
/// by the solution; `work` must have length `n` (scratch).
pub fn solve_tridiagonal(
    sub: &[f64],
    diag: &[f64],
    sup: &[f64],
    rhs: &mut [f64],
    work: &mut [f64],
) -> TheoryResult<()> {
    let n = diag.len();
    debug_assert!(sub.len() == n && sup.len() == n && rhs.len() == n && work.len() == n);
    if n == 0 {
        return Ok(());
    }
    let scale = diag
        .iter()
        .fold(0.0_f64, |m, d| m.max(d.abs()))
        .max(f64::MIN_POSITIVE);
    let tiny = scale * 1e-300_f64.max(f64::EPSILON * 1e-6);
    let mut piv = diag[0];
    if piv.abs() <= tiny || !piv.is_finite() {
        return Err(TheoryError::Singular("tridiagonal solve"));
    }
    rhs[0] /= piv;
    for i in 1..n {
        work[i] = sup[i - 1] / piv;
        piv = diag[i] - sub[i] * work[i];
        if piv.abs() <= tiny || !piv.is_finite() {
            return Err(TheoryError::Singular("tridiagonal solve"));
        }
        rhs[i] = (rhs[i] - sub[i] * rhs[i - 1]) / piv;
    }
    for i in (0..n - 1).rev() {
        rhs[i] -= work[i + 1] * rhs[i + 1];
    }
    Ok(())
}

/// Brent's root finder (zeroin) on a bracketing interval `[a, b]`, `f(a) f(b) ≤ 0`.
pub fn brent_root<F: FnMut(f64) -> f64>(
    mut f: F,
    mut a: f64,
    mut b: f64,
    xtol: f64,
    max_iter: usize,
) -> TheoryResult<f64> {
    let mut fa = f(a);
    let mut fb = f(b);
    if !fa.is_finite() || !fb.is_finite() {
        return Err(TheoryError::NonFinite("brent_root endpoint"));
    }
    if fa == 0.0 {
        return Ok(a);
    }
    if fb == 0.0 {
        return Ok(b);
    }
    if fa.signum() == fb.signum() {
        return Err(TheoryError::NoBracket("root (same sign at both ends)"));
    }
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..max_iter {
        if fb.signum() == fc.signum() {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol = 2.0 * f64::EPSILON * b.abs() + 0.5 * xtol;
        let m = 0.5 * (c - b);
        if m.abs() <= tol || fb == 0.0 {
            return Ok(b);
        }
        if e.abs() >= tol && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut p, mut q);
            if a == c {
                p = 2.0 * m * s;
                q = 1.0 - s;
            } else {
                let qq = fa / fc;
                let r = fb / fc;
                p = s * (2.0 * m * qq * (qq - r) - (b - a) * (r - 1.0));
                q = (qq - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if p > 0.0 {
                q = -q;
            } else {
                p = -p;
            }
            if 2.0 * p < (3.0 * m * q - (tol * q).abs()).min((e * q).abs()) {
                e = d;
                d = p / q;
            } else {
                d = m;
                e = m;
            }
        } else {
            d = m;
            e = m;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol { d } else { tol.copysign(m) };
        fb = f(b);
        if !fb.is_finite() {
            return Err(TheoryError::NonFinite("brent_root iterate"));
        }
    }
    Err(TheoryError::NoConvergence {
        what: "brent_root",
        iterations: max_iter,
        residual: fb.abs(),
    })
}

/// Brent's minimizer on `[a, b]` (golden section + parabolic steps); returns `(x, f(x))`.
pub fn brent_min<F: FnMut(f64) -> f64>(
    mut f: F,
    a: f64,
    b: f64,
    xtol: f64,
    max_iter: usize,
) -> TheoryResult<(f64, f64)> {
    const CG: f64 = 0.381_966_011_250_105_1;
    let (mut a, mut b) = if a < b { (a, b) } else { (b, a) };
    let mut x = a + CG * (b - a);
    let (mut w, mut v) = (x, x);
    let mut fx = f(x);
    if !fx.is_finite() {
        return Err(TheoryError::NonFinite("brent_min"));
    }
    let (mut fw, mut fv) = (fx, fx);
    let (mut d, mut e) = (0.0_f64, 0.0_f64);
    for _ in 0..max_iter {
        let xm = 0.5 * (a + b);
        let tol1 = 1e-12 * x.abs() + xtol / 3.0;
        let tol2 = 2.0 * tol1;
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            return Ok((x, fx));
        }
        let mut golden = true;
        if e.abs() > tol1 {
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            let etemp = e;
            e = d;
            if p.abs() < (0.5 * q * etemp).abs() && p > q * (a - x) && p < q * (b - x) {
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = tol1.copysign(xm - x);
                }
                golden = false;
            }
        }
        if golden {
            e = if x >= xm { a - x } else { b - x };
            d = CG * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = f(u);
        if !fu.is_finite() {
            return Err(TheoryError::NonFinite("brent_min"));
        }
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            v = w;
            fv = fw;
            w = x;
            fw = fx;
            x = u;
            fx = fu;
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                v = w;
                fv = fw;
                w = u;
                fw = fu;
            } else if fu <= fv || v == x || v == w {
                v = u;
                fv = fu;
            }
        }
    }
    Err(TheoryError::NoConvergence {
        what: "brent_min",
        iterations: max_iter,
        residual: fx,
    })
}

/// Number of eigenvalues `< x` of the symmetric tridiagonal matrix (Sturm sequence).
///
/// `diag[i]` is the diagonal, `off2[i]` the *square* of the off-diagonal element
/// between rows `i-1` and `i` (`off2[0]` unused).
pub fn sturm_count(diag: &[f64], off2: &[f64], x: f64) -> usize {
    let mut count = 0;
    let mut q = diag[0] - x;
    if q < 0.0 {
        count += 1;
    }
    for i in 1..diag.len() {
        let qq = if q.abs() < f64::MIN_POSITIVE * 1e20 {
            f64::MIN_POSITIVE * 1e20
        } else {
            q
        };
        q = diag[i] - x - off2[i] / qq;
        if q < 0.0 {
            count += 1;
        }
    }
    count
}

/// Largest eigenvalue of a symmetric tridiagonal matrix by Sturm bisection to absolute tolerance `tol`.
pub fn sym_tridiag_max_eig(diag: &[f64], off2: &[f64], tol: f64) -> f64 {
    let n = diag.len();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..n {
        let r = if i > 0 { off2[i].sqrt() } else { 0.0 }
            + if i + 1 < n { off2[i + 1].sqrt() } else { 0.0 };
        lo = lo.min(diag[i] - r);
        hi = hi.max(diag[i] + r);
    }
    let tol = tol.max(f64::EPSILON * lo.abs().max(hi.abs()) * 4.0);
    // Invariant: count(lo) <= n-1 (largest eigenvalue >= lo), count(hi) == n.
    while hi - lo > tol {
        let mid = 0.5 * (lo + hi);
        if sturm_count(diag, off2, mid) >= n {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Seeded Gaussian deviates (Box–Muller) on the crate's SplitMix64.
#[derive(Clone, Debug)]
pub struct Rng {
    bits: crate::rng::SplitMix64,
    spare: Option<f64>,
}

impl Rng {
    /// New generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self {
            bits: crate::rng::SplitMix64::new(seed ^ 0x9E37_79B9_7F4A_7C15),
            spare: None,
        }
    }

    /// Uniform deviate in the open interval (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.bits.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal deviate.
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let th = 2.0 * std::f64::consts::PI * u2;
        self.spare = Some(r * th.sin());
        r * th.cos()
    }
}

/// Linear interpolation of `(xs, ys)` (xs ascending) at `x`, clamped to the end values.
pub fn interp_linear(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let n = xs.len();
    if x <= xs[0] {
        return ys[0];
    }
    if x >= xs[n - 1] {
        return ys[n - 1];
    }
    let k = xs.partition_point(|&v| v <= x).clamp(1, n - 1);
    let t = (x - xs[k - 1]) / (xs[k] - xs[k - 1]);
    ys[k - 1] + t * (ys[k] - ys[k - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tridiagonal_matches_dense() {
        let n = 6;
        let sub: Vec<f64> = (0..n).map(|i| 0.3 + 0.1 * i as f64).collect();
        let diag: Vec<f64> = (0..n).map(|i| -3.0 + 0.2 * i as f64).collect();
        let sup: Vec<f64> = (0..n).map(|i| 1.0 - 0.05 * i as f64).collect();
        let x: Vec<f64> = (0..n).map(|i| (i as f64).sin() + 1.0).collect();
        let mut b = vec![0.0; n];
        for i in 0..n {
            b[i] = diag[i] * x[i];
            if i > 0 {
                b[i] += sub[i] * x[i - 1];
            }
            if i + 1 < n {
                b[i] += sup[i] * x[i + 1];
            }
        }
        let mut w = vec![0.0; n];
        solve_tridiagonal(&sub, &diag, &sup, &mut b, &mut w).unwrap();
        for i in 0..n {
            assert!((b[i] - x[i]).abs() < 1e-13);
        }
    }

    #[test]
    fn brent_and_sturm() {
        let r = brent_root(|x| x * x - 2.0, 0.0, 2.0, 1e-15, 100).unwrap();
        assert!((r - 2f64.sqrt()).abs() < 1e-14);
        let (xm, _) = brent_min(|x| (x - 0.3).powi(2) + 1.0, -1.0, 2.0, 1e-10, 200).unwrap();
        assert!((xm - 0.3).abs() < 1e-8);
        // Discrete Laplacian -2,1: eigenvalues -2 + 2cos(kπ/(n+1)).
        let n = 50;
        let d = vec![-2.0; n];
        let o = vec![1.0; n];
        let lmax = sym_tridiag_max_eig(&d, &o, 1e-13);
        let exact = -2.0 + 2.0 * (std::f64::consts::PI / (n as f64 + 1.0)).cos();
        assert!((lmax - exact).abs() < 1e-11, "{lmax} {exact}");
    }
}
